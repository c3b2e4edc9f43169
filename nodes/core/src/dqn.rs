//! Q-vector DQN (section III of the paper), one [`Agent`] per arm.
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

use crate::draw::{derive_seed, DrawKey, Purpose};
use crate::env::EnvSpec;
use crate::net::{tensor_to_vec, Head, NetShape, QNet};
use crate::operators::{select_batch, select_led, Operator, Outcome, OutcomeKind, TieBreak};
use crate::space::JointSpace;
use serde::{Deserialize, Serialize};
use tch::{Kind, Reduction, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Squared error, as written in the paper.
    Mse,
    /// Huber (smooth L1) with threshold `huber_delta`, as in DQN practice.
    Huber,
}

/// What an exploring step randomises (the paper: "with a probability of epsilon, select a
/// random action").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exploration {
    /// One epsilon test per step; an exploring step takes a uniform random joint action.
    Joint,
    /// One epsilon test per agent: each agent's component is its own uniform random action with
    /// probability epsilon, else its component of a*. One agent deviating while the others act
    /// greedily is then ~|A^i| times as frequent as under `Joint`: these are the cells Maximin
    /// and Nash rank (what the others could do against my greedy action).
    PerAgent,
}

/// What each agent's networks learn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Learner {
    /// The paper's: Q^i over the joint actions; the agents exchange Q-values to pick a* = P{Q}.
    QVector,
    /// The independent-DQN baseline (not the paper's): Q^i over agent i's own actions only; the
    /// other agents are part of the environment. Nothing is exchanged: each agent acts on
    /// argmax Q^i with its own epsilon test (per agent, whatever `exploration` says: a shared
    /// joint test would be coordination) and bootstraps from its own greedy next action
    /// (y = r^i + gamma Q^i_theta(s', argmax Q^i_phi(s', .)), the Q-vector target with one
    /// agent). `operator` plays no part.
    Independent,
}

impl std::fmt::Display for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Learner::QVector => "q_vector",
            Learner::Independent => "independent",
        })
    }
}

/// Where each agent's update runs within a control step (see [`crate::step`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepOrder {
    /// The paper's order: at s_t the update drawn after storing transition t runs first, then the
    /// decision at s_t uses the updated networks; the update is on the critical path.
    LearnBeforeActing,
    /// The decision at s_t comes first (networks before that update); the update then runs while
    /// the sim computes s_{t+1}, and the decision at s_{t+1} uses its result. The batch is drawn
    /// from the same buffer (transition t stored) as in the paper's order; only the decision at
    /// s_t sees the networks one update earlier. At an episode's last state there is no decision
    /// and both orders are the same.
    LearnDuringPhysics,
}

impl std::fmt::Display for StepOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StepOrder::LearnBeforeActing => "learn_before_acting",
            StepOrder::LearnDuringPhysics => "learn_during_physics",
        })
    }
}

