//! `qvec reproduce --verify K` (or `--verify-runs NAME,...`): runs of the results page made again
//! from scratch, in a scratch folder, and compared bit for bit with what is recorded: the
//! evaluation bag's every state, applied joint action, reward, reward term and diagnostic, and
//! the result (the behaviour, the returns, the agreement: all but who ran it, where and how
//! long). The first difference ends it, naming the run, the episode, the step and the field.
//!
//! Only current results can be verified: one made by other numerics or with other settings
//! ([`super::plan::outdated`]) is named and left out, as no run of this code can equal it.

use super::args::ReproduceArgs;
use super::plan::outdated;
use super::run::run_guarded;
use super::store::{load_results, Layout, RunResult};
use crate::experiment::Cell;
use anyhow::{anyhow, bail, Context, Result};
use qvec_msgs::SimState;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;

/// The runs to verify: `names`, or `k` picked at random among the current results with `seed`.
fn pick<'a>(current: &[&'a RunResult], k: Option<usize>, names: Option<&str>, seed: u64) -> Result<Vec<&'a RunResult>> {
    if let Some(names) = names {
        return names
            .split(',')
            .map(|n| current.iter().copied().find(|r| r.name == n.trim()).ok_or_else(|| anyhow!("--verify-runs: {n:?} is not a current result of this page")))
            .collect();
    }
    let k = k.unwrap_or(0);
    anyhow::ensure!(k >= 1, "--verify {k}: expected at least 1 run");
    anyhow::ensure!(k <= current.len(), "--verify {k}: the page has {} current results", current.len());
    // A Fisher-Yates shuffle keyed by the seed (the core's hash): the same seed, the same runs.
    let mut all = current.to_vec();
    for i in (1..all.len()).rev() {
        let j = qvec_core::draw::splitmix64(seed ^ qvec_core::draw::splitmix64(i as u64)) % (i as u64 + 1);
        all.swap(i, j as usize);
    }
    all.truncate(k);
    Ok(all)
}

/// Verifies the picked runs; returns how many differ (it stops at the first).
pub fn verify(a: &ReproduceArgs, root: &Path, stop: &AtomicBool) -> Result<usize> {
    let page = Layout::new(a, root);
    let fingerprint = crate::fingerprint::current()?.digest.clone();
    let results = load_results(&page)?;
    let mut current = Vec::new();
    for r in &results {
        let cell: Cell = r.cell().parse().with_context(|| format!("{}: its cell", r.name))?;
        let stale = outdated(&page, a, cell, r, &fingerprint)?;
        if stale.is_current() {
            current.push(r);
        } else if a.verify_runs.as_deref().is_some_and(|n| n.split(',').any(|n| n.trim() == r.name)) {
            bail!("--verify-runs: {} was made {} ({}): no run of this code can equal it; `qvec reproduce` makes it again", r.name, stale.made(), stale.reasons().join("; "));
        }
    }
    let seed = a.verify_seed.unwrap_or_else(|| std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64 % 1_000_000));
    let outdated_count = results.len() - current.len();
    let runs = pick(&current, a.verify, a.verify_runs.as_deref(), seed).map_err(|e| {
        anyhow!("{e} ({outdated_count} of its {} results are outdated, and no run of this code can equal them: `qvec reproduce` makes them again)", results.len())
    })?;
    let scratch = std::env::temp_dir().join(format!("qvec-verify-{}-{seed}", std::process::id()));
    eprintln!(
        "qvec reproduce --verify: {} of the {} current results of {} ({} outdated left out), picked with seed {seed} (--verify-seed {seed} picks them again); made again in {}",
        runs.len(),
        current.len(),
        page.out.display(),
        outdated_count,
        scratch.display()
    );
    let again = ReproduceArgs { out: scratch.clone(), ..a.clone() };
    for r in runs {
        let cell: Cell = r.cell().parse()?;
        let l = Layout { episodes: r.train_episodes, ..Layout::new(&again, root) };
        let args = ReproduceArgs { episodes: r.train_episodes, eval_episodes: r.report.episodes as u64, ..again.clone() };
        std::fs::create_dir_all(l.out.join("results/runs"))?;
        let made = run_guarded(&l, &args, cell, r.seed, a.domain_base, stop, &Mutex::new(String::new())).with_context(|| format!("{}: made again", r.name))?;
        if let Some(diff) = difference(&page, r, &l, &made)? {
            eprintln!("qvec reproduce --verify: {} DIFFERS: {diff} (the run made again is in {})", r.name, scratch.display());
            return Ok(1);
        }
        eprintln!("qvec reproduce --verify: {}: bitwise equal (evaluation bag and result)", r.name);
    }
    let _ = std::fs::remove_dir_all(&scratch);
    eprintln!("qvec reproduce --verify: every run bitwise equal");
    Ok(0)
}

