//! The per-agent step routine's checks: a sim applying another joint action than the agent
//! computed (what a peer computing a different joint action leads to), agents that drew
//! different replay batches, calls out of the step order, values of the wrong shape. Each is
//! its documented error, never a panic, and the routine is unchanged by a refused call.

use qvec_core::games::MatrixGame;
use qvec_core::step::{AgentStep, Need, Observation, StepError};
use qvec_core::{Agent, Config, Environment, StepOrder};

fn cfg_in(order: StepOrder) -> Config {
    let mut c = Config { step_order: order, ..Config::default() };
    for kv in ["hidden=[8]", "batch_size=4", "buffer_size=100", "learning_starts=2", "epsilon_start=0.0", "epsilon_end=0.0"] {
        c.set_pair(kv).unwrap();
    }
    c
}

/// Both agents of table1 as step routines, and the game's state.
fn pair(learning: bool) -> (Vec<AgentStep>, Vec<f32>) {
    pair_in(learning, StepOrder::LearnBeforeActing)
}

fn pair_in(learning: bool, order: StepOrder) -> (Vec<AgentStep>, Vec<f32>) {
    let mut game = MatrixGame::preset("table1").unwrap();
    let spec = game.spec().clone();
    let s0 = game.reset(0).unwrap();
    let steps = (0..2).map(|i| AgentStep::new(Agent::new(i, &spec, &cfg_in(order)).unwrap(), learning)).collect();
    (steps, s0)
}

fn acting(needs: &[Need]) -> Vec<Vec<f32>> {
    needs
        .iter()
        .map(|n| match n {
            Need::ActingQ { mine } => mine.clone(),
            other => panic!("expected acting Q-values, got {other:?}"),
        })
        .collect()
}

fn training(needs: &[Need]) -> (Vec<Vec<f32>>, u64) {
    let mut digest = None;
    let all = needs
        .iter()
        .map(|n| match n {
            Need::TrainingQ { mine, batch_digest, .. } => {
                assert_eq!(*digest.get_or_insert(*batch_digest), *batch_digest, "both agents draw the same batch");
                mine.clone()
            }
            other => panic!("expected training Q-values, got {other:?}"),
        })
        .collect();
    (all, digest.unwrap())
}

fn obs<'a>(step: u64, state: &'a [f32], applied: &'a [usize], rewards: &'a [f32]) -> Observation<'a> {
    Observation { episode: 0, step, state, applied, rewards, terminal: false, done: false }
}

/// Step 0 of episode 0 for both agents, and their decisions.
fn act(agents: &mut [AgentStep], state: &[f32], step: u64, applied: &[usize], rewards: &[f32]) -> Vec<Vec<usize>> {
    let needs: Vec<Need> = agents.iter_mut().map(|a| a.observe(&obs(step, state, applied, rewards)).unwrap()).collect();
    let all = acting(&needs);
    let decided = agents.iter_mut().map(|a| a.decide(&all).unwrap().actions).collect();
    for a in agents.iter_mut() {
        assert_eq!(a.acted().unwrap(), Need::NextState);
    }
    decided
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
        applied = agents[0].decide(&all).unwrap().actions;
        agents[1].decide(&all).unwrap();
        agents.iter_mut().for_each(|a| assert_eq!(a.acted().unwrap(), Need::NextState));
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
    let e = agents[0].acted().unwrap_err();
    assert!(e.to_string().contains("acted, but it has not decided"), "{e}");
    // A state while the decision is not yet sent.
    let all = acting(&agents.iter_mut().map(|a| a.observe(&obs(0, &s, &[], &[])).unwrap()).collect::<Vec<_>>());
    let d = agents[0].decide(&all).unwrap();
    let e = agents[0].observe(&obs(1, &s, &d.actions, &[0.0, 0.0])).unwrap_err();
    assert!(e.to_string().contains("expected its action at episode 0 step 0 to be sent"), "{e}");
    assert_eq!(agents[0].acted().unwrap(), Need::NextState);
    agents[1].decide(&all).unwrap();
    agents[1].acted().unwrap();
    let decided = vec![d.actions.clone(), d.actions];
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
    agents[0].acted().unwrap();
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

/// Learning during the physics: the decision at the step an update is drawn uses the networks
/// before it, the update comes after the decision with the same batch as in the paper's order
/// (so both orders hold the same networks after it, bit for bit), and at an episode's last state
/// the update comes before the episode's end.
#[test]
fn learning_during_the_physics_moves_the_update_after_the_decision_only() {
    both_orders_learn_the_same();
}

/// The four agents of [`both_orders_learn_the_same`] again and again, in threads beside each
/// other and beside larger tensor work (what other tests do in the same process): every time
/// the same bits.
#[test]
fn four_agents_in_one_process_are_bitwise_equal_under_load() {
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        // Unrelated torch work of other shapes and sizes in the same process.
        s.spawn(|| {
            let x = tch::Tensor::randn([256, 256], (tch::Kind::Float, tch::Device::Cpu));
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let _ = x.matmul(&x).sum(tch::Kind::Float);
            }
        });
        let workers: Vec<_> = (0..3).map(|_| s.spawn(|| (0..40).for_each(|_| both_orders_learn_the_same()))).collect();
        let results: Vec<_> = workers.into_iter().map(|w| w.join()).collect();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for r in results {
            if let Err(e) = r {
                std::panic::resume_unwind(e);
            }
        }
    });
}

