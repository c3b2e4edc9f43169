//! `replay republish`: a bag's messages back on DDS.

use crate::DdsArgs;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Clone, Debug, PartialEq, Serialize, clap::Parser)]
#[command(name = "republish", about = "Publish a bag's messages on DDS with the recorded timing (or --speed F, --fast).")]
pub struct RepublishArgs {
    /// The bag.
    pub bag: PathBuf,
    /// DDS domain and discovery (use a domain no live run uses).
    #[command(flatten)]
    #[serde(flatten)]
    pub dds: DdsArgs,
    /// Publish under this namespace instead of the recorded one (e.g. /replay).
    #[arg(long)]
    pub namespace: Option<String>,
    /// Time factor: 2 plays twice as fast as recorded (default 1).
    #[arg(long, conflicts_with = "fast")]
    pub speed: Option<f64>,
    /// As fast as the readers acknowledge: never more unacknowledged samples on a topic than
    /// its history holds, so a reliable reader misses none.
    #[arg(long)]
    pub fast: bool,
    /// Only these topics (base names or full names, repeatable).
    #[arg(long = "topic")]
    pub topics: Vec<String>,
    /// Start once every topic's writer has this many reliable readers matched both ways (each
    /// has answered the writer's heartbeat; 0: none awaited; then --wait-ms is a plain wait for
    /// unknown listeners to discover the writers).
    #[arg(long, default_value_t = 0)]
    pub subscribers: usize,
    /// The longest wait for the readers before the first message, ms (with --subscribers: an
    /// error naming the topics still without them; without: the whole wait; RustDDS discovery
    /// takes about 130-210 ms on one host).
    #[arg(long, default_value_t = 1500)]
    pub wait_ms: u64,
    /// After the last message, the longest wait for every reliable reader to acknowledge it all,
    /// ms.
    #[arg(long, default_value_t = 1000)]
    pub linger_ms: u64,
    /// Stamp messages with the replay time instead of the recorded publish time.
    #[arg(long)]
    pub restamp: bool,
    /// Read a damaged bag up to its damage instead of refusing it.
    #[arg(long)]
    pub lenient: bool,
}

impl RepublishArgs {
    /// Republish `bag` on `dds`, every other option at its default.
    pub fn new(bag: PathBuf, dds: DdsArgs) -> Self {
        let mut a: Self = crate::parse("republish", &[bag.display().to_string()]).expect("defaults parse");
        a.dds = dds;
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let dds = DdsArgs { domain_id: Some(9), keystore: Some("ks".into()), ..DdsArgs::default() };
        let r = RepublishArgs {
            namespace: Some("/replay".into()),
            topics: vec!["sim_state".into(), "/qvec/q_values".into()],
            subscribers: 2,
            wait_ms: 1,
            linger_ms: 2,
            restamp: true,
            lenient: true,
            ..RepublishArgs::new("bags/x y.mcap".into(), dds)
        };
        crate::assert_round_trip("republish", &r);
        crate::assert_round_trip("republish", &RepublishArgs { fast: true, ..r.clone() });
        crate::assert_round_trip("republish", &RepublishArgs { speed: Some(2.5), ..r });
    }
}
