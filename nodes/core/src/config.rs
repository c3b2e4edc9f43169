//! Every hyper-parameter of a run ([`Config`]) with its defaults, its TOML form and the
//! command line's `--set key=value` overrides, and the errors of the core ([`CoreError`]).

use crate::net::Head;
use crate::operators::{Operator, TieBreak};
use serde::{Deserialize, Serialize};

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

/// How the agents choose joint actions: Q-vectors with an operator (the paper's), or the
/// independent-DQN baseline. One value, so that no operator can be paired with a learner it
/// does not apply to. In TOML and on the command line it is one name: `max`, `nash`,
/// `maximin`, `welfare`, `ce_utilitarian`, `ce_egalitarian`, `nash_mixed` or `independent`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// The paper's: Q^i over the joint actions; the agents exchange Q-values to pick a* = P{Q}
    /// with this operator, when acting and for the targets.
    QVector(Operator),
    /// The independent-DQN baseline (not the paper's): Q^i over agent i's own actions only; the
    /// other agents are part of the environment. Nothing is exchanged: each agent acts on
    /// argmax Q^i with its own epsilon test (per agent, whatever `exploration` says: a shared
    /// joint test would be coordination) and bootstraps from its own greedy next action
    /// (y = r^i + gamma Q^i_theta(s', argmax Q^i_phi(s', .)), the Q-vector target with one
    /// agent).
    Independent,
}

impl Method {
    /// Every method: the operators' Q-vector learners, then the independent learner.
    pub const ALL: [Method; 8] = [
        Method::QVector(Operator::Max),
        Method::QVector(Operator::Nash),
        Method::QVector(Operator::Maximin),
        Method::QVector(Operator::Welfare),
        Method::QVector(Operator::CeUtilitarian),
        Method::QVector(Operator::CeEgalitarian),
        Method::QVector(Operator::NashMixed),
        Method::Independent,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::QVector(op) => op.name(),
            Method::Independent => "independent",
        }
    }

    /// Whether the agents exchange Q-values.
    pub fn exchanges(self) -> bool {
        matches!(self, Method::QVector(_))
    }

    /// The operator applied to a network's tables: the Q-vector learner's, or the plain argmax
    /// of one agent over its own actions.
    pub fn operator(self) -> Operator {
        match self {
            Method::QVector(op) => op,
            Method::Independent => Operator::Max,
        }
    }

    /// In words, for logs and summaries.
    pub fn describe(self) -> String {
        match self {
            Method::QVector(op) => format!("operator {op}"),
            Method::Independent => "independent learners (no Q exchange)".into(),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim().to_ascii_lowercase();
        Method::ALL.into_iter().find(|m| m.name() == t).ok_or_else(|| {
            format!(
                "method {s:?}: expected one of {} (an operator of the Q-vector learners, or the independent learners)",
                Method::ALL.map(Method::name).join(", ")
            )
        })
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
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
    /// Q-vectors with the action-selection operator P, for acting and for targets (the paper),
    /// or the independent-DQN baseline.
    pub method: Method,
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
            method: Method::QVector(Operator::Nash),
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
        let table: toml::Table = toml::from_str(text).map_err(|e| CoreError::Config(e.to_string()))?;
        Self::from_toml_table(table)
    }

    /// A configuration from a TOML table, which may be in the form written before `method`
    /// ([`migrate_legacy`]); validated.
    pub fn from_toml_table(mut table: toml::Table) -> Result<Self, CoreError> {
        migrate_legacy(&mut table)?;
        let cfg: Config = table.try_into().map_err(|e: toml::de::Error| CoreError::Config(e.message().to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Override one field from the command line: `key` is a field name, `value` TOML
    /// (`0.01`, `[64, 64]`, `"nash"`) or a bare word (`nash`).
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), CoreError> {
        // The keys of the form before `method` name a part of it.
        let given = key;
        let key = match key {
            LEGACY_OPERATOR | LEGACY_LEARNER => "method",
            k => k,
        };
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
            .map_err(|e: toml::de::Error| CoreError::Config(format!("{given} = {value}: {}", e.message())))?;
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

    /// Linear schedule (CleanRL's `linear_schedule`) at environment step `t`.
    pub fn epsilon(&self, t: u64) -> f64 {
        if self.epsilon_decay_steps == 0 {
            return self.epsilon_end;
        }
        let frac = (t as f64 / self.epsilon_decay_steps as f64).min(1.0);
        self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)
    }
}


/// The keys that held the method before it was one value: `learner = "q_vector" | "independent"`
/// and `operator = NAME`. Bags, manifests and checkpoints written then still read.
const LEGACY_LEARNER: &str = "learner";
const LEGACY_OPERATOR: &str = "operator";

/// Rewrites the keys `learner` and `operator` of a configuration table into `method`: an
/// independent learner's `method = "independent"` (its old `operator` played no part), else the
/// operator. A table with `method` and either old key is refused, naming them.
pub fn migrate_legacy(table: &mut toml::Table) -> Result<(), CoreError> {
    let learner = table.remove(LEGACY_LEARNER);
    let operator = table.remove(LEGACY_OPERATOR);
    if learner.is_none() && operator.is_none() {
        return Ok(());
    }
    if table.contains_key("method") {
        return Err(CoreError::Config("both `method` and the older `learner`/`operator` keys are given; keep `method` only".into()));
    }
    let name = |v: &toml::Value, key: &str| {
        v.as_str().map(str::to_string).ok_or_else(|| CoreError::Config(format!("{key} = {v}; expected a name")))
    };
    let method = match (learner.as_ref().map(|v| name(v, LEGACY_LEARNER)).transpose()?, operator.as_ref().map(|v| name(v, LEGACY_OPERATOR)).transpose()?) {
        (Some(l), _) if l == "independent" => "independent".to_string(),
        (Some(l), _) if l != "q_vector" => {
            return Err(CoreError::Config(format!("learner = {l:?}; expected q_vector or independent (now written as method)")))
        }
        (_, Some(op)) => op,
        (_, None) => Method::QVector(Operator::Nash).name().to_string(),
    };
    table.insert("method".into(), toml::Value::String(method));
    Ok(())
}
