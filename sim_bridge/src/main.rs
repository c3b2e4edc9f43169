//! `sim_bridge`: the scene's command line (payoff probe, benchmark). The DDS bridge node
//! lives beside it and drives the same `TwoArmLift`.

use std::time::Instant;

use anyhow::{anyhow, Result};
use clap::{Parser, Subcommand};
use qvec_core::env::Environment;
use qvec_sim::{env::raw_steps, probe, SceneConfig, TwoArmLift, LIFT};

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
        #[arg(long, default_value_t = 400)]
        steps: u64,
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
        Cmd::Bench { steps } => {
            let cfg = SceneConfig::default();
            let substeps = cfg.substeps as u64;
            let mut env = TwoArmLift::new(cfg, 0)?;
            // Both arms lifting: the scene's busiest contact set. Resets (settle phase) are
            // timed apart so the ratio compares like with like.
            let mut reset_s = 0.0;
            let mut resets = 0u64;
            let mut t_reset = Instant::now();
            env.reset(0)?;
            reset_s += t_reset.elapsed().as_secs_f64();
            resets += 1;
            let mut in_loop_reset_s = 0.0;
            let t = Instant::now();
            let mut done = 0;
            while done < steps {
                let s = env.step(&[LIFT, LIFT])?;
                done += 1;
                if s.done() && done < steps {
                    t_reset = Instant::now();
                    env.reset(done)?;
                    let r = t_reset.elapsed().as_secs_f64();
                    reset_s += r;
                    in_loop_reset_s += r;
                    resets += 1;
                }
            }
            let env_s = t.elapsed().as_secs_f64() - in_loop_reset_s;
            let mut env2 = TwoArmLift::new(SceneConfig::default(), 0)?;
            env2.reset(0)?;
            for _ in 0..40 {
                env2.step(&[LIFT, LIFT])?;
            }
            let t = Instant::now();
            raw_steps(&mut env2, steps * substeps);
            let raw_s = t.elapsed().as_secs_f64();
            let env_rate = steps as f64 / env_s;
            let raw_rate = (steps * substeps) as f64 / raw_s;
            println!("environment: {env_rate:.1} control steps/s ({steps} steps, {substeps} substeps each)");
            println!("reset (settle phase): {:.1} ms each ({resets} timed)", 1e3 * reset_s / resets as f64);
            println!("raw mj_step: {raw_rate:.0} steps/s = {:.1} control steps/s", raw_rate / substeps as f64);
            println!("environment / raw: {:.3}", env_rate / (raw_rate / substeps as f64));
        }
    }
    Ok(())
}
