//! The environment trait: what the in-process runner, the mock sim and the MuJoCo sim share.
//!
//! An episode is `reset(episode)` then up to `horizon` calls of `step(joint)`. Reaching the
//! horizon is a *time-limit truncation*, not a terminal state: the step that reaches it returns
//! `truncated = true, terminal = false`, and the learner still bootstraps from the next state
//! (Pardo et al. 2018, "Time Limits in Reinforcement Learning"). `terminal = true` is reserved
//! for a real end of the task (none of our environments has one), where the target is r alone.

use serde::{Deserialize, Serialize};

/// Static description of an environment, fixed for a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Short name, e.g. "table1" or "two_arm_lift".
    pub name: String,
    /// k_i: number of discrete actions of agent i.
    pub action_sizes: Vec<usize>,
    /// Human-readable label of each action of each agent, e.g. "(-0.1, 0)".
    pub action_labels: Vec<Vec<String>>,
    /// Dimension of the state vector (12 joint angles for the arms).
    pub state_dim: usize,
    /// Names of the state entries (joint names for the arms).
    pub state_names: Vec<String>,
    /// Control steps per episode.
    pub horizon: u64,
    /// Names of the additive reward terms; `StepResult::reward_terms[i]` follows this order and
    /// sums to `rewards[i]`.
    pub reward_terms: Vec<String>,
    /// Names of the diagnostics reported beside the state (pot height, tilt, ...).
    pub diagnostics: Vec<String>,
}

impl EnvSpec {
    pub fn n_agents(&self) -> usize {
        self.action_sizes.len()
    }
}

/// The outcome of one control step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepResult {
    /// s_{t+1}.
    pub state: Vec<f32>,
    /// r^i_{t+1}, one per agent.
    pub rewards: Vec<f32>,
    /// Per agent, the reward terms in `EnvSpec::reward_terms` order.
    pub reward_terms: Vec<Vec<f32>>,
    /// Real end of the task: no bootstrapping from `state`.
    pub terminal: bool,
    /// Horizon reached: the episode ends but `state` is not terminal.
    pub truncated: bool,
    /// Values in `EnvSpec::diagnostics` order.
    pub diagnostics: Vec<f64>,
}

impl StepResult {
    pub fn done(&self) -> bool {
        self.terminal || self.truncated
    }
}

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[error("{0}")]
pub struct EnvError(pub String);

impl EnvError {
    pub fn new(msg: impl Into<String>) -> Self {
        Self(msg.into())
    }
}

/// A frame's pose in its parent frame: one tf transform.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FramePose {
    pub parent: String,
    pub child: String,
    /// m.
    pub translation: [f64; 3],
    /// Unit quaternion (w, x, y, z), MuJoCo's order.
    pub rotation: [f64; 4],
}

/// The robot model of an environment with a body, for the standard robot topics: the URDF
/// (`/robot_description`) and the frames that never move relative to their parent
/// (`/tf_static`).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    pub urdf: String,
    pub fixed_frames: Vec<FramePose>,
}

/// The robot's state now: every moving joint (`/joint_states`: rad or m, rad/s or m/s) and every
/// moving frame in its parent (`/tf`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotState {
    pub joint_names: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub frames: Vec<FramePose>,
}

/// A multi-agent environment with discrete per-agent actions. Deterministic given the seed it
/// was built with and the episode number passed to `reset`.
pub trait Environment {
    fn spec(&self) -> &EnvSpec;
    /// Start episode `episode` and return s_0.
    fn reset(&mut self, episode: u64) -> Result<Vec<f32>, EnvError>;
    /// Apply the joint action (one action index per agent).
    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError>;
    /// Diagnostics of the current state (the same names as `StepResult::diagnostics`).
    fn diagnostics(&self) -> Vec<f64> {
        Vec::new()
    }
    /// The robot model, for an environment with a body (None: a matrix game).
    fn robot_model(&self) -> Result<Option<RobotModel>, EnvError> {
        Ok(None)
    }
    /// The robot's state now, for an environment with a body.
    fn robot_state(&self) -> Option<RobotState> {
        None
    }
}

