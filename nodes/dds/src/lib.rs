//! The DDS runtime of qvec-arms and its node roles: the wiring every node shares, the agent,
//! the sim side of the protocol (the mock sim's and the MuJoCo bridge's), the recorder and the
//! replay.
//!
//! The wiring, from the bottom up:
//! - [`discovery`]: the discovery range by ROS 2's rules (loopback by default) and the one place
//!   every DDS participant is built; [`security`]: DDS Security for it, from a keystore.
//! - [`dds`]: the QoS of the run's topic table ([`qvec_msgs::topics`]) and a node (one
//!   participant) whose subscriptions all feed one inbox.
//! - [`wire`]: raw CDR readers and writers, the bytes as they are on the wire (recorder, replay).
//! - [`peer`]: who is who in a run: a peer's identity and a DDS participant.
//! - [`pins`]: which DDS participant may speak for which node of a run (pinned at the start).
//! - [`inbox`]: message validation, counts of ignored messages, the Q-value store and its ordering.
//! - [`stop`]: SIGINT/SIGTERM, and the watchdog that ends a node stuck past its grace.
//! - [`session`]: a node of a run: status/heartbeats, peers, shutdown on SIGINT/SIGTERM, and the
//!   "gather every agent's Q-values for (run, episode, step, round)" wait with its timeout.
//!
//! The roles:
//! - [`agent`], [`sim`]: the two sides of the lock-step protocol (see `docs/` and each module);
//!   [`sim`] runs any [`qvec_core::Environment`], a matrix game in `mock_sim`, MuJoCo in the
//!   bridge (`sim_bridge/bridge`).
//! - [`recorder`]: every topic of a run into one bag; [`replay`]: a bag back onto DDS.
//!
//! The binaries in `src/bin/` are thin: argument parsing, then the role's `run`: `agent`
//! ([`agent::run`]), `mock_sim` ([`sim::exit_with`]), `recorder` ([`recorder::run`]), `replay`
//! ([`replay::republish`]; `replay resim` hands over to `sim_bridge resim`), and `dds_pingpong`,
//! the round trip of one acting exchange for the DDS benchmark.

pub mod agent;
pub mod dds;
pub mod discovery;
pub mod inbox;
pub mod peer;
pub mod pins;
pub mod recorder;
pub mod replay;
pub mod security;
pub mod session;
pub mod sim;
pub mod stop;
pub mod wire;

pub use dds::{run_topics, DdsNode, Topic};
pub use session::Session;

use qvec_msgs::{AgentAction, EpisodeControl, NodeStatus, QValues, SimState};

/// Everything a node can receive, in arrival order.
#[derive(Clone, Debug)]
pub enum Incoming {
    Sim(SimState),
    Action(AgentAction),
    Q(QValues),
    Control(EpisodeControl),
    Status(NodeStatus),
    /// A sample that did not decode as its topic's type.
    Undecodable { topic: String, error: String },
}

/// FNV-1a 64 of some bytes, as 16 hex digits (config digests).
pub fn digest_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a(bytes))
}

pub use qvec_core::draw::fnv1a;

/// `eprintln!` that never panics: a node whose stderr is a pipe with no reader any more (a
/// user's `| tee` killed) drops the line and carries on (`eprintln!` would panic and lose what
/// the node still has to finish, a bag or a checkpoint).
#[macro_export]
macro_rules! report {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// `println!` that never panics (see [`report!`]).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// Logging to stderr; `RUST_LOG` overrides the default level (info).
pub fn init_logging(prefix: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,rustdds=warn,ros2_client=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        // A log line that cannot be written (stderr a pipe whose reader is gone: a user's
        // `| tee` killed) is dropped; tracing-subscriber's own report of it would `eprintln!`,
        // which panics on the same broken pipe and would take the node down with its bag unfinished.
        .log_internal_errors(false)
        .try_init();
    tracing::debug!("{prefix} logging started");
}
