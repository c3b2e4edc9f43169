//! Message types of qvec-arms: Rust mirrors of the ROS 2 interface package `qvec_msgs` in
//! `msg/*.msg` (and of the standard types they use), serialised as CDR through serde.
//!
//! Field order in each struct is the field order of its `.msg` file: that is what CDR encodes.
//! Constants of a `.msg` file are associated constants here and take no space on the wire.
//!
//! [`RosMessage`] gives each type's ROS 2 name (`qvec_msgs/msg/QValues`), its `.msg` text and its
//! dependencies; [`ros2msg_schema`] builds the self-contained `ros2msg` schema text that rosbag2's
//! MCAP storage writes (the type's definition, then each dependency after a `=====` line and
//! `MSG: pkg/Type`), and [`ALL_TYPES`] lists every type a run publishes. [`cdr`] is the wire
//! codec and [`topics`] the run's topic table (names, types, QoS depth), both without DDS.
//! [`discovery`] and [`security`] resolve ROS 2's discovery and DDS Security variables without
//! DDS, so that the launcher and every node agree; [`vocab`] holds the run's words on the wire
//! (roles, stop reasons, outcome kinds).

use serde::{Deserialize, Serialize};

pub mod cdr;
pub mod discovery;
pub mod security;
pub mod topics;
pub mod vocab;
pub use cdr::{cdr_decode, cdr_encode, CdrError, CDR_LE_HEADER};
pub use topics::{Topic, DEFAULT_NAMESPACE};
pub use vocab::{OutcomeKind, Role, StopReason};

/// A message type with a ROS 2 definition.
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> + Clone + Send + Sync + 'static {
    /// ROS 2 package, e.g. "qvec_msgs".
    const PACKAGE: &'static str;
    /// Type name within the package, e.g. "QValues".
    const NAME: &'static str;
    /// The `.msg` definition text.
    const MSG_TEXT: &'static str;
    /// Direct dependencies as "pkg/msg/Type".
    const DEPENDENCIES: &'static [&'static str];

    /// "pkg/msg/Type".
    fn ros_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }
    /// The DDS type name ros2 uses on the wire: "pkg::msg::dds_::Type_".
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }
    /// Decodes recorded CDR bytes (a bag's): [`cdr_decode`], or for a type that gained a field,
    /// its older layouts too.
    fn decode_recorded(data: &[u8]) -> Result<Self, CdrError> {
        cdr_decode(data)
    }
}

/// Definition of one message type, for tools that handle types by name (the recorder).
#[derive(Clone, Copy, Debug)]
pub struct TypeInfo {
    /// "pkg/msg/Type".
    pub ros_name: &'static str,
    pub msg_text: &'static str,
    pub dependencies: &'static [&'static str],
}

macro_rules! ros_message {
    ($ty:ty, $pkg:literal, $name:literal, $file:literal, [$($dep:literal),*]) => {
        impl RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const MSG_TEXT: &'static str = include_str!($file);
            const DEPENDENCIES: &'static [&'static str] = &[$($dep),*];
        }
    };
    ($ty:ty, $pkg:literal, $name:literal, $file:literal, [$($dep:literal),*], decode_recorded = $decode:path) => {
        impl RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const MSG_TEXT: &'static str = include_str!($file);
            const DEPENDENCIES: &'static [&'static str] = &[$($dep),*];
            fn decode_recorded(data: &[u8]) -> Result<Self, CdrError> {
                $decode(data)
            }
        }
    };
}

// ---------------------------------------------------------------------------------------------
// Standard types

/// builtin_interfaces/msg/Time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The current wall-clock time.
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self { sec: d.as_secs() as i32, nanosec: d.subsec_nanos() }
    }
    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// std_msgs/msg/Header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn now() -> Self {
        Self { stamp: Time::now(), frame_id: String::new() }
    }
}

/// sensor_msgs/msg/JointState.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// std_msgs/msg/String (the robot model's URDF on `/robot_description`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RosString {
    pub data: String,
}

