//! The in-process runner: every agent and the environment in one process.
//!
//! It drives one [`AgentStep`] per agent, the same routine each agent node drives over DDS, so
//! a node run equals an in-process run by construction (the bitwise tests are the proof): per
//! step, every agent observes s_t (and stores the last transition), every agent learns from all
//! agents' next-state Q-values when an update is due, every agent decides from all agents'
//! Q_phi(s_t), and the environment applies the joint action made of each agent's own component
//! (with `learn_during_physics`, the update comes after the decision: [`crate::step`]).
//! Independent learners decide and learn alone; the runner only assembles their components.

use crate::dqn::{Agent, Config, CoreError};
use crate::env::{EnvError, Environment};
use crate::step::{AgentStep, EpisodeRecord, Need, Observation, StepError};
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Core(#[from] CoreError),
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    #[error(transparent)]
    Step(#[from] StepError),
    #[error("agents need different things at episode {episode} step {step}: {what}")]
    OutOfStep { episode: u64, step: u64, what: String },
}

/// What happened in one episode: agent 0's record (every agent saw the same steps, returns and
/// joint actions) with the loss averaged over the agents, and the environment's diagnostics.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeLog {
    #[serde(flatten)]
    pub record: EpisodeRecord,
    /// Diagnostics at the end of the episode (the environment's names).
    pub final_diagnostics: Vec<f64>,
}

impl EpisodeLog {
    pub fn total_return(&self) -> f64 {
        self.record.returns.iter().sum()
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

    fn episode(&mut self, episode: u64, learn: bool) -> Result<EpisodeLog, RunError> {
        let mut steps: Vec<AgentStep> = std::mem::take(&mut self.agents).into_iter().map(|a| AgentStep::new(a, learn)).collect();
        let result = Self::play(&mut self.env, &mut steps, episode);
        self.agents = steps.into_iter().map(AgentStep::into_agent).collect();
        let (records, final_diagnostics) = result?;
        let n = records.len() as f64;
        let mean_loss = records.iter().map(|r| r.mean_loss).sum::<f64>() / n;
        let record = EpisodeRecord { mean_loss, ..records.into_iter().next().expect("at least one agent") };
        debug_assert_eq!(record.episode, episode);
        Ok(EpisodeLog { record, final_diagnostics })
    }

    /// One episode of every agent's step routine against the environment.
    fn play(env: &mut E, agents: &mut [AgentStep], episode: u64) -> Result<(Vec<EpisodeRecord>, Vec<f64>), RunError> {
        let mut state = env.reset(episode)?;
        let (mut applied, mut rewards, mut terminal, mut done) = (Vec::new(), Vec::new(), false, false);
        let mut diagnostics = Vec::new();
        for step in 0.. {
            let obs = Observation { episode, step, state: &state, applied: &applied, rewards: &rewards, terminal, done };
            let needs = agents.iter_mut().map(|a| a.observe(&obs)).collect::<Result<Vec<_>, _>>()?;
            let needs = Self::updates(agents, needs, episode, step)?;
            if matches!(needs[0], Need::EpisodeEnd(_)) {
                let mut records = Vec::new();
                for need in needs.iter() {
                    let Need::EpisodeEnd(r) = need else { return Err(out_of_step(episode, step, &needs)) };
                    records.push(r.clone());
                }
                return Ok((records, diagnostics));
            }
            let decisions = if matches!(needs[0], Need::Act(_)) {
                // Independent learners decided alone.
                let mut decisions = Vec::new();
                for need in &needs {
                    let Need::Act(d) = need else { return Err(out_of_step(episode, step, &needs)) };
                    decisions.push(d.clone());
                }
                decisions
            } else {
                let mut all = Vec::new();
                for need in &needs {
                    let Need::ActingQ { mine } = need else { return Err(out_of_step(episode, step, &needs)) };
                    all.push(mine.clone());
                }
                agents.iter_mut().map(|a| a.decide(&all)).collect::<Result<Vec<_>, _>>()?
            };
            // Each agent's own component, as the sim assembles them from the agents' messages.
            let joint: Vec<usize> = decisions.iter().map(|d| d.own).collect();
            // The updates of `learn_during_physics` (one process: before the physics, not beside
            // it; the environment does not depend on the agents, so the result is the same).
            let needs = agents.iter_mut().map(|a| a.acted()).collect::<Result<Vec<_>, _>>()?;
            let needs = Self::updates(agents, needs, episode, step)?;
            if !needs.iter().all(|n| *n == Need::NextState) {
                return Err(out_of_step(episode, step, &needs));
            }
            let result = env.step(&joint)?;
            // As the sim node does: the horizon ends an episode even if the environment forgot.
            done = result.done() || step + 1 >= env.spec().horizon;
            terminal = result.terminal;
            rewards = result.rewards;
            diagnostics = result.diagnostics;
            state = result.state;
            applied = joint;
        }
        unreachable!("the loop returns at the episode's end")
    }

    /// If the agents asked for training Q-values: hand every agent's to each, and return what
    /// they need next; else `needs` unchanged.
    fn updates(agents: &mut [AgentStep], needs: Vec<Need>, episode: u64, step: u64) -> Result<Vec<Need>, RunError> {
        if !matches!(needs[0], Need::TrainingQ { .. }) {
            return Ok(needs);
        }
        let mut all = Vec::new();
        for need in &needs {
            let Need::TrainingQ { mine, .. } = need else { return Err(out_of_step(episode, step, &needs)) };
            all.push(mine.clone());
        }
        Ok(agents.iter_mut().map(|a| a.learn(&all, None)).collect::<Result<Vec<_>, _>>()?)
    }
}

fn out_of_step(episode: u64, step: u64, needs: &[Need]) -> RunError {
    let what = needs
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let k = match n {
                Need::TrainingQ { .. } => "training Q-values",
                Need::ActingQ { .. } => "acting Q-values",
                Need::Act(_) => "to send its action",
                Need::EpisodeEnd(_) => "the episode's end",
                Need::NextState => "the next state",
            };
            format!("agent {i}: {k}")
        })
        .collect::<Vec<_>>()
        .join(", ");
    RunError::OutOfStep { episode, step, what }
}
