//! The pot lift for n arms as a [`qvec_core::env::Environment`] (n = 2: the paper's scene).

use std::path::Path;
use std::sync::Arc;

use mujoco_rs::prelude::*;
use qvec_core::draw::{DrawKey, Purpose};
use qvec_core::env::{check_joint_action, EnvError, EnvSpec, Environment, RobotModel, RobotState, StepResult};

use crate::config::{HeightOf, RewardForm, SceneConfig};
use crate::mjcf::{arm_names, scene_name};

pub const ARM_JOINTS: [&str; 6] = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"];

/// Actions per arm: index = 2 b1 + b2, b1 = 1 when joint 2 (shoulder lift) gets -0.1 and
/// b2 = 1 when joint 3 (elbow) gets -0.1. The single source of this mapping.
pub const ARM_ACTIONS: [(f64, f64); 4] = [(0.0, 0.0), (0.0, -0.1), (-0.1, 0.0), (-0.1, -0.1)];

/// The per-arm action the probe and tests call "lift": joint 2 elevates, joint 3 holds.
/// Joint 3 also raises the grip, but it swings it 0.25 m toward the pot centre in 12.5 s
/// (joint 2 alone: < 3 cm), which two arms holding one rigid pot cannot both do.
pub const LIFT: usize = 2;

/// Whether a per-arm action elevates joint 2 (shoulder lift), whatever it does with the elbow:
/// the component that pays the arm's action cost and lifts the pot.
pub fn lifts(action: usize) -> bool {
    ARM_ACTIONS[action].0 != 0.0
}

/// -0.1 means elevation: at the grasp pose both joints raise the grip point when their angle
/// *decreases* (measured: joint 2 at -0.05 rad/s lifts the grip 0.25 m in 12.5 s). So the
/// joint-velocity target is `action / 0.1 * action_speed` with this sign kept.
fn joint_speed(action: f64, action_speed: f64) -> f64 {
    action / 0.1 * action_speed
}

/// The MJCF keyframe every reset starts from (before the noise): the grasp pose, fingers on
/// the bars, pot on the table (assets/two_arm_lift.xml, and the generated n-arm scenes).
pub const GRASP_KEY: &str = "grasp";

/// Per-arm diagnostics, each once per arm (named `{arm}_{what}`, arms in agent order),
/// between `pot_height`, `tilt_deg` and `pot_step_move` ([`diagnostics`]).
pub const ARM_DIAGNOSTICS: [&str; 5] = ["grip_dist", "grasp", "j2_travel", "j3_travel", "handle_rise"];

/// The scene's diagnostics for n arms, in the order of [`PotReading`]'s diagnostics vector:
/// pot_height, tilt_deg, then each of [`ARM_DIAGNOSTICS`] for every arm, then pot_step_move.
pub fn diagnostics(n: usize) -> Vec<String> {
    let arms = arm_names(n);
    let mut v = vec!["pot_height".to_string(), "tilt_deg".to_string()];
    for what in ARM_DIAGNOSTICS {
        v.extend(arms.iter().map(|a| format!("{a}_{what}")));
    }
    v.push("pot_step_move".into());
    v
}
pub const REWARD_TERMS: [&str; 4] = ["height", "angle", "gripper", "action"];

#[derive(Clone, Copy, Debug)]
struct ArmIndex {
    qpos: [usize; 6],
    dof: [usize; 6],
    motor: [usize; 6],
    /// |torque| limit per joint, N m: the motor's `ctrlrange` in the MJCF.
    torque_limit: [f64; 6],
    fingers: [usize; 2],
    finger_qpos: [usize; 2],
    grip_site: usize,
    handle_site: usize,
    pads: [usize; 2],
    handle_geom: usize,
}

/// Controller state of one arm (robosuite's JointVelocityController).
#[derive(Clone, Debug, Default)]
struct ArmControl {
    target: [f64; 6],
    summed: [f64; 6],
    last: [f64; 6],
    saturated: bool,
    origin: [f64; 6],
}

