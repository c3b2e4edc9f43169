//! `dds_pingpong --role ping|pong`: the round trip of one acting exchange through our own DDS
//! path, for the yardstick beside Cyclone DDS's `ddsperf` (`bench_nodes --suite`).
//!
//! Both sides are what an agent node is: a [`qvec_nodes::dds::DdsNode`] (our participant
//! builder, the run's QoS) on the run's `q_values` topic, waiting with `recv_until` as the
//! agents' loop does. The pinger publishes an acting `QValues` (agent 0, step k, `--floats`
//! values) and waits for the ponger's answer (agent 1, step k, the same values), which the
//! ponger sends as soon as it holds the ping; each side also hears its own samples, as the
//! agents do. The round trip is from before the ping's publish to holding the pong.
//!
//! The pinger waits until the ponger answers (discovery), sends `--warmup` pings unmeasured,
//! then `--samples` measured ones, and prints one JSON line: sample size (CDR bytes), count,
//! p50, p90, p99, max (us), and the pinger's CPU per round trip over the measured ones (all its
//! threads, user and system: the cost of sending one sample and receiving one, with the own
//! sample each side hears). Step `u64::MAX` tells the ponger to stop.

use clap::Parser;
use qvec_args::DdsArgs;
use qvec_msgs::{cdr_encode, QValues, Topic};
use qvec_nodes::dds::DdsNode;
use qvec_nodes::Incoming;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(name = "dds_pingpong", about = "Round trip of an acting QValues sample through the node's DDS path.")]
struct Args {
    /// ping (measures) or pong (answers).
    #[arg(long)]
    role: String,
    #[command(flatten)]
    dds: DdsArgs,
    #[arg(long, default_value = "/qvec_pingpong")]
    namespace: String,
    /// Q-values per sample (16: two arms' joint actions; 64: three arms').
    #[arg(long, default_value_t = 16)]
    floats: usize,
    #[arg(long, default_value_t = 200)]
    warmup: u64,
    #[arg(long, default_value_t = 5000)]
    samples: u64,
    /// How long either side waits for the other before it gives up, s.
    #[arg(long, default_value_t = 20.0)]
    timeout_s: f64,
}

const STOP: u64 = u64::MAX;

/// CPU time of this process so far (every thread, user and system).
fn process_cpu() -> Duration {
    // SAFETY: getrusage writes into the struct it is given and reads nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| Duration::from_secs(t.tv_sec as u64) + Duration::from_micros(t.tv_usec as u64);
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() -> anyhow::Result<()> {
    qvec_nodes::init_logging("dds_pingpong");
    let a = Args::parse();
    let dds = a.dds.resolve()?;
    let mut node = DdsNode::new(&dds, &a.namespace, &format!("pingpong_{}", a.role), &[Topic::QValues])?;
    let publisher = node.publisher::<QValues>(Topic::QValues)?;
    node.subscribe::<QValues>(Topic::QValues, Incoming::Q)?;
    let timeout = Duration::from_secs_f64(a.timeout_s);
    let values: Vec<f32> = (0..a.floats).map(|i| i as f32 * 0.5).collect();
    let msg = |agent: u32, step: u64| QValues::acting("pingpong", agent, 0, step, values.clone());
    let publish = |m: QValues| publisher.publish(m).map_err(|e| anyhow::anyhow!("cannot publish on {}: {e:?}", Topic::QValues.full_name(&a.namespace)));
    match a.role.as_str() {
        "pong" => {
            let mut last = Instant::now();
            loop {
                match node.recv_until(Instant::now() + Duration::from_millis(100)) {
                    Some(Incoming::Q(q)) if q.agent_id == 0 => {
                        if q.step == STOP {
                            return Ok(());
                        }
                        publish(msg(1, q.step))?;
                        last = Instant::now();
                    }
                    _ => {}
                }
                anyhow::ensure!(last.elapsed() < timeout, "pong: timed out after {:.0} s waiting for the pinger's QValues on {}", a.timeout_s, Topic::QValues.full_name(&a.namespace));
            }
        }
        "ping" => {
            // Until the ponger answers: discovery, then the first exchanges.
            let start = Instant::now();
            let mut step = 0u64;
            let mut rtt_ns = Vec::with_capacity(a.samples as usize);
            let mut cpu_from = Duration::ZERO;
            while step < a.warmup + a.samples {
                if step == a.warmup {
                    cpu_from = process_cpu();
                }
                let sent = Instant::now();
                publish(msg(0, step))?;
                let deadline = sent + if step == 0 { Duration::from_millis(200) } else { timeout };
                let answered = loop {
                    match node.recv_until(deadline) {
                        Some(Incoming::Q(q)) if q.agent_id == 1 && q.step == step => break true,
                        Some(_) => {}
                        None if Instant::now() >= deadline => break false,
                        None => {}
                    }
                };
                if !answered {
                    anyhow::ensure!(
                        step == 0 && start.elapsed() < timeout,
                        "ping: timed out waiting for the ponger's answer to step {step} on {} (domain {})",
                        Topic::QValues.full_name(&a.namespace),
                        dds.domain_id
                    );
                    continue; // ping 0 again until the ponger is there
                }
                if step >= a.warmup {
                    rtt_ns.push(sent.elapsed().as_nanos() as u64);
                }
                step += 1;
            }
            let cpu_us_per_round_trip = (process_cpu() - cpu_from).as_secs_f64() * 1e6 / rtt_ns.len().max(1) as f64;
            let _ = publish(msg(0, STOP));
            rtt_ns.sort_unstable();
            let pct = |p: f64| rtt_ns[((p / 100.0) * (rtt_ns.len() - 1) as f64).round() as usize] as f64 / 1e3;
            let bytes = cdr_encode(&msg(0, 0)).len();
            println!(
                "{}",
                serde_json::json!({
                    "sample_bytes": bytes, "floats": a.floats, "samples": rtt_ns.len(),
                    "p50_us": pct(50.0), "p90_us": pct(90.0), "p99_us": pct(99.0), "max_us": pct(100.0),
                    "cpu_us_per_round_trip": cpu_us_per_round_trip,
                })
            );
            // Let the STOP reach the ponger before the participant goes.
            std::thread::sleep(Duration::from_millis(200));
            Ok(())
        }
        other => anyhow::bail!("--role {other:?}: expected ping or pong"),
    }
}
