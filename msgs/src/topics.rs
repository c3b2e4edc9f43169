//! The topics of a run, defined once: names, message types and QoS (Reliable, KeepLast(depth),
//! Volatile, or Transient Local for the latched ones). The DDS nodes build their QoS from this
//! table, the recorder subscribes to it, and the bag writes rosbag2's QoS record from it.
//!
//! Two groups: the run's own protocol, under the run's namespace, and the standard robot topics
//! the MuJoCo bridge publishes beside it for ROS tools (RViz, Foxglove, `ros2 bag`), under the
//! global names those tools look for, with the QoS of `robot_state_publisher` and tf2's
//! broadcasters.

use crate::{AgentAction, EpisodeControl, JointState, NodeStatus, QValues, RosMessage, RosString, SimState, TFMessage};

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
    /// sensor_msgs/JointState of every arm joint and finger, per state.
    JointStates,
    /// tf2_msgs/TFMessage: every moving frame's pose in its parent's, per state.
    Tf,
    /// tf2_msgs/TFMessage: the fixed frames, once (latched).
    TfStatic,
    /// std_msgs/String: the scene's URDF, once (latched).
    RobotDescription,
}

/// A topic's QoS beyond what every topic shares (Reliable, KeepLast).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub depth: usize,
    /// Transient Local: a reader that joins late still gets the last `depth` samples (ROS's
    /// "latched" topics, as `/tf_static` and `/robot_description` are).
    pub latched: bool,
}

impl Qos {
    pub fn volatile(depth: usize) -> Qos {
        Qos { depth, latched: false }
    }
}

/// The DDS topic name of the fully qualified ROS 2 topic `full_name` (ROS 2's mapping: "rt" + the
/// name, so "/qvec/q_values" is "rt/qvec/q_values").
pub fn dds_topic_name(full_name: &str) -> String {
    format!("rt{full_name}")
}

impl Topic {
    /// The run's protocol, under its namespace.
    pub const RUN: [Topic; 5] = [Topic::SimState, Topic::AgentAction, Topic::QValues, Topic::EpisodeControl, Topic::NodeStatus];
    /// The standard robot topics (global names), published by a sim with a robot model.
    pub const ROBOT: [Topic; 4] = [Topic::JointStates, Topic::Tf, Topic::TfStatic, Topic::RobotDescription];
    pub const ALL: [Topic; 9] = [
        Topic::SimState,
        Topic::AgentAction,
        Topic::QValues,
        Topic::EpisodeControl,
        Topic::NodeStatus,
        Topic::JointStates,
        Topic::Tf,
        Topic::TfStatic,
        Topic::RobotDescription,
    ];

    /// Base name under the run's namespace.
    pub fn base_name(self) -> &'static str {
        match self {
            Topic::SimState => "sim_state",
            Topic::AgentAction => "agent_action",
            Topic::QValues => "q_values",
            Topic::EpisodeControl => "episode_control",
            Topic::NodeStatus => "node_status",
            Topic::JointStates => "joint_states",
            Topic::Tf => "tf",
            Topic::TfStatic => "tf_static",
            Topic::RobotDescription => "robot_description",
        }
    }

    /// A standard robot topic: its name is global ("/tf"), whatever the run's namespace.
    pub fn is_robot(self) -> bool {
        Topic::ROBOT.contains(&self)
    }

    /// ROS 2 type name, "pkg/msg/Type".
    pub fn ros_type(self) -> String {
        match self {
            Topic::SimState => SimState::ros_name(),
            Topic::AgentAction => AgentAction::ros_name(),
            Topic::QValues => QValues::ros_name(),
            Topic::EpisodeControl => EpisodeControl::ros_name(),
            Topic::NodeStatus => NodeStatus::ros_name(),
            Topic::JointStates => JointState::ros_name(),
            Topic::Tf | Topic::TfStatic => TFMessage::ros_name(),
            Topic::RobotDescription => RosString::ros_name(),
        }
    }

    /// Fully qualified ROS 2 topic name under `namespace`, e.g. "/qvec/q_values"; the robot
    /// topics' global names ("/tf") under any.
    pub fn full_name(self, namespace: &str) -> String {
        if self.is_robot() {
            return format!("/{}", self.base_name());
        }
        format!("{}/{}", namespace.trim_end_matches('/'), self.base_name())
    }

    /// The DDS topic name under `namespace` ([`dds_topic_name`]).
    pub fn dds_name(self, namespace: &str) -> String {
        dds_topic_name(&self.full_name(namespace))
    }

    /// The namespace a node creates this topic's writer and reader in ("/" for the robot topics).
    pub fn namespace<'a>(self, run_namespace: &'a str) -> &'a str {
        if self.is_robot() {
            "/"
        } else {
            run_namespace
        }
    }

    /// The topic whose full name under some namespace ends with this topic's base name.
    pub fn of_name(name: &str) -> Option<Topic> {
        let base = name.rsplit('/').next()?;
        Topic::ALL.into_iter().find(|t| t.base_name() == base)
    }

    /// History depth (KeepLast): deep enough that a reader that takes at once never loses a
    /// sample of a lock-step run (per step: 1 sim state, n actions, n acting Q-value messages
    /// and each agent's training Q-values in ~1 KB parts).
    pub fn depth(self) -> usize {
        match self {
            // Four arms, batch 64: 256 joint actions, one batch row per part, 64 parts per
            // agent and update (an agent refuses a run whose exchange would not fit).
            Topic::QValues => 512,
            Topic::AgentAction => 32,
            Topic::SimState => 16,
            Topic::EpisodeControl => 16,
            Topic::NodeStatus => 32,
            // A reader that takes at once gets every state's joints and frames (as SimState).
            Topic::JointStates | Topic::Tf => 16,
            // One message for the whole run (tf2's StaticTransformBroadcaster and
            // robot_state_publisher keep the last one).
            Topic::TfStatic | Topic::RobotDescription => 1,
        }
    }

    pub fn qos(self) -> Qos {
        Qos { depth: self.depth(), latched: matches!(self, Topic::TfStatic | Topic::RobotDescription) }
    }
}

/// rosbag2's `offered_qos_profiles` YAML for a Reliable, KeepLast(depth) writer, Volatile or
/// Transient Local (rosbag2's durability 2 and 1).
pub fn qos_yaml(qos: Qos) -> String {
    let Qos { depth, latched } = qos;
    let durability = if latched { 1 } else { 2 };
    format!(
        "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  \
         lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    \
         nsec: 854775807\n  avoid_ros_namespace_conventions: false"
    )
}

/// The depth back out of [`qos_yaml`] (replay republishes with the recorded depth).
pub fn qos_depth(yaml: &str) -> Option<usize> {
    yaml.lines().find_map(|l| l.trim().strip_prefix("depth:").and_then(|d| d.trim().parse().ok()))
}
