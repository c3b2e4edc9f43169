//! `agent`: one arm's learner of a run.

use crate::{ConfigArgs, RunArgs};
use serde::Serialize;
use std::path::PathBuf;

/// Values per training Q-value message by default: 4 KB of f32, so that two arms' batch of 64 x
/// 16 Q-values goes in one message. Each message costs every agent CPU to send or take, more than
/// its bytes do (docs/performance.md, "Use of the cores"); on one host it is one datagram, and
/// across a 1500-byte link RustDDS sends it as fragments, which the vendored copy reassembles
/// without stalling (tests/discovery.rs).
pub const TRAINING_MSG_FLOATS: u32 = 1024;

#[derive(Clone, Debug, PartialEq, Eq, Serialize, clap::Parser)]
#[command(name = "agent", about = "One Q-vector DQN agent (one arm) of a qvec-arms run, over DDS.")]
pub struct AgentArgs {
    /// This agent's index (0 = left arm).
    #[arg(long)]
    pub agent_id: usize,
    #[command(flatten)]
    #[serde(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    #[serde(flatten)]
    pub cfg: ConfigArgs,
    /// Folder for checkpoints (agent<i>-ep<E>.ckpt after episode E, agent<i>-last.ckpt at exit).
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Checkpoint every this many episodes (0: only at exit).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Continue from this checkpoint (the sim must start at the episode after it).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Greedy evaluation: no exploration, no learning (use with --resume).
    #[arg(long)]
    pub eval: bool,
    /// Per-episode CSV of returns (all agents and total), epsilon, updates, loss, mean Q,
    /// the operator's outcome counts.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the per-episode figures as TensorBoard scalars into this folder too.
    #[arg(long)]
    pub tensorboard: Option<PathBuf>,
    /// Write Agent::weights_bytes() here at exit (bitwise comparisons).
    #[arg(long)]
    pub weights_out: Option<PathBuf>,
    /// Per-step negotiation latencies (microseconds) to this CSV (benchmarks).
    #[arg(long)]
    pub latency_csv: Option<PathBuf>,
    /// At most this many values per training Q-value message (the batch goes in parts).
    #[arg(long, default_value_t = TRAINING_MSG_FLOATS, value_parser = clap::value_parser!(u32).range(1..))]
    pub training_part_floats: u32,
    /// Fault injection for the system tests (never in a real run): see [`Fault`].
    #[arg(long, hide = true)]
    pub fault: Option<Fault>,
}

/// A deliberate misbehaviour of a real agent (its own participant, pinned by its peers), so that
/// the tests can show what its peers do with bad contents from a trusted writer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// Before each acting Q-value message of episode 0, also send one for the same position
    /// with one value too few: every peer must reject it by its contents and go on.
    ShortActingQ,
    /// Before each acting Q-value message of episode 0, also send one whose values include a
    /// NaN: rejected by content too.
    NanActingQ,
    /// At episode 1, block for ever in the write of the acting Q-values, as a DDS call that never
    /// returns would: on SIGINT or SIGTERM the node's watchdog must end it, naming the write.
    HangInDds,
    /// [`Fault::HangInDds`] with SIGINT and SIGTERM ignored, as a process no signal reaches: only
    /// its launcher's SIGKILL ends it.
    HangDeaf,
}

impl AgentArgs {
    /// Agent `agent_id` of the run `run` with the configuration `cfg`, every other option at its
    /// default.
    pub fn new(agent_id: usize, run: RunArgs, cfg: ConfigArgs) -> Self {
        let mut a: Self = crate::parse("agent", &["--agent-id=0".to_string()]).expect("defaults parse");
        a.agent_id = agent_id;
        a.run = run;
        a.cfg = cfg;
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qvec_core::{Method, Operator};
    use qvec_msgs::discovery::DiscoveryRange;

    #[test]
    fn round_trip() {
        let mut run = RunArgs::on(61, "r-1");
        run.dds.discovery = Some(DiscoveryRange::SystemDefault);
        run.dds.keystore = Some("/tmp/ks dir".into());
        run.dds.enclave = Some("/qvec/agent_1".into());
        run.namespace = "/other".into();
        (run.peer_timeout_ms, run.start_timeout_ms, run.heartbeat_ms, run.unpinned) = (1, 2, 3, true);
        let cfg = ConfigArgs {
            config: Some("c.toml".into()),
            sets: vec!["gamma=0.5".into(), "hidden=[8, 8]".into()],
            method: Some(Method::QVector(Operator::Maximin)),
            seed: Some(u64::MAX),
        };
        let a = AgentArgs {
            checkpoint_dir: Some("ck".into()),
            checkpoint_every: 0,
            resume: Some("-weird.ckpt".into()),
            eval: true,
            csv: Some("a.csv".into()),
            tensorboard: Some("tb dir".into()),
            weights_out: Some("w.bin".into()),
            latency_csv: Some("l.csv".into()),
            training_part_floats: 7,
            fault: Some(Fault::NanActingQ),
            ..AgentArgs::new(3, run, cfg)
        };
        crate::assert_round_trip("agent", &a);
        crate::assert_round_trip("agent", &AgentArgs::new(0, RunArgs::default(), ConfigArgs::default()));
        crate::assert_round_trip("agent", &AgentArgs { cfg: ConfigArgs { method: Some(Method::Independent), ..ConfigArgs::default() }, ..a });
    }
}
