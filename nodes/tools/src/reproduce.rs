//! `qvec reproduce` and `qvec report`: the paper's section IV end to end. For each cell (cost
//! case x operator) and seed: train the two arms over DDS on the MuJoCo scene, evaluate the
//! greedy policy (several episodes, each from its own reset noise, recorded), classify the
//! behaviour against the cell's expectation, and store the typed result
//! (OUT/results/runs/NAME.json). The report (OUT/results.md, with plots) is built from those
//! results. An interrupted reproduction resumes: finished runs are skipped, stopped ones
//! continue from their checkpoints. A finished run made by other numerics (its result records
//! another numerics fingerprint than this build's, [`crate::fingerprint`], or none) or whose
//! evaluation bag records other settings (scene, reward, hyper-parameters) than its cell has now
//! is not skipped but made again; until then the report marks it outdated, with what differs.

use crate::agreement::Agreement;
use crate::run::{csv_rows, eval, train, Ended, EvalArgs, NetArgs, TrainArgs};
use anyhow::{anyhow, bail, Context, Result};
use qvec_scene::behaviour::{self, Cell, Report};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a run's nodes wait for a peer before they stop and name it.
const PEER_TIMEOUT_MS: u64 = 10_000;

/// The cells of the paper's section IV, in the report's order.
pub fn all_cells() -> Vec<&'static str> {
    behaviour::EXPECTED.iter().map(|e| e.0).collect()
}

/// The Table III cells (the "table3" scene preset), reported after the paper's.
pub fn table3_cells() -> Vec<&'static str> {
    behaviour::TABLE_III.iter().map(|e| e.0).collect()
}

/// The three-arm cells (issue 26, docs/three-arms.md), reported in a section of their own.
pub fn three_arm_cells() -> Vec<&'static str> {
    behaviour::THREE_ARMS.iter().map(|e| e.0).collect()
}

/// The baseline cells (welfare maximum, independent DQN), reported after the paper's.
pub fn baseline_cells() -> Vec<&'static str> {
    behaviour::BASELINES.iter().map(|e| e.0).collect()
}

/// The distribution operators' cells (issue 28, docs/strategies.md), reported after the
/// baselines: case 1 (no expectation), then case 2.
pub fn strategy_cells() -> Vec<&'static str> {
    behaviour::STRATEGIES_OPEN.iter().map(|e| e.0).chain(behaviour::STRATEGIES.iter().map(|e| e.0)).collect()
}

/// The 95 % Wilson score interval of a success rate of `k` out of `n` (z = 1.96): unlike the
/// normal approximation it stays inside [0, 1] and is not empty at 0/n or n/n.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_964f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let center = (p + z * z / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    ((center - half).max(0.0), (center + half).min(1.0))
}

#[derive(Clone, Debug, clap::Args, Serialize, Deserialize)]
pub struct ReproduceArgs {
    /// Cells, comma-separated (default all six).
    #[arg(long)]
    pub cells: Option<String>,
    /// Seeds: a range "A-B" (0-5: seeds 0 to 5) or a comma list "0,1,4"; one seed alone is
    /// "N-N". A single number is refused (seed N, or N seeds?).
    #[arg(long, default_value = "0-5")]
    pub seeds: String,
    /// Training episodes per run.
    #[arg(long, default_value_t = 150)]
    pub episodes: u64,
    /// Greedy evaluation episodes per run, each from its own reset noise.
    #[arg(long, default_value_t = 5)]
    pub eval_episodes: u64,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Where results.md, the plots and the per-run results go.
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// Run-name prefix: runs/TAG-CELL-sSEED-eEPISODES.
    #[arg(long, default_value = "repro")]
    pub tag: String,
    /// DDS domain of run slot 0 (slot k: base + k; each run its own domain).
    #[arg(long, default_value_t = 100)]
    pub domain_base: u16,
    /// localhost (default) | subnet: every run's discovery range.
    #[arg(long)]
    pub discovery: Option<String>,
    /// DDS Security keystore every run's nodes join from (default $ROS_SECURITY_KEYSTORE, as
    /// `qvec train`).
    #[arg(long)]
    pub keystore: Option<PathBuf>,
    /// Hyper-parameter override for every run (repeatable; part of the record).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Discard the selected runs' results and folders and run them again.
    #[arg(long)]
    pub redo: bool,
    /// Only rebuild OUT/results.md from the per-run results.
    #[arg(long)]
    pub report_only: bool,
    #[arg(long)]
    pub quiet: bool,
    /// Where the runs go: local slots (default) or Slurm job arrays (docs/deployment.md).
    #[command(flatten)]
    pub slurm: crate::slurm::SlurmArgs,
}

/// One run of the reproduction, as stored in OUT/results/runs/NAME.json: the run's facts and
/// its classification ([`Report`], flattened: one JSON object, the cell and pass among them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub name: String,
    pub seed: u64,
    pub train_episodes: u64,
    pub train_wall_s: f64,
    pub eval_wall_s: f64,
    pub domain: u16,
    /// The evaluation bag, relative to the repository.
    pub source: String,
    /// The numerics fingerprint of the build that made the run ([`crate::fingerprint`]);
    /// absent in results made before it, which are outdated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    #[serde(flatten)]
    pub report: Report,
    /// Operator agreement of the evaluation episodes ([`crate::agreement`]); absent in results
    /// made before it, which the next `qvec reproduce` of their cells fills in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agreement: Option<Agreement>,
    /// The Slurm task that ran it ("job 123_4 on node7"); absent for runs of local slots.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm: Option<String>,
}

impl RunResult {
    pub fn cell(&self) -> &str {
        self.report.cell.as_deref().unwrap_or("")
    }
}

/// The seeds of `--seeds`: a range "A-B" (seeds A to B) or a comma list "0,4,7", each seed once.
/// A single number is refused, naming both spellings: it reads as seed N alone or as N seeds
/// (seeds 0 to N-1, what it once meant), and either reading starts runs nobody asked for.
fn parse_seeds(s: &str) -> Result<Vec<u64>> {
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
fn spell_seeds(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(&a), Some(&b)) if seeds.len() > 1 && seeds.windows(2).all(|w| w[1] == w[0] + 1) => format!("{a}-{b}"),
        _ => seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","),
    }
}

/// A cell of this crate's tables, typed (they are checked by the tables' own test).
pub(crate) fn cell_of(cell: &str) -> Cell {
    cell.parse().unwrap_or_else(|e| panic!("a table's cell does not parse: {e}"))
}

pub(crate) struct Layout {
    pub(crate) root: PathBuf,
    pub(crate) out: PathBuf,
    pub(crate) tag: String,
    pub(crate) episodes: u64,
}

impl Layout {
    pub(crate) fn new(a: &ReproduceArgs, root: &Path) -> Layout {
        let out = if a.out.is_absolute() { a.out.clone() } else { root.join(&a.out) };
        Layout { root: root.to_path_buf(), out, tag: a.tag.clone(), episodes: a.episodes }
    }
    pub(crate) fn name(&self, cell: &str, seed: u64) -> String {
        format!("{}-{cell}-s{seed}-e{}", self.tag, self.episodes)
    }
    pub(crate) fn result(&self, cell: &str, seed: u64) -> PathBuf {
        self.out.join("results/runs").join(format!("{}.json", self.name(cell, seed)))
    }
    pub(crate) fn run_dir(&self, name: &str) -> PathBuf {
        self.root.join("runs").join(name)
    }
}

