//! `bench_nodes`: negotiation latency and training throughput of the node system against the
//! in-process runner, same game, config and seed.
//!
//! In-process: `qvec_core::runner::Runner` trains for the given episodes; steps/s is steps over
//! wall time. Nodes: mock_sim and one agent process per arm (the binaries beside this one) over
//! DDS on loopback; steps/s is the sim's steps over its wall time from the first step to the last
//! (process start-up and discovery excluded). Negotiation latency: per step and agent, from
//! publishing its own acting Q-values to holding every agent's. Step latency: at the sim, from
//! publishing a state to holding every agent's action (includes the agents' training exchange).
//!
//! `bench_nodes --suite` runs the mock (Table I, nodes/config/mock.toml) and MuJoCo case 1
//! (nodes/config/arms.toml) in each step order (`learn_before_acting`, `learn_during_physics`),
//! each in-process and over DDS side by side, and writes
//! `docs/bench/nodes.json` (steps/s of each, their ratio, latency percentiles, machine load,
//! commit). Before the cases it measures the yardstick of one delivery: the round trip of an
//! acting exchange's sample through our DDS path (`dds_pingpong`) beside Cyclone DDS's own
//! `ddsperf` ping/pong of the same size on loopback (`round_trip` in the JSON).
//!
//! Every case runs in `--rounds` alternating rounds of the two. Each round measures the parts
//! of a step alone and the limit they set on this machine's cores ([`limit`]), and accounts for
//! the node run's CPU per process and thread ([`cpu`]); docs/performance.md ("The use of the
//! cores") explains both.
//!
//! `bench_nodes --arms-scaling` runs the MuJoCo scene with 2, 3 and 4 arms the same way
//! (`docs/bench/arms_scaling.json`); `--scaling` the n-player matrix game for n = 2..6.

mod cpu;
mod limit;

use anyhow::Context;
use clap::Parser;
use qvec_args::{AgentArgs, ConfigArgs, GameSource, NodeCommand, RunArgs, SimReport};
use qvec_core::dqn::{Config, StepOrder};
use qvec_core::env::Environment;
use qvec_core::runner::Runner;
use qvec_tools::launch::{bin_dir, NodeOptions, NodeProc, NodeSpec, Placement, RunPaths, SIM_REPORT};
use qvec_tools::manifest::{RunManifest, Sim, Versions};
use qvec_tools::run::NodeDds;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(name = "bench_nodes", about = "Node system vs in-process runner: negotiation latency and throughput.")]
struct Args {
    #[arg(long, default_value = "table1")]
    game: String,
    #[arg(long, default_value_t = 200)]
    episodes: u64,
    /// Hyper-parameters (default: nodes/config/mock.toml of this checkout).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value_t = 45)]
    domain_id: u16,
    /// The single case on the MuJoCo scene with this preset (case1, case2, table3) instead of
    /// the mock's --game.
    #[arg(long)]
    mujoco: Option<String>,
    /// Skip the in-process reference (the node system alone).
    #[arg(long)]
    skip_inproc: bool,
    /// Keep the run folder (latency CSVs, logs) here instead of a temporary one.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The step order of the single case (default: the config's).
    #[arg(long)]
    step_order: Option<String>,
    /// Run the mock (table1) and MuJoCo case 1 in each step order, each in-process and over
    /// DDS, and write --json.
    #[arg(long)]
    suite: bool,
    /// MuJoCo episodes of --suite (its first 5 have no update: learning_starts 500).
    #[arg(long, default_value_t = 20)]
    mujoco_episodes: u64,
    /// Alternating rounds of each case (in-process, then nodes); the median round's ratio
    /// stands for the case (this machine's speed moves by a fifth from one minute to the next).
    #[arg(long, default_value_t = 3)]
    rounds: u32,
    /// Write the figures as JSON (with --suite default docs/bench/nodes.json, with --scaling
    /// docs/bench/scaling.json).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Scaling in the number of agents: an n-player public-goods game (2 actions each, 2^n joint
    /// actions) for n = 2, 3, 4, 6 and every operator, in-process and over DDS.
    #[arg(long)]
    scaling: bool,
    /// The cost of scale on the physics: MuJoCo with 2, 3 and 4 arms around the pot (every
    /// arm's elevation cost -5, case 1's generalisation; 16, 64 and 256 joint actions),
    /// --mujoco-episodes each, in-process and over DDS; writes --json (default
    /// docs/bench/arms_scaling.json).
    #[arg(long)]
    arms_scaling: bool,
    /// Only the yardstick of one delivery (also part of --suite): our round trip beside
    /// ddsperf's, same sample sizes; writes --json (default docs/bench/round_trip.json).
    #[arg(long)]
    round_trip: bool,
    /// During the node runs, one SCHED_IDLE spinning thread per core, so that no core of this
    /// machine goes idle (a measurement of what idle cores cost a node run; docs/performance.md).
    #[arg(long)]
    keep_warm: bool,
    /// Which cores the nodes may use (qvec train --placement).
    #[arg(long, value_enum, default_value_t = Placement::Shared)]
    placement: Placement,
    /// The agents' --training-part-floats (default: the agent's own).
    #[arg(long)]
    training_part_floats: Option<u32>,
    /// DDS Security keystore the single case's nodes join from (launch_scripts/keystore.sh).
    #[arg(long)]
    keystore: Option<PathBuf>,
    /// The cost of DDS Security: the mock (table1) and MuJoCo case 1, each in its config's step
    /// order, unsecured, secured without payload protection and secured with it (keystore.sh's
    /// default, ENCRYPT) in turn, twice, with fresh keystores; writes --json (default
    /// docs/bench/security.json).
    #[arg(long)]
    security: bool,
}