/// Every hyper-parameter of a run, with defaults for the two-arm task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Run seed: network initialisation, tie-breaks, exploration and replay draws.
    pub seed: u64,
    /// Q-vectors with an operator (the paper), or the independent-DQN baseline.
    pub learner: Learner,
    /// The action-selection operator P, for acting and for targets.
    pub operator: Operator,
    /// P_nash accepts a profile if no agent gains more than this by deviating.
    pub nash_tolerance: f32,
    /// How ties among optimal joint actions are drawn: a fresh draw per state (`per_step`),
    /// one random order per run (`per_run`), or that order after a leader drawn per run has
    /// chosen among several equilibria (`leader`); see [`TieBreak`].
    pub tie_break: TieBreak,
    /// Discount factor gamma.
    pub gamma: f64,
    /// Adam step size.
    pub learning_rate: f64,
    pub adam_beta1: f64,
    pub adam_beta2: f64,
    pub adam_eps: f64,
    pub loss: Loss,
    pub huber_delta: f64,
    /// Transitions per training batch.
    pub batch_size: usize,
    /// Replay capacity (oldest transitions are overwritten).
    pub buffer_size: usize,
    /// Environment steps before the first update.
    pub learning_starts: u64,
    /// One update every this many environment steps.
    pub train_every: u64,
    /// C: theta <- phi every this many updates.
    pub target_every: u64,
    /// Epsilon decays linearly from `epsilon_start` to `epsilon_end` over `epsilon_decay_steps`
    /// environment steps, then stays.
    pub epsilon_start: f64,
    pub epsilon_end: f64,
    pub epsilon_decay_steps: u64,
    pub exploration: Exploration,
    /// Hidden layer widths of each Q-network.
    pub hidden: Vec<usize>,
    pub head: Head,
    /// Whether the update runs before the decision at s_t or during the physics after it.
    pub step_order: StepOrder,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            seed: 0,
            learner: Learner::QVector,
            operator: Operator::Nash,
            nash_tolerance: 0.0,
            tie_break: TieBreak::PerStep,
            gamma: 0.95,
            learning_rate: 5e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            loss: Loss::Huber,
            huber_delta: 1.0,
            batch_size: 64,
            buffer_size: 50_000,
            learning_starts: 500,
            train_every: 1,
            target_every: 250,
            epsilon_start: 1.0,
            epsilon_end: 0.05,
            epsilon_decay_steps: 5_000,
            exploration: Exploration::Joint,
            hidden: vec![128, 128],
            head: Head::Dueling,
            step_order: StepOrder::LearnBeforeActing,
        }
    }
}

/// Largest accepted network and batch (`Config::validate`).
pub const MAX_LAYERS: usize = 16;
pub const MAX_WIDTH: usize = 1 << 16;
pub const MAX_BATCH: usize = 1 << 20;

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum CoreError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("checkpoint {path}: {msg}")]
    Checkpoint { path: String, msg: String },
    #[error("{0}")]
    Input(String),
}