/// The `qvec train` options of one run.
fn train_args(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, net: NetArgs) -> TrainArgs {
    let name = l.name(&cell.to_string(), seed);
    let dir = l.run_dir(&name);
    TrainArgs {
        mock: None,
        costs: Some(cell.preset.into()),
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
        runs_dir: l.root.join("runs"),
        bags_dir: l.root.join("bags"),
        agent_fault: None,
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
fn settings_diff(l: &Layout, a: &ReproduceArgs, cell: Cell, r: &RunResult) -> Result<Vec<String>> {
    let bag = qvec_bag::Bag::open(&l.root.join(&r.source)).with_context(|| format!("{}: its evaluation bag", r.name))?;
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
fn json_diff(path: &str, old: Option<&serde_json::Value>, new: Option<&serde_json::Value>, out: &mut Vec<String>) {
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

/// Train (or resume), evaluate and classify one run; its result is written when it passes
/// all three.
fn run_one(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, domain: u16, stop: &AtomicBool, state: &Mutex<String>) -> Result<RunResult> {
    let name = l.name(&cell.to_string(), seed);
    let dir = l.run_dir(&name);
    // An outdated result (queued to be made again) goes with its evaluation bag when the new run
    // starts, so that no result ever stands beside another run's bag, nor a bag without its result.
    let _ = std::fs::remove_file(l.result(&cell.to_string(), seed));
    let _ = std::fs::remove_file(l.root.join("bags").join(format!("{name}-eval.mcap")));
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
    let bag = l.root.join("bags").join(format!("{name}-eval.mcap"));
    let e = EvalArgs {
        name: name.clone(),
        checkpoint: "last".into(),
        episodes: a.eval_episodes,
        bag: Some(bag.clone()),
        no_record: false,
        quiet: true,
        net,
        runs_dir: l.root.join("runs"),
        bags_dir: l.root.join("bags"),
    };
    let (_, _, ended) = eval(&e, &l.root, stop)?;
    match ended {
        Ended::Finished => {}
        Ended::Stopped => bail!("stopped"),
        Ended::Failed(why) => bail!("evaluation failed: {why}"),
    }
    let recorded = qvec_bag::Bag::open(&bag)?;
    let episodes = crate::episodes_from_bag(&recorded)?;
    let report = behaviour::report(&episodes, &behaviour::Thresholds::default(), Some(&cell.to_string()))?;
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
        source: bag.strip_prefix(&l.root).unwrap_or(&bag).display().to_string(),
        fingerprint: Some(fingerprint),
        report,
        agreement,
        slurm: None,
    })
}

/// A run folder (a stopped or a trained run) started by a build of other numerics than
/// `current`, or before fingerprints, is removed with its training bag: continued by this build
/// it would be neither build's run, so it starts afresh.
fn discard_other_numerics(l: &Layout, name: &str, current: &str) {
    let dir = l.run_dir(name);
    let Ok(m) = crate::manifest::RunManifest::read(&dir.join(crate::manifest::FILE)) else { return };
    if let Some(why) = numerics_diff(m.fingerprint.as_deref(), current) {
        eprintln!("qvec reproduce: {name} was started by other numerics ({why}); it starts afresh");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_file(l.root.join("bags").join(format!("{name}.mcap")));
    }
}

/// The operator agreement of finished runs whose results predate it (or its NashConv, or its
/// lift components), from their evaluation bags, `jobs` at a time; each result is rewritten
/// with it.
fn fill_agreement(l: &Layout, runs: &[(String, u64)], jobs: usize, stop: &AtomicBool) -> Result<()> {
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
                    let a = crate::agreement::agreement(&qvec_bag::Bag::open(&l.root.join(&r.source))?)?;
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

/// The operator whose agreement a cell is judged by (none for the independent learners, which
/// apply no operator, and for the distribution operators).
fn agreement_op(cell: &str) -> Option<&'static str> {
    match cell_of(cell).method {
        // A distribution operator's choice is sampled from a distribution, not one of a set of
        // joint actions; the agreement table gives its NashConv on the true game instead.
        qvec_core::Method::QVector(op) if op.is_mixed() => None,
        qvec_core::Method::QVector(op) => Some(op.name()),
        qvec_core::Method::Independent => None,
    }
}

/// Agreement pooled over runs: states where the learned joint action was `op`'s choice, over
/// all states (None when no run has it).
fn pooled_agreement(rs: &[&RunResult], op: &str) -> Option<(usize, usize)> {
    let with: Vec<&Agreement> = rs.iter().filter_map(|r| r.agreement.as_ref()).collect();
    (!with.is_empty()).then(|| (with.iter().map(|a| a.matched.get(op).copied().unwrap_or(0)).sum(), with.iter().map(|a| a.states).sum()))
}

/// [`pooled_agreement`] on the lift components: None unless every run with an agreement has them
/// (a share over some runs' states is not the cell's).
fn pooled_lift_agreement(rs: &[&RunResult], op: &str) -> Option<(usize, usize)> {
    pool_lifts(&rs.iter().filter_map(|r| r.agreement.as_ref()).collect::<Vec<_>>(), op)
}

/// (lift matches, states) summed over `with`; None where it is empty or one lacks the lift counts.
fn pool_lifts(with: &[&Agreement], op: &str) -> Option<(usize, usize)> {
    let lifted: Option<Vec<(usize, usize)>> = with.iter().map(|a| Some((a.lift_matched.as_ref()?.get(op).copied().unwrap_or(0), a.states))).collect();
    lifted.filter(|v| !v.is_empty()).map(|v| (v.iter().map(|x| x.0).sum(), v.iter().map(|x| x.1).sum()))
}

/// A pooled (matches, states) as the tables print it.
fn share((k, n): (usize, usize)) -> String {
    format!("{:.2}", k as f64 / n.max(1) as f64)
}

/// An agreement table's rate columns, one per operator of `ops` (`pooled` in the same order),
/// the cell's own operator in bold.
fn rate_cells(cell: &str, ops: &[&str], pooled: &[(usize, usize)]) -> String {
    let own = agreement_op(cell);
    ops.iter().zip(pooled).map(|(op, &p)| if own == Some(*op) { format!("**{}**", share(p)) } else { share(p) }).collect::<Vec<_>>().join(" | ")
}

/// A cell's agreement with its own operator, pooled over its runs ("-" without one), and over
/// how many of them where not every run has it; then on which arms lift, where every run has it.
fn own_agreement(cell: &str, rs: &[&RunResult]) -> String {
    let with = rs.iter().filter(|r| r.agreement.is_some()).count();
    let part = if with < rs.len() { format!(" ({with} of {} runs)", rs.len()) } else { String::new() };
    let Some(op) = agreement_op(cell) else { return "-".into() };
    let Some(whole) = pooled_agreement(rs, op) else { return "-".into() };
    let lift = pooled_lift_agreement(rs, op).map(|p| format!("; lifts {}", share(p))).unwrap_or_default();
    format!("{}{lift}{part}", share(whole))
}

fn fmt_dur(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}h{:02}m{:02}s", s / 3600, s % 3600 / 60, s % 60)
}

/// Run the reproduction (or with --report-only just the report). Returns the number of failed
/// runs.
pub fn reproduce(a: &ReproduceArgs, root: &Path, stop: &AtomicBool, cmdline: &str) -> Result<usize> {
    let names: Vec<String> = match &a.cells {
        None => all_cells().into_iter().map(String::from).collect(),
        Some(c) => c.split(',').map(|x| x.trim().to_string()).collect(),
    };
    let mut cells = Vec::new();
    for c in &names {
        let cell: Cell = c.parse().map_err(|e| anyhow!("--cells: {e}"))?;
        behaviour::expected(&cell.to_string()).map_err(|e| anyhow!("--cells: {e}"))?;
        cells.push(cell);
    }
    let seeds = parse_seeds(&a.seeds)?;
    anyhow::ensure!(a.episodes >= 1 && a.eval_episodes >= 1, "--episodes and --eval-episodes must be at least 1");
    anyhow::ensure!(a.tag.chars().all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '_') && !a.tag.is_empty(), "--tag {:?}: use letters, digits, . _", a.tag);
    a.slurm.check()?;
    let slurm = a.slurm.launcher == crate::slurm::Launcher::Slurm;
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    let discovery = a.discovery.as_deref().map(str::parse::<qvec_msgs::discovery::DiscoveryRange>).transpose().map_err(|e| anyhow!("--discovery: {e}"))?;
    anyhow::ensure!(
        !slurm || matches!(discovery, None | Some(qvec_msgs::discovery::DiscoveryRange::Localhost)),
        "--discovery {}: with --launcher slurm every run stays on its task's host (DDS domains are unique per host only)",
        a.discovery.as_deref().unwrap_or("")
    );
    anyhow::ensure!(!slurm || a.jobs.is_none(), "--jobs {jobs}: with --launcher slurm, Slurm decides how many runs run at once (--max-running N limits it)");
    anyhow::ensure!(slurm || a.domain_base as usize + jobs - 1 <= 232, "--domain-base {} + --jobs {jobs}: DDS domains end at 232", a.domain_base);
    let l = Layout::new(a, root);
    let out = l.out.clone();
    std::fs::create_dir_all(out.join("results/runs"))?;
    let started = Instant::now();
    // The checkout that built the runs, taken now: a commit made while they run is not theirs.
    let commit = crate::manifest::Versions::current(root).git_commit;
    let fingerprint = crate::fingerprint::current()?;
    if a.report_only {
        write_report(&l, a, Ran::Slots(jobs), (started, &commit), cmdline)?;
        return Ok(0);
    }
    let Queued { runs: queue, done_before, outdated: outdated_runs } = queue_runs(&l, a, &cells, &seeds, &fingerprint.digest)?;
    let total = cells.len() * seeds.len();
    let runs = format!("{} cell(s) x {} seed(s) ({}): {total} runs", cells.len(), seeds.len(), spell_seeds(&seeds));
    let (done, failed, ran) = if slurm {
        eprintln!(
            "qvec reproduce: {runs} ({done_before} done before), {} to go on Slurm, {outdated_runs} of them outdated, {} episodes each; results in {}",
            queue.len(),
            a.episodes,
            out.join("results.md").display()
        );
        let o = crate::slurm::launch(&l, a, Vec::from(queue), stop)?;
        if o.submitted_only {
            // --no-wait: the tasks write the results; the same command again waits and reports.
            return Ok(0);
        }
        (o.done, o.failed, Ran::Slurm(o.arrays))
    } else {
        eprintln!(
            "qvec reproduce: {runs} ({done_before} done before), {} to go, {outdated_runs} of them outdated, {jobs} in parallel, {} episodes each; results in {}",
            queue.len(),
            a.episodes,
            out.join("results.md").display()
        );
        let (done, failed) = run_slots(&l, a, queue, jobs, total, done_before, stop);
        (done, failed, Ran::Slots(jobs))
    };
    if !stop.load(Ordering::Relaxed) {
        let selected: Vec<(String, u64)> = cells.iter().flat_map(|c| seeds.iter().map(move |&s| (c.to_string(), s))).collect();
        fill_agreement(&l, &selected, jobs, stop)?;
    }
    write_report(&l, a, ran, (started, &commit), cmdline)?;
    if stop.load(Ordering::Relaxed) {
        eprintln!("qvec reproduce: interrupted; {}/{total} runs done. Run the same command again to resume.", done_before + done);
        return Ok(failed.len());
    }
    let results = load_results(&l)?;
    let passed = results.iter().filter(|r| r.report.pass == Some(true)).count();
    eprintln!(
        "qvec reproduce: {}/{total} runs done, {} failed{}; {passed} pass the expected behaviour; see {}",
        done_before + done,
        failed.len(),
        if failed.is_empty() { String::new() } else { format!(" ({})", failed.join(" ")) },
        out.join("results.md").display()
    );
    Ok(failed.len())
}

