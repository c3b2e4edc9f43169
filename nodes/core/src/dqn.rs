//! Q-vector DQN (section III of the paper), one [`Agent`] per arm: the update written as the
//! paper's steps. Its hyper-parameters are [`crate::config`], its buffer [`crate::replay`], its
//! optimiser [`crate::adam`].
//!
//! Each agent owns its prediction network Q^i_phi, target network Q^i_theta, replay buffer and
//! Adam state. Per environment step (the paper's steps 1-7):
//!
//! 1. every agent computes q^i = Q^i_phi(s_t, .)                      [`Agent::q_values`]
//! 2. from all agents' q: a* = P{q}; epsilon-greedy with shared draws   [`Agent::decide`]
//! 3. the environment applies the joint action
//! 4. (s_t, a_t, r^i, s_{t+1}) -> B                                   [`Agent::observe`]
//! 5. a batch with the same indices in every agent                     [`Agent::next_update`]
//!    and a* = P{Q_phi(s', .)} from *all* agents' prediction networks  [`Agent::q_next`]
//!    y^i = r^i + gamma (1 - terminal) Q^i_theta(s', a*)
//! 6. minimise L = loss(Q^i_phi(s, a), y^i) with Adam                   [`Agent::learn`]
//! 7. every C updates theta <- phi.
//!
//! Horizon ends are truncations: they are stored with terminal = false, so the target still
//! bootstraps from s' (see [`crate::env`]). Only a real terminal state cuts the target to r.

pub(crate) use crate::adam::Adam;
pub use crate::config::{Config, CoreError, Exploration, Loss, Method, StepOrder};
pub use crate::replay::{Batch, ReplayBuffer, Transition};
use crate::draw::{derive_seed, DrawKey, Purpose};
use crate::env::EnvSpec;
use crate::net::{tensor_to_vec, NetShape, QNet};
use crate::operators::{select_batch, select_sampled, strategy, strategy_for_target, strategy_kind, strategy_outcome, Operator, Outcome, OutcomeKind};
use crate::space::JointSpace;
use crate::strategies::{nash_conv, Strategy};
use serde::{Deserialize, Serialize};
use tch::{Kind, Reduction, Tensor};

/// What an agent decided for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// This agent's own component: what it sends to the sim.
    pub own: usize,
    /// The decision in the space the networks are over ([`Agent::q_space`]): the joint action
    /// every agent computes (Q-vector), or this agent's own action (independent: `actions` is
    /// `[own]`).
    pub joint: usize,
    pub actions: Vec<usize>,
    pub explored: bool,
    /// The operator's greedy choice (taken unless `explored`).
    pub outcome: Outcome,
    pub epsilon: f64,
    /// NashConv of the operator's choice (its joint action, or its distribution) on the
    /// exchanged Q-values of this state ([`crate::strategies::nash_conv`]): what the agents
    /// together could gain by deviating alone, by their own estimates. NaN for the independent
    /// learner, which holds no Q-vector.
    pub nash_conv: f64,
}

#[derive(Clone, Debug, PartialEq, Default)]
pub struct LearnStats {
    pub update: u64,
    pub loss: f64,
    pub mean_q: f64,
    /// Batch samples whose a* came from a tie-break / the no-pure-Nash fallback.
    pub ties: usize,
    pub no_pure_nash: usize,
    pub target_synced: bool,
}

/// The operator's greedy choice at the state of (episode, step) on the tables `q` over
/// `space`, with the run's shared draws: the outcome, and the choice as a distribution (its
/// own for a distribution operator, else its joint action with probability 1). What every
/// agent computes when acting, and what a bag's reader recomputes from the recorded Q-values.
pub fn choice(cfg: &Config, space: &JointSpace, q: &[&[f32]], episode: u64, step: u64) -> (Outcome, Strategy) {
    let key = cfg.tie_break.acting_key(cfg.seed, episode, step);
    let sample = DrawKey::acting(cfg.seed, episode, step);
    let op = cfg.method.operator();
    if let Some(st) = strategy(op, space, q, key) {
        return (strategy_outcome(&st, sample), st);
    }
    let leader = cfg.tie_break.leader(cfg.seed, space.n_agents());
    let outcome = select_sampled(op, space, q, key, sample, cfg.nash_tolerance, leader);
    (outcome, Strategy::pure(space.len(), outcome.joint))
}

/// Counters that, with the run seed, fix every future draw: the agent's whole RNG state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counters {
    /// Environment steps observed.
    pub env_steps: u64,
    /// Training updates done.
    pub updates: u64,
    /// Episodes completed (kept by the caller through [`Agent::end_episode`]).
    pub episodes: u64,
}

