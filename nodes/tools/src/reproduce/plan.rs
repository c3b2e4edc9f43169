//! What a reproduction has to do: the seeds, the `qvec train` options of a run, and which runs
//! are still to make, because they have no result or because their result is outdated (made by
//! other numerics, or with other settings than their cell has now).

use super::args::ReproduceArgs;
use super::store::{read_result, Layout, RunResult};
use crate::experiment::Cell;
use crate::run::{csv_rows, NetArgs, TrainArgs};
use anyhow::{anyhow, bail, Context, Result};
use std::collections::VecDeque;

/// How long a run's nodes wait for a peer before they stop and name it.
pub(crate) const PEER_TIMEOUT_MS: u64 = 10_000;

/// The seeds of `--seeds`: a range "A-B" (seeds A to B) or a comma list "0,4,7", each seed once.
/// A single number is refused, naming both spellings: it reads as seed N alone or as N seeds
/// (seeds 0 to N-1, what it once meant), and either reading starts runs nobody asked for.
pub(crate) fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let bad = || anyhow!("--seeds {s:?}: expected a range A-B (0-5: seeds 0 to 5) or a comma list (0,4,7)");
    if let Ok(n) = s.trim().parse::<u64>() {
        let count = match n {
            0 => String::new(),
            n => format!("--seeds 0-{} for the {n} seeds 0 to {}, or ", n - 1, n - 1),
        };
        bail!("--seeds {n}: a single number is refused, as it could mean seed {n} or {n} seeds; write {count}--seeds {n}-{n} for seed {n} alone");
    }
    if let Some((a, b)) = s.split_once('-') {
        let (a, b): (u64, u64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
        anyhow::ensure!(a <= b, "--seeds {s}: the range is empty; expected A-B with A <= B");
        return Ok((a..=b).collect());
    }
    let seeds: Vec<u64> = s.split(',').map(|x| x.trim().parse::<u64>().map_err(|_| bad())).collect::<Result<_>>()?;
    if let Some(twice) = seeds.iter().enumerate().find_map(|(i, x)| seeds[..i].contains(x).then_some(x)) {
        bail!("--seeds {s}: seed {twice} is listed twice; expected each seed once");
    }
    Ok(seeds)
}

/// Seeds as the log shows them: "A-B" for several consecutive ones, else the list.
pub(crate) fn spell_seeds(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(&a), Some(&b)) if seeds.len() > 1 && seeds.windows(2).all(|w| w[1] == w[0] + 1) => format!("{a}-{b}"),
        _ => seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","),
    }
}

/// The `qvec train` options of one run.
pub(crate) fn train_args(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, net: NetArgs) -> TrainArgs {
    let name = l.name(&cell.to_string(), seed);
    let dir = l.run_dir(&name);
    TrainArgs {
        mock: None,
        preset: Some(cell.preset),
        costs: None,
        arms: None,
        horizon: None,
        cfg: qvec_args::ConfigArgs { config: None, sets: a.sets.clone(), method: Some(cell.method), seed: Some(seed) },
        episodes: Some(a.episodes),
        agents: None,
        name: Some(name),
        net,
        checkpoint_every: 10,
        resume: dir.join(crate::manifest::FILE).exists() && csv_rows(&dir.join("returns.csv")) > 0,
        no_record: false,
        record_profile: qvec_bag::RecordProfile::Default,
        quiet: true,
        viewer: false,
        runs_dir: l.runs(),
        bags_dir: l.bags(),
        agent_fault: None,
        // Several runs may share the machine (slots, Slurm tasks).
        placement: crate::launch::Placement::Shared,
    }
}

/// Why a finished run is not what this build makes of its cell now.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Stale {
    /// `numerics fingerprint: recorded -> now` where the result records another fingerprint
    /// than `current`, or none.
    pub(crate) numerics: Option<String>,
    /// Each differing setting, [`settings_diff`].
    pub(crate) settings: Vec<String>,
}

impl Stale {
    pub(crate) fn is_current(&self) -> bool {
        self.numerics.is_none() && self.settings.is_empty()
    }
    /// Every reason, the numerics first.
    pub(crate) fn reasons(&self) -> Vec<String> {
        self.numerics.iter().chain(&self.settings).cloned().collect()
    }
    /// "by other numerics", "with other settings" or both, for log lines.
    pub(crate) fn made(&self) -> &'static str {
        match (self.numerics.is_some(), !self.settings.is_empty()) {
            (true, true) => "by other numerics and with other settings",
            (true, false) => "by other numerics",
            _ => "with other settings",
        }
    }
}

/// The numerics part of [`Stale`]: None when the result records `current`.
pub(crate) fn numerics_diff(recorded: Option<&str>, current: &str) -> Option<String> {
    (recorded != Some(current)).then(|| format!("numerics fingerprint: {} -> {}", recorded.map_or("none", crate::fingerprint::short), crate::fingerprint::short(current)))
}

/// How a finished run differs from what its cell would make now with the build of fingerprint
/// `current`: its numerics ([`numerics_diff`]), then its settings ([`settings_diff`]). A result
/// made by other numerics is outdated whatever its bag says, so only then does a bag that cannot
/// be read not make this an error.
pub(crate) fn outdated(l: &Layout, a: &ReproduceArgs, cell: Cell, r: &RunResult, current: &str) -> Result<Stale> {
    let numerics = numerics_diff(r.fingerprint.as_deref(), current);
    let settings = match settings_diff(l, a, cell, r) {
        Ok(d) => d,
        Err(_) if numerics.is_some() => Vec::new(),
        Err(e) => return Err(e),
    };
    Ok(Stale { numerics, settings })
}

