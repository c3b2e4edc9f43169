//! One agent's side of the control steps of an episode, in the configured step order, with no
//! I/O.
//!
//! The in-process [`crate::runner`] drives one [`AgentStep`] per agent against an environment;
//! the agent node drives one and only moves messages. Both therefore run the same code in the
//! same order, which is what makes a node run bitwise equal to an in-process run.
//!
//! Per control step, given the sim's report of s_t ([`Observation`]):
//!
//! 1. ([`AgentStep::observe`]) if t > 0: check that the joint action the sim applied at t-1 is
//!    the one this agent computed, count the rewards, store (s_{t-1}, a_{t-1}, r^i_t, s_t)
//!    (training only, paper step 4) and draw the batch if an update is due (step 5);
//! 2. the update (`learn_before_acting`, the paper's order, and at an episode's last state in
//!    both orders): ask for every agent's Q_phi(batch next states) ([`Need::TrainingQ`]);
//!    ([`AgentStep::learn`]) with every agent's values: steps 5-7 on this agent's networks;
//! 3. if s_t ends the episode: [`Need::EpisodeEnd`] with the episode's record; else ask for every
//!    agent's Q_phi(s_t) ([`Need::ActingQ`], step 1);
//! 4. ([`AgentStep::decide`]) with every agent's values: a_t = P{Q} with the shared draws,
//!    epsilon-greedy when training (step 2); the caller sends this agent's component and then
//!    calls [`AgentStep::acted`];
//! 5. (`learn_during_physics`) the update drawn in 1 now: [`Need::TrainingQ`] and
//!    [`AgentStep::learn`] while the sim computes s_{t+1}; then (both orders)
//!    [`Need::NextState`].
//!
//! The two orders draw the same batches from the same buffer; they differ only in whether the
//! decision at s_t sees the update drawn at s_t ([`StepOrder`]).
//!
//! The independent learner ([`crate::config::Method::Independent`]) needs nothing from the others:
//! it runs its updates where the steps above exchange training Q-values, and instead of
//! [`Need::ActingQ`] and [`AgentStep::decide`] it decides on its own values and returns
//! [`Need::Act`]. It checks only its own component of the joint action the sim applied.
//!
//! Every call checks it comes in this order for the right (episode, step), so a peer or sim
//! out of step is an error naming what was expected, never a silent divergence.

use crate::dqn::{Agent, Batch, Decision, StepOrder, Transition};
use crate::OutcomeKind;
use serde::Serialize;

/// The sim's report of s_t of (`episode`, `step`) and the result of the joint action applied at
/// `step - 1` (nothing at step 0).
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    pub episode: u64,
    pub step: u64,
    /// s_t, as the networks take it.
    pub state: &'a [f32],
    /// The joint action the sim applied at `step - 1`, one component per agent (empty at 0).
    pub applied: &'a [usize],
    /// r^i of that step for every agent (empty at 0).
    pub rewards: &'a [f32],
    /// s_t is a real terminal state (no bootstrapping).
    pub terminal: bool,
    /// The episode ends at s_t (terminal or the horizon).
    pub done: bool,
}

/// What this agent needs next from the others (or that the episode is over).
#[derive(Clone, Debug, PartialEq)]
pub enum Need {
    /// Send `mine`, this agent's Q_phi on the next states of update `update`'s batch (row-major
    /// [batch, |A|]), and pass every agent's, in agent order, to [`AgentStep::learn`]. Every agent
    /// drew the same batch: `batch_digest` lets the caller check that.
    TrainingQ { update: u64, batch_digest: u64, mine: Vec<f32> },
    /// Send `mine` = Q_phi(s_t) and pass every agent's, in agent order, to [`AgentStep::decide`].
    ActingQ { mine: Vec<f32> },
    /// (independent learner) This agent decided at s_t on its own values: send `own`, then
    /// call [`AgentStep::acted`].
    Act(Decision),
    /// s_t ends the episode; nothing to send.
    EpisodeEnd(EpisodeRecord),
    /// Nothing more at this step: the next call is [`AgentStep::observe`] of s_{t+1}.
    NextState,
}