pub struct Agent {
    pub(crate) id: usize,
    pub(crate) cfg: Config,
    pub(crate) spec: EnvSpec,
    pub(crate) space: JointSpace,
    /// The space the networks are over: `space` (Q-vector), or this agent's own actions.
    pub(crate) q_space: JointSpace,
    pub(crate) q_phi: QNet,
    pub(crate) q_theta: QNet,
    pub(crate) adam: Adam,
    pub(crate) replay: ReplayBuffer,
    pub(crate) counters: Counters,
}

/// Epsilon-greedy around the greedy joint action `greedy` with the shared draws of `key`: the
/// joint action taken and whether any component was drawn at random. Every agent computes the
/// same (the draws are keyed, not stateful); [`crate::exploration`] replays them.
pub fn explore(exploration: Exploration, space: &JointSpace, key: DrawKey, epsilon: f64, greedy: usize) -> (usize, bool) {
    match exploration {
        Exploration::Joint => {
            let explored = key.unit(Purpose::Explore, 0) < epsilon;
            (if explored { key.below(Purpose::RandomAction, 0, space.len()) } else { greedy }, explored)
        }
        Exploration::PerAgent => {
            let mut actions = space.decode(greedy);
            let mut explored = false;
            for (i, a) in actions.iter_mut().enumerate() {
                if key.unit(Purpose::Explore, i as u64) < epsilon {
                    *a = key.below(Purpose::RandomAction, i as u64, space.sizes()[i]);
                    explored = true;
                }
            }
            (space.encode(&actions).expect("components are in range"), explored)
        }
    }
}

impl Agent {
    /// Agent `id` of the environment `spec`. Torch runs on one intra-op thread in every thread
    /// an agent computes in ([`crate::net::one_intra_op_thread`]): results must not depend on the
    /// machine's core count or on what a thread did before.
    pub fn new(id: usize, spec: &EnvSpec, cfg: &Config) -> Result<Self, CoreError> {
        cfg.validate()?;
        let space = JointSpace::new(&spec.action_sizes).map_err(|e| CoreError::Input(e.to_string()))?;
        if id >= space.n_agents() {
            return Err(CoreError::Input(format!(
                "agent id {id} out of range; {} has agents 0..{}",
                spec.name,
                space.n_agents()
            )));
        }
        if let (Method::QVector(op), Some(most)) = (cfg.method, cfg.method.operator().max_agents()) {
            if space.n_agents() > most {
                return Err(CoreError::Config(format!(
                    "method = {op}: it is defined for at most {most} agents, and {} has {} (for more agents take ce_utilitarian or ce_egalitarian)",
                    spec.name,
                    space.n_agents()
                )));
            }
        }
        crate::net::one_intra_op_thread();
        let q_space = match cfg.method {
            Method::QVector(_) => space.clone(),
            Method::Independent => JointSpace::own(space.sizes()[id]).map_err(|e| CoreError::Input(e.to_string()))?,
        };
        let shape = NetShape { inputs: spec.state_dim, hidden: cfg.hidden.clone(), outputs: q_space.len(), head: cfg.head };
        let q_phi = QNet::new(shape.clone(), derive_seed(cfg.seed, Purpose::Init, id as u64));
        let mut q_theta = QNet::new(shape, 0);
        q_theta.copy_from(&q_phi);
        let adam = Adam::new(&q_phi);
        Ok(Self {
            id,
            cfg: cfg.clone(),
            spec: spec.clone(),
            replay: ReplayBuffer::new(spec.state_dim, cfg.buffer_size),
            space,
            q_space,
            q_phi,
            q_theta,
            adam,
            counters: Counters::default(),
        })
    }

