//! Every tunable of the scene in one place, with serde defaults, so a run's TOML/JSON can
//! override any of them and the rest keep the documented values (docs/scene.md).

use std::path::PathBuf;

use qvec_core::env::EnvError;
use serde::{Deserialize, Serialize};

/// Weights of the paper's equation (1), r^i = r_height + r_angle + r^i_gripper + r^i_action,
/// by default in the per-step (change) form:
///
/// r_height = height / height_cap * sat(dH),  H = min(max(h, 0), height_cap)  (h: centre rise, m)
/// r_angle  = -angle * d(tilt)                                                (tilt: rad)
/// r_grip^i = -gripper * d(d_i)                            (d_i: grip point to handle, m)
/// r_act^i  = c^i when arm i's joint 2 elevates, else 0
///
/// where d(x) is the change of x over the step and sat(x) = s tanh(x / s) for x > 0 (a fall
/// counts in full), s = `rise_per_step`. Why: a DQN agent compares joint actions one control
/// step at a time, so the paper's Table I (p1 > 5, p2 - p1 < 5) must hold in the one-step game
/// at every state the agents visit, not only over whole episodes. Two arms raise the centre
/// about twice as far in a step as one, so any unsaturated height term gives p2 ~ 2 p1; the
/// per-step saturation pays the second arm's step much less than the first (measured p1 ~ 9,
/// p2 - p1 ~ 2 along the path). The height cap (8 cm, below the 9.1 cm one arm reaches at its soft
/// limit) ends the gain once the pot is up, so a lone arm that has done its part never makes
/// the other arm's lift worth its cost. Measurements: docs/scene.md, docs/reward-design.md.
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
    /// Form `change` only: the pot rise of one step counts through a soft saturation,
    /// r_height = height / height_cap * s tanh(dh / s) for dh > 0 (a fall counts in full),
    /// s = this, m per step; 0 = no saturation. A lift faster than ~s per step earns little more,
    /// so the second arm's step is worth less than the first's at every state (docs/scene.md).
    pub rise_per_step: f64,
    pub angle: f64,
    /// Weight of the tilt squared, per rad^2.
    pub angle_sq: f64,
    /// Form `change` only: the tilt-squared change pays only in steps that end with the pot's
    /// centre at least this high, m (0: in every step). Levelling then matters once the pot is
    /// up, not while it is being lifted (the "table3" design, docs/reward-design.md section 5).
    pub angle_sq_above: f64,
    pub gripper: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            form: RewardForm::Change,
            height_of: HeightOf::Centre,
            // 5600 per metre of centre rise: one arm's step (~2.2 mm, saturated to ~1.6 mm)
            // earns ~9, against the cost of 5.
            height: 448.0,
            height_temperature: 0.005,
            height_cap: 0.08,
            rise_per_step: 0.002,
            // One arm's step tilts the pot ~0.7 deg: ~0.3, small against the margins above.
            angle: 25.0,
            angle_sq: 0.0,
            angle_sq_above: 0.0,
            gripper: 100.0,
        }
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
    /// The torque limits are the arm motors' `ctrlrange` in the MJCF (UR5e ratings, N m), the
    /// one source. Run records written before that carry them here; they are accepted only when
    /// they equal the MJCF's.
    #[serde(skip_serializing)]
    pub torque_limit: Option<[f64; 6]>,
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            kp: [450.0, 450.0, 450.0, 84.0, 84.0, 84.0],
            ki_ratio: 0.005,
            kd_ratio: 0.001,
            torque_limit: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Arms around the pot, one agent each (2: the paper's scene; 3..=6: the generated scenes,
    /// [`crate::mjcf`]).
    pub arms: usize,
    /// c = (c^1, ..., c^n): reward of arm i for a step in which its joint 2 elevates.
    pub costs: Vec<f64>,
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
    /// docs/scene.md), which a rigid two-handed grasp cannot follow; and since the paper puts
    /// no cost on joint 3, an unlimited elbow is a free lift that every operator takes (measured:
    /// tilted and dropped pots). 0.05 rad = 4 steps of elbow travel.
    pub max_travel_elbow: Option<f64>,
    /// A grasp counts as held while the grip point is within this distance of its handle, m.
    pub grasp_distance: f64,
    /// Each finger's grip force, N: the finger servos' force limit, which they hold on the
    /// handle since they are commanded past closed. `None` keeps the arm file's 30 N
    /// (`assets/ur5e_2f85.xml`, the two-arm scene's). The 2F-85's grip force is a setting of
    /// each command (20-235 N, Robotiq's 2F-85 manual), not a property of the hardware, so a
    /// scene chooses it here rather than in a second copy of the arm file. More than two arms
    /// use [`N_ARM_GRIP_FORCE`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grip_force: Option<f64>,
    /// MJCF scene; defaults to the repository's scene for `arms` ([`SceneConfig::model_path`]).
    pub model_path: Option<PathBuf>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            arms: 2,
            costs: vec![-5.0, -5.0],
            weights: RewardWeights::default(),
            gains: ControllerGains::default(),
            horizon: 100,
            substeps: 125,
            settle_steps: 300,
            reset_noise: 0.003,
            action_speed: 0.05,
            max_travel: 0.45,
            max_travel_elbow: Some(0.05),
            grasp_distance: 0.05,
            grip_force: None,
            model_path: None,
        }
    }
}