/// What [`queue_runs`] found: the runs to make, in order, the runs done before, and how many
/// of the queued ones were outdated.
#[derive(Debug, PartialEq)]
struct Queued {
    runs: VecDeque<(Cell, u64)>,
    done_before: usize,
    outdated: usize,
}

/// The runs of `cells` x `seeds` to make ([`outdated`] against the build of fingerprint
/// `current`). A run without a result is queued (a stopped one resumes unless other numerics
/// started it); an outdated one is queued from scratch, its result and evaluation bag kept (the
/// page marks them) until the new run starts; `--redo` queues every one from scratch.
fn queue_runs(l: &Layout, a: &ReproduceArgs, cells: &[Cell], seeds: &[u64], current: &str) -> Result<Queued> {
    let (mut queue, mut done_before, mut outdated_runs) = (VecDeque::new(), 0, 0);
    let bag = |name: &str, suffix: &str| l.root.join("bags").join(format!("{name}{suffix}.mcap"));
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

/// How the runs of an invocation ran: in local slots, or as Slurm job arrays (their ids).
pub(crate) enum Ran {
    Slots(usize),
    Slurm(Vec<String>),
}

/// A run's result, written whole or not at all (a temporary file renamed into place): a run
/// stopped or killed while writing it leaves no result that counts it as done.
pub(crate) fn write_result(l: &Layout, cell: Cell, seed: u64, r: &RunResult) -> Result<PathBuf> {
    let path = l.result(&cell.to_string(), seed);
    let tmp = path.with_extension(format!("json.tmp{}", std::process::id()));
    let text = serde_json::to_string_pretty(r).expect("serialises") + "\n";
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            anyhow!("cannot write {}: {e}", path.display())
        })?;
    Ok(path)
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

/// Runs `run_one` from a catch_unwind: a panic is this run's failure, not the caller's.
pub(crate) fn run_guarded(l: &Layout, a: &ReproduceArgs, cell: Cell, seed: u64, domain: u16, stop: &AtomicBool, state: &Mutex<String>) -> Result<RunResult> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_one(l, a, cell, seed, domain, stop, state)))
        .unwrap_or_else(|p| Err(anyhow!("panicked: {}", p.downcast_ref::<String>().map(String::as_str).or(p.downcast_ref::<&str>().copied()).unwrap_or("(no message)"))))
}

/// The local scheduler: `jobs` slots on this machine, slot k on DDS domain base + k. Returns the
/// runs done and the names of the failed ones.
fn run_slots(l: &Layout, a: &ReproduceArgs, queue: VecDeque<(Cell, u64)>, jobs: usize, total: usize, done_before: usize, stop: &AtomicBool) -> (usize, Vec<String>) {
    // Overall progress in training episodes (the runs' evaluations are short beside them).
    let progress = crate::progress::Progress::new("reproduce", "episodes", queue.len() as u64 * a.episodes, a.quiet);
    let progress = &progress;
    let queue = Arc::new(Mutex::new(queue));
    let finished = Arc::new(Mutex::new((0usize, Vec::<String>::new())));
    let states: Vec<Arc<Mutex<String>>> = (0..jobs).map(|_| Arc::new(Mutex::new(String::new()))).collect();
    let running: Vec<Arc<Mutex<Option<(Cell, u64)>>>> = (0..jobs).map(|_| Arc::new(Mutex::new(None))).collect();
    std::thread::scope(|scope| {
        for k in 0..jobs {
            let (queue, finished, state, slot) = (queue.clone(), finished.clone(), states[k].clone(), running[k].clone());
            scope.spawn(move || loop {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let Some((cell, seed)) = queue.lock().unwrap().pop_front() else { return };
                *slot.lock().unwrap() = Some((cell, seed));
                let name = l.name(&cell.to_string(), seed);
                // The slot must be freed whatever happens, or the progress loop below waits on it for ever.
                match run_guarded(l, a, cell, seed, a.domain_base + k as u16, stop, &state) {
                    Ok(r) => match write_result(l, cell, seed, &r) {
                        Ok(_) => {
                            progress.println(&format!("qvec reproduce: {}", verdict_line(&r)));
                            finished.lock().unwrap().0 += 1;
                        }
                        // The run's result is what counts it as done: without it, it failed.
                        Err(e) => {
                            progress.println(&format!("qvec reproduce: {name} failed: {e:#}"));
                            finished.lock().unwrap().1.push(name);
                        }
                    },
                    Err(e) if stop.load(Ordering::Relaxed) => progress.println(&format!("qvec reproduce: {name} stopped ({e:#}); it resumes on the next call")),
                    Err(e) => {
                        progress.println(&format!("qvec reproduce: {name} failed: {e:#}"));
                        finished.lock().unwrap().1.push(name);
                    }
                }
                *slot.lock().unwrap() = None;
            });
        }
        // Progress: per slot, the run and its phase; overall rate and ETA from the episodes done.
        loop {
            let mut played = 0u64;
            let busy: Vec<String> = running
                .iter()
                .zip(&states)
                .filter_map(|(slot, st)| {
                    let (c, s) = (*slot.lock().unwrap())?;
                    let phase = st.lock().unwrap().clone();
                    let e = csv_rows(&l.run_dir(&l.name(&c.to_string(), s)).join("returns.csv")) as u64;
                    played += if phase == "eval" { a.episodes } else { e.min(a.episodes) };
                    Some(if phase == "eval" { format!("{c} s{s} eval") } else { format!("{c} s{s} ep {e}/{}", a.episodes) })
                })
                .collect();
            let (done, failed) = { let f = finished.lock().unwrap(); (f.0, f.1.len()) };
            let left = queue.lock().unwrap().len() + busy.len();
            // Stopped (SIGINT, SIGTERM): the slots take no more runs, so the queue stays as it is.
            if busy.is_empty() && (left == 0 || stop.load(Ordering::Relaxed)) {
                break;
            }
            progress.set_position((done + failed) as u64 * a.episodes + played);
            progress.set_message(format!("runs {}/{total} done (failed {failed}) | running: {}", done_before + done, if busy.is_empty() { "none".into() } else { busy.join(", ") }));
            std::thread::sleep(Duration::from_millis(500));
        }
        progress.finish();
    });
    let f = finished.lock().unwrap();
    (f.0, f.1.clone())
}

fn read_result(path: &Path) -> Result<RunResult> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str::<RunResult>(&text).with_context(|| format!("{}: not a run result (from an older reproduction? rerun it)", path.display()))
}

pub(crate) fn load_results(l: &Layout) -> Result<Vec<RunResult>> {
    let mut v = Vec::new();
    let suffix = format!("-e{}.json", l.episodes);
    for e in std::fs::read_dir(l.out.join("results/runs"))?.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with(&format!("{}-", l.tag)) && n.ends_with(&suffix) {
            v.push(read_result(&e.path())?);
        }
    }
    v.sort_by(|a, b| (a.cell(), a.seed).cmp(&(b.cell(), b.seed)));
    Ok(v)
}

