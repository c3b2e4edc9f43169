//! How often training samples the cells the operators read.
//!
//! Max, Nash and Maximin rank a joint action a* by Q^i(s, b, a*_{-i}): agent i deviating to b
//! while the others play a*. Such a cell is learned only from steps on which exactly that
//! deviation was taken. Exploration draws are keyed by (seed, episode, step) ([`DrawKey`]), so
//! the deviations a run's exploration produced can be counted without the run: with the greedy
//! joint action held at `greedy`, [`deviation_samples`] replays [`crate::dqn::explore`] for every
//! step of the training and counts the steps whose joint action differs from it in exactly one
//! agent's component, per (agent, action) cell. Whatever the greedy joint action is, the
//! per-agent counts are the same in distribution (the random action is uniform), so one `greedy`
//! describes the run.

use crate::config::{Config, Exploration};
use crate::draw::DrawKey;
use crate::dqn::explore;
use crate::space::JointSpace;
use serde::Serialize;

/// Deviation samples of one training schedule.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviationSamples {
    pub exploration: Exploration,
    pub action_sizes: Vec<usize>,
    pub steps: u64,
    /// Steps on which any component was random.
    pub explored_steps: u64,
    /// Steps whose joint action was a unilateral deviation from the greedy one (exactly one
    /// component differs).
    pub unilateral_steps: u64,
    /// Steps whose joint action differed from the greedy one in two or more components.
    pub multilateral_steps: u64,
    /// Per agent i and action b != greedy_i: steps that took exactly that deviation.
    pub per_cell: Vec<Vec<u64>>,
}

impl DeviationSamples {
    /// The fewest and the mean samples over every deviation cell.
    pub fn cell_min_mean(&self) -> (u64, f64) {
        let all: Vec<u64> = self.per_cell.iter().flatten().copied().collect();
        (all.iter().copied().min().unwrap_or(0), all.iter().sum::<u64>() as f64 / all.len().max(1) as f64)
    }
}

/// Replays the exploration of `episodes` training episodes of `horizon` steps under `cfg`
/// (its seed, epsilon schedule and exploration) around the greedy joint action `greedy`.
pub fn deviation_samples(cfg: &Config, space: &JointSpace, episodes: u64, horizon: u64, greedy: usize) -> DeviationSamples {
    let g = space.decode(greedy);
    let mut out = DeviationSamples {
        exploration: cfg.exploration,
        action_sizes: space.sizes().to_vec(),
        steps: 0,
        explored_steps: 0,
        unilateral_steps: 0,
        multilateral_steps: 0,
        per_cell: space.sizes().iter().map(|&k| vec![0; k]).collect(),
    };
    for e in 0..episodes {
        for t in 0..horizon {
            // The agents' step counter when they decide at (e, t): every earlier step observed.
            let epsilon = cfg.epsilon(out.steps);
            let (joint, explored) = explore(cfg.exploration, space, DrawKey::acting(cfg.seed, e, t), epsilon, greedy);
            out.steps += 1;
            out.explored_steps += explored as u64;
            let a = space.decode(joint);
            let differ: Vec<usize> = (0..g.len()).filter(|&i| a[i] != g[i]).collect();
            match differ.len() {
                0 => {}
                1 => {
                    out.unilateral_steps += 1;
                    out.per_cell[differ[0]][a[differ[0]]] += 1;
                }
                _ => out.multilateral_steps += 1,
            }
        }
    }
    // The greedy action's own cell is not a deviation.
    for (i, cells) in out.per_cell.iter_mut().enumerate() {
        cells.remove(g[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_exploration_probabilities() {
        // Constant epsilon 0.2, 2x2x2 actions... here 4 actions for each of 3 agents.
        let cfg = Config { epsilon_start: 0.2, epsilon_end: 0.2, epsilon_decay_steps: 0, ..Config::default() };
        let space = JointSpace::new(&[4, 4, 4]).unwrap();
        let n = 20_000u64;
        let per = deviation_samples(&Config { exploration: Exploration::PerAgent, ..cfg.clone() }, &space, n / 100, 100, 0);
        let joint = deviation_samples(&Config { exploration: Exploration::Joint, ..cfg }, &space, n / 100, 100, 0);
        assert_eq!((per.steps, joint.steps), (n, n));
        // Per agent: one agent explores (3 eps (1-eps)^2) and draws one of its 3 other actions.
        let p_per = 0.2 * 0.8f64.powi(2) / 4.0;
        // Joint: an exploring step draws one of 64 joint actions.
        let p_joint = 0.2 / 64.0;
        for (s, p) in [(&per, p_per), (&joint, p_joint)] {
            assert_eq!(s.per_cell.iter().map(Vec::len).collect::<Vec<_>>(), vec![3, 3, 3]);
            let (_, mean) = s.cell_min_mean();
            let expect = p * n as f64;
            assert!((mean - expect).abs() < 4.0 * expect.sqrt() + 1.0, "{:?}: {mean} per cell, expected {expect}", s.exploration);
        }
        assert!(per.unilateral_steps > 5 * joint.unilateral_steps);
    }
}