/// The joint-2 soft limit of the scenes of more than two arms, rad (two arms: 0.45). A lone
/// arm tilts the pot about the line through the other handles, which is closer to it than the
/// other handle of two arms (0.24 m instead of 0.32 m for three): at 0.45 rad it tilted the pot
/// 43 deg and lost a grasp in 3 of 6 seeds at its soft limit (`cargo run --example lone_lift
/// -- 3 0.45`), at 0.35 rad 32 deg (the two-arm scene's lone lift: 30 deg) and none.
pub const N_ARM_MAX_TRAVEL: f64 = 0.35;

/// The grip force of the scenes of more than two arms, N per finger (two arms: the arm file's
/// 30 N). A lone lifter tilts the pot about its own handle bar, which then turns between the
/// flat pads. At 30 N the square bar pushed a pad off at 22-29 deg of tilt, for two control
/// steps (a slip) in 4 of 3,000 lone lifts over 1,000 seeds and for one step in others; at 45 N
/// every grasp held in all 3,000, and no pad left its bar at those seeds. More friction on the
/// bars (1.5 and 2 instead of 1) did not stop it (`cargo run -p qvec-scene --example lone_lift`,
/// docs/three-arms.md).
pub const N_ARM_GRIP_FORCE: f64 = 45.0;

/// Names accepted by [`SceneConfig::preset`]: the two-arm presets, then the three-arm ones.
pub const PRESETS: [&str; 6] = ["case1", "case2", "table3", "tri_case1", "tri_case2", "tri_asym"];

/// The levelling reward of the "table3" preset: tilt-squared weight (reward per rad^2 of tilt,
/// change form) and the centre height from which it pays, m (`weights.angle_sq`,
/// `weights.angle_sq_above`). Below 7.5 cm the game is case 2's (Table II all along the left
/// arm's lone lift); once the left arm alone has raised the pot there (l32 of the probe, near
/// the 8 cm height cap) the one-step game is the paper's Table III. Chosen with
/// `qvec probe --rollout`: of the probed pairs whose one-step Nash episode is "left then right",
/// the one whose right arm lifts furthest past the 0.1 rad of a lift (docs/reward-design.md
/// section 5, with the ungated weights that failed).
pub const TABLE3_ANGLE_SQ: f64 = 2000.0;
pub const TABLE3_ANGLE_SQ_ABOVE: f64 = 0.075;