/// OUT/results.md from the per-run results: the summary table, per-cell tables and return
/// plots, the hyper-parameters, the scene, wall time and machine, the command.
/// The files of one cell's figures on the results page.
struct EpisodeFigures {
    episode: u64,
    episodes: usize,
    frames: PathBuf,
    animation: PathBuf,
    sheet: PathBuf,
    /// The wide view's last frame (the `front` camera: the arms whole).
    wide_last: PathBuf,
    side_last: PathBuf,
    /// The camera of `side_last`.
    view: &'static str,
    course: PathBuf,
}

/// The camera of the results page's frames and animations: the pot and the grippers, where a
/// lift shows at a glance (the MJCF's `close`).
const PAGE_CAMERA: &str = "close";

/// Renders the first evaluation episode of run `r` (close camera: animation, key frames, first
/// and last frame side by side; the front and the side camera: last frame) and plots the course
/// of its evaluation episodes, into OUT/results/frames/TAG-CELL/.
fn episode_figures(l: &Layout, cell: &str, r: &RunResult) -> Result<EpisodeFigures> {
    let bag = qvec_bag::Bag::open(&l.root.join(&r.source))?;
    let dir = l.out.join("results/frames").join(format!("{}-{cell}", l.tag));
    let o = crate::render::RenderOptions {
        episode: None,
        cameras: vec![PAGE_CAMERA.into()],
        width: 320,
        height: 240,
        every: 2,
        fps: 4.0,
        out: dir.clone(),
        png_frames: false,
    };
    // One re-simulation serves the close camera's frames and the other views' last frames.
    let (cfg, episode, qpos) = crate::render::episode_qpos(&bag, None)?;
    let front = crate::render::render_episode(&cfg, episode, &qpos, &o, &crate::progress::Progress::hidden())?.remove(0);
    let frames = dir.join(format!("ep{episode}-{PAGE_CAMERA}-first-last.png"));
    crate::render::side_by_side(&image::open(&front.first)?.to_rgb8(), &image::open(&front.last)?.to_rgb8()).save(&frames)?;
    // The last frame from a second camera: the side for two arms, from above for more (where
    // the side camera hides an arm behind the pot).
    let view = if cfg.arms > 2 { "top" } else { "side" };
    let side_last = dir.join(format!("ep{episode}-{view}-last.png"));
    let last = &qpos.last().ok_or_else(|| anyhow!("{}: an empty episode", r.source))?.1;
    crate::render::SceneRenderer::new(&cfg, view, o.width, o.height)?.render(last)?.save(&side_last)?;
    let wide_last = dir.join(format!("ep{episode}-front-last.png"));
    crate::render::SceneRenderer::new(&cfg, "front", o.width, o.height)?.render(last)?.save(&wide_last)?;
    let courses = crate::plot::courses_of_bag(&bag)?;
    let course = dir.join("episodes.png");
    crate::plot::plot_episodes(&courses, &format!("{cell} seed {}: {} evaluation episodes", r.seed, courses.len()), &course, (800, 600))?;
    Ok(EpisodeFigures {
        episode: front.episode,
        episodes: courses.len(),
        frames,
        animation: front.animation,
        sheet: front.sheet,
        wide_last,
        side_last,
        view,
        course,
    })
}

/// How, where and at which commit the runs of a results page were made.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Invocation {
    command: String,
    jobs: usize,
    /// The Slurm job arrays that ran the runs (absent: local slots, `jobs` of them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    slurm_arrays: Vec<String>,
    wall_s: f64,
    finished_utc: String,
    machine: String,
    load: String,
    commit: String,
}

impl Invocation {
    fn now(commit: &str, ran: &Ran, wall_s: f64, command: &str) -> Self {
        let (jobs, slurm_arrays) = match ran {
            Ran::Slots(n) => (*n, Vec::new()),
            Ran::Slurm(ids) => (0, ids.clone()),
        };
        let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| t.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())).unwrap_or_default();
        let mem_gb = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| t.lines().next().and_then(|l| l.split_whitespace().nth(1)).and_then(|kb| kb.parse::<f64>().ok())).map(|kb| kb / 1e6).unwrap_or(0.0);
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        Self {
            command: command.to_string(),
            jobs,
            slurm_arrays,
            wall_s,
            finished_utc: crate::manifest::utc_now(),
            machine: format!("{cores} cores ({cpu}), {mem_gb:.0} GB RAM, {}", std::fs::read_to_string("/proc/sys/kernel/osrelease").map(|r| format!("Linux {}", r.trim())).unwrap_or_default()),
            load: crate::manifest::load_average(),
            commit: commit.to_string(),
        }
    }
}

/// An operator agreement section: per cell, pooled over its seeds and evaluation episodes,
/// the share of visited states where the learned joint action was each operator's choice on
/// the true one-step game; the cell's own operator in bold. The two-arm section says what is
/// measured; a section for more arms refers to it.
fn write_agreement(md: &mut String, results: &[RunResult], cells: &[&str], arms: usize) {
    let ops: Vec<&str> = qvec_core::Operator::ALL.iter().map(|o| o.name()).collect();
    let joint_actions = qvec_scene::ARM_ACTIONS.len().pow(arms as u32);
    if arms == 2 {
        let _ = writeln!(
            md,
            "## Operator agreement\n\n`qvec_tools::agreement` (`qvec agreement BAG`): at every state a greedy evaluation episode \
             visited, the true one-step game r^i(s, a) of all {joint_actions} joint actions, simulated from that state's full MuJoCo state, and \
             whether the joint action the agents took there is among each operator's choices on it (ties within {} reward). Pooled \
             over a cell's seeds and evaluation episodes; the cell's own operator in bold (the independent learners apply none). The \
             learned Q^i(s, a) = r^i + gamma V^i(s') also values the next state (gamma: see the hyper-parameters below), so an \
             operator on the learned game may rightly differ from the one-step game where the joint actions lead to states of \
             different value: agreement measures how much of the policy the immediate game explains, not a pass mark.\n",
            crate::agreement::TIE_TOLERANCE,
        );
        let _ = writeln!(
            md,
            "NashConv (`qvec_core::strategies::nash_conv`): at every visited state, what the arms together could gain by each \
             deviating alone from the cell's choice (its joint action, or a distribution operator's distribution), on the learned \
             game (the recorded acting Q-values, the choice recomputed from them as the agents made it) and on the true one-step \
             game; the mean over the states, in reward units. Zero on the learned game for an equilibrium operator.\n"
        );
    } else {
        let _ = writeln!(
            md,
            "## Operator agreement ({arms} arms)\n\nAs for two arms (Operator agreement, above), on the true one-step game of all \
             {joint_actions} joint actions at every visited state; NashConv likewise, summed over the {arms} arms' deviations.\n"
        );
    }
    let _ = writeln!(md, "| cell | runs | states | {} | NashConv learned | NashConv true |", ops.join(" | "));
    let _ = writeln!(md, "|---|---|---|{}---|---|", "---|".repeat(ops.len()));
    for &cell in cells {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell && r.agreement.is_some()).collect();
        if rs.is_empty() {
            continue;
        }
        let whole: Vec<(usize, usize)> = ops.iter().map(|op| pooled_agreement(&rs, op).expect("runs with agreement")).collect();
        let rates = rate_cells(cell, &ops, &whole);
        let states: usize = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| a.states).sum();
        // State-weighted over the runs, where every run has it.
        let pooled = |f: fn(&Agreement) -> Option<f64>| -> String {
            let parts: Option<Vec<(f64, usize)>> = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| f(a).map(|x| (x, a.states))).collect();
            parts.map(|p| format!("{:.3}", p.iter().map(|(x, n)| x * *n as f64).sum::<f64>() / states.max(1) as f64)).unwrap_or_else(|| "-".into())
        };
        let _ = writeln!(
            md,
            "| {cell} | {} | {states} | {} | {} | {} |",
            rs.len(),
            rates,
            pooled(|a| a.nash_conv_learned),
            pooled(|a| a.nash_conv_true)
        );
    }
    md.push('\n');
    write_lift_agreement(md, results, cells, &ops);
}

