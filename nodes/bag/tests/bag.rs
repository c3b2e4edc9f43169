//! Bag format tests without DDS: round trip, rosbag2 conventions, truncation and corruption
//! (clear errors, never a panic), recovery up to the last complete chunk.

use qvec_msgs::{AgentAction, EpisodeControl, Header, JointState, NodeStatus, QValues, RosMessage, SimState, Time};
use qvec_bag::{self as bag, cdr_decode, cdr_encode, Bag, BagError, BagWriter, WriterOptions};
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

/// Another run on the same domain and namespace (a test beside a reproduction) is recorded too;
/// its states, even where they come first with the same (episode, step), are not the run's.
#[test]
fn another_runs_states_in_the_bag_are_left_out_and_shown() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("mixed.mcap");
    let mut w = BagWriter::create(&p, &WriterOptions { chunk_size: 1 << 20, compress: false }).unwrap();
    w.write_metadata(bag::RUN_METADATA, BTreeMap::from([("run_id".to_string(), "t".to_string())])).unwrap();
    let mut t_ns = 1_000_000_000u64;
    for t in 0..=3u64 {
        let stranger = SimState { run_id: "other".into(), rewards: if t == 0 { vec![] } else { vec![-9.0, -9.0] }, ..state(0, t, [0.0, 0.0], t == 3) };
        w.write_message("/qvec/sim_state", &stranger, t_ns, t_ns).unwrap();
        w.write_message("/qvec/sim_state", &state(0, t, [1.0, 2.0], t == 3), t_ns + 1, t_ns + 1).unwrap();
        t_ns += 1_000_000;
    }
    w.finish().unwrap();
    let b = Bag::open(&p).unwrap();
    let states = bag::summary::sim_states(&b).unwrap();
    assert_eq!(states.len(), 4);
    assert!(states.values().all(|s| s.run_id == "t"));
    assert_eq!(bag::summary::episodes(&b).unwrap()[0].returns, vec![3.0, 6.0]);
    assert_eq!(bag::summary::foreign_states(&b).unwrap(), BTreeMap::from([("other".to_string(), 4)]));
    let text = bag::summary::render(&b).unwrap();
    assert!(text.contains("other run: 4 states of run \"other\""), "{text}");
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
        // Exactly the chunks that end before the cut.
        let complete = chunk_ends(&full).iter().filter(|&&end| end <= cut).count();
        assert_eq!(n, complete * per_chunk, "cut at {cut}: {complete} complete chunks");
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
    // Flip single bytes all over the file: never a panic; a read that succeeds returns exactly
    // the messages written (corrupt data is never read back as valid), and a lenient read returns
    // a prefix of them.
    let whole = Bag::open(&p).unwrap();
    let mut errors = 0;
    for i in (8..full.len()).step_by(3) {
        let mut bad = full.clone();
        bad[i] ^= 0x5a;
        std::fs::write(&t, &bad).unwrap();
        match Bag::open(&t) {
            Ok(b) => assert!(b.messages == whole.messages, "flip at byte {i} read back as different valid messages"),
            Err(e) => {
                errors += 1;
                assert!(!e.to_string().is_empty());
            }
        }
        if let Ok(b) = Bag::open_lenient(&t) {
            let n = b.messages.len();
            assert!(n <= whole.messages.len() && b.messages[..] == whole.messages[..n], "flip at byte {i}: lenient read returned altered messages");
        }
        let _ = bag::recover(&t, &dir.path().join("r.mcap"), &WriterOptions::default());
    }
    assert!(errors > 0);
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

/// End offsets of the file's chunk records (MCAP: magic, then op u8, length u64, body).
fn chunk_ends(buf: &[u8]) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut pos = 8;
    while pos + 9 <= buf.len() {
        let op = buf[pos];
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap()) as usize;
        let end = pos + 9 + len;
        if end > buf.len() {
            break;
        }
        if op == 0x06 {
            ends.push(end);
        }
        pos = end;
    }
    ends
}

/// Start offsets of the records with opcode `op`.
fn record_starts(buf: &[u8], op: u8) -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    let mut pos = 8;
    while pos + 9 <= buf.len() {
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if buf[pos] == op {
            v.push((pos, len));
        }
        pos += 9 + len;
    }
    v
}

