//! What the robot topics cost the sim per control step: `robot_state` (MuJoCo's kinematics on
//! scratch data, the joint states and every moving frame) against the control step itself, and
//! the URDF's generation once per run.
//! `cargo run --release -p qvec-scene --example robot_cost`
use qvec_core::Environment;
use qvec_scene::config::SceneConfig;
use qvec_scene::env::PotLift;
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    for preset in ["case1", "tri_case1"] {
        let mut env = PotLift::new(SceneConfig::preset(preset)?, 0)?;
        let t = Instant::now();
        let model = env.robot_model()?.expect("a robot");
        let urdf_us = t.elapsed().as_secs_f64() * 1e6;
        env.reset(0)?;
        let (mut step_s, mut state_s, mut frames) = (0.0, 0.0, 0);
        let steps = 100;
        for _ in 0..steps {
            let t = Instant::now();
            env.step(&vec![qvec_scene::LIFT; env.arms()])?;
            step_s += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let s = env.robot_state().expect("a robot");
            state_s += t.elapsed().as_secs_f64();
            frames = s.frames.len();
        }
        println!(
            "{preset}: URDF {} bytes in {urdf_us:.0} us, {} fixed frames; per control step: env.step {:.0} us, robot_state {:.1} us ({:.2} % of the step; {frames} moving frames)",
            model.urdf.len(),
            model.fixed_frames.len(),
            step_s / steps as f64 * 1e6,
            state_s / steps as f64 * 1e6,
            100.0 * state_s / step_s
        );
    }
    Ok(())
}