/// The agreement on the lift components alone, for the cells whose every run has it.
fn write_lift_agreement(md: &mut String, results: &[RunResult], cells: &[&str], ops: &[&str]) {
    let rows: Vec<(&str, Vec<&RunResult>, Vec<(usize, usize)>)> = cells
        .iter()
        .filter_map(|&cell| {
            let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell && r.agreement.is_some()).collect();
            let pooled = ops.iter().map(|op| pooled_lift_agreement(&rs, op)).collect::<Option<Vec<_>>>()?;
            Some((cell, rs, pooled))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "On which arms lift (`qvec_scene::lifts`): the same states, a match where the arms that elevated joint 2 are exactly \
         those of one of the operator's choices, whatever the elbows did. A holding arm's elbow move changes its reward by more \
         than the tie tolerance, so the whole joint action above also asks whether the holding arms moved their elbows as the \
         one-step game prefers; this asks only whether the arms the operator would lift lifted.\n"
    );
    let _ = writeln!(md, "| cell | runs | states | {} |", ops.iter().map(|op| format!("{op} (lifts)")).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(md, "|---|---|---|{}", "---|".repeat(ops.len()));
    for (cell, rs, pooled) in rows {
        let states: usize = rs.iter().filter_map(|r| r.agreement.as_ref()).map(|a| a.states).sum();
        let _ = writeln!(md, "| {cell} | {} | {states} | {} |", rs.len(), rate_cells(cell, ops, &pooled));
    }
    md.push('\n');
}

/// A cell's summary over its runs, as the results tables show it.
struct Summary {
    /// "s0: left 5/5 ✓, s1: ..." (no mark for a cell without an expectation).
    observed: String,
    /// "k/n" and its Wilson interval; "-" without an expectation.
    success: String,
    interval: String,
    dropped: usize,
    /// Means over the runs.
    height: f64,
    tilt: f64,
    returns: Vec<f64>,
}

/// The finished runs that are outdated ([`outdated`]: made by other numerics, or with other
/// settings than their cell has now), by run name; the page marks them until they are rerun.
struct Outdated(std::collections::BTreeMap<String, Stale>);

impl Outdated {
    fn of(l: &Layout, a: &ReproduceArgs, results: &[RunResult], current: &str) -> Outdated {
        let mut m = std::collections::BTreeMap::new();
        for r in results {
            match outdated(l, a, cell_of(r.cell()), r, current) {
                Ok(d) if !d.is_current() => {
                    m.insert(r.name.clone(), d);
                }
                Ok(_) => {}
                Err(e) => eprintln!("qvec reproduce: {}: cannot tell whether it was made with the current settings: {e:#}", r.name),
            }
        }
        Outdated(m)
    }

    /// The page's and the log's count: "N of M results are outdated (K made by other numerics)".
    fn summary(&self, results: usize) -> String {
        let numerics = self.0.values().filter(|s| s.numerics.is_some()).count();
        format!("{} of {results} results are outdated ({numerics} made by other numerics)", self.0.len())
    }
}

impl Summary {
    fn of(rs: &[&RunResult], arms: usize, baseline: bool, old: &Outdated) -> Summary {
        let passed = rs.iter().filter(|r| r.report.pass == Some(true)).count();
        let (success, interval) = if baseline {
            ("-".to_string(), "-".to_string())
        } else {
            let (lo, hi) = wilson(passed, rs.len());
            (format!("{passed}/{}", rs.len()), format!("{lo:.2}-{hi:.2}"))
        };
        let n = rs.len() as f64;
        let mean = |f: &dyn Fn(&RunResult) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
        let mark = |r: &RunResult| match r.report.pass {
            Some(true) => " ✓",
            Some(false) => " ✗",
            None => "",
        };
        Summary {
            observed: rs
                .iter()
                .map(|r| format!("s{}: {} {}{}{}", r.seed, r.report.label, r.report.share, mark(r), if old.0.contains_key(&r.name) { " †" } else { "" }))
                .collect::<Vec<_>>()
                .join(", "),
            success,
            interval,
            dropped: rs.iter().map(|r| r.report.dropped_episodes).sum(),
            height: mean(&|r| r.report.final_pot_height_m),
            tilt: mean(&|r| r.report.final_tilt_deg),
            returns: (0..arms).map(|i| mean(&|r| r.report.returns.get(i).copied().unwrap_or(f64::NAN))).collect(),
        }
    }
}

/// The returns' column header(s) of a table row: one column per arm for two (left, right), one
/// column of them all for more.
fn returns_header(arms: usize) -> String {
    if arms == 2 {
        "return left | return right".into()
    } else {
        format!("returns ({})", qvec_scene::arm_names(arms).join(", "))
    }
}

/// Mean returns per arm as [`returns_header`]'s cells.
fn returns_cells(returns: &[f64]) -> String {
    let v: Vec<String> = returns.iter().map(|x| format!("{x:.0}")).collect();
    if v.len() == 2 { v.join(" | ") } else { v.join(", ") }
}

/// A preset's cost vector as the tables show it: "(0,-5,-5)".
fn costs_of(preset: &str) -> String {
    let c = qvec_scene::SceneConfig::preset(preset).map(|c| c.costs).unwrap_or_default();
    format!("({})", c.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(","))
}

/// The three-arm section (issue 26): its own summary and cells, where any was run.
fn write_three_arms(md: &mut String, l: &Layout, results: &[RunResult], old: &Outdated) -> Result<()> {
    let cells = three_arm_cells();
    if !results.iter().any(|r| cells.contains(&r.cell())) {
        return Ok(());
    }
    let _ = writeln!(
        md,
        "# Three arms (issue 26)\n\nThree UR5e arms around one pot (`assets/three_arm_lift.xml`), one agent each, 64 joint actions; \
         the scene, the cost presets, the probed one-step games and every cell's expected behaviour are in docs/three-arms.md, \
         written there before these runs. Classes as above for n arms (`qvec_scene::behaviour`): the arms that lifted, in phases \
         (`+` joins arms that lifted together, `_then_` a later phase that started once every arm of the one before had mostly \
         finished), \"all\" for all three together with the pot high and level, \"dropped\" as above. Success rule: \
         `qvec_scene::behaviour::THREE_ARMS`. Operator agreement: the share of visited states where the joint action taken \
         was the cell's operator's choice on the true one-step game, and after \"lifts\" where the arms that lifted were those \
         of one of its choices (both below).\n"
    );
    let _ = writeln!(md, "| cell | c | operator | expected | observed per seed (share of episodes) | success | 95 % interval | operator agreement | dropped episodes | final pot height (m) | final tilt (deg) | {} |", returns_header(3));
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for cell in &cells {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == *cell).collect();
        let (exp, method) = (behaviour::expected(cell)?.0, cell_of(cell).method);
        let costs = costs_of(cell_of(cell).preset);
        if rs.is_empty() {
            let _ = writeln!(md, "| {cell} | {costs} | {method} | {exp} | not run | - | - | - | - | - | - | - |");
            continue;
        }
        let row = Summary::of(&rs, cell_of(cell).arms(), false, old);
        let _ = writeln!(
            md,
            "| {cell} | {costs} | {method} | {exp} | {} | {} | {} | {} | {} | {:.3} | {:.1} | {} |",
            row.observed,
            row.success,
            row.interval,
            own_agreement(cell, &rs),
            row.dropped,
            row.height,
            row.tilt,
            returns_cells(&row.returns)
        );
    }
    md.push('\n');
    if results.iter().any(|r| cells.contains(&r.cell()) && r.agreement.is_some()) {
        write_agreement(md, results, &cells, 3);
    }
    for cell in &cells {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == *cell).collect();
        if !rs.is_empty() {
            write_cell(md, l, cell, &rs, old)?;
        }
    }
    Ok(())
}

