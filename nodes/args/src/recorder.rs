//! `recorder`: every topic of a run into one bag.

use crate::{ConfigArgs, DdsArgs};
use qvec_bag::RecordProfile;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Clone, Debug, PartialEq, Serialize, clap::Parser)]
#[command(name = "recorder", about = "Record every topic of a qvec-arms run to an MCAP bag (rosbag2 conventions).")]
pub struct RecorderArgs {
    #[command(flatten)]
    #[serde(flatten)]
    pub dds: DdsArgs,
    /// ROS 2 namespace of the run's topics.
    #[arg(long, default_value = qvec_msgs::topics::DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// Run id (metadata; every message of the namespace is recorded, whatever its run id).
    #[arg(long, default_value = "run")]
    pub run_id: String,
    /// The bag to write (default bags/<run-id>.mcap). An existing file is replaced.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// The run's hyper-parameters, as the agents take them: stored in the metadata (the seed is
    /// the MuJoCo sim's seed too).
    #[command(flatten)]
    #[serde(flatten)]
    pub cfg: ConfigArgs,
    /// Elevation costs of the run (metadata), "c1,...,cn", e.g. "-5,-5"; a scene preset is
    /// `--meta scene_preset=case1`.
    #[arg(long, allow_hyphen_values = true, value_parser = cost_list)]
    pub costs: Option<String>,
    /// The run's manifest (runs/NAME/run.toml, written by `qvec train`/`qvec eval`): stored
    /// whole in the metadata as `run_manifest`, so that every tool can re-create the run.
    #[arg(long)]
    pub manifest: Option<PathBuf>,
    /// Any other metadata entry (repeatable), e.g. game=table1, scene_preset=case1.
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    pub meta: Vec<String>,
    /// Uncompressed chunk size in bytes.
    #[arg(long, default_value_t = qvec_bag::DEFAULT_CHUNK_SIZE)]
    pub chunk_size: u64,
    /// Close the chunk in progress at least this often (ms): what a SIGKILL can lose.
    #[arg(long, default_value_t = 2000)]
    pub flush_ms: u64,
    /// What to keep: all (every message), default (all but the training Q-values: what replay,
    /// re-simulation, the plots and the timeline need), minimal (states, episode control, node
    /// status).
    #[arg(long, default_value = "default", value_parser = |s: &str| s.parse::<RecordProfile>())]
    pub profile: RecordProfile,
    /// Do not close a chunk at each episode end.
    #[arg(long)]
    pub no_episode_flush: bool,
    /// After the sim's STOP, finish once no message arrived for this long (ms).
    #[arg(long, default_value_t = 1500)]
    pub linger_ms: u64,
    /// Keep recording after STOP (until SIGINT/SIGTERM).
    #[arg(long)]
    pub ignore_stop: bool,
    /// Stop after this many seconds in any case (0: never).
    #[arg(long, default_value_t = 0.0)]
    pub max_duration_s: f64,
    /// Store chunks uncompressed.
    #[arg(long)]
    pub no_compression: bool,
}

impl RecorderArgs {
    /// A recorder of run `run_id` on `dds` writing `output`, every other option at its default.
    pub fn new(dds: DdsArgs, run_id: &str, output: PathBuf) -> Self {
        let mut a: Self = crate::parse("recorder", &[]).expect("defaults parse");
        a.dds = dds;
        a.run_id = run_id.into();
        a.output = Some(output);
        a
    }
}

/// `--costs`: finite numbers, comma-separated (any count: the recorder does not know the scene).
fn cost_list(s: &str) -> Result<String, String> {
    if s.parse::<qvec_core::env::Preset>().is_ok() {
        return Err(format!("{s:?} is a scene preset; write --meta scene_preset={s} (--costs takes the numbers c1,...,cn)"));
    }
    let n = s.split(',').count();
    qvec_core::env::parse_cost_vector(s, n).map(|_| s.to_string()).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let dds = DdsArgs { domain_id: Some(3), ..DdsArgs::default() };
        let r = RecorderArgs {
            namespace: "/n".into(),
            cfg: ConfigArgs { config: Some("c.toml".into()), ..ConfigArgs::default() },
            costs: Some("-5,-5".into()),
            manifest: Some("run.toml".into()),
            meta: vec!["sim=arms".into(), "agents=2".into()],
            chunk_size: 17,
            flush_ms: 1,
            profile: RecordProfile::Minimal,
            no_episode_flush: true,
            linger_ms: 2,
            ignore_stop: true,
            max_duration_s: 0.125,
            no_compression: true,
            ..RecorderArgs::new(dds, "r", "b.mcap".into())
        };
        crate::assert_round_trip("recorder", &r);
        crate::assert_round_trip("recorder", &RecorderArgs::new(DdsArgs::default(), "run", "x.mcap".into()));
    }

    #[test]
    fn costs_are_numbers_never_a_preset() {
        use clap::Parser;
        let e = RecorderArgs::try_parse_from(["recorder", "--costs", "case1"]).unwrap_err().to_string();
        assert!(e.contains("scene preset") && e.contains("--meta scene_preset=case1"), "{e}");
        let e = RecorderArgs::try_parse_from(["recorder", "--costs", "-5,x"]).unwrap_err().to_string();
        assert!(e.contains("\"x\" is not a number"), "{e}");
        assert_eq!(RecorderArgs::try_parse_from(["recorder", "--costs", "0,-5,-5"]).unwrap().costs.as_deref(), Some("0,-5,-5"));
    }
}
