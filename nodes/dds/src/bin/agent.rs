//! `agent --agent-id I [--config cfg.toml] [--set key=value ...]`: one arm's learner over DDS.
use clap::Parser;
use qvec_nodes::agent::{run, AgentArgs, AgentExit};

fn main() {
    qvec_nodes::init_logging("agent");
    let args = AgentArgs::parse();
    qvec_nodes::stop::end(match run(args) {
        Ok(AgentExit::Finished) | Ok(AgentExit::Interrupted) => 0,
        Err(e) => {
            qvec_nodes::report!("error: {e:#}");
            1
        }
    })
}
