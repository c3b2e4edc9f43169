//! One arm of n lifting alone: per step, the tilt, the pot's step move and each grasp test
//! (where a lone lift loses a grasp, for the n-arm scene's limits).
use qvec_core::Environment;
use qvec_scene::{PotLift, SceneConfig, LIFT};

fn main() -> anyhow::Result<()> {
    let mut a = std::env::args().skip(1);
    let n: usize = a.next().unwrap_or("3".into()).parse()?;
    let travel: f64 = a.next().unwrap_or("0.35".into()).parse()?;
    let lifter: usize = a.next().unwrap_or("0".into()).parse()?;
    for seed in 0..6 {
        let cfg = SceneConfig { max_travel: travel, ..SceneConfig::for_arms(n) };
        let mut env = PotLift::new(cfg, seed)?;
        env.reset(0)?;
        let joint: Vec<usize> = (0..n).map(|i| if i == lifter { LIFT } else { 0 }).collect();
        let mut first_loss = None;
        let mut max_tilt: f64 = 0.0;
        let mut lost = String::new();
        for t in 0..100 {
            env.step(&joint)?;
            let r = env.reading();
            max_tilt = max_tilt.max(r.tilt.to_degrees());
            if !r.grasp.iter().all(|&g| g) {
                lost += &format!(" {t}:{:?}", r.grasp.iter().map(|&g| g as u8).collect::<Vec<_>>());
            }
            if first_loss.is_none() && !r.grasp.iter().all(|&g| g) {
                first_loss = Some((t, r.tilt.to_degrees(), r.grasp.clone(), r.grip_dist.clone(), r.j2_travel[lifter]));
            }
        }
        println!("seed {seed}: max tilt {max_tilt:.1} deg; first loss {first_loss:?}; lost at{lost}");
    }
    Ok(())
}
