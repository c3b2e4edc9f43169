//! The recorder node: every topic of a run into one bag.
//!
//! It subscribes (raw, undecoded) to the run topics of [`crate::dds::Topic`] under the
//! namespace, writes each sample's wire bytes as it arrives, closes a chunk at every episode end
//! (a SimState with `done`) and at least every `--flush-ms`, and stops
//! - on SIGINT/SIGTERM, or
//! - `--linger-ms` after the sim's STOP once the topics have gone quiet (the run is over),
//!
//! then writes the summary and the index. Killed with SIGKILL it leaves a file whose complete
//! chunks `bag recover` turns into a complete bag.

use crate::wire::{RawReaders, RawSample, RawWriter, TopicSpec};
use qvec_bag::{cdr_decode, BagWriter, WriterOptions, ENV_METADATA, RUN_METADATA};
use qvec_msgs::{EpisodeControl, NodeStatus, Role, SimState, StopReason, Topic};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use qvec_args::RecorderArgs;

/// Counts of a finished recording.
#[derive(Clone, Debug, Default)]
pub struct RecordReport {
    pub messages: u64,
    pub per_topic: BTreeMap<String, u64>,
    /// Messages the profile left out, per topic.
    pub skipped: BTreeMap<String, u64>,
    pub chunks_flushed: u64,
    pub interrupted: bool,
}

fn kv(s: &str) -> anyhow::Result<(String, String)> {
    let (k, v) = s.split_once('=').ok_or_else(|| anyhow::anyhow!("{s:?}: expected KEY=VALUE"))?;
    Ok((k.trim().to_string(), v.to_string()))
}