fn both_orders_learn_the_same() {
    let (mut paper, s) = pair_in(true, StepOrder::LearnBeforeActing);
    let (mut overlap, _) = pair_in(true, StepOrder::LearnDuringPhysics);
    let mut applied = act(&mut paper, &s, 0, &[], &[]).remove(0);
    assert_eq!(act(&mut overlap, &s, 0, &[], &[]).remove(0), applied);
    for t in 1..10 {
        let o = obs(t, &s, &applied, &[1.0, 2.0]);
        let p_needs: Vec<Need> = paper.iter_mut().map(|a| a.observe(&o).unwrap()).collect();
        let o_needs: Vec<Need> = overlap.iter_mut().map(|a| a.observe(&o).unwrap()).collect();
        if !matches!(p_needs[0], Need::TrainingQ { .. }) {
            assert_eq!(acting(&p_needs), acting(&o_needs));
            let all = acting(&p_needs);
            applied = paper[0].decide(&all).unwrap().actions;
            paper[1].decide(&all).unwrap();
            for a in overlap.iter_mut() {
                assert_eq!(a.decide(&all).unwrap().actions, applied);
            }
            paper.iter_mut().chain(overlap.iter_mut()).for_each(|a| assert_eq!(a.acted().unwrap(), Need::NextState));
            continue;
        }
        // The first update: the paper's order learns now; the overlapped one acts first, with the
        // networks before the update.
        let before = paper[0].agent().q_values(&s);
        let o_acting = acting(&o_needs);
        assert_eq!(o_acting[0], before);
        let (p_all, p_digest) = training(&p_needs);
        let p_after: Vec<Need> = paper.iter_mut().map(|a| a.learn(&p_all, None).unwrap()).collect();
        assert_ne!(acting(&p_after)[0], before, "the update changed Q_phi(s_t)");
        let mut decided = Vec::new();
        for a in overlap.iter_mut() {
            decided = a.decide(&o_acting).unwrap().actions;
        }
        let o_train: Vec<Need> = overlap.iter_mut().map(|a| a.acted().unwrap()).collect();
        let (o_all, o_digest) = training(&o_train);
        assert_eq!((o_digest, &o_all), (p_digest, &p_all), "the same batch and values in both orders");
        for (o, p) in overlap.iter_mut().zip(&paper) {
            assert_eq!(o.learn(&o_all, None).unwrap(), Need::NextState);
            assert_eq!(o.agent().counters(), p.agent().counters());
            // The same update of the same networks: the same bits.
            assert!(o.agent().weights_bytes() == p.agent().weights_bytes(), "agent {}: the two orders' networks differ after the same update", o.agent().id());
        }
        // The next state ends the episode: the overlapped order learns before the end too.
        let last = Observation { done: true, ..obs(t + 1, &s, &decided, &[0.0, 0.0]) };
        let needs: Vec<Need> = overlap.iter_mut().map(|a| a.observe(&last).unwrap()).collect();
        let (all, _) = training(&needs);
        for a in overlap.iter_mut() {
            assert!(matches!(a.learn(&all, None).unwrap(), Need::EpisodeEnd(r) if r.updates == 2 && r.steps == t + 1));
        }
        return;
    }
    panic!("no update became due");
}