    pub fn id(&self) -> usize {
        self.id
    }
    pub fn config(&self) -> &Config {
        &self.cfg
    }
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    /// The game's joint action space.
    pub fn space(&self) -> &JointSpace {
        &self.space
    }
    /// The space the networks' outputs are over: the joint actions (Q-vector), or this agent's
    /// own actions (independent).
    pub fn q_space(&self) -> &JointSpace {
        &self.q_space
    }
    /// Whether the agents exchange Q-values (false for the independent learner).
    pub fn exchanges(&self) -> bool {
        self.cfg.method.exchanges()
    }
    /// The operator applied to the networks' tables ([`Method::operator`]).
    fn q_operator(&self) -> Operator {
        self.cfg.method.operator()
    }
    /// This agent's component of a decision in [`Agent::q_space`].
    fn own_of(&self, joint: usize) -> usize {
        match self.cfg.method {
            Method::QVector(_) => self.space.component(joint, self.id),
            Method::Independent => joint,
        }
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    fn states_tensor(&self, flat: &[f32]) -> Tensor {
        Tensor::from_slice(flat).view([-1, self.spec.state_dim as i64])
    }

    /// Step 1: Q^i_phi(s, .) for one state.
    pub fn q_values(&self, state: &[f32]) -> Vec<f32> {
        tch::no_grad(|| tensor_to_vec(&self.q_phi.forward(&self.states_tensor(state))))
    }

    /// Q^i_phi over many states, row-major [n, |A|] (evaluation, probes).
    pub fn q_values_batch(&self, states: &[f32]) -> Vec<f32> {
        tch::no_grad(|| tensor_to_vec(&self.q_phi.forward(&self.states_tensor(states))))
    }

    /// The greedy choice for the state of (episode, step): the joint action a* = P{q} from every
    /// agent's table (Q-vector), or argmax of this agent's own table (independent: `all_q` is
    /// `[mine]`).
    pub fn greedy(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> Outcome {
        let tables: Vec<&[f32]> = all_q.iter().map(|q| q.as_slice()).collect();
        choice(&self.cfg, &self.q_space, &tables, episode, step).0
    }

    /// [`Agent::greedy`] and the NashConv of the choice ([`Decision::nash_conv`]).
    fn greedy_scored(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> (Outcome, f64) {
        let tables: Vec<&[f32]> = all_q.iter().map(|q| q.as_slice()).collect();
        let (outcome, chosen) = choice(&self.cfg, &self.q_space, &tables, episode, step);
        let score = if self.exchanges() { nash_conv(&self.q_space, &tables, &chosen.sigma) } else { f64::NAN };
        (outcome, score)
    }

    /// Step 2: a* = P{q}, then epsilon-greedy. All draws are shared (keyed by seed, episode,
    /// step and, per agent, the agent's index), so every agent that holds the same Q-vector
    /// decides the same joint action.
    pub fn decide(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> Decision {
        let key = DrawKey::acting(self.cfg.seed, episode, step);
        let (outcome, nash_conv) = self.greedy_scored(all_q, episode, step);
        let epsilon = self.cfg.epsilon(self.counters.env_steps);
        if self.cfg.method == Method::Independent {
            // This agent's own test, with the draws a per-agent exploring Q-vector agent uses
            // for its component.
            let i = self.id as u64;
            let explored = key.unit(Purpose::Explore, i) < epsilon;
            let own = if explored { key.below(Purpose::RandomAction, i, self.q_space.len()) } else { outcome.joint };
            return Decision { own, joint: own, actions: vec![own], explored, outcome, epsilon, nash_conv };
        }
        let (joint, explored) = explore(self.cfg.exploration, &self.space, key, epsilon, outcome.joint);
        Decision { own: self.own_of(joint), joint, actions: self.space.decode(joint), explored, outcome, epsilon, nash_conv }
    }

    /// The greedy decision (epsilon = 0), for evaluation.
    pub fn decide_greedy(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> Decision {
        let (outcome, nash_conv) = self.greedy_scored(all_q, episode, step);
        let j = outcome.joint;
        Decision { own: self.own_of(j), joint: j, actions: self.q_space.decode(j), explored: false, outcome, epsilon: 0.0, nash_conv }
    }

    /// Step 4: store the transition with this agent's own reward.
    pub fn observe(&mut self, t: Transition) {
        debug_assert_eq!(t.state.len(), self.spec.state_dim);
        self.replay.push(&t);
        self.counters.env_steps += 1;
    }

    pub fn end_episode(&mut self) {
        self.counters.episodes += 1;
    }

    /// Step 5a: the batch of the next update, if one is due after the last observed step.
    pub fn next_update(&mut self) -> Option<Batch> {
        let t = self.counters.env_steps;
        if t < self.cfg.learning_starts || t % self.cfg.train_every != 0 || self.replay.len() < self.cfg.batch_size {
            return None;
        }
        let update = self.counters.updates + 1;
        let indices = self.replay.sample_indices(self.cfg.seed, update, self.cfg.batch_size);
        let next_states = ReplayBuffer::gather_rows(&self.replay.next_states, self.spec.state_dim, &indices);
        Some(Batch { update, indices, next_states })
    }

    /// Step 5b: Q^i_phi(s', .) on the batch: what this agent sends to the others.
    pub fn q_next(&self, batch: &Batch) -> Vec<f32> {
        self.q_values_batch(&batch.next_states)
    }

    /// Steps 5c-7: a* from every agent's Q_phi(s', .) (independent: `[mine]`, a* its argmax),
    /// the target from this agent's Q_theta,
    /// one Adam step on this agent's Q_phi, and the target copy every C updates.
    pub fn learn(&mut self, batch: &Batch, all_q_next: &[Vec<f32>]) -> LearnStats {
        crate::net::one_intra_op_thread();
        let b = batch.indices.len();
        let d = self.spec.state_dim;
        let tables: Vec<&[f32]> = all_q_next.iter().map(|q| q.as_slice()).collect();
        let (tie, seed, update) = (self.cfg.tie_break, self.cfg.seed, batch.update);
        let key_of = |sample| tie.training_key(seed, update, sample);
        let leader = tie.leader(seed, self.q_space.n_agents());
        let op = self.q_operator();
        // A distribution operator's target is the expectation under its distribution sigma on
        // Q_phi(s', .) (Greenwald & Hall's V^i(s') = sum_a sigma(a) Q^i(s', a)); the others'
        // the value of their one joint action.
        let (outcomes, sigma) = if op.is_mixed() {
            let m = self.q_space.len();
            let mut rows: Vec<&[f32]> = Vec::with_capacity(tables.len());
            let mut sigma = Vec::with_capacity(b * m);
            let outcomes = (0..b)
                .map(|k| {
                    rows.clear();
                    rows.extend(tables.iter().map(|t| &t[k * m..(k + 1) * m]));
                    let st = strategy_for_target(op, &self.q_space, &rows, key_of(k as u64)).expect("a distribution operator");
                    sigma.extend(st.sigma.iter().map(|&p| p as f32));
                    Outcome { joint: 0, kind: strategy_kind(&st), candidates: st.support() }
                })
                .collect::<Vec<_>>();
            (outcomes, Some(Tensor::from_slice(&sigma).view([b as i64, m as i64])))
        } else {
            (select_batch(op, &self.q_space, &tables, b, key_of, self.cfg.nash_tolerance, leader), None)
        };
        let a_star: Vec<i64> = outcomes.iter().map(|o| o.joint as i64).collect();

        let idx = &batch.indices;
        let s = self.states_tensor(&ReplayBuffer::gather_rows(&self.replay.states, d, idx));
        let s_next = self.states_tensor(&batch.next_states);
        let a = Tensor::from_slice(&idx.iter().map(|&i| self.replay.joints[i]).collect::<Vec<_>>()).view([-1, 1]);
        let r = Tensor::from_slice(&idx.iter().map(|&i| self.replay.rewards[i]).collect::<Vec<_>>());
        let term = Tensor::from_slice(&idx.iter().map(|&i| self.replay.terminals[i]).collect::<Vec<_>>());

        // y = r + gamma (1 - terminal) Q_theta(s', a*), or E_sigma[Q_theta(s', .)]
        let y = tch::no_grad(|| {
            let q_theta_next = match &sigma {
                None => self.q_theta.forward(&s_next).gather(1, &Tensor::from_slice(&a_star).view([-1, 1]), false).squeeze_dim(1),
                Some(sigma) => (self.q_theta.forward(&s_next) * sigma).sum_dim_intlist(1, false, Kind::Float),
            };
            &r + (1.0 - &term) * q_theta_next * self.cfg.gamma
        });
        let q = self.q_phi.forward(&s).gather(1, &a, false).squeeze_dim(1);
        let loss = match self.cfg.loss {
            Loss::Mse => q.mse_loss(&y, Reduction::Mean),
            Loss::Huber => q.huber_loss(&y, Reduction::Mean, self.cfg.huber_delta),
        };
        for (_, p) in self.q_phi.params() {
            let mut p = p.shallow_clone();
            p.zero_grad();
        }
        loss.backward();
        self.adam.step(&self.q_phi, &self.cfg);

        self.counters.updates = batch.update;
        let target_synced = batch.update % self.cfg.target_every == 0;
        if target_synced {
            self.q_theta.copy_from(&self.q_phi);
        }
        LearnStats {
            update: batch.update,
            loss: loss.double_value(&[]),
            mean_q: q.mean(Kind::Float).double_value(&[]),
            ties: outcomes.iter().filter(|o| o.kind == OutcomeKind::Tie).count(),
            no_pure_nash: outcomes.iter().filter(|o| o.kind == OutcomeKind::NoPureNash).count(),
            target_synced,
        }
    }

    /// Every parameter of Q_phi and Q_theta as bytes: equal bytes mean bitwise-equal agents.
    pub fn weights_bytes(&self) -> Vec<u8> {
        let mut out = self.q_phi.to_bytes();
        out.extend(self.q_theta.to_bytes());
        out
    }

    /// A short fingerprint of [`Agent::weights_bytes`] for logs.
    pub fn weights_digest(&self) -> u64 {
        crate::draw::fnv1a(&self.weights_bytes())
    }
}

impl std::fmt::Debug for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent")
            .field("id", &self.id)
            .field("env", &self.spec.name)
            .field("counters", &self.counters)
            .field("replay_len", &self.replay.len())
            .field("weights_digest", &format_args!("{:016x}", self.weights_digest()))
            .finish()
    }
}