impl Config {
    pub fn from_toml_str(text: &str) -> Result<Self, CoreError> {
        let cfg: Config = toml::from_str(text).map_err(|e| CoreError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Override one field from the command line: `key` is a field name, `value` TOML
    /// (`0.01`, `[64, 64]`, `"nash"`) or a bare word (`nash`).
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), CoreError> {
        let mut table: toml::Table =
            toml::Table::try_from(&*self).map_err(|e| CoreError::Config(format!("the configuration is not representable in TOML: {e}")))?;
        if !table.contains_key(key) {
            let known: Vec<&String> = table.keys().collect();
            return Err(CoreError::Config(format!("unknown key {key:?}; known keys: {known:?}")));
        }
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        table.insert(key.to_string(), parsed);
        let cfg: Config = table
            .try_into()
            .map_err(|e: toml::de::Error| CoreError::Config(format!("{key} = {value}: {}", e.message())))?;
        cfg.validate()?;
        *self = cfg;
        Ok(())
    }

    /// `key=value` as given to `--set`.
    pub fn set_pair(&mut self, pair: &str) -> Result<(), CoreError> {
        let (k, v) = pair
            .split_once('=')
            .ok_or_else(|| CoreError::Config(format!("override {pair:?} is not of the form key=value")))?;
        self.set(k.trim(), v.trim())
    }

    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |what: String| Err(CoreError::Config(what));
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad(format!("gamma = {}; expected a number in [0, 1]", self.gamma));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!("learning_rate = {}; expected a positive number", self.learning_rate));
        }
        for (name, v) in [("epsilon_start", self.epsilon_start), ("epsilon_end", self.epsilon_end)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} = {v}; expected a probability in [0, 1]"));
            }
        }
        if self.batch_size == 0 || self.buffer_size < self.batch_size {
            return bad(format!(
                "batch_size = {}, buffer_size = {}; expected 0 < batch_size <= buffer_size",
                self.batch_size, self.buffer_size
            ));
        }
        if self.train_every == 0 || self.target_every == 0 {
            return bad(format!(
                "train_every = {}, target_every = {}; expected both >= 1",
                self.train_every, self.target_every
            ));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(format!("hidden = {:?}; expected at least one layer, all widths >= 1", self.hidden));
        }
        // Bounds that keep a typo (or a hostile file) from asking for terabytes of weights.
        if self.hidden.len() > MAX_LAYERS || self.hidden.iter().any(|&w| w > MAX_WIDTH) {
            return bad(format!("hidden = {:?}; expected at most {MAX_LAYERS} layers of at most {MAX_WIDTH} units", self.hidden));
        }
        if self.batch_size > MAX_BATCH {
            return bad(format!("batch_size = {}; expected at most {MAX_BATCH}", self.batch_size));
        }
        if !(self.nash_tolerance >= 0.0) {
            return bad(format!("nash_tolerance = {}; expected >= 0", self.nash_tolerance));
        }
        Ok(())
    }

    /// How the agents choose: the operator's name, or "independent" for that learner (run names,
    /// reports).
    pub fn method(&self) -> String {
        match self.learner {
            Learner::QVector => self.operator.to_string(),
            Learner::Independent => Learner::Independent.to_string(),
        }
    }

    /// [`Config::method`] in words, for logs and summaries.
    pub fn describe_method(&self) -> String {
        match self.learner {
            Learner::QVector => format!("operator {}", self.operator),
            Learner::Independent => "independent learners (no Q exchange)".into(),
        }
    }

    /// Choose the method by name, as `--operator` does: an operator for Q-vector learners
    /// (max, nash, maximin, welfare), or "independent" for the independent learner.
    pub fn set_method(&mut self, name: &str) -> Result<(), CoreError> {
        if name.trim().eq_ignore_ascii_case("independent") {
            self.learner = Learner::Independent;
            return Ok(());
        }
        let op: Operator = name.parse().map_err(|e: String| CoreError::Config(format!("{e}, or independent (the independent-DQN baseline)")))?;
        self.learner = Learner::QVector;
        self.operator = op;
        Ok(())
    }

    /// Linear schedule (CleanRL's `linear_schedule`) at environment step `t`.
    pub fn epsilon(&self, t: u64) -> f64 {
        if self.epsilon_decay_steps == 0 {
            return self.epsilon_end;
        }
        let frac = (t as f64 / self.epsilon_decay_steps as f64).min(1.0);
        self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)
    }
}

/// One experience, as every agent stores it (with its own reward).
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub state: Vec<f32>,
    /// The action taken, in the space the networks are over ([`Agent::q_space`]): the joint
    /// action (Q-vector), or this agent's own (independent).
    pub joint: usize,
    pub reward: f32,
    pub next_state: Vec<f32>,
    /// A real terminal state (not a horizon truncation).
    pub terminal: bool,
}

/// Fixed-capacity ring buffer of transitions, stored column-wise.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    state_dim: usize,
    capacity: usize,
    pub(crate) head: usize,
    pub(crate) states: Vec<f32>,
    pub(crate) next_states: Vec<f32>,
    pub(crate) joints: Vec<i64>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) terminals: Vec<f32>,
}

