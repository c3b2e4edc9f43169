//! What a recording keeps, as rosbag2 lets a user pick topics: by topic and, for the Q-value
//! topic, by kind. Most of a training bag is the training exchange (every update sends each
//! agent's Q-values on the batch's next states, 64 x 16 floats), which nothing downstream reads.

use qvec_msgs::{QValues, Topic};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordProfile {
    /// Every message of every run topic.
    All,
    /// All but the training Q-values: the states, every agent's acting Q-values and actions,
    /// episode control and node status, and the robot topics (joint states, tf, the model).
    /// Replay, re-simulation, classification, rendering, the plots, the step timeline (acting
    /// path) and Foxglove's 3D panel need nothing more.
    #[default]
    Default,
    /// The states, episode control and node status, and the robot model (URDF and fixed
    /// frames, one message each): re-simulation, classification, rendering and the plots.
    Minimal,
}

pub const PROFILES: [&str; 3] = ["all", "default", "minimal"];

impl RecordProfile {
    /// Whether a message received on `topic` is kept. A Q-value message that does not decode
    /// is kept (the bag stays what was on the wire).
    pub fn keeps(self, topic: Topic, data: &[u8]) -> bool {
        match (self, topic) {
            (RecordProfile::All, _) => true,
            (RecordProfile::Minimal, Topic::QValues | Topic::AgentAction | Topic::JointStates | Topic::Tf) => false,
            (RecordProfile::Default, Topic::QValues) => !crate::cdr_decode::<QValues>(data).is_ok_and(|q| q.kind == QValues::KIND_TRAINING),
            _ => true,
        }
    }
}

impl fmt::Display for RecordProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RecordProfile::All => "all",
            RecordProfile::Default => "default",
            RecordProfile::Minimal => "minimal",
        })
    }
}

impl FromStr for RecordProfile {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "all" => Ok(RecordProfile::All),
            "default" => Ok(RecordProfile::Default),
            "minimal" => Ok(RecordProfile::Minimal),
            other => Err(format!("record profile {other:?}: expected one of {}", PROFILES.join(", "))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qvec_msgs::cdr_encode;

    #[test]
    fn profiles_keep_what_they_say() {
        let q = |kind| cdr_encode(&QValues { kind, values: vec![1.0; 16], ..Default::default() });
        let (acting, training) = (q(QValues::KIND_ACTING), q(QValues::KIND_TRAINING));
        assert!(RecordProfile::All.keeps(Topic::QValues, &training));
        assert!(RecordProfile::Default.keeps(Topic::QValues, &acting));
        assert!(!RecordProfile::Default.keeps(Topic::QValues, &training));
        assert!(RecordProfile::Default.keeps(Topic::QValues, b"not cdr"), "undecodable messages are kept");
        assert!(RecordProfile::Default.keeps(Topic::AgentAction, b""));
        assert!(!RecordProfile::Minimal.keeps(Topic::QValues, &acting));
        assert!(!RecordProfile::Minimal.keeps(Topic::AgentAction, b""));
        assert!(RecordProfile::Minimal.keeps(Topic::SimState, b""));
        for p in PROFILES {
            assert_eq!(p.parse::<RecordProfile>().unwrap().to_string(), p);
        }
        let e = "everything".parse::<RecordProfile>().unwrap_err();
        assert!(e.contains("\"everything\"") && e.contains("all, default, minimal"), "{e}");
    }
}
