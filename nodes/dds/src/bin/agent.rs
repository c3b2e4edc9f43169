//! `agent --agent-id I [--config cfg.toml] [--set key=value ...]`: one arm's learner over DDS.
use clap::Parser;
use qvec_nodes::agent::{run, AgentArgs, AgentExit};

fn main() -> std::process::ExitCode {
    qvec_nodes::init_logging("agent");
    let args = AgentArgs::parse();
    match run(args) {
        Ok(AgentExit::Finished) | Ok(AgentExit::Interrupted) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            qvec_nodes::report!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