impl ReplayBuffer {
    pub fn new(state_dim: usize, capacity: usize) -> Self {
        Self {
            state_dim,
            capacity,
            head: 0,
            states: Vec::new(),
            next_states: Vec::new(),
            joints: Vec::new(),
            rewards: Vec::new(),
            terminals: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.joints.len()
    }
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    pub fn push(&mut self, t: &Transition) {
        let d = self.state_dim;
        let term = if t.terminal { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.states.extend_from_slice(&t.state);
            self.next_states.extend_from_slice(&t.next_state);
            self.joints.push(t.joint as i64);
            self.rewards.push(t.reward);
            self.terminals.push(term);
        } else {
            let h = self.head;
            self.states[h * d..(h + 1) * d].copy_from_slice(&t.state);
            self.next_states[h * d..(h + 1) * d].copy_from_slice(&t.next_state);
            self.joints[h] = t.joint as i64;
            self.rewards[h] = t.reward;
            self.terminals[h] = term;
        }
        self.head = (self.head + 1) % self.capacity;
    }

    /// Uniform indices (with replacement) for update `update`: a pure function of the run seed,
    /// the update number and the buffer length, hence the same in every agent.
    pub fn sample_indices(&self, seed: u64, update: u64, batch: usize) -> Vec<usize> {
        (0..batch)
            .map(|j| DrawKey::training(seed, update, j as u64).below(Purpose::Replay, 0, self.len()))
            .collect()
    }

    fn gather_rows(src: &[f32], d: usize, idx: &[usize]) -> Vec<f32> {
        idx.iter().flat_map(|&i| src[i * d..(i + 1) * d].iter().copied()).collect()
    }
}

/// A training batch: the indices (the same in every agent) and the next states whose
/// Q^i_phi the agents exchange.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub update: u64,
    pub indices: Vec<usize>,
    /// Row-major [batch, state_dim].
    pub next_states: Vec<f32>,
}

impl Batch {
    /// FNV-1a of the update number and the sample indices: agents that drew the same batch
    /// report the same digest.
    pub fn digest(&self) -> u64 {
        let mut bytes = self.update.to_le_bytes().to_vec();
        for &i in &self.indices {
            bytes.extend((i as u64).to_le_bytes());
        }
        crate::draw::fnv1a(&bytes)
    }
}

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

/// Adam (Kingma & Ba 2015), written out so its state can be checkpointed and compared.
pub(crate) struct Adam {
    pub(crate) m: Vec<Tensor>,
    pub(crate) v: Vec<Tensor>,
    pub(crate) t: u64,
}

impl Adam {
    fn new(net: &QNet) -> Self {
        let zeros = || net.params().iter().map(|(_, p)| p.zeros_like()).collect();
        Self { m: zeros(), v: zeros(), t: 0 }
    }

    fn step(&mut self, net: &QNet, cfg: &Config) {
        self.t += 1;
        let (b1, b2) = (cfg.adam_beta1, cfg.adam_beta2);
        let c1 = 1.0 - b1.powi(self.t as i32);
        let c2 = 1.0 - b2.powi(self.t as i32);
        tch::no_grad(|| {
            for (k, (_, p)) in net.params().iter().enumerate() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                // m <- b1 m + (1 - b1) g ;  v <- b2 v + (1 - b2) g^2
                let _ = self.m[k].g_mul_scalar_(b1).g_add_(&(&g * (1.0 - b1)));
                let _ = self.v[k].g_mul_scalar_(b2).g_add_(&(&g * &g * (1.0 - b2)));
                // p <- p - lr (m / c1) / (sqrt(v / c2) + eps)
                let update = (&self.m[k] / c1) / ((&self.v[k] / c2).sqrt() + cfg.adam_eps) * cfg.learning_rate;
                let mut p = p.shallow_clone();
                let _ = p.g_sub_(&update);
            }
        });
    }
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

