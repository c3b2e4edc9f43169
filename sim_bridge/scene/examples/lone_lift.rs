//! One arm of n lifting alone: per step, the tilt, the pot's step move and each grasp test
//! (where a lone lift loses a grasp, for the n-arm scene's limits).
//! `cargo run -p qvec-scene --example lone_lift -- N TRAVEL LIFTER [SEEDS [GRIP [MJCF]]]`, e.g.
//! `-- 3 0.35 2 63` (GRIP: N per finger, default the scene's; MJCF: a variant of the scene to try
//! instead of the repository's).
use qvec_core::Environment;
use qvec_scene::{PotLift, SceneConfig, LIFT};

fn main() -> anyhow::Result<()> {
    let mut a = std::env::args().skip(1);
    let n: usize = a.next().unwrap_or("3".into()).parse()?;
    let travel: f64 = a.next().unwrap_or("0.35".into()).parse()?;
    let lifter: usize = a.next().unwrap_or("0".into()).parse()?;
    // Reset seeds as the physics audit numbers them, comma-separated (default 0-5).
    let seeds: Vec<u64> = match a.next() {
        Some(list) => list.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>()?,
        None => (0..6).collect(),
    };
    let grip: Option<f64> = a.next().map(|g| g.parse()).transpose()?;
    let model_path = a.next().map(std::path::PathBuf::from);
    for seed in seeds {
        let base = SceneConfig::for_arms(n);
        let cfg = SceneConfig { max_travel: travel, grip_force: grip.or(base.grip_force), model_path: model_path.clone(), ..base };
        let mut env = PotLift::new(cfg, seed)?;
        env.reset(0)?;
        let joint: Vec<usize> = (0..n).map(|i| if i == lifter { LIFT } else { 0 }).collect();
        let mut first_loss = None;
        let mut max_tilt: f64 = 0.0;
        let mut max_height: f64 = 0.0;
        let mut lost = String::new();
        for t in 0..100 {
            env.step(&joint)?;
            let r = env.reading();
            max_tilt = max_tilt.max(r.tilt.to_degrees());
            max_height = max_height.max(r.height);
            if !r.grasp.iter().all(|&g| g) {
                lost += &format!(" {t}:{:?} (grip {:?} m, tilt {:.1} deg)", r.grasp.iter().map(|&g| g as u8).collect::<Vec<_>>(), r.grip_dist.iter().map(|d| (d * 1000.0).round() / 1000.0).collect::<Vec<_>>(), r.tilt.to_degrees());
            }
            if first_loss.is_none() && !r.grasp.iter().all(|&g| g) {
                first_loss = Some((t, r.tilt.to_degrees(), r.grasp.clone(), r.grip_dist.clone(), r.j2_travel[lifter]));
            }
        }
        println!("seed {seed}: max tilt {max_tilt:.1} deg, max rise {:.1} mm; first loss {first_loss:?}; lost at{lost}", max_height * 1000.0);
    }
    Ok(())
}
