//! `qvec soak`: one long recorded training run, watched. While it runs, every node's resident
//! memory is sampled each `--sample-s` seconds (`/proc/PID/status` VmRSS); at the end the sim's
//! report gives its step times (the environment's own `step`, and state -> every action), and
//! the bag is checked message by message: a state for every (episode, step), every agent's
//! action and acting Q-values for every decision, nothing missing and nothing unexplained.
//!
//! The verdict (`SoakResult::violations`): resident memory after the warm-up (the first
//! `--warmup` share of the samples: replay buffers filling, allocator pools) grows by at most
//! `--rss-bound-mib` per node; no environment step takes longer than `--stall-ms`; the bag
//! holds every message of the run. The figures go to OUT/soak-LABEL.json and, with the other
//! soaks there, OUT/soak.md (`launch_scripts/soak.sh`; docs/soak.md).

use crate::launch::{node_args, NodeProc, SIM_REPORT};
use crate::run::{csv_rows, plan_train, supervise, Ended, TrainArgs};
use anyhow::{anyhow, Context, Result};
use qvec_args::SimReport;
use qvec_msgs::{AgentAction, QValues, SimState};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

#[derive(Clone, Debug, clap::Args)]
pub struct SoakArgs {
    /// The run (as `qvec train`: --mock GAME or MuJoCo, --episodes, --set ...). Its name
    /// defaults to soak-LABEL.
    #[command(flatten)]
    pub train: TrainArgs,
    /// Seconds between memory samples.
    #[arg(long, default_value_t = 60)]
    pub sample_s: u64,
    /// Share of the samples that is warm-up (not judged).
    #[arg(long, default_value_t = 0.25)]
    pub warmup: f64,
    /// Largest growth of a node's resident memory after the warm-up, MiB.
    #[arg(long, default_value_t = 32.0)]
    pub rss_bound_mib: f64,
    /// Longest environment step that is not a stall, ms.
    #[arg(long, default_value_t = 20.0)]
    pub stall_ms: f64,
    /// Where the figures go (soak-LABEL.json, soak.md).
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
}

/// One node's resident memory over the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryTrace {
    pub node: String,
    /// (seconds since the start, resident MiB).
    pub samples: Vec<(f64, f64)>,
    /// The most it ever held (VmHWM), MiB.
    pub peak_mib: f64,
}

impl MemoryTrace {
    /// Growth from the first sample after the warm-up to the largest after it, MiB.
    pub fn growth_after(&self, warmup: f64) -> f64 {
        let skip = ((self.samples.len() as f64) * warmup).floor() as usize;
        let after = &self.samples[skip.min(self.samples.len().saturating_sub(1))..];
        match after.first() {
            Some(&(_, first)) => after.iter().map(|&(_, m)| m - first).fold(0.0, f64::max),
            None => 0.0,
        }
    }
}

/// What the bag holds against what the run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BagAccount {
    pub episodes: u64,
    pub steps: u64,
    /// Distinct (episode, step) states, and those missing.
    pub states: u64,
    pub states_missing: u64,
    /// States recorded more than once (the sim's resends of a stalled step).
    pub states_repeated: u64,
    pub actions: u64,
    pub actions_missing: u64,
    pub acting_q: u64,
    pub acting_q_missing: u64,
    pub messages_per_topic: BTreeMap<String, u64>,
}

/// One soak.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SoakResult {
    pub label: String,
    pub command: String,
    pub commit: String,
    pub started_at: String,
    pub load_average_after: String,
    pub wall_s: f64,
    pub episodes: u64,
    pub steps: u64,
    pub memory: Vec<MemoryTrace>,
    pub warmup: f64,
    pub rss_bound_mib: f64,
    pub stall_ms: f64,
    /// The environment's own step: longest, 99th percentile, and steps longer than `stall_ms`.
    pub env_step_max_ms: f64,
    pub env_step_p99_ms: f64,
    pub env_steps_over_stall: u64,
    /// State published -> every agent's action held, at the sim (the agents' work included).
    pub sim_step_max_ms: f64,
    pub sim_step_p99_ms: f64,
    pub resends: u64,
    pub bag: String,
    pub bag_bytes: u64,
    pub account: BagAccount,
}

impl SoakResult {
    /// What fails the targets, one line each.
    pub fn violations(&self) -> Vec<String> {
        let mut v = Vec::new();
        for m in &self.memory {
            let g = m.growth_after(self.warmup);
            if g > self.rss_bound_mib {
                v.push(format!("{}: resident memory grew {g:.1} MiB after the warm-up (bound {} MiB)", m.node, self.rss_bound_mib));
            }
        }
        if self.env_steps_over_stall > 0 {
            v.push(format!("{} environment steps took longer than {} ms (longest {:.1} ms)", self.env_steps_over_stall, self.stall_ms, self.env_step_max_ms));
        }
        let a = &self.account;
        for (what, n) in [("states", a.states_missing), ("actions", a.actions_missing), ("acting Q-values", a.acting_q_missing)] {
            if n > 0 {
                v.push(format!("the bag misses {n} {what}"));
            }
        }
        v
    }
}