impl SceneConfig {
    /// The paper's two cost settings: "case1" c = (-5, -5), "case2" c = (0, -5); and "table3":
    /// case 2 with the delta effect of the paper's Table III: a levelling reward that grows
    /// with the tilt and pays once the pot is up (`weights.angle_sq`, `angle_sq_above`), so that
    /// once the left arm has lifted the pot alone, levelling is worth more than the right arm's
    /// cost of a lift.
    ///
    /// Three arms (docs/three-arms.md, with the probed games): "tri_case1" c = (-5, -5, -5),
    /// every arm pays for a lift; "tri_case2" c = (0, -5, -5), arm 0 lifts for free, the others
    /// pay; "tri_asym"
    /// c = (0, 0, -5), arms 0 and 1 lift for free, arm 2 pays.
    pub fn preset(name: &str) -> Result<Self, EnvError> {
        let (costs, (angle_sq, angle_sq_above)) = match name {
            "case1" => (vec![-5.0, -5.0], (0.0, 0.0)),
            "case2" => (vec![0.0, -5.0], (0.0, 0.0)),
            "table3" => (vec![0.0, -5.0], (TABLE3_ANGLE_SQ, TABLE3_ANGLE_SQ_ABOVE)),
            "tri_case1" => (vec![-5.0, -5.0, -5.0], (0.0, 0.0)),
            "tri_case2" => (vec![0.0, -5.0, -5.0], (0.0, 0.0)),
            "tri_asym" => (vec![0.0, 0.0, -5.0], (0.0, 0.0)),
            other => {
                return Err(EnvError::new(format!(
                    "unknown scene preset {other:?}; expected one of {PRESETS:?}"
                )))
            }
        };
        let n = costs.len();
        let mut cfg = Self { costs, ..Self::for_arms(n) };
        cfg.weights.angle_sq = angle_sq;
        cfg.weights.angle_sq_above = angle_sq_above;
        Ok(cfg)
    }