/// geometry_msgs/msg/Vector3.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// geometry_msgs/msg/Quaternion (x, y, z, w; the identity is w = 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// geometry_msgs/msg/Transform: child frame in its parent's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// geometry_msgs/msg/TransformStamped: `header.frame_id` is the parent frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// tf2_msgs/msg/TFMessage: what `/tf` and `/tf_static` carry.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

ros_message!(Time, "builtin_interfaces", "Time", "../std/builtin_interfaces__Time.msg", []);
ros_message!(Header, "std_msgs", "Header", "../std/std_msgs__Header.msg", ["builtin_interfaces/msg/Time"]);
ros_message!(JointState, "sensor_msgs", "JointState", "../std/sensor_msgs__JointState.msg", ["std_msgs/msg/Header"]);
ros_message!(RosString, "std_msgs", "String", "../std/std_msgs__String.msg", []);
ros_message!(Vector3, "geometry_msgs", "Vector3", "../std/geometry_msgs__Vector3.msg", []);
ros_message!(Quaternion, "geometry_msgs", "Quaternion", "../std/geometry_msgs__Quaternion.msg", []);
ros_message!(Transform, "geometry_msgs", "Transform", "../std/geometry_msgs__Transform.msg", ["geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion"]);
ros_message!(TransformStamped, "geometry_msgs", "TransformStamped", "../std/geometry_msgs__TransformStamped.msg", ["std_msgs/msg/Header", "geometry_msgs/msg/Transform"]);
ros_message!(TFMessage, "tf2_msgs", "TFMessage", "../std/tf2_msgs__TFMessage.msg", ["geometry_msgs/msg/TransformStamped"]);

// ---------------------------------------------------------------------------------------------
// qvec_msgs

/// qvec_msgs/msg/AgentAction: one agent's component of the joint action.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentAction {
    pub header: Header,
    pub run_id: String,
    pub agent_id: u32,
    pub episode: u64,
    pub step: u64,
    pub action: u32,
    pub action_label: String,
    pub joint_index: u64,
    pub joint_actions: Vec<u32>,
    pub explored: bool,
    pub epsilon: f64,
    pub outcome: String,
    /// NashConv of the choice on the exchanged Q-values (NaN: none computed).
    pub nash_conv: f64,
}

/// AgentAction as recorded before `nash_conv` was its last field.
#[derive(Deserialize)]
struct AgentActionWithoutNashConv {
    header: Header,
    run_id: String,
    agent_id: u32,
    episode: u64,
    step: u64,
    action: u32,
    action_label: String,
    joint_index: u64,
    joint_actions: Vec<u32>,
    explored: bool,
    epsilon: f64,
    outcome: String,
}

impl AgentAction {
    /// Decodes recorded CDR bytes: the message as defined now, else as recorded before its last
    /// field (`nash_conv`, then NaN) when that older layout spans the whole message (its CDR
    /// padding aside), so a damaged message is never taken for an old one.
    fn from_recorded(data: &[u8]) -> Result<AgentAction, CdrError> {
        let now = cdr_decode::<AgentAction>(data);
        if now.is_ok() {
            return now;
        }
        match cdr::cdr_decode_counted::<AgentActionWithoutNashConv>(data) {
            Ok((o, used)) if data.len() - 4 - used < 4 => Ok(AgentAction {
                header: o.header,
                run_id: o.run_id,
                agent_id: o.agent_id,
                episode: o.episode,
                step: o.step,
                action: o.action,
                action_label: o.action_label,
                joint_index: o.joint_index,
                joint_actions: o.joint_actions,
                explored: o.explored,
                epsilon: o.epsilon,
                outcome: o.outcome,
                nash_conv: f64::NAN,
            }),
            _ => now,
        }
    }
}

/// qvec_msgs/msg/SimState: s_t and the result of the step that led to it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    pub header: Header,
    pub run_id: String,
    pub episode: u64,
    pub step: u64,
    pub joint_state: JointState,
    pub observation: Vec<f32>,
    pub applied_actions: Vec<u32>,
    pub applied_joint_index: u64,
    pub rewards: Vec<f32>,
    pub reward_term_names: Vec<String>,
    pub reward_terms: Vec<f32>,
    pub done: bool,
    pub terminal: bool,
    pub truncated: bool,
    pub diagnostic_names: Vec<String>,
    pub diagnostics: Vec<f64>,
}

