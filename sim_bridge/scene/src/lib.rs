//! qvec-arms' MuJoCo scene: UR5e arms lifting a pot (two: the paper's section IV; n: generated), as a
//! [`qvec_core::env::Environment`], plus the payoff probe that predicts what each operator
//! should learn on it, the physics audit, the behaviour classes and an offscreen renderer
//! ([`render`]). It depends on the core
//! only: no DDS, no bags (the tools read bags into [`behaviour::Series`]).
//!
//! ```no_run
//! use qvec_core::env::Environment;
//! use qvec_scene::{SceneConfig, PotLift};
//! let mut env = PotLift::new(SceneConfig::preset("case1").unwrap(), 7).unwrap();
//! let s0 = env.reset(0).unwrap();
//! let step = env.step(&[qvec_scene::LIFT, qvec_scene::LIFT]).unwrap();
//! ```

pub mod audit;
pub mod behaviour;
pub mod config;
pub mod env;
pub mod grasp;
pub mod mjcf;
pub mod probe;
pub mod render;
pub mod robot;
pub mod root;
pub mod viewer;

pub use config::{ControllerGains, Preset, PresetScene, RewardWeights, SceneChoice, SceneConfig};
pub use env::{diagnostics, PotLift, PotReading, Snapshot, ARM_ACTIONS, ARM_DIAGNOSTICS, GRASP_KEY, LIFT, REWARD_TERMS, lifts};
pub use mjcf::arm_names;
