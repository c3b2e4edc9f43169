//! `replay republish BAG [--speed F | --fast]`: publish a bag's messages on DDS with their
//! recorded timing. `replay resim BAG ...`: re-simulate its episodes in MuJoCo (runs
//! `sim_bridge resim`, which lives with the MuJoCo scene).
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "replay", about = "Replay a qvec-arms bag: republish it on DDS, or re-simulate it in MuJoCo.")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Publish the bag's messages on DDS with the recorded timing (or --speed F, --fast).
    Republish(qvec_nodes::replay::RepublishArgs),
    /// Feed the recorded joint actions to the MuJoCo sim and check every state and reward
    /// (the same as `sim_bridge resim BAG ...`; arguments are passed on).
    #[command(disable_help_flag = true)]
    Resim {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

fn main() -> std::process::ExitCode {
    qvec_nodes::init_logging("replay");
    match Cli::parse().cmd {
        Cmd::Republish(a) => {
            let Some(stop) = qvec_nodes::stop::on_signals_or_report("replay") else { return std::process::ExitCode::FAILURE };
            match qvec_nodes::replay::republish(&a, stop) {
                Ok(r) => {
                    let topics: Vec<String> = r.per_topic.iter().map(|(t, n)| format!("{t} {n}")).collect();
                    qvec_nodes::say!(
                        "republished {} messages in {:.2} s (recorded span {:.2} s): {}",
                        r.published,
                        r.wall_s,
                        r.recorded_s,
                        topics.join(", ")
                    );
                    std::process::ExitCode::SUCCESS
                }
                Err(e) => {
                    qvec_nodes::report!("error: {e:#}");
                    std::process::ExitCode::FAILURE
                }
            }
        }
        Cmd::Resim { args } => {
            // sim_bridge sits beside this binary (same target folder), else on PATH.
            let exe = std::env::current_exe().ok().and_then(|p| p.parent().map(|d| d.join("sim_bridge")));
            let prog = exe.filter(|p| p.exists()).unwrap_or_else(|| "sim_bridge".into());
            let mut cmd = std::process::Command::new(&prog);
            cmd.arg("resim").args(&args);
            use std::os::unix::process::CommandExt;
            let e = cmd.exec();
            qvec_nodes::report!(
                "error: cannot run {} ({e}); build it with `cargo build -p qvec-sim` (re-simulation needs MuJoCo)",
                prog.display()
            );
            std::process::ExitCode::FAILURE
        }
    }
}