/// qvec_msgs/msg/QValues: one agent's Q-values over the joint action space.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct QValues {
    pub header: Header,
    pub run_id: String,
    pub agent_id: u32,
    pub episode: u64,
    pub step: u64,
    pub round: u64,
    pub kind: u8,
    pub batch_digest: u64,
    pub batch_size: u32,
    pub row_offset: u32,
    pub rows: u32,
    pub n_joint: u32,
    pub values: Vec<f32>,
}

impl QValues {
    pub const KIND_ACTING: u8 = 0;
    pub const KIND_TRAINING: u8 = 1;

    /// Agent `agent_id`'s acting Q-values at (`episode`, `step`) of run `run_id`: one row of
    /// `values.len()` joint actions.
    pub fn acting(run_id: &str, agent_id: u32, episode: u64, step: u64, values: Vec<f32>) -> Self {
        QValues {
            header: Header::now(),
            run_id: run_id.to_string(),
            agent_id,
            episode,
            step,
            kind: Self::KIND_ACTING,
            batch_size: 1,
            rows: 1,
            n_joint: values.len() as u32,
            values,
            ..Default::default()
        }
    }

    /// The rows this message holds: (first row, number of rows).
    pub fn row_range(&self) -> (usize, usize) {
        if self.rows == 0 {
            (0, self.batch_size as usize)
        } else {
            (self.row_offset as usize, self.rows as usize)
        }
    }
}

/// qvec_msgs/msg/EpisodeControl: START / RESET / STOP.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeControl {
    pub header: Header,
    pub run_id: String,
    pub command: u8,
    pub episode: u64,
    pub episodes: u64,
    pub reason: String,
    pub env_name: String,
    pub action_sizes: Vec<u32>,
    pub state_dim: u32,
    pub horizon: u64,
    pub spec_json: String,
}

impl EpisodeControl {
    pub const START: u8 = 0;
    pub const RESET: u8 = 1;
    pub const STOP: u8 = 2;
}

/// qvec_msgs/msg/NodeStatus: heartbeat, state, counters, reason.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    pub header: Header,
    pub run_id: String,
    pub node_name: String,
    pub role: String,
    pub agent_id: i32,
    pub state: u8,
    pub episode: u64,
    pub step: u64,
    pub steps_total: u64,
    pub updates: u64,
    pub other_run_ignored: u64,
    pub stale_ignored: u64,
    pub duplicates_ignored: u64,
    pub malformed_rejected: u64,
    pub config_digest: String,
    pub reason: String,
}

impl NodeStatus {
    pub const STATE_STARTING: u8 = 0;
    pub const STATE_WAITING: u8 = 1;
    pub const STATE_READY: u8 = 2;
    pub const STATE_RUNNING: u8 = 3;
    pub const STATE_STOPPED: u8 = 4;
    pub const STATE_ERROR: u8 = 5;

    pub fn state_name(state: u8) -> &'static str {
        match state {
            Self::STATE_STARTING => "starting",
            Self::STATE_WAITING => "waiting",
            Self::STATE_READY => "ready",
            Self::STATE_RUNNING => "running",
            Self::STATE_STOPPED => "stopped",
            Self::STATE_ERROR => "error",
            _ => "unknown",
        }
    }
}

ros_message!(AgentAction, "qvec_msgs", "AgentAction", "../msg/AgentAction.msg", ["std_msgs/msg/Header"], decode_recorded = AgentAction::from_recorded);
ros_message!(SimState, "qvec_msgs", "SimState", "../msg/SimState.msg", ["std_msgs/msg/Header", "sensor_msgs/msg/JointState"]);
ros_message!(QValues, "qvec_msgs", "QValues", "../msg/QValues.msg", ["std_msgs/msg/Header"]);
ros_message!(EpisodeControl, "qvec_msgs", "EpisodeControl", "../msg/EpisodeControl.msg", ["std_msgs/msg/Header"]);
ros_message!(NodeStatus, "qvec_msgs", "NodeStatus", "../msg/NodeStatus.msg", ["std_msgs/msg/Header"]);

