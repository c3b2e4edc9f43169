//! Snapshots of the scene and the true one-step game built on them (operator agreement).

use qvec_core::Environment;
use qvec_scene::probe::one_step_game;
use qvec_scene::{SceneConfig, PotLift, LIFT};

#[test]
fn a_restored_snapshot_steps_exactly_as_the_state_it_was_taken_at() {
    let mut env = PotLift::new(SceneConfig::preset("case1").unwrap(), 3).unwrap();
    env.reset(2).unwrap();
    for _ in 0..5 {
        env.step(&[LIFT, 1]).unwrap();
    }
    let snap = env.snapshot();
    let first: Vec<_> = (0..4).map(|_| env.step(&[LIFT, LIFT]).unwrap()).collect();
    env.step(&[3, 0]).unwrap();
    env.restore(&snap).unwrap();
    assert_eq!(env.steps_taken(), 5);
    for (k, want) in first.iter().enumerate() {
        let got = env.step(&[LIFT, LIFT]).unwrap();
        assert_eq!(got.state, want.state, "state after {} steps from the snapshot", k + 1);
        assert_eq!(got.rewards, want.rewards, "rewards after {} steps", k + 1);
        assert_eq!(got.diagnostics, want.diagnostics, "diagnostics after {} steps", k + 1);
    }
}

#[test]
fn the_one_step_game_holds_each_joint_actions_reward_and_leaves_the_state() {
    let cfg = SceneConfig::preset("case2").unwrap();
    let lead = [[LIFT, 0], [LIFT, 0], [0, 1], [LIFT, LIFT]];
    let fresh = |extra: Option<[usize; 2]>| {
        let mut env = PotLift::new(cfg.clone(), 1).unwrap();
        env.reset(0).unwrap();
        for a in lead {
            env.step(&a).unwrap();
        }
        extra.map(|a| env.step(&a).unwrap())
    };
    let mut env = PotLift::new(cfg.clone(), 1).unwrap();
    env.reset(0).unwrap();
    for a in lead {
        env.step(&a).unwrap();
    }
    let q = one_step_game(&mut env).unwrap();
    assert_eq!((q.len(), q[0].len()), (2, 16));
    for (j, a) in [(0usize, [0usize, 0]), (2 * 4, [2, 0]), (2 * 4 + 2, [LIFT, LIFT]), (15, [3, 3])] {
        let r = fresh(Some(a)).unwrap();
        assert_eq!([q[0][j], q[1][j]], [r.rewards[0], r.rewards[1]], "joint action {a:?}");
    }
    // The scene is back where it was: the next step is the fresh one.
    assert_eq!(env.step(&[1, 2]).unwrap().state, fresh(Some([1, 2])).unwrap().state);
}
