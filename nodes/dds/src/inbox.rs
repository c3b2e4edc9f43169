//! What a well-formed message of a run is, and the bookkeeping of messages that are not.
//!
//! Ordering. A run's Q-value exchanges form two sequences: the acting exchanges, one per
//! decision, in (episode, step) order; and the training exchanges, one per update, in update
//! order (`round`, numbered 1, 2, ... through the run). Where a training exchange falls beside
//! the acting one of its step (before it in the paper's step order, after it with
//! `learn_during_physics`, and at an episode's last state there is none) does not matter to the
//! store, which keeps each sequence's own floor: a message before the floor of its sequence is
//! *stale*; a later one is kept until it is wanted. So the inbox needs no step order.

use qvec_msgs::{AgentAction, QValues, SimState};
use std::collections::BTreeMap;

/// Counts of messages that were ignored or rejected, reported in NodeStatus.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IgnoredCounts {
    pub other_run_ignored: u64,
    pub stale_ignored: u64,
    pub duplicates_ignored: u64,
    pub malformed_rejected: u64,
    /// Samples claiming a node of the run from another DDS participant ([`crate::pins`]).
    pub foreign_ignored: u64,
}

/// The run's shape, fixed once the sim announced the environment.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Shape {
    pub n_agents: usize,
    pub action_sizes: Vec<usize>,
    pub n_joint: usize,
    pub state_dim: usize,
}

impl Shape {
    pub fn new(action_sizes: &[usize], state_dim: usize) -> Self {
        Self {
            n_agents: action_sizes.len(),
            action_sizes: action_sizes.to_vec(),
            n_joint: action_sizes.iter().product(),
            state_dim,
        }
    }
}

/// Position of a Q-value exchange in its sequence (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum QKey {
    Acting { episode: u64, step: u64 },
    /// Update `update`, drawn at (episode, step).
    Training { update: u64, episode: u64, step: u64 },
}

impl QKey {
    pub fn acting(episode: u64, step: u64) -> Self {
        Self::Acting { episode, step }
    }
    pub fn training(episode: u64, step: u64, update: u64) -> Self {
        Self::Training { update, episode, step }
    }
    /// The position a message is for.
    pub fn of(msg: &QValues) -> Self {
        if msg.kind == QValues::KIND_TRAINING {
            Self::training(msg.episode, msg.step, msg.round)
        } else {
            Self::acting(msg.episode, msg.step)
        }
    }
    pub fn kind_name(&self) -> &'static str {
        match self {
            Self::Acting { .. } => "acting",
            Self::Training { .. } => "training",
        }
    }
    /// Whether this position comes before `floor` in the sequence of `floor`'s kind (positions
    /// of the other kind are never before it).
    fn before(&self, floor: &QKey) -> bool {
        match (self, floor) {
            (Self::Acting { episode, step }, Self::Acting { episode: e, step: s }) => (episode, step) < (e, s),
            (Self::Training { update, .. }, Self::Training { update: u, .. }) => update < u,
            _ => false,
        }
    }
}

impl std::fmt::Display for QKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Training { update, episode, step } => write!(f, "episode {episode} step {step} update {update}"),
            Self::Acting { episode, step } => write!(f, "episode {episode} step {step}"),
        }
    }
}

fn finite(values: &[f32]) -> Result<(), String> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(format!("value {i} is {}; Q-values must be finite", values[i])),
        None => Ok(()),
    }
}

/// Checks a Q-value message against the run's shape; the error says what is wrong.
pub fn validate_q(msg: &QValues, shape: &Shape, batch_size: usize) -> Result<(), String> {
    let who = format!("Q-values from agent {} ({} {})", msg.agent_id, kind_str(msg.kind), QKey::of(msg));
    if msg.agent_id as usize >= shape.n_agents {
        return Err(format!("{who}: unknown agent id {}; this run has agents 0..{}", msg.agent_id, shape.n_agents));
    }
    let expected_batch = match msg.kind {
        QValues::KIND_ACTING => 1,
        QValues::KIND_TRAINING => batch_size,
        k => return Err(format!("{who}: unknown kind {k}; expected 0 (acting) or 1 (training)")),
    };
    if msg.n_joint as usize != shape.n_joint {
        return Err(format!("{who}: n_joint {} but the joint action space has {} actions", msg.n_joint, shape.n_joint));
    }
    if msg.batch_size as usize != expected_batch {
        return Err(format!("{who}: batch_size {} but expected {expected_batch}", msg.batch_size));
    }
    let (first, rows) = msg.row_range();
    if rows == 0 || first + rows > expected_batch {
        return Err(format!("{who}: rows {first}..{} outside the batch of {expected_batch}", first + rows));
    }
    let want = rows * shape.n_joint;
    if msg.values.len() != want {
        return Err(format!("{who}: {} values but rows x n_joint = {want}", msg.values.len()));
    }
    finite(&msg.values).map_err(|e| format!("{who}: {e}"))
}

