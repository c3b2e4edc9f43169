//! The per-agent step routine's checks: a sim applying another joint action than the agent
//! computed (what a peer computing a different joint action leads to), agents that drew
//! different replay batches, calls out of the step order, values of the wrong shape. Each is
//! its documented error, never a panic, and the routine is unchanged by a refused call.

use qvec_core::games::MatrixGame;
use qvec_core::step::{AgentStep, Need, Observation, StepError};
use qvec_core::{Agent, Config, Environment};

fn cfg() -> Config {
    let mut c = Config::default();
    for kv in ["hidden=[8]", "batch_size=4", "buffer_size=100", "learning_starts=2", "epsilon_start=0.0", "epsilon_end=0.0"] {
        c.set_pair(kv).unwrap();
    }
    c
}

/// Both agents of table1 as step routines, and the game's state.
fn pair(learning: bool) -> (Vec<AgentStep>, Vec<f32>) {
    let mut game = MatrixGame::preset("table1").unwrap();
    let spec = game.spec().clone();
    let s0 = game.reset(0).unwrap();
    let steps = (0..2).map(|i| AgentStep::new(Agent::new(i, &spec, &cfg()).unwrap(), learning)).collect();
    (steps, s0)
}

fn obs<'a>(step: u64, state: &'a [f32], applied: &'a [usize], rewards: &'a [f32]) -> Observation<'a> {
    Observation { episode: 0, step, state, applied, rewards, terminal: false, done: false }
}

/// Step 0 of episode 0 for both agents, and their decisions.
fn act(agents: &mut [AgentStep], state: &[f32], step: u64, applied: &[usize], rewards: &[f32]) -> Vec<Vec<usize>> {
    let needs: Vec<Need> = agents.iter_mut().map(|a| a.observe(&obs(step, state, applied, rewards)).unwrap()).collect();
    let all: Vec<Vec<f32>> = needs
        .iter()
        .map(|n| match n {
            Need::ActingQ { mine } => mine.clone(),
            other => panic!("expected acting Q-values, got {other:?}"),
        })
        .collect();
    agents.iter_mut().map(|a| a.decide(&all).unwrap().actions).collect()
}

#[test]
fn a_sim_applying_another_joint_action_is_a_disagreement() {
    let (mut agents, s) = pair(true);
    let decided = act(&mut agents, &s, 0, &[], &[]);
    let other: Vec<usize> = decided[0].iter().map(|a| 1 - a).collect();
    let e = agents[0].observe(&obs(1, &s, &other, &[1.0, 1.0])).unwrap_err();
    assert_eq!(e, StepError::Disagreement { agent: 0, episode: 0, step: 0, applied: other.clone(), computed: decided[0].clone() });
    assert!(e.to_string().contains("agents disagree: the sim applied joint action"), "{e}");
    // Refused, not consumed: the right report is still taken.
    assert!(agents[0].observe(&obs(1, &s, &decided[0], &[1.0, 1.0])).is_ok());
}

#[test]
fn agents_with_different_batches_disagree() {
    let (mut agents, s) = pair(true);
    let mut applied = act(&mut agents, &s, 0, &[], &[]).remove(0);
    // Until an update is due (learning_starts = 2, batch 4 needs 4 transitions).
    for t in 1..10 {
        let needs: Vec<Need> = agents.iter_mut().map(|a| a.observe(&obs(t, &s, &applied, &[1.0, 2.0])).unwrap()).collect();
        if let Need::TrainingQ { batch_digest, .. } = &needs[0] {
            let all: Vec<Vec<f32>> = needs.iter().map(|n| if let Need::TrainingQ { mine, .. } = n { mine.clone() } else { panic!() }).collect();
            let e = agents[0].learn(&all, Some(&[*batch_digest, batch_digest ^ 1])).unwrap_err();
            assert!(matches!(e, StepError::BatchDisagreement { agent: 0, other: 1, .. }), "{e:?}");
            assert!(e.to_string().contains("agents disagree on the replay batch"), "{e}");
            assert!(agents[0].learn(&all, Some(&[*batch_digest, *batch_digest])).is_ok());
            return;
        }
        let all: Vec<Vec<f32>> = needs.iter().map(|n| if let Need::ActingQ { mine } = n { mine.clone() } else { panic!() }).collect();
        applied = agents.iter_mut().map(|a| a.decide(&all).unwrap().actions).next().unwrap();
        agents[1].decide(&all).ok();
    }
    panic!("no update became due");
}