/// Everything a step reports besides the state, in SI units; per-arm fields in agent order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PotReading {
    /// Rise of the pot's centre above its settled rest height, m.
    pub height: f64,
    /// Angle between the pot's axis and the vertical, rad.
    pub tilt: f64,
    pub grip_dist: Vec<f64>,
    /// Both pads of the gripper touch its handle and the grip point is near it.
    pub grasp: Vec<bool>,
    pub j2_travel: Vec<f64>,
    pub j3_travel: Vec<f64>,
    /// Rise of each handle above its rest height, m.
    pub handle_rise: Vec<f64>,
    /// How far the pot's centre moved in the last control step, m (0 at reset).
    pub step_move: f64,
}

/// What a [`PotLift`] carries from one control step to the next besides the MuJoCo data:
/// the controllers and the readings the next reward compares against.
#[derive(Clone, Debug, Default)]
struct Carried {
    control: Vec<ArmControl>,
    rest_z: f64,
    /// Each handle's height at rest (after the settle phase), m.
    rest_handle_z: Vec<f64>,
    /// The reading after the last step (or the reset): the "before" of the next step's reward.
    last_reading: PotReading,
    /// The pot's centre after the last step (or the reset), and how far the last step moved it.
    last_pot_pos: [f64; 3],
    last_step_move: f64,
    step: u64,
    episode: Option<u64>,
}

/// n UR5e arms holding one pot ([`SceneConfig::arms`]; the MJCF [`SceneConfig::model_path`]).
pub struct PotLift {
    cfg: SceneConfig,
    seed: u64,
    spec: EnvSpec,
    data: MjData<Arc<MjModel>>,
    arms: Vec<ArmIndex>,
    pot_body: usize,
    /// What the scene carries from step to step besides the MuJoCo data.
    now: Carried,
    /// When set, every physics step's ctrl vector is appended (benchmark replay).
    ctrl_log: Option<Vec<f64>>,
    /// Index of [`GRASP_KEY`] and the arm joint angles it holds, per arm.
    grasp_key: usize,
    grasp_pose: Vec<[f64; 6]>,
    /// Half sizes (x, y) of the `table_top` geom the pot rests on, m.
    table_half: [f64; 2],
    /// Scratch data for [`Environment::robot_state`]: MuJoCo's kinematics of the state's joint
    /// angles, computed aside so that the simulation's own data stays untouched (a run with the
    /// robot topics is bit for bit a run without).
    kin: std::sync::Mutex<MjData<Arc<MjModel>>>,
}

fn id(model: &MjModel, kind: MjtObjBase, name: &str) -> Result<usize, EnvError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| EnvError::new(format!("scene model has no {kind:?} named {name:?}")))
}

/// One arm's joints, motors, fingers, sites and geoms in the model, with its torque limits (the
/// motors' ctrlrange); with `grip_force`, its finger servos' force limit is set to it.
fn arm_index(model: &mut MjModel, arm: &str, grip_force: Option<f64>, path: &Path) -> Result<ArmIndex, EnvError> {
    let mut ix = ArmIndex {
        qpos: [0; 6],
        dof: [0; 6],
        motor: [0; 6],
        torque_limit: [0.0; 6],
        fingers: [0; 2],
        finger_qpos: [0; 2],
        grip_site: id(model, MjtObjBase::mjOBJ_SITE, &format!("{arm}_grip"))?,
        handle_site: id(model, MjtObjBase::mjOBJ_SITE, &format!("handle_{arm}"))?,
        pads: [
            id(model, MjtObjBase::mjOBJ_GEOM, &format!("{arm}_pad_a"))?,
            id(model, MjtObjBase::mjOBJ_GEOM, &format!("{arm}_pad_b"))?,
        ],
        handle_geom: id(model, MjtObjBase::mjOBJ_GEOM, &format!("handle_{arm}"))?,
    };
    for (j, joint) in ARM_JOINTS.iter().enumerate() {
        let jid = id(model, MjtObjBase::mjOBJ_JOINT, &format!("{arm}_{joint}"))?;
        ix.qpos[j] = model.jnt_qposadr()[jid] as usize;
        ix.dof[j] = model.jnt_dofadr()[jid] as usize;
        ix.motor[j] = id(model, MjtObjBase::mjOBJ_ACTUATOR, &format!("{arm}_{joint}"))?;
        let [lo, hi] = model.actuator_ctrlrange()[ix.motor[j]];
        if !(model.actuator_ctrllimited()[ix.motor[j]] && hi > 0.0 && lo == -hi) {
            return Err(EnvError::new(format!(
                "scene {}: motor {arm}_{joint} has ctrlrange [{lo}, {hi}]; expected a limited, symmetric range (the torque limit)",
                path.display()
            )));
        }
        ix.torque_limit[j] = hi;
    }
    for (f, finger) in ["finger_a", "finger_b"].iter().enumerate() {
        ix.fingers[f] = id(model, MjtObjBase::mjOBJ_ACTUATOR, &format!("{arm}_{finger}"))?;
        let jid = id(model, MjtObjBase::mjOBJ_JOINT, &format!("{arm}_{finger}"))?;
        ix.finger_qpos[f] = model.jnt_qposadr()[jid] as usize;
        if let Some(force) = grip_force {
            // The servo is commanded past closed, so its force limit is the grip.
            if !model.actuator_forcelimited()[ix.fingers[f]] {
                return Err(EnvError::new(format!(
                    "scene {}: finger servo {arm}_{finger} has no forcerange; grip_force = {force} N needs a force-limited servo",
                    path.display()
                )));
            }
            model.actuator_forcerange_mut()[ix.fingers[f]] = [-force, force];
        }
    }
    Ok(ix)
}

