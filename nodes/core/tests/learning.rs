//! The in-process learner learns each operator's predicted joint action on the paper's stage
//! games, and is deterministic: same seed, same bits; save/load/continue = uninterrupted.

use qvec_core::games::{MatrixGame, StageGame};
use qvec_core::operators::{pure_equilibria, select, strategy};
use qvec_core::runner::Runner;
use qvec_core::{Agent, Config, Environment, Method, Operator, StepOrder};

/// A small, fast configuration for 2x2 repeated games (10 steps an episode).
pub fn mock_config(op: Operator, seed: u64) -> Config {
    let mut c = Config { seed, method: qvec_core::Method::QVector(op), ..Config::default() };
    for kv in [
        "gamma=0.5",
        "learning_rate=0.002",
        "hidden=[32, 32]",
        "batch_size=32",
        "buffer_size=5000",
        "learning_starts=100",
        "target_every=50",
        "epsilon_decay_steps=1500",
        "epsilon_end=0.02",
    ] {
        c.set_pair(kv).unwrap();
    }
    c
}

/// The set of joint actions the operator may pick on the stage game itself.
fn predicted(game: &StageGame, op: Operator) -> Vec<usize> {
    let q = game.tables();
    if op == Operator::Nash {
        return pure_equilibria(&game.space, &q, 0.0);
    }
    if op.is_mixed() {
        // The support of the operator's distribution, under every tie-break.
        let mut v: Vec<usize> = (0..64).flat_map(|s| strategy(op, &game.space, &q, qvec_core::draw::DrawKey::acting(s, 0, 0)).unwrap().sigma.into_iter().enumerate().filter(|(_, p)| *p > 0.0).map(|(j, _)| j).collect::<Vec<_>>()).collect();
        v.sort();
        v.dedup();
        return v;
    }
    let mut v: Vec<usize> = (0..64).map(|s| select(op, &game.space, &q, qvec_core::draw::DrawKey::acting(s, 0, 0), 0.0).joint).collect();
    v.sort();
    v.dedup();
    v
}

const EPISODES: usize = 250; // 2,500 environment steps

// One test per operator and step order, so that the harness spreads them over the cores.
macro_rules! learns {
    ($($name:ident: $order:ident $op:ident;)*) => {
        $(#[test]
        fn $name() {
            learns_each_operators_joint_action(StepOrder::$order, &[Operator::$op], 0..3);
        })*
        /// The operators each step order's tests cover.
        fn tested(order: StepOrder) -> Vec<Operator> {
            [$((StepOrder::$order, Operator::$op)),*].into_iter().filter(|(o, _)| *o == order).map(|(_, op)| op).collect()
        }
    };
}

learns! {
    learns_max: LearnBeforeActing Max;
    learns_nash: LearnBeforeActing Nash;
    learns_maximin: LearnBeforeActing Maximin;
    learns_welfare: LearnBeforeActing Welfare;
    learns_ce_utilitarian: LearnBeforeActing CeUtilitarian;
    learns_ce_egalitarian: LearnBeforeActing CeEgalitarian;
    learns_nash_mixed: LearnBeforeActing NashMixed;
    // The step order changes when an update happens, not what an operator computes: the
    // one-joint-action operators suffice here (the distribution operators' LPs are the cost).
    learns_max_learning_during_the_physics: LearnDuringPhysics Max;
    learns_nash_learning_during_the_physics: LearnDuringPhysics Nash;
    learns_maximin_learning_during_the_physics: LearnDuringPhysics Maximin;
    learns_welfare_learning_during_the_physics: LearnDuringPhysics Welfare;
}

/// A new operator fails here until it has its learning tests above.
#[test]
fn every_operator_is_learnt_in_both_step_orders() {
    assert_eq!(tested(StepOrder::LearnBeforeActing), Operator::EVERY.to_vec(), "add the missing operators to learns! {{...}}");
    assert_eq!(tested(StepOrder::LearnDuringPhysics), Operator::ALL.to_vec(), "add the missing operators to learns! {{...}}");
}