#[test]
fn calls_out_of_order_are_errors_that_say_what_was_expected() {
    let (mut agents, s) = pair(true);
    let a = &mut agents[0];
    // Nothing asked for yet.
    let e = a.decide(&[vec![0.0; 4], vec![0.0; 4]]).unwrap_err();
    assert!(matches!(e, StepError::OutOfOrder(_)) && e.to_string().contains("none were asked for"), "{e}");
    let e = a.learn(&[vec![0.0; 4], vec![0.0; 4]], None).unwrap_err();
    assert!(e.to_string().contains("training Q-values given but none were asked for"), "{e}");
    // A state of step 3 before step 0.
    let e = a.observe(&obs(3, &s, &[0, 0], &[0.0, 0.0])).unwrap_err();
    assert!(e.to_string().contains("expected the state of step 0"), "{e}");
    // Episode 5 while the agent is due episode 0.
    let e = a.observe(&Observation { episode: 5, ..obs(0, &s, &[], &[]) }).unwrap_err();
    assert!(e.to_string().contains("the sim started episode 5 but agent 0 expected episode 0"), "{e}");
    let decided = act(&mut agents, &s, 0, &[], &[]);
    // A skipped step, and a reset while an action waits for its result.
    let e = agents[0].observe(&obs(2, &s, &decided[0], &[0.0, 0.0])).unwrap_err();
    assert!(e.to_string().contains("the sim moved to episode 0 step 2 but agent 0's last action was for episode 0 step 0"), "{e}");
    let e = agents[0].observe(&obs(0, &s, &[], &[])).unwrap_err();
    assert!(e.to_string().contains("had no result"), "{e}");
}

#[test]
fn values_of_the_wrong_shape_are_refused() {
    let (mut agents, s) = pair(false);
    let e = agents[0].observe(&obs(0, &s[..1], &[], &[])).unwrap_err();
    assert!(matches!(e, StepError::Input(_)) && e.to_string().contains("state_dim"), "{e}");
    let Need::ActingQ { mine } = agents[0].observe(&obs(0, &s, &[], &[])).unwrap() else { panic!() };
    let e = agents[0].decide(&[mine.clone()]).unwrap_err();
    assert!(e.to_string().contains("1 agents' Q-values given; the game has 2 agents"), "{e}");
    let e = agents[0].decide(&[mine.clone(), vec![0.0; 3]]).unwrap_err();
    assert!(e.to_string().contains("agent 1's Q-values have 3 values; expected 1 x 4"), "{e}");
    let d = agents[0].decide(&[mine.clone(), mine]).unwrap();
    let e = agents[0].observe(&obs(1, &s, &d.actions, &[1.0])).unwrap_err();
    assert!(e.to_string().contains("1 rewards"), "{e}");
}

#[test]
fn greedy_evaluation_learns_nothing() {
    let (mut agents, s) = pair(false);
    let before: Vec<Vec<u8>> = agents.iter().map(|a| a.agent().weights_bytes()).collect();
    let mut applied = act(&mut agents, &s, 0, &[], &[]).remove(0);
    for t in 1..20 {
        applied = act(&mut agents, &s, t, &applied, &[1.0, 1.0]).remove(0);
    }
    for (a, w) in agents.iter().zip(before) {
        assert_eq!(a.agent().weights_bytes(), w);
        assert_eq!(a.agent().counters().env_steps, 0);
    }
}
