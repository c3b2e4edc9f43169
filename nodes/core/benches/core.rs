//! Core throughput figures (`cargo bench -p qvec-core`): operator selections per second for
//! 2, 3 and 4 agents x 4 actions (the arms' joint spaces: 16, 64 and 256 joint actions) at batch
//! 1, 64 and 256, and the time of one
//! DQN update of the two-arm shape (12-D state, 16 joint actions, batch 64), with the share of
//! it spent in the operator; and the operators' time per selection for n = 2..8 agents with 2
//! actions each. All measured in this one run, single thread.

use qvec_core::draw::{DrawKey, Purpose};
use qvec_core::dqn::Transition;
use qvec_core::operators::select_batch;
use qvec_core::{Agent, Config, EnvSpec, JointSpace, Operator};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Runs `f` until at least `budget` has passed; returns seconds per call.
fn time_per_call(budget: Duration, mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    let start = Instant::now();
    let mut calls = 0u64;
    while start.elapsed() < budget {
        f();
        calls += 1;
    }
    start.elapsed().as_secs_f64() / calls as f64
}

fn random_tables(space: &JointSpace, batch: usize, seed: u64) -> Vec<Vec<f32>> {
    (0..space.n_agents())
        .map(|i| (0..batch * space.len()).map(|j| DrawKey::acting(seed, i as u64, j as u64).unit(Purpose::Init, 0) as f32).collect())
        .collect()
}

fn arms_spec() -> EnvSpec {
    EnvSpec {
        name: "bench_arms".into(),
        action_sizes: vec![4, 4],
        action_labels: vec![vec!["a".into(); 4]; 2],
        state_dim: 12,
        state_names: (0..12).map(|i| format!("q{i}")).collect(),
        horizon: 100,
        reward_terms: vec!["r".into()],
        diagnostics: vec![],
    }
}

fn main() {
    let budget = Duration::from_millis(if std::env::var_os("QVEC_BENCH_QUICK").is_some() { 50 } else { 400 });
    println!("operator throughput (selections/s; one selection = one state's joint action)");
    println!("{:<10} {:>6} {:>14} {:>14} {:>14}", "agents", "batch", "operator", "selections/s", "us per batch");
    let mut op_time_64 = std::collections::HashMap::new();
    for sizes in [vec![4usize, 4], vec![4, 4, 4], vec![4, 4, 4, 4]] {
        let space = JointSpace::new(&sizes).unwrap();
        for batch in [1usize, 64, 256] {
            let tables = random_tables(&space, batch, 7);
            let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
            // The distribution operators solve an LP (two when acting) per selection: measured to
            // three agents (64 joint actions); nash_mixed is for two.
            for op in Operator::EVERY.into_iter().filter(|op| !op.is_mixed() || sizes.len() <= op.max_agents().unwrap_or(3)) {
                let mut update = 0;
                let t = time_per_call(budget, || {
                    update += 1;
                    black_box(select_batch(op, &space, &q, batch, |b| DrawKey::training(1, update, b), 0.0, None));
                });
                if sizes.len() == 2 && batch == 64 {
                    op_time_64.insert(op, t);
                }
                println!("{:<10} {:>6} {:>14} {:>14.0} {:>14.2}", format!("{}x4", sizes.len()), batch, op.name(), batch as f64 / t, t * 1e6);
            }
        }
    }

    // Scaling in agents: 2 actions each, 2^n joint actions; one selection scans every joint
    // action for every agent (Max), every unilateral deviation (Nash), or every agent's worst
    // case over the others' actions (Maximin).
    println!("\noperator time per selection, n agents x 2 actions (joint space 2^n), batch 64");
    println!("{:<8} {:>8} {:>10} {:>10} {:>10}", "agents", "joint", "max (us)", "nash (us)", "maximin (us)");
    for n in 2..=8usize {
        let space = JointSpace::new(&vec![2; n]).unwrap();
        let tables = random_tables(&space, 64, 11);
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        let per: Vec<f64> = Operator::ALL
            .iter()
            .map(|&op| {
                let mut update = 0;
                time_per_call(budget / 2, || {
                    update += 1;
                    black_box(select_batch(op, &space, &q, 64, |b| DrawKey::training(1, update, b), 0.0, None));
                }) / 64.0
            })
            .collect();
        println!("{:<8} {:>8} {:>10.2} {:>10.2} {:>10.2}", n, space.len(), per[0] * 1e6, per[1] * 1e6, per[2] * 1e6);
    }

    println!("\none DQN update, 2 agents, 12-D state, 16 joint actions, batch 64, hidden [128, 128], dueling");
    println!("{:<14} {:>16} {:>18} {:>16}", "operator", "update (us)", "operator (us)", "operator share");
    let spec = arms_spec();
    for op in Operator::EVERY {
        let cfg = Config { method: qvec_core::Method::QVector(op), learning_starts: 0, ..Config::default() };
        let mut agents: Vec<Agent> = (0..2).map(|i| Agent::new(i, &spec, &cfg).unwrap()).collect();
        for t in 0..2_000u64 {
            let s: Vec<f32> = (0..12).map(|k| DrawKey::acting(3, t, k).unit(Purpose::Init, 0) as f32).collect();
            let s2: Vec<f32> = s.iter().map(|x| x + 0.01).collect();
            for (i, a) in agents.iter_mut().enumerate() {
                a.observe(Transition { state: s.clone(), joint: (t % 16) as usize, reward: i as f32 - (t % 3) as f32, next_state: s2.clone(), terminal: false });
            }
        }
        // One update = both agents: batch, Q_phi(s') exchange, a* and the gradient step.
        let t_update = time_per_call(budget * 2, || {
            let batches: Vec<_> = agents.iter_mut().map(|a| a.next_update().unwrap()).collect();
            let q_next: Vec<Vec<f32>> = agents.iter().zip(&batches).map(|(a, b)| a.q_next(b)).collect();
            for (a, b) in agents.iter_mut().zip(&batches) {
                black_box(a.learn(b, &q_next));
            }
        });
        // Each agent evaluates P on the batch once per update.
        let t_op = 2.0 * op_time_64[&op];
        println!("{:<14} {:>16.1} {:>18.1} {:>15.1}%", op.name(), t_update * 1e6, t_op * 1e6, 100.0 * t_op / t_update);
    }
}