impl Agent {
    /// Agent `id` of the environment `spec`. Sets torch to one intra-op thread: results must
    /// not depend on the machine's core count, and each node is its own process anyway.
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
        tch::set_num_threads(1);
        let q_space = match cfg.learner {
            Learner::QVector => space.clone(),
            Learner::Independent => JointSpace::own(space.sizes()[id]).map_err(|e| CoreError::Input(e.to_string()))?,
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
        self.cfg.learner == Learner::QVector
    }
    /// The operator applied to the networks' tables: the configured one, or, for the
    /// independent learner (one agent over its own actions), the plain argmax.
    fn q_operator(&self) -> Operator {
        match self.cfg.learner {
            Learner::QVector => self.cfg.operator,
            Learner::Independent => Operator::Max,
        }
    }
    /// This agent's component of a decision in [`Agent::q_space`].
    fn own_of(&self, joint: usize) -> usize {
        match self.cfg.learner {
            Learner::QVector => self.space.component(joint, self.id),
            Learner::Independent => joint,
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
        let key = self.cfg.tie_break.acting_key(self.cfg.seed, episode, step);
        let leader = self.cfg.tie_break.leader(self.cfg.seed, self.q_space.n_agents());
        select_led(self.q_operator(), &self.q_space, &tables, key, self.cfg.nash_tolerance, leader)
    }

    /// Step 2: a* = P{q}, then epsilon-greedy. All draws are shared (keyed by seed, episode,
    /// step and, per agent, the agent's index), so every agent that holds the same Q-vector
    /// decides the same joint action.
    pub fn decide(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> Decision {
        let key = DrawKey::acting(self.cfg.seed, episode, step);
        let outcome = self.greedy(all_q, episode, step);
        let epsilon = self.cfg.epsilon(self.counters.env_steps);
        if self.cfg.learner == Learner::Independent {
            // This agent's own test, with the draws a per-agent exploring Q-vector agent uses
            // for its component.
            let i = self.id as u64;
            let explored = key.unit(Purpose::Explore, i) < epsilon;
            let own = if explored { key.below(Purpose::RandomAction, i, self.q_space.len()) } else { outcome.joint };
            return Decision { own, joint: own, actions: vec![own], explored, outcome, epsilon };
        }
        let (joint, explored) = match self.cfg.exploration {
            Exploration::Joint => {
                let explored = key.unit(Purpose::Explore, 0) < epsilon;
                (if explored { key.below(Purpose::RandomAction, 0, self.space.len()) } else { outcome.joint }, explored)
            }
            Exploration::PerAgent => {
                let mut actions = self.space.decode(outcome.joint);
                let mut explored = false;
                for (i, a) in actions.iter_mut().enumerate() {
                    if key.unit(Purpose::Explore, i as u64) < epsilon {
                        *a = key.below(Purpose::RandomAction, i as u64, self.space.sizes()[i]);
                        explored = true;
                    }
                }
                (self.space.encode(&actions).expect("components are in range"), explored)
            }
        };
        Decision { own: self.own_of(joint), joint, actions: self.space.decode(joint), explored, outcome, epsilon }
    }

    /// The greedy decision (epsilon = 0), for evaluation.
    pub fn decide_greedy(&self, all_q: &[Vec<f32>], episode: u64, step: u64) -> Decision {
        let outcome = self.greedy(all_q, episode, step);
        let j = outcome.joint;
        Decision { own: self.own_of(j), joint: j, actions: self.q_space.decode(j), explored: false, outcome, epsilon: 0.0 }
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
        let b = batch.indices.len();
        let d = self.spec.state_dim;
        let tables: Vec<&[f32]> = all_q_next.iter().map(|q| q.as_slice()).collect();
        let (tie, seed, update) = (self.cfg.tie_break, self.cfg.seed, batch.update);
        let key_of = |sample| tie.training_key(seed, update, sample);
        let leader = tie.leader(seed, self.q_space.n_agents());
        let outcomes = select_batch(self.q_operator(), &self.q_space, &tables, b, key_of, self.cfg.nash_tolerance, leader);
        let a_star: Vec<i64> = outcomes.iter().map(|o| o.joint as i64).collect();

        let idx = &batch.indices;
        let s = self.states_tensor(&ReplayBuffer::gather_rows(&self.replay.states, d, idx));
        let s_next = self.states_tensor(&batch.next_states);
        let a = Tensor::from_slice(&idx.iter().map(|&i| self.replay.joints[i]).collect::<Vec<_>>()).view([-1, 1]);
        let r = Tensor::from_slice(&idx.iter().map(|&i| self.replay.rewards[i]).collect::<Vec<_>>());
        let term = Tensor::from_slice(&idx.iter().map(|&i| self.replay.terminals[i]).collect::<Vec<_>>());

        // y = r + gamma (1 - terminal) Q_theta(s', a*)
        let y = tch::no_grad(|| {
            let q_theta_next = self.q_theta.forward(&s_next).gather(1, &Tensor::from_slice(&a_star).view([-1, 1]), false).squeeze_dim(1);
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
