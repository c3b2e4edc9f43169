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
    /// As fast as possible (readers with a shallow history may miss samples).
    #[arg(long)]
    pub fast: bool,
    /// Only these topics (base names or full names, repeatable).
    #[arg(long = "topic")]
    pub topics: Vec<String>,
    /// Wait this long (ms) before the first message, for subscribers to discover the publishers
    /// (RustDDS takes about 130-210 ms on one host).
    #[arg(long, default_value_t = 1500)]
    pub wait_ms: u64,
    /// Keep the publishers alive this long (ms) after the last message, so reliable readers
    /// receive everything.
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