/// The spaces and names of the pot lift for these arms.
fn spec(names: &[String], horizon: u64) -> EnvSpec {
    let n = names.len();
    let labels: Vec<String> = ARM_ACTIONS.iter().map(|(a, b)| format!("({a}, {b})")).collect();
    let state_names =
        names.iter().flat_map(|arm| ARM_JOINTS.iter().map(move |j| format!("{arm}_{j}"))).collect();
    EnvSpec {
        name: scene_name(n),
        action_sizes: vec![ARM_ACTIONS.len(); n],
        action_labels: vec![labels; n],
        state_dim: 6 * n,
        state_names,
        horizon,
        reward_terms: REWARD_TERMS.iter().map(|s| s.to_string()).collect(),
        diagnostics: diagnostics(n),
    }
}

impl PotLift {
    pub fn new(cfg: SceneConfig, seed: u64) -> Result<Self, EnvError> {
        cfg.validate()?;
        let path = cfg.model_path()?;
        let mut model = MjModel::from_xml(&path)
            .map_err(|e| EnvError::new(format!("cannot load scene {}: {e}", path.display())))?;
        let n = cfg.arms;
        let names = arm_names(n);
        let arms = names
            .iter()
            .map(|arm| arm_index(&mut model, arm, cfg.grip_force, &path))
            .collect::<Result<Vec<_>, _>>()?;
        if let Some(old) = cfg.gains.torque_limit {
            if arms.iter().any(|ix| ix.torque_limit != old) {
                return Err(EnvError::new(format!(
                    "scene config gains.torque_limit = {old:?} differs from the motors' ctrlrange in {} ({:?}); the MJCF is the one source of the limits: remove the key",
                    path.display(),
                    arms[0].torque_limit
                )));
            }
        }
        let pot_body = id(&model, MjtObjBase::mjOBJ_BODY, "pot")?;
        let table = model.geom_size()[id(&model, MjtObjBase::mjOBJ_GEOM, "table_top")?];
        let table_half = [table[0], table[1]];
        let grasp_key = id(&model, MjtObjBase::mjOBJ_KEY, GRASP_KEY)?;
        let nq = model.ffi().nq as usize;
        let key_qpos = &model.key_qpos()[grasp_key * nq..(grasp_key + 1) * nq];
        let mut grasp_pose = vec![[0.0; 6]; n];
        for (a, ix) in arms.iter().enumerate() {
            for j in 0..6 {
                grasp_pose[a][j] = key_qpos[ix.qpos[j]];
            }
        }
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let kin = std::sync::Mutex::new(MjData::new(model));
        let spec = spec(&names, cfg.horizon);
        Ok(Self {
            cfg,
            seed,
            spec,
            data,
            arms,
            pot_body,
            now: Carried {
                control: vec![ArmControl::default(); n],
                rest_handle_z: vec![0.0; n],
                ..Carried::default()
            },
            ctrl_log: None,
            grasp_key,
            grasp_pose,
            table_half,
            kin,
        })
    }