/// The first difference between a recorded run and the same run made again, or None.
fn difference(page: &Layout, recorded: &RunResult, l: &Layout, made: &RunResult) -> Result<Option<String>> {
    let states = |l: &Layout, r: &RunResult| -> Result<_> {
        let bag = qvec_bag::Bag::open(&l.source(r)).with_context(|| format!("{}: its evaluation bag", r.name))?;
        Ok(qvec_bag::summary::sim_states(&bag)?)
    };
    let (old, new) = (states(page, recorded)?, states(l, made)?);
    for ((e, t), s) in &old {
        let Some(n) = new.get(&(*e, *t)) else { return Ok(Some(format!("episode {e} step {t}: recorded, not made again"))) };
        if let Some(field) = state_difference(s, n) {
            return Ok(Some(format!("episode {e} step {t}: {field}")));
        }
    }
    if let Some((e, t)) = new.keys().find(|k| !old.contains_key(k)) {
        return Ok(Some(format!("episode {e} step {t}: made again, not recorded")));
    }
    let (old, new) = (what_was_learned(recorded)?, what_was_learned(made)?);
    let mut diff = Vec::new();
    super::plan::json_diff("result", Some(&old), Some(&new), &mut diff);
    Ok(diff.into_iter().next())
}

/// A result without who made it, where and how long it took.
fn what_was_learned(r: &RunResult) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(r)?;
    for k in ["train_wall_s", "eval_wall_s", "domain", "source", "slurm"] {
        v.as_object_mut().expect("a result is an object").remove(k);
    }
    Ok(v)
}

/// The first field in which two states of the same step differ, bit for bit.
fn state_difference(a: &SimState, b: &SimState) -> Option<String> {
    let f32s = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let f64s = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let fields: [(&str, bool); 9] = [
        ("observation", f32s(&a.observation) == f32s(&b.observation)),
        ("joint positions", f64s(&a.joint_state.position) == f64s(&b.joint_state.position)),
        ("joint velocities", f64s(&a.joint_state.velocity) == f64s(&b.joint_state.velocity)),
        ("applied joint action", (&a.applied_actions, a.applied_joint_index) == (&b.applied_actions, b.applied_joint_index)),
        ("rewards", f32s(&a.rewards) == f32s(&b.rewards)),
        ("reward terms", f32s(&a.reward_terms) == f32s(&b.reward_terms) && a.reward_term_names == b.reward_term_names),
        ("diagnostics", f64s(&a.diagnostics) == f64s(&b.diagnostics) && a.diagnostic_names == b.diagnostic_names),
        ("end of episode", (a.done, a.terminal, a.truncated) == (b.done, b.terminal, b.truncated)),
        ("run id", a.run_id == b.run_id),
    ];
    let (field, _) = fields.into_iter().find(|(_, same)| !same)?;
    let show = |s: &SimState| match field {
        "observation" => format!("{:?}", s.observation),
        "rewards" => format!("{:?}", s.rewards),
        "applied joint action" => format!("{:?}", s.applied_actions),
        _ => String::new(),
    };
    let (x, y) = (show(a), show(b));
    Some(if x.is_empty() { field.to_string() } else { format!("{field}: recorded {x}, made again {y}") })
}