/// A cell's section: per-seed table, training returns, one evaluation episode drawn.
fn write_cell(md: &mut String, l: &Layout, cell: &str, rs: &[&RunResult], old: &Outdated) -> Result<()> {
    let arms = cell_of(cell).arms();
    let names = qvec_scene::arm_names(arms).join(", ");
    let _ = writeln!(md, "## {cell}\n\nExpected: {}.\n", behaviour::expected(cell)?.0);
    let _ = writeln!(md, "| seed | behaviour | share | episodes | pass | dropped | final pot height (m) | final tilt (deg) | max tilt (deg) | {} | max joint-2 travel (rad) | lift start step ({names}) | train wall | eval wall |", returns_header(arms));
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|{}---|---|---|---|", if arms == 2 { "---|---|" } else { "---|" });
    for r in rs {
        let p = &r.report;
        let dropped = if p.dropped.is_empty() {
            "0".to_string()
        } else {
            format!("{}: {}", p.dropped.len(), p.dropped.iter().map(|d| format!("ep {} {}", d.episode, d.why)).collect::<Vec<_>>().join("; "))
        };
        let step = |s: Option<usize>| s.map(|x| x.to_string()).unwrap_or_else(|| "-".into());
        let _ = writeln!(
            md,
            "| {}{} | {} | {} | {} | {} | {dropped} | {:.3} | {:.1} | {:.1} | {} | {} | {} | {:.0} s | {:.0} s |",
            r.seed,
            if old.0.contains_key(&r.name) { " †" } else { "" },
            p.label,
            p.share,
            p.per_episode.join(" "),
            match p.pass {
                Some(true) => "yes",
                Some(false) => "no",
                None => "-",
            },
            p.final_pot_height_m,
            p.final_tilt_deg,
            p.max_tilt_deg,
            returns_cells(&p.returns),
            p.max_j2_travel.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", "),
            p.lift_start_step.iter().map(|&x| step(x)).collect::<Vec<_>>().join(", "),
            r.train_wall_s,
            r.eval_wall_s
        );
    }
    md.push('\n');
    let differ: Vec<String> = rs.iter().filter_map(|r| old.0.get(&r.name).map(|d| format!("seed {} ({})", r.seed, d.reasons().join("; ")))).collect();
    if !differ.is_empty() {
        let _ = writeln!(
            md,
            "**Outdated** (marked † above): made by other numerics (another numerics fingerprint than this code's, or none) or \
             with other settings than the cell has now, recorded -> now; `qvec reproduce` runs them again: {}.\n",
            differ.join(", ")
        );
    }
    // The runs whose folders are on this machine: a cell run in parts on several machines (or
    // sessions) is plotted from what is here, and the title names those seeds.
    let here: Vec<&RunResult> = rs.iter().copied().filter(|r| l.run_dir(&r.name).join("returns.csv").exists()).collect();
    let runs: Vec<PathBuf> = here.iter().map(|r| l.run_dir(&r.name)).collect();
    let seeds_here = here.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ");
    let png = l.out.join("results").join(format!("{}-{cell}-e{}.png", l.tag, l.episodes));
    let smooth = if l.episodes < 10 { 1 } else { 10 };
    let plotted = if runs.is_empty() && png.exists() {
        // A page rebuilt where the runs' folders are not (a fresh clone): the plot that was
        // drawn from them stays.
        Ok(vec![png.clone()])
    } else if runs.is_empty() {
        Err(anyhow!("no runs/ folders of these runs on this machine"))
    } else {
        let args = crate::plot::PlotArgs {
            inputs: runs.iter().map(|d| d.join("returns.csv")).collect(),
            out: png.clone(),
            title: Some(format!("{cell}: training returns, {} seed(s) ({seeds_here}), mean and band", runs.len())),
            smooth,
            size: "900,520".into(),
        };
        crate::plot::plot(&args)
    };
    match plotted {
        Ok(_) => {
            let _ = writeln!(md, "![training returns {cell}]({})\n", png.strip_prefix(&l.out).unwrap_or(&png).display());
            let colours = if arms == 2 { "left arm orange, right arm green" } else { "agent (arm) 0 orange, 1 green, 2 red" };
            let _ = writeln!(md, "Training returns per episode over the seeds (moving average of {smooth}): {colours}, total blue.\n");
        }
        Err(e) => {
            let _ = writeln!(md, "Plot not drawn: {e:#}\n");
        }
    }
    // What the behaviour looks like: one evaluation episode of the first seed that passed
    // (else the first), drawn from its bag, and the course of all its evaluation episodes.
    if let Some(r) = rs.iter().find(|r| r.report.pass == Some(true)).or(rs.first()) {
        match episode_figures(l, cell, r) {
            Ok(f) => {
                let rel = |p: &Path| p.strip_prefix(&l.out).unwrap_or(p).display().to_string();
                let _ = writeln!(
                    md,
                    "Seed {}, evaluation episode {} (`{}`, class {}): first and last frame from the close camera on the pot and the grippers ([animation]({}), [key frames]({}), [wide view, last frame]({}), [{} view, last frame]({})), and the course of its {} evaluation episodes.\n",
                    r.seed,
                    f.episode,
                    r.source,
                    r.report.per_episode.first().map(String::as_str).unwrap_or("?"),
                    rel(&f.animation),
                    rel(&f.sheet),
                    rel(&f.wide_last),
                    f.view,
                    rel(&f.side_last),
                    f.episodes
                );
                let _ = writeln!(md, "![first and last frame {cell}]({})\n", rel(&f.frames));
                let _ = writeln!(md, "![evaluation episodes {cell}: pot height, tilt, joint-2 travel]({})\n", rel(&f.course));
            }
            Err(e) => {
                let _ = writeln!(md, "Frames not drawn: {e:#}\n");
            }
        }
    }
    Ok(())
}

