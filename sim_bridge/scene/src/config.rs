//! Every tunable of the scene in one place, with serde defaults, so a run's TOML/JSON can
//! override any of them and the rest keep the documented values (docs/scene.md).

use std::path::PathBuf;

pub use qvec_core::env::Preset;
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

pub use crate::mjcf::{N_ARM_GRIP_FORCE, N_ARM_MAX_TRAVEL};

/// The scene a [`Preset`] names: implemented here, where scenes are made (the preset itself, its
/// name and costs, is a word of the command lines and the records: [`qvec_core::env::Preset`]).
pub trait PresetScene {
    /// Its whole scene: the scene of [`SceneConfig::for_arms`] with the preset's costs and, for
    /// "table3", the levelling reward.
    fn scene(self) -> SceneConfig;
    /// Whether its scene differs from the scene of its arm count in more than the costs.
    fn changes_more_than_costs(self) -> bool;
}

impl PresetScene for Preset {
    fn scene(self) -> SceneConfig {
        let mut cfg = SceneConfig { costs: self.costs().to_vec(), ..SceneConfig::for_arms(self.arms()) };
        if self == Preset::Table3 {
            cfg.weights.angle_sq = TABLE3_ANGLE_SQ;
            cfg.weights.angle_sq_above = TABLE3_ANGLE_SQ_ABOVE;
        }
        cfg
    }

    fn changes_more_than_costs(self) -> bool {
        self.scene() != SceneConfig::for_arms(self.arms()).with_costs(self.costs().to_vec())
    }
}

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

/// What a command line says of the scene: the one way a scene is made from arguments
/// ([`SceneChoice::build`]). Every option is its own field: a preset is never spelled as costs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneChoice {
    /// A whole scene (a scene file, or a run's record); a preset's costs apply over it.
    pub base: Option<SceneConfig>,
    /// A scene preset: the whole scene, or with `base` its costs.
    pub preset: Option<Preset>,
    /// The arms, when neither `base` nor `preset` says (case 1's scene for that many,
    /// [`SceneConfig::for_arms`]); with them, a check.
    pub arms: Option<usize>,
    /// "c1,...,cn", one cost per arm of the scene, over the scene's own.
    pub costs: Option<String>,
}

impl SceneChoice {
    /// The scene: `base`, with `preset`'s costs over it; else `preset`'s scene; else case 1's
    /// scene of `arms` arms (default 2). Then `costs` over it. Errors name the option and what
    /// was expected.
    pub fn build(&self) -> Result<SceneConfig, EnvError> {
        let mut cfg = match (&self.base, self.preset) {
            (Some(b), None) => b.clone(),
            (Some(b), Some(p)) => b.clone().with_costs(p.costs().to_vec()),
            (None, Some(p)) => p.scene(),
            (None, None) => SceneConfig::for_arms(self.arms.unwrap_or(2)),
        };
        if let Some(n) = self.arms.filter(|&n| n != cfg.arms) {
            let of = self.preset.map_or("the scene file".to_string(), |p| format!("--preset {p}"));
            return Err(EnvError::new(format!("--arms {n}: {of} is a scene of {} arms; expected --arms {} or no --arms", cfg.arms, cfg.arms)));
        }
        if let Some(c) = &self.costs {
            if let Ok(p) = c.parse::<Preset>() {
                return Err(EnvError::new(format!("--costs {c}: that is a scene preset; write --preset {p} (--costs takes {} numbers, one per arm)", cfg.arms)));
            }
            cfg.costs = parse_cost_vector(c, cfg.arms)?;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

impl SceneChoice {
    /// What a record of a run says of its scene: its `scene_preset` and `costs` entries as
    /// written (bag metadata, settings.env). Records of older runs spell the preset as their costs
    /// ("costs": "case2"); that is read as the preset. Errors name the entry.
    pub fn of_record(preset: Option<&str>, costs: Option<&str>) -> Result<SceneChoice, EnvError> {
        let spelled = costs.and_then(|c| c.parse::<Preset>().ok());
        let named = preset.map(|p| p.parse::<Preset>().map_err(|e| EnvError::new(format!("recorded scene_preset: {e}")))).transpose()?;
        Ok(SceneChoice { base: None, preset: named.or(spelled), arms: None, costs: costs.filter(|_| spelled.is_none()).map(str::to_string) })
    }
}

impl SceneConfig {
    /// The scene of the preset named `name` ([`Preset`]).
    pub fn preset(name: &str) -> Result<Self, EnvError> {
        Ok(name.parse::<Preset>()?.scene())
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