    /// The arm joint angles of the grasp keyframe (before the reset noise), per arm.
    pub fn grasp_pose(&self) -> &[[f64; 6]] {
        &self.grasp_pose
    }

    /// Arms in the scene.
    pub fn arms(&self) -> usize {
        self.arms.len()
    }

    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// Draw later resets' noise from `seed` (as if built with it), without reloading the model.
    pub fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }

    /// The integral part of each arm joint's PID torque (ki kp sum e), N m, per arm: what the
    /// velocity controller has wound up to hold its joints (physics audit).
    pub fn integral_torque(&self) -> Vec<[f64; 6]> {
        let g = &self.cfg.gains;
        let mut t = vec![[0.0; 6]; self.arms.len()];
        for (a, ctl) in self.now.control.iter().enumerate() {
            for j in 0..6 {
                t[a][j] = g.ki_ratio * g.kp[j] * ctl.summed[j];
            }
        }
        t
    }

    /// Half sizes (x, y) of the table top the pot rests on (its `table_top` geom), m.
    pub fn table_half_size(&self) -> [f64; 2] {
        self.table_half
    }

    /// The pot's body id in the model.
    pub fn pot_body(&self) -> usize {
        self.pot_body
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The raw MuJoCo data, for renderers and the replay re-simulator.
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// Control steps taken in the current episode.
    pub fn steps_taken(&self) -> u64 {
        self.now.step
    }

    fn state(&self) -> Vec<f32> {
        let qpos = self.data.qpos();
        self.arms.iter().flat_map(|a| a.qpos.iter().map(move |&i| qpos[i] as f32)).collect()
    }

    /// One physics step with the joint-velocity controller in front of it.
    fn substep(&mut self) {
        let g = &self.cfg.gains;
        for (a, arm) in self.arms.iter().enumerate() {
            let ctl = &mut self.now.control[a];
            let mut torque = [0.0; 6];
            let mut clipped = false;
            for j in 0..6 {
                let q = self.data.qpos()[arm.qpos[j]];
                let v = self.data.qvel()[arm.dof[j]];
                let mut target = ctl.target[j];
                // Soft limit: a lifting command beyond max_travel holds the joint instead.
                let limit = if j == 2 { self.cfg.max_travel_elbow.unwrap_or(self.cfg.max_travel) } else { self.cfg.max_travel };
                if target < 0.0 && ctl.origin[j] - q >= limit {
                    target = 0.0;
                }
                let err = target - v;
                let derr = err - ctl.last[j];
                ctl.last[j] = err;
                if !ctl.saturated {
                    ctl.summed[j] += err;
                }
                let kp = g.kp[j];
                let raw = kp * err
                    + g.ki_ratio * kp * ctl.summed[j]
                    + g.kd_ratio * kp * derr
                    + self.data.qfrc_bias()[arm.dof[j]];
                let lim = arm.torque_limit[j];
                torque[j] = raw.clamp(-lim, lim);
                clipped |= torque[j] != raw;
            }
            ctl.saturated = clipped;
            let ctrl = self.data.ctrl_mut();
            for j in 0..6 {
                ctrl[arm.motor[j]] = torque[j];
            }
        }
        if let Some(log) = &mut self.ctrl_log {
            log.extend_from_slice(self.data.ctrl());
        }
        self.data.step();
    }

    /// Close each finger until its pad's face meets its handle bar (signed pad-bar distance 0,
    /// from MuJoCo's geometry). Each finger slides along its pad's face normal, so moving it by
    /// the distance closes the gap; a second pass removes what the reset noise's small rotation
    /// leaves. The episode then starts from a grasp at rest instead of the fingers striking the
    /// bar at closing speed (which shoved the pot, docs/scene.md).
    fn close_fingers_on_handles(&mut self) {
        for _ in 0..2 {
            self.data.forward();
            for arm in &self.arms {
                for f in 0..2 {
                    let gap = self.data.geom_distance(arm.pads[f], arm.handle_geom, 0.1, None);
                    let q = arm.finger_qpos[f];
                    self.data.qpos_mut()[q] += gap;
                }
            }
        }
        self.data.forward();
    }

    fn pads_touch(&self, arm: &ArmIndex) -> bool {
        let mut touch = [false; 2];
        for c in self.data.contact() {
            let (g1, g2) = (c.geom[0] as usize, c.geom[1] as usize);
            for (p, &pad) in arm.pads.iter().enumerate() {
                if (g1 == pad && g2 == arm.handle_geom) || (g2 == pad && g1 == arm.handle_geom) {
                    touch[p] = true;
                }
            }
        }
        touch[0] && touch[1]
    }

    pub fn reading(&self) -> PotReading {
        let d = &self.data;
        let height = d.xpos()[self.pot_body][2] - self.now.rest_z;
        let tilt = d.xmat()[self.pot_body][8].clamp(-1.0, 1.0).acos();
        let n = self.arms.len();
        let mut r = PotReading {
            height,
            tilt,
            grip_dist: vec![0.0; n],
            grasp: vec![false; n],
            j2_travel: vec![0.0; n],
            j3_travel: vec![0.0; n],
            handle_rise: vec![0.0; n],
            step_move: self.now.last_step_move,
        };
        for (a, arm) in self.arms.iter().enumerate() {
            let g = d.site_xpos()[arm.grip_site];
            let h = d.site_xpos()[arm.handle_site];
            let dist = ((g[0] - h[0]).powi(2) + (g[1] - h[1]).powi(2) + (g[2] - h[2]).powi(2)).sqrt();
            r.grip_dist[a] = dist;
            r.handle_rise[a] = h[2] - self.now.rest_handle_z[a];
            r.grasp[a] = dist < self.cfg.grasp_distance && self.pads_touch(arm);
            // Positive = elevated (the joint angle went down).
            r.j2_travel[a] = self.now.control[a].origin[1] - d.qpos()[arm.qpos[1]];
            r.j3_travel[a] = self.now.control[a].origin[2] - d.qpos()[arm.qpos[2]];
        }
        r
    }

    /// The reading as the diagnostics vector named by [`diagnostics`].
    fn diagnostics_of(r: &PotReading) -> Vec<f64> {
        let mut v = vec![r.height, r.tilt.to_degrees()];
        v.extend(&r.grip_dist);
        v.extend(r.grasp.iter().map(|&g| g as u8 as f64));
        v.extend(&r.j2_travel);
        v.extend(&r.j3_travel);
        v.extend(&r.handle_rise);
        v.push(r.step_move);
        v
    }

    /// The state-dependent reward terms of agent `agent` at reading `r`: (height, angle,
    /// gripper), before the action cost.
    fn potentials(&self, r: &PotReading, agent: usize) -> [f64; 3] {
        let w = &self.cfg.weights;
        let rise = match w.height_of {
            HeightOf::Centre => r.height,
            HeightOf::HighestHandle => r.handle_rise.iter().copied().fold(f64::MIN, f64::max),
            HeightOf::SoftMaxHandle => {
                let t = w.height_temperature;
                let m = r.handle_rise.iter().copied().fold(f64::MIN, f64::max);
                // log-mean-exp around the max, so large rises cannot overflow.
                let sum: f64 = r.handle_rise.iter().map(|&x| ((x - m) / t).exp()).sum();
                m + t * (sum / r.handle_rise.len() as f64).ln()
            }
        };
        [
            w.height * rise.clamp(0.0, w.height_cap) / w.height_cap,
            -w.angle * r.tilt - w.angle_sq * r.tilt * r.tilt,
            -w.gripper * r.grip_dist[agent],
        ]
    }

    /// Reward terms of one agent for the step from `before` to `after` under `action`:
    /// the potentials at `after` (form = level) or their change over the step (form = change),
    /// then the action cost.
    fn terms(&self, before: &PotReading, after: &PotReading, agent: usize, action: usize) -> [f64; 4] {
        let now = self.potentials(after, agent);
        let shaped = match self.cfg.weights.form {
            RewardForm::Level => now,
            RewardForm::Change => {
                let was = self.potentials(before, agent);
                let w = &self.cfg.weights;
                let mut height = now[0] - was[0];
                if w.rise_per_step > 0.0 && height > 0.0 {
                    let s = w.rise_per_step * w.height / w.height_cap;
                    height = s * (height / s).tanh();
                }
                let mut angle = now[1] - was[1];
                if w.angle_sq_above > 0.0 && after.height < w.angle_sq_above {
                    // Below the gate the tilt-squared part of the change does not count.
                    angle += w.angle_sq * (after.tilt * after.tilt - before.tilt * before.tilt);
                }
                [height, angle, now[2] - was[2]]
            }
        };
        let act = if lifts(action) { self.cfg.costs[agent] } else { 0.0 };
        [shaped[0], shaped[1], shaped[2], act]
    }
}