/// The independent learner asks the others for nothing: a whole training run of table1 (with
/// updates in both step orders) shows only [`Need::Act`], [`Need::NextState`] and the episodes'
/// ends; its networks are over its own actions, and it checks only its own component.
#[test]
fn independent_learners_need_nothing_from_the_others() {
    for order in [StepOrder::LearnBeforeActing, StepOrder::LearnDuringPhysics] {
        let mut game = MatrixGame::preset("table1").unwrap();
        let spec = game.spec().clone();
        let mut c = cfg_in(order);
        c.set("method", "independent").unwrap();
        c.set("epsilon_start", "0.5").unwrap();
        let mut agents: Vec<AgentStep> = (0..2).map(|i| AgentStep::new(Agent::new(i, &spec, &c).unwrap(), true)).collect();
        assert_eq!(agents[0].agent().q_space().len(), spec.action_sizes[0]);
        for episode in 0..3u64 {
            let mut state = game.reset(episode).unwrap();
            let (mut applied, mut rewards, mut done) = (Vec::new(), Vec::new(), false);
            for step in 0.. {
                let o = Observation { episode, step, state: &state, applied: &applied, rewards: &rewards, terminal: false, done };
                let needs: Vec<Need> = agents.iter_mut().map(|a| a.observe(&o).unwrap()).collect();
                if needs.iter().all(|n| matches!(n, Need::EpisodeEnd(_))) {
                    break;
                }
                let joint: Vec<usize> = needs
                    .iter()
                    .map(|n| match n {
                        Need::Act(d) => d.own,
                        other => panic!("an independent learner asked for {other:?}"),
                    })
                    .collect();
                for a in agents.iter_mut() {
                    assert_eq!(a.acted().unwrap(), Need::NextState);
                }
                let r = game.step(&joint).unwrap();
                done = r.done() || step + 1 >= spec.horizon;
                (state, applied, rewards) = (r.state, joint, r.rewards);
            }
        }
        assert!(agents[0].agent().counters().updates > 0, "no update ran ({order})");
        // The other's component is not checked: only a wrong own component is a disagreement.
        let mut state = game.reset(3).unwrap();
        let needs: Vec<Need> = agents.iter_mut().map(|a| a.observe(&obs3(0, &state, &[], &[])).unwrap()).collect();
        let own: Vec<usize> = needs.iter().map(|n| if let Need::Act(d) = n { d.own } else { panic!() }).collect();
        agents.iter_mut().for_each(|a| assert_eq!(a.acted().unwrap(), Need::NextState));
        let r = game.step(&own).unwrap();
        state = r.state;
        let mut other = own.clone();
        other[1] = (own[1] + 1) % spec.action_sizes[1];
        assert!(agents[0].observe(&obs3(1, &state, &other, &r.rewards)).is_ok(), "agent 0 checked agent 1's component");
        let e = agents[1].observe(&obs3(1, &state, &other, &r.rewards)).unwrap_err();
        assert!(matches!(e, StepError::Disagreement { agent: 1, .. }), "{e}");
    }
}

fn obs3<'a>(step: u64, state: &'a [f32], applied: &'a [usize], rewards: &'a [f32]) -> Observation<'a> {
    Observation { episode: 3, step, state, applied, rewards, terminal: false, done: false }
}

/// A thread whose first torch work came before any agent existed runs libtorch's intra-op
/// pool at the machine's core count (libtorch keeps it per thread); an agent moved into it must
/// still compute the bits it computes anywhere else: the same updates, the same networks.
#[test]
fn an_agent_computes_the_same_bits_in_a_thread_that_used_torch_before() {
    let train = |steps: &mut Vec<AgentStep>, s: &[f32]| {
        let mut applied = act(steps, s, 0, &[], &[]).remove(0);
        for t in 1..30 {
            let needs: Vec<Need> = steps.iter_mut().map(|a| a.observe(&obs(t, s, &applied, &[1.0, 2.0])).unwrap()).collect();
            let needs = match &needs[0] {
                Need::TrainingQ { .. } => {
                    let (all, _) = training(&needs);
                    steps.iter_mut().map(|a| a.learn(&all, None).unwrap()).collect()
                }
                _ => needs,
            };
            let all = acting(&needs);
            applied = steps[0].decide(&all).unwrap().actions;
            steps[1].decide(&all).unwrap();
            steps.iter_mut().for_each(|a| assert_eq!(a.acted().unwrap(), Need::NextState));
        }
        steps.iter().map(|a| a.agent().weights_bytes()).collect::<Vec<_>>()
    };
    let here = {
        let (mut steps, s) = pair(true);
        train(&mut steps, &s)
    };
    let (steps, s) = pair(true);
    let there = std::thread::spawn(move || {
        // Torch work in this thread first, at libtorch's default thread count.
        let x = tch::Tensor::ones([1000, 1000], (tch::Kind::Float, tch::Device::Cpu));
        let _ = x.sum(tch::Kind::Float).double_value(&[]);
        let mut steps = steps;
        let bytes = train(&mut steps, &s);
        (bytes, tch::get_num_threads())
    })
    .join()
    .unwrap();
    assert_eq!(there.1, 1, "an agent computed in a thread at {} intra-op threads", there.1);
    assert!(there.0 == here, "the same agents trained in another thread hold other weights");
}