fn kind_str(kind: u8) -> &'static str {
    match kind {
        QValues::KIND_ACTING => "acting",
        QValues::KIND_TRAINING => "training",
        _ => "unknown-kind",
    }
}

/// Checks an action component against the run's shape.
pub fn validate_action(msg: &AgentAction, shape: &Shape) -> Result<(), String> {
    let who = format!("action from agent {} (episode {} step {})", msg.agent_id, msg.episode, msg.step);
    let i = msg.agent_id as usize;
    if i >= shape.n_agents {
        return Err(format!("{who}: unknown agent id {}; this run has agents 0..{}", msg.agent_id, shape.n_agents));
    }
    if msg.action as usize >= shape.action_sizes[i] {
        return Err(format!("{who}: action {} out of range 0..{}", msg.action, shape.action_sizes[i]));
    }
    // Empty: an independent learner, which computes no joint action (AgentAction.msg).
    if msg.joint_actions.is_empty() {
        return if msg.joint_index == 0 { Ok(()) } else { Err(format!("{who}: joint_index {} without joint_actions; expected 0 (no joint action computed)", msg.joint_index)) };
    }
    if msg.joint_actions.len() != shape.n_agents {
        return Err(format!("{who}: joint_actions has {} components; expected {} (or none, from an independent learner)", msg.joint_actions.len(), shape.n_agents));
    }
    if msg.joint_actions[i] != msg.action {
        return Err(format!("{who}: its own component of joint_actions {:?} is not its action {}", msg.joint_actions, msg.action));
    }
    for (j, (&a, &k)) in msg.joint_actions.iter().zip(&shape.action_sizes).enumerate() {
        if a as usize >= k {
            return Err(format!("{who}: joint_actions[{j}] = {a} out of range 0..{k}"));
        }
    }
    Ok(())
}

/// Checks a sim state against the run's shape.
pub fn validate_sim(msg: &SimState, shape: &Shape) -> Result<(), String> {
    let who = format!("sim state (episode {} step {})", msg.episode, msg.step);
    if msg.observation.len() != shape.state_dim {
        return Err(format!("{who}: observation has {} entries; the state has {}", msg.observation.len(), shape.state_dim));
    }
    finite(&msg.observation).map_err(|e| format!("{who}: observation {e}"))?;
    if msg.step > 0 {
        if msg.rewards.len() != shape.n_agents {
            return Err(format!("{who}: {} rewards; expected one per agent ({})", msg.rewards.len(), shape.n_agents));
        }
        finite(&msg.rewards).map_err(|e| format!("{who}: rewards {e}"))?;
        if msg.applied_actions.len() != shape.n_agents {
            return Err(format!("{who}: applied_actions has {} components; expected {}", msg.applied_actions.len(), shape.n_agents));
        }
    }
    if msg.done != (msg.terminal || msg.truncated) {
        return Err(format!("{who}: done = {} but terminal = {}, truncated = {}", msg.done, msg.terminal, msg.truncated));
    }
    Ok(())
}

/// What became of a Q-value message offered to the store.
#[derive(Clone, Debug, PartialEq)]
pub enum Filed {
    Stored,
    Stale,
    Duplicate,
    Malformed(String),
    /// Too far ahead to buffer (a flood of future positions).
    Overflow,
}

/// Q-value messages of a run by position and agent, with the stale floor of each sequence.
#[derive(Debug)]
pub struct QStore {
    pub shape: Shape,
    pub batch_size: usize,
    /// Acting positions before this are stale.
    pub acting_floor: QKey,
    /// Training positions (updates) before this are stale.
    pub training_floor: QKey,
    /// Per position and agent, the messages received, by first row.
    slots: BTreeMap<QKey, Vec<BTreeMap<usize, QValues>>>,
    pub max_positions: usize,
}

