//! Every tunable of the scene in one place, with serde defaults, so a run's TOML/JSON can
//! override any of them and the rest keep the documented values (docs/scene.md).

use std::path::PathBuf;

use qvec_core::env::EnvError;
use serde::{Deserialize, Serialize};

/// Weights of the paper's equation (1), r^i = r_height + r_angle + r^i_gripper + r^i_action.
///
/// r_height = height * min(max(h, 0), height_cap) / height_cap   (h: pot rise, m)
/// r_angle  = -angle * tilt                                      (tilt: rad from vertical)
/// r_grip^i = -gripper * d_i                                     (d_i: grip point to handle, m)
/// r_act^i  = c^i when arm i's joint 2 elevates, else 0
///
/// The height term saturates because the stage game the paper assumes (p1 > 5 with
/// p2 - p1 < 5) needs one arm alone to earn most of what two arms earn: with a linear height
/// term one arm's rise (~half of two arms') makes p1 < p2/2 and both conditions cannot hold
/// at once. The numbers behind the defaults are in docs/scene.md.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// Whether a step is rewarded for the state it reaches or for the change it made.
    pub form: RewardForm,
    /// Which rise r_height measures.
    pub height_of: HeightOf,
    pub height: f64,
    /// Temperature of `HeightOf::SoftMaxHandle`, m.
    pub height_temperature: f64,
    pub height_cap: f64,
    pub angle: f64,
    /// Weight of the tilt squared, per rad^2.
    pub angle_sq: f64,
    pub gripper: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self { form: RewardForm::Level, height_of: HeightOf::Centre, height: 20.0, height_temperature: 0.005, height_cap: 0.05, angle: 5.0, angle_sq: 0.0, gripper: 50.0 }
    }
}

/// How the state terms of eq. (1) enter a step's reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardForm {
    /// r_t = f(s_{t+1}): the height, tilt and distance reached.
    Level,
    /// r_t = f(s_{t+1}) - f(s_t): the height gained, tilt added, distance closed in the step.
    Change,
}

/// The height r_height rewards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeightOf {
    /// The pot's centre of mass.
    Centre,
    /// The higher of the two handles.
    HighestHandle,
    /// A smooth maximum of the two handle rises, t ln((e^(x/t) + e^(y/t)) / 2) with
    /// t = `height_temperature`: like the mean for differences well under t, like the max above.
    SoftMaxHandle,
}

/// robosuite's JOINT_VELOCITY controller: torque = kp e + ki sum(e) + kd de + bias, where e is
/// the joint-velocity error, computed every physics step, integral frozen while saturated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerGains {
    /// Per joint (pan, lift, elbow, wrist 1-3). robosuite scales kp = 3 x torque limit.
    pub kp: [f64; 6],
    /// ki = ki_ratio * kp, kd = kd_ratio * kp (robosuite: 0.005, 0.001).
    pub ki_ratio: f64,
    pub kd_ratio: f64,
    /// UR5e joint torque ratings, N m.
    pub torque_limit: [f64; 6],
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            kp: [450.0, 450.0, 450.0, 84.0, 84.0, 84.0],
            ki_ratio: 0.005,
            kd_ratio: 0.001,
            torque_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// c = (c^1, c^2): reward of arm i for a step in which its joint 2 elevates.
    pub costs: [f64; 2],
    pub weights: RewardWeights,
    pub gains: ControllerGains,
    /// Control steps per episode.
    pub horizon: u64,
    /// Physics steps per control step: (1 / 4 Hz) / 2 ms.
    pub substeps: u32,
    /// Physics steps of the settle phase before step 0 (grippers close, pot settles).
    pub settle_steps: u32,
    /// Std. dev. of the Gaussian noise on the 12 initial arm joints, rad. robosuite uses 0.02
    /// from a pose 5 cm above the handles; ours starts closed on the handles, where 0.02 rad
    /// would put the pads beside the bar, so the noise is smaller.
    pub reset_noise: f64,
    /// Joint speed for an action of -0.1, rad/s: robosuite maps [-1, 1] to [-0.5, 0.5] rad/s.
    pub action_speed: f64,
    /// Most a joint 2 or 3 may travel from its reset angle in the lifting direction, rad; the
    /// joint then holds (a configured soft limit, as on a real cell). Without it 25 s at
    /// 0.05 rad/s carries joint 2 through 1.25 rad, past where the two grips can follow the
    /// pot (measured: both arms lose it near step 70).
    pub max_travel: f64,
    /// The same soft limit for joint 3 (elbow) alone, rad; `None` = `max_travel`. While both
    /// grippers hold one pot, the elbow swings its grip toward the other arm (0.25 m in 12.5 s,
    /// docs/scene.md), which a rigid two-handed grasp cannot follow.
    pub max_travel_elbow: Option<f64>,
    /// Reflected inertia of each finger's drive, kg, set after compiling (see the MJCF).
    pub finger_armature: f64,
    /// A grasp counts as held while the grip point is within this distance of its handle, m.
    pub grasp_distance: f64,
    /// MJCF scene; defaults to the copy in this repository's assets/.
    pub model_path: Option<PathBuf>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            costs: [-5.0, -5.0],
            weights: RewardWeights::default(),
            gains: ControllerGains::default(),
            horizon: 100,
            substeps: 125,
            settle_steps: 300,
            reset_noise: 0.003,
            action_speed: 0.05,
            max_travel: 0.45,
            max_travel_elbow: None,
            finger_armature: 0.5,
            grasp_distance: 0.05,
            model_path: None,
        }
    }
}