/// The n-player public-goods game: each agent keeps or gives; a gift costs the giver 2 and
/// adds 4/n to every agent's payoff (the 3-player version is the system tests' game).
fn public_goods(n: usize) -> String {
    let mut rows = Vec::new();
    for joint in 0..(1usize << n) {
        // Row-major, agent 0 most significant.
        let gives: Vec<usize> = (0..n).map(|i| (joint >> (n - 1 - i)) & 1).collect();
        let k: usize = gives.iter().sum();
        let r: Vec<String> = gives.iter().map(|&g| format!("{:.4}", 4.0 * k as f64 / n as f64 - 2.0 * g as f64)).collect();
        rows.push(format!("  [{}],", r.join(", ")));
    }
    format!("name = \"public_goods_{n}\"\nactions = {:?}\npayoffs = [\n{}\n]\n", vec![2; n], rows.join("\n"))
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn read_latencies(p: &std::path::Path, column: usize) -> Vec<u64> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(column)?.trim().parse().ok())
        .collect()
}

/// Percentiles of a latency sample, microseconds.
#[derive(Clone, Debug, Serialize)]
struct Latency {
    n: usize,
    p50_us: u64,
    p99_us: u64,
    p999_us: u64,
    max_us: u64,
    over_1ms: usize,
}

fn stats(name: &str, mut v: Vec<u64>) -> Latency {
    v.sort_unstable();
    let l = Latency {
        n: v.len(),
        p50_us: percentile(&v, 50.0),
        p99_us: percentile(&v, 99.0),
        p999_us: percentile(&v, 99.9),
        max_us: v.last().copied().unwrap_or(0),
        over_1ms: v.iter().filter(|&&x| x > 1000).count(),
    };
    println!(
        "{name:<34} n={:<6} p50={:>6} us  p99={:>6} us  p99.9={:>6} us  max={:>7} us  (>1 ms: {})",
        l.n, l.p50_us, l.p99_us, l.p999_us, l.max_us, l.over_1ms
    );
    l
}

/// One benchmark case: an environment and config, in-process and over DDS.
struct Case {
    name: String,
    /// Matrix game preset or file, or None for the MuJoCo scene.
    game: Option<String>,
    /// The MuJoCo scene (with `game` None).
    scene: Option<qvec_scene::SceneConfig>,
    config: PathBuf,
    /// Overrides the config's step order.
    step_order: Option<StepOrder>,
    episodes: u64,
    inproc: bool,
    agents: usize,
    /// DDS Security keystore the nodes join from (None: unsecured).
    keystore: Option<PathBuf>,
    /// The cores of the node processes.
    placement: Placement,
}

#[derive(Clone, Debug, Serialize)]
struct CaseResult {
    case: String,
    agents: usize,
    episodes: u64,
    steps: u64,
    operator: String,
    step_order: String,
    in_process_steps_per_s: Option<f64>,
    node_steps_per_s: f64,
    /// node / in-process, measured side by side in this invocation.
    ratio: Option<f64>,
    negotiation: Latency,
    sim_step: Latency,
    resends: u64,
    joint_actions_identical: Option<bool>,
    /// Nodes secured with DDS Security (keystore.sh's governance).
    secured: bool,
    /// The node processes' cores (--placement).
    placement: String,
    /// The governance's data_protection_kind (NONE, SIGN, ENCRYPT) when secured.
    payload_protection: Option<String>,
    /// The limit of the median round's parts (docs/performance.md).
    limit: Option<limit::Limit>,
    /// Every round: the steps/s above are the median round's (by ratio), the latencies
    /// pooled over all rounds.
    rounds: Vec<Round>,
}

/// One round of a case: the in-process reference, then the node run.
#[derive(Clone, Debug, Serialize)]
struct Round {
    load: String,
    in_process_steps_per_s: Option<f64>,
    node_steps_per_s: f64,
    ratio: Option<f64>,
    components: Option<limit::Components>,
    limit: Option<limit::Limit>,
    /// Per process and thread, over the node run's steps.
    cpu: Option<cpu::CpuAccount>,
    /// The sim's mean environment step in the node run (its physics beside the agents), us.
    sim_physics_us: f64,
    /// The sim's mean wait from publishing a state to holding every action, us.
    sim_wait_us: f64,
}

