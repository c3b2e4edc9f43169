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
    /// Per-episode course of a MuJoCo run's bag: pot height, tilt and each arm's joint-2 travel
    /// over the control steps, one line per episode (left arm orange, right green, pot blue).
    EpisodePlot {
        bag: PathBuf,
        /// Output file (.png or .svg).
        #[arg(long)]
        out: PathBuf,
        /// Only these episodes (repeatable; default all).
        #[arg(long = "episode")]
        episodes: Vec<u64>,
        /// Width,height in pixels.
        #[arg(long, default_value = "900,700")]
        size: String,
    },
    /// One control step's timeline from the bag's write and receive timestamps: the critical
    /// path through the nodes (deliveries, the agents' work, the operator, physics), per step
    /// with and without an update (qvec_tools::timeline).
    Timeline {
        bag: PathBuf,
        /// Leave out the episodes before this one (start-up).
        #[arg(long, default_value_t = 1)]
        from_episode: u64,
        /// Also write the figures as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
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
        Cmd::EpisodePlot { bag, out, episodes, size } => {
            let b = qvec_bag::Bag::open(&bag)?;
            let mut courses = qvec_tools::plot::courses_of_bag(&b)?;
            if !episodes.is_empty() {
                let have: Vec<u64> = courses.iter().map(|c| c.episode).collect();
                if let Some(e) = episodes.iter().find(|e| !have.contains(e)) {
                    anyhow::bail!("--episode {e}: {} holds episodes {have:?}", bag.display());
                }
                courses.retain(|c| episodes.contains(&c.episode));
            }
            let (w, h) = size
                .split_once(',')
                .and_then(|(a, b)| Some((a.trim().parse::<u32>().ok()?, b.trim().parse::<u32>().ok()?)))
                .ok_or_else(|| anyhow::anyhow!("--size {size:?}: expected W,H in pixels"))?;
            let title = format!("{}: {} episode(s)", bag.file_stem().unwrap_or_default().to_string_lossy(), courses.len());
            qvec_tools::plot::plot_episodes(&courses, &title, &out, (w, h))?;
            println!("wrote {}", out.display());
        }
        Cmd::Timeline { bag, from_episode, json } => {
            let b = qvec_bag::Bag::open(&bag)?;
            let t = qvec_tools::timeline::timeline(&b, from_episode)?;
            println!("{}: {} agents, episodes from {from_episode}\n", bag.display(), t.agents);
            let profile = b.metadata_named(qvec_bag::RUN_METADATA).and_then(|m| m.get("record_profile")).map(String::as_str).unwrap_or("all");
            if profile != "all" {
                println!(
                    "note: recorded with profile {profile:?}, without the training Q-values: steps with an update cannot be told apart, \
                     and each update is inside \"observe\". Record with `--record-profile all` for the whole timeline.\n"
                );
            }
            print!("{}", t.markdown());
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&t)? + "\n")?;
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