impl QStore {
    pub fn new(shape: Shape, batch_size: usize) -> Self {
        Self {
            shape,
            batch_size,
            acting_floor: QKey::acting(0, 0),
            training_floor: QKey::training(0, 0, 0),
            slots: BTreeMap::new(),
            max_positions: 4096,
        }
    }

    /// The floor of `key`'s sequence.
    pub fn floor_of(&self, key: &QKey) -> QKey {
        match key {
            QKey::Acting { .. } => self.acting_floor,
            QKey::Training { .. } => self.training_floor,
        }
    }

    /// Offer a message of this run (the run id is checked by the caller).
    pub fn file(&mut self, msg: QValues) -> Filed {
        if let Err(e) = validate_q(&msg, &self.shape, self.batch_size) {
            return Filed::Malformed(e);
        }
        let key = QKey::of(&msg);
        if key.before(&self.floor_of(&key)) {
            return Filed::Stale;
        }
        if !self.slots.contains_key(&key) && self.slots.len() >= self.max_positions {
            return Filed::Overflow;
        }
        let n = self.shape.n_agents;
        let slot = self.slots.entry(key).or_insert_with(|| vec![BTreeMap::new(); n]);
        let parts = &mut slot[msg.agent_id as usize];
        let (first, rows) = msg.row_range();
        // A part overlapping one already held is a repeat (or a conflicting peer): keep the first.
        if parts.values().any(|p| {
            let (f, r) = p.row_range();
            first < f + r && f < first + rows
        }) {
            return Filed::Duplicate;
        }
        parts.insert(first, msg);
        Filed::Stored
    }

    fn rows_held(parts: &BTreeMap<usize, QValues>) -> usize {
        parts.values().map(|p| p.row_range().1).sum()
    }

    fn complete(&self, parts: &BTreeMap<usize, QValues>) -> bool {
        match parts.values().next() {
            None => false,
            Some(p) => Self::rows_held(parts) == p.batch_size as usize,
        }
    }

    /// Raise the stale floor of `key`'s sequence to `key`, dropping what lies before it.
    pub fn advance(&mut self, key: QKey) {
        let floor = match key {
            QKey::Acting { .. } => &mut self.acting_floor,
            QKey::Training { .. } => &mut self.training_floor,
        };
        if floor.before(&key) {
            *floor = key;
        }
        let floor = *floor;
        self.slots.retain(|k, _| !k.before(&floor));
    }

    /// Agents whose message for `key` is still missing.
    pub fn missing(&self, key: &QKey) -> Vec<usize> {
        match self.slots.get(key) {
            Some(s) => (0..self.shape.n_agents).filter(|&i| !self.complete(&s[i])).collect(),
            None => (0..self.shape.n_agents).collect(),
        }
    }

