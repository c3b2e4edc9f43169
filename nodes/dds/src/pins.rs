//! Who may speak for whom in a run: each peer's DDS participant, pinned at the start.
//!
//! Every received sample carries its writer's GID (`MessageInfo::publisher_gid`); its first 12
//! bytes are the writer's participant (the RTPS GUID prefix), which every writer of one node
//! shares (one participant per node, [`crate::dds::DdsNode`]). A node pins a peer's participant
//! the first time it hears from it, and locks the pins once the run's START handshake is over
//! (an agent: the sim's START and every other agent's status heard; the sim: every agent
//! ready). From then on a sample that claims to come from a node (SimState, EpisodeControl:
//! the sim; QValues, AgentAction and an agent's status: agent i; another status: its role and
//! id) but was written by another participant is *foreign*: ignored and counted, so a second
//! process cannot speak for an agent or the sim. Before the lock a second participant claiming an
//! identity already pinned is foreign too (the first one heard wins); after it, an identity
//! never heard is foreign, except the status of a participant already pinned (the sim's status,
//! whose START pinned its participant). A restarted run (`--resume`) starts every node afresh, so each pins
//! its peers again at the new START. Without DDS Security this is trust on first use: a forger
//! that is heard before the real node takes its place (and the real node's messages are then
//! the foreign ones); the keystore's authentication closes that.

use crate::peer::{hex, Participant, PeerId};
use crate::Incoming;
use qvec_msgs::{NodeStatus, Role};
use std::collections::BTreeMap;

/// The node a message claims to come from.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Claim {
    /// SimState and EpisodeControl.
    Sim,
    /// QValues, AgentAction and the status of agent i.
    Agent(u32),
    /// The status of another node of ours.
    Node(Role),
    /// The status of a participant whose role is none of ours.
    Other(String),
}

impl Claim {
    /// Whom a node speaks for (its status, and an agent's data too).
    pub fn of_peer(p: PeerId) -> Claim {
        match p.agent {
            Some(i) => Claim::Agent(i as u32),
            None => Claim::Node(p.role),
        }
    }

    /// Whom a status claims to come from.
    pub fn status(s: &NodeStatus) -> Claim {
        match PeerId::of_status(s) {
            Some(p) => Claim::of_peer(p),
            None => Claim::Other(s.role.clone()),
        }
    }

    /// What `msg` claims; `None` for what claims no one (an undecodable sample).
    pub fn of(msg: &Incoming) -> Option<Claim> {
        Some(match msg {
            Incoming::Sim(_) | Incoming::Control(_) => Claim::Sim,
            Incoming::Q(q) => Claim::Agent(q.agent_id),
            Incoming::Action(a) => Claim::Agent(a.agent_id),
            Incoming::Status(s) => Claim::status(s),
            Incoming::Undecodable { .. } => return None,
        })
    }
}

impl std::fmt::Display for Claim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Claim::Sim => write!(f, "the sim"),
            Claim::Agent(i) => write!(f, "agent {i}"),
            Claim::Node(role) => write!(f, "{role}"),
            Claim::Other(role) => write!(f, "a {role:?} node"),
        }
    }
}

/// Why a sample was not admitted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Foreign {
    pub claimed: Claim,
    pub writer: Participant,
    /// The participant pinned for that identity (none: never heard before the lock).
    pub pinned: Option<Participant>,
}

impl std::fmt::Display for Foreign {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.pinned {
            Some(p) => write!(f, "a sample claiming to be {} from participant {}, but {} is participant {}", self.claimed, hex(&self.writer), self.claimed, hex(p)),
            None => write!(f, "a sample claiming to be {} from participant {}, which was not in the run at its start", self.claimed, hex(&self.writer)),
        }
    }
}

/// The pins of one node.
#[derive(Debug, Default)]
pub struct Pins {
    pinned: BTreeMap<Claim, Participant>,
    locked: bool,
    /// Identities whose samples are taken from any participant (this node's own supervisor
    /// channel: the sim's STOP from a supervisor).
    open: Vec<Claim>,
}

impl Pins {
    pub fn new() -> Self {
        Self::default()
    }

    /// `participant` speaks for `claim` (a node pins itself).
    pub fn pin(&mut self, claim: Claim, participant: Participant) {
        self.pinned.insert(claim, participant);
    }