fn info<T: RosMessage>(ros_name: &'static str) -> TypeInfo {
    debug_assert_eq!(ros_name, T::ros_name());
    TypeInfo { ros_name, msg_text: T::MSG_TEXT, dependencies: T::DEPENDENCIES }
}

/// Every message type known here (qvec_msgs and the standard types they depend on).
pub fn all_types() -> Vec<TypeInfo> {
    vec![
        info::<AgentAction>("qvec_msgs/msg/AgentAction"),
        info::<SimState>("qvec_msgs/msg/SimState"),
        info::<QValues>("qvec_msgs/msg/QValues"),
        info::<EpisodeControl>("qvec_msgs/msg/EpisodeControl"),
        info::<NodeStatus>("qvec_msgs/msg/NodeStatus"),
        info::<Time>("builtin_interfaces/msg/Time"),
        info::<Header>("std_msgs/msg/Header"),
        info::<JointState>("sensor_msgs/msg/JointState"),
        info::<RosString>("std_msgs/msg/String"),
        info::<Vector3>("geometry_msgs/msg/Vector3"),
        info::<Quaternion>("geometry_msgs/msg/Quaternion"),
        info::<Transform>("geometry_msgs/msg/Transform"),
        info::<TransformStamped>("geometry_msgs/msg/TransformStamped"),
        info::<TFMessage>("tf2_msgs/msg/TFMessage"),
    ]
}

/// The ROS 2 names of the types a run publishes (the qvec_msgs ones).
pub const ALL_TYPES: &[&str] = &[
    "qvec_msgs/msg/AgentAction",
    "qvec_msgs/msg/SimState",
    "qvec_msgs/msg/QValues",
    "qvec_msgs/msg/EpisodeControl",
    "qvec_msgs/msg/NodeStatus",
];

/// Looks a type up by "pkg/msg/Type" (also accepts "pkg/Type").
pub fn type_info(name: &str) -> Option<TypeInfo> {
    let full = match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    };
    all_types().into_iter().find(|t| t.ros_name == full)
}

/// The self-contained `ros2msg` schema of a type, as rosbag2 writes it into MCAP: the type's own
/// definition, then every transitive dependency (depth-first, each once) after a line of 80 `=`
/// and a line `MSG: pkg/Type`.
pub fn ros2msg_schema(name: &str) -> Option<String> {
    let root = type_info(name)?;
    let mut out = root.msg_text.trim_end().to_string();
    out.push('\n');
    let mut seen = vec![root.ros_name];
    let mut stack: Vec<&str> = root.dependencies.iter().rev().copied().collect();
    while let Some(dep) = stack.pop() {
        if seen.contains(&dep) {
            continue;
        }
        seen.push(dep);
        let t = type_info(dep)?;
        let short = dep.replace("/msg/", "/");
        out.push_str(&"=".repeat(80));
        out.push('\n');
        out.push_str(&format!("MSG: {short}\n"));
        out.push_str(t.msg_text.trim_end());
        out.push('\n');
        stack.extend(t.dependencies.iter().rev().copied());
    }
    Some(out)
}