fn cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// The data_protection_kind of a keystore's governance (keystore.sh writes one for all topics).
fn payload_protection(ks: &Path) -> anyhow::Result<String> {
    let path = ks.join("enclaves/governance.xml");
    let xml = std::fs::read_to_string(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    let kinds: std::collections::BTreeSet<&str> =
        xml.split("<data_protection_kind>").skip(1).filter_map(|r| r.split("</data_protection_kind>").next()).map(str::trim).collect();
    match kinds.len() {
        1 => Ok(kinds.into_iter().next().unwrap_or_default().to_string()),
        0 => anyhow::bail!("{}: no data_protection_kind", path.display()),
        _ => anyhow::bail!("{}: topic rules with different data_protection_kind ({kinds:?}): expected one", path.display()),
    }
}

/// The in-process reference's run.
struct InProcess {
    steps: u64,
    wall_s: f64,
    joints: Vec<usize>,
    /// Of the wall time, the environment's steps (the physics).
    physics_s: f64,
    /// Updates per agent.
    updates: u64,
    /// Forward, operator, batch forward and update of its trained agents, us.
    parts: (f64, f64, f64, f64),
    /// Joint actions: the Q-values in an acting sample.
    joint_actions: usize,
}

/// Trains in-process, then times the parts of a step on its trained agents.
fn in_process<E: Environment>(env: E, cfg: &Config, episodes: u64) -> anyhow::Result<InProcess> {
    let mut runner = Runner::new(limit::Timed::new(env), cfg)?;
    let progress = qvec_tools::progress::Progress::new("in-process", "episodes", episodes, false);
    let t = Instant::now();
    let (mut steps, mut joints, mut updates) = (0u64, Vec::new(), 0u64);
    for _ in 0..episodes {
        let log = runner.train_episode()?;
        steps += log.record.steps;
        updates += log.record.updates;
        joints.extend(log.record.joints);
        progress.inc(1);
    }
    progress.finish();
    let wall_s = t.elapsed().as_secs_f64().max(1e-9);
    let physics_s = runner.env.step_time.as_secs_f64();
    let state = runner.env.reset(episodes)?;
    let parts = limit::agent_parts(&mut runner.agents, &state);
    let joint_actions = runner.agents[0].q_space().len();
    Ok(InProcess { steps, wall_s, joints, physics_s, updates, parts, joint_actions })
}

/// What one invocation measures: the first of --round-trip, --suite, --security,
/// --arms-scaling and --scaling that is given, else the single case of the other options.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    RoundTrip,
    Suite,
    Security,
    ArmsScaling,
    Scaling,
    Single,
}

impl Mode {
    fn of(args: &Args) -> Mode {
        let flags = [
            (args.round_trip, Mode::RoundTrip),
            (args.suite, Mode::Suite),
            (args.security, Mode::Security),
            (args.arms_scaling, Mode::ArmsScaling),
            (args.scaling, Mode::Scaling),
        ];
        flags.into_iter().find(|(given, _)| *given).map_or(Mode::Single, |(_, mode)| mode)
    }

    /// Where its figures go without --json (repository-relative); the single case writes
    /// them only with --json.
    fn default_json(self) -> Option<&'static str> {
        match self {
            Mode::RoundTrip => Some("docs/bench/round_trip.json"),
            Mode::Suite => Some("docs/bench/nodes.json"),
            Mode::Security => Some("docs/bench/security.json"),
            Mode::ArmsScaling => Some("docs/bench/arms_scaling.json"),
            Mode::Scaling => Some("docs/bench/scaling.json"),
            Mode::Single => None,
        }
    }

    /// Whether it measures the yardstick of one delivery.
    fn round_trip(self) -> bool {
        matches!(self, Mode::RoundTrip | Mode::Suite)
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mode = Mode::of(&args);
    let bench = Bench::new(args)?;
    let cases = bench.cases(mode)?;
    let load_before = qvec_tools::manifest::load_average();
    // The yardstick first, on an idle machine (the cases below load both cores).
    let round_trip = if mode.round_trip() { round_trips(&bin_dir(), bench.args.domain_id + 2, &bench.out)? } else { Vec::new() };
    let mut results = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let dir = bench.out.join(format!("case{k}"));
        std::fs::create_dir_all(&dir)?;
        results.push(bench.run_case(case, &dir)?);
        println!();
    }
    let Some(path) = bench.args.json.clone().or_else(|| mode.default_json().map(|p| bench.root.join(p))) else {
        return Ok(());
    };
    let mut doc = bench.header(&load_before);
    if mode != Mode::RoundTrip {
        doc["cases"] = serde_json::to_value(&results)?;
    }
    if mode.round_trip() {
        doc["round_trip"] = serde_json::to_value(&round_trip)?;
    }
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Domains after --domain-id that the benchmark's ping-pongs use.
const PING_DOMAINS: u16 = 4;

/// What every mode works from: the options, the checkout, and the folder of the cases' files.
struct Bench {
    args: Args,
    root: PathBuf,
    out: PathBuf,
}

