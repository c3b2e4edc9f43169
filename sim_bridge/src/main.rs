//! `sim_bridge`: the scene's command line (payoff probe, benchmark). The DDS bridge node
//! lives beside it and drives the same `TwoArmLift`.

use std::time::Instant;

use anyhow::{anyhow, Result};
use clap::{Parser, Subcommand};
use qvec_core::env::Environment;
use qvec_sim::{probe, SceneConfig, TwoArmLift, LIFT};

#[derive(Parser)]
#[command(about = "Two-arm pot-lift scene: payoff probe and benchmark")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Empirical 2x2 stage game of the four constant policies and the operators' picks.
    Probe {
        /// Cost vector c = (c1, c2), e.g. "-5,-5".
        #[arg(long, allow_hyphen_values = true)]
        costs: Option<String>,
        /// Scene preset (case1, case2); --costs overrides its costs.
        #[arg(long, default_value = "case1")]
        preset: String,
        #[arg(long, default_value_t = 3)]
        seeds: u64,
    },
    /// Control steps/s of the environment vs raw mj_step/s x substeps, single thread.
    Bench {
        #[arg(long, default_value_t = 4)]
        episodes: u64,
    },
}

fn parse_costs(s: &str) -> Result<[f64; 2]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| anyhow!("--costs {s:?}: {x:?} is not a number ({e})")))
        .collect::<Result<_>>()?;
    match v.as_slice() {
        [a, b] => Ok([*a, *b]),
        _ => Err(anyhow!("--costs {s:?} has {} values; expected two, \"c1,c2\"", v.len())),
    }
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Probe { costs, preset, seeds } => {
            let mut cfg = SceneConfig::preset(&preset)?;
            if let Some(c) = costs {
                cfg = cfg.with_costs(parse_costs(&c)?);
            }
            let t = Instant::now();
            let game = probe::stage_game(&cfg, seeds)?;
            print!("{}", game.render());
            println!("({} seeds, {:.1} s)", seeds, t.elapsed().as_secs_f64());
        }
        Cmd::Bench { episodes } => {
            let cfg = SceneConfig::default();
            let substeps = cfg.substeps as u64;
            let horizon = cfg.horizon;
            let mut env = TwoArmLift::new(cfg, 0)?;
            // Both arms lifting: the scene's busiest contact set. Resets (settle phase) are
            // timed apart. The raw baseline replays each episode's logged ctrl vectors through
            // bare mj_step from the same reset state, so both see the same trajectory.
            let (mut env_s, mut raw_s, mut reset_s) = (0.0, 0.0, 0.0);
            for ep in 0..episodes {
                let t = Instant::now();
                env.reset(ep)?;
                reset_s += t.elapsed().as_secs_f64();
                let t = Instant::now();
                for _ in 0..horizon {
                    env.step(&[LIFT, LIFT])?;
                }
                env_s += t.elapsed().as_secs_f64();
                env.reset(ep)?;
                env.log_ctrl(true);
                for _ in 0..horizon {
                    env.step(&[LIFT, LIFT])?;
                }
                let log = env.log_ctrl(false).expect("log was on");
                env.reset(ep)?;
                let t = Instant::now();
                env.replay_raw(&log);
                raw_s += t.elapsed().as_secs_f64();
            }
            let steps = episodes * horizon;
            let env_rate = steps as f64 / env_s;
            let raw_rate = (steps * substeps) as f64 / raw_s;
            println!("environment: {env_rate:.1} control steps/s ({steps} steps, {substeps} substeps each)");
            println!("raw mj_step: {raw_rate:.0} steps/s = {:.1} control steps/s", raw_rate / substeps as f64);
            println!("environment / raw: {:.3}", env_rate / (raw_rate / substeps as f64));
            println!("reset (settle phase): {:.1} ms each", 1e3 * reset_s / episodes as f64);
        }
    }
    Ok(())
}
