//! Physical checks of the pot-lift scene, the probe's predictions and config errors.
//! Each test runs at most a few episodes (~0.5 s each) to keep `cargo test` light.

use qvec_core::env::Environment;
use qvec_core::Operator;
use qvec_sim::probe::{stage_game, StageGame};
use qvec_sim::{SceneConfig, TwoArmLift, LIFT};

const HEIGHT: usize = 0;
const TILT: usize = 1;
const LEFT_GRASP: usize = 4;
const RIGHT_GRASP: usize = 5;

/// Runs one full episode of a constant joint action; returns every step's diagnostics.
fn episode(joint: [usize; 2], seed: u64) -> Vec<Vec<f64>> {
    let mut env = TwoArmLift::new(SceneConfig::default(), seed).unwrap();
    env.reset(0).unwrap();
    let mut out = Vec::new();
    loop {
        let s = env.step(&joint).unwrap();
        let sum: f32 = s.reward_terms[0].iter().sum();
        assert!((sum - s.rewards[0]).abs() < 1e-3, "reward terms must sum to the reward");
        out.push(s.diagnostics.clone());
        if s.done() {
            assert!(s.truncated && !s.terminal, "the horizon is a truncation, not a terminal state");
            break;
        }
    }
    out
}

#[test]
fn both_arms_lift_the_pot_level_and_keep_their_grasps() {
    let d = episode([LIFT, LIFT], 1);
    assert_eq!(d.len(), 100, "horizon 100");
    let last = d.last().unwrap();
    assert!(last[HEIGHT] >= 0.15, "pot rose only {:.3} m", last[HEIGHT]);
    let max_tilt = d.iter().map(|x| x[TILT]).fold(0.0, f64::max);
    assert!(max_tilt < 15.0, "pot tilted {max_tilt:.1} deg while both arms lifted");
    assert_eq!((last[LEFT_GRASP], last[RIGHT_GRASP]), (1.0, 1.0), "both grasps held at the end");
}

#[test]
fn one_arm_alone_tilts_the_pot() {
    let d = episode([LIFT, 0], 2);
    let max_tilt = d.iter().map(|x| x[TILT]).fold(0.0, f64::max);
    assert!(max_tilt > 20.0, "left arm alone tilted the pot only {max_tilt:.1} deg");
    // The left (lifting) side rose, so the pot's centre did too, by about half.
    let last = d.last().unwrap();
    assert!(last[HEIGHT] > 0.04 && last[HEIGHT] < 0.14, "pot centre at {:.3} m", last[HEIGHT]);
}

#[test]
fn nobody_moving_leaves_the_pot_on_the_table() {
    let mut env = TwoArmLift::new(SceneConfig::default(), 3).unwrap();
    env.reset(0).unwrap();
    for _ in 0..40 {
        let s = env.step(&[0, 0]).unwrap();
        assert!(s.diagnostics[HEIGHT].abs() < 0.005, "pot moved to {:.4} m", s.diagnostics[HEIGHT]);
        assert!(s.diagnostics[TILT] < 3.0, "pot tilted {:.2} deg", s.diagnostics[TILT]);
        assert_eq!((s.diagnostics[LEFT_GRASP], s.diagnostics[RIGHT_GRASP]), (1.0, 1.0));
    }
}

#[test]
fn stepping_is_deterministic_for_a_seed_and_episode() {
    let run = |seed: u64, episode: u64| {
        let mut env = TwoArmLift::new(SceneConfig::default(), seed).unwrap();
        let s0 = env.reset(episode).unwrap();
        let mut trace = vec![s0];
        for t in 0..12usize {
            let s = env.step(&[t % 4, (t / 3) % 4]).unwrap();
            trace.push(s.state.clone());
            trace.push(s.rewards.clone());
        }
        trace
    };
    let a = run(5, 2);
    assert_eq!(a, run(5, 2), "same seed and episode must replay bit for bit");
    assert_ne!(a[0], run(5, 3)[0], "another episode draws other reset noise");
    assert_ne!(a[0], run(6, 2)[0], "another seed draws other reset noise");
}

fn assert_picks(game: &StageGame, max: [bool; 2], nash: &[[bool; 2]], maximin: [bool; 2]) {
    let shown = game.render();
    assert_eq!(game.pick(Operator::Max), max, "{shown}");
    assert!(nash.contains(&game.pick(Operator::Nash)), "{shown}");
    assert_eq!(game.pick(Operator::Maximin), maximin, "{shown}");
}

#[test]
fn probe_predicts_the_papers_tables_for_both_presets() {
    // Physics does not depend on c, so one simulation of the four cells serves both cases.
    let case1 = stage_game(&SceneConfig::preset("case1").unwrap(), 1).unwrap();
    // Table I: Max (0, 0); Nash one arm, either; Maximin both.
    assert_picks(&case1, [false, false], &[[true, false], [false, true]], [true, true]);
    let c = &case1.cells;
    let per_step = |x: f64| x / 100.0;
    // The paper's shape, per step: p1 = R^2(left lifts), p2 = R(both) + 5.
    let p1 = per_step(c[2].returns[1]);
    let p2 = per_step(c[3].returns[0]) + 5.0;
    assert!(p2 > p1 && p1 > p2 - 5.0 && p1 > 5.0, "p1 {p1:.2}, p2 {p2:.2}\n{}", case1.render());
    let case2 = case1.with_costs(SceneConfig::preset("case2").unwrap().costs).unwrap();
    // Table II: Max (-0.1, 0); Nash (-0.1, 0); Maximin both.
    assert_picks(&case2, [true, false], &[[true, false]], [true, true]);
}

#[test]
fn bad_configuration_is_a_clear_error() {
    let e = SceneConfig::preset("case3").unwrap_err().to_string();
    assert!(e.contains("case3") && e.contains("case1") && e.contains("case2"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.costs[1] = f64::NAN;
    let e = TwoArmLift::new(cfg, 0).err().expect("NaN cost must be refused").to_string();
    assert!(e.contains("costs[1]") && e.contains("NaN") && e.contains("finite"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.weights.height_cap = 0.0;
    let e = TwoArmLift::new(cfg, 0).err().unwrap().to_string();
    assert!(e.contains("height_cap") && e.contains("> 0"), "{e}");

    let mut env = TwoArmLift::new(SceneConfig::default(), 0).unwrap();
    let e = env.step(&[0, 0]).unwrap_err().to_string();
    assert!(e.contains("before reset"), "{e}");
    env.reset(0).unwrap();
    let e = env.step(&[0]).unwrap_err().to_string();
    assert!(e.contains("[0]") && e.contains("one per agent (2)"), "{e}");
    let e = env.step(&[0, 4]).unwrap_err().to_string();
    assert!(e.contains("agent 1") && e.contains("0..4"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.model_path = Some("/nonexistent/scene.xml".into());
    let e = TwoArmLift::new(cfg, 0).err().unwrap().to_string();
    assert!(e.contains("/nonexistent/scene.xml"), "{e}");

    let bad: Result<SceneConfig, _> = serde_json::from_str(r#"{"costs": [0, -5], "horizonn": 5}"#);
    assert!(bad.unwrap_err().to_string().contains("horizonn"));
}
