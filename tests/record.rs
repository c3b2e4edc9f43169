//! Recorder and republish over DDS, as separate processes (domains base+20..base+22):
//! - a mock-sim run is recorded; every SimState, return and joint action equals what the sim
//!   logged, and the standard Python MCAP reader decodes every message with the embedded schemas;
//! - `replay republish` puts a bag's bytes back on the wire unchanged (a second recorder gets the
//!   same bytes on every topic);
//! - a sample whose writer leaves as soon as it is acknowledged is still taken by the reader
//!   (domain base+9: the replay's STOP was lost that way under load);
//! - a recorder killed with SIGKILL leaves a bag that reads as truncated (clear error) and that
//!   `bag recover` turns into a complete bag of every message of its complete chunks.

use qvec_msgs::{EpisodeControl, NodeStatus, QValues, SimState};
use qvec_bag::{self as bag, cdr_decode, Bag, BagError, BagWriter, WriterOptions};
use qvec_system_tests::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Every (episode, step) SimState of a bag, first copy of each.
fn states(b: &Bag) -> BTreeMap<(u64, u64), SimState> {
    bag::summary::sim_states(b).unwrap()
}

/// Check the bag against the sim's own logs: joints.csv (episode, step, joint) and returns.csv.
fn check_against_sim_logs(b: &Bag, run: &Run, prefix_only: bool) -> usize {
    let st = states(b);
    let joints = std::fs::read_to_string(run.path("joints.csv")).unwrap();
    let mut checked = 0;
    for line in joints.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (e, t, j): (u64, u64, u64) = (f[0].parse().unwrap(), f[1].parse().unwrap(), f[2].parse().unwrap());
        // The state after applying the joint action of step t is step t+1.
        match st.get(&(e, t + 1)) {
            Some(s) => {
                assert_eq!(s.applied_joint_index, j, "episode {e} step {t}");
                let r: Vec<f32> = f[5..].iter().map(|x| x.parse().unwrap()).collect();
                assert_eq!(s.rewards, r, "episode {e} step {t}");
                checked += 1;
            }
            None if prefix_only => {}
            None => panic!("bag lacks the state of episode {e} step {}", t + 1),
        }
    }
    checked
}

