//! Bag format tests without DDS: round trip, rosbag2 conventions, truncation and corruption
//! (clear errors, never a panic), recovery up to the last complete chunk, plots.

use qvec_msgs::{AgentAction, Header, QValues, RosMessage, SimState, Time};
use qvec_nodes::bag::{self, cdr_decode, cdr_encode, Bag, BagError, BagWriter, WriterOptions};
use std::collections::BTreeMap;
use std::path::Path;

fn state(e: u64, t: u64, r: [f32; 2], done: bool) -> SimState {
    SimState {
        header: Header { stamp: Time { sec: 1, nanosec: t as u32 }, frame_id: String::new() },
        run_id: "t".into(),
        episode: e,
        step: t,
        observation: vec![t as f32, e as f32],
        applied_actions: vec![1, 0],
        applied_joint_index: 2,
        rewards: if t == 0 { vec![] } else { r.to_vec() },
        done,
        truncated: done,
        ..Default::default()
    }
}

/// A bag of `episodes` x `steps` SimStates and one QValues per step, flushed at every episode end.
fn write_bag(path: &Path, episodes: u64, steps: u64) -> Vec<Vec<u8>> {
    let mut w = BagWriter::create(path, &WriterOptions { chunk_size: 1 << 20, compress: true }).unwrap();
    let mut meta = BTreeMap::new();
    meta.insert("operator".to_string(), "nash".to_string());
    w.write_metadata(bag::RUN_METADATA, meta).unwrap();
    let mut all = Vec::new();
    let mut t_ns = 1_000_000_000u64;
    for e in 0..episodes {
        for t in 0..=steps {
            let s = state(e, t, [1.0, 2.0], t == steps);
            all.push(cdr_encode(&s));
            w.write_message("/qvec/sim_state", &s, t_ns, t_ns - 10).unwrap();
            let q = QValues { episode: e, step: t, n_joint: 4, values: vec![0.5; 4], ..Default::default() };
            all.push(cdr_encode(&q));
            w.write_message("/qvec/q_values", &q, t_ns + 1, t_ns).unwrap();
            t_ns += 1_000_000;
        }
        w.flush().unwrap();
    }
    w.finish().unwrap();
    all
}

#[test]
fn round_trip_and_rosbag2_conventions() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    let sent = write_bag(&p, 3, 5);
    let b = Bag::open(&p).unwrap();
    assert_eq!(b.profile, "ros2");
    assert!(b.damage.is_none());
    let got: Vec<Vec<u8>> = b.messages.iter().map(|m| m.data.clone()).collect();
    assert_eq!(got, sent);
    for c in b.channels.values() {
        assert_eq!(c.message_encoding, "cdr");
        assert_eq!(c.schema_encoding, "ros2msg");
        assert!(c.topic.starts_with("/qvec/"));
        assert!(c.metadata.contains_key("offered_qos_profiles"));
    }
    let sim = b.channels.values().find(|c| c.topic == "/qvec/sim_state").unwrap();
    assert_eq!(sim.schema_name, "qvec_msgs/msg/SimState");
    assert_eq!(String::from_utf8(sim.schema.clone()).unwrap(), qvec_msgs::schema_of::<SimState>());
    // Wire format: CDR little-endian header, then the payload; decodes back equal.
    assert_eq!(&b.messages[0].data[..4], &bag::CDR_LE_HEADER);
    let s: SimState = cdr_decode(&b.messages[0].data).unwrap();
    assert_eq!(s, state(0, 0, [1.0, 2.0], false));
    assert_eq!(b.messages[0].publish_time + 10, b.messages[0].log_time);
    assert_eq!(b.metadata_named(bag::RUN_METADATA).unwrap()["operator"], "nash");
    // Summary: 3 episodes of 5 steps, returns 5 and 10.
    let rows = bag::summary::episodes(&b).unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r.steps == 5 && r.returns == vec![5.0, 10.0] && r.total == 15.0 && r.complete));
    let text = bag::summary::render(&b).unwrap();
    assert!(text.contains("episodes:  3 (15 steps)"), "{text}");
    assert!(text.contains("/qvec/sim_state"), "{text}");
    // Every message type's schema is there for the standard types a run uses.
    for t in qvec_msgs::ALL_TYPES {
        assert!(qvec_msgs::ros2msg_schema(t).is_some());
    }
    let _ = AgentAction::ros_name();
}