/// One episode as this agent saw it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub episode: u64,
    pub steps: u64,
    /// Every agent's undiscounted return (the sim reports all rewards).
    pub returns: Vec<f64>,
    /// The joint action (row-major index) applied at each step.
    pub joints: Vec<usize>,
    /// Steps whose action was an exploration draw.
    pub explored: u64,
    /// Steps whose greedy joint action came from the no-pure-Nash fallback.
    pub no_pure_nash: u64,
    /// Epsilon at the last step.
    pub epsilon: f64,
    /// Updates this agent made in the episode, and their mean loss.
    pub updates: u64,
    pub mean_loss: f64,
    /// Mean over the episode's steps of [`crate::dqn::Decision::nash_conv`] (NaN for the
    /// independent learner).
    pub mean_nash_conv: f64,
    /// Mean over the episode's updates of the batch's mean predicted Q (0 without updates).
    pub mean_q: f64,
    /// Steps whose greedy choice had each outcome, in [`OutcomeKind::ALL`] order.
    pub outcomes: [u64; 4],
}

impl EpisodeRecord {
    fn new(episode: u64, n: usize) -> Self {
        Self { episode, steps: 0, returns: vec![0.0; n], joints: Vec::new(), explored: 0, no_pure_nash: 0, epsilon: 0.0, updates: 0, mean_loss: 0.0, mean_nash_conv: 0.0, mean_q: 0.0, outcomes: [0; 4] }
    }

    pub fn total_return(&self) -> f64 {
        self.returns.iter().sum()
    }

    /// One step: its rewards, the joint action applied (`joint`, row-major) and this agent's
    /// decision that led to it.
    fn count_step(&mut self, rewards: &[f32], joint: usize, decision: &Decision) {
        for (i, r) in rewards.iter().enumerate() {
            self.returns[i] += *r as f64;
        }
        self.steps += 1;
        self.joints.push(joint);
        self.explored += decision.explored as u64;
        self.no_pure_nash += (decision.outcome.kind == OutcomeKind::NoPureNash) as u64;
        let kind = OutcomeKind::ALL.iter().position(|k| *k == decision.outcome.kind).expect("every kind is listed");
        self.outcomes[kind] += 1;
        // A running mean, so that the record is whole at every step.
        self.mean_nash_conv += (decision.nash_conv - self.mean_nash_conv) / self.steps as f64;
        self.epsilon = decision.epsilon;
    }
}

/// A call that does not fit the step order, or a report that contradicts this agent.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum StepError {
    /// The sim applied another joint action than the one this agent computed: the agents (or
    /// the sim) disagree, and the run cannot go on.
    #[error("agents disagree: the sim applied joint action {applied:?} at episode {episode} step {step} but agent {agent} computed {computed:?}")]
    Disagreement { agent: usize, episode: u64, step: u64, applied: Vec<usize>, computed: Vec<usize> },
    /// The batch digests of the agents' training Q-values differ: they drew different batches.
    #[error("agents disagree on the replay batch of update {update}: agent {other} drew batch {theirs:016x}, agent {agent} drew {mine:016x}")]
    BatchDisagreement { agent: usize, other: usize, update: u64, mine: u64, theirs: u64 },
    /// A call out of the step order (names what was expected).
    #[error("{0}")]
    OutOfOrder(String),
    /// Values of the wrong shape.
    #[error("{0}")]
    Input(String),
}

#[derive(Debug)]
enum Phase {
    /// Between episodes: the next call is the observation of step 0.
    Idle,
    /// Waiting for every agent's training Q-values of `batch`; then `then`.
    Training { batch: Batch, then: AfterUpdate },
    /// Waiting for every agent's acting Q-values at (`episode`, `step`); `pending`: the update
    /// drawn at this step, run after the decision (`learn_during_physics`).
    Acting { episode: u64, step: u64, state: Vec<f32>, pending: Option<Batch> },
    /// This agent decided for (`episode`, `step`); the next call is [`AgentStep::acted`].
    Decided { acted: Acted, pending: Option<Batch> },
    /// The next call is the observation of step + 1.
    Acted(Acted),
}

/// What follows an update.
#[derive(Debug)]
enum AfterUpdate {
    /// The end of the episode or the decision at s_t (`learn_before_acting`, or s_t is last).
    Act { episode: u64, step: u64, state: Vec<f32>, done: bool },
    /// The sim's next state (`learn_during_physics`).
    NextState(Acted),
}

