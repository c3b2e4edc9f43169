//! What a sim publishes about its environment, as messages: the SimState of every step and the
//! robot topics (`/joint_states`, `/tf`, `/tf_static`, `/robot_description`). One builder for the
//! sim node, which publishes them over DDS, and for recordings made without DDS (the Python
//! package's evaluation bags), so that both carry the same fields from the same step results.

use qvec_core::env::{EnvSpec, FramePose, RobotModel, RobotState, StepResult};
use qvec_msgs::{Header, JointState, Quaternion, RosString, SimState, TFMessage, Transform, TransformStamped, Vector3};

/// The SimStates of one run's environment.
#[derive(Clone, Debug)]
pub struct SimStates {
    run_id: String,
    state_names: Vec<String>,
    reward_terms: Vec<String>,
    diagnostics: Vec<String>,
    horizon: u64,
}

impl SimStates {
    pub fn new(run_id: &str, spec: &EnvSpec) -> Self {
        Self {
            run_id: run_id.to_string(),
            state_names: spec.state_names.clone(),
            reward_terms: spec.reward_terms.clone(),
            diagnostics: spec.diagnostics.clone(),
            horizon: spec.horizon,
        }
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The joint state as ROS's JointState (the observation's named coordinates).
    fn joint_state(&self, obs: &[f32]) -> JointState {
        JointState {
            header: Header::now(),
            name: self.state_names.clone(),
            position: obs.iter().map(|&x| x as f64).collect(),
            velocity: Vec::new(),
            effort: Vec::new(),
        }
    }

    /// SimState(e, 0): the reset state `obs`, with its diagnostics; no rewards yet.
    pub fn reset(&self, episode: u64, obs: Vec<f32>, diagnostics: Vec<f64>) -> SimState {
        SimState {
            header: Header::now(),
            run_id: self.run_id.clone(),
            episode,
            step: 0,
            joint_state: self.joint_state(&obs),
            observation: obs,
            reward_term_names: self.reward_terms.clone(),
            diagnostic_names: self.diagnostics.clone(),
            diagnostics,
            ..Default::default()
        }
    }

    /// SimState(e, step) after `joint` (number `index` of the joint space) was applied with
    /// `result`. The episode ends at a terminal state or at the horizon (a truncation).
    pub fn after(&self, episode: u64, step: u64, joint: &[usize], index: usize, result: StepResult) -> SimState {
        let done = result.done() || step >= self.horizon;
        SimState {
            header: Header::now(),
            run_id: self.run_id.clone(),
            episode,
            step,
            joint_state: self.joint_state(&result.state),
            observation: result.state,
            applied_actions: joint.iter().map(|&a| a as u32).collect(),
            applied_joint_index: index as u64,
            rewards: result.rewards,
            reward_term_names: self.reward_terms.clone(),
            reward_terms: result.reward_terms.into_iter().flatten().collect(),
            done,
            terminal: result.terminal,
            truncated: done && !result.terminal,
            diagnostic_names: self.diagnostics.clone(),
            diagnostics: result.diagnostics,
        }
    }
}

fn transform(header: &Header, f: FramePose) -> TransformStamped {
    let [w, x, y, z] = f.rotation;
    let [tx, ty, tz] = f.translation;
    TransformStamped {
        header: Header { stamp: header.stamp, frame_id: f.parent },
        child_frame_id: f.child,
        transform: Transform { translation: Vector3 { x: tx, y: ty, z: tz }, rotation: Quaternion { x, y, z, w } },
    }
}

/// `/robot_description` (the URDF) and `/tf_static` (the fixed frames), published once.
pub fn robot_static(model: RobotModel) -> (RosString, TFMessage) {
    let header = Header::now();
    (RosString { data: model.urdf }, TFMessage { transforms: model.fixed_frames.into_iter().map(|f| transform(&header, f)).collect() })
}

/// `/joint_states` and `/tf` of a state, stamped as its SimState (`header`).
pub fn robot_state(header: &Header, state: RobotState) -> (JointState, TFMessage) {
    let joints = JointState {
        header: Header { stamp: header.stamp, frame_id: String::new() },
        name: state.joint_names,
        position: state.position,
        velocity: state.velocity,
        effort: Vec::new(),
    };
    (joints, TFMessage { transforms: state.frames.into_iter().map(|f| transform(header, f)).collect() })
}