fn write_report(l: &Layout, a: &ReproduceArgs, ran: Ran, (started, commit): (Instant, &str), cmdline: &str) -> Result<()> {
    let results = load_results(l)?;
    let fingerprint = crate::fingerprint::current()?;
    let old = Outdated::of(l, a, &results, &fingerprint.digest);
    let mut md = String::new();
    let th = behaviour::Thresholds::default();
    let _ = writeln!(md, "# Reproduction of the paper's section IV\n");
    let _ = writeln!(
        md,
        "Generated by `qvec reproduce` (`launch_scripts/reproduce.sh`) on {} from the per-run results in `{}`; do not edit by hand. \
         Runs: `runs/{tag}-CELL-sSEED-e{e}`, evaluation bags `bags/{tag}-CELL-sSEED-e{e}-eval.mcap`. Training: {e} episodes per \
         run; evaluation: {} greedy episode(s) per run, each from its own reset noise; a run's behaviour is the most frequent class \
         of its episodes, shown with its share (\"4/5\"). Behaviour classes and thresholds: `qvec_scene::behaviour` (outcome-aware: \
         an arm lifted when its joint-2 travel reached {} rad *and* its handle rose {} cm; \"both\" needs the pot {} cm up at the \
         end, never tilted past {} deg, both grasps held; one then the other: the later arm's lift starts after the earlier one \
         reached {} % of its travel; an episode whose pot was thrown (> {} cm in one step), fell ({} cm below its rest height), \
         tipped past {} deg or slipped out of a grasp (its grasp test failing for more than one control step in a row, or at the \
         end: `qvec_scene::grasp`, as the physics audit counts it) is \"dropped\" and never passes; every threshold as \
         `qvec_scene::behaviour::Thresholds::default()` has it: {}). Success rule: `qvec_scene::behaviour::EXPECTED` (`qvec expect`). Bar: 5 of 6 \
         seeds; the interval is the 95 % Wilson score interval of the success rate over the seeds run. The Table III cells (case 2 \
         costs on the `table3` scene preset, docs/reward-design.md section 5; bars 2 of 6 seeds \"left then right\" for Nash, 5 of 6 \
         \"left\" for Max): `qvec_scene::behaviour::TABLE_III`. Baselines (not \
         the paper's operators, no expected behaviour): `qvec_scene::behaviour::BASELINES` (welfare: argmax of the summed \
         Q-values, exchanged like the operators; independent: each agent learns Q over its own actions and exchanges nothing). \
         Additional strategies (not the paper's; docs/strategies.md): the correlated-equilibrium operators `ce_utilitarian`, \
         `ce_egalitarian` and the mixed Nash operator `nash_mixed`, expected to lift the left arm on case 2 where both probes of \
         the one-step games say so (`qvec_scene::behaviour::STRATEGIES`) and without an expectation on case 1, where they \
         disagree (`STRATEGIES_OPEN`).\n",
        crate::manifest::utc_now(),
        l.out.join("results/runs").strip_prefix(&l.root).unwrap_or(&l.out).display(),
        a.eval_episodes,
        th.lifted,
        th.handle_rise * 100.0,
        th.both_min_height * 100.0,
        th.both_max_tilt_deg,
        th.finished * 100.0,
        th.thrown_step * 100.0,
        th.fallen * 100.0,
        th.tipped_deg,
        toml::to_string(&th).map(|s| s.lines().map(|l| format!("`{l}`")).collect::<Vec<_>>().join(", ")).unwrap_or_default(),
        tag = l.tag,
        e = l.episodes
    );
    let _ = writeln!(
        md,
        "**{}**, marked † in the tables. This code's numerics fingerprint (`qvec fingerprint`) is `{}`: a result that records \
         another (made by code that computes other numbers) or none (made before fingerprints), or whose evaluation bag records \
         other settings than its cell has now, is outdated, and `qvec reproduce` of its cells runs it again.\n",
        old.summary(results.len()),
        fingerprint.short()
    );
    let _ = writeln!(md, "| cell | c | operator | expected | observed per seed (share of episodes) | success | 95 % interval | operator agreement | dropped episodes | final pot height (m) | final tilt (deg) | return left | return right |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    // Cells beyond the paper's six, where run: the Table III cells, then the baselines.
    let extra: Vec<&str> =
        table3_cells().into_iter().chain(baseline_cells()).chain(strategy_cells()).filter(|c| results.iter().any(|r| r.cell() == *c)).collect();
    for cell in all_cells().into_iter().chain(extra.iter().copied()) {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell).collect();
        let costs = match cell_of(cell).preset {
            "case1" => "(-5,-5)",
            "table3" => "(0,-5), table3 scene",
            _ => "(0,-5)",
        };
        let baseline = behaviour::is_baseline(cell);
        let exp = match (baseline, cell_of(cell).method) {
            (true, qvec_core::Method::QVector(op)) if op.is_mixed() => "(additional strategy; none)",
            (true, _) => "(baseline)",
            (false, _) => behaviour::expected(cell)?.0,
        };
        if rs.is_empty() {
            let _ = writeln!(md, "| {cell} | {costs} | {} | {exp} | not run | - | - | - | - | - | - | - | - |", cell_of(cell).method);
            continue;
        }
        let row = Summary::of(&rs, cell_of(cell).arms(), baseline, &old);
        let _ = writeln!(
            md,
            "| {cell} | {costs} | {} | {exp} | {} | {} | {} | {} | {} | {:.3} | {:.1} | {} |",
            cell_of(cell).method,
            row.observed,
            row.success,
            row.interval,
            own_agreement(cell, &rs),
            row.dropped,
            row.height,
            row.tilt,
            returns_cells(&row.returns)
        );
    }
    md.push('\n');
    let two_arm_cells: Vec<&str> = all_cells().into_iter().chain(extra.iter().copied()).collect();
    write_agreement(&mut md, &results, &two_arm_cells, 2);
    for cell in all_cells().into_iter().chain(extra.iter().copied()) {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.cell() == cell).collect();
        if !rs.is_empty() {
            write_cell(&mut md, l, cell, &rs, &old)?;
        }
    }
    write_three_arms(&mut md, l, &results, &old)?;
    if let Some(first) = results.first() {
        let _ = writeln!(md, "## Hyper-parameters\n");
        let _ = writeln!(
            md,
            "Agents (the effective `qvec_core::Config` of the runs, from the first run's manifest, or its config.toml for runs made before the manifest; `seed` and `method` (the operator, or the independent learner) are per run){}:\n",
            if a.sets.is_empty() { String::new() } else { format!("; overrides: `{}`", a.sets.join(" ")) }
        );
        let config = crate::manifest::RunManifest::read(&l.run_dir(&first.name).join(crate::manifest::FILE))
            .or_else(|_| {
                let bag = qvec_bag::Bag::open(&l.root.join(&first.source))?;
                crate::manifest::RunManifest::of_bag(&bag)?.ok_or_else(|| anyhow!("no manifest"))
            })
            .map(|m| m.config)
            // Runs made before the manifest existed keep the agents' config.toml.
            .or_else(|_| {
                let text = std::fs::read_to_string(l.run_dir(&first.name).join("config.toml"))?;
                qvec_core::Config::from_toml_str(&text).map_err(|e| anyhow!("{e}"))
            })
            .ok();
        md.push_str("```toml\n");
        match &config {
            Some(c) => {
                for line in c.to_toml_string().lines().filter(|l| !l.starts_with("seed =") && !l.starts_with("method =")) {
                    let _ = writeln!(md, "{line}");
                }
            }
            None => md.push_str("# (neither the run folder nor the evaluation bag of the first run is on this machine)\n"),
        }
        md.push_str("```\n\n");
        let _ = writeln!(md, "Scene (`qvec scene-config --costs case1`; case2 differs only in `costs = [0.0, -5.0]`, table3 (the Table III cells) is case2 with `weights.angle_sq = {}`, `weights.angle_sq_above = {}`; the torque limits are the MJCF motors' `ctrlrange`, 150 N m for joints 1-3 and 28 N m for the wrists):\n", qvec_scene::config::TABLE3_ANGLE_SQ, qvec_scene::config::TABLE3_ANGLE_SQ_ABOVE);
        let _ = writeln!(md, "```toml\n{}```\n", toml::to_string(&qvec_scene::SceneConfig::preset("case1")?)?);
        let wall: f64 = results.iter().map(|r| r.train_wall_s + r.eval_wall_s).sum();
        // The invocations that ran the runs are kept beside the per-run results (appended, one
        // per call that ran or completed runs), so that a page rebuilt with --report-only still
        // says how, where and at which commit they were made. An older record is one object.
        let record = l.out.join("results/invocation.json");
        let mut invs: Vec<Invocation> = std::fs::read_to_string(&record)
            .ok()
            .and_then(|t| serde_json::from_str::<Vec<Invocation>>(&t).ok().or_else(|| serde_json::from_str::<Invocation>(&t).ok().map(|i| vec![i])))
            .unwrap_or_default();
        if !a.report_only {
            invs.push(Invocation::now(commit, &ran, started.elapsed().as_secs_f64(), cmdline));
            std::fs::write(&record, serde_json::to_string_pretty(&invs)? + "\n").with_context(|| format!("cannot write {}", record.display()))?;
        }
        let _ = writeln!(md, "## Wall time and machine\n");
        let _ = writeln!(md, "- sum of the runs' train + eval wall times: {} ({} runs)", fmt_dur(wall), results.len());
        if invs.is_empty() {
            let _ = writeln!(md, "- the invocations that ran them left no record in `{}`", record.display());
        }
        for i in &invs {
            let _ = writeln!(
                md,
                "- `{}`: {} {}, finished {}; machine: {}, load average at the end {}; git commit {}",
                i.command,
                fmt_dur(i.wall_s),
                if i.slurm_arrays.is_empty() { format!("with --jobs {}", i.jobs) } else { format!("as Slurm job array(s) {} (each run's host in its result's `slurm`; the machine below is the submitting one)", i.slurm_arrays.join(", ")) },
                i.finished_utc,
                i.machine,
                i.load,
                i.commit
            );
        }
        if a.report_only {
            let _ = writeln!(md, "- this page rebuilt from the per-run results by `{cmdline}` at commit {}", crate::manifest::Versions::current(&l.root).git_commit);
        }
        let commands: Vec<&str> = if invs.is_empty() { vec![cmdline] } else { invs.iter().map(|i| i.command.as_str()).collect() };
        let cmdline = commands.join("\n");
        let _ = writeln!(md, "\n## Command\n\n```sh\n{cmdline}\n```");
    }
    let path = l.out.join("results.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("qvec reproduce: wrote {}; {}", path.display(), old.summary(results.len()));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{json_diff, numerics_diff, outdated, pool_lifts, queue_runs, read_result, wilson, write_result, Agreement, Layout, Outdated, Queued, ReproduceArgs, RunResult, Stale};
    use clap::Parser;

    fn args(extra: &[&str]) -> ReproduceArgs {
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            a: ReproduceArgs,
        }
        Cli::parse_from(std::iter::once("reproduce").chain(extra.iter().copied())).a
    }

    /// A fingerprint for these tests (none is computed: only the comparison is under test).
    fn fp(c: char) -> String {
        c.to_string().repeat(64)
    }

    /// A committed result, its evaluation bag replaced by one in `dir` whose manifest holds the
    /// settings its cell has now (the repository's nodes/config/arms.toml and scene presets).
    fn current_result(l: &Layout, dir: &std::path::Path) -> RunResult {
        current_result_and_manifest(l, dir).0
    }

    /// [`current_result`] and the manifest its bag holds.
    fn current_result_and_manifest(l: &Layout, dir: &std::path::Path) -> (RunResult, crate::manifest::RunManifest) {
        let mut r = read_result(&l.root.join("docs/results/runs/repro-case1-maximin-s0-e150.json")).unwrap();
        let mut m = crate::manifest::RunManifest::of_bag(&qvec_bag::Bag::open(&l.root.join(&r.source)).unwrap()).unwrap().unwrap();
        let net = super::NetArgs { dds: Default::default(), peer_timeout_ms: super::PEER_TIMEOUT_MS };
        (m.sim, _, m.config, _) = crate::run::sim_and_config(&super::train_args(l, &args(&[]), super::cell_of(r.cell()), r.seed, net), &l.root).unwrap();
        let bag = dir.join(format!("{}-eval.mcap", r.name));
        let mut w = qvec_bag::BagWriter::create(&bag, &Default::default()).unwrap();
        w.write_metadata(qvec_bag::RUN_METADATA, [(crate::manifest::BAG_KEY.to_string(), m.to_toml())].into()).unwrap();
        w.finish().unwrap();
        r.source = bag.display().to_string();
        (r, m)
    }

    /// Removes run folders under the repository's runs/ when dropped.
    struct RunDirs(Vec<std::path::PathBuf>);
    impl Drop for RunDirs {
        fn drop(&mut self) {
            self.0.iter().for_each(|d| drop(std::fs::remove_dir_all(d)));
        }
    }

    fn layout(out: &std::path::Path, tag: &str) -> Layout {
        Layout { root: crate::launch::repo_root().unwrap(), out: out.to_path_buf(), tag: tag.into(), episodes: 150 }
    }

    #[test]
    fn seeds_are_a_range_or_a_list_and_a_single_number_is_refused() {
        use super::{parse_seeds, spell_seeds};
        assert_eq!(parse_seeds("0-13").unwrap(), (0..14).collect::<Vec<u64>>());
        assert_eq!(parse_seeds("14-14").unwrap(), [14]);
        assert_eq!(parse_seeds("0, 4,7").unwrap(), [0, 4, 7]);
        let e = parse_seeds("14").unwrap_err().to_string();
        assert!(e.contains("--seeds 14: a single number is refused") && e.contains("--seeds 0-13 for the 14 seeds 0 to 13") && e.contains("--seeds 14-14 for seed 14 alone"), "{e}");
        let e = parse_seeds("0").unwrap_err().to_string();
        assert!(e.contains("write --seeds 0-0 for seed 0 alone"), "{e}");
        for (bad, says) in [("5-2", "the range is empty"), ("1,1", "seed 1 is listed twice"), ("a-b", "expected a range A-B"), ("1,x", "expected a range A-B")] {
            let e = parse_seeds(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
        assert_eq!((spell_seeds(&[0, 1, 2]), spell_seeds(&[3]), spell_seeds(&[0, 4, 7])), ("0-2".into(), "3".into(), "0,4,7".into()));
    }

    #[test]
    fn a_result_of_other_numerics_or_of_none_is_outdated() {
        assert_eq!(numerics_diff(Some(&fp('a')), &fp('a')), None);
        assert_eq!(numerics_diff(None, &fp('b')).as_deref(), Some("numerics fingerprint: none -> bbbbbbbbbbbb"));
        assert_eq!(numerics_diff(Some(&fp('a')), &fp('b')).as_deref(), Some("numerics fingerprint: aaaaaaaaaaaa -> bbbbbbbbbbbb"));
    }

    #[test]
    fn outdated_compares_the_numerics_and_the_settings() {
        let dir = tempfile::tempdir().unwrap();
        let l = layout(dir.path(), "repro");
        let r = current_result(&l, dir.path());
        let cell = super::cell_of(r.cell());
        let (a, other) = (args(&[]), args(&["--set", "gamma=0.6"]));
        let made = |fingerprint: Option<String>| RunResult { fingerprint, ..r.clone() };
        let now = fp('c');
        assert!(outdated(&l, &a, cell, &made(Some(now.clone())), &now).unwrap().is_current());
        let s = outdated(&l, &a, cell, &made(None), &now).unwrap();
        assert_eq!(s, Stale { numerics: Some("numerics fingerprint: none -> cccccccccccc".into()), settings: vec![] });
        assert_eq!(s.made(), "by other numerics");
        let s = outdated(&l, &a, cell, &made(Some(fp('d'))), &now).unwrap();
        assert_eq!(s.reasons(), ["numerics fingerprint: dddddddddddd -> cccccccccccc"]);
        // Settings changes stay outdated as they were, alone or beside the numerics.
        let s = outdated(&l, &other, cell, &made(Some(now.clone())), &now).unwrap();
        assert_eq!((s.numerics.as_deref(), s.settings.as_slice(), s.made()), (None, &["config.gamma: 0.5 -> 0.6".to_string()][..], "with other settings"));
        let s = outdated(&l, &other, cell, &made(None), &now).unwrap();
        assert_eq!(s.reasons().len(), 2, "{s:?}");
        assert_eq!(s.made(), "by other numerics and with other settings");
        // Without its bag the settings cannot be told: an error, unless the numerics already
        // make it outdated.
        let lost = RunResult { source: dir.path().join("gone.mcap").display().to_string(), ..made(Some(now.clone())) };
        assert!(outdated(&l, &a, cell, &lost, &now).is_err());
        let lost = RunResult { fingerprint: None, ..lost };
        assert_eq!(outdated(&l, &a, cell, &lost, &now).unwrap().reasons(), ["numerics fingerprint: none -> cccccccccccc"]);
    }

    #[test]
    fn the_page_counts_the_outdated_and_reproduce_runs_them_again() {
        let dir = tempfile::tempdir().unwrap();
        // A tag of its own: queue_runs removes the run folders and training bags of what it reruns.
        let tag = format!("fptest{}", std::process::id());
        let l = layout(dir.path(), &tag);
        std::fs::create_dir_all(dir.path().join("results/runs")).unwrap();
        let (r, m) = current_result_and_manifest(&l, dir.path());
        let cell = super::cell_of(r.cell());
        let now = fp('c');
        // Seed 0 current, seed 1 made before fingerprints; seeds 2 and 3 stopped, 2 started by
        // other numerics, 3 by this build's.
        for (seed, fingerprint) in [(0, Some(now.clone())), (1, None)] {
            write_result(&l, cell, seed, &RunResult { seed, name: l.name(r.cell(), seed), fingerprint, ..r.clone() }).unwrap();
        }
        let stopped = RunDirs([2, 3].map(|s| l.run_dir(&l.name(r.cell(), s))).to_vec());
        for (d, fingerprint) in stopped.0.iter().zip([fp('d'), now.clone()]) {
            std::fs::create_dir_all(d).unwrap();
            crate::manifest::RunManifest { fingerprint: Some(fingerprint), ..m.clone() }.write(&d.join(crate::manifest::FILE)).unwrap();
        }
        let a = args(&[]);
        let queued = queue_runs(&l, &a, &[cell], &[0, 1, 2, 3], &now).unwrap();
        assert_eq!(queued, Queued { runs: [(cell, 1), (cell, 2), (cell, 3)].into(), done_before: 1, outdated: 1 });
        assert_eq!(stopped.0.iter().map(|d| d.exists()).collect::<Vec<_>>(), [false, true], "only the run of other numerics starts afresh");
        let results = super::load_results(&l).unwrap();
        let old = Outdated::of(&l, &a, &results, &now);
        assert_eq!(old.0.keys().collect::<Vec<_>>(), [&l.name(r.cell(), 1)]);
        assert_eq!(old.summary(results.len()), "1 of 2 results are outdated (1 made by other numerics)");
        let old = Outdated::of(&l, &args(&["--set", "gamma=0.6"]), &results, &now);
        assert_eq!(old.summary(results.len()), "2 of 2 results are outdated (1 made by other numerics)");
    }

    #[test]
    fn lift_agreement_pools_only_where_every_run_has_it() {
        let run = |states: usize, lift: Option<usize>| Agreement {
            states,
            lift_matched: lift.map(|k| [("maximin".to_string(), k)].into_iter().collect()),
            ..Default::default()
        };
        let (a, b, old) = (run(100, Some(40)), run(300, Some(30)), run(200, None));
        assert_eq!(pool_lifts(&[&a, &b], "maximin"), Some((70, 400)));
        // An operator without a count matched in none of the states.
        assert_eq!(pool_lifts(&[&a, &b], "nash"), Some((0, 400)));
        assert_eq!(pool_lifts(&[&a, &old], "maximin"), None, "a run without lift counts leaves the cell without a pooled share");
        assert_eq!(pool_lifts(&[], "maximin"), None);
    }

    #[test]
    fn json_diff_names_every_differing_leaf() {
        let old = serde_json::json!({"scene": {"arms": 3, "costs": [0, -5], "friction": 1.0}, "gamma": 0.5});
        let new = serde_json::json!({"scene": {"arms": 3, "costs": [0, -4], "grip_force": 45.0}, "gamma": 0.5});
        let mut d = Vec::new();
        json_diff("sim", Some(&old), Some(&new), &mut d);
        assert_eq!(d, ["sim.scene.costs: [0,-5] -> [0,-4]", "sim.scene.friction: 1.0 -> unset", "sim.scene.grip_force: unset -> 45.0"]);
        d.clear();
        json_diff("sim", Some(&old), Some(&old), &mut d);
        assert!(d.is_empty(), "{d:?}");
    }

    #[test]
    fn wilson_intervals_match_the_formula() {
        // Reference values of the 95 % Wilson score interval (z = 1.96).
        for (k, n, lo, hi) in [(6, 6, 0.610, 1.0), (5, 6, 0.436, 0.970), (0, 6, 0.0, 0.390), (10, 10, 0.722, 1.0), (7, 10, 0.397, 0.892)] {
            let (l, h) = wilson(k, n);
            assert!((l - lo).abs() < 0.002 && (h - hi).abs() < 0.002, "{k}/{n}: {l:.3}-{h:.3}, expected {lo}-{hi}");
        }
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }
}
