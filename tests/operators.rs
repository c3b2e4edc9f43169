//! For each operator, on the paper's Table I and II games: mock_sim and two agent processes
//! learn, then a greedy evaluation run (agents resumed from their exit checkpoints) plays the
//! joint action the operator picks on the true stage game.

use qvec_core::draw::DrawKey;
use qvec_core::games::StageGame;
use qvec_core::operators::{pure_equilibria, select, Operator};
use qvec_system_tests::{domain, Run, TEST_CONFIG};
use std::collections::BTreeSet;
use std::time::Duration;

const EPISODES: u64 = 150;

/// The joint actions the operator picks on the stage game itself (every pure equilibrium for
/// Nash, which may have several).
fn predicted(game: &str, op: Operator) -> BTreeSet<usize> {
    let g = StageGame::preset(game).unwrap();
    let tables = g.tables();
    match op {
        Operator::Nash => pure_equilibria(&g.space, &tables, 0.0).into_iter().collect(),
        _ => [select(op, &g.space, &tables, DrawKey::acting(0, 0, 0), 0.0).joint].into(),
    }
}

fn learn_and_eval(game: &str, op: Operator, dom: u16) {
    let want = predicted(game, op);
    let mut run = Run::new(dom, &format!("ops-{game}-{op}"));
    let config = run.write_config(&format!("{TEST_CONFIG}\n").replace("method = \"nash\"", &format!("method = \"{op}\"")));
    run.start_sim(game, EPISODES, 10_000, |_| {});
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, |a| a.checkpoint_every = 0);
    }
    run.expect_success(Duration::from_secs(180));

    // Greedy evaluation from the exit checkpoints, in a fresh run.
    let mut eval = Run::new(dom, &format!("eval-{game}-{op}"));
    eval.start_sim(game, 1, 10_000, |_| {});
    for i in 0..2 {
        let ckpt = run.path(&format!("ckpt/agent{i}-last.ckpt"));
        eval.start_agent(i, &config, 10_000, |a| {
            a.eval = true;
            a.resume = Some(ckpt);
        });
    }
    eval.expect_success(Duration::from_secs(60));
    let joints = eval.joints();
    assert_eq!(joints.len(), 10);
    let got: BTreeSet<usize> = joints.iter().copied().collect();
    assert!(
        got.is_subset(&want),
        "{game} / {op}: greedy joint actions {got:?} (sequence {joints:?}) but the operator on the stage game picks {want:?}"
    );
}

#[test]
fn table1_each_operator_learns_its_joint_action() {
    for op in Operator::ALL {
        learn_and_eval("table1", op, domain(2));
    }
}

#[test]
fn table2_each_operator_learns_its_joint_action() {
    for op in Operator::ALL {
        learn_and_eval("table2", op, domain(3));
    }
}
