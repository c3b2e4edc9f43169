//! The replay buffer (stored column-wise, overwritten oldest first) and the training batch
//! whose indices every agent draws alike.

use crate::draw::{DrawKey, Purpose};

/// One experience, as every agent stores it (with its own reward).
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub state: Vec<f32>,
    /// The action taken, in the space the networks are over ([`crate::dqn::Agent::q_space`]): the joint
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

    pub(crate) fn gather_rows(src: &[f32], d: usize, idx: &[usize]) -> Vec<f32> {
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

