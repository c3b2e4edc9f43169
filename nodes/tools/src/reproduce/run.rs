//! One run of the reproduction, the same wherever it runs (a local slot or a Slurm task): train
//! or resume, evaluate, classify against its cell's expectation, measure the operator agreement.

use super::agreement_tables::agreement_op;
use super::args::ReproduceArgs;
use super::plan::{train_args, PEER_TIMEOUT_MS};
use super::store::{Layout, RunResult};
use crate::experiment::Cell;
use crate::run::{csv_rows, eval, train, Ended, EvalArgs, NetArgs};
use anyhow::{anyhow, bail, Context, Result};
use qvec_scene::behaviour;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Train (or resume), evaluate and classify one run; its result is written when it passes
/// all three.
pub(crate) fn run_one(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, domain: u16, stop: &AtomicBool, state: &Mutex<String>) -> Result<RunResult> {
    let name = l.name(&cell.to_string(), seed);
    let dir = l.run_dir(&name);
    // An outdated result (queued to be made again) goes with its evaluation bag when the new run
    // starts, so that no result ever stands beside another run's bag, nor a bag without its result.
    let _ = std::fs::remove_file(l.result(&cell.to_string(), seed));
    let _ = std::fs::remove_file(l.bag(&name, "-eval"));
    let fingerprint = crate::fingerprint::current()?.digest.clone();
    let discovery = a.discovery.as_deref().map(str::parse).transpose().map_err(|e: String| anyhow!("--discovery: {e}"))?;
    let dds = qvec_args::DdsArgs { domain_id: Some(domain), discovery, keystore: a.keystore.clone(), enclave: None };
    let net = NetArgs { dds, peer_timeout_ms: PEER_TIMEOUT_MS };
    let t0 = Instant::now();
    let trained = csv_rows(&dir.join("returns.csv")) >= a.episodes as usize && (0..cell.arms()).all(|i| dir.join(format!("checkpoints/agent{i}-last.ckpt")).exists());
    if !trained {
        *state.lock().unwrap() = "train".into();
        let (_, ended) = train(&train_args(l, a, cell, seed, net.clone()), &l.root, stop)?;
        match ended {
            Ended::Finished => {}
            Ended::Stopped => bail!("stopped"),
            Ended::Failed(why) => bail!("training failed: {why}"),
        }
    }
    let train_s = t0.elapsed().as_secs_f64();
    // A resumed run: its episodes' wall times, if that is more.
    let ep_s: f64 = std::fs::read_to_string(dir.join("returns.csv"))
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| l.rsplit(',').next()?.parse::<f64>().ok())
        .sum();
    *state.lock().unwrap() = "eval".into();
    let t1 = Instant::now();
    let bag = l.bag(&name, "-eval");
    let e = EvalArgs {
        name: name.clone(),
        checkpoint: "last".into(),
        episodes: a.eval_episodes,
        bag: Some(bag.clone()),
        no_record: false,
        quiet: true,
        net,
        runs_dir: l.runs(),
        bags_dir: l.bags(),
    };
    let (_, _, ended) = eval(&e, &l.root, stop)?;
    match ended {
        Ended::Finished => {}
        Ended::Stopped => bail!("stopped"),
        Ended::Failed(why) => bail!("evaluation failed: {why}"),
    }
    let recorded = qvec_bag::Bag::open(&bag)?;
    let episodes = crate::episodes_from_bag(&recorded)?;
    let cell_name = cell.to_string();
    let report = behaviour::report(&episodes, &behaviour::Thresholds::default(), Some(cell.spec().expectation(&cell_name)))?;
    *state.lock().unwrap() = "agreement".into();
    // One simulated step of every joint action at every visited state, 4^n of them: for three
    // arms about three minutes of one core per run of 5 evaluation episodes.
    let agreement = Some(crate::agreement::agreement(&recorded).context("operator agreement")?);
    Ok(RunResult {
        name,
        seed,
        train_episodes: a.episodes,
        train_wall_s: (train_s.max(ep_s) * 10.0).round() / 10.0,
        eval_wall_s: (t1.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        domain,
        source: l.source_of(&bag),
        fingerprint: Some(fingerprint),
        report,
        agreement,
        slurm: None,
    })
}