impl Bench {
    fn new(args: Args) -> anyhow::Result<Bench> {
        // The cases use --domain-id, the round trips +2 and +3, the parts' ping-pong +4.
        let highest = qvec_msgs::discovery::MAX_DOMAIN_ID - PING_DOMAINS;
        anyhow::ensure!(
            args.domain_id <= highest,
            "--domain-id {}: expected at most {highest} (the benchmark also uses the next {PING_DOMAINS} domains, and the highest is {})",
            args.domain_id,
            qvec_msgs::discovery::MAX_DOMAIN_ID
        );
        let root = qvec_tools::launch::repo_root()?;
        let out = args.out.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("qvec-bench-{}", std::process::id())));
        std::fs::create_dir_all(&out)?;
        Ok(Bench { args, root, out })
    }

    /// The figures file's header: what made it, when, from which commit, on what machine.
    fn header(&self, load_before: &str) -> serde_json::Value {
        serde_json::json!({
            "generated_by": std::env::args().collect::<Vec<_>>().join(" "),
            "generated_at": qvec_tools::manifest::utc_now(),
            "commit": Versions::current(&self.root).git_commit,
            "keep_warm": self.args.keep_warm,
            "placement": format!("{:?}", self.args.placement),
            "build": if cfg!(debug_assertions) { "dev profile (RustDDS and the other dependencies at opt-level 3)" } else { "release profile" },
            "machine": {
                "cores": cores(),
                "load_average_before": load_before,
                "load_average_after": qvec_tools::manifest::load_average(),
            },
        })
    }

    fn cases(&self, mode: Mode) -> anyhow::Result<Vec<Case>> {
        match mode {
            Mode::RoundTrip => Ok(Vec::new()),
            Mode::Suite => Ok(self.suite()),
            Mode::Security => self.security(),
            Mode::ArmsScaling => Ok(self.arms_scaling()),
            Mode::Scaling => self.scaling(),
            Mode::Single => Ok(vec![self.single()?]),
        }
    }

    /// The mock on --game, --episodes, in-process and over DDS, unsecured.
    fn mock(&self, name: String) -> Case {
        Case {
            name,
            game: Some(self.args.game.clone()),
            scene: None,
            config: self.root.join("nodes/config/mock.toml"),
            step_order: None,
            episodes: self.args.episodes,
            inproc: true,
            agents: 2,
            keystore: None,
            placement: self.args.placement,
        }
    }

    /// MuJoCo case 1, --mujoco-episodes, in-process and over DDS, unsecured.
    fn mujoco(&self, name: String) -> Case {
        Case {
            game: None,
            scene: Some(qvec_scene::SceneConfig::preset("case1").expect("case1 is a preset")),
            config: self.root.join("nodes/config/arms.toml"),
            episodes: self.args.mujoco_episodes,
            ..self.mock(name)
        }
    }

    /// --suite: the mock and MuJoCo case 1, each in each step order, and MuJoCo case 1 learning
    /// during the physics with the sim apart on its own core (`--placement sim-apart`).
    fn suite(&self) -> Vec<Case> {
        let orders = [StepOrder::LearnBeforeActing, StepOrder::LearnDuringPhysics];
        let mock = orders.iter().map(|&o| Case { step_order: Some(o), ..self.mock(format!("mock {}, {o}", self.args.game)) });
        let mujoco = orders.iter().map(|&o| Case { step_order: Some(o), ..self.mujoco(format!("mujoco case1, {o}")) });
        let order = StepOrder::LearnDuringPhysics;
        let apart = (self.args.placement == Placement::Shared && cores() >= 2).then(|| Case {
            step_order: Some(order),
            placement: Placement::SimApart,
            ..self.mujoco(format!("mujoco case1, {order}, sim apart"))
        });
        mock.chain(mujoco).chain(apart).collect()
    }

    /// --security: the mock and MuJoCo case 1 unsecured, secured without and with payload
    /// protection, in two rounds, over DDS only; fresh keystores in the run folder.
    fn security(&self) -> anyhow::Result<Vec<Case>> {
        let mut keystores = Vec::new();
        for payload in ["NONE", "ENCRYPT"] {
            let ks = self.out.join(format!("keystore-payload-{}", payload.to_lowercase()));
            let st = std::process::Command::new(self.root.join("launch_scripts/keystore.sh")).args(["--force", "--payload", payload]).arg(&ks).status()?;
            anyhow::ensure!(st.success(), "launch_scripts/keystore.sh --payload {payload} {} failed", ks.display());
            keystores.push(ks);
        }
        let mut v = Vec::new();
        for round in 1..=2 {
            for keystore in [None, Some(keystores[0].clone()), Some(keystores[1].clone())] {
                let secured = match keystore.as_deref().map(payload_protection).transpose()? {
                    None => "unsecured".to_string(),
                    Some(p) => format!("secured, payload {}", p.to_lowercase()),
                };
                let mock = self.mock(format!("mock {}, {secured}, round {round}", self.args.game));
                let mujoco = self.mujoco(format!("mujoco case1, {secured}, round {round}"));
                v.push(Case { inproc: false, keystore: keystore.clone(), ..mock });
                v.push(Case { inproc: false, keystore, ..mujoco });
            }
        }
        Ok(v)
    }

    /// --arms-scaling: MuJoCo with 2, 3 and 4 arms, every arm's elevation cost -5.
    fn arms_scaling(&self) -> Vec<Case> {
        (2..=4usize)
            .map(|n| {
                let scene = qvec_scene::SceneConfig { costs: vec![-5.0; n], ..qvec_scene::SceneConfig::for_arms(n) };
                Case { scene: Some(scene), agents: n, ..self.mujoco(format!("mujoco {n} arms, costs -5 each")) }
            })
            .collect()
    }

    /// --scaling: the n-player public-goods game for n = 2, 3, 4, 6 under every operator, the
    /// games and configs written into the run folder.
    fn scaling(&self) -> anyhow::Result<Vec<Case>> {
        let base = Config::from_toml_str(&std::fs::read_to_string(self.root.join("nodes/config/mock.toml"))?)?;
        let mut v = Vec::new();
        for n in [2usize, 3, 4, 6] {
            let game = self.out.join(format!("public_goods_{n}.toml"));
            std::fs::write(&game, public_goods(n))?;
            for op in qvec_core::Operator::ALL {
                let config = self.out.join(format!("mock-{n}-{}.toml", op.name()));
                std::fs::write(&config, Config { method: qvec_core::Method::QVector(op), ..base.clone() }.to_toml_string())?;
                let name = format!("public_goods_{n} {}", op.name());
                v.push(Case { game: Some(game.display().to_string()), config, agents: n, ..self.mock(name) });
            }
        }
        Ok(v)
    }

    /// The single case: the mock on --game or MuJoCo on --mujoco, with --config,
    /// --step-order, --skip-inproc and --keystore.
    fn single(&self) -> anyhow::Result<Case> {
        let a = &self.args;
        let case = match &a.mujoco {
            None => self.mock(format!("mock {}", a.game)),
            Some(p) => Case { scene: Some(qvec_scene::SceneConfig::preset(p)?), ..self.mujoco(format!("mujoco {p}")) },
        };
        // Parsed as the config key is (`Config::set`), with its error for a bad value.
        let step_order = match a.step_order.as_deref() {
            Some(o) => {
                let mut c = Config::default();
                c.set("step_order", o).map_err(|e| anyhow::anyhow!("--step-order: {e}"))?;
                Some(c.step_order)
            }
            None => None,
        };
        Ok(Case {
            config: a.config.clone().unwrap_or_else(|| self.root.join("nodes/config/mock.toml")),
            step_order,
            episodes: a.episodes,
            inproc: !a.skip_inproc,
            keystore: a.keystore.clone(),
            ..case
        })
    }
}

