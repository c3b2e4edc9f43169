//! Decentralised equals in-process: the sim and one agent process per agent over DDS end with
//! weights bitwise identical to the in-process runner's for the same seed and config, and the
//! sim applied the same joint actions (and paid the same rewards) as the runner.
//!
//! Covered: every operator (the distribution operators included); each tie-break (`per_step`, `per_run`, `leader`) and exploration
//! mode (`joint`, `per_agent`); the shipped `nodes/config/arms.toml` on the mock; three agents
//! on a three-player game; the no-pure-Nash game (matching pennies: the fallback decides);
//! and a MuJoCo run through `sim_bridge_node` against the in-process scene. Each step order
//! (`learn_before_acting`, the default of these cases, and `learn_during_physics`, on the
//! tables, the three-player game, the shipped arms config and MuJoCo).

use qvec_core::dqn::Config;
use qvec_core::env::{EnvError, EnvSpec, Environment, StepResult};
use qvec_core::games::MatrixGame;
use qvec_core::runner::Runner;
use qvec_system_tests::{domain, root, NodeCommand, Run, SimBridgeArgs, TEST_CONFIG};
use std::time::Duration;

/// A three-player game with two pure equilibria (everyone contributes, or nobody does) and a
/// cost that makes Max and Maximin disagree with Nash: a public-goods game.
const THREE_PLAYER_GAME: &str = r#"
name = "public_goods_3"
actions = [2, 2, 2]
labels = [["keep", "give"], ["keep", "give"], ["keep", "give"]]
# reward = 4 x (contributors) / 3 - 2 if giving; row-major, agent 0 most significant
payoffs = [
  [0.0, 0.0, 0.0],
  [1.333, 1.333, -0.667],
  [1.333, -0.667, 1.333],
  [2.667, 0.667, 0.667],
  [-0.667, 1.333, 1.333],
  [0.667, 2.667, 0.667],
  [0.667, 0.667, 2.667],
  [2.0, 2.0, 2.0],
]
horizon = 10
"#;

/// What the in-process reference did: weights of every agent, joint actions, rewards per step.
struct Reference {
    weights: Vec<Vec<u8>>,
    joints: Vec<usize>,
    rewards: Vec<Vec<f32>>,
}

/// An environment that records the rewards of every step it plays.
struct Recording<E: Environment> {
    env: E,
    rewards: std::rc::Rc<std::cell::RefCell<Vec<Vec<f32>>>>,
}

impl<E: Environment> Environment for Recording<E> {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }
    fn reset(&mut self, episode: u64) -> Result<Vec<f32>, EnvError> {
        self.env.reset(episode)
    }
    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError> {
        let r = self.env.step(joint)?;
        self.rewards.borrow_mut().push(r.rewards.clone());
        Ok(r)
    }
    fn diagnostics(&self) -> Vec<f64> {
        self.env.diagnostics()
    }
}

fn in_process<E: Environment>(env: E, cfg: &Config, episodes: u64) -> Reference {
    let rewards = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let mut runner = Runner::new(Recording { env, rewards: rewards.clone() }, cfg).unwrap();
    let mut joints = Vec::new();
    for _ in 0..episodes {
        joints.extend(runner.train_episode().unwrap().record.joints);
    }
    let weights = runner.agents.iter().map(|a| a.weights_bytes()).collect();
    let rewards = rewards.borrow().clone();
    Reference { weights, joints, rewards }
}

/// The sim's joint log: joint index and the rewards of every applied step.
fn node_log(run: &Run, n: usize) -> (Vec<usize>, Vec<Vec<f32>>) {
    let text = std::fs::read_to_string(run.path("joints.csv")).unwrap();
    let mut joints = Vec::new();
    let mut rewards = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        joints.push(f[2].parse().unwrap());
        rewards.push(f[3 + n..3 + 2 * n].iter().map(|x| x.parse::<f32>().unwrap()).collect());
    }
    (joints, rewards)
}

fn compare(run: &Run, reference: &Reference, n: usize) {
    let (joints, rewards) = node_log(run, n);
    assert_eq!(joints.len(), reference.joints.len(), "number of steps");
    if let Some(k) = joints.iter().zip(&reference.joints).position(|(a, b)| a != b) {
        panic!("joint actions differ first at step {k}: nodes {} vs in-process {}", joints[k], reference.joints[k]);
    }
    if let Some(k) = rewards.iter().zip(&reference.rewards).position(|(a, b)| a.iter().zip(b).any(|(x, y)| x.to_bits() != y.to_bits())) {
        panic!("rewards differ first at step {k}: nodes {:?} vs in-process {:?}", rewards[k], reference.rewards[k]);
    }
    for (i, w) in reference.weights.iter().enumerate() {
        let got = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert_eq!(got.len(), w.len(), "agent {i} weight bytes");
        assert!(got == *w, "agent {i}'s weights differ from the in-process runner's");
    }
}

