//! The run's vocabulary on the wire, each word from one table: which role a node plays
//! (`NodeStatus.role`), why it stopped (`NodeStatus.reason`, `EpisodeControl.reason`), and what
//! kind of choice an operator made (`AgentAction.outcome`). The messages carry them as the
//! strings below (ROS 2 tools show them as they are); code compares the enums.

use std::fmt;

/// A node's role in a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    Agent,
    /// The matrix-game sim.
    MockSim,
    /// The MuJoCo sim.
    SimBridge,
    Recorder,
    Replay,
}

impl Role {
    pub const ALL: [Role; 5] = [Role::Agent, Role::MockSim, Role::SimBridge, Role::Recorder, Role::Replay];

    /// As `NodeStatus.role` carries it.
    pub fn wire(self) -> &'static str {
        match self {
            Role::Agent => "agent",
            Role::MockSim => "mock_sim",
            Role::SimBridge => "sim_bridge",
            Role::Recorder => "recorder",
            Role::Replay => "replay",
        }
    }

    /// The role a status names; `None` for a participant that is none of ours (another DDS
    /// application on the domain).
    pub fn from_wire(s: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.wire() == s)
    }

    /// Either sim (the one that drives the run).
    pub fn is_sim(self) -> bool {
        matches!(self, Role::MockSim | Role::SimBridge)
    }

    /// The node name of this role (`agent_<i>` for agent i): its ROS 2 node name, its log
    /// prefix and its default enclave's last part.
    pub fn node_name(self, agent_id: Option<usize>) -> String {
        match (self, agent_id) {
            (Role::Agent, Some(i)) => format!("agent_{i}"),
            (r, _) => r.wire().to_string(),
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.wire())
    }
}

/// Why a node stopped (or the sim stopped the run).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The run played its last episode.
    Finished,
    /// SIGINT or SIGTERM: the user stopped the run; `--resume` continues it.
    Interrupted,
    /// Anything else: the error, in words.
    Failed(String),
}

impl StopReason {
    const FINISHED: &'static str = "finished";
    const INTERRUPTED: &'static str = "interrupted by signal";

    /// As the `reason` fields carry it.
    pub fn wire(&self) -> String {
        match self {
            StopReason::Finished => Self::FINISHED.into(),
            StopReason::Interrupted => Self::INTERRUPTED.into(),
            StopReason::Failed(e) => e.clone(),
        }
    }

    /// The reason a `reason` field gives (an empty one: not stopped, `None`).
    pub fn from_wire(s: &str) -> Option<StopReason> {
        match s {
            "" => None,
            Self::FINISHED => Some(StopReason::Finished),
            Self::INTERRUPTED => Some(StopReason::Interrupted),
            e => Some(StopReason::Failed(e.to_string())),
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.wire())
    }
}

/// What kind of choice the operator made at a step (`AgentAction.outcome`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OutcomeKind {
    /// Exactly one optimal choice.
    Unique,
    /// Several optimal choices; one was drawn with the shared tie-break.
    Tie,
    /// Nash only: no pure equilibrium; the least-maximum-regret fallback.
    NoPureNash,
    /// A distribution operator (correlated or mixed equilibrium) sampled a joint action from a
    /// distribution of several.
    Mixed,
}

impl OutcomeKind {
    pub const ALL: [OutcomeKind; 4] = [OutcomeKind::Unique, OutcomeKind::Tie, OutcomeKind::NoPureNash, OutcomeKind::Mixed];

    pub fn wire(self) -> &'static str {
        match self {
            OutcomeKind::Unique => "unique",
            OutcomeKind::Tie => "tie",
            OutcomeKind::NoPureNash => "no_pure_nash",
            OutcomeKind::Mixed => "mixed",
        }
    }

    /// The kind an `outcome` field names, in this table's spelling or the one bags recorded
    /// before it (`Unique`, `Tie`, `NoPureNash`).
    pub fn from_wire(s: &str) -> Option<OutcomeKind> {
        OutcomeKind::ALL.into_iter().find(|k| k.wire() == s || format!("{k:?}") == s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_word_reads_back() {
        for r in Role::ALL {
            assert_eq!(Role::from_wire(r.wire()), Some(r));
        }
        assert_eq!(Role::from_wire("peer"), None);
        assert_eq!(Role::Agent.node_name(Some(2)), "agent_2");
        for s in [StopReason::Finished, StopReason::Interrupted, StopReason::Failed("agent 1 timed out".into())] {
            assert_eq!(StopReason::from_wire(&s.wire()), Some(s));
        }
        assert_eq!(StopReason::from_wire(""), None);
        for k in OutcomeKind::ALL {
            assert_eq!(OutcomeKind::from_wire(k.wire()), Some(k));
            assert_eq!(OutcomeKind::from_wire(&format!("{k:?}")), Some(k));
        }
    }
}
