//! In-process training on the MuJoCo scene (the reference the node system matches bit for
//! bit), for tuning: `cargo run --release -p qvec-sim --example train_local -- --costs=-5,-5
//! --operator max --episodes 60`. Prints per-episode returns and the greedy episode's
//! joint-2 travel and pot height.

use clap::Parser;
use qvec_core::runner::Runner;
use qvec_core::{Config, Environment};
use qvec_scene::config::SceneConfig;
use qvec_scene::env::PotLift;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value = "-5,-5")]
    costs: String,
    #[arg(long, default_value = "nash")]
    operator: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 60)]
    episodes: u64,
    /// Core config overrides key=value.
    #[arg(long = "set")]
    sets: Vec<String>,
    /// Print each agent's Q table at these steps of the greedy episode (repeatable).
    #[arg(long = "show-q")]
    show_q: Vec<usize>,
    /// Scene config overrides as TOML lines, e.g. 'weights.height = 30' (dotted keys).
    #[arg(long = "scene")]
    scene: Vec<String>,
    /// Open MuJoCo's viewer on the scene (where a display exists), as robosuite's has_renderer.
    #[arg(long)]
    viewer: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let scene = SceneConfig::default()
        .with_costs(qvec_scene::config::parse_costs(&args.costs)?.to_vec())
        .patched(&args.scene)?;
    let mut cfg = Config { seed: args.seed, ..Config::default() };
    cfg.set("operator", &args.operator)?;
    for s in &args.sets {
        cfg.set_pair(s)?;
    }
    let env = qvec_scene::viewer::Viewed::new(PotLift::new(scene, args.seed)?, args.viewer);
    let names = env.spec().diagnostics.clone();
    let col = |n: &str| names.iter().position(|x| x == n).unwrap();
    let mut runner = Runner::new(env, &cfg)?;
    let t0 = std::time::Instant::now();
    for _ in 0..args.episodes {
        let log = runner.train_episode()?;
        let d = &log.final_diagnostics;
        println!(
            "ep {:>4} eps {:.2} R=({:>8.1},{:>8.1}) loss {:>8.3} h {:.3} tilt {:>5.1} j2=({:.2},{:.2}) j3=({:.2},{:.2}) {:.0}s",
            log.record.episode, log.record.epsilon, log.record.returns[0], log.record.returns[1], log.record.mean_loss,
            d[col("pot_height")], d[col("tilt_deg")], d[col("left_j2_travel")], d[col("right_j2_travel")],
            d[col("left_j3_travel")], d[col("right_j3_travel")], t0.elapsed().as_secs_f64()
        );
    }
    let log = runner.greedy_episode(1_000_000)?;
    let d = &log.final_diagnostics;
    println!(
        "GREEDY R=({:.1},{:.1}) h {:.3} tilt {:.1} j2=({:.2},{:.2}) j3=({:.2},{:.2})",
        log.record.returns[0], log.record.returns[1], d[col("pot_height")], d[col("tilt_deg")],
        d[col("left_j2_travel")], d[col("right_j2_travel")], d[col("left_j3_travel")], d[col("right_j3_travel")]
    );
    let space = runner.agents[0].space().clone();
    let acts: Vec<String> = log.record.joints.iter().map(|&j| format!("{:?}", space.decode(j))).collect();
    println!("GREEDY joints: {}", acts.join(" "));
    // Each agent's learned one-step game (rows: left action, columns: right action) at states
    // of the greedy path: what its operator choice rests on.
    if !args.show_q.is_empty() {
        use qvec_core::env::Environment;
        let mut state = runner.env.reset(1_000_000)?;
        for (t, &j) in log.record.joints.iter().enumerate() {
            if args.show_q.contains(&t) {
                for (i, a) in runner.agents.iter().enumerate() {
                    let q = a.q_values(&state);
                    let rows: Vec<String> = q
                        .chunks(space.stride(0)).map(|r| r.iter().map(|v| format!("{v:7.2}")).collect::<Vec<_>>().join(" ")).collect();
                    println!("Q step {t} agent {i}: [{}]", rows.join(" | "));
                }
            }
            state = runner.env.step(&space.decode(j))?.state;
        }
    }
    Ok(())
}