/// A mock-sim case: `game` a preset name or a game file's text; `cfg` the agents' config.
fn check_mock(tag: &str, game: &str, cfg: &Config, episodes: u64, dom: u16) {
    let mut run = Run::new(dom, &format!("bitwise-{tag}"));
    let (env, sim_game) = if game.contains("payoffs") {
        let p = run.path("game.toml");
        std::fs::write(&p, game).unwrap();
        (MatrixGame::from_toml_str(game).unwrap(), p.display().to_string())
    } else {
        (MatrixGame::preset(game).unwrap(), game.to_string())
    };
    let n = env.spec().n_agents();
    let reference = in_process(env, cfg, episodes);
    let config = run.write_config(&cfg.to_toml_string());
    run.start_sim(&sim_game, episodes, 10_000, |_| {});
    for i in 0..n {
        run.start_agent(i, &config, 10_000, |_| {});
    }
    run.expect_success(Duration::from_secs(180));
    compare(&run, &reference, n);
}

fn test_config(sets: &[(&str, &str)]) -> Config {
    let mut cfg = Config::from_toml_str(TEST_CONFIG).unwrap();
    for (k, v) in sets {
        cfg.set(k, v).unwrap();
    }
    cfg
}

#[test]
fn table1_max_nash_maximin() {
    for (k, op) in ["max", "nash", "maximin"].iter().enumerate() {
        check_mock(&format!("t1-{op}"), "table1", &test_config(&[("method", op)]), 30, domain([0, 9, 10][k]));
    }
}

#[test]
fn table1_welfare_baseline() {
    check_mock("t1-welfare", "table1", &test_config(&[("method", "welfare")]), 30, domain(47));
}

#[test]
fn table2_maximin() {
    check_mock("t2-maximin", "table2", &test_config(&[("method", "maximin")]), 30, domain(1));
}

#[test]
fn tie_breaks_and_per_agent_exploration() {
    let cases = [
        ("t1-nash-per-run", vec![("method", "nash"), ("tie_break", "per_run")]),
        ("t1-nash-leader-per-agent", vec![("method", "nash"), ("tie_break", "leader"), ("exploration", "per_agent")]),
        ("t2-maximin-per-agent", vec![("method", "maximin"), ("exploration", "per_agent")]),
    ];
    for (k, (tag, sets)) in cases.iter().enumerate() {
        let game = if tag.starts_with("t2") { "table2" } else { "table1" };
        check_mock(tag, game, &test_config(sets), 30, domain(11 + k as u16));
    }
}

#[test]
fn shipped_arms_config_on_the_mock() {
    // The configuration MuJoCo runs use (gamma 0.5, leader, per_agent, the core's networks),
    // long enough to pass its learning_starts = 500.
    let mut cfg = arms_config();
    cfg.set("seed", "3").unwrap();
    assert!(cfg.learning_starts < 70 * 10, "arms.toml's learning_starts moved past this test's 700 steps");
    check_mock("arms-table1-nash", "table1", &cfg, 70, domain(14));
}

#[test]
fn three_agents_on_a_three_player_game() {
    for (k, op) in ["nash", "maximin"].iter().enumerate() {
        check_mock(&format!("pg3-{op}"), THREE_PLAYER_GAME, &test_config(&[("method", op)]), 30, domain(15 + k as u16));
    }
}

/// The distribution operators (docs/strategies.md): each process solves the same LP (support
/// enumeration) and samples the same joint action; matching pennies has only a mixed
/// equilibrium, so every step is a sample, and the tie-break of a per-run key must not freeze
/// the sample; the three-player game takes the correlated equilibria to n = 3.
#[test]
fn distribution_operators() {
    let cases = [
        ("t1-ce-utilitarian", "table1", vec![("method", "ce_utilitarian")]),
        ("t2-ce-egalitarian", "table2", vec![("method", "ce_egalitarian"), ("exploration", "per_agent")]),
        ("pennies-nash-mixed-per-run", "pennies", vec![("method", "nash_mixed"), ("tie_break", "per_run")]),
        ("pg3-ce-utilitarian", THREE_PLAYER_GAME, vec![("method", "ce_utilitarian")]),
    ];
    for (k, (tag, game, sets)) in cases.iter().enumerate() {
        check_mock(tag, game, &test_config(sets), 30, domain(60 + k as u16));
    }
}

#[test]
fn no_pure_nash_fallback() {
    check_mock("pennies-nash", "pennies", &test_config(&[("method", "nash")]), 30, domain(17));
}