/// Decode every message with the PyPI `mcap` + `mcap-ros2-support` packages (installed into
/// .deps/pytools by launch_scripts/setup_pytools.sh); returns the message count they saw.
fn python_decode(path: &Path) -> serde_json::Value {
    let pypath = pytools(&[]);
    let out = Command::new("python3")
        .arg(root().join("launch_scripts/check_bag.py"))
        .arg("--json")
        .arg(path)
        .env("PYTHONPATH", &pypath)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "the standard MCAP reader failed on {}:\n{}{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn record_mock_run_reads_back_what_was_published() {
    let mut run = Run::new(domain(20), "rec20");
    let cfg = run.write_config(TEST_CONFIG);
    let out = run.path("run.mcap");
    run.start_recorder("recorder", &out, |r| {
        r.cfg = ConfigArgs::file(&cfg);
        r.meta = vec!["game=table1".into()];
        r.profile = qvec_bag::RecordProfile::All;
    });
    run.start_sim("table1", 6, 10_000, |s| s.sim.wait_for_recorder = true);
    run.start_agent(0, &cfg, 10_000, |_| {});
    run.start_agent(1, &cfg, 10_000, |_| {});
    run.expect_success(Duration::from_secs(120));
    let b = Bag::open(&out).unwrap_or_else(|e| panic!("{e}"));
    assert!(b.damage.is_none());
    // Everything the sim applied and rewarded is in the bag, equal.
    let n = check_against_sim_logs(&b, &run, false);
    assert_eq!(n, 60);
    // Returns per episode equal the sim's returns.csv.
    let rows = bag::summary::episodes(&b).unwrap();
    let csv = qvec_tools::plot::load(&run.path("returns.csv")).unwrap();
    assert_eq!(rows.len(), 6);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.returns, vec![csv.agents[0][i], csv.agents[1][i]]);
        assert_eq!(r.total, csv.total[i]);
        assert!(r.complete);
    }
    // Every topic was recorded and every message decodes as its type.
    for (base, min) in [("sim_state", 66), ("agent_action", 120), ("q_values", 120), ("episode_control", 3), ("node_status", 3)] {
        let c = b.on_topic(base).count();
        assert!(c >= min, "{base}: {c} messages, expected at least {min}");
    }
    let q = b.decode_all::<QValues>("q_values").unwrap();
    assert!(q.iter().any(|(_, m)| m.kind == QValues::KIND_TRAINING), "profile all: the training Q-values are recorded");
    b.decode_all::<NodeStatus>("node_status").unwrap();
    let ctl = b.decode_all::<EpisodeControl>("episode_control").unwrap();
    assert!(ctl.iter().any(|(_, c)| c.command == EpisodeControl::START));
    assert!(ctl.iter().any(|(_, c)| c.command == EpisodeControl::STOP));
    // Run config and env spec in the metadata.
    let meta = b.metadata_named(bag::RUN_METADATA).unwrap();
    assert_eq!(meta["operator"], "nash");
    assert_eq!(meta["seed"], "7");
    assert_eq!(meta["config.batch_size"], "16");
    assert_eq!(meta["game"], "table1");
    assert_eq!(b.metadata_named(bag::ENV_METADATA).unwrap()["env_name"], "table1");
    // The standard reader agrees.
    let py = python_decode(&out);
    assert_eq!(py["messages"].as_u64().unwrap() as usize, b.messages.len(), "{py}");
    assert_eq!(py["statistics_message_count"].as_u64().unwrap() as usize, b.messages.len());
    assert_eq!(py["profile"], "ros2");
    assert_eq!(py["first"]["/qvec/sim_state"]["schema"], "qvec_msgs/msg/SimState");
}

#[test]
fn republish_puts_the_same_bytes_on_the_wire() {
    let mut run = Run::new(domain(21), "rec21");
    // A bag with known messages on all five run topics, under /rp, ending with STOP.
    let src = run.path("src.mcap");
    let mut w = BagWriter::create(&src, &WriterOptions::default()).unwrap();
    let t0 = bag::now_ns();
    let ns = 10_000_000; // 10 ms apart: 0.4 s recorded
    let mut k = 0u64;
    let mut at = || {
        k += 1;
        t0 + k * ns
    };
    for e in 0..2u64 {
        for t in 0..=9u64 {
            let s = SimState { run_id: "rp".into(), episode: e, step: t, observation: vec![t as f32], rewards: vec![1.0, 2.0], done: t == 9, ..Default::default() };
            let ts = at();
            w.write_message("/rp/sim_state", &s, ts, ts).unwrap();
            let q = QValues { run_id: "rp".into(), episode: e, step: t, n_joint: 4, values: vec![t as f32; 4], ..Default::default() };
            let ts = at();
            w.write_message("/rp/q_values", &q, ts, ts).unwrap();
        }
    }
    let a = qvec_msgs::AgentAction { run_id: "rp".into(), action: 3, ..Default::default() };
    let ts = at();
    w.write_message("/rp/agent_action", &a, ts, ts).unwrap();
    let st = NodeStatus { run_id: "rp".into(), node_name: "x".into(), ..Default::default() };
    let ts = at();
    w.write_message("/rp/node_status", &st, ts, ts).unwrap();
    let stop = EpisodeControl { run_id: "rp".into(), command: EpisodeControl::STOP, reason: "finished".into(), ..Default::default() };
    let ts = at();
    w.write_message("/rp/episode_control", &stop, ts, ts).unwrap();
    w.finish().unwrap();

    let out = run.path("copy.mcap");
    run.start_recorder("recorder", &out, |r| {
        r.namespace = "/rp".into();
        r.linger_ms = 800;
    });
    let dds = DdsArgs { domain_id: Some(run.domain), ..DdsArgs::default() };
    // The replay starts once the recorder's readers have matched its writers, and ends once
    // they have acknowledged everything: no fixed waits.
    run.start_node("replay", &NodeCommand::Republish(RepublishArgs { speed: Some(2.0), subscribers: 1, ..RepublishArgs::new(src.clone(), dds) }));
    run.expect_success(Duration::from_secs(120));
    let orig = Bag::open(&src).unwrap();
    let copy = Bag::open(&out).unwrap_or_else(|e| panic!("{e}"));
    for base in ["sim_state", "q_values", "agent_action", "node_status", "episode_control"] {
        let x: Vec<&Vec<u8>> = orig.on_topic(base).map(|m| &m.data).collect();
        let y: Vec<&Vec<u8>> = copy.on_topic(base).map(|m| &m.data).collect();
        assert_eq!(x, y, "{base}: republished bytes differ");
    }
    // The recorded gaps were kept, at twice the speed: the replay cannot be faster than half
    // the recorded span (a loaded machine can only make it slower, so there is no upper bound).
    let span = |b: &Bag| {
        let v: Vec<u64> = b.messages.iter().map(|m| m.log_time).collect();
        (v.iter().max().unwrap() - v.iter().min().unwrap()) as f64 * 1e-9
    };
    let (so, sc) = (span(&orig), span(&copy));
    assert!(sc > so / 2.0 * 0.7, "recorded {so:.3} s, replayed in {sc:.3} s at speed 2: the gaps were not kept");
    // The publish times are the recorded ones.
    let p0: Vec<u64> = orig.on_topic("sim_state").map(|m| m.publish_time).collect();
    let p1: Vec<u64> = copy.on_topic("sim_state").map(|m| m.publish_time).collect();
    for (a, b) in p0.iter().zip(&p1) {
        assert!(a.abs_diff(*b) < 1000, "publish time {a} came back as {b}");
    }
}

