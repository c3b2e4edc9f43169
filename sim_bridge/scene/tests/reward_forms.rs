//! The reward forms of eq. (1): level and per-step change (potential differences), the
//! per-step rise saturation, and the handle-based heights. The default game is covered by
//! scene.rs.

use qvec_core::env::Environment;
use qvec_scene::config::{HeightOf, RewardForm};
use qvec_scene::{SceneConfig, PotLift, LIFT};

fn returns(cfg: SceneConfig, joint: [usize; 2]) -> (Vec<[f64; 4]>, PotLift) {
    let mut env = PotLift::new(cfg, 3).unwrap();
    env.reset(0).unwrap();
    let mut sums = vec![[0.0f64; 4]; 2];
    for _ in 0..40 {
        let s = env.step(&joint).unwrap();
        for (i, terms) in s.reward_terms.iter().enumerate() {
            for (k, t) in terms.iter().enumerate() {
                sums[i][k] += *t as f64;
            }
        }
    }
    (sums, env)
}

#[test]
fn change_form_telescopes_to_the_final_level() {
    let mut level = SceneConfig::default();
    level.weights.form = RewardForm::Level;
    level.weights.height_of = HeightOf::HighestHandle;
    level.weights.height_cap = 1.0;
    level.weights.angle_sq = 100.0;
    let change = {
        let mut c = level.clone();
        c.weights.form = RewardForm::Change;
        c.weights.rise_per_step = 0.0; // the saturation is what breaks telescoping, on purpose
        c
    };
    // Right arm lifts alone: the pot rises on one side and tilts.
    let (sums, env) = returns(change, [0, LIFT]);
    let r = env.reading();
    let w = &level.weights;
    let rise = r.handle_rise[0].max(r.handle_rise[1]);
    assert!(rise > 0.05 && r.handle_rise[1] > r.handle_rise[0], "right handle rose {:?}", r.handle_rise);
    // Sum of per-step height changes = final height potential (it starts at ~0 after settling).
    let final_height = w.height * rise / w.height_cap;
    assert!((sums[0][0] - final_height).abs() < 0.05, "height: {} vs {final_height}", sums[0][0]);
    let final_angle = -w.angle * r.tilt - w.angle_sq * r.tilt * r.tilt;
    assert!((sums[1][1] - final_angle).abs() < 0.05, "angle: {} vs {final_angle}", sums[1][1]);
    // The action cost is per step either way.
    assert_eq!(sums[1][3], -5.0 * 40.0);
    assert_eq!(sums[0][3], 0.0);

    // The highest handle rises about twice as far as the centre when one arm lifts.
    assert!(rise > 1.6 * r.height, "highest handle {rise:.3} vs centre {:.3}", r.height);
}

#[test]
fn rise_saturation_pays_a_fast_step_little_more_than_a_slow_one() {
    let cfg = SceneConfig::default();
    let w = cfg.weights.clone();
    assert_eq!(w.form, RewardForm::Change);
    let per_metre = w.height / w.height_cap;
    let height_term = |joint: [usize; 2]| {
        let mut env = PotLift::new(cfg.clone(), 0).unwrap();
        env.reset(0).unwrap();
        for _ in 0..5 {
            env.step(&[LIFT, LIFT]).unwrap();
        }
        let before = env.reading().height;
        let s = env.step(&joint).unwrap();
        (env.reading().height - before, s.reward_terms[0][0] as f64)
    };
    let (one_rise, one) = height_term([LIFT, 0]);
    let (both_rise, both) = height_term([LIFT, LIFT]);
    // Two arms raise the centre about twice as far in a step ...
    assert!(both_rise > 1.6 * one_rise && one_rise > 0.001, "rises {one_rise:.4} vs {both_rise:.4}");
    // ... but earn well under twice the height reward, and never more than the saturation.
    assert!(both < 1.5 * one && both > one, "height terms {one:.2} vs {both:.2}");
    let s = w.rise_per_step * per_metre;
    assert!(both < s && one < per_metre * one_rise, "{both} vs cap {s}");
}

#[test]
fn elbow_soft_limit_holds_joint_three() {
    let cfg = SceneConfig::default();
    assert_eq!(cfg.max_travel_elbow, Some(0.05));
    let mut env = PotLift::new(cfg, 1).unwrap();
    env.reset(0).unwrap();
    for _ in 0..40 {
        env.step(&[1, 1]).unwrap(); // joint 3 elevates on both arms
    }
    let r = env.reading();
    assert!(r.j3_travel.iter().all(|&t| (0.04..0.07).contains(&t)), "joint 3 travel {:?}", r.j3_travel);
    let mut bad = SceneConfig::default();
    bad.max_travel_elbow = Some(f64::NAN);
    let e = PotLift::new(bad, 1).err().expect("NaN limit rejected").to_string();
    assert!(e.contains("max_travel_elbow"), "{e}");
}

#[test]
fn soft_max_height_lies_between_mean_and_max_of_the_handles() {
    let mut cfg = SceneConfig::default();
    cfg.weights.form = RewardForm::Level;
    cfg.weights.height_of = HeightOf::SoftMaxHandle;
    cfg.weights.height_temperature = 0.01;
    cfg.weights.height_cap = 1.0;
    cfg.weights.height = 1.0;
    let mut env = PotLift::new(cfg, 2).unwrap();
    env.reset(0).unwrap();
    let mut last = None;
    for _ in 0..20 {
        last = Some(env.step(&[LIFT, 0]).unwrap()); // left alone: its handle rises, the other stays
    }
    let height = last.unwrap().reward_terms[0][0] as f64; // level form: the height potential itself
    let r = env.reading();
    let (x, y) = (r.handle_rise[0], r.handle_rise[1]);
    assert!(x > y + 0.02, "left handle should lead: {x} vs {y}");
    assert!(height > (x + y) / 2.0 && height < x.max(y), "soft max {height} outside ({}, {})", (x + y) / 2.0, x.max(y));
    let mut bad = SceneConfig::default();
    bad.weights.height_temperature = 0.0;
    let e = PotLift::new(bad, 1).err().expect("zero temperature rejected").to_string();
    assert!(e.contains("height_temperature"), "{e}");
}
