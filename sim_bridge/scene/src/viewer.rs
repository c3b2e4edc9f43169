//! MuJoCo's interactive viewer on a running scene (mujoco-rs `viewer` feature), as robosuite's
//! `has_renderer`: `--viewer` on `sim_bridge_node` and the in-process example.
//!
//! The viewer draws a copy of the scene's positions, never the simulated data itself, so what a
//! person does in the window (dragging a body, pausing) cannot change a run: runs stay
//! bitwise equal to runs without it. Without a display the viewer says so in one line and the
//! run goes on.

use crate::env::PotLift;
use mujoco_rs::prelude::*;
use mujoco_rs::viewer::MjViewer;
use qvec_core::env::{EnvError, EnvSpec, Environment, RobotModel, RobotState, StepResult};
use std::sync::Arc;

pub struct LiveViewer {
    viewer: MjViewer,
    data: MjData<Arc<MjModel>>,
    closed: bool,
}

impl LiveViewer {
    /// Opens the viewer on `env`'s model, or says in one line why not and returns `None`.
    pub fn open(env: &PotLift) -> Option<Self> {
        if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
            eprintln!("--viewer: no display here (DISPLAY and WAYLAND_DISPLAY are unset); going on without the viewer");
            return None;
        }
        let model = match env.config().model_path().map_err(|e| e.to_string()).and_then(|p| MjModel::from_xml(p).map_err(|e| e.to_string())) {
            Ok(m) => Arc::new(m),
            Err(e) => {
                eprintln!("--viewer: cannot load the scene for the viewer ({e}); going on without it");
                return None;
            }
        };
        match MjViewer::launch_passive(&model, 0) {
            Ok(viewer) => Some(Self { viewer, data: MjData::new(model), closed: false }),
            Err(e) => {
                eprintln!("--viewer: cannot open MuJoCo's viewer ({e:?}); going on without it");
                None
            }
        }
    }

    /// Shows the scene's current positions (call after each reset and step).
    pub fn show(&mut self, env: &PotLift) {
        if self.closed {
            return;
        }
        if !self.viewer.running() {
            self.closed = true;
            eprintln!("--viewer: window closed; the run goes on");
            return;
        }
        self.data.qpos_mut().copy_from_slice(env.data().qpos());
        self.data.forward();
        self.viewer.sync_data(&mut self.data);
        if let Err(e) = self.viewer.render() {
            self.closed = true;
            eprintln!("--viewer: {e:?}; the run goes on without the viewer");
        }
    }
}

/// The scene with an optional live viewer: the same [`Environment`], shown after every reset
/// and step.
pub struct Viewed {
    pub env: PotLift,
    viewer: Option<LiveViewer>,
}

impl Viewed {
    /// `show`: open the viewer (where a display exists).
    pub fn new(env: PotLift, show: bool) -> Self {
        let viewer = if show { LiveViewer::open(&env) } else { None };
        Self { env, viewer }
    }
}

impl Environment for Viewed {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }

    fn reset(&mut self, episode: u64) -> Result<Vec<f32>, EnvError> {
        let s = self.env.reset(episode)?;
        if let Some(v) = &mut self.viewer {
            v.show(&self.env);
        }
        Ok(s)
    }

    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError> {
        let r = self.env.step(joint)?;
        if let Some(v) = &mut self.viewer {
            v.show(&self.env);
        }
        Ok(r)
    }

    fn diagnostics(&self) -> Vec<f64> {
        self.env.diagnostics()
    }

    fn robot_model(&self) -> Result<Option<RobotModel>, EnvError> {
        self.env.robot_model()
    }

    fn robot_state(&self) -> Option<RobotState> {
        self.env.robot_state()
    }
}