/// Names accepted by [`SceneConfig::preset`].
pub const PRESETS: [&str; 2] = ["case1", "case2"];

impl SceneConfig {
    /// The paper's two cost settings: "case1" c = (-5, -5), "case2" c = (0, -5).
    pub fn preset(name: &str) -> Result<Self, EnvError> {
        let costs = match name {
            "case1" => [-5.0, -5.0],
            "case2" => [0.0, -5.0],
            other => {
                return Err(EnvError::new(format!(
                    "unknown scene preset {other:?}; expected one of {PRESETS:?}"
                )))
            }
        };
        Ok(Self { costs, ..Self::default() })
    }

    pub fn with_costs(mut self, costs: [f64; 2]) -> Self {
        self.costs = costs;
        self
    }

    pub fn model_path(&self) -> PathBuf {
        self.model_path
            .clone()
            .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/two_arm_lift.xml")))
    }

    /// Rejects values the simulation cannot run with, naming the field and what it expects.
    pub fn validate(&self) -> Result<(), EnvError> {
        let w = &self.weights;
        let g = &self.gains;
        let finite: [(&str, f64); 14] = [
            ("costs[0]", self.costs[0]),
            ("costs[1]", self.costs[1]),
            ("weights.height", w.height),
            ("weights.height_cap", w.height_cap),
            ("weights.angle", w.angle),
            ("weights.gripper", w.gripper),
            ("weights.angle_sq", w.angle_sq),
            ("weights.height_temperature", w.height_temperature),
            ("max_travel_elbow", self.max_travel_elbow.unwrap_or(0.0)),
            ("reset_noise", self.reset_noise),
            ("action_speed", self.action_speed),
            ("max_travel", self.max_travel),
            ("finger_armature", self.finger_armature),
            ("grasp_distance", self.grasp_distance),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(EnvError::new(format!("scene config {name} = {v}; expected a finite number")));
            }
        }
        for (j, (&kp, &lim)) in g.kp.iter().zip(&g.torque_limit).enumerate() {
            if !(kp.is_finite() && kp >= 0.0 && lim.is_finite() && lim > 0.0) {
                return Err(EnvError::new(format!(
                    "scene config gains for joint {} (kp {kp}, torque_limit {lim}); expected kp >= 0 and a positive limit",
                    j + 1
                )));
            }
        }
        let positive = [
            ("weights.height_cap", w.height_cap),
            ("weights.height_temperature", w.height_temperature),
            ("grasp_distance", self.grasp_distance),
        ];
        for (name, v) in positive {
            if v <= 0.0 {
                return Err(EnvError::new(format!("scene config {name} = {v}; expected > 0")));
            }
        }
        let non_negative = [
            ("reset_noise", self.reset_noise),
            ("action_speed", self.action_speed),
            ("max_travel", self.max_travel),
            ("max_travel_elbow", self.max_travel_elbow.unwrap_or(0.0)),
            ("finger_armature", self.finger_armature),
        ];
        for (name, v) in non_negative {
            if v < 0.0 {
                return Err(EnvError::new(format!("scene config {name} = {v}; expected >= 0")));
            }
        }
        if self.horizon == 0 || self.substeps == 0 {
            return Err(EnvError::new(format!(
                "scene config horizon = {}, substeps = {}; expected both >= 1",
                self.horizon, self.substeps
            )));
        }
        Ok(())
    }
}

/// Parses a cost vector given on the command line as "c1,c2".
pub fn parse_costs(s: &str) -> Result<[f64; 2], EnvError> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|e| EnvError::new(format!("--costs {s:?}: {x:?} is not a number ({e})")))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [a, b] if a.is_finite() && b.is_finite() => Ok([*a, *b]),
        [_, _] => Err(EnvError::new(format!("--costs {s:?}: expected two finite numbers"))),
        _ => Err(EnvError::new(format!("--costs {s:?} has {} values; expected two, \"c1,c2\"", v.len()))),
    }
}