fn header(sec: i32) -> Header {
    Header { stamp: Time { sec, nanosec: 123_456_789 }, frame_id: "frame-x".into() }
}

#[test]
fn every_message_type_round_trips_with_every_field_set() {
    let st = SimState {
        header: header(7),
        run_id: "run-A".into(),
        episode: 12,
        step: 34,
        joint_state: JointState {
            header: header(8),
            name: vec!["left_shoulder_lift".into(), "right_elbow".into()],
            position: vec![-1.25, 2.5],
            velocity: vec![0.125, -0.5],
            effort: vec![3.0, -4.75],
        },
        observation: vec![0.5, -1.5, 1e-7, f32::MAX],
        applied_actions: vec![3, 1],
        applied_joint_index: 13,
        rewards: vec![-4.5, 7.25],
        reward_term_names: vec!["height".into(), "action".into()],
        reward_terms: vec![1.0, -5.5, 2.0, 5.25],
        done: true,
        terminal: false,
        truncated: true,
        diagnostic_names: vec!["pot_height".into()],
        diagnostics: vec![0.0875],
    };
    let q = QValues {
        header: header(9),
        run_id: "run-A".into(),
        agent_id: 2,
        episode: 12,
        step: 34,
        round: 987,
        kind: QValues::KIND_TRAINING,
        batch_digest: 0xdead_beef_1234_5678,
        batch_size: 64,
        row_offset: 16,
        rows: 16,
        n_joint: 16,
        values: (0..256).map(|i| i as f32 * 0.25 - 3.0).collect(),
    };
    let a = AgentAction {
        header: header(10),
        run_id: "run-A".into(),
        agent_id: 1,
        episode: 12,
        step: 34,
        action: 2,
        action_label: "(-0.1, 0)".into(),
        joint_index: 14,
        joint_actions: vec![3, 2],
        explored: true,
        epsilon: 0.375,
        outcome: "NoPureNash".into(),
        nash_conv: 0.125,
    };
    let c = EpisodeControl {
        header: header(11),
        run_id: "run-A".into(),
        command: EpisodeControl::STOP,
        episode: 149,
        episodes: 150,
        reason: "finished".into(),
        env_name: "two_arm_lift".into(),
        action_sizes: vec![4, 4],
        state_dim: 12,
        horizon: 100,
        spec_json: "{\"name\":\"two_arm_lift\"}".into(),
    };
    let n = NodeStatus {
        header: header(12),
        run_id: "run-A".into(),
        node_name: "agent_1".into(),
        role: "agent".into(),
        agent_id: 1,
        state: NodeStatus::STATE_ERROR,
        episode: 12,
        step: 34,
        steps_total: 1234,
        updates: 987,
        other_run_ignored: 5,
        stale_ignored: 6,
        duplicates_ignored: 7,
        malformed_rejected: 8,
        config_digest: "0123456789abcdef".into(),
        reason: "agent 0 timed out".into(),
    };
    // No field may be left at its default, or a codec that drops it would pass.
    for (name, encoded, default) in [
        ("SimState", cdr_encode(&st), cdr_encode(&SimState::default())),
        ("QValues", cdr_encode(&q), cdr_encode(&QValues::default())),
        ("AgentAction", cdr_encode(&a), cdr_encode(&AgentAction::default())),
        ("EpisodeControl", cdr_encode(&c), cdr_encode(&EpisodeControl::default())),
        ("NodeStatus", cdr_encode(&n), cdr_encode(&NodeStatus::default())),
    ] {
        assert_ne!(encoded, default, "{name}");
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("all.mcap");
    let mut w = BagWriter::create(&p, &WriterOptions::default()).unwrap();
    w.write_message("/qvec/sim_state", &st, 10, 9).unwrap();
    w.write_message("/qvec/q_values", &q, 11, 10).unwrap();
    w.write_message("/qvec/agent_action", &a, 12, 11).unwrap();
    w.write_message("/qvec/episode_control", &c, 13, 12).unwrap();
    w.write_message("/qvec/node_status", &n, 14, 13).unwrap();
    w.finish().unwrap();
    let b = Bag::open(&p).unwrap();
    assert_eq!(b.decode_all::<SimState>("sim_state").unwrap(), vec![(10, st)]);
    assert_eq!(b.decode_all::<QValues>("q_values").unwrap(), vec![(11, q)]);
    assert_eq!(b.decode_all::<AgentAction>("agent_action").unwrap(), vec![(12, a)]);
    assert_eq!(b.decode_all::<EpisodeControl>("episode_control").unwrap(), vec![(13, c)]);
    assert_eq!(b.decode_all::<NodeStatus>("node_status").unwrap(), vec![(14, n)]);
    let schemas: Vec<&str> = b.channels.values().map(|c| c.schema_name.as_str()).collect();
    for t in ["SimState", "QValues", "AgentAction", "EpisodeControl", "NodeStatus"] {
        assert!(schemas.contains(&format!("qvec_msgs/msg/{t}").as_str()), "{schemas:?}");
    }
}

#[test]
fn a_corrupted_chunk_is_detected_by_its_crc_and_never_read_as_valid() {
    for compress in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.mcap");
        let mut w = BagWriter::create(&p, &WriterOptions { chunk_size: 1 << 20, compress }).unwrap();
        let mut sent = Vec::new();
        for e in 0..4u64 {
            for t in 0..=5u64 {
                let s = state(e, t, [1.0, 2.0], t == 5);
                sent.push(cdr_encode(&s));
                w.write_message("/qvec/sim_state", &s, 1 + e * 100 + t, e * 100 + t).unwrap();
            }
            w.flush().unwrap();
        }
        w.finish().unwrap();
        let full = std::fs::read(&p).unwrap();
        let chunks = record_starts(&full, 0x06);
        assert_eq!(chunks.len(), 4, "one chunk per episode");
        // A byte in the middle of chunk 3's records (its header is 8+8+8+4+4+len(compression)+8).
        let (start, len) = chunks[2];
        let flip = start + 9 + len - len / 3;
        let mut bad = full.clone();
        bad[flip] ^= 0x01;
        let t = dir.path().join("bad.mcap");
        std::fs::write(&t, &bad).unwrap();
        let e = Bag::open(&t).unwrap_err();
        assert!(matches!(e, BagError::Damaged { .. }), "compress {compress}: {e}");
        let msg = e.to_string();
        assert!(msg.contains("bag recover"), "{msg}");
        if !compress {
            assert!(msg.to_lowercase().contains("crc"), "uncompressed chunk: the CRC must catch it: {msg}");
        }
        // The chunks before the damage, whole; nothing of the bad chunk or after it.
        let lenient = Bag::open_lenient(&t).unwrap();
        let per_chunk = sent.len() / 4;
        assert_eq!(lenient.messages.len(), 2 * per_chunk, "compress {compress}");
        let got: Vec<Vec<u8>> = lenient.messages.iter().map(|m| m.data.clone()).collect();
        assert_eq!(got[..], sent[..2 * per_chunk]);
        let r = bag::recover(&t, &dir.path().join("rec.mcap"), &WriterOptions::default()).unwrap();
        assert_eq!(r.messages, 2 * per_chunk);
        assert_eq!(Bag::open(&dir.path().join("rec.mcap")).unwrap().messages.len(), 2 * per_chunk);
    }
}

#[test]
fn damage_outside_the_chunks_is_caught_by_the_data_section_crc() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    write_bag(&p, 2, 3);
    let full = std::fs::read(&p).unwrap();
    // The metadata record (op 0x0C) lives outside the chunks; change one letter of its value.
    let (start, len) = record_starts(&full, 0x0C)[0];
    let body = &full[start + 9..start + 9 + len];
    let at = start + 9 + body.windows(4).position(|w| w == b"nash").expect("metadata value");
    let mut bad = full.clone();
    bad[at] = b'm'; // "nash" -> "mash": still a well-formed record
    let t = dir.path().join("meta.mcap");
    std::fs::write(&t, &bad).unwrap();
    let e = Bag::open(&t).unwrap_err();
    assert!(e.to_string().contains("data section CRC mismatch"), "{e}");
}
