//! Effect of each constant joint action from reset: pot centre rise, tilt, highest-handle
//! rise, grip distances after k control steps. For reward design.
use qvec_core::Environment;
use qvec_scene::config::SceneConfig;
use qvec_scene::env::PotLift;

fn main() -> anyhow::Result<()> {
    let ks: Vec<u64> = vec![1, 4, 10, 20, 40, 100];
    let mut env = PotLift::new(SceneConfig::default(), 0)?;
    for a0 in 0..4 {
        for a1 in 0..4 {
            env.reset(0)?;
            let mut line = format!("({a0},{a1})");
            for k in 1..=100u64 {
                env.step(&[a0, a1])?;
                if ks.contains(&k) {
                    let r = env.reading();
                    let hmax = r.height + 0.16 * r.tilt.sin();
                    line += &format!(" | k{k}: h {:.3} hmax {:.3} tilt {:>4.1} d ({:.3},{:.3}) g {}{}", r.height, hmax, r.tilt.to_degrees(), r.grip_dist[0], r.grip_dist[1], r.grasp[0] as u8, r.grasp[1] as u8);
                }
            }
            println!("{line}");
        }
    }
    Ok(())
}