/// The schema of a type known at compile time.
pub fn schema_of<T: RosMessage>() -> String {
    ros2msg_schema(&T::ros_name()).expect("every RosMessage is listed in all_types")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Field names of a .msg text, in order (constants and comments skipped).
    fn msg_fields(text: &str) -> Vec<String> {
        text.lines()
            .map(|l| l.split('#').next().unwrap().trim())
            .filter(|l| !l.is_empty() && !l.contains('='))
            .map(|l| l.split_whitespace().nth(1).unwrap().to_string())
            .collect()
    }

    /// Field names of `pub struct <name>` in this file, in declaration order.
    fn struct_fields(name: &str) -> Vec<String> {
        let src = include_str!("lib.rs");
        let start = src.find(&format!("pub struct {name} {{")).expect("struct");
        src[start..]
            .lines()
            .skip(1)
            .take_while(|l| l.trim() != "}")
            .filter_map(|l| l.trim().strip_prefix("pub ").and_then(|r| r.split(':').next()))
            .map(str::to_string)
            .collect()
    }

    fn check<T: RosMessage + Default>() {
        check_named::<T>(T::NAME)
    }

    /// [`check`] for a type whose Rust name is not its ROS name (std_msgs/String).
    fn check_named<T: RosMessage + Default>(rust_name: &str) {
        let json = serde_json::to_value(T::default()).unwrap();
        let mut serde_names: Vec<String> = json.as_object().unwrap().keys().cloned().collect();
        let msg = msg_fields(T::MSG_TEXT);
        // CDR order is declaration order: the struct must declare the .msg fields in .msg order.
        assert_eq!(struct_fields(rust_name), msg, "{} field order differs from its .msg", T::ros_name());
        let mut sorted = msg.clone();
        sorted.sort();
        serde_names.sort();
        assert_eq!(serde_names, sorted, "{} serde fields differ from its .msg", T::ros_name());
    }

    #[test]
    fn rust_types_match_msg_files() {
        check::<AgentAction>();
        check::<SimState>();
        check::<QValues>();
        check::<EpisodeControl>();
        check::<NodeStatus>();
        check::<Time>();
        check::<Header>();
        check::<JointState>();
        check_named::<RosString>("RosString");
        check::<Vector3>();
        check::<Quaternion>();
        check::<Transform>();
        check::<TransformStamped>();
        check::<TFMessage>();
    }

    #[test]
    fn schema_has_dependencies_once() {
        let s = ros2msg_schema("qvec_msgs/msg/SimState").unwrap();
        assert!(s.contains("MSG: std_msgs/Header"));
        assert!(s.contains("MSG: sensor_msgs/JointState"));
        assert!(s.contains("MSG: builtin_interfaces/Time"));
        assert_eq!(s.matches("MSG: std_msgs/Header").count(), 1);
        assert_eq!(QValues::dds_type_name(), "qvec_msgs::msg::dds_::QValues_");
        assert_eq!(type_info("qvec_msgs/QValues").unwrap().ros_name, "qvec_msgs/msg/QValues");
    }

    /// An AgentAction recorded before `nash_conv` decodes with NaN there and every other field
    /// as recorded; bytes that are neither layout (the old one with trailing data) are refused.
    #[test]
    fn agent_actions_recorded_before_nash_conv_decode() {
        #[derive(Serialize)]
        struct Old(Header, String, u32, u64, u64, u32, String, u64, Vec<u32>, bool, f64, String);
        let now = AgentAction {
            run_id: "r".into(),
            agent_id: 1,
            episode: 7,
            step: 9,
            action: 2,
            action_label: "(0, -0.1)".into(),
            joint_index: 6,
            joint_actions: vec![1, 2],
            explored: true,
            epsilon: 0.25,
            outcome: "tie".into(),
            nash_conv: 0.5,
            ..Default::default()
        };
        assert_eq!(AgentAction::from_recorded(&cdr_encode(&now)).unwrap(), now);
        for outcome in ["tie", "pure_nash", "ab"] {
            let old = Old(now.header.clone(), "r".into(), 1, 7, 9, 2, "(0, -0.1)".into(), 6, vec![1, 2], true, 0.25, outcome.into());
            let bytes = cdr_encode(&old);
            assert!(cdr_decode::<AgentAction>(&bytes).is_err(), "{outcome}: the old layout is not the new one");
            let got = AgentAction::from_recorded(&bytes).unwrap();
            assert!(got.nash_conv.is_nan());
            assert_eq!(AgentAction { nash_conv: 0.5, outcome: outcome.into(), ..got }, AgentAction { outcome: outcome.into(), ..now.clone() });
            // Four more bytes than the old layout and its padding: neither layout.
            let mut longer = bytes.clone();
            longer.extend_from_slice(&[0, 0, 0, 0]);
            assert!(AgentAction::from_recorded(&longer).is_err(), "{outcome}: {} bytes", longer.len());
        }
    }
}
