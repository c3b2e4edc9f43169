//! The joint action space: n agents, agent i with k_i actions.
//!
//! Joint actions are numbered row-major with agent 0 most significant, so for two agents with
//! k = (2, 2) the order is (0,0), (0,1), (1,0), (1,1). A Q-vector is then n tables of
//! `len()` numbers in this order; every network output, message and table uses it.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JointSpace {
    sizes: Vec<usize>,
    strides: Vec<usize>,
    len: usize,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SpaceError {
    #[error("a joint action space needs at least 2 agents, got {0}")]
    TooFewAgents(usize),
    #[error("agent {agent} has {size} actions; every agent needs at least 1")]
    EmptyAgent { agent: usize, size: usize },
    #[error("joint action space too large: product of action counts {sizes:?} overflows")]
    TooLarge { sizes: Vec<usize> },
}

impl JointSpace {
    pub fn new(sizes: &[usize]) -> Result<Self, SpaceError> {
        if sizes.len() < 2 {
            return Err(SpaceError::TooFewAgents(sizes.len()));
        }
        if let Some((agent, &size)) = sizes.iter().enumerate().find(|(_, &k)| k == 0) {
            return Err(SpaceError::EmptyAgent { agent, size });
        }
        let mut strides = vec![1; sizes.len()];
        let mut len: usize = 1;
        for i in (0..sizes.len()).rev() {
            strides[i] = len;
            len = len
                .checked_mul(sizes[i])
                .ok_or_else(|| SpaceError::TooLarge { sizes: sizes.to_vec() })?;
        }
        Ok(Self { sizes: sizes.to_vec(), strides, len })
    }

    /// One agent's own `k` actions: the space an independent learner's networks are over (a
    /// game needs at least two agents; this is not a game).
    pub fn own(k: usize) -> Result<Self, SpaceError> {
        if k == 0 {
            return Err(SpaceError::EmptyAgent { agent: 0, size: 0 });
        }
        Ok(Self { sizes: vec![k], strides: vec![1], len: k })
    }

    pub fn n_agents(&self) -> usize {
        self.sizes.len()
    }
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    /// Number of joint actions, prod_i k_i.
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    pub fn stride(&self, agent: usize) -> usize {
        self.strides[agent]
    }

    /// Agent `agent`'s component of joint action `joint`.
    pub fn component(&self, joint: usize, agent: usize) -> usize {
        (joint / self.strides[agent]) % self.sizes[agent]
    }

    pub fn decode(&self, joint: usize) -> Vec<usize> {
        (0..self.n_agents()).map(|i| self.component(joint, i)).collect()
    }

    /// Index of a joint action; `None` if a component is out of range or the length is wrong.
    pub fn encode(&self, actions: &[usize]) -> Option<usize> {
        if actions.len() != self.n_agents() {
            return None;
        }
        let mut idx = 0;
        for (i, &a) in actions.iter().enumerate() {
            if a >= self.sizes[i] {
                return None;
            }
            idx += a * self.strides[i];
        }
        Some(idx)
    }

    /// `joint` with agent `agent`'s component replaced by `action`.
    pub fn with_component(&self, joint: usize, agent: usize, action: usize) -> usize {
        joint - self.component(joint, agent) * self.strides[agent] + action * self.strides[agent]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_round_trip() {
        let s = JointSpace::new(&[2, 3, 4]).unwrap();
        assert_eq!(s.len(), 24);
        for j in 0..s.len() {
            assert_eq!(s.encode(&s.decode(j)), Some(j));
        }
        assert_eq!(s.decode(0), vec![0, 0, 0]);
        assert_eq!(s.decode(23), vec![1, 2, 3]);
        assert_eq!(s.with_component(s.encode(&[1, 2, 3]).unwrap(), 1, 0), s.encode(&[1, 0, 3]).unwrap());
        assert_eq!(s.encode(&[2, 0, 0]), None);
        assert_eq!(s.encode(&[0, 0]), None);
    }

    #[test]
    fn rejects_bad_spaces() {
        assert_eq!(JointSpace::new(&[4]), Err(SpaceError::TooFewAgents(1)));
        assert_eq!(JointSpace::new(&[4, 0]), Err(SpaceError::EmptyAgent { agent: 1, size: 0 }));
    }
}