/// This agent's decision at (`episode`, `step`), awaiting its result.
#[derive(Debug)]
struct Acted {
    episode: u64,
    step: u64,
    state: Vec<f32>,
    decision: Decision,
}

/// One agent stepping through episodes: its networks ([`Agent`]), whether it learns, where it is
/// in the step order, and the record of the episode in progress.
pub struct AgentStep {
    agent: Agent,
    learning: bool,
    phase: Phase,
    record: Option<EpisodeRecord>,
    loss_sum: f64,
}

impl AgentStep {
    /// `learning`: explore, store and learn (training); otherwise act greedily and change nothing
    /// (evaluation).
    pub fn new(agent: Agent, learning: bool) -> Self {
        Self { agent, learning, phase: Phase::Idle, record: None, loss_sum: 0.0 }
    }

    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    pub fn into_agent(self) -> Agent {
        self.agent
    }

    pub fn learning(&self) -> bool {
        self.learning
    }

    /// The episode a training agent plays next (its completed episodes).
    pub fn next_episode(&self) -> u64 {
        self.agent.counters().episodes
    }

    fn n_agents(&self) -> usize {
        self.agent.space().n_agents()
    }

    /// The sim's report of s_t: see the module docs.
    pub fn observe(&mut self, obs: &Observation) -> Result<Need, StepError> {
        let id = self.agent.id();
        if obs.state.len() != self.agent.spec().state_dim {
            return Err(StepError::Input(format!(
                "state of episode {} step {} has {} values; {} has state_dim {}",
                obs.episode,
                obs.step,
                obs.state.len(),
                self.agent.spec().name,
                self.agent.spec().state_dim
            )));
        }
        if obs.step == 0 {
            return self.start_episode(obs);
        }
        let acted = match &self.phase {
            Phase::Acted(acted) => acted,
            other => return Err(self.out_of_order("a state", obs, other)),
        };
        let (episode, step) = (acted.episode, acted.step);
        if (episode, step + 1) != (obs.episode, obs.step) {
            return Err(StepError::OutOfOrder(format!(
                "the sim moved to episode {} step {} but agent {id}'s last action was for episode {episode} step {step}",
                obs.episode, obs.step
            )));
        }
        let applied_joint = self.applied_joint(obs, acted)?;
        let Phase::Acted(Acted { state, decision, .. }) = std::mem::replace(&mut self.phase, Phase::Idle) else { unreachable!() };
        self.record.as_mut().expect("an episode is in progress").count_step(obs.rewards, applied_joint, &decision);
        let mut batch = None;
        if self.learning {
            self.agent.observe(Transition {
                state,
                joint: decision.joint,
                reward: obs.rewards[id],
                next_state: obs.state.to_vec(),
                terminal: obs.terminal,
            });
            batch = self.agent.next_update();
        }
        let state = obs.state.to_vec();
        match batch {
            // At the last state there is no decision to run the update beside: both orders learn now.
            Some(batch) if obs.done || self.agent.config().step_order == StepOrder::LearnBeforeActing => {
                let then = AfterUpdate::Act { episode: obs.episode, step: obs.step, state, done: obs.done };
                Ok(self.training_need(batch, then))
            }
            pending => Ok(self.after_learning(obs.episode, obs.step, state, obs.done, pending)),
        }
    }

    /// The state of step 0: a new episode, between episodes only.
    fn start_episode(&mut self, obs: &Observation) -> Result<Need, StepError> {
        let id = self.agent.id();
        match &self.phase {
            Phase::Idle => {}
            Phase::Acted(Acted { episode, step, .. }) => {
                return Err(StepError::OutOfOrder(format!(
                    "the sim reset to episode {} while agent {id}'s action for episode {episode} step {step} had no result",
                    obs.episode
                )))
            }
            other => return Err(self.out_of_order("the state of step 0", obs, other)),
        }
        if self.learning && obs.episode != self.next_episode() {
            return Err(StepError::OutOfOrder(format!(
                "the sim started episode {} but agent {id} expected episode {} (it has completed {})",
                obs.episode,
                self.next_episode(),
                self.next_episode()
            )));
        }
        self.record = Some(EpisodeRecord::new(obs.episode, self.n_agents()));
        self.loss_sum = 0.0;
        Ok(self.after_learning(obs.episode, obs.step, obs.state.to_vec(), obs.done, None))
    }

