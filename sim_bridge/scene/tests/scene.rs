//! Physical checks of the pot-lift scene, the probe's predictions and config errors.
//! Each test runs at most a few episodes (~0.5 s each) to keep `cargo test` light.

use qvec_core::env::Environment;
use qvec_core::Operator;
use qvec_scene::probe::{lead_in, stage_game, step_game, ProbedGame};
use qvec_scene::{SceneConfig, PotLift, LIFT};

const HEIGHT: usize = 0;
const TILT: usize = 1;
const LEFT_GRASP: usize = 4;
const RIGHT_GRASP: usize = 5;

/// Runs one full episode of a constant joint action; returns every step's diagnostics.
fn episode(joint: [usize; 2], seed: u64) -> Vec<Vec<f64>> {
    let mut env = PotLift::new(SceneConfig::default(), seed).unwrap();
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
    let mut env = PotLift::new(SceneConfig::default(), 3).unwrap();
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
        let mut env = PotLift::new(SceneConfig::default(), seed).unwrap();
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

fn assert_picks(game: &ProbedGame, max: [bool; 2], nash: &[[bool; 2]], maximin: [bool; 2]) {
    let shown = game.render();
    assert_eq!(game.pick(Operator::Max), max, "{shown}");
    assert!(nash.iter().any(|n| game.pick(Operator::Nash) == *n), "{shown}");
    assert_eq!(game.pick(Operator::Maximin), maximin, "{shown}");
}

#[test]
fn one_step_games_along_the_path_are_the_papers_tables() {
    // The game a DQN agent's Q-values are built from is the one-step game at each state it
    // visits. Physics does not depend on c, so each state is simulated once and re-costed.
    let case2 = SceneConfig::preset("case2").unwrap().costs;
    let mut env = PotLift::new(SceneConfig::preset("case1").unwrap(), 0).unwrap();
    // Reset, part-way up together, the left ahead, the right ahead, the left ahead mid-way.
    for lead in ["b0", "b10", "l4", "r4", "b8,l6"] {
        let (g1, _) = step_game(&mut env, &lead_in(lead, 2).unwrap()).unwrap();
        // Table I: Max (0, 0); Nash one arm, either; Maximin both.
        assert_picks(&g1, [false, false], &[[true, false], [false, true]], [true, true]);
        let c = &g1.cells;
        // The paper's shape: p1 = what the non-lifter gets when one arm lifts, p2 = both (+5).
        for (p1, p2) in [(c[2].returns[1], c[3].returns[0] + 5.0), (c[1].returns[0], c[3].returns[1] + 5.0)] {
            assert!(p1 > 5.0 && p2 > p1 && p1 > p2 - 5.0, "at {lead}: p1 {p1:.2}, p2 {p2:.2}\n{}", g1.render());
        }
        // Table II: Max (-0.1, 0); Nash (-0.1, 0); Maximin both.
        assert_picks(&g1.with_costs(case2.clone()).unwrap(), [true, false], &[[true, false]], [true, true]);
    }
    // Once a lone left arm has raised the centre past the height cap, the right arm's lift is
    // not worth its cost in either case: a lone lifter is not followed.
    let (g, _) = step_game(&mut env, &lead_in("l34", 2).unwrap()).unwrap();
    assert!(g.cells[0].final_height > SceneConfig::default().weights.height_cap, "{}", g.render());
    assert_picks(&g, [false, false], &[[false, false]], [false, false]);
    let g2 = g.with_costs(case2).unwrap();
    assert!(!g2.pick(Operator::Max)[1] && !g2.pick(Operator::Nash)[1], "{}", g2.render());
    assert!(step_game(&mut env, &lead_in("b100", 2).unwrap()).unwrap_err().to_string().contains("no step"));
    for bad in ["x3", "b", "l-1", ""] {
        assert!(lead_in(bad, 2).unwrap_err().to_string().contains("expected b, l or r"), "{bad}");
    }
}

#[test]
fn episode_probe_recosts_one_simulation() {
    // The episode-level game of constant policies: simulated once, re-costed for case 2.
    let case1 = stage_game(&SceneConfig::preset("case1").unwrap(), 1).unwrap();
    let case2 = case1.with_costs(SceneConfig::preset("case2").unwrap().costs).unwrap();
    for (a, b) in case1.cells.iter().zip(&case2.cells) {
        assert_eq!(a.gross, b.gross);
        assert_eq!(b.returns[0], b.gross[0], "the left arm is free in case 2");
        assert_eq!(a.returns[1], b.returns[1], "the right arm's cost is the same");
    }
    // Both arms lifting the whole episode raise the pot past the cap, level.
    let both = &case1.cells[3];
    assert!(both.final_height > 0.1 && both.final_tilt_deg < 5.0, "{}", case1.render());
}

#[test]
fn bad_configuration_is_a_clear_error() {
    let e = SceneConfig::preset("case3").unwrap_err().to_string();
    assert!(e.contains("case3") && e.contains("case1") && e.contains("case2"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.costs[1] = f64::NAN;
    let e = PotLift::new(cfg, 0).err().expect("NaN cost must be refused").to_string();
    assert!(e.contains("costs[1]") && e.contains("NaN") && e.contains("finite"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.weights.height_cap = 0.0;
    let e = PotLift::new(cfg, 0).err().unwrap().to_string();
    assert!(e.contains("height_cap") && e.contains("> 0"), "{e}");

    let mut env = PotLift::new(SceneConfig::default(), 0).unwrap();
    let e = env.step(&[0, 0]).unwrap_err().to_string();
    assert!(e.contains("before reset"), "{e}");
    env.reset(0).unwrap();
    let e = env.step(&[0]).unwrap_err().to_string();
    assert!(e.contains("[0]") && e.contains("one per agent (2)"), "{e}");
    let e = env.step(&[0, 4]).unwrap_err().to_string();
    assert!(e.contains("agent 1") && e.contains("0..4"), "{e}");

    let mut cfg = SceneConfig::default();
    cfg.model_path = Some("/nonexistent/scene.xml".into());
    let e = PotLift::new(cfg, 0).err().unwrap().to_string();
    assert!(e.contains("/nonexistent/scene.xml"), "{e}");

    let bad: Result<SceneConfig, _> = serde_json::from_str(r#"{"costs": [0, -5], "horizonn": 5}"#);
    assert!(bad.unwrap_err().to_string().contains("horizonn"));
}

/// A preset is its own option, never costs; records of older runs that spell it as their costs
/// are still read as that preset.
#[test]
fn a_preset_is_never_costs_except_in_older_records() {
    use qvec_scene::{Preset, PresetScene, SceneChoice};
    let e = SceneChoice { costs: Some("case2".into()), ..Default::default() }.build().unwrap_err().to_string();
    assert!(e.contains("write --preset case2"), "{e}");
    let old = SceneChoice::of_record(None, Some("case2")).unwrap();
    assert_eq!((old.preset, old.costs.as_deref()), (Some(Preset::Case2), None));
    assert_eq!(old.build().unwrap(), Preset::Case2.scene());
    let now = SceneChoice::of_record(Some("table3"), Some("0,-4")).unwrap();
    assert_eq!((now.preset, now.costs.as_deref()), (Some(Preset::Table3), Some("0,-4")));
    assert_eq!(now.build().unwrap().costs, vec![0.0, -4.0]);
    let e = SceneChoice::of_record(Some("case9"), None).unwrap_err().to_string();
    assert!(e.contains("scene_preset") && e.contains("\"case9\""), "{e}");
    assert!(Preset::Table3.changes_more_than_costs() && !Preset::Case2.changes_more_than_costs());
    for p in Preset::ALL {
        assert_eq!(serde_json::to_string(&p).unwrap(), format!("\"{p}\""));
        assert_eq!(serde_json::from_str::<Preset>(&format!("\"{p}\"")).unwrap(), p);
    }
}

/// The torque limits come from the motors' `ctrlrange` in the MJCF. A run record written while
/// they were a config field still loads when it agrees with the MJCF and is refused when not.
#[test]
fn torque_limits_are_the_mjcf_ctrlrange() {
    let old = SceneConfig::default()
        .patched(&["gains.torque_limit = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]".to_string()])
        .expect("an old record's limits parse");
    PotLift::new(old, 0).expect("limits equal to the MJCF's are accepted");
    let other = SceneConfig::default()
        .patched(&["gains.torque_limit = [150.0, 150.0, 150.0, 28.0, 28.0, 20.0]".to_string()])
        .unwrap();
    let e = PotLift::new(other, 0).err().expect("limits that differ from the MJCF's are refused").to_string();
    assert!(e.contains("torque_limit") && e.contains("ctrlrange") && e.contains("20.0"), "{e}");
    let toml = toml::to_string(&SceneConfig::default()).unwrap();
    assert!(!toml.contains("torque_limit"), "new records do not carry the limits:\n{toml}");
}