    /// The scene of a command line, the one place it is resolved: `base` (a whole scene, from
    /// a file or a bag) if given, with the preset's costs over it; else the preset `preset`
    /// (whole); else case 1's scene, or, when `costs` names a preset, that whole preset. Then
    /// `costs` over it: "c1,...,cn" (n = the scene's arms), or a preset's name for that preset's
    /// costs.
    pub fn resolve(base: Option<SceneConfig>, preset: Option<&str>, costs: Option<&str>) -> Result<Self, EnvError> {
        let mut cfg = match (base, preset) {
            (Some(b), None) => b,
            (Some(b), Some(p)) => b.with_costs(Self::preset(p)?.costs),
            (None, Some(p)) => Self::preset(p)?,
            (None, None) => match costs {
                Some(c) if PRESETS.contains(&c) => Self::preset(c)?,
                _ => Self::default(),
            },
        };
        if let Some(c) = costs {
            cfg.costs = if PRESETS.contains(&c) {
                Self::preset(c)?.costs
            } else {
                parse_cost_vector(c, cfg.arms).map_err(|e| {
                    EnvError::new(format!("{e}; expected a preset ({}) or {} numbers, one per arm", PRESETS.join(", "), cfg.arms))
                })?
            };
        }
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn with_costs(mut self, costs: Vec<f64>) -> Self {
        self.costs = costs;
        self
    }

    /// Case 1's scene for `arms` arms: every arm pays -5 for a lift; more than two arms with
    /// the joint-2 soft limit [`N_ARM_MAX_TRAVEL`] and the grip force [`N_ARM_GRIP_FORCE`].
    pub fn for_arms(arms: usize) -> Self {
        let d = Self::default();
        let (max_travel, grip_force) = if arms > 2 { (N_ARM_MAX_TRAVEL, Some(N_ARM_GRIP_FORCE)) } else { (d.max_travel, d.grip_force) };
        Self { arms, costs: vec![-5.0; arms], max_travel, grip_force, ..d }
    }

    /// This config with TOML lines merged over it, one level deep ("horizon = 50",
    /// "weights = { angle = 2.0 }" keeps the other weights): for tuning tools.
    pub fn patched(&self, lines: &[String]) -> Result<Self, EnvError> {
        let bad = |e: &dyn std::fmt::Display| EnvError::new(format!("scene override {lines:?}: {e}"));
        let mut table = toml::Table::try_from(self).map_err(|e| bad(&e))?;
        let patch: toml::Table = toml::from_str(&lines.join("\n")).map_err(|e| bad(&e))?;
        for (k, v) in patch {
            match (table.get_mut(&k), v) {
                (Some(toml::Value::Table(dst)), toml::Value::Table(src)) => dst.extend(src),
                (_, v) => {
                    table.insert(k, v);
                }
            }
        }
        let cfg: Self = table.try_into().map_err(|e| bad(&e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The MJCF to load: `model_path`, else the repository's scene for `arms`
    /// (`assets/two_arm_lift.xml`, `assets/three_arm_lift.xml`, ...: [`crate::mjcf::scene_file`];
    /// [`crate::root`] says how the repository is found).
    pub fn model_path(&self) -> Result<PathBuf, EnvError> {
        match &self.model_path {
            Some(p) => Ok(p.clone()),
            None => crate::root::repo_file(crate::mjcf::scene_file(self.arms)?).map_err(EnvError::new),
        }
    }

    /// Rejects values the simulation cannot run with, naming the field and what it expects.
    pub fn validate(&self) -> Result<(), EnvError> {
        let w = &self.weights;
        let g = &self.gains;
        if self.model_path.is_none() {
            crate::mjcf::scene_file(self.arms)?;
        } else if self.arms < 2 {
            return Err(EnvError::new(format!("scene config arms = {}; expected at least 2", self.arms)));
        }
        if self.costs.len() != self.arms {
            return Err(EnvError::new(format!(
                "scene config costs = {:?} has {} values for {} arms; expected one cost per arm",
                self.costs,
                self.costs.len(),
                self.arms
            )));
        }
        for (i, c) in self.costs.iter().enumerate() {
            if !c.is_finite() {
                return Err(EnvError::new(format!("scene config costs[{i}] = {c}; expected a finite number")));
            }
        }
        let finite: [(&str, f64); 13] = [
            ("weights.height", w.height),
            ("weights.height_cap", w.height_cap),
            ("weights.rise_per_step", w.rise_per_step),
            ("weights.angle", w.angle),
            ("weights.gripper", w.gripper),
            ("weights.angle_sq", w.angle_sq),
            ("weights.angle_sq_above", w.angle_sq_above),
            ("weights.height_temperature", w.height_temperature),
            ("max_travel_elbow", self.max_travel_elbow.unwrap_or(0.0)),
            ("reset_noise", self.reset_noise),
            ("action_speed", self.action_speed),
            ("max_travel", self.max_travel),
            ("grasp_distance", self.grasp_distance),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(EnvError::new(format!("scene config {name} = {v}; expected a finite number")));
            }
        }
        for (j, &kp) in g.kp.iter().enumerate() {
            if !(kp.is_finite() && kp >= 0.0) {
                return Err(EnvError::new(format!("scene config gains.kp for joint {} = {kp}; expected kp >= 0", j + 1)));
            }
        }
        if let Some(f) = self.grip_force {
            if !(f.is_finite() && f > 0.0) {
                return Err(EnvError::new(format!("scene config grip_force = {f}; expected a force > 0 N (the 2F-85 grips with 20-235 N)")));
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
            ("weights.rise_per_step", w.rise_per_step),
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

/// The cost vectors of the command line ([`qvec_core::env::parse_cost_vector`], one parser
/// for the scene and the games).
pub use qvec_core::env::{parse_cost_vector, parse_costs};