/// A writer that writes its last sample and leaves at once (the replay's STOP, a sim's last state):
/// the reader has acknowledged it, so it is the reader's, and it is still there to take after the
/// writer is gone (DDS 1.4 2.2.2.5.1; RustDDS dropped it with the writer: QVEC-PATCHES.md).
#[test]
fn a_sample_outlives_its_writer() {
    use qvec_nodes::wire::{message_type_name, RawAdapter, RawWriters, TopicSpec};
    use ros2_client::dds::rustdds::{DataReaderStatus, QosPolicies, StatusEvented};
    let dds = DdsArgs { domain_id: Some(domain(9)), ..DdsArgs::default() }.resolve().unwrap();
    let spec = TopicSpec::other("/outlive/episode_control", "qvec_msgs/msg/EpisodeControl", 8);
    let qos = QosPolicies::from(&spec.qos);
    let ctx = qvec_nodes::discovery::context(&dds, "recorder", &[]).unwrap();
    let topic = ctx.create_topic(qvec_msgs::topics::dds_topic_name(&spec.name), message_type_name(&spec.ros_type).unwrap(), &spec.qos).unwrap();
    let subscriber = ctx.domain_participant().create_subscriber(&qos).unwrap();
    let reader = subscriber.create_simple_datareader_no_key::<qvec_nodes::wire::RawCdr, RawAdapter>(&topic, Some(qos)).unwrap();
    let stop = EpisodeControl { run_id: "outlive".into(), command: EpisodeControl::STOP, reason: "finished".into(), ..Default::default() };
    let bytes = qvec_msgs::cdr_encode(&stop);
    let writers = RawWriters::new(&dds, vec![spec]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while writers.answered(0) < 1 {
        assert!(Instant::now() < deadline, "the reader on domain {} never answered the writer", dds.domain_id);
        std::thread::sleep(Duration::from_millis(5));
    }
    writers.write(0, &bytes, 0).unwrap();
    assert!(writers.acknowledged(0, Duration::from_secs(60)), "the reader never acknowledged the sample");
    drop(writers);
    // Nothing taken until the reader has seen the writer go.
    loop {
        match reader.try_recv_status() {
            Some(DataReaderStatus::SubscriptionMatched { current, .. }) if current.count() == 0 => break,
            Some(_) => {}
            None => {
                assert!(Instant::now() < deadline, "the reader never saw the writer's participant leave");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    let got = reader.try_take_one().unwrap().expect("the acknowledged sample was lost with its writer");
    assert_eq!(got.sample.0, bytes);
}

#[test]
fn sigkill_recorder_then_recover_complete_chunks() {
    let mut run = Run::new(domain(22), "rec22");
    let cfg = run.write_config(TEST_CONFIG);
    let out = run.path("killed.mcap");
    let rec = run.start_recorder("recorder", &out, |r| {
        r.flush_ms = 200;
        r.no_episode_flush = true;
    });
    run.start_sim("table1", 40, 10_000, |s| s.sim.wait_for_recorder = true);
    run.start_agent(0, &cfg, 10_000, |_| {});
    run.start_agent(1, &cfg, 10_000, |_| {});
    // Kill the recorder mid-run, once its complete chunks on disk (two or more) hold the sim's
    // first 20 states: the agents' announcements alone fill chunks before the run starts, and a
    // recorder killed then is one the sim never heard (it would wait for it in vain).
    let enough = |b: Bag| b.chunks >= 2 && b.on_topic("sim_state").count() >= 20;
    let deadline = Instant::now() + Duration::from_secs(120);
    while !Bag::open_lenient(&out).is_ok_and(enough) {
        assert!(Instant::now() < deadline, "the recorder flushed no two chunks with 20 states in 120 s:\n{}", tail(&run.procs[rec].output(), 20));
        assert!(run.procs[rec].try_status().is_none(), "the recorder ended before it was killed:\n{}", tail(&run.procs[rec].output(), 20));
        std::thread::sleep(Duration::from_millis(20));
    }
    run.procs[rec].signal(libc::SIGKILL);
    run.procs[rec].wait_timeout(Duration::from_secs(60)).expect("recorder gone");
    let len_at_kill = std::fs::metadata(&out).unwrap().len();
    // The run itself goes on without the recorder (the sim finishes all its episodes).
    for p in run.procs.iter_mut().skip(1) {
        let s = p.wait_timeout(Duration::from_secs(120)).unwrap_or_else(|| panic!("{} hangs:\n{}", p.name, tail(&p.output(), 30)));
        if p.name == "mock_sim" {
            assert!(s.success(), "{} failed:\n{}", p.name, tail(&p.output(), 30));
        } else if !s.success() {
            eprintln!("note: {} exited with {s} after the run:\n{}", p.name, tail(&p.output(), 5));
        }
    }
    // A clear error, no panic, naming the command that recovers it.
    let err = Bag::open(&out).unwrap_err();
    assert!(matches!(err, BagError::Truncated { .. }), "{err}");
    assert!(err.to_string().contains("bag recover"), "{err}");
    let lenient = Bag::open_lenient(&out).unwrap();
    assert!(lenient.chunks >= 2, "only {} chunks in {len_at_kill} bytes", lenient.chunks);
    // `bag recover IN OUT`.
    let fixed = run.path("fixed.mcap");
    let o = Command::new(bin("bag")).arg("recover").arg(&out).arg(&fixed).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = Bag::open(&fixed).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(b.messages.len(), lenient.messages.len());
    for (x, y) in b.messages.iter().zip(&lenient.messages) {
        assert_eq!((&x.data, x.log_time, x.publish_time), (&y.data, y.log_time, y.publish_time));
        assert_eq!(b.channels[&x.channel].topic, lenient.channels[&y.channel].topic);
    }
    // Everything in it is what the sim published, from the start of the run on.
    let checked = check_against_sim_logs(&b, &run, true);
    assert!(checked >= 10, "only {checked} steps recovered");
    let st = states(&b);
    let first_missing = (0u64..).find(|&e| !st.contains_key(&(e, 0))).unwrap();
    for e in 0..first_missing.saturating_sub(1) {
        for t in 0..=10 {
            assert!(st.contains_key(&(e, t)), "recovered bag lacks episode {e} step {t} before its last chunk");
        }
    }
    let s: SimState = cdr_decode(&b.on_topic("sim_state").next().unwrap().data).unwrap();
    assert_eq!((s.episode, s.step), (0, 0));
    // The standard reader reads the recovered bag too.
    let py = python_decode(&fixed);
    assert_eq!(py["messages"].as_u64().unwrap() as usize, b.messages.len());
}

#[test]
fn the_default_profile_leaves_out_only_the_training_q_values() {
    let mut run = Run::new(domain(24), "rec24");
    let cfg = run.write_config(TEST_CONFIG);
    let out = run.path("run.mcap");
    run.start_recorder("recorder", &out, |r| r.cfg = ConfigArgs::file(&cfg));
    run.start_sim("table1", 6, 10_000, |s| s.sim.wait_for_recorder = true);
    run.start_agent(0, &cfg, 10_000, |_| {});
    run.start_agent(1, &cfg, 10_000, |_| {});
    run.expect_success(Duration::from_secs(120));
    let b = Bag::open(&out).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(b.metadata_named(bag::RUN_METADATA).unwrap().get("record_profile").map(String::as_str), Some("default"));
    let q = b.decode_all::<QValues>("q_values").unwrap();
    assert!(q.iter().all(|(_, m)| m.kind == QValues::KIND_ACTING), "a training Q-value message was recorded");
    // Every agent's acting Q-values of every step, every action and state are there.
    let acting: std::collections::BTreeSet<(u64, u64, u32)> = q.iter().map(|(_, m)| (m.episode, m.step, m.agent_id)).collect();
    assert_eq!(acting.len(), 2 * 60, "acting Q-values of 60 steps x 2 agents");
    assert_eq!(check_against_sim_logs(&b, &run, false), 60);
    let log = run.procs[0].output();
    assert!(log.contains("left out by the profile: /qvec/q_values"), "the recorder did not say what it left out:\n{}", tail(&log, 5));
}

/// A user's `recorder ... 2>&1 | tee log` whose `tee` is killed: the recorder's stderr pipe has
/// no reader any more, every log line it writes fails (EPIPE), and it must still record the run
/// and finish a complete bag when the sim says the run is over.
#[test]
fn recorder_whose_stderr_pipe_closes_still_finishes_its_bag() {
    let mut run = Run::new(domain(41), "rec41");
    let cfg = run.write_config(TEST_CONFIG);
    let out = run.path("piped.mcap");
    let mut rec = Command::new(bin("recorder"))
        .args(NodeCommand::Recorder(RecorderArgs::new(DdsArgs { domain_id: Some(run.domain), ..DdsArgs::default() }, &run.run_id, out.clone())).argv())
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .env_remove("ROS_LOCALHOST_ONLY")
        .env_remove("ROS_STATIC_PEERS")
        .env("RUST_LOG", "debug")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start the recorder");
    // The reader of its stderr goes away at once (the killed `tee`).
    drop(rec.stderr.take());
    run.start_sim("table1", 20, 10_000, |s| s.sim.wait_for_recorder = true);
    run.start_agent(0, &cfg, 10_000, |_| {});
    run.start_agent(1, &cfg, 10_000, |_| {});
    run.expect_success(Duration::from_secs(120));
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = rec.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = rec.kill();
            panic!("the recorder did not finish after the run ended");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "the recorder exited with {status}");
    let b = Bag::open(&out).unwrap_or_else(|e| panic!("the bag is not complete: {e}"));
    assert_eq!(check_against_sim_logs(&b, &run, false), 200, "every step of the run is in the bag");
}