impl Environment for PotLift {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, episode: u64) -> Result<Vec<f32>, EnvError> {
        self.reset_observed(episode, &mut |_| {})
    }

    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError> {
        self.step_observed(joint, &mut |_| {})
    }

    fn diagnostics(&self) -> Vec<f64> {
        Self::diagnostics_of(&self.reading())
    }

    fn robot_model(&self) -> Result<Option<RobotModel>, EnvError> {
        let model = self.model();
        Ok(Some(RobotModel { urdf: crate::robot::urdf(model, &self.spec.name)?, fixed_frames: crate::robot::fixed_frames(model)? }))
    }

    fn robot_state(&self) -> Option<RobotState> {
        let mut kin = self.kin.lock().unwrap_or_else(|e| e.into_inner());
        kin.qpos_mut().copy_from_slice(self.data.qpos());
        kin.qvel_mut().copy_from_slice(self.data.qvel());
        kin.kinematics();
        Some(crate::robot::state(&kin))
    }
}

impl PotLift {
    /// [`Environment::reset`], calling `observe` after every physics substep of the settle phase.
    pub fn reset_observed(&mut self, episode: u64, observe: &mut dyn FnMut(&MjData<Arc<MjModel>>)) -> Result<Vec<f32>, EnvError> {
        // The grasp keyframe: pot on the table, arms at the grasp pose, finger servos closing.
        self.data
            .reset_keyframe(self.grasp_key)
            .map_err(|e| EnvError::new(format!("{}: cannot load keyframe {GRASP_KEY:?}: {e}", self.spec.name)))?;
        let key = DrawKey { seed: self.seed, episode, step: 0, sample: 0 };
        let arms = self.arms.clone();
        for (a, arm) in arms.iter().enumerate() {
            let mut origin = [0.0; 6];
            for j in 0..6 {
                // Box-Muller on two shared draws: the same noise for the same (seed, episode)
                // in any process.
                let sub = (a * 6 + j) as u64 * 2;
                let u1 = key.unit(Purpose::EnvReset, sub).max(f64::MIN_POSITIVE);
                let u2 = key.unit(Purpose::EnvReset, sub + 1);
                let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                origin[j] = self.grasp_pose[a][j] + self.cfg.reset_noise * n;
                self.data.qpos_mut()[arm.qpos[j]] = origin[j];
            }
            self.now.control[a] = ArmControl { origin, ..Default::default() };
        }
        self.close_fingers_on_handles();
        for _ in 0..self.cfg.settle_steps {
            self.substep();
            observe(&self.data);
        }
        // Travel counts from the settled pose, which is where the episode's state starts.
        for (a, arm) in arms.iter().enumerate() {
            for j in 0..6 {
                self.now.control[a].origin[j] = self.data.qpos()[arm.qpos[j]];
            }
        }
        self.now.rest_z = self.data.xpos()[self.pot_body][2];
        self.now.last_pot_pos = self.data.xpos()[self.pot_body];
        self.now.last_step_move = 0.0;
        for (a, arm) in arms.iter().enumerate() {
            self.now.rest_handle_z[a] = self.data.site_xpos()[arm.handle_site][2];
        }
        self.now.last_reading = self.reading();
        self.now.step = 0;
        self.now.episode = Some(episode);
        Ok(self.state())
    }