    /// Every agent's message for `key`, once all are there (removes them); split messages are
    /// joined back into one, rows in order.
    pub fn take_complete(&mut self, key: &QKey) -> Option<Vec<QValues>> {
        if !self.missing(key).is_empty() {
            return None;
        }
        let slot = self.slots.remove(key)?;
        Some(
            slot.into_iter()
                .map(|parts| {
                    let mut it = parts.into_values();
                    let mut whole = it.next().expect("complete");
                    for p in it {
                        whole.values.extend(p.values);
                    }
                    whole.row_offset = 0;
                    whole.rows = whole.batch_size;
                    whole
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(agent: u32, episode: u64, step: u64, values: Vec<f32>) -> QValues {
        QValues {
            run_id: "r".into(),
            agent_id: agent,
            episode,
            step,
            kind: QValues::KIND_ACTING,
            batch_size: 1,
            n_joint: values.len() as u32,
            values,
            ..Default::default()
        }
    }

    #[test]
    fn actions_with_and_without_a_joint_action() {
        let shape = Shape::new(&[4, 4], 12);
        let a = |action: u32, joint_actions: Vec<u32>, joint_index: u64| AgentAction { agent_id: 1, action, joint_actions, joint_index, ..Default::default() };
        assert_eq!(validate_action(&a(2, vec![3, 2], 14), &shape), Ok(()));
        // An independent learner sends its component only.
        assert_eq!(validate_action(&a(2, vec![], 0), &shape), Ok(()));
        let e = validate_action(&a(2, vec![], 14), &shape).unwrap_err();
        assert!(e.contains("joint_index 14 without joint_actions"), "{e}");
        let e = validate_action(&a(2, vec![2], 0), &shape).unwrap_err();
        assert!(e.contains("1 components; expected 2"), "{e}");
        let e = validate_action(&a(4, vec![], 0), &shape).unwrap_err();
        assert!(e.contains("action 4 out of range 0..4"), "{e}");
    }

    #[test]
    fn store_orders_and_rejects() {
        let mut s = QStore::new(Shape::new(&[2, 2], 2), 4);
        assert_eq!(s.file(q(0, 0, 1, vec![0.0; 4])), Filed::Stored);
        assert_eq!(s.file(q(0, 0, 1, vec![0.0; 4])), Filed::Duplicate);
        assert!(matches!(s.file(q(2, 0, 1, vec![0.0; 4])), Filed::Malformed(e) if e.contains("unknown agent id 2")));
        assert!(matches!(s.file(q(1, 0, 1, vec![0.0; 3])), Filed::Malformed(e) if e.contains("n_joint 3")));
        let mut nan = q(1, 0, 1, vec![0.0; 4]);
        nan.values[2] = f32::NAN;
        assert!(matches!(s.file(nan), Filed::Malformed(e) if e.contains("finite")));
        let k = QKey::acting(0, 1);
        assert_eq!(s.missing(&k), vec![1]);
        assert_eq!(s.file(q(1, 0, 1, vec![1.0; 4])), Filed::Stored);
        assert_eq!(s.take_complete(&k).unwrap().len(), 2);
        s.advance(QKey::acting(0, 2));
        assert_eq!(s.file(q(1, 0, 1, vec![1.0; 4])), Filed::Stale);
    }

    #[test]
    fn the_two_sequences_keep_their_own_floors() {
        // Learning during the physics: a fast peer's training values of step 1 arrive while
        // this agent still gathers the acting values of step 1; in the paper's order they arrive
        // before it. Either way they are kept until wanted, and stale only once a later update
        // was gathered.
        let mut s = QStore::new(Shape::new(&[2, 2], 2), 1);
        s.advance(QKey::acting(0, 1));
        let early = QValues { kind: QValues::KIND_TRAINING, round: 3, ..q(1, 0, 1, vec![0.5; 4]) };
        assert_eq!(s.file(early.clone()), Filed::Stored);
        s.advance(QKey::acting(0, 2));
        let k = QKey::training(0, 1, 3);
        assert_eq!(s.missing(&k), vec![0], "an acting floor does not drop training values");
        s.advance(QKey::training(0, 2, 4));
        assert_eq!(s.missing(&k), vec![0, 1]);
        assert_eq!(s.file(early), Filed::Stale);
        // And the other way: a training floor does not make acting values stale.
        assert_eq!(s.file(q(1, 0, 2, vec![0.0; 4])), Filed::Stored);
        assert_eq!(s.file(q(1, 0, 1, vec![0.0; 4])), Filed::Stale);
    }

    #[test]
    fn split_training_messages_are_joined_in_row_order() {
        let mut s = QStore::new(Shape::new(&[2, 2], 2), 4);
        let part = |agent: u32, first: u32, rows: u32, v: f32| QValues {
            run_id: "r".into(),
            agent_id: agent,
            kind: QValues::KIND_TRAINING,
            step: 1,
            round: 1,
            batch_size: 4,
            row_offset: first,
            rows,
            n_joint: 4,
            values: vec![v; rows as usize * 4],
            ..Default::default()
        };
        let k = QKey::training(0, 1, 1);
        assert_eq!(s.file(part(0, 2, 2, 2.0)), Filed::Stored);
        assert_eq!(s.file(part(0, 0, 2, 0.0)), Filed::Stored);
        assert_eq!(s.file(part(0, 1, 2, 9.0)), Filed::Duplicate);
        assert!(matches!(s.file(part(1, 3, 2, 0.0)), Filed::Malformed(e) if e.contains("outside the batch")));
        assert_eq!(s.missing(&k), vec![1]);
        let whole = QValues { rows: 0, values: vec![1.0; 16], ..part(1, 0, 4, 1.0) }; // rows = 0: all of it
        assert_eq!(s.file(whole), Filed::Stored);
        let all = s.take_complete(&k).unwrap();
        assert_eq!(all[0].values, [vec![0.0; 8], vec![2.0; 8]].concat());
        assert_eq!(all[1].values.len(), 16);
    }
}
