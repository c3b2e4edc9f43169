//! The contract between the launcher and the node binaries: each node's command line is one
//! struct here, which the node parses (clap) and the launcher, the benchmark and the tests turn
//! into argv with [`to_argv`], the one function that writes a node's command line.
//!
//! | binary            | arguments                 | shared parts flattened in                  |
//! |-------------------|---------------------------|--------------------------------------------|
//! | `agent`           | [`AgentArgs`]             | [`RunArgs`] ([`DdsArgs`]), [`ConfigArgs`]  |
//! | `mock_sim`        | [`MockSimArgs`]           | [`SimArgs`] ([`RunArgs`])                   |
//! | `sim_bridge_node` | [`SimBridgeArgs`]         | [`SimArgs`] ([`RunArgs`])                   |
//! | `recorder`        | [`RecorderArgs`]          | [`DdsArgs`], [`ConfigArgs`]                 |
//! | `replay republish`| [`RepublishArgs`]         | [`DdsArgs`]                                 |
//!
//! A new option goes into its struct (with a doc comment, which is its `--help`); the round-trip
//! tests (struct -> argv -> parse -> equal) keep [`to_argv`] and the parser in step.

pub mod agent;
pub mod config;
pub mod dds;
pub mod recorder;
pub mod replay;
pub mod sim;
pub mod sim_msgs;

pub use agent::{AgentArgs, Fault};

/// The exit status of a node that did not stop within its grace after SIGINT or SIGTERM and was
/// ended by its own watchdog (`qvec_nodes::stop`); its last error line says what it was stuck in.
pub const EXIT_STUCK: i32 = 3;
pub use config::ConfigArgs;
pub use dds::{DdsArgs, DdsSettings, RunArgs};
pub use recorder::RecorderArgs;
pub use replay::RepublishArgs;
pub use sim::{Durations, GameSource, MockSimArgs, SimArgs, SimBridgeArgs, SimReport};

use clap::{ArgAction, CommandFactory};
use serde::Serialize;
use serde_json::Value;

/// The command line (without the program name) that parses back into `args`: every option
/// whose value is set, as `--long=value` (so values starting with '-' need no escaping),
/// repeated for lists; flags only when true; positional arguments first.
///
/// Values are written by the field's serde form: numbers, strings, paths, and enums as their
/// command-line names (the types here serialise so).
pub fn to_argv<T: Serialize + CommandFactory>(args: &T) -> Vec<String> {
    let value = serde_json::to_value(args).expect("node arguments serialise to JSON");
    let Value::Object(fields) = value else { panic!("node arguments are a struct") };
    let cmd = T::command();
    let mut positional = Vec::new();
    let mut options = Vec::new();
    for arg in cmd.get_arguments() {
        let id = arg.get_id().as_str();
        if matches!(arg.get_action(), ArgAction::Help | ArgAction::HelpShort | ArgAction::HelpLong | ArgAction::Version) {
            continue;
        }
        let v = fields.get(id).unwrap_or_else(|| panic!("{}: argument {id} has no field of that name", cmd.get_name()));
        let Some(long) = arg.get_long() else {
            positional.extend(scalars(id, v));
            continue;
        };
        match (arg.get_action(), v) {
            (ArgAction::SetTrue, Value::Bool(b)) => {
                if *b {
                    options.push(format!("--{long}"));
                }
            }
            (ArgAction::SetTrue, other) => panic!("{}: flag {id} serialised as {other}", cmd.get_name()),
            _ => options.extend(scalars(id, v).into_iter().map(|s| format!("--{long}={s}"))),
        }
    }
    positional.extend(options);
    positional
}

/// A field's value as command-line words: none for an absent option, one per list element.
fn scalars(id: &str, v: &Value) -> Vec<String> {
    match v {
        Value::Null => Vec::new(),
        Value::Array(items) => items.iter().flat_map(|x| scalars(id, x)).collect(),
        Value::String(s) => vec![s.clone()],
        Value::Number(n) => vec![n.to_string()],
        Value::Bool(b) => vec![b.to_string()],
        Value::Object(_) => panic!("argument {id}: a nested struct must be flattened (#[command(flatten)] and #[serde(flatten)])"),
    }
}

/// The defaults of an argument struct: what a command line with none of its options parses to.
pub fn defaults<T: clap::Args + clap::FromArgMatches>() -> T {
    let cmd = T::augment_args(clap::Command::new("defaults"));
    let m = cmd.try_get_matches_from(["defaults"]).expect("every argument of this struct has a default");
    T::from_arg_matches(&m).expect("defaults parse")
}

/// Parses `argv` (without the program name) as `T`, as the node binary would.
pub fn parse<T: clap::Parser>(program: &str, argv: &[String]) -> Result<T, clap::Error> {
    T::try_parse_from(std::iter::once(program.to_string()).chain(argv.iter().cloned()))
}

#[cfg(test)]
pub(crate) fn assert_round_trip<T: clap::Parser + Serialize + PartialEq + std::fmt::Debug>(program: &str, x: &T) {
    let argv = to_argv(x);
    let back: T = parse(program, &argv).unwrap_or_else(|e| panic!("{program} {argv:?} does not parse: {e}"));
    assert_eq!(&back, x, "{program} {argv:?}");
}

/// The command line of one of the run's node binaries.
#[derive(Clone, Debug, PartialEq)]
pub enum NodeCommand {
    Agent(AgentArgs),
    MockSim(MockSimArgs),
    SimBridge(SimBridgeArgs),
    Recorder(RecorderArgs),
    /// `replay republish`.
    Republish(RepublishArgs),
}

impl NodeCommand {
    /// The binary's name (in the build's target folder).
    pub fn program(&self) -> &'static str {
        match self {
            NodeCommand::Agent(_) => "agent",
            NodeCommand::MockSim(_) => "mock_sim",
            NodeCommand::SimBridge(_) => "sim_bridge_node",
            NodeCommand::Recorder(_) => "recorder",
            NodeCommand::Republish(_) => "replay",
        }
    }

    /// Its arguments ([`to_argv`]).
    pub fn argv(&self) -> Vec<String> {
        match self {
            NodeCommand::Agent(a) => to_argv(a),
            NodeCommand::MockSim(a) => to_argv(a),
            NodeCommand::SimBridge(a) => to_argv(a),
            NodeCommand::Recorder(a) => to_argv(a),
            NodeCommand::Republish(a) => std::iter::once("republish".to_string()).chain(to_argv(a)).collect(),
        }
    }
}