    /// Samples claiming `claim` are admitted from any participant (never pinned).
    pub fn leave_open(&mut self, claim: Claim) {
        self.open.push(claim);
    }

    /// The START handshake is over: from now on only pinned participants speak.
    pub fn lock(&mut self) {
        self.locked = true;
    }

    pub fn locked(&self) -> bool {
        self.locked
    }

    pub fn pinned(&self, claim: &Claim) -> Option<&Participant> {
        self.pinned.get(claim)
    }

    /// Admit `msg` written by participant `writer`, pinning it first if its identity is new and
    /// the pins are not locked.
    pub fn admit(&mut self, msg: &Incoming, writer: Participant) -> Result<(), Foreign> {
        let Some(claimed) = Claim::of(msg) else { return Ok(()) };
        if self.open.contains(&claimed) {
            return Ok(());
        }
        match self.pinned.get(&claimed) {
            Some(p) if *p == writer => Ok(()),
            Some(p) => Err(Foreign { claimed, writer, pinned: Some(*p) }),
            // The status of a participant already in the run, in a role not yet heard (the
            // sim's own status after its START): that participant speaks for it.
            None if self.locked && matches!(claimed, Claim::Node(..)) && self.pinned.values().any(|p| *p == writer) => {
                self.pinned.insert(claimed, writer);
                Ok(())
            }
            None if self.locked => Err(Foreign { claimed, writer, pinned: None }),
            None => {
                self.pinned.insert(claimed, writer);
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qvec_msgs::{AgentAction, NodeStatus, QValues, SimState};

    const REAL: Participant = [1; 12];
    const SIM: Participant = [2; 12];
    const ROGUE: Participant = [9; 12];

    fn q(agent: u32) -> Incoming {
        Incoming::Q(QValues { agent_id: agent, ..Default::default() })
    }

    #[test]
    fn the_first_participant_heard_speaks_for_an_identity_and_no_one_else() {
        let mut pins = Pins::new();
        let status = Incoming::Status(NodeStatus { role: "agent".into(), agent_id: 0, ..Default::default() });
        assert_eq!(pins.admit(&status, REAL), Ok(()));
        assert_eq!(pins.admit(&Incoming::Sim(SimState::default()), SIM), Ok(()));
        // Agent 0's status pinned its Q-values and actions too.
        assert_eq!(pins.admit(&q(0), REAL), Ok(()));
        let e = pins.admit(&Incoming::Action(AgentAction { agent_id: 0, ..Default::default() }), ROGUE).unwrap_err();
        assert_eq!(e, Foreign { claimed: Claim::Agent(0), writer: ROGUE, pinned: Some(REAL) });
        assert!(e.to_string().contains("claiming to be agent 0 from participant 0909"), "{e}");
        assert!(pins.admit(&Incoming::Control(Default::default()), ROGUE).is_err(), "a second sim");
        // Before the lock a new identity is pinned; after it, it is foreign.
        assert_eq!(pins.admit(&q(1), [3; 12]), Ok(()));
        pins.lock();
        let e = pins.admit(&q(2), ROGUE).unwrap_err();
        assert_eq!(e.pinned, None);
        assert!(e.to_string().contains("not in the run at its start"), "{e}");
        assert_eq!(pins.admit(&q(1), [3; 12]), Ok(()));
        // After the lock the sim's participant may still announce its status; no one else.
        let sim_status = Incoming::Status(NodeStatus { role: "mock_sim".into(), agent_id: -1, ..Default::default() });
        assert!(pins.admit(&sim_status, ROGUE).is_err());
        assert_eq!(pins.admit(&sim_status, SIM), Ok(()));
        assert!(pins.admit(&q(3), SIM).is_err(), "a known participant claiming a new agent");
        // An undecodable sample claims no one (it is rejected elsewhere).
        assert_eq!(pins.admit(&Incoming::Undecodable { topic: "t".into(), error: "e".into() }, ROGUE), Ok(()));
    }

    #[test]
    fn an_open_identity_is_taken_from_anyone() {
        let mut pins = Pins::new();
        pins.leave_open(Claim::Sim);
        pins.lock();
        assert_eq!(pins.admit(&Incoming::Control(Default::default()), ROGUE), Ok(()));
        assert!(pins.admit(&q(0), ROGUE).is_err());
    }
}