/// Checks a joint action against a spec: the error names the bad value and what was expected.
pub fn check_joint_action(spec: &EnvSpec, joint: &[usize]) -> Result<(), EnvError> {
    if joint.len() != spec.n_agents() {
        return Err(EnvError(format!(
            "joint action {joint:?} has {} components; {} expects one per agent ({})",
            joint.len(),
            spec.name,
            spec.n_agents()
        )));
    }
    for (i, (&a, &k)) in joint.iter().zip(&spec.action_sizes).enumerate() {
        if a >= k {
            return Err(EnvError(format!(
                "agent {i}'s action {a} is out of range; {} gives agent {i} actions 0..{k}",
                spec.name
            )));
        }
    }
    Ok(())
}

/// Parses a two-agent cost vector given on the command line as "c1,c2".
pub fn parse_costs(s: &str) -> Result<[f64; 2], EnvError> {
    let v = parse_cost_vector(s, 2)?;
    Ok([v[0], v[1]])
}

/// The cost vector "c1,...,cn" of `n` agents: `n` finite numbers.
pub fn parse_cost_vector(s: &str, n: usize) -> Result<Vec<f64>, EnvError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|e| EnvError::new(format!("--costs {s:?}: {x:?} is not a number ({e})")))
        })
        .collect::<Result<_, _>>()?;
    let form = (1..=n).map(|i| format!("c{i}")).collect::<Vec<_>>().join(",");
    if v.len() != n {
        return Err(EnvError::new(format!("--costs {s:?} has {} values; expected {n}, \"{form}\"", v.len())));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(EnvError::new(format!("--costs {s:?}: expected {n} finite numbers")));
    }
    Ok(v)
}

/// A scene preset: a whole MuJoCo scene, named; its name and costs here, where the command lines
/// and the records read them, its scene in `qvec_scene::config::PresetScene`. The paper's two cost
/// settings, "case1" c = (-5, -5) and "case2" c = (0, -5); "table3": case 2 with the delta effect
/// of the paper's Table III, a levelling reward that grows with the tilt and pays once the pot is
/// up (`qvec_scene::config::TABLE3_ANGLE_SQ`), so that once the left arm has lifted the pot alone, levelling is
/// worth more than the right arm's cost of a lift. Three arms (docs/three-arms.md, with the
/// probed games): "tri_case1" c = (-5, -5, -5), every arm pays for a lift; "tri_case2"
/// c = (0, -5, -5), arm 0 lifts for free; "tri_asym" c = (0, 0, -5), arms 0 and 1 lift for free.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Preset {
    Case1,
    Case2,
    Table3,
    TriCase1,
    TriCase2,
    TriAsym,
}

impl Preset {
    /// Every preset: the two-arm ones, then the three-arm ones.
    pub const ALL: [Preset; 6] = [Preset::Case1, Preset::Case2, Preset::Table3, Preset::TriCase1, Preset::TriCase2, Preset::TriAsym];

    /// The name the command line and the records use.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Case1 => "case1",
            Preset::Case2 => "case2",
            Preset::Table3 => "table3",
            Preset::TriCase1 => "tri_case1",
            Preset::TriCase2 => "tri_case2",
            Preset::TriAsym => "tri_asym",
        }
    }

    /// c = (c^1, ..., c^n): the reward of arm i for a step in which its joint 2 elevates.
    pub fn costs(self) -> &'static [f64] {
        match self {
            Preset::Case1 => &[-5.0, -5.0],
            Preset::Case2 | Preset::Table3 => &[0.0, -5.0],
            Preset::TriCase1 => &[-5.0, -5.0, -5.0],
            Preset::TriCase2 => &[0.0, -5.0, -5.0],
            Preset::TriAsym => &[0.0, 0.0, -5.0],
        }
    }

    /// The arms of its scene, one agent each.
    pub fn arms(self) -> usize {
        self.costs().len()
    }

    /// Every name, for messages.
    pub fn names() -> String {
        Self::ALL.map(Preset::name).join(", ")
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = EnvError;
    fn from_str(s: &str) -> Result<Self, EnvError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s.trim())
            .ok_or_else(|| EnvError::new(format!("unknown scene preset {s:?}; expected one of {}", Self::names())))
    }
}

impl Serialize for Preset {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Preset {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}
