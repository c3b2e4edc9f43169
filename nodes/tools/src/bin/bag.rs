//! `bag summary BAG`, `bag plot IN... -o OUT`, `bag recover IN OUT`.
use clap::{Parser, Subcommand};
use qvec_bag::{self as bag, Bag, WriterOptions};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "bag", about = "Inspect, plot and repair qvec-arms MCAP bags.")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Episodes, steps, returns per agent and total, message counts per topic, duration, run config.
    Summary {
        bag: PathBuf,
        /// Print long metadata values (the config TOML, the env spec) in full.
        #[arg(long)]
        full: bool,
        /// Summarise a damaged bag up to its damage instead of refusing it.
        #[arg(long)]
        lenient: bool,
    },
    /// Per-episode returns (left arm orange, right arm green, total blue), PNG and/or SVG.
    Plot(qvec_tools::plot::PlotArgs),
    /// Rewrite a truncated or damaged bag (e.g. after SIGKILL) as a complete one: every
    /// message of every complete chunk before the damage.
    Recover { input: PathBuf, output: PathBuf },
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Summary { bag: path, full, lenient } => {
            let b = if lenient { Bag::open_lenient(&path)? } else { Bag::open(&path)? };
            print!("{}", bag::summary::render(&b)?);
            if full {
                for (name, m) in &b.metadata {
                    for (k, v) in m {
                        if v.contains('\n') || v.len() > 100 {
                            println!("--- {name}.{k}\n{}", v.trim_end());
                        }
                    }
                }
            }
        }
        Cmd::Plot(a) => {
            for p in qvec_tools::plot::plot(&a)? {
                println!("wrote {}", p.display());
            }
        }
        Cmd::Recover { input, output } => {
            let r = bag::recover(&input, &output, &WriterOptions::default())?;
            match &r.damage {
                None => println!("{} was complete; copied {} messages to {}", input.display(), r.messages, output.display()),
                Some(d) => println!(
                    "{}: readable up to byte {} ({}); wrote {} messages of {} complete chunks and {} metadata records to {}",
                    input.display(),
                    d.offset,
                    d.detail,
                    r.messages,
                    r.chunks,
                    r.metadata,
                    output.display()
                ),
            }
        }
    }
    Ok(())
}