/// One round-trip measurement of a sample size (us).
#[derive(Clone, Debug, Serialize)]
struct RoundTrip {
    /// "ddsperf" (Cyclone DDS's own ping/pong) or "rustdds" (ours: dds_pingpong).
    implementation: String,
    sample_bytes: usize,
    samples: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    /// Our pinger's CPU per round trip, us (dds_pingpong; none for ddsperf).
    #[serde(skip_serializing_if = "Option::is_none")]
    cpu_us_per_round_trip: Option<f64>,
    /// How the figures were formed.
    note: String,
}

/// Cyclone DDS confined to loopback (unicast to 127.0.0.1; no multicast on `lo`).
const CYCLONE_LOOPBACK: &str = "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>\
<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>\
<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";

/// `ddsperf ping` against `ddsperf pong` on loopback for `seconds`, payload `bytes`: the
/// per-second lines' p50 (median over the seconds), p99 and max (the largest), the count
/// summed; the first second (discovery, warm-up) left out.
fn ddsperf(domain: u16, bytes: usize, seconds: u32) -> anyhow::Result<RoundTrip> {
    let exe = "ddsperf";
    let spawn = |args: &[String]| {
        std::process::Command::new(exe)
            .args(args)
            .env("CYCLONEDDS_URI", CYCLONE_LOOPBACK)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {exe} (Debian's cyclonedds-tools; launch_scripts/setup.sh installs it): {e}"))
    };
    let d = domain.to_string();
    let mut pong = spawn(&["-i".into(), d.clone(), "-D".into(), (seconds + 8).to_string(), "pong".into()])?;
    let ping = spawn(&["-i".into(), d, "-D".into(), (seconds + 1).to_string(), "-Qminmatch:1".into(), "-Qinitwait:5".into(), "ping".into(), "size".into(), bytes.to_string()])?;
    let out = ping.wait_with_output()?;
    let _ = pong.kill();
    let _ = pong.wait();
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    anyhow::ensure!(out.status.success(), "ddsperf ping (size {bytes}, domain {domain}) failed: {}", text.lines().rev().take(5).collect::<Vec<_>>().join(" | "));
    // "[pid] 2.000  host:pid size 160 mean 72.6us min 21.9us 50% 29.1us 90% 37.4us 99% 1764.0us max 5618.5us cnt 6853"
    let field = |line: &str, key: &str| -> Option<f64> {
        let mut w = line.split_whitespace();
        w.position(|x| x == key)?;
        w.next()?.trim_end_matches("us").parse().ok()
    };
    let lines: Vec<&str> = text.lines().filter(|l| l.contains(" 50% ") && l.contains(" cnt ")).skip(1).collect();
    anyhow::ensure!(!lines.is_empty(), "ddsperf ping printed no round-trip statistics: {}", text.lines().take(5).collect::<Vec<_>>().join(" | "));
    let mut p50: Vec<f64> = lines.iter().filter_map(|l| field(l, "50%")).collect();
    p50.sort_by(f64::total_cmp);
    let largest = |key: &str| lines.iter().filter_map(|l| field(l, key)).fold(0.0, f64::max);
    Ok(RoundTrip {
        implementation: "ddsperf".into(),
        sample_bytes: bytes,
        samples: lines.iter().filter_map(|l| field(l, "cnt")).sum::<f64>() as u64,
        p50_us: p50[p50.len() / 2],
        p99_us: largest("99%"),
        max_us: largest("max"),
        cpu_us_per_round_trip: None,
        note: format!("Cyclone DDS 0.10 ddsperf ping/pong, reliable keep-last-1, loopback; {} one-second windows after the first: median of their p50, largest p99 and max", lines.len()),
    })
}

/// Our round trip (`dds_pingpong`: two agent-like DdsNodes on the run's q_values topic).
fn rustdds_pingpong(bin_dir: &Path, domain: u16, floats: usize, samples: u64, out: &Path) -> anyhow::Result<RoundTrip> {
    let exe = bin_dir.join("dds_pingpong");
    let common = |role: &str| {
        let mut c = std::process::Command::new(&exe);
        c.args(["--role", role, "--domain-id", &domain.to_string(), "--floats", &floats.to_string(), "--samples", &samples.to_string()]);
        for k in qvec_tools::launch::DDS_ENV {
            c.env_remove(k);
        }
        c
    };
    let log = std::fs::File::create(out.join(format!("pong-{floats}.log")))?;
    let mut pong = common("pong").stdout(log.try_clone()?).stderr(log).spawn().map_err(|e| anyhow::anyhow!("cannot start {}: {e}", exe.display()))?;
    let o = common("ping").output()?;
    let _ = pong.kill();
    let _ = pong.wait();
    anyhow::ensure!(o.status.success(), "dds_pingpong --role ping failed: {}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).map_err(|e| anyhow::anyhow!("dds_pingpong printed {:?}: {e}", String::from_utf8_lossy(&o.stdout)))?;
    let num = |k: &str| v[k].as_f64().ok_or_else(|| anyhow::anyhow!("dds_pingpong: no {k} in {v}"));
    Ok(RoundTrip {
        implementation: "rustdds".into(),
        sample_bytes: num("sample_bytes")? as usize,
        samples: num("samples")? as u64,
        p50_us: num("p50_us")?,
        p99_us: num("p99_us")?,
        max_us: num("max_us")?,
        cpu_us_per_round_trip: v["cpu_us_per_round_trip"].as_f64(),
        note: format!("RustDDS (vendored) through qvec_nodes::dds::DdsNode, the agents' QoS and wait loop, an acting QValues of {floats} floats each way; every round trip of {samples} after 200 unmeasured"),
    })
}

/// The yardstick of our delivery: ddsperf's and our round trip, side by side, for the acting
/// exchange's sample sizes (two arms: 16 Q-values; three arms: 64), in three alternating rounds
/// (a round trip's p50 on this shared machine varies by a third from one minute to the next).
fn round_trips(bin_dir: &Path, domain: u16, out: &Path) -> anyhow::Result<Vec<RoundTrip>> {
    let mut v = Vec::new();
    for (floats, _round) in [16usize, 64].into_iter().flat_map(|f| (0..3).map(move |r| (f, r))) {
        let ours = rustdds_pingpong(bin_dir, domain, floats, 5000, out)?;
        let theirs = ddsperf(domain + 1, ours.sample_bytes, 5)?;
        for r in [&theirs, &ours] {
            println!(
                "round trip {:<8} {:>5} B  p50 {:>8.1} us  p99 {:>8.1} us  max {:>9.1} us  (n={})",
                r.implementation, r.sample_bytes, r.p50_us, r.p99_us, r.max_us, r.samples
            );
        }
        println!("  rustdds / ddsperf p50: {:.1}x", ours.p50_us / theirs.p50_us);
        v.push(theirs);
        v.push(ours);
    }
    Ok(v)
}

impl Bench {
    /// The case in --rounds alternating rounds of the in-process reference and the node run.
    fn run_case(&self, case: &Case, out: &Path) -> anyhow::Result<CaseResult> {
        let mut cfg = Config::from_toml_str(&std::fs::read_to_string(&case.config)?)?;
        if let Some(order) = case.step_order {
            cfg.step_order = order;
        }
        let nodes = self.node_commands(case, &cfg, out)?;
        let sim = nodes.iter().find(|(name, _)| name == "sim").map_or("sim", |(_, c)| c.program());
        let (mut rounds, mut neg, mut sim_steps, mut identical, mut resends, mut steps) = (Vec::new(), Vec::new(), Vec::new(), None, 0, 0);
        for r in 1..=self.args.rounds.max(1) {
            println!("bench_nodes: {}, round {r} of {}, load {}", case.name, self.args.rounds.max(1), qvec_tools::manifest::load_average());
            // In-process reference, the same config and seed, and the parts of its step.
            let inproc = in_process_reference(case, &cfg)?;
            let components = inproc.as_ref().map(|ip| self.components(case, ip, out)).transpose()?;
            let warm = self.args.keep_warm.then(|| cpu::KeepWarm::start()).transpose()?;
            let (report, account) = run_nodes(&nodes, case.placement, case.episodes, out)?;
            drop(warm);
            let node_joints: Vec<usize> =
                std::fs::read_to_string(out.join("joints.csv"))?.lines().skip(1).filter_map(|l| l.split(',').nth(2)?.parse().ok()).collect();
            let node_sps = report.steps_per_s;
            let inproc_sps = inproc.as_ref().map(|ip| ip.steps as f64 / ip.wall_s);
            match inproc_sps {
                Some(ips) => {
                    println!("in-process runner                  {ips:>8.1} steps/s");
                    println!("node system ({sim} + {} agents)  {node_sps:>8.1} steps/s ({:.2} s)  ratio {:.2}x", case.agents, report.wall_s, node_sps / ips);
                }
                None => println!("node system ({sim} + {} agents)  {node_sps:>8.1} steps/s ({:.2} s)", case.agents, report.wall_s),
            }
            let limit = components.as_ref().map(|c| c.limit(cfg.step_order, cores(), Some(node_sps)));
            if let (Some(c), Some(l)) = (&components, &limit) {
                c.print(l);
            }
            if let Some(a) = &account {
                a.print();
            }
            let (sim_physics_us, sim_wait_us) = (report.env_step.mean_us(), report.step.mean_us());
            println!("sim: physics {sim_physics_us:.0} us a step beside the agents, {sim_wait_us:.0} us from a state to every action");
            for i in 0..case.agents {
                neg.extend(read_latencies(&out.join(format!("latency{i}.csv")), 2));
            }
            sim_steps.extend(read_latencies(&out.join("step_latency.csv"), 2));
            if let Some(ip) = &inproc {
                identical = Some(identical.unwrap_or(true) && node_joints == ip.joints);
            }
            resends += report.resends;
            steps = report.steps;
            rounds.push(Round {
                load: qvec_tools::manifest::load_average(),
                in_process_steps_per_s: inproc_sps,
                node_steps_per_s: node_sps,
                ratio: inproc_sps.map(|ips| node_sps / ips),
                components,
                limit,
                cpu: account,
                sim_physics_us,
                sim_wait_us,
            });
        }
        let negotiation = stats("negotiation (acting Q exchange)", neg);
        let sim_step = stats("sim step (state -> all actions)", sim_steps);
        match identical {
            Some(same) => println!("resends {resends}; joint actions identical to in-process in every round: {same}"),
            None => println!("resends {resends}"),
        }
        // The round of the median ratio (or node rate) stands for the case.
        let mut order: Vec<usize> = (0..rounds.len()).collect();
        order.sort_by(|&x, &y| {
            let key = |r: &Round| r.ratio.unwrap_or(r.node_steps_per_s);
            key(&rounds[x]).total_cmp(&key(&rounds[y]))
        });
        let median = &rounds[order[order.len() / 2]];
        if rounds.len() > 1 {
            let ratios: Vec<String> = rounds.iter().filter_map(|r| r.ratio).map(|x| format!("{x:.2}x")).collect();
            println!("rounds: ratios {}; median round {}", ratios.join(", "), order[order.len() / 2] + 1);
        }
        Ok(CaseResult {
            case: case.name.clone(),
            agents: case.agents,
            episodes: case.episodes,
            steps,
            operator: cfg.method.to_string(),
            step_order: cfg.step_order.to_string(),
            in_process_steps_per_s: median.in_process_steps_per_s,
            node_steps_per_s: median.node_steps_per_s,
            ratio: median.ratio,
            limit: median.limit.clone(),
            negotiation,
            sim_step,
            resends,
            joint_actions_identical: identical,
            secured: case.keystore.is_some(),
            placement: format!("{:?}", case.placement),
            payload_protection: case.keystore.as_deref().map(payload_protection).transpose()?,
            rounds,
        })
    }

    /// The parts of the case's step: the in-process run's physics and agents' parts, and one
    /// delivery of its acting sample through our DDS path, measured now.
    fn components(&self, case: &Case, ip: &InProcess, out: &Path) -> anyhow::Result<limit::Components> {
        let rt = rustdds_pingpong(&bin_dir(), self.args.domain_id + PING_DOMAINS, ip.joint_actions, 2000, out)?;
        let (forward_us, operator_us, batch_forward_us, update_us) = ip.parts;
        Ok(limit::Components {
            agents: case.agents,
            physics_us: ip.physics_s * 1e6 / ip.steps.max(1) as f64,
            forward_us,
            operator_us,
            batch_forward_us,
            update_us,
            updates_per_step: ip.updates as f64 / ip.steps.max(1) as f64,
            delivery_us: rt.p50_us / 2.0,
            delivery_cpu_us: rt.cpu_us_per_round_trip.unwrap_or(0.0),
            in_process_us_per_step: ip.wall_s * 1e6 / ip.steps.max(1) as f64,
        })
    }

    /// The case's nodes, built as every run's are ([`qvec_tools::launch::node_commands`], which
    /// also writes the config, scene or game file they read into `out`), with the benchmark's
    /// outputs ([`bench_outputs`]).
    fn node_commands(&self, case: &Case, cfg: &Config, out: &Path) -> anyhow::Result<Vec<(String, NodeCommand)>> {
        let sim = match &case.game {
            Some(g) => mock_sim(g)?,
            None => Sim::Mujoco { scene: case.scene.clone().context("a MuJoCo case without a scene")? },
        };
        // The range the nodes would resolve for themselves (ROS 2's variables, else localhost).
        let (discovery, _) = qvec_msgs::discovery::Discovery::resolve_env(None).map_err(|e| anyhow::anyhow!(e))?;
        let run = RunArgs::default();
        let manifest = RunManifest {
            name: "bench".into(),
            run_id: "bench".into(),
            purpose: "train".into(),
            eval_of: None,
            checkpoint: None,
            agents: case.agents,
            episodes: case.episodes,
            start_episode: 0,
            domain_id: self.args.domain_id,
            discovery: discovery.range.cli_name().into(),
            namespace: run.namespace.clone(),
            record: false,
            record_profile: Default::default(),
            created_at: qvec_tools::manifest::utc_now(),
            fingerprint: None,
            versions: Versions::current(&self.root),
            // The agents read exactly the config the in-process reference ran.
            config: cfg.clone(),
            sim,
        };
        let opts = NodeOptions {
            peer_timeout_ms: run.peer_timeout_ms,
            checkpoint_every: AgentArgs::new(0, run, ConfigArgs::default()).checkpoint_every,
            resume: Vec::new(),
            eval: false,
            dds: NodeDds { keystore: case.keystore.clone(), enclave: None },
            viewer: false,
            agent_fault: None,
            placement: case.placement,
        };
        let mut nodes = qvec_tools::launch::node_commands(&manifest, &RunPaths { dir: out.to_path_buf(), bag: None }, &opts)?;
        for (_, c) in &mut nodes {
            bench_outputs(c, out);
            if let (NodeCommand::Agent(a), Some(n)) = (&mut *c, self.args.training_part_floats) {
                a.training_part_floats = n;
            }
        }
        Ok(nodes)
    }
}

/// Trains the case in-process, if it has the reference.
fn in_process_reference(case: &Case, cfg: &Config) -> anyhow::Result<Option<InProcess>> {
    match (&case.game, case.inproc) {
        (_, false) => Ok(None),
        (Some(g), true) => in_process(qvec_args::MockSimArgs::new(GameSource::from_arg(g), qvec_args::SimArgs::default()).game()?, cfg, case.episodes).map(Some),
        (None, true) => {
            let scene = case.scene.clone().context("a MuJoCo case without a scene")?;
            in_process(qvec_scene::PotLift::new(scene, cfg.seed)?, cfg, case.episodes).map(Some)
        }
    }
}

/// A matrix game as a run's manifest holds it: a preset by name, a game file by its text.
fn mock_sim(game: &str) -> anyhow::Result<Sim> {
    let (game, game_file) = match GameSource::from_arg(game) {
        GameSource::Preset(p) => (p, None),
        GameSource::File(f) => {
            let text = std::fs::read_to_string(&f).with_context(|| format!("cannot read the game file {}", f.display()))?;
            (f.file_stem().map_or_else(|| "game".into(), |s| s.to_string_lossy().to_string()), Some(text))
        }
    };
    Ok(Sim::Mock { game, game_file, costs: None, horizon: None })
}

/// The benchmark's outputs on a run's node command: the latency CSVs it reads (each agent's
/// negotiation, the sim's step), and none of a training run's logs (returns, reward terms,
/// TensorBoard, checkpoints), whose writing the measured steps would include and the
/// in-process reference's not.
fn bench_outputs(command: &mut NodeCommand, out: &Path) {
    match command {
        NodeCommand::Agent(a) => {
            a.latency_csv = Some(out.join(format!("latency{}.csv", a.agent_id)));
            (a.csv, a.tensorboard, a.checkpoint_dir) = (None, None, None);
        }
        NodeCommand::MockSim(qvec_args::MockSimArgs { sim, .. }) | NodeCommand::SimBridge(qvec_args::SimBridgeArgs { sim, .. }) => {
            sim.step_latency_csv = Some(out.join("step_latency.csv"));
            (sim.csv, sim.reward_terms_csv, sim.tensorboard) = (None, None, None);
        }
        // The other nodes write nothing the benchmark reads.
        _ => {}
    }
}

/// Starts the nodes (logs `out`/NAME.log), shows the sim's progress from its joint log until
/// every node has exited, and reads the sim's report. While every node runs it takes
/// snapshots of their threads' CPU at the sim's step counts: the account is over the window
/// from the first snapshot after the first step to the last one before a node began to end.
fn run_nodes(nodes: &[(String, NodeCommand)], placement: Placement, episodes: u64, out: &Path) -> anyhow::Result<(SimReport, Option<cpu::CpuAccount>)> {
    // Files an earlier run into the same --out left would pass for this run's.
    let latency = nodes.iter().filter_map(|(_, c)| match c {
        NodeCommand::Agent(a) => a.latency_csv.clone(),
        NodeCommand::MockSim(qvec_args::MockSimArgs { sim, .. }) | NodeCommand::SimBridge(qvec_args::SimBridgeArgs { sim, .. }) => sim.step_latency_csv.clone(),
        _ => None,
    });
    for f in [out.join("joints.csv"), out.join(SIM_REPORT)].into_iter().chain(latency) {
        let _ = std::fs::remove_file(f);
    }
    let mut children = Vec::new();
    for (name, command) in nodes {
        children.push(NodeProc::spawn(&NodeSpec::node(name, command), &out.join(format!("{name}.log")), &placement.spawn_options(name)?)?);
    }
    let pids: Vec<(String, u32)> = children.iter().map(|c| (c.name.clone(), c.pid() as u32)).collect();
    // The sim's joint log: one row per step, the first column the episode.
    let joint_log = || -> (u64, u64) {
        let text = std::fs::read_to_string(out.join("joints.csv")).unwrap_or_default();
        // Whole lines only (each is one write).
        let rows = text.matches('\n').count().saturating_sub(1) as u64;
        let episode = text.lines().last().and_then(|l| l.split(',').next()?.parse::<u64>().ok()).unwrap_or(0);
        (rows, episode)
    };
    let progress = qvec_tools::progress::Progress::new("node system", "episodes", episodes, false);
    let (mut first, mut last) = (None, None);
    while children.iter_mut().all(|c| c.try_status().is_none()) {
        let (rows, episode) = joint_log();
        if rows > 0 {
            let snap = cpu::snapshot(&pids, rows);
            match &first {
                None => first = Some(snap),
                // Nodes end their DDS threads first when they shut down.
                Some(f) if snap.keeps_every_thread_of(f) => last = Some(snap),
                Some(_) => {}
            }
        }
        progress.set_position(episode);
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    for c in &mut children {
        let st = loop {
            if let Some(st) = c.wait_timeout(std::time::Duration::from_millis(500)) {
                break st;
            }
            progress.set_position(joint_log().1);
        };
        anyhow::ensure!(st.success(), "{} failed ({st}); logs in {}", c.name, out.display());
    }
    progress.set_position(episodes);
    progress.finish();
    let report_path = out.join(SIM_REPORT);
    let text = std::fs::read_to_string(&report_path).with_context(|| format!("the sim's report {}", report_path.display()))?;
    let report = serde_json::from_str(&text).with_context(|| format!("the sim's report {}", report_path.display()))?;
    Ok((report, first.zip(last).and_then(|(a, b)| cpu::account(&a, &b))))
}
