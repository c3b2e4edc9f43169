//! Decentralised equals in-process: mock_sim and two agent processes over DDS end with weights
//! bitwise identical to the in-process runner's for the same seed and config, and the sim
//! applied the same joint actions the runner took.

use qvec_core::dqn::Config;
use qvec_core::games::MatrixGame;
use qvec_core::runner::Runner;
use qvec_system_tests::{domain, Run, TEST_CONFIG};
use std::time::Duration;

const EPISODES: u64 = 30;

fn in_process(game: &str, cfg: &Config) -> (Vec<Vec<u8>>, Vec<usize>) {
    let mut runner = Runner::new(MatrixGame::preset(game).unwrap(), cfg).unwrap();
    let mut joints = Vec::new();
    for _ in 0..EPISODES {
        joints.extend(runner.train_episode().unwrap().joints);
    }
    (runner.agents.iter().map(|a| a.weights_bytes()).collect(), joints)
}

fn check(game: &str, operator: &str, dom: u16) {
    let mut cfg = Config::from_toml_str(TEST_CONFIG).unwrap();
    cfg.set("operator", operator).unwrap();
    let (weights, joints) = in_process(game, &cfg);

    let mut run = Run::new(dom, &format!("bitwise-{game}-{operator}"));
    let config = run.write_config(&cfg.to_toml_string());
    run.start_sim(game, EPISODES, 10_000, &[]);
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, &[]);
    }
    run.expect_success(Duration::from_secs(120));

    let node_joints = run.joints();
    assert_eq!(node_joints.len(), joints.len(), "number of steps");
    if let Some(k) = node_joints.iter().zip(&joints).position(|(a, b)| a != b) {
        panic!("joint actions differ first at step {k}: nodes {} vs in-process {}", node_joints[k], joints[k]);
    }
    for (i, w) in weights.iter().enumerate() {
        let got = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert_eq!(got.len(), w.len(), "agent {i} weight bytes");
        assert!(got == *w, "agent {i}'s weights differ from the in-process runner's");
    }
}

#[test]
fn decentralised_equals_in_process_table1_nash() {
    check("table1", "nash", domain(0));
}

#[test]
fn decentralised_equals_in_process_table2_maximin() {
    check("table2", "maximin", domain(1));
}
