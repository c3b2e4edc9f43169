//! Fuzzed CDR decoding of every message type (proptest; a few seconds in CI): arbitrary bytes
//! and mutations of valid encodings (flipped bytes, truncations, a length field set huge) never
//! panic and never allocate by a length field's word: they decode or give an error that says
//! what was wrong.

use proptest::prelude::*;
use qvec_msgs::{cdr_decode, cdr_encode, AgentAction, EpisodeControl, Header, JointState, NodeStatus, QValues, SimState};
use serde::de::DeserializeOwned;

fn header() -> Header {
    Header { frame_id: "sim".into(), ..Header::now() }
}

/// One valid encoding of every message type, every sequence non-empty.
fn samples() -> Vec<(&'static str, Vec<u8>)> {
    let js = JointState { header: header(), name: vec!["a".into(), "b".into()], position: vec![1.0, 2.0], velocity: vec![0.5], effort: vec![] };
    vec![
        ("SimState", cdr_encode(&SimState {
            header: header(),
            run_id: "run".into(),
            episode: 3,
            step: 4,
            joint_state: js.clone(),
            observation: vec![0.25; 12],
            applied_actions: vec![1, 2],
            rewards: vec![1.5, -2.0],
            reward_term_names: vec!["lift".into()],
            reward_terms: vec![0.5],
            diagnostic_names: vec!["pot_z".into()],
            diagnostics: vec![0.1],
            done: true,
            ..Default::default()
        })),
        ("QValues", cdr_encode(&QValues {
            header: header(),
            run_id: "run".into(),
            agent_id: 1,
            kind: QValues::KIND_TRAINING,
            batch_size: 4,
            rows: 4,
            n_joint: 4,
            values: vec![0.5; 16],
            ..Default::default()
        })),
        ("AgentAction", cdr_encode(&AgentAction {
            header: header(),
            run_id: "run".into(),
            action_label: "lift".into(),
            joint_actions: vec![1, 0],
            outcome: "Nash".into(),
            ..Default::default()
        })),
        ("EpisodeControl", cdr_encode(&EpisodeControl {
            header: header(),
            run_id: "run".into(),
            reason: "finished".into(),
            env_name: "table1".into(),
            action_sizes: vec![2, 2],
            spec_json: "{}".into(),
            ..Default::default()
        })),
        ("NodeStatus", cdr_encode(&NodeStatus { header: header(), run_id: "run".into(), node_name: "agent_0".into(), role: "agent".into(), reason: "x".into(), ..Default::default() })),
        ("JointState", cdr_encode(&js)),
    ]
}

/// Decode `bytes` as the type named `name`; an error must say it is a CDR decode error.
fn decode(name: &str, bytes: &[u8]) {
    fn one<T: DeserializeOwned>(bytes: &[u8]) {
        if let Err(e) = cdr_decode::<T>(bytes) {
            assert!(e.0.contains("CDR"), "an error that does not say what failed: {}", e.0);
        }
    }
    match name {
        "SimState" => one::<SimState>(bytes),
        "QValues" => one::<QValues>(bytes),
        "AgentAction" => one::<AgentAction>(bytes),
        "EpisodeControl" => one::<EpisodeControl>(bytes),
        "NodeStatus" => one::<NodeStatus>(bytes),
        "JointState" => one::<JointState>(bytes),
        other => panic!("no such type {other}"),
    }
}

const TYPES: [&str; 6] = ["SimState", "QValues", "AgentAction", "EpisodeControl", "NodeStatus", "JointState"];

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(t in 0..TYPES.len(), mut bytes in proptest::collection::vec(any::<u8>(), 0..600), le in any::<bool>()) {
        if le && bytes.len() >= 2 {
            // Most cases get a valid encapsulation header, so the payload is what is fuzzed.
            bytes[0] = 0;
            bytes[1] = 1;
        }
        decode(TYPES[t], &bytes);
    }

    #[test]
    fn mutated_encodings_never_panic(t in 0..TYPES.len(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..6), cut in any::<usize>(), huge in proptest::option::of((any::<usize>(), any::<bool>()))) {
        let samples = samples();
        let (name, mut bytes) = samples[t].clone();
        for (at, b) in flips {
            let i = at % bytes.len();
            bytes[i] ^= b;
        }
        if let Some((at, max)) = huge {
            // A 4-byte aligned word of the payload (a sequence or string length, or a field)
            // set to a huge count.
            let words = (bytes.len() - 4) / 4;
            if words > 0 {
                let i = 4 + 4 * (at % words);
                let v: u32 = if max { u32::MAX } else { 0x7fff_fff0 };
                bytes[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        if cut % 3 == 0 {
            bytes.truncate(cut % (bytes.len() + 1));
        }
        decode(name, &bytes);
    }
}

#[test]
fn every_huge_length_field_is_an_error_not_an_allocation() {
    // Every aligned word of every sample set to u32::MAX in turn: decoding must fail (or read a
    // valid value) at once, never try to reserve gigabytes.
    for (name, bytes) in samples() {
        for i in (4..bytes.len().saturating_sub(3)).step_by(4) {
            let mut b = bytes.clone();
            b[i..i + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            let t = std::time::Instant::now();
            decode(name, &b);
            assert!(t.elapsed() < std::time::Duration::from_secs(1), "{name}: word {i} set huge took {:?}", t.elapsed());
        }
    }
}

#[test]
fn valid_samples_decode() {
    for (name, bytes) in samples() {
        decode(name, &bytes);
        assert!(match name {
            "SimState" => cdr_decode::<SimState>(&bytes).is_ok(),
            "QValues" => cdr_decode::<QValues>(&bytes).is_ok(),
            "AgentAction" => cdr_decode::<AgentAction>(&bytes).is_ok(),
            "EpisodeControl" => cdr_decode::<EpisodeControl>(&bytes).is_ok(),
            "NodeStatus" => cdr_decode::<NodeStatus>(&bytes).is_ok(),
            _ => cdr_decode::<JointState>(&bytes).is_ok(),
        }, "{name}");
    }
}