/// More seeds of both orders (`cargo test --release -p qvec-core --test learning -- --ignored`).
#[test]
#[ignore]
fn both_step_orders_on_six_seeds() {
    for order in [StepOrder::LearnBeforeActing, StepOrder::LearnDuringPhysics] {
        learns_each_operators_joint_action(order, &Operator::EVERY, 0..6);
    }
}

fn learns_each_operators_joint_action(order: StepOrder, operators: &[Operator], seeds: std::ops::Range<u64>) {
    let mut failures = Vec::new();
    for preset in ["table1", "table2"] {
        for &op in operators {
            let expected = predicted(&StageGame::preset(preset).unwrap(), op);
            for seed in seeds.clone() {
                let cfg = Config { step_order: order, ..mock_config(op, seed) };
                let mut runner = Runner::new(MatrixGame::preset(preset).unwrap(), &cfg).unwrap();
                for _ in 0..EPISODES {
                    runner.train_episode().unwrap();
                }
                let log = runner.greedy_episode(10_000).unwrap();
                // Greedy joint action at every step of the episode, not just the first.
                if !log.record.joints.iter().all(|j| expected.contains(j)) {
                    failures.push(format!("{order}: {preset} {op} seed {seed}: greedy {:?}, expected one of {expected:?}", log.record.joints));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn train(cfg: &Config, episodes: usize) -> Runner<MatrixGame> {
    let mut r = Runner::new(MatrixGame::preset("table1").unwrap(), cfg).unwrap();
    for _ in 0..episodes {
        r.train_episode().unwrap();
    }
    r
}

#[test]
fn same_seed_gives_bitwise_identical_weights() {
    let cfg = mock_config(Operator::Nash, 11);
    let (a, b) = (train(&cfg, 30), train(&cfg, 30));
    for i in 0..2 {
        assert_eq!(a.agents[i].weights_bytes(), b.agents[i].weights_bytes(), "agent {i}");
    }
    let c = train(&mock_config(Operator::Nash, 12), 30);
    assert_ne!(a.agents[0].weights_bytes(), c.agents[0].weights_bytes());
}

#[test]
fn save_load_continue_equals_uninterrupted() {
    let cfg = mock_config(Operator::Maximin, 5);
    let straight = train(&cfg, 40);

    let dir = tempfile::tempdir().unwrap();
    let half = train(&cfg, 20);
    let spec = half.env.spec().clone();
    for (i, a) in half.agents.iter().enumerate() {
        a.save_checkpoint(&dir.path().join(format!("agent{i}.safetensors"))).unwrap();
    }
    drop(half);
    let agents: Vec<Agent> = (0..2)
        .map(|i| Agent::load_checkpoint(&dir.path().join(format!("agent{i}.safetensors")), i, &spec, &cfg).unwrap())
        .collect();
    let mut resumed = Runner::from_agents(MatrixGame::preset("table1").unwrap(), agents);
    assert_eq!(resumed.next_episode(), 20);
    for _ in 20..40 {
        resumed.train_episode().unwrap();
    }
    for i in 0..2 {
        assert_eq!(straight.agents[i].counters(), resumed.agents[i].counters());
        assert_eq!(straight.agents[i].weights_bytes(), resumed.agents[i].weights_bytes(), "agent {i}");
    }
}

#[test]
fn checkpoint_with_other_config_or_agent_is_refused() {
    let cfg = mock_config(Operator::Nash, 1);
    let r = train(&cfg, 12);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a0.safetensors");
    r.agents[0].save_checkpoint(&path).unwrap();
    let spec = r.env.spec().clone();
    let other = mock_config(Operator::Max, 1);
    let e = Agent::load_checkpoint(&path, 0, &spec, &other).unwrap_err().to_string();
    assert!(e.contains("different configuration") && e.contains("method"), "{e}");
    let e = Agent::load_checkpoint(&path, 1, &spec, &cfg).unwrap_err().to_string();
    assert!(e.contains("expected agent 1"), "{e}");
    let e = Agent::load_checkpoint(&dir.path().join("missing"), 0, &spec, &cfg).unwrap_err().to_string();
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn config_overrides_name_the_bad_value() {
    let mut c = Config::default();
    c.set("method", "maximin").unwrap();
    assert_eq!(c.method, Method::QVector(Operator::Maximin));
    // The keys of the form before `method` still name it.
    c.set("operator", "max").unwrap();
    assert_eq!(c.method, Method::QVector(Operator::Max));
    c.set("learner", "independent").unwrap();
    assert_eq!(c.method, Method::Independent);
    c.set("operator", "maximin").unwrap();
    c.set("hidden", "[16, 8]").unwrap();
    assert_eq!(c.hidden, vec![16, 8]);
    let e = c.set("gama", "0.9").unwrap_err().to_string();
    assert!(e.contains("\"gama\"") && e.contains("gamma"), "{e}");
    let e = c.set("gamma", "1.5").unwrap_err().to_string();
    assert!(e.contains("gamma = 1.5") && e.contains("[0, 1]"), "{e}");
    let e = c.set("method", "minimax").unwrap_err().to_string();
    assert!(e.contains("minimax"), "{e}");
    let e = c.set_pair("batch_size").unwrap_err().to_string();
    assert!(e.contains("key=value"), "{e}");
    let round = Config::from_toml_str(&c.to_toml_string()).unwrap();
    assert_eq!(round, c);
}

#[test]
fn per_agent_exploration_deviates_each_component_on_its_own() {
    use qvec_core::Exploration;
    let game = MatrixGame::preset("table1").unwrap();
    let stage = StageGame::preset("table1").unwrap();
    let q: Vec<Vec<f32>> = stage.tables().iter().map(|t| t.to_vec()).collect();
    let steps = 20_000u64;
    // Share of steps where (only agent 0, only agent 1, both) differ from a* = P{q}.
    let shares = |exploration: Exploration| {
        let mut cfg = mock_config(Operator::Maximin, 7);
        cfg.set_pair("epsilon_end=0.3").unwrap();
        cfg.set_pair("epsilon_decay_steps=0").unwrap();
        cfg.exploration = exploration;
        let agents: Vec<Agent> = (0..2).map(|i| Agent::new(i, game.spec(), &cfg).unwrap()).collect();
        let mut counts = [0u64; 3];
        for step in 0..steps {
            let d: Vec<_> = agents.iter().map(|a| a.decide(&q, 0, step)).collect();
            assert_eq!(d[0].joint, d[1].joint, "agents disagree at step {step}");
            let greedy = agents[0].space().decode(d[0].outcome.joint);
            let off: Vec<bool> = d[0].actions.iter().zip(&greedy).map(|(a, g)| a != g).collect();
            assert!(d[0].explored || !off.contains(&true), "a deviation without exploring at step {step}");
            match (off[0], off[1]) {
                (true, false) => counts[0] += 1,
                (false, true) => counts[1] += 1,
                (true, true) => counts[2] += 1,
                _ => {}
            }
        }
        counts.map(|c| c as f64 / steps as f64)
    };
    // Per agent: each component is random (half the time another action) with p = 0.3, so one
    // agent alone deviates in 0.15 x 0.85 of the steps and both in 0.15^2.
    let per_agent = shares(Exploration::PerAgent);
    for (i, want) in [(0, 0.1275), (1, 0.1275), (2, 0.0225)] {
        assert!((per_agent[i] - want).abs() < 0.012, "per_agent shares {per_agent:?}, expected ~{want} at {i}");
    }
    // Joint: one random joint action of 4 in 0.3 of the steps: 0.075 each.
    let joint = shares(Exploration::Joint);
    for (i, want) in [(0, 0.075), (1, 0.075), (2, 0.075)] {
        assert!((joint[i] - want).abs() < 0.012, "joint shares {joint:?}, expected ~{want} at {i}");
    }
}