/// How a finished run's settings differ from what its cell would run now, read from the
/// manifest its evaluation bag carries: the scene (physics, reward, costs) and the agents'
/// hyper-parameters, each differing setting as `path: recorded -> now`. Empty when they agree,
/// or when the bag predates manifests and cannot tell.
pub(crate) fn settings_diff(l: &Layout, a: &ReproduceArgs, cell: Cell, r: &RunResult) -> Result<Vec<String>> {
    let bag = qvec_bag::Bag::open(&l.source(r)).with_context(|| format!("{}: its evaluation bag", r.name))?;
    let Some(m) = crate::manifest::RunManifest::of_bag(&bag)? else { return Ok(Vec::new()) };
    // Only the sim and the config are compared; the network settings do not make a run.
    let net = NetArgs { dds: Default::default(), peer_timeout_ms: PEER_TIMEOUT_MS };
    let (sim, _, config, _) = crate::run::sim_and_config(&train_args(l, a, cell, r.seed, net), &l.root)?;
    let mut diff = Vec::new();
    json_diff("sim", Some(&serde_json::to_value(&m.sim)?), Some(&serde_json::to_value(&sim)?), &mut diff);
    json_diff("config", Some(&serde_json::to_value(&m.config)?), Some(&serde_json::to_value(&config)?), &mut diff);
    Ok(diff)
}

/// The leaves where two JSON values differ, as `path: old -> new` (`unset` for a missing key).
pub(crate) fn json_diff(path: &str, old: Option<&serde_json::Value>, new: Option<&serde_json::Value>, out: &mut Vec<String>) {
    use serde_json::Value;
    match (old, new) {
        (Some(Value::Object(o)), Some(Value::Object(n))) => {
            let keys: std::collections::BTreeSet<&String> = o.keys().chain(n.keys()).collect();
            for k in keys {
                json_diff(&format!("{path}.{k}"), o.get(k), n.get(k), out);
            }
        }
        (o, n) if o != n => {
            let show = |v: Option<&Value>| v.map_or("unset".to_string(), Value::to_string);
            out.push(format!("{path}: {} -> {}", show(o), show(n)));
        }
        _ => {}
    }
}

/// A run folder (a stopped or a trained run) started by a build of other numerics than
/// `current`, or before fingerprints, is removed with its training bag: continued by this build
/// it would be neither build's run, so it starts afresh.
pub(crate) fn discard_other_numerics(l: &Layout, name: &str, current: &str) {
    let dir = l.run_dir(name);
    let Ok(m) = crate::manifest::RunManifest::read(&dir.join(crate::manifest::FILE)) else { return };
    if let Some(why) = numerics_diff(m.fingerprint.as_deref(), current) {
        eprintln!("qvec reproduce: {name} was started by other numerics ({why}); it starts afresh");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_file(l.bag(name, ""));
    }
}

/// What [`queue_runs`] found: the runs to make, in order, the runs done before, and how many
/// of the queued ones were outdated.
#[derive(Debug, PartialEq)]
pub(crate) struct Queued {
    pub(crate) runs: VecDeque<(Cell, u64)>,
    pub(crate) done_before: usize,
    pub(crate) outdated: usize,
}

/// The runs of `cells` x `seeds` to make ([`outdated`] against the build of fingerprint
/// `current`). A run without a result is queued (a stopped one resumes unless other numerics
/// started it); an outdated one is queued from scratch, its result and evaluation bag kept (the
/// page marks them) until the new run starts; `--redo` queues every one from scratch.
pub(crate) fn queue_runs(l: &Layout, a: &ReproduceArgs, cells: &[Cell], seeds: &[u64], current: &str) -> Result<Queued> {
    let (mut queue, mut done_before, mut outdated_runs) = (VecDeque::new(), 0, 0);
    let bag = |name: &str, suffix: &str| l.bag(name, suffix);
    for &cell in cells {
        let c = &cell.to_string();
        for &s in seeds {
            let name = l.name(c, s);
            if a.redo {
                let _ = std::fs::remove_dir_all(l.run_dir(&name));
                let _ = std::fs::remove_file(l.result(c, s));
                let _ = std::fs::remove_file(bag(&name, ""));
                let _ = std::fs::remove_file(bag(&name, "-eval"));
            }
            if !l.result(c, s).exists() {
                discard_other_numerics(l, &name, current);
                queue.push_back((cell, s));
                continue;
            }
            let stale = match outdated(l, a, cell, &read_result(&l.result(c, s))?, current) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("qvec reproduce: {name} is kept, though whether it was made with the current settings cannot be told: {e:#}");
                    Stale::default()
                }
            };
            if stale.is_current() {
                done_before += 1;
            } else {
                eprintln!("qvec reproduce: {name} was made {} ({}); it runs again", stale.made(), stale.reasons().join("; "));
                let _ = std::fs::remove_dir_all(l.run_dir(&name));
                let _ = std::fs::remove_file(bag(&name, ""));
                queue.push_back((cell, s));
                outdated_runs += 1;
            }
        }
    }
    Ok(Queued { runs: queue, done_before, outdated: outdated_runs })
}
