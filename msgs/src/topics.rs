//! The topics of a run, defined once: names under the run's namespace, message types and the
//! history depth of their Reliable, KeepLast, Volatile QoS. The DDS nodes build their QoS from
//! this table, the recorder subscribes to it, and the bag writes rosbag2's QoS record from it.

use crate::{AgentAction, EpisodeControl, NodeStatus, QValues, RosMessage, SimState};

/// Namespace of every topic unless a node is given another.
pub const DEFAULT_NAMESPACE: &str = "/qvec";

/// The topics of a run, relative to its namespace.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Topic {
    SimState,
    AgentAction,
    QValues,
    EpisodeControl,
    NodeStatus,
}

impl Topic {
    pub const ALL: [Topic; 5] = [Topic::SimState, Topic::AgentAction, Topic::QValues, Topic::EpisodeControl, Topic::NodeStatus];

    /// Base name under the run's namespace.
    pub fn base_name(self) -> &'static str {
        match self {
            Topic::SimState => "sim_state",
            Topic::AgentAction => "agent_action",
            Topic::QValues => "q_values",
            Topic::EpisodeControl => "episode_control",
            Topic::NodeStatus => "node_status",
        }
    }

    /// ROS 2 type name, "pkg/msg/Type".
    pub fn ros_type(self) -> String {
        match self {
            Topic::SimState => SimState::ros_name(),
            Topic::AgentAction => AgentAction::ros_name(),
            Topic::QValues => QValues::ros_name(),
            Topic::EpisodeControl => EpisodeControl::ros_name(),
            Topic::NodeStatus => NodeStatus::ros_name(),
        }
    }

    /// Fully qualified ROS 2 topic name under `namespace`, e.g. "/qvec/q_values".
    pub fn full_name(self, namespace: &str) -> String {
        format!("{}/{}", namespace.trim_end_matches('/'), self.base_name())
    }

    /// The topic whose full name under some namespace ends with this topic's base name.
    pub fn of_name(name: &str) -> Option<Topic> {
        let base = name.rsplit('/').next()?;
        Topic::ALL.into_iter().find(|t| t.base_name() == base)
    }

    /// History depth (KeepLast): deep enough that a reader that takes at once never loses a
    /// sample of a lock-step run (per step: 1 sim state, n actions, n acting and n training
    /// Q-value messages).
    pub fn depth(self) -> usize {
        match self {
            Topic::QValues => 64,
            Topic::AgentAction => 32,
            Topic::SimState => 16,
            Topic::EpisodeControl => 16,
            Topic::NodeStatus => 32,
        }
    }
}

/// rosbag2's `offered_qos_profiles` YAML for a Reliable, KeepLast(depth), Volatile writer.
pub fn qos_yaml(depth: usize) -> String {
    format!(
        "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  \
         lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    \
         nsec: 854775807\n  avoid_ros_namespace_conventions: false"
    )
}

/// The depth back out of [`qos_yaml`] (replay republishes with the recorded depth).
pub fn qos_depth(yaml: &str) -> Option<usize> {
    yaml.lines().find_map(|l| l.trim().strip_prefix("depth:").and_then(|d| d.trim().parse().ok()))
}
