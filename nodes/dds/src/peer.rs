//! Who is who in a run: a peer's identity (its role and, for an agent, its index) and a DDS
//! participant (the GUID prefix every writer of one node shares), the two things the pins
//! ([`crate::pins`]) tie together.

use qvec_msgs::{NodeStatus, Role};

/// A peer of this node in its run: its role and, for an agent, its index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PeerId {
    pub role: Role,
    pub agent: Option<usize>,
}

impl PeerId {
    pub fn agent(i: usize) -> Self {
        Self { role: Role::Agent, agent: Some(i) }
    }
    pub fn node(role: Role) -> Self {
        Self { role, agent: None }
    }
    /// The peer a status describes; `None` for a role that is not one of ours.
    pub fn of_status(s: &NodeStatus) -> Option<Self> {
        let role = Role::from_wire(&s.role)?;
        Some(Self { role, agent: (role == Role::Agent && s.agent_id >= 0).then_some(s.agent_id as usize) })
    }
}

impl std::fmt::Display for PeerId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.agent {
            Some(i) => write!(f, "agent {i}"),
            None => write!(f, "{}", self.role),
        }
    }
}

/// A DDS participant: the GUID prefix of its writers.
pub type Participant = [u8; 12];

/// The participant of a writer GID (ros2-client's `Gid`, 16 or 24 bytes, GUID first).
pub fn participant_of(gid: &[u8]) -> Participant {
    let mut p = [0u8; 12];
    let n = gid.len().min(12);
    p[..n].copy_from_slice(&gid[..n]);
    p
}

/// Hex digits of a participant, as in logs.
pub fn hex(p: &Participant) -> String {
    p.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_participant_is_the_guid_prefix() {
        let gid: Vec<u8> = (0u8..16).collect();
        assert_eq!(participant_of(&gid), [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]);
        assert_eq!(hex(&participant_of(&gid)), "000102030405060708090a0b");
    }
}
