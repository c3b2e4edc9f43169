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
//! `bench_nodes --arms-scaling` runs the MuJoCo scene with 2, 3 and 4 arms the same way
//! (`docs/bench/arms_scaling.json`); `--scaling` the n-player matrix game for n = 2..6.

use clap::Parser;
use qvec_core::dqn::{Config, StepOrder};
use qvec_core::env::Environment;
use qvec_core::runner::Runner;
use serde::Serialize;
use std::path::{Path, PathBuf};
use anyhow::Context;
use qvec_args::{AgentArgs, ConfigArgs, DdsArgs, GameSource, MockSimArgs, NodeCommand, RunArgs, SimArgs, SimBridgeArgs, SimReport};
use qvec_tools::launch::{NodeProc, NodeSpec, SpawnOptions};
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
    /// The governance's data_protection_kind (NONE, SIGN, ENCRYPT) when secured.
    payload_protection: Option<String>,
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

/// Trains in-process: (steps, wall s, joint actions).
fn in_process<E: Environment>(env: E, cfg: &Config, episodes: u64) -> anyhow::Result<(u64, f64, Vec<usize>)> {
    let mut runner = Runner::new(env, cfg)?;
    let progress = qvec_tools::progress::Progress::new("in-process", "episodes", episodes, false);
    let t = Instant::now();
    let (mut steps, mut joints) = (0u64, Vec::new());
    for _ in 0..episodes {
        let log = runner.train_episode()?;
        steps += log.record.steps;
        joints.extend(log.record.joints);
        progress.inc(1);
    }
    progress.finish();
    Ok((steps, t.elapsed().as_secs_f64().max(1e-9), joints))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let root = qvec_tools::launch::repo_root()?;
    let bin_dir = std::env::current_exe()?.parent().expect("bin dir").to_path_buf();
    let tmp;
    let out = match &args.out {
        Some(p) => {
            std::fs::create_dir_all(p)?;
            p.clone()
        }
        None => {
            tmp = std::env::temp_dir().join(format!("qvec-bench-{}", std::process::id()));
            std::fs::create_dir_all(&tmp)?;
            tmp
        }
    };
    // The two standard cases (the mock on its game, MuJoCo case 1), each over DDS; `name` tells
    // the variant apart.
    let mock = |name: String, step_order: Option<StepOrder>, inproc: bool, keystore: Option<PathBuf>| Case {
        name,
        game: Some(args.game.clone()),
        scene: None,
        config: root.join("nodes/config/mock.toml"),
        step_order,
        episodes: args.episodes,
        inproc,
        agents: 2,
        keystore,
    };
    let mujoco = |name: String, step_order: Option<StepOrder>, inproc: bool, keystore: Option<PathBuf>| Case {
        name,
        game: None,
        scene: Some(qvec_scene::SceneConfig::preset("case1").expect("case1 is a preset")),
        config: root.join("nodes/config/arms.toml"),
        step_order,
        episodes: args.mujoco_episodes,
        inproc,
        agents: 2,
        keystore,
    };
    let orders = [StepOrder::LearnBeforeActing, StepOrder::LearnDuringPhysics];
    let cases = if args.suite {
        let mut v: Vec<Case> = orders.iter().map(|&o| mock(format!("mock {}, {o}", args.game), Some(o), true, None)).collect();
        v.extend(orders.iter().map(|&o| mujoco(format!("mujoco case1, {o}"), Some(o), true, None)));
        v
    } else if args.security {
        let mut keystores = Vec::new();
        for payload in ["NONE", "ENCRYPT"] {
            let ks = out.join(format!("keystore-payload-{}", payload.to_lowercase()));
            let st = std::process::Command::new(root.join("launch_scripts/keystore.sh")).args(["--force", "--payload", payload]).arg(&ks).status()?;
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
                v.push(mock(format!("mock {}, {secured}, round {round}", args.game), None, false, keystore.clone()));
                v.push(mujoco(format!("mujoco case1, {secured}, round {round}"), None, false, keystore));
            }
        }
        v
    } else if args.arms_scaling {
        (2..=4usize)
            .map(|n| {
                let scene = qvec_scene::SceneConfig { costs: vec![-5.0; n], ..qvec_scene::SceneConfig::for_arms(n) };
                Case { name: format!("mujoco {n} arms, costs -5 each"), scene: Some(scene), agents: n, ..mujoco(String::new(), None, true, None) }
            })
            .collect()
    } else if args.scaling {
        let base = Config::from_toml_str(&std::fs::read_to_string(root.join("nodes/config/mock.toml"))?)?;
        let mut v = Vec::new();
        for n in [2usize, 3, 4, 6] {
            let game = out.join(format!("public_goods_{n}.toml"));
            std::fs::write(&game, public_goods(n))?;
            for op in qvec_core::Operator::ALL {
                let config = out.join(format!("mock-{n}-{}.toml", op.name()));
                std::fs::write(&config, Config { method: qvec_core::Method::QVector(op), ..base.clone() }.to_toml_string())?;
                v.push(Case {
                    name: format!("public_goods_{n} {}", op.name()),
                    game: Some(game.display().to_string()),
                    scene: None,
                    config,
                    step_order: None,
                    episodes: args.episodes,
                    inproc: true,
                    agents: n,
                    keystore: None,
                });
            }
        }
        v
    } else {
        let mock = args.mujoco.is_none();
        vec![Case {
            name: match &args.mujoco {
                None => format!("mock {}", args.game),
                Some(p) => format!("mujoco {p}"),
            },
            game: mock.then(|| args.game.clone()),
            scene: args.mujoco.as_deref().map(qvec_scene::SceneConfig::preset).transpose()?,
            config: args.config.clone().unwrap_or_else(|| root.join("nodes/config/mock.toml")),
            // Parsed as the config key is (`Config::set`), with its error for a bad value.
            step_order: match args.step_order.as_deref() {
                Some(o) => {
                    let mut c = Config::default();
                    c.set("step_order", o).map_err(|e| anyhow::anyhow!("--step-order: {e}"))?;
                    Some(c.step_order)
                }
                None => None,
            },
            episodes: args.episodes,
            inproc: !args.skip_inproc,
            agents: 2,
            keystore: args.keystore.clone(),
        }]
    };
    let load_before = qvec_tools::manifest::load_average();
    // The yardstick first, on an idle machine (the cases below load both cores).
    let round_trip = if args.suite || args.round_trip { round_trips(&bin_dir, args.domain_id + 2, &out)? } else { Vec::new() };
    if args.round_trip {
        let p = args.json.clone().unwrap_or_else(|| root.join("docs/bench/round_trip.json"));
        let doc = serde_json::json!({
            "generated_by": std::env::args().collect::<Vec<_>>().join(" "),
            "generated_at": qvec_tools::manifest::utc_now(),
            "commit": qvec_tools::manifest::Versions::current(&root).git_commit,
            "build": if cfg!(debug_assertions) { "dev profile (RustDDS and the other dependencies at opt-level 3)" } else { "release profile" },
            "machine": { "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1), "load_average_before": load_before, "load_average_after": qvec_tools::manifest::load_average() },
            "round_trip": round_trip,
        });
        std::fs::write(&p, serde_json::to_string_pretty(&doc)? + "\n")?;
        println!("wrote {}", p.display());
        return Ok(());
    }
    let mut results = Vec::new();
    for (k, case) in cases.iter().enumerate() {
        let dir = out.join(format!("case{k}"));
        std::fs::create_dir_all(&dir)?;
        results.push(run_case(case, args.domain_id, &bin_dir, &dir)?);
        println!();
    }
    let json = args.json.clone().or_else(|| {
        if args.suite {
            Some(root.join("docs/bench/nodes.json"))
        } else if args.security {
            Some(root.join("docs/bench/security.json"))
        } else if args.arms_scaling {
            Some(root.join("docs/bench/arms_scaling.json"))
        } else {
            args.scaling.then(|| root.join("docs/bench/scaling.json"))
        }
    });
    if let Some(p) = json {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let doc = serde_json::json!({
            "generated_by": std::env::args().collect::<Vec<_>>().join(" "),
            "generated_at": qvec_tools::manifest::utc_now(),
            "commit": qvec_tools::manifest::Versions::current(&root).git_commit,
            "build": if cfg!(debug_assertions) { "dev profile (RustDDS and the other dependencies at opt-level 3)" } else { "release profile" },
            "machine": { "cores": cores, "load_average_before": load_before, "load_average_after": qvec_tools::manifest::load_average() },
            "cases": results,
        });
        let mut doc = doc;
        if args.suite {
            doc["round_trip"] = serde_json::to_value(&round_trip)?;
        }
        if let Some(d) = p.parent() {
            std::fs::create_dir_all(d)?;
        }
        std::fs::write(&p, serde_json::to_string_pretty(&doc)? + "\n")?;
        println!("wrote {}", p.display());
    }
    Ok(())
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

fn run_case(case: &Case, domain_id: u16, bin_dir: &Path, out: &Path) -> anyhow::Result<CaseResult> {
    let mut cfg = Config::from_toml_str(&std::fs::read_to_string(&case.config)?)?;
    if let Some(order) = case.step_order {
        cfg.step_order = order;
    }
    // The agents read exactly the config the in-process reference ran.
    let config = out.join("config.toml");
    std::fs::write(&config, cfg.to_toml_string())?;
    // In-process reference, the same config and seed.
    let (steps, inproc_s, joints) = match (&case.game, case.inproc) {
        (_, false) => (0, 1e-9, Vec::new()),
        (Some(g), true) => in_process(MockSimArgs::new(GameSource::from_arg(g), SimArgs::default()).game()?, &cfg, case.episodes)?,
        (None, true) => {
            let scene = case.scene.clone().context("a MuJoCo case without a scene")?;
            in_process(qvec_scene::PotLift::new(scene, cfg.seed)?, &cfg, case.episodes)?
        }
    };
    let inproc_sps = steps as f64 / inproc_s;

    // Node system, started as every run's nodes are (qvec_args, qvec_tools::launch).
    let run = RunArgs {
        dds: DdsArgs { domain_id: Some(domain_id), keystore: case.keystore.clone(), ..DdsArgs::default() },
        ..RunArgs::on(domain_id, "bench")
    };
    let sim = SimArgs {
        progress_every: 0,
        joint_log: Some(out.join("joints.csv")),
        step_latency_csv: Some(out.join("step_latency.csv")),
        report: Some(out.join("sim_report.json")),
        ..SimArgs::new(run.clone(), case.episodes)
    };
    let sim = match &case.game {
        Some(g) => NodeCommand::MockSim(MockSimArgs::new(GameSource::from_arg(g), sim)),
        // The bridge's reset noise seed: the one the in-process scene got.
        None => {
            // The bridge reads the very scene the in-process runner built.
            let scene = out.join("scene.toml");
            std::fs::write(&scene, toml::to_string(case.scene.as_ref().context("a MuJoCo case without a scene")?)?)?;
            NodeCommand::SimBridge(SimBridgeArgs::new(Some(scene), cfg.seed, sim))
        }
    };
    for f in ["joints.csv", "sim_report.json"] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let opts = SpawnOptions::default();
    let mut children = Vec::new();
    let in_bin_dir = |mut spec: NodeSpec| {
        spec.program = bin_dir.join(&spec.program).display().to_string();
        spec
    };
    children.push(NodeProc::spawn(&in_bin_dir(NodeSpec::node("sim", &sim)), &out.join("sim.log"), &opts)?);
    for i in 0..case.agents {
        let lat = out.join(format!("latency{i}.csv"));
        let _ = std::fs::remove_file(&lat);
        let a = AgentArgs { latency_csv: Some(lat), ..AgentArgs::new(i, run.clone(), ConfigArgs::file(&config)) };
        children.push(NodeProc::spawn(&in_bin_dir(NodeSpec::node(&format!("agent{i}"), &NodeCommand::Agent(a))), &out.join(format!("agent{i}.log")), &opts)?);
    }
    // Progress from the sim's joint log (one row per step; the first column is the episode).
    let progress = qvec_tools::progress::Progress::new("node system", "episodes", case.episodes, false);
    let played = || -> u64 {
        std::fs::read_to_string(out.join("joints.csv")).ok().and_then(|t| t.lines().last()?.split(',').next()?.parse::<u64>().ok()).unwrap_or(0)
    };
    for c in &mut children {
        let st = loop {
            if let Some(st) = c.wait_timeout(std::time::Duration::from_millis(500)) {
                break st;
            }
            progress.set_position(played());
        };
        anyhow::ensure!(st.success(), "{} failed ({st}); logs in {}", c.name, out.display());
    }
    progress.set_position(case.episodes);
    progress.finish();
    let report_path = out.join("sim_report.json");
    let report: SimReport = serde_json::from_str(&std::fs::read_to_string(&report_path).with_context(|| format!("the sim's report {}", report_path.display()))?)
        .with_context(|| format!("the sim's report {}", report_path.display()))?;
    let node_sps = report.steps_per_s;
    let node_joints: Vec<usize> = std::fs::read_to_string(out.join("joints.csv"))?
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2)?.parse().ok())
        .collect();

    println!(
        "bench_nodes: {}, {} episodes ({} steps), operator {}, {}, hidden {:?}, batch {}, {}, load {}",
        case.name,
        case.episodes,
        report.steps,
        cfg.method,
        cfg.step_order,
        cfg.hidden,
        cfg.batch_size,
        if case.keystore.is_some() { "DDS Security" } else { "no DDS Security" },
        qvec_tools::manifest::load_average()
    );
    if steps > 0 {
        println!("in-process runner                  {inproc_sps:>8.1} steps/s ({inproc_s:.2} s)");
        println!("node system ({} + {} agents)  {node_sps:>8.1} steps/s ({:.2} s)  ratio {:.2}x", sim.program(), case.agents, report.wall_s, node_sps / inproc_sps);
    } else {
        println!("node system ({} + {} agents)  {node_sps:>8.1} steps/s ({:.2} s)", sim.program(), case.agents, report.wall_s);
    }
    let mut neg = Vec::new();
    for i in 0..case.agents {
        neg.extend(read_latencies(&out.join(format!("latency{i}.csv")), 2));
    }
    let negotiation = stats("negotiation (acting Q exchange)", neg);
    let sim_step = stats("sim step (state -> all actions)", read_latencies(&out.join("step_latency.csv"), 2));
    let identical = (steps > 0).then(|| node_joints == joints);
    match identical {
        Some(same) => println!("resends {}; joint actions identical to in-process: {same}", report.resends),
        None => println!("resends {}", report.resends),
    }
    Ok(CaseResult {
        case: case.name.clone(),
        agents: case.agents,
        episodes: case.episodes,
        steps: report.steps,
        operator: cfg.method.to_string(),
        step_order: cfg.step_order.to_string(),
        in_process_steps_per_s: (steps > 0).then_some(inproc_sps),
        node_steps_per_s: node_sps,
        ratio: (steps > 0).then(|| node_sps / inproc_sps),
        negotiation,
        sim_step,
        resends: report.resends,
        joint_actions_identical: identical,
        secured: case.keystore.is_some(),
        payload_protection: case.keystore.as_deref().map(payload_protection).transpose()?,
    })
}