    /// The joint action the sim applied after `acted` (its row-major index), checked against the
    /// one this agent computed, with one reward per agent.
    fn applied_joint(&self, obs: &Observation, acted: &Acted) -> Result<usize, StepError> {
        let (id, n) = (self.agent.id(), self.n_agents());
        let (episode, step) = (acted.episode, acted.step);
        // A Q-vector agent computed the whole joint action; an independent one only its own part.
        let agrees = if self.agent.exchanges() {
            obs.applied == acted.decision.actions.as_slice()
        } else {
            obs.applied.len() == n && obs.applied[id] == acted.decision.own
        };
        if !agrees {
            return Err(StepError::Disagreement {
                agent: id,
                episode,
                step,
                applied: obs.applied.to_vec(),
                computed: acted.decision.actions.clone(),
            });
        }
        if obs.rewards.len() != n {
            return Err(StepError::Input(format!("{} rewards at episode {episode} step {}; expected one per agent ({n})", obs.rewards.len(), obs.step)));
        }
        self.agent.space().encode(obs.applied).ok_or_else(|| {
            StepError::Input(format!(
                "the sim applied {:?} at episode {episode} step {step}, outside the joint action space {:?}",
                obs.applied,
                self.agent.space().sizes()
            ))
        })
    }

    /// Ask for every agent's Q_phi on `batch`'s next states; `then` follows the update. The
    /// independent learner needs no one's: it updates now and goes on.
    fn training_need(&mut self, batch: Batch, then: AfterUpdate) -> Need {
        let mine = self.agent.q_next(&batch);
        if !self.agent.exchanges() {
            return self.update(&batch, &[mine], then);
        }
        let (update, batch_digest) = (batch.update, batch.digest());
        self.phase = Phase::Training { batch, then };
        Need::TrainingQ { update, batch_digest, mine }
    }

    /// Steps 5-7 on this agent's networks, then what follows the update.
    fn update(&mut self, batch: &Batch, all_q_next: &[Vec<f32>], then: AfterUpdate) -> Need {
        let stats = self.agent.learn(batch, all_q_next);
        let rec = self.record.as_mut().expect("an episode is in progress");
        rec.updates += 1;
        rec.mean_q += (stats.mean_q - rec.mean_q) / rec.updates as f64;
        self.loss_sum += stats.loss;
        match then {
            AfterUpdate::Act { episode, step, state, done } => self.after_learning(episode, step, state, done, None),
            AfterUpdate::NextState(acted) => {
                self.phase = Phase::Acted(acted);
                Need::NextState
            }
        }
    }

    /// Every agent's training Q-values for the batch asked for (in agent order), with the
    /// digests of the batches they drew (`None`: not checked, as in one process).
    pub fn learn(&mut self, all_q_next: &[Vec<f32>], digests: Option<&[u64]>) -> Result<Need, StepError> {
        let Phase::Training { batch, .. } = &self.phase else {
            return Err(StepError::OutOfOrder(format!("agent {}: training Q-values given but none were asked for ({:?})", self.agent.id(), self.phase_name())));
        };
        self.check_tables(all_q_next, batch.indices.len())?;
        if let Some(d) = digests {
            let mine = batch.digest();
            if let Some((other, &theirs)) = d.iter().enumerate().find(|(_, &x)| x != mine) {
                return Err(StepError::BatchDisagreement { agent: self.agent.id(), other, update: batch.update, mine, theirs });
            }
        }
        let Phase::Training { batch, then } = std::mem::replace(&mut self.phase, Phase::Idle) else { unreachable!() };
        Ok(self.update(&batch, all_q_next, then))
    }

    /// After the update before acting (if any): the episode's end, or the acting exchange.
    fn after_learning(&mut self, episode: u64, step: u64, state: Vec<f32>, done: bool, pending: Option<Batch>) -> Need {
        if done {
            debug_assert!(pending.is_none(), "the last state's update runs before the episode's end");
            if self.learning {
                self.agent.end_episode();
            }
            self.phase = Phase::Idle;
            let mut rec = self.record.take().expect("an episode is in progress");
            rec.mean_loss = if rec.updates > 0 { self.loss_sum / rec.updates as f64 } else { 0.0 };
            return Need::EpisodeEnd(rec);
        }
        let mine = self.agent.q_values(&state);
        self.phase = Phase::Acting { episode, step, state, pending };
        if !self.agent.exchanges() {
            let decision = self.decide(&[mine]).expect("this agent's own table has its network's shape");
            return Need::Act(decision);
        }
        Need::ActingQ { mine }
    }

