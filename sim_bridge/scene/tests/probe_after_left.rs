//! The Table III probe: the stage game from a state where the left arm has lifted alone.

use qvec_scene::probe::stage_game_after;
use qvec_scene::SceneConfig;

#[test]
fn after_the_left_arm_reached_its_limit_its_own_action_no_longer_matters() {
    let cfg = SceneConfig::preset("case2").unwrap();
    // 40 steps at 0.0125 rad each exceed the 0.45 rad soft limit of joint 2.
    let g = stage_game_after(&cfg, 1, 40).unwrap();
    for right in 0..2 {
        let (stay, lift) = (&g.cells[right], &g.cells[2 + right]);
        assert_eq!(stay.returns, lift.returns, "left stay vs lift with right={right}");
    }
    // The pot starts the continuation tilted by the left arm's lift.
    assert!(g.cells[0].max_tilt_deg > 20.0, "tilt {}", g.cells[0].max_tilt_deg);
    let e = stage_game_after(&cfg, 1, 100).unwrap_err().to_string();
    assert!(e.contains("100") && e.contains("no step"), "{e}");
}

/// The "table3" preset: the reset state keeps case 2's Table II, and once the left arm has
/// lifted alone the one-step game is the paper's Table III. In that game Max picks the Nash
/// action too: its inequalities make (0, -0.1) each arm's best cell.
#[test]
fn the_table3_preset_gives_table_ii_at_reset_and_table_iii_after_the_left_arm_lifted() {
    use qvec_core::Operator;
    use qvec_scene::probe::{lead_in, step_game};
    let cfg = SceneConfig::preset("table3").unwrap();
    assert_eq!(cfg.costs, SceneConfig::preset("case2").unwrap().costs);
    assert_eq!(SceneConfig::preset("case2").unwrap().weights.angle_sq, 0.0, "the case presets are unchanged");
    let mut env = qvec_scene::PotLift::new(cfg, 0).unwrap();
    let (b0, _) = step_game(&mut env, &lead_in("b0", 2).unwrap()).unwrap();
    assert_eq!(b0.pick(Operator::Max), [true, false]);
    assert_eq!(b0.pick(Operator::Nash), [true, false]);
    assert_eq!(b0.pick(Operator::Maximin), [true, true]);
    // Below the gate height (l16-l28) the left arm's lone lift is still Table II.
    for lead in ["l16", "l28"] {
        let (g, _) = step_game(&mut env, &lead_in(lead, 2).unwrap()).unwrap();
        assert_eq!(g.pick(Operator::Nash), [true, false], "{lead}");
    }
    for lead in ["l32"] {
        let (g, _) = step_game(&mut env, &lead_in(lead, 2).unwrap()).unwrap();
        let r = |cell: usize, arm: usize| g.cells[cell].returns[arm];
        assert!(r(1, 0) > r(3, 0), "{lead}: p1 + delta > p2 fails: {} vs {}", r(1, 0), r(3, 0));
        assert!(r(2, 1) < r(3, 1), "{lead}: p1 - delta < p2 - 5 fails: {} vs {}", r(2, 1), r(3, 1));
        assert_eq!(g.pick(Operator::Nash), [false, true], "{lead}");
        assert_eq!(g.pick(Operator::Max), [false, true], "{lead}");
    }
}
