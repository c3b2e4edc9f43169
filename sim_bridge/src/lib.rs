//! qvec-arms' MuJoCo scene: two UR5e arms lifting a pot (the paper's section IV), as a
//! [`qvec_core::env::Environment`], plus the payoff probe that predicts what each operator
//! should learn on it.
//!
//! ```no_run
//! use qvec_core::env::Environment;
//! use qvec_sim::{SceneConfig, TwoArmLift};
//! let mut env = TwoArmLift::new(SceneConfig::preset("case1").unwrap(), 7).unwrap();
//! let s0 = env.reset(0).unwrap();
//! let step = env.step(&[qvec_sim::LIFT, qvec_sim::LIFT]).unwrap();
//! ```

pub mod audit;
pub mod behaviour;
pub mod config;
pub mod env;
pub mod probe;
pub mod resim;

pub use config::{ControllerGains, RewardWeights, SceneConfig, PRESETS};
pub use env::{PotReading, TwoArmLift, ARM_ACTIONS, DIAGNOSTICS, GRASP_KEY, LIFT, REWARD_TERMS};