#[test]
fn learning_during_the_physics() {
    // On a one-state game the two orders mostly take the same joint actions (an update rarely
    // flips a greedy choice), and the same actions mean the same buffer, batches and weights.
    // With a large step size the orders part (measured: 2 of 300 steps), so this case tells a
    // node that ignored the order from one that kept it.
    let sets = [("method", "nash"), ("learning_rate", "0.05")];
    let mut paper = test_config(&sets);
    paper.set("step_order", "learn_before_acting").unwrap();
    let overlap = Config { step_order: qvec_core::StepOrder::LearnDuringPhysics, ..paper.clone() };
    let game = || MatrixGame::preset("table1").unwrap();
    let (p, o) = (in_process(game(), &paper, 30), in_process(game(), &overlap, 30));
    assert_ne!(p.joints, o.joints, "the step order changed no joint action");
    assert!(p.weights != o.weights, "the step order changed no weight");
    check_mock("t1-nash-overlap", "table1", &overlap, 30, domain(25));
    let sets = [("method", "maximin"), ("exploration", "per_agent"), ("step_order", "learn_during_physics")];
    check_mock("t2-maximin-overlap", "table2", &test_config(&sets), 30, domain(26));
    let sets = [("method", "nash"), ("step_order", "learn_during_physics")];
    check_mock("pg3-nash-overlap", THREE_PLAYER_GAME, &test_config(&sets), 30, domain(27));
    let mut arms = arms_config();
    arms.set("seed", "4").unwrap();
    arms.set("step_order", "learn_during_physics").unwrap();
    check_mock("arms-table1-nash-overlap", "table1", &arms, 70, domain(28));
}

#[test]
fn independent_learners_exchange_nothing() {
    // The independent-DQN baseline: each node learns over its own actions and sends no
    // Q-values; the sim takes components computed apart. In one process and as nodes, the same.
    let ind = test_config(&[("method", "independent")]);
    check_mock("t1-independent", "table1", &ind, 30, domain(45));
    let mut arms = arms_config();
    arms.set("seed", "5").unwrap();
    arms.set("method", "independent").unwrap();
    check_mock("arms-table1-independent", "table1", &arms, 70, domain(46));
}

fn arms_config() -> Config {
    let text = std::fs::read_to_string(root().join("nodes/config/arms.toml")).unwrap();
    Config::from_toml_str(&text).unwrap()
}

#[test]
fn mujoco_bridge_equals_the_in_process_scene() {
    mujoco_case("learn_before_acting", domain(18));
}

#[test]
fn mujoco_bridge_equals_the_in_process_scene_learning_during_the_physics() {
    mujoco_case("learn_during_physics", domain(19));
}

/// Max on the real scene, in the arms' configuration (learning during the physics).
#[test]
fn mujoco_bridge_equals_the_in_process_scene_with_max() {
    mujoco_method_case("max", "learn_during_physics", domain(48));
}

/// Nash with the leader tie-break (arms.toml's), where several equilibria compete state after
/// state: the leader drawn from the seed must choose alike in every process.
#[test]
fn mujoco_bridge_equals_the_in_process_scene_with_nash_and_the_leader() {
    assert_eq!(arms_config().tie_break, qvec_core::TieBreak::Leader, "arms.toml no longer breaks ties by a leader; this test needs it");
    mujoco_method_case("nash", "learn_during_physics", domain(49));
}

fn mujoco_case(order: &str, dom: u16) {
    mujoco_method_case("maximin", order, dom);
}

fn mujoco_method_case(method: &str, order: &str, dom: u16) {
    mujoco_preset_case("case2", method, order, dom);
}

/// Three arms on the three-arm scene (64 joint actions): one sim bridge and three agent nodes
/// against the in-process runner, weights, joint actions and rewards bit for bit.
#[test]
fn three_arm_mujoco_bridge_equals_the_in_process_scene() {
    mujoco_preset_case("tri_case2", "maximin", "learn_during_physics", domain(12));
}

fn mujoco_preset_case(preset: &str, method: &str, order: &str, dom: u16) {
    // Two episodes of the real scene, learning from step 100 on, as the reproduction's runs do.
    let mut cfg = arms_config();
    for (k, v) in [("seed", "1"), ("method", method), ("learning_starts", "100"), ("batch_size", "16"), ("step_order", order)] {
        cfg.set(k, v).unwrap();
    }
    let scene = qvec_scene::SceneConfig::preset(preset).unwrap();
    let n = scene.arms;
    let env = qvec_scene::PotLift::new(scene, 1).unwrap();
    let reference = in_process(env, &cfg, 2);
    let mut run = Run::new(dom, &format!("bitwise-mujoco-{preset}-{method}-{order}"));
    let config = run.write_config(&cfg.to_toml_string());
    let sim = SimBridgeArgs { preset: Some(preset.parse().unwrap()), ..SimBridgeArgs::new(None, 1, run.sim_args(2, 20_000)) };
    run.start_node("sim_bridge_node", &NodeCommand::SimBridge(sim));
    for i in 0..n {
        run.start_agent(i, &config, 20_000, |_| {});
    }
    run.expect_success(Duration::from_secs(300));
    assert_eq!(reference.weights.len(), n);
    compare(&run, &reference, n);
}