/// Resident and peak memory of a process, MiB (None once it is gone).
fn rss_mib(pid: i32) -> Option<(f64, f64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb = |key: &str| status.lines().find_map(|l| l.strip_prefix(key)?.split_whitespace().next()?.parse::<f64>().ok());
    Some((kb("VmRSS:")? / 1024.0, kb("VmHWM:").unwrap_or(0.0) / 1024.0))
}

/// Every state, action and acting Q-value message of the run, against the sim's steps.
pub fn account(bag: &qvec_bag::Bag, agents: usize, exchanges: bool) -> Result<BagAccount> {
    let mut a = BagAccount::default();
    for c in bag.channels.values() {
        a.messages_per_topic.insert(c.topic.clone(), bag.messages.iter().filter(|m| m.channel == c.id).count() as u64);
    }
    let mut seen = BTreeSet::new();
    let mut last: BTreeMap<u64, u64> = BTreeMap::new();
    for (_, s) in bag.decode_all::<SimState>("sim_state")? {
        if !seen.insert((s.episode, s.step)) {
            a.states_repeated += 1;
        }
        let l = last.entry(s.episode).or_default();
        *l = (*l).max(s.step);
    }
    a.episodes = last.len() as u64;
    a.steps = last.values().sum();
    a.states = seen.len() as u64;
    // Every episode's states 0..=its last step.
    a.states_missing = last.values().map(|&l| l + 1).sum::<u64>() - a.states;
    let decisions: BTreeSet<(u64, u64)> = last.iter().flat_map(|(&e, &l)| (0..l).map(move |t| (e, t))).collect();
    let actions: BTreeSet<(u64, u64, u32)> = bag.decode_all::<AgentAction>("agent_action")?.into_iter().map(|(_, m)| (m.episode, m.step, m.agent_id)).collect();
    a.actions = actions.len() as u64;
    a.actions_missing = decisions.iter().flat_map(|&(e, t)| (0..agents as u32).map(move |i| (e, t, i))).filter(|k| !actions.contains(k)).count() as u64;
    if exchanges {
        let q: BTreeSet<(u64, u64, u32)> = bag
            .decode_all::<QValues>("q_values")?
            .into_iter()
            .filter(|(_, m)| m.kind == QValues::KIND_ACTING)
            .map(|(_, m)| (m.episode, m.step, m.agent_id))
            .collect();
        a.acting_q = q.len() as u64;
        a.acting_q_missing = decisions.iter().flat_map(|&(e, t)| (0..agents as u32).map(move |i| (e, t, i))).filter(|k| !q.contains(k)).count() as u64;
    }
    Ok(a)
}

