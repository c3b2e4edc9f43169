//! The in-process runner: every agent and the environment in one process.
//!
//! It calls the agents in exactly the order the distributed nodes do (see [`crate::dqn`]), and
//! it is the reference they must match bit for bit: per step, every agent computes its
//! Q-values, every agent decides from all of them, the environment steps on the (common) joint
//! action, every agent stores the transition with its own reward, and when an update is due
//! every agent sends Q_phi on the batch's next states and learns from all of them.

use crate::dqn::{Agent, Config, CoreError, Transition};
use crate::env::{EnvError, Environment};
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Core(#[from] CoreError),
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    #[error("agents disagree at episode {episode} step {step}: joint actions {joints:?}")]
    Disagreement { episode: u64, step: u64, joints: Vec<usize> },
}

/// What happened in one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeLog {
    pub episode: u64,
    pub steps: u64,
    /// Undiscounted return per agent.
    pub returns: Vec<f64>,
    /// The joint action taken at each step.
    pub joints: Vec<usize>,
    pub explored: u64,
    /// Steps whose greedy joint action came from the no-pure-Nash fallback (acting).
    pub no_pure_nash: u64,
    pub epsilon: f64,
    pub updates: u64,
    pub mean_loss: f64,
    /// Diagnostics at the end of the episode (the environment's names).
    pub final_diagnostics: Vec<f64>,
}

impl EpisodeLog {
    pub fn total_return(&self) -> f64 {
        self.returns.iter().sum()
    }
}

pub struct Runner<E: Environment> {
    pub env: E,
    pub agents: Vec<Agent>,
}

impl<E: Environment> Runner<E> {
    pub fn new(env: E, cfg: &Config) -> Result<Self, RunError> {
        let spec = env.spec().clone();
        let agents = (0..spec.n_agents()).map(|i| Agent::new(i, &spec, cfg)).collect::<Result<_, _>>()?;
        Ok(Self { env, agents })
    }

    pub fn from_agents(env: E, agents: Vec<Agent>) -> Self {
        Self { env, agents }
    }

    /// The number of the next episode (0-based, as every node counts).
    pub fn next_episode(&self) -> u64 {
        self.agents[0].counters().episodes
    }

    /// One training episode.
    pub fn train_episode(&mut self) -> Result<EpisodeLog, RunError> {
        let episode = self.next_episode();
        self.episode(episode, true)
    }

    /// One greedy episode (epsilon = 0, nothing stored, no learning, counters untouched).
    pub fn greedy_episode(&mut self, episode: u64) -> Result<EpisodeLog, RunError> {
        self.episode(episode, false)
    }

    fn empty_log(&self, episode: u64) -> EpisodeLog {
        EpisodeLog {
            episode,
            steps: 0,
            returns: vec![0.0; self.agents.len()],
            joints: Vec::new(),
            explored: 0,
            no_pure_nash: 0,
            epsilon: 0.0,
            updates: 0,
            mean_loss: 0.0,
            final_diagnostics: Vec::new(),
        }
    }

    fn episode(&mut self, episode: u64, learn: bool) -> Result<EpisodeLog, RunError> {
        let n = self.agents.len();
        let mut state = self.env.reset(episode)?;
        let mut log = self.empty_log(episode);
        let mut loss_sum = 0.0;
        for step in 0..self.env.spec().horizon {
            // Steps 1-2: every agent's Q-values, then every agent's own decision.
            let all_q: Vec<Vec<f32>> = self.agents.iter().map(|a| a.q_values(&state)).collect();
            let decisions: Vec<_> = self
                .agents
                .iter()
                .map(|a| if learn { a.decide(&all_q, episode, step) } else { a.decide_greedy(&all_q, episode, step) })
                .collect();
            let joint = decisions[0].joint;
            if decisions.iter().any(|d| d.joint != joint) {
                return Err(RunError::Disagreement { episode, step, joints: decisions.iter().map(|d| d.joint).collect() });
            }
            log.explored += decisions[0].explored as u64;
            log.no_pure_nash += (decisions[0].outcome.kind == crate::OutcomeKind::NoPureNash) as u64;
            log.epsilon = decisions[0].epsilon;

            // Step 3.
            let result = self.env.step(&decisions[0].actions)?;

            // Steps 4-7.
            for (i, agent) in self.agents.iter_mut().enumerate() {
                log.returns[i] += result.rewards[i] as f64;
                if learn {
                    agent.observe(Transition {
                        state: state.clone(),
                        joint,
                        reward: result.rewards[i],
                        next_state: result.state.clone(),
                        terminal: result.terminal,
                    });
                }
            }
            if learn {
                let batches: Vec<_> = self.agents.iter_mut().map(|a| a.next_update()).collect();
                if let Some(batch) = &batches[0] {
                    let all_q_next: Vec<Vec<f32>> = self.agents.iter().map(|a| a.q_next(batch)).collect();
                    for (agent, own) in self.agents.iter_mut().zip(&batches) {
                        let own = own.as_ref().expect("every agent is due the same update");
                        loss_sum += agent.learn(own, &all_q_next).loss / n as f64;
                    }
                    log.updates += 1;
                }
            }
            log.joints.push(joint);
            log.steps += 1;
            let done = result.done();
            state = result.state;
            log.final_diagnostics = result.diagnostics;
            if done {
                break;
            }
        }
        if learn {
            for agent in &mut self.agents {
                agent.end_episode();
            }
        }
        log.mean_loss = if log.updates > 0 { loss_sum / log.updates as f64 } else { 0.0 };
        Ok(log)
    }
}