    /// [`Environment::step`], calling `observe` after every physics substep (the physics audit
    /// follows the pot through the substeps; it changes nothing).
    pub fn step_observed(&mut self, joint: &[usize], observe: &mut dyn FnMut(&MjData<Arc<MjModel>>)) -> Result<StepResult, EnvError> {
        check_joint_action(&self.spec, joint)?;
        if self.now.episode.is_none() {
            return Err(EnvError::new(format!("{}: step() before reset(); call reset(episode) first", self.spec.name)));
        }
        if self.now.step >= self.cfg.horizon {
            return Err(EnvError::new(format!(
                "{}: step {} is past the horizon {}; call reset(episode) for a new episode",
                self.spec.name,
                self.now.step + 1,
                self.cfg.horizon
            )));
        }
        for (a, &act) in joint.iter().enumerate() {
            let (j2, j3) = ARM_ACTIONS[act];
            let ctl = &mut self.now.control[a];
            ctl.target = [0.0; 6];
            ctl.target[1] = joint_speed(j2, self.cfg.action_speed);
            ctl.target[2] = joint_speed(j3, self.cfg.action_speed);
        }
        for _ in 0..self.cfg.substeps {
            self.substep();
            observe(&self.data);
        }
        self.now.step += 1;
        let p = self.data.xpos()[self.pot_body];
        let q = self.now.last_pot_pos;
        self.now.last_step_move = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        self.now.last_pot_pos = p;
        let reading = self.reading();
        let before = std::mem::replace(&mut self.now.last_reading, reading.clone());
        let mut rewards = Vec::with_capacity(joint.len());
        let mut reward_terms = Vec::with_capacity(joint.len());
        for (a, &act) in joint.iter().enumerate() {
            let t = self.terms(&before, &reading, a, act);
            let t32: Vec<f32> = t.iter().map(|&x| x as f32).collect();
            rewards.push(t32.iter().sum());
            reward_terms.push(t32);
        }
        let state = self.state();
        if state.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::new(format!(
                "{}: simulation diverged at step {} of episode {:?} (non-finite joint angle)",
                self.spec.name, self.now.step, self.now.episode
            )));
        }
        Ok(StepResult {
            state,
            rewards,
            reward_terms,
            terminal: false,
            truncated: self.now.step == self.cfg.horizon,
            diagnostics: Self::diagnostics_of(&reading),
        })
    }
}

