//! The generated n-arm scenes: the committed MJCF is the generator's output, loads, and puts
//! every arm on its handle at the grasp keyframe, the same way for every arm.

use qvec_core::env::Environment;
use qvec_scene::{mjcf, PotLift, SceneConfig};

#[test]
fn the_committed_scenes_are_the_generators_output() {
    for n in [3, 4] {
        let path = qvec_scene::root::repo_file(mjcf::scene_file(n).unwrap()).unwrap();
        let committed = std::fs::read_to_string(&path).unwrap();
        assert!(
            committed == mjcf::scene(n).unwrap(),
            "{} differs from the generator's output: rewrite it with `qvec scene-mjcf --arms {n} --out {}`",
            path.display(),
            path.display()
        );
    }
}

#[test]
fn every_arm_starts_on_its_handle_and_the_pot_weighs_the_same() {
    for n in [2, 3, 4] {
        // Without the reset noise (a few mm of grip distance per arm), to see the geometry alone.
        let cfg = SceneConfig { reset_noise: 0.0, ..SceneConfig::for_arms(n) };
        let mut env = PotLift::new(cfg, 0).unwrap();
        assert_eq!(env.spec().state_dim, 6 * n);
        assert_eq!(env.spec().action_sizes, vec![4; n]);
        assert_eq!(env.spec().diagnostics.len(), 3 + 5 * n);
        env.reset(0).unwrap();
        let r = env.reading();
        assert!(r.grasp.iter().all(|&g| g), "{n} arms: a grasp missing at reset: {r:?}");
        assert!(r.tilt.to_degrees() < 0.5, "{n} arms: the settled pot is tilted {} deg", r.tilt.to_degrees());
        // The grip points all sit the same distance from their handles (the pairs are one pair
        // turned about the pot).
        let d = &r.grip_dist;
        let spread = d.iter().cloned().fold(f64::MIN, f64::max) - d.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread < 2e-4, "{n} arms: grip distances {d:?}");
        let mass = env.model().body_subtreemass()[env.pot_body()];
        assert!((mass - mjcf::POT_MASS).abs() < 0.01, "{n} arms: pot mass {mass} kg; expected {} kg", mjcf::POT_MASS);
    }
}

#[test]
fn a_lone_lift_raises_its_own_handle_and_all_together_keep_the_pot_level() {
    let n = 3;
    let mut env = PotLift::new(SceneConfig::for_arms(n), 0).unwrap();
    for k in 0..n {
        env.reset(0).unwrap();
        let joint: Vec<usize> = (0..n).map(|i| if i == k { qvec_scene::LIFT } else { 0 }).collect();
        for _ in 0..20 {
            env.step(&joint).unwrap();
        }
        let r = env.reading();
        let own = r.handle_rise[k];
        assert!(own > 0.03, "arm {k} lifting alone raised its handle {own} m: {r:?}");
        for (i, &h) in r.handle_rise.iter().enumerate() {
            assert!(i == k || h < own / 2.0, "arm {k} lifting alone raised handle {i} by {h} m (its own {own})");
        }
        assert!(r.tilt.to_degrees() > 3.0, "a lone lift should tilt the pot: {} deg", r.tilt.to_degrees());
    }
    env.reset(0).unwrap();
    for _ in 0..20 {
        env.step(&[qvec_scene::LIFT; 3]).unwrap();
    }
    let r = env.reading();
    assert!(r.height > 0.05 && r.tilt.to_degrees() < 3.0, "all three lifting: {r:?}");
    assert!(r.grasp.iter().all(|&g| g), "{r:?}");
}

#[test]
fn a_scene_for_an_arm_count_without_one_is_refused_by_name() {
    let e = PotLift::new(SceneConfig::for_arms(7), 0).err().expect("7 arms has no scene");
    assert!(e.to_string().contains("7 arms"), "{e}");
    let e = SceneConfig { costs: vec![-5.0; 2], ..SceneConfig::for_arms(3) }.validate().unwrap_err();
    assert!(e.to_string().contains("costs") && e.to_string().contains("3 arms"), "{e}");
}

/// The fingers grip with the arm file's 30 N on two arms and with `N_ARM_GRIP_FORCE` on more
/// (set at load, `SceneConfig::grip_force`); a run record without the field keeps 30 N, and a
/// force that is not a positive number is refused by name.
#[test]
fn the_grip_force_is_the_scenes_setting() {
    use qvec_scene::config::N_ARM_GRIP_FORCE;
    for (n, force) in [(2, 30.0), (3, N_ARM_GRIP_FORCE), (4, N_ARM_GRIP_FORCE)] {
        let env = PotLift::new(SceneConfig::for_arms(n), 0).unwrap();
        let m = env.model();
        let fingers: Vec<usize> = (0..m.ffi().nu as usize)
            .filter(|&a| m.id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_ACTUATOR, a).is_some_and(|s| s.contains("finger")))
            .collect();
        assert_eq!(fingers.len(), 2 * n);
        for a in fingers {
            assert_eq!(m.actuator_forcerange()[a], [-force, force], "{n} arms, actuator {a}");
        }
    }
    let old: SceneConfig = serde_json::from_str(r#"{"arms": 3, "costs": [-5, -5, -5]}"#).unwrap();
    assert_eq!(old.grip_force, None);
    assert!(!toml::to_string(&SceneConfig::for_arms(2)).unwrap().contains("grip_force"));
    for bad in [0.0, -10.0, f64::NAN] {
        let cfg = SceneConfig { grip_force: Some(bad), ..SceneConfig::for_arms(3) };
        let e = PotLift::new(cfg, 0).err().expect("a bad grip force must be refused").to_string();
        assert!(e.contains("grip_force") && e.contains("> 0 N"), "{e}");
    }
}