    /// Every agent's acting Q-values at s_t (in agent order; the independent learner calls it
    /// itself with its own): this agent's decision. The caller sends `decision.own`, then calls
    /// [`AgentStep::acted`].
    pub fn decide(&mut self, all_q: &[Vec<f32>]) -> Result<Decision, StepError> {
        if !matches!(self.phase, Phase::Acting { .. }) {
            return Err(StepError::OutOfOrder(format!("agent {}: acting Q-values given but none were asked for ({:?})", self.agent.id(), self.phase_name())));
        }
        self.check_tables(all_q, 1)?;
        let Phase::Acting { episode, step, state, pending } = std::mem::replace(&mut self.phase, Phase::Idle) else { unreachable!() };
        let decision =
            if self.learning { self.agent.decide(all_q, episode, step) } else { self.agent.decide_greedy(all_q, episode, step) };
        self.phase = Phase::Decided { acted: Acted { episode, step, state, decision: decision.clone() }, pending };
        Ok(decision)
    }

    /// This agent's component has been sent: the update drawn at s_t if it runs during the
    /// physics ([`Need::TrainingQ`]), else [`Need::NextState`]. Kept apart from
    /// [`AgentStep::decide`] so that the action leaves before Q_phi on the batch is computed.
    pub fn acted(&mut self) -> Result<Need, StepError> {
        if !matches!(self.phase, Phase::Decided { .. }) {
            return Err(StepError::OutOfOrder(format!("agent {}: acted, but it has not decided ({})", self.agent.id(), self.phase_name())));
        }
        let Phase::Decided { acted, pending } = std::mem::replace(&mut self.phase, Phase::Idle) else { unreachable!() };
        Ok(match pending {
            Some(batch) => self.training_need(batch, AfterUpdate::NextState(acted)),
            None => {
                self.phase = Phase::Acted(acted);
                Need::NextState
            }
        })
    }

    fn check_tables(&self, tables: &[Vec<f32>], rows: usize) -> Result<(), StepError> {
        // One table per agent over the joint actions, or the independent learner's own.
        let (n, m) = (self.agent.q_space().n_agents(), self.agent.q_space().len());
        if tables.len() != n {
            let whose = if self.agent.exchanges() { format!("the game has {n} agents") } else { "an independent learner takes only its own".into() };
            return Err(StepError::Input(format!("{} agents' Q-values given; {whose}", tables.len())));
        }
        if let Some((i, t)) = tables.iter().enumerate().find(|(_, t)| t.len() != rows * m) {
            return Err(StepError::Input(format!("agent {i}'s Q-values have {} values; expected {rows} x {m}", t.len())));
        }
        Ok(())
    }

    fn phase_name(&self) -> &'static str {
        match self.phase {
            Phase::Idle => "between episodes",
            Phase::Training { .. } => "waiting for training Q-values",
            Phase::Acting { .. } => "waiting for acting Q-values",
            Phase::Decided { .. } => "waiting for its action to be sent",
            Phase::Acted(_) => "waiting for the sim's next state",
        }
    }

    fn out_of_order(&self, what: &str, obs: &Observation, phase: &Phase) -> StepError {
        let expected = match phase {
            Phase::Idle => "the state of step 0 of the next episode".to_string(),
            Phase::Training { batch, .. } => format!("every agent's training Q-values of update {}", batch.update),
            Phase::Acting { episode, step, .. } => format!("every agent's acting Q-values at episode {episode} step {step}"),
            Phase::Decided { acted, .. } => format!("its action at episode {} step {} to be sent", acted.episode, acted.step),
            Phase::Acted(Acted { episode, step, .. }) => format!("the state of episode {episode} step {}", step + 1),
        };
        StepError::OutOfOrder(format!("agent {}: got {what} (episode {} step {}) but expected {expected}", self.agent.id(), obs.episode, obs.step))
    }
}