/// Run one soak; its result is written to OUT/soak-LABEL.json.
pub fn soak(a: &SoakArgs, root: &Path, stop: &AtomicBool, command: &str) -> Result<SoakResult> {
    let mut train = a.train.clone();
    let label = train.mock.as_deref().map(|g| format!("mock-{}", Path::new(g).file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default())).unwrap_or_else(|| "mujoco".into());
    train.name.get_or_insert_with(|| format!("soak-{label}"));
    train.quiet = true;
    let plan = plan_train(&train, root)?;
    anyhow::ensure!(plan.paths.bag.is_some(), "a soak records its run: leave out --no-record");
    let dir = &plan.paths.dir;
    std::fs::create_dir_all(plan.paths.checkpoints())?;
    if let Some(b) = &plan.paths.bag {
        std::fs::create_dir_all(b.parent().expect("bag folder"))?;
    }
    let specs = node_args(&plan.manifest, &plan.paths, &plan.opts)?;
    let started_at = crate::manifest::utc_now();
    eprintln!("qvec soak {label}: {} episodes; memory every {} s; logs in {}", plan.manifest.episodes, a.sample_s, dir.join("logs").display());
    let t0 = Instant::now();
    let mut traces: BTreeMap<String, MemoryTrace> = BTreeMap::new();
    let mut next = Instant::now();
    let progress = crate::progress::Progress::new("soak", "episodes", plan.manifest.episodes, false);
    let sample = |procs: &[NodeProc], traces: &mut BTreeMap<String, MemoryTrace>| {
        for p in procs {
            if let Some((rss, peak)) = rss_mib(p.pid()) {
                let t = traces.entry(p.name.clone()).or_insert_with(|| MemoryTrace { node: p.name.clone(), ..Default::default() });
                t.samples.push((t0.elapsed().as_secs_f64(), rss));
                t.peak_mib = t.peak_mib.max(peak);
            }
        }
    };
    let ended = supervise(&specs, &plan.paths, plan.opts.placement, stop, &mut |procs| {
        if Instant::now() >= next {
            sample(procs, &mut traces);
            next += std::time::Duration::from_secs(a.sample_s.max(1));
        }
        progress.set_position(csv_rows(&dir.join("returns.csv")) as u64);
    })?;
    progress.finish();
    match ended {
        Ended::Finished => {}
        Ended::Stopped => anyhow::bail!("stopped"),
        Ended::Failed(why) => anyhow::bail!("the soak's run failed: {why}"),
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let report: SimReport = serde_json::from_str(&std::fs::read_to_string(plan.paths.file(SIM_REPORT)).context("the sim's report")?)?;
    let bag_path = plan.paths.bag.clone().expect("recorded");
    eprintln!("qvec soak {label}: checking every message in {}", bag_path.display());
    let bag = qvec_bag::Bag::open(&bag_path)?;
    let account = account(&bag, plan.manifest.agents, plan.manifest.config.method.exchanges())?;
    let ms = |us: u64| us as f64 / 1000.0;
    let result = SoakResult {
        label: label.clone(),
        command: command.to_string(),
        commit: plan.manifest.versions.git_commit.clone(),
        started_at,
        load_average_after: crate::manifest::load_average(),
        wall_s,
        episodes: report.episodes,
        steps: report.steps,
        memory: traces.into_values().collect(),
        warmup: a.warmup,
        rss_bound_mib: a.rss_bound_mib,
        stall_ms: a.stall_ms,
        env_step_max_ms: ms(report.env_step.max_us),
        env_step_p99_ms: ms(report.env_step.percentile_us(99.0)),
        env_steps_over_stall: report.env_step.over((a.stall_ms * 1000.0) as u64),
        sim_step_max_ms: ms(report.step.max_us),
        sim_step_p99_ms: ms(report.step.percentile_us(99.0)),
        resends: report.resends,
        bag: bag_path.strip_prefix(root).unwrap_or(&bag_path).display().to_string(),
        bag_bytes: bag.len,
        account,
    };
    let out = if a.out.is_absolute() { a.out.clone() } else { root.join(&a.out) };
    std::fs::create_dir_all(&out)?;
    let path = out.join(format!("soak-{label}.json"));
    std::fs::write(&path, serde_json::to_string_pretty(&result)? + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("qvec soak {label}: wrote {}", path.display());
    write_page(&out)?;
    Ok(result)
}

/// OUT/soak.md from every OUT/soak-*.json.
pub fn write_page(out: &Path) -> Result<()> {
    let mut results = Vec::new();
    for e in std::fs::read_dir(out)?.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with("soak-") && n.ends_with(".json") {
            let r: SoakResult = serde_json::from_str(&std::fs::read_to_string(e.path())?).map_err(|err| anyhow!("{}: {err}", e.path().display()))?;
            results.push(r);
        }
    }
    results.sort_by(|a, b| a.label.cmp(&b.label));
    let mut md = String::from(
        "# Soak\n\nWritten by `qvec soak` (`launch_scripts/soak.sh`) from `docs/soak-*.json`; do not edit by hand. Each soak is one \
         long recorded training run: every node's resident memory sampled each minute, the sim's step times, and every \
         state, action and acting Q-value message of the run looked up in the bag (`qvec_tools::soak`).\n\n",
    );
    md.push_str("| soak | steps | wall | resident memory per node, MiB (first -> last; peak) | growth after warm-up, MiB (bound) | env step p99 / max, ms (stall > ms) | sim step p99 / max, ms | resends | bag: states, actions, acting Q (missing) | verdict |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &results {
        let mem: Vec<String> = r
            .memory
            .iter()
            .map(|m| format!("{} {:.0} -> {:.0} ({:.0})", m.node, m.samples.first().map(|s| s.1).unwrap_or(0.0), m.samples.last().map(|s| s.1).unwrap_or(0.0), m.peak_mib))
            .collect();
        let growth: Vec<String> = r.memory.iter().map(|m| format!("{} {:.1}", m.node, m.growth_after(r.warmup))).collect();
        let a = &r.account;
        let v = r.violations();
        md.push_str(&format!(
            "| {} | {} | {:.0} s | {} | {} ({}) | {:.2} / {:.2} ({}: {}) | {:.2} / {:.2} | {} | {} ({}), {} ({}), {} ({}) | {} |\n",
            r.label,
            r.steps,
            r.wall_s,
            mem.join(", "),
            growth.join(", "),
            r.rss_bound_mib,
            r.env_step_p99_ms,
            r.env_step_max_ms,
            r.stall_ms,
            r.env_steps_over_stall,
            r.sim_step_p99_ms,
            r.sim_step_max_ms,
            r.resends,
            a.states,
            a.states_missing,
            a.actions,
            a.actions_missing,
            a.acting_q,
            a.acting_q_missing,
            if v.is_empty() { "all targets met".to_string() } else { v.join("; ") }
        ));
    }
    md.push('\n');
    for r in &results {
        md.push_str(&format!(
            "- {}: `{}` at commit {}, started {}, load average after {}; bag `{}` ({:.0} MiB).\n",
            r.label,
            r.command,
            r.commit,
            r.started_at,
            r.load_average_after,
            r.bag,
            r.bag_bytes as f64 / (1024.0 * 1024.0)
        ));
    }
    let path = out.join("soak.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))
}
