//! `replay republish`: put a bag's messages back on DDS, byte for byte, with the recorded timing
//! (log-time gaps), scaled by a speed factor, or as fast as possible.

use crate::wire::{RawWriters, TopicSpec};
use qvec_bag::{qos_depth, Bag};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use qvec_args::RepublishArgs;

#[derive(Clone, Debug, Default)]
pub struct RepublishReport {
    pub published: u64,
    pub per_topic: BTreeMap<String, u64>,
    pub wall_s: f64,
    pub recorded_s: f64,
}

/// Republish; `stop` ends it early (signal).
pub fn republish(args: &RepublishArgs, stop: Arc<AtomicBool>) -> anyhow::Result<RepublishReport> {
    let speed = args.speed.unwrap_or(1.0);
    anyhow::ensure!(args.fast || (speed.is_finite() && speed > 0.0), "--speed {speed}: expected a positive number");
    let bag = if args.lenient { Bag::open_lenient(&args.bag)? } else { Bag::open(&args.bag)? };
    let dds = args.dds.resolve()?;
    let (specs, index) = channels(args, &bag)?;
    let mut msgs: Vec<_> = bag.messages.iter().filter(|m| index.contains_key(&m.channel)).collect();
    msgs.sort_by_key(|m| m.log_time); // stable: file order within one time
    let writers = RawWriters::new(&dds, specs.clone())?;
    if !wait_for_readers(args, &writers, dds.domain_id, &stop)? {
        return Ok(RepublishReport::default());
    }
    let mut report = RepublishReport::default();
    let (Some(first), Some(last)) = (msgs.first(), msgs.last()) else {
        return Ok(report);
    };
    let t0 = first.log_time;
    report.recorded_s = (last.log_time - t0) as f64 * 1e-9;
    let start = Instant::now();
    // Never more unacknowledged samples on a topic than its history holds: a reliable reader
    // that falls behind (a secured one still exchanging keys, a recorder busy writing) would
    // otherwise lose the oldest, above all with --fast.
    let mut unacked = vec![0usize; specs.len()];
    let ack_wait = Duration::from_millis(args.linger_ms.max(1000));
    for m in msgs {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if !args.fast {
            let due = Duration::from_secs_f64((m.log_time - t0) as f64 * 1e-9 / speed);
            let now = start.elapsed();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let i = index[&m.channel];
        if unacked[i] >= specs[i].depth.max(1) {
            if !writers.acknowledged(i, ack_wait) {
                tracing::warn!("replay: the readers of {} acknowledged nothing for {:.1} s; going on", specs[i].name, ack_wait.as_secs_f64());
            }
            unacked[i] = 0;
        }
        writers.write(i, &m.data, if args.restamp { 0 } else { m.publish_time })?;
        unacked[i] += 1;
        report.published += 1;
        *report.per_topic.entry(specs[i].name.clone()).or_default() += 1;
    }
    report.wall_s = start.elapsed().as_secs_f64();
    // Until every reliable reader has acknowledged every message (or --linger-ms).
    let linger = Instant::now() + Duration::from_millis(args.linger_ms);
    for i in 0..specs.len() {
        let left = linger.saturating_duration_since(Instant::now());
        if !writers.acknowledged(i, left) {
            tracing::warn!("replay: not every reader of {} acknowledged within --linger-ms {}", specs[i].name, args.linger_ms);
        }
    }
    Ok(report)
}

/// The bag's channels to publish (`--topics`), each as a topic on the wire (under
/// `--namespace`), and the index of each channel id among them.
fn channels(args: &RepublishArgs, bag: &Bag) -> anyhow::Result<(Vec<TopicSpec>, BTreeMap<u16, usize>)> {
    let wanted = |topic: &str| {
        args.topics.is_empty() || args.topics.iter().any(|t| t == topic || topic.rsplit('/').next() == Some(t.trim_start_matches('/')))
    };
    let mut specs = Vec::new();
    let mut index: BTreeMap<u16, usize> = BTreeMap::new();
    for c in bag.channels.values() {
        if !wanted(&c.topic) {
            continue;
        }
        anyhow::ensure!(c.message_encoding == qvec_bag::MESSAGE_ENCODING, "{}: channel {} is {:?}, not cdr", args.bag.display(), c.topic, c.message_encoding);
        let base = c.topic.rsplit('/').next().unwrap_or("");
        let known = crate::dds::Topic::ALL.into_iter().find(|t| t.base_name() == base && t.ros_type() == c.schema_name);
        let name = match &args.namespace {
            // The robot topics keep their global names under any namespace.
            Some(ns) if !known.is_some_and(|t| t.is_robot()) => format!("{}/{}", ns.trim_end_matches('/'), base),
            _ => c.topic.clone(),
        };
        let depth = c.metadata.get("offered_qos_profiles").and_then(|y| qos_depth(y)).unwrap_or(64);
        let spec = match known {
            Some(t) => TopicSpec::of(t, name),
            None => TopicSpec::other(&name, &c.schema_name, depth),
        };
        index.insert(c.id, specs.len());
        specs.push(spec);
    }
    anyhow::ensure!(!specs.is_empty(), "{}: no channel to publish", args.bag.display());
    Ok((specs, index))
}

/// Waits until every topic has `--subscribers` readers matched both ways, at most `--wait-ms`
/// (an error when they are not there by then); false when `stop` ends the wait.
fn wait_for_readers(args: &RepublishArgs, writers: &RawWriters, domain_id: u16, stop: &AtomicBool) -> anyhow::Result<bool> {
    let specs = &writers.topics;
    let t_wait = Instant::now();
    let wait = Duration::from_millis(args.wait_ms);
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        // Matched both ways: a reader we discovered may not have discovered us yet, and would
        // drop the first samples (the STOP that ends a recorder among them).
        let short: Vec<String> = (0..specs.len())
            .filter(|&i| writers.answered(i) < args.subscribers)
            .map(|i| format!("{} ({} discovered, {} answered, of {})", specs[i].name, writers.matched(i), writers.answered(i), args.subscribers))
            .collect();
        if args.subscribers > 0 && short.is_empty() {
            break;
        }
        if t_wait.elapsed() >= wait {
            anyhow::ensure!(
                args.subscribers == 0,
                "timed out after {:.1} s waiting for {} reader(s) of every topic on domain {}: {}",
                wait.as_secs_f64(),
                args.subscribers,
                domain_id,
                short.join(", ")
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(true)
}
