//! The Q-vector learning core of qvec-arms (Luo, Chen, Welsh, "Multi-agent Reinforcement
//! Learning with Deep Networks for Diverse Q-Vectors").
//!
//! Pure and deterministic given a seed: no network, no clocks, and no files but the agent's
//! checkpoints ([`checkpoint`], written whole or not at all). The distributed agent
//! nodes and the in-process [`runner`] call the same functions in the same order, which is what
//! makes the two bitwise identical.
//!
//! Module map, in the order of the paper:
//! - [`space`]: the joint action space of n agents with k_i actions each.
//! - [`operators`]: the action-selection operators P_max, P_nash, P_mm (section II).
//! - [`strategies`]: distributions beyond them: correlated equilibria (LP), mixed Nash, NashConv.
//! - [`draw`]: the shared, stateless random draws every agent reproduces (ties, exploration, replay).
//! - [`net`]: per-agent dueling (or plain) Q-network.
//! - [`config`]: every hyper-parameter, its TOML form and `--set` overrides; the [`Method`].
//! - [`replay`]: the replay buffer and the shared batch draw.
//! - [`adam`]: the optimiser, written out.
//! - [`dqn`]: the agent and its update (section III, steps 1-7).
//! - [`mod@env`]: the environment trait the runner, the mock sim and the MuJoCo sim implement.
//! - [`games`]: matrix-game environments (the paper's Tables I-III, or any n-player TOML game).
//! - [`step`]: one agent's side of a control step in the paper's order, with no I/O: what the
//!   runner and the agent node both drive.
//! - [`runner`]: all agents and an environment in one process: the reference implementation.
//! - [`checkpoint`]: an agent's whole state in one file, so that a resumed run is bitwise the
//!   same as one never stopped.
//! - [`exploration`]: how often a training schedule samples the cells the operators read.

pub mod adam;
pub mod checkpoint;
pub mod config;
pub mod dqn;
pub mod draw;
pub mod env;
pub mod exploration;
pub mod games;
pub mod net;
pub mod operators;
pub mod replay;
pub mod runner;
pub mod space;
pub mod step;
pub mod strategies;

pub use config::{Config, CoreError, Exploration, Method, StepOrder};
pub use dqn::Agent;
pub use env::{EnvSpec, Environment, StepResult};
pub use operators::{Operator, Outcome, OutcomeKind, TieBreak};
pub use space::JointSpace;