/// Runs `run_one` from a catch_unwind: a panic is this run's failure, not the caller's.
pub(crate) fn run_guarded(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, domain: u16, stop: &AtomicBool, state: &Mutex<String>) -> Result<RunResult> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_one(l, a, cell, seed, domain, stop, state)))
        .unwrap_or_else(|p| Err(anyhow!("panicked: {}", p.downcast_ref::<String>().map(String::as_str).or(p.downcast_ref::<&str>().copied()).unwrap_or("(no message)"))))
}

/// The one line that reports a finished run (local slots and Slurm tasks alike).
pub(crate) fn verdict_line(r: &RunResult) -> String {
    let verdict = match r.report.pass {
        Some(true) => format!("pass; expected {}", r.report.expected.as_deref().unwrap_or("?")),
        Some(false) => format!("fail; expected {}", r.report.expected.as_deref().unwrap_or("?")),
        None => "a baseline, no expectation".to_string(),
    };
    format!("{}: {} {} ({verdict}), pot {:.3} m, tilt {:.1} deg", r.name, r.report.label, r.report.share, r.report.final_pot_height_m, r.report.final_tilt_deg)
}

/// The operator agreement of finished runs whose results predate it (or its NashConv, or its
/// lift components), from their evaluation bags, `jobs` at a time; each result is rewritten
/// with it.
pub(crate) fn fill_agreement(l: &Layout, runs: &[(String, u64)], jobs: usize, stop: &AtomicBool) -> Result<()> {
    let todo: Vec<PathBuf> = runs
        .iter()
        .map(|(c, s)| l.result(c, *s))
        .filter(|p| {
            std::fs::read_to_string(p)
                .ok()
                .and_then(|t| serde_json::from_str::<RunResult>(&t).ok())
                .is_some_and(|r| r.agreement.as_ref().is_none_or(|a| a.nash_conv_true.is_none() || a.lift_matched.is_none()))
        })
        .collect();
    if todo.is_empty() {
        return Ok(());
    }
    eprintln!("qvec reproduce: operator agreement (or its NashConv or lift components) of {} finished run(s) made before it", todo.len());
    let queue = Mutex::new(VecDeque::from(todo));
    let failed = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let Some(path) = queue.lock().unwrap().pop_front() else { return };
                let done = (|| -> Result<String> {
                    let mut r: RunResult = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
                    let a = crate::agreement::agreement(&qvec_bag::Bag::open(&l.source(&r))?)?;
                    if let Some(old) = &r.agreement {
                        // Only NashConv and the lift components are new: the agreement itself
                        // must come out as recorded, and NashConv where it was.
                        anyhow::ensure!(
                            (old.states, &old.matched) == (a.states, &a.matched),
                            "{}: the agreement recomputed from its bag ({} states, {:?}) is not the recorded one ({} states, {:?})",
                            r.name,
                            a.states,
                            a.matched,
                            old.states,
                            old.matched
                        );
                        if let Some(x) = old.nash_conv_true {
                            // Equal up to the last printed digit: serde_json's default parser can
                            // read a shortest-round-trip number back one ulp off.
                            anyhow::ensure!(
                                a.nash_conv_true.is_some_and(|y| (y - x).abs() <= 1e-12 * x.abs().max(1.0)),
                                "{}: NashConv on the true game recomputed from its bag ({:?}) is not the recorded one ({x:e})",
                                r.name,
                                a.nash_conv_true
                            );
                        }
                    }
                    let own = agreement_op(r.cell())
                        .and_then(|op| Some(format!("{:.2}, on which arms lift {:.2}", a.rate(op)?, a.lift_rate(op)?)))
                        .unwrap_or_else(|| "-".into());
                    r.agreement = Some(a);
                    std::fs::write(&path, serde_json::to_string_pretty(&r)? + "\n")?;
                    Ok(format!("{}: agreement with its operator {own}", r.name))
                })();
                match done {
                    Ok(line) => eprintln!("qvec reproduce: {line}"),
                    Err(e) => {
                        eprintln!("qvec reproduce: {}: operator agreement failed: {e:#}", path.display());
                        failed.lock().unwrap().push(path.display().to_string());
                    }
                }
            });
        }
    });
    let failed = failed.into_inner().unwrap();
    anyhow::ensure!(failed.is_empty(), "operator agreement failed for {}", failed.join(", "));
    Ok(())
}
