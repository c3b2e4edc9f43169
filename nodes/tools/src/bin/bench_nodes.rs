//! `bench_nodes`: negotiation latency and training throughput of the node system against the
//! in-process runner, same game, config and seed.
//!
//! In-process: `qvec_core::runner::Runner` trains for the given episodes; steps/s is steps over
//! wall time. Nodes: mock_sim and one agent process per arm (the binaries beside this one) over
//! DDS on loopback; steps/s is the sim's steps over its wall time from the first step to the last
//! (process start-up and discovery excluded). Negotiation latency: per step and agent, from
//! publishing its own acting Q-values to holding every agent's. Step latency: at the sim, from
//! publishing a state to holding every agent's action (includes the agents' training exchange).

use clap::Parser;
use qvec_core::dqn::Config;
use qvec_core::games::MatrixGame;
use qvec_core::runner::Runner;
use std::path::PathBuf;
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
    /// Sim binary beside this one for the node system (mock_sim, or sim_bridge_node for MuJoCo:
    /// then --skip-inproc and time the in-process runner with qvec-sim's train_local example).
    #[arg(long, default_value = "mock_sim")]
    sim_bin: String,
    /// Extra argument for the sim (repeatable), e.g. --sim-arg=--preset --sim-arg=case1.
    #[arg(long = "sim-arg", allow_hyphen_values = true)]
    sim_args: Vec<String>,
    /// Skip the in-process reference (it only knows the matrix games).
    #[arg(long)]
    skip_inproc: bool,
    /// Keep the run folder (latency CSVs, logs) here instead of a temporary one.
    #[arg(long)]
    out: Option<PathBuf>,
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

fn stats(name: &str, mut v: Vec<u64>) {
    v.sort_unstable();
    println!(
        "{name:<34} n={:<6} p50={:>6} us  p99={:>6} us  max={:>7} us  (>1 ms: {})",
        v.len(),
        percentile(&v, 50.0),
        percentile(&v, 99.0),
        v.last().copied().unwrap_or(0),
        v.iter().filter(|&&x| x > 1000).count()
    );
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let root = qvec_tools::launch::repo_root();
    let config = args.config.clone().unwrap_or_else(|| root.join("nodes/config/mock.toml"));
    let cfg = Config::from_toml_str(&std::fs::read_to_string(&config)?)?;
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

    // In-process reference.
    let mock = args.sim_bin == "mock_sim";
    let t = Instant::now();
    let mut steps = 0u64;
    let mut joints = Vec::new();
    if mock && !args.skip_inproc {
        let mut runner = Runner::new(MatrixGame::preset(&args.game)?, &cfg)?;
        let progress = qvec_tools::progress::Progress::new("in-process", "episodes", args.episodes, false);
        for _ in 0..args.episodes {
            let log = runner.train_episode()?;
            steps += log.record.steps;
            joints.extend(log.record.joints);
            progress.inc(1);
        }
        progress.finish();
    }
    let inproc_s = t.elapsed().as_secs_f64().max(1e-9);
    let inproc_sps = steps as f64 / inproc_s;

    // Node system.
    let common = |v: &mut Vec<String>| {
        v.extend(["--domain-id".into(), args.domain_id.to_string(), "--run-id".into(), "bench".into()]);
    };
    let mut sim_args: Vec<String> = if mock { vec!["--game".into(), args.game.clone()] } else { Vec::new() };
    sim_args.extend(args.sim_args.iter().cloned());
    sim_args.extend([
        "--episodes".to_string(),
        args.episodes.to_string(),
        "--progress-every".into(),
        "0".into(),
        "--joint-log".into(),
        out.join("joints.csv").display().to_string(),
        "--step-latency-csv".into(),
        out.join("step_latency.csv").display().to_string(),
    ]);
    common(&mut sim_args);
    let _ = std::fs::remove_file(out.join("joints.csv"));
    // Started as every run's nodes are (qvec_tools::launch).
    let opts = SpawnOptions::default();
    let mut children = Vec::new();
    let spec = |name: &str, program: &str, args: Vec<String>| NodeSpec { name: name.into(), program: bin_dir.join(program).display().to_string(), args };
    children.push(NodeProc::spawn(&spec("sim", &args.sim_bin, sim_args.clone()), &out.join("sim.log"), &opts)?);
    for i in 0..2 {
        let lat = out.join(format!("latency{i}.csv"));
        let _ = std::fs::remove_file(&lat);
        let mut a = vec![
            "--agent-id".to_string(),
            i.to_string(),
            "--config".into(),
            config.display().to_string(),
            "--latency-csv".into(),
            lat.display().to_string(),
        ];
        common(&mut a);
        children.push(NodeProc::spawn(&spec(&format!("agent{i}"), "agent", a), &out.join(format!("agent{i}.log")), &opts)?);
    }
    // Progress from the sim's joint log (one row per step; the first column is the episode).
    let progress = qvec_tools::progress::Progress::new("node system", "episodes", args.episodes, false);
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
    progress.set_position(args.episodes);
    progress.finish();
    let summary = std::fs::read_to_string(out.join("sim.log"))?;
    let line = summary.lines().find(|l| l.starts_with("summary:")).ok_or_else(|| anyhow::anyhow!("no summary from mock_sim"))?;
    let field = |k: &str| -> f64 {
        line.split_whitespace().find_map(|w| w.strip_prefix(&format!("{k}="))).and_then(|v| v.parse().ok()).unwrap_or(0.0)
    };
    let node_sps = field("steps_per_s");
    let node_joints: Vec<usize> = std::fs::read_to_string(out.join("joints.csv"))?
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2)?.parse().ok())
        .collect();

    let what = if mock { format!("game {}", args.game) } else { format!("{} {:?}", args.sim_bin, args.sim_args) };
    println!(
        "bench_nodes: {what}, {} episodes ({} steps), operator {}, hidden {:?}, batch {}",
        args.episodes,
        field("steps"),
        cfg.operator,
        cfg.hidden,
        cfg.batch_size
    );
    if steps > 0 {
        println!("in-process runner                  {inproc_sps:>8.1} steps/s ({inproc_s:.2} s)");
        println!("node system ({} + 2 agents)  {node_sps:>8.1} steps/s ({:.2} s)  ratio {:.2}x", args.sim_bin, field("wall_s"), node_sps / inproc_sps);
    } else {
        println!("node system ({} + 2 agents)  {node_sps:>8.1} steps/s ({:.2} s)", args.sim_bin, field("wall_s"));
    }
    let mut neg = Vec::new();
    for i in 0..2 {
        neg.extend(read_latencies(&out.join(format!("latency{i}.csv")), 2));
    }
    stats("negotiation (acting Q exchange)", neg);
    stats("sim step (state -> all actions)", read_latencies(&out.join("step_latency.csv"), 2));
    if steps > 0 {
        println!("resends {}; joint actions identical to in-process: {}", field("resends"), node_joints == joints);
    } else {
        println!("resends {}", field("resends"));
    }
    Ok(())
}
