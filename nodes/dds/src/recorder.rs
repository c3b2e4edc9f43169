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

use crate::wire::{RawReaders, TopicSpec};
use qvec_bag::{cdr_decode, BagWriter, WriterOptions, ENV_METADATA, RUN_METADATA};
use qvec_msgs::{EpisodeControl, NodeStatus, Role, SimState, StopReason};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use qvec_args::RecorderArgs as RecordArgs;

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
pub fn run_metadata(args: &RecordArgs, dds: &crate::discovery::DdsSettings) -> anyhow::Result<BTreeMap<String, String>> {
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
pub fn run(args: RecordArgs, stop: Arc<AtomicBool>) -> anyhow::Result<RecordReport> {
    let dds = args.dds.resolve()?;
    anyhow::ensure!(args.namespace.starts_with('/'), "--namespace {:?} must start with '/'", args.namespace);
    let output = args.output.clone().unwrap_or_else(|| PathBuf::from(format!("bags/{}.mcap", args.run_id)));
    let meta = run_metadata(&args, &dds)?;
    let topics = TopicSpec::run_topics(&args.namespace);
    let opts = WriterOptions { chunk_size: args.chunk_size, compress: !args.no_compression };
    // Every write names the bag when it fails (a full disk stops the recorder with an error).
    let written = |e: qvec_bag::BagError| anyhow::anyhow!("cannot write the bag {}: {e}", output.display());
    let mut bag = BagWriter::create(&output, &opts).map_err(written)?;
    bag.write_metadata(RUN_METADATA, meta).map_err(written)?;
    // The run's topics get their channels at once; the robot topics on their first message,
    // so that a bag of a sim without a robot model (the matrix games) has none of them.
    let mut channels = Vec::new();
    for t in &topics {
        let robot = qvec_msgs::Topic::of_name(&t.name).is_some_and(|k| k.is_robot());
        channels.push(if robot { None } else { Some(bag.channel(&t.name, &t.ros_type, t.record_qos()).map_err(written)?) });
    }
    let mut channel = |bag: &mut BagWriter, i: usize| -> anyhow::Result<u16> {
        match channels[i] {
            Some(c) => Ok(c),
            None => {
                let c = bag.channel(&topics[i].name, &topics[i].ros_type, topics[i].record_qos()).map_err(written)?;
                channels[i] = Some(c);
                Ok(c)
            }
        }
    };
    bag.flush().map_err(written)?;
    let readers = RawReaders::new(&dds, topics.clone())?;
    // Announce this recorder on the run's status topic (a sim started with --wait-for-recorder
    // holds the run until it is there, instead of everyone sleeping for discovery).
    let status_topic = topics.iter().find(|t| t.name.ends_with("/node_status")).expect("node_status is a run topic");
    let status_writer = readers.writer(status_topic)?;
    let mut status = NodeStatus {
        run_id: args.run_id.clone(),
        // Unique, so that the recorder can leave its own announcements out of the bag.
        node_name: format!("recorder_{}", std::process::id()),
        role: Role::Recorder.wire().into(),
        agent_id: -1,
        state: NodeStatus::STATE_READY,
        ..Default::default()
    };
    let mut last_status = Instant::now() - Duration::from_secs(1);
    tracing::info!("recorder: domain {}, {} topics under {}, writing {}", dds.domain_id, topics.len(), args.namespace, output.display());
    let base: Vec<&str> = topics.iter().map(|t| t.name.rsplit('/').next().unwrap_or("")).collect();
    let mut report = RecordReport::default();
    let started = Instant::now();
    let mut last_flush = Instant::now();
    let mut last_msg = Instant::now();
    let mut stop_seen: Option<Instant> = None;
    let mut env_written = false;
    let mut dirty = false;
    let flush_every = Duration::from_millis(args.flush_ms.max(1));
    let linger = Duration::from_millis(args.linger_ms);
    loop {
        if stop.load(Ordering::Relaxed) {
            report.interrupted = true;
            break;
        }
        // Announce until the sim's STOP: after it, the recorder waits for the topics to go
        // quiet, and its own announcements (which it records too) must not keep them busy.
        if stop_seen.is_none() && last_status.elapsed() >= Duration::from_millis(250) {
            status.header = qvec_msgs::Header::now();
            let _ = status_writer.write(qvec_msgs::cdr_encode(&status));
            last_status = Instant::now();
        }
        if args.max_duration_s > 0.0 && started.elapsed().as_secs_f64() >= args.max_duration_s {
            break;
        }
        if let Some(t) = stop_seen {
            if t.elapsed() >= linger && last_msg.elapsed() >= linger {
                break;
            }
        }
        match readers.rx.recv_timeout(Duration::from_millis(50)) {
            Ok(s) if base[s.topic] == "node_status" && cdr_decode::<NodeStatus>(&s.data).is_ok_and(|m| m.node_name == status.node_name) => {}
            Ok(s) if !args.profile.keeps(base[s.topic], &s.data) => {
                last_msg = Instant::now();
                *report.skipped.entry(topics[s.topic].name.clone()).or_default() += 1;
            }
            Ok(s) => {
                last_msg = Instant::now();
                let ch = channel(&mut bag, s.topic)?;
                bag.write_raw(ch, s.log_time, s.publish_time, &s.data).map_err(written)?;
                report.messages += 1;
                *report.per_topic.entry(topics[s.topic].name.clone()).or_default() += 1;
                dirty = true;
                match base[s.topic] {
                    "episode_control" => {
                        if let Ok(c) = cdr_decode::<EpisodeControl>(&s.data) {
                            if c.command == EpisodeControl::START && !env_written {
                                env_written = true;
                                let mut m = BTreeMap::new();
                                m.insert("run_id".into(), c.run_id.clone());
                                m.insert("env_name".into(), c.env_name.clone());
                                m.insert("action_sizes".into(), format!("{:?}", c.action_sizes));
                                m.insert("state_dim".into(), c.state_dim.to_string());
                                m.insert("horizon".into(), c.horizon.to_string());
                                m.insert("episodes".into(), c.episodes.to_string());
                                m.insert("spec_json".into(), c.spec_json.clone());
                                bag.write_metadata(ENV_METADATA, m).map_err(written)?;
                            }
                            if c.command == EpisodeControl::STOP && !args.ignore_stop && stop_seen.is_none() {
                                tracing::info!("recorder: STOP ({}); finishing when the topics go quiet", c.reason);
                                stop_seen = Some(Instant::now());
                            }
                        }
                    }
                    "sim_state" if !args.no_episode_flush => {
                        if let Ok(st) = cdr_decode::<SimState>(&s.data) {
                            if st.done {
                                bag.flush().map_err(written)?;
                                report.chunks_flushed += 1;
                                last_flush = Instant::now();
                                dirty = false;
                            }
                        }
                    }
                    _ => {}
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if dirty && last_flush.elapsed() >= flush_every {
            bag.flush().map_err(written)?;
            report.chunks_flushed += 1;
            last_flush = Instant::now();
            dirty = false;
        }
    }
    // What already arrived goes in too (but our own announcements).
    while let Ok(s) = readers.rx.try_recv() {
        if base[s.topic] == "node_status" && cdr_decode::<NodeStatus>(&s.data).is_ok_and(|m| m.node_name == status.node_name) {
            continue;
        }
        if !args.profile.keeps(base[s.topic], &s.data) {
            *report.skipped.entry(topics[s.topic].name.clone()).or_default() += 1;
            continue;
        }
        let ch = channel(&mut bag, s.topic)?;
        bag.write_raw(ch, s.log_time, s.publish_time, &s.data).map_err(written)?;
        report.messages += 1;
        *report.per_topic.entry(topics[s.topic].name.clone()).or_default() += 1;
    }
    status.header = qvec_msgs::Header::now();
    status.state = NodeStatus::STATE_STOPPED;
    status.reason = if report.interrupted { StopReason::Interrupted } else { StopReason::Finished }.wire();
    let _ = status_writer.write(qvec_msgs::cdr_encode(&status));
    drop(status_writer);
    drop(readers);
    bag.finish().map_err(written)?;
    tracing::info!("recorder: {} messages in {}", report.messages, output.display());
    Ok(report)
}