/// Everything a [`PotLift`] carries from one step to the next (the MuJoCo data in full and
/// the [`Carried`] state), to go back to a state.
pub struct Snapshot {
    data: MjData<Arc<MjModel>>,
    now: Carried,
}

impl PotLift {
    /// The scene's state now, for [`PotLift::restore`]: stepping after a restore gives
    /// exactly what stepping from here gives (mj_copyData copies the warm start too).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot { data: self.data.clone(), now: self.now.clone() }
    }

    /// Go back to the state of `snap` (taken from this scene).
    pub fn restore(&mut self, snap: &Snapshot) -> Result<(), EnvError> {
        snap.data.copy_to(&mut self.data).map_err(|e| EnvError::new(format!("{}: cannot restore a snapshot of another model: {e}", self.spec.name)))?;
        self.now = snap.now.clone();
        Ok(())
    }
}

impl PotLift {
    /// Starts (or stops, returning it) a log of the ctrl vector of every physics step.
    pub fn log_ctrl(&mut self, on: bool) -> Option<Vec<f64>> {
        std::mem::replace(&mut self.ctrl_log, on.then(Vec::new))
    }

    /// Steps the bare physics with logged ctrl vectors (no controller, no reward): the
    /// baseline the environment's overhead is measured against, on the same trajectory.
    pub fn replay_raw(&mut self, ctrl_log: &[f64]) {
        let nu = self.data.ctrl().len();
        for c in ctrl_log.chunks_exact(nu) {
            self.data.ctrl_mut().copy_from_slice(c);
            self.data.step();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `lifts` reads the joint-2 component of ARM_ACTIONS: actions 2 and 3 elevate the
    /// shoulder, 0 and 1 hold it, and LIFT is one that does.
    #[test]
    fn lifts_is_the_joint2_component() {
        assert_eq!((0..ARM_ACTIONS.len()).map(lifts).collect::<Vec<_>>(), [false, false, true, true]);
        assert!(lifts(LIFT));
    }
}