/// The `qvec_run` metadata of these arguments.
pub fn run_metadata(args: &RecorderArgs, dds: &crate::discovery::DdsSettings) -> anyhow::Result<BTreeMap<String, String>> {
    let mut m = BTreeMap::new();
    m.insert("run_id".into(), args.run_id.clone());
    m.insert("namespace".into(), args.namespace.clone());
    m.insert("domain_id".into(), dds.domain_id.to_string());
    // ROS 2's name of the range the recorder ran with (the run's nodes take the same).
    m.insert("discovery".into(), dds.discovery.range.ros_name().into());
    m.insert("qvec_version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("ros2_client_version".into(), "0.12.1".into());
    m.insert("mcap_rs_version".into(), "0.26".into());
    m.insert("recorder".into(), format!("qvec-arms recorder {}", env!("CARGO_PKG_VERSION")));
    m.insert("record_profile".into(), args.profile.to_string());
    m.insert("recorded_at_ns".into(), qvec_bag::now_ns().to_string());
    if let Ok(out) = std::process::Command::new("git").args(["rev-parse", "HEAD"]).output() {
        if out.status.success() {
            m.insert("git_commit".into(), String::from_utf8_lossy(&out.stdout).trim().to_string());
        }
    }
    if let Some(p) = &args.cfg.config {
        m.insert("config_file".into(), p.display().to_string());
    }
    let cfg = args.cfg.load()?;
    let toml_text = cfg.to_toml_string();
    // Each hyper-parameter as its own entry (config.<key>), and the whole TOML.
    if let Ok(toml::Value::Table(t)) = toml::from_str::<toml::Value>(&toml_text) {
        for (k, v) in t {
            let v = match v {
                toml::Value::String(s) => s,
                other => other.to_string(),
            };
            m.insert(format!("config.{k}"), v);
        }
    }
    m.insert("operator".into(), cfg.method.name().into());
    m.insert("seed".into(), cfg.seed.to_string());
    m.insert("config_toml".into(), toml_text.clone());
    m.insert("config_digest".into(), crate::digest_hex(toml_text.as_bytes()));
    if let Some(c) = &args.costs {
        m.insert("costs".into(), c.clone());
    }
    if let Some(p) = &args.manifest {
        let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read the run manifest {}: {e}", p.display()))?;
        m.insert("run_manifest".into(), text);
    }
    for s in &args.meta {
        let (k, v) = kv(s)?;
        m.insert(k, v);
    }
    Ok(m)
}

/// Record until stopped. `stop` is set by a signal handler (or a test).
pub fn run(args: RecorderArgs, stop: Arc<AtomicBool>) -> anyhow::Result<RecordReport> {
    let dds = args.dds.resolve()?;
    anyhow::ensure!(args.namespace.starts_with('/'), "--namespace {:?} must start with '/'", args.namespace);
    let output = args.output.clone().unwrap_or_else(|| PathBuf::from(format!("bags/{}.mcap", args.run_id)));
    let meta = run_metadata(&args, &dds)?;
    let topics = TopicSpec::run_topics(&args.namespace);
    let opts = WriterOptions { chunk_size: args.chunk_size, compress: !args.no_compression };
    let mut bag = BagSink::create(output, &opts, meta, topics.clone())?;
    let readers = RawReaders::new(&dds, topics.clone())?;
    let mut rec = Recording::new(&args, &readers, &topics)?;
    tracing::info!("recorder: domain {}, {} topics under {}, writing {}", dds.domain_id, topics.len(), args.namespace, bag.output.display());
    loop {
        if stop.load(Ordering::Relaxed) {
            bag.report.interrupted = true;
            break;
        }
        if rec.over() {
            break;
        }
        match readers.rx.recv_timeout(Duration::from_millis(50)) {
            Ok(s) => rec.take(&mut bag, &s)?,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        rec.flush_due(&mut bag)?;
    }
    // What already arrived goes in too (but our own announcements).
    while let Ok(s) = readers.rx.try_recv() {
        rec.keep(&mut bag, &s)?;
    }
    rec.announce_stopped(if bag.report.interrupted { StopReason::Interrupted } else { StopReason::Finished });
    drop(rec);
    drop(readers);
    bag.finish()
}

/// The bag being written: a channel per topic (a robot topic's made on its first message, so
/// that a bag of a sim without a robot model, the matrix games, has none of them) and the
/// counts of what went in. Every write names the bag when it fails (a full disk stops the
/// recorder with an error).
struct BagSink {
    bag: BagWriter,
    output: PathBuf,
    topics: Vec<TopicSpec>,
    channels: Vec<Option<u16>>,
    report: RecordReport,
}

impl BagSink {
    /// The bag at `output` with the run's metadata and the run topics' channels, flushed.
    fn create(output: PathBuf, opts: &WriterOptions, meta: BTreeMap<String, String>, topics: Vec<TopicSpec>) -> anyhow::Result<Self> {
        let mut bag = BagWriter::create(&output, opts).map_err(written(&output))?;
        bag.write_metadata(RUN_METADATA, meta).map_err(written(&output))?;
        let mut channels = Vec::new();
        for t in &topics {
            let robot = Topic::of_name(&t.name).is_some_and(|k| k.is_robot());
            channels.push(if robot { None } else { Some(bag.channel(&t.name, &t.ros_type, t.record_qos()).map_err(written(&output))?) });
        }
        bag.flush().map_err(written(&output))?;
        Ok(BagSink { bag, output, topics, channels, report: RecordReport::default() })
    }

    /// The sample's wire bytes, on its topic's channel.
    fn write(&mut self, s: &RawSample) -> anyhow::Result<()> {
        let ch = match self.channels[s.topic] {
            Some(c) => c,
            None => {
                let t = &self.topics[s.topic];
                let c = self.bag.channel(&t.name, &t.ros_type, t.record_qos()).map_err(written(&self.output))?;
                self.channels[s.topic] = Some(c);
                c
            }
        };
        self.bag.write_raw(ch, s.log_time, s.publish_time, &s.data).map_err(written(&self.output))?;
        self.report.messages += 1;
        *self.report.per_topic.entry(self.topics[s.topic].name.clone()).or_default() += 1;
        Ok(())
    }

    /// A sample of topic `topic` the profile leaves out.
    fn skip(&mut self, topic: usize) {
        *self.report.skipped.entry(self.topics[topic].name.clone()).or_default() += 1;
    }

    /// Close the chunk in progress.
    fn flush(&mut self) -> anyhow::Result<()> {
        self.bag.flush().map_err(written(&self.output))?;
        self.report.chunks_flushed += 1;
        Ok(())
    }

    /// The environment's metadata, from the sim's START.
    fn write_env(&mut self, c: &EpisodeControl) -> anyhow::Result<()> {
        let m = qvec_bag::env_metadata(&c.run_id, &c.env_name, &c.action_sizes, c.state_dim, c.horizon, c.episodes, &c.spec_json);
        self.bag.write_metadata(ENV_METADATA, m).map_err(written(&self.output))
    }

    /// The summary and the index.
    fn finish(self) -> anyhow::Result<RecordReport> {
        self.bag.finish().map_err(written(&self.output))?;
        tracing::info!("recorder: {} messages in {}", self.report.messages, self.output.display());
        Ok(self.report)
    }
}

/// What became of a sample.
enum Kept {
    /// One of this recorder's own announcements: left out, and no sign of the run's traffic.
    Own,
    /// Left out by the profile.
    Skipped,
    Written,
}

/// The error of a write to the bag at `output`, naming it.
fn written(output: &std::path::Path) -> impl Fn(qvec_bag::BagError) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("cannot write the bag {}: {e}", output.display())
}

/// The recorder's side of the run: its announcements on the status topic, and what it heard
/// (the sim's START and STOP, the episode ends, when the topics went quiet).
struct Recording<'a> {
    args: &'a RecorderArgs,
    /// The run topic of each index of the topic list.
    kinds: Vec<Topic>,
    status_writer: RawWriter,
    status: NodeStatus,
    last_status: Instant,
    started: Instant,
    last_flush: Instant,
    last_msg: Instant,
    stop_seen: Option<Instant>,
    env_written: bool,
    /// Written since the chunk was last closed.
    dirty: bool,
}

