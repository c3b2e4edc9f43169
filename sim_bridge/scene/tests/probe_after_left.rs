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
