//! DDS nodes of qvec-arms: the wiring every node shares, and the agent and mock-sim programs.
//!
//! - [`dds`]: domain, namespace, topic names and QoS (defined once), the node and its inbox.
//! - [`discovery`]: the discovery range by ROS 2's rules (loopback by default) and the one place
//!   every DDS participant is built.
//! - [`inbox`]: message validation, counts of ignored messages, the Q-value store and its ordering.
//! - [`pins`]: which DDS participant may speak for which node of a run (pinned at the start).
//! - [`stop`]: SIGINT/SIGTERM, and the watchdog that ends a node stuck past its grace.
//! - [`session`]: a node of a run: status/heartbeats, peers, shutdown on SIGINT/SIGTERM, and the
//!   "gather every agent's Q-values for (run, episode, step, round)" wait with its timeout.
//! - [`agent`], [`sim`]: the two sides of the lock-step protocol (see `docs/` and each module).
//!
//! The binaries in `src/bin/` are thin: argument parsing, then [`agent::run`] / [`sim::run`].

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
        // which panics on the same broken pipe and took the node down with its bag unfinished.
        .log_internal_errors(false)
        .try_init();
    tracing::debug!("{prefix} logging started");
}