impl<'a> Recording<'a> {
    fn new(args: &'a RecorderArgs, readers: &RawReaders, topics: &[TopicSpec]) -> anyhow::Result<Self> {
        let kinds: Vec<Topic> = topics.iter().map(|t| Topic::of_name(&t.name).expect("a run topic")).collect();
        // Announce this recorder on the run's status topic (a sim started with
        // --wait-for-recorder holds the run until it is there, instead of everyone sleeping
        // for discovery).
        let status_topic = kinds.iter().position(|k| *k == Topic::NodeStatus).expect("node_status is a run topic");
        let status_writer = readers.writer(&topics[status_topic])?;
        let status = NodeStatus {
            run_id: args.run_id.clone(),
            // Unique, so that the recorder can leave its own announcements out of the bag.
            node_name: format!("recorder_{}", std::process::id()),
            role: Role::Recorder.wire().into(),
            agent_id: -1,
            state: NodeStatus::STATE_READY,
            ..Default::default()
        };
        let now = Instant::now();
        Ok(Recording {
            args,
            kinds,
            status_writer,
            status,
            last_status: now - Duration::from_secs(1),
            started: now,
            last_flush: now,
            last_msg: now,
            stop_seen: None,
            env_written: false,
            dirty: false,
        })
    }

    /// Announces this recorder until the sim's STOP (after it, the recorder waits for the
    /// topics to go quiet, and its own announcements, which it records too, must not keep
    /// them busy); true once the recording is over: past `--max-duration-s`, or quiet for
    /// `--linger-ms` after the STOP.
    fn over(&mut self) -> bool {
        if self.stop_seen.is_none() && self.last_status.elapsed() >= Duration::from_millis(250) {
            self.status.header = qvec_msgs::Header::now();
            let _ = self.status_writer.write(qvec_msgs::cdr_encode(&self.status));
            self.last_status = Instant::now();
        }
        if self.args.max_duration_s > 0.0 && self.started.elapsed().as_secs_f64() >= self.args.max_duration_s {
            return true;
        }
        let linger = Duration::from_millis(self.args.linger_ms);
        self.stop_seen.is_some_and(|t| t.elapsed() >= linger && self.last_msg.elapsed() >= linger)
    }

    /// Into the bag unless it is our own announcement or the profile leaves it out.
    fn keep(&self, bag: &mut BagSink, s: &RawSample) -> anyhow::Result<Kept> {
        let kind = self.kinds[s.topic];
        if kind == Topic::NodeStatus && cdr_decode::<NodeStatus>(&s.data).is_ok_and(|m| m.node_name == self.status.node_name) {
            return Ok(Kept::Own);
        }
        if !self.args.profile.keeps(kind, &s.data) {
            bag.skip(s.topic);
            return Ok(Kept::Skipped);
        }
        bag.write(s)?;
        Ok(Kept::Written)
    }

    /// A sample heard while recording: into the bag (see [`Recording::keep`]), then what it
    /// tells of the run.
    fn take(&mut self, bag: &mut BagSink, s: &RawSample) -> anyhow::Result<()> {
        match self.keep(bag, s)? {
            Kept::Own => return Ok(()),
            Kept::Skipped => {
                self.last_msg = Instant::now();
                return Ok(());
            }
            Kept::Written => {
                self.last_msg = Instant::now();
                self.dirty = true;
            }
        }
        match self.kinds[s.topic] {
            Topic::EpisodeControl => {
                if let Ok(c) = cdr_decode::<EpisodeControl>(&s.data) {
                    if c.command == EpisodeControl::START && !self.env_written {
                        self.env_written = true;
                        bag.write_env(&c)?;
                    }
                    if c.command == EpisodeControl::STOP && !self.args.ignore_stop && self.stop_seen.is_none() {
                        tracing::info!("recorder: STOP ({}); finishing when the topics go quiet", c.reason);
                        self.stop_seen = Some(Instant::now());
                    }
                }
            }
            // An episode's end closes its chunk.
            Topic::SimState if !self.args.no_episode_flush => {
                if cdr_decode::<SimState>(&s.data).is_ok_and(|st| st.done) {
                    self.flush(bag)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn flush(&mut self, bag: &mut BagSink) -> anyhow::Result<()> {
        bag.flush()?;
        self.last_flush = Instant::now();
        self.dirty = false;
        Ok(())
    }

    /// Closes the chunk in progress once `--flush-ms` have passed since the last.
    fn flush_due(&mut self, bag: &mut BagSink) -> anyhow::Result<()> {
        if self.dirty && self.last_flush.elapsed() >= Duration::from_millis(self.args.flush_ms.max(1)) {
            self.flush(bag)?;
        }
        Ok(())
    }

    fn announce_stopped(&mut self, reason: StopReason) {
        self.status.header = qvec_msgs::Header::now();
        self.status.state = NodeStatus::STATE_STOPPED;
        self.status.reason = reason.wire();
        let _ = self.status_writer.write(qvec_msgs::cdr_encode(&self.status));
    }
}