#[test]
fn truncated_bag_is_a_clear_error_and_recovers_complete_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    let sent = write_bag(&p, 4, 5);
    let full = std::fs::read(&p).unwrap();
    let whole = Bag::open(&p).unwrap();
    // Offsets where each chunk ends: cut inside chunk 3 (of 4), keep chunks 1 and 2.
    let per_chunk = sent.len() / 4;
    for cut in [full.len() - 1, full.len() / 2, full.len() * 3 / 4, 20, 9] {
        let t = dir.path().join(format!("cut{cut}.mcap"));
        std::fs::write(&t, &full[..cut]).unwrap();
        let err = Bag::open(&t).unwrap_err();
        assert!(matches!(err, BagError::Truncated { .. } | BagError::Damaged { .. }), "{err}");
        assert!(err.to_string().contains("bag recover"), "{err}");
        let lenient = Bag::open_lenient(&t).unwrap();
        let n = lenient.messages.len();
        assert_eq!(n % per_chunk, 0, "whole chunks only: {n}");
        assert_eq!(lenient.messages[..], whole.messages[..n]);
        let out = dir.path().join(format!("rec{cut}.mcap"));
        let r = bag::recover(&t, &out, &WriterOptions::default()).unwrap();
        assert_eq!(r.messages, n);
        let back = Bag::open(&out).unwrap();
        assert_eq!(back.messages.len(), n);
        for (a, b) in back.messages.iter().zip(&whole.messages) {
            assert_eq!((a.log_time, a.publish_time, &a.data), (b.log_time, b.publish_time, &b.data));
        }
        assert_eq!(back.metadata, lenient.metadata);
    }
    // Cut right after the last chunk's index: all four episodes are back.
    let t = dir.path().join("late.mcap");
    let data_end = full.len() - 1;
    std::fs::write(&t, &full[..data_end]).unwrap();
    assert_eq!(Bag::open_lenient(&t).unwrap().messages.len(), sent.len());
}

#[test]
fn corrupt_or_foreign_files_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    write_bag(&p, 2, 3);
    let full = std::fs::read(&p).unwrap();
    // Not MCAP.
    let t = dir.path().join("x.mcap");
    std::fs::write(&t, b"hello, not a bag").unwrap();
    assert!(matches!(Bag::open(&t).unwrap_err(), BagError::NotMcap { .. }));
    std::fs::write(&t, b"").unwrap();
    assert!(matches!(Bag::open(&t).unwrap_err(), BagError::NotMcap { .. }));
    assert!(matches!(Bag::open(&dir.path().join("missing.mcap")).unwrap_err(), BagError::Io { .. }));
    // Flip bytes all over the file: never a panic, always either a good read or an error.
    for step in [7usize, 13, 31] {
        let mut bad = full.clone();
        let mut i = 8;
        while i < bad.len() {
            bad[i] ^= 0x5a;
            i += step * 17;
        }
        std::fs::write(&t, &bad).unwrap();
        match Bag::open(&t) {
            Ok(_) => {}
            Err(e) => assert!(!e.to_string().is_empty()),
        }
        let _ = bag::recover(&t, &dir.path().join("r.mcap"), &WriterOptions::default());
    }
    // A huge record length.
    let mut bad = full.clone();
    bad[9..17].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&t, &bad).unwrap();
    let e = Bag::open(&t).unwrap_err();
    assert!(e.to_string().contains("runs past the end"), "{e}");
    // CDR with a bad header.
    assert!(cdr_decode::<SimState>(&[1, 2]).is_err());
    assert!(cdr_decode::<SimState>(&[0, 9, 0, 0, 1]).is_err());
    assert!(cdr_decode::<SimState>(&[0, 1, 0, 0, 1]).is_err());
}

#[test]
fn plot_from_bag_and_csv_with_mean_band() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    write_bag(&p, 5, 4);
    let csv1 = dir.path().join("r1.csv");
    let csv2 = dir.path().join("r2.csv");
    std::fs::write(&csv1, "episode,steps,return_0,return_1,total,wall_s\n0,10,1,2,3,0.1\n1,10,2,3,5,0.1\n2,10,3,4,7,0.1\n").unwrap();
    std::fs::write(&csv2, "episode,steps,return_0,return_1,total,wall_s\n0,10,3,2,5,0.1\n1,10,4,3,7,0.1\n2,10,5,6,11,0.1\n").unwrap();
    let r = qvec_nodes::plot::load(&csv1).unwrap();
    assert_eq!(r.agents, vec![vec![1.0, 2.0, 3.0], vec![2.0, 3.0, 4.0]]);
    let cs = qvec_nodes::plot::curves(&[r, qvec_nodes::plot::load(&csv2).unwrap()], 1).unwrap();
    assert_eq!(cs.len(), 3);
    assert_eq!(cs[0].0, "left arm");
    assert_eq!(cs[2].2[0].1, 4.0); // mean total of episode 0
    if let Err(e) = qvec_nodes::plot::find_font() {
        // No font on this machine: the message is what a user sees; the drawing is not tested.
        assert!(format!("{e:#}").contains("QVEC_PLOT_FONT"));
        eprintln!("skipping the drawing: {e:#}");
        return;
    }
    for (inputs, stem) in [(vec![p.clone()], "bag"), (vec![csv1.clone(), csv2.clone()], "seeds")] {
        let args = qvec_nodes::plot::PlotArgs { inputs, out: dir.path().join(stem), title: None, smooth: 1, size: "640,400".into() };
        let files = qvec_nodes::plot::plot(&args).unwrap();
        assert_eq!(files.len(), 2);
        let png = std::fs::read(&files[0]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("left arm") && svg.contains("total"));
    }
    // A CSV without returns is a clear error.
    std::fs::write(&csv1, "a,b\n1,2\n").unwrap();
    assert!(format!("{:#}", qvec_nodes::plot::load(&csv1).unwrap_err()).contains("episode"));
}
