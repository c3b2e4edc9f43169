//! The step timeline on a bag with known timestamps: the segments are the differences of the
//! writes on the critical path (the last agent each time), the deliveries the recorder's
//! receipt minus the write, and steps out of order are left out.

use qvec_bag::{Bag, BagWriter, WriterOptions};
use qvec_msgs::{AgentAction, QValues, SimState};

const MS: u64 = 1_000_000;

#[test]
fn segments_follow_the_last_writer_and_add_up_to_the_step() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let mut w = BagWriter::create(&path, &WriterOptions::default()).unwrap();
    let t0 = 1_700_000_000_000 * MS;
    let state = |step: u64| SimState { run_id: "r".into(), episode: 1, step, ..Default::default() };
    let q = |agent: u32, step: u64, kind: u8| QValues { run_id: "r".into(), agent_id: agent, episode: 1, step, kind, ..Default::default() };
    let action = |agent: u32, step: u64| AgentAction { run_id: "r".into(), agent_id: agent, episode: 1, step, ..Default::default() };
    // Step 0 (no update): state at 0 ms, acting Q at 2 and 3 ms, actions at 4 and 5 ms,
    // state 1 at 9 ms. Deliveries to the recorder: 0.5 ms for everything.
    let d = MS / 2;
    w.write_message("/qvec/sim_state", &state(0), t0 + d, t0).unwrap();
    w.write_message("/qvec/q_values", &q(0, 0, QValues::KIND_ACTING), t0 + 2 * MS + d, t0 + 2 * MS).unwrap();
    w.write_message("/qvec/q_values", &q(1, 0, QValues::KIND_ACTING), t0 + 3 * MS + d, t0 + 3 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(0, 0), t0 + 4 * MS + d, t0 + 4 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(1, 0), t0 + 5 * MS + d, t0 + 5 * MS).unwrap();
    // Step 1 (update): state at 9 ms; training parts of agent 0 at 10 and 11 ms, of agent 1 at
    // 10.5 and 12 ms; acting at 15 and 16 ms; actions at 17 and 17.5 ms; state 2 at 20 ms.
    let s1 = t0 + 9 * MS;
    w.write_message("/qvec/sim_state", &state(1), s1 + d, s1).unwrap();
    for (agent, at) in [(0, 10 * MS), (0, 11 * MS), (1, 21 * MS / 2), (1, 12 * MS)] {
        w.write_message("/qvec/q_values", &q(agent, 1, QValues::KIND_TRAINING), t0 + at + d, t0 + at).unwrap();
    }
    w.write_message("/qvec/q_values", &q(0, 1, QValues::KIND_ACTING), t0 + 15 * MS + d, t0 + 15 * MS).unwrap();
    w.write_message("/qvec/q_values", &q(1, 1, QValues::KIND_ACTING), t0 + 16 * MS + d, t0 + 16 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(0, 1), t0 + 17 * MS + d, t0 + 17 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(1, 1), t0 + 35 * MS / 2 + d, t0 + 35 * MS / 2).unwrap();
    w.write_message("/qvec/sim_state", &state(2), t0 + 20 * MS + d, t0 + 20 * MS).unwrap();
    // Step 2 (update during the physics): acting at 22 and 23 ms, actions at 24 and 24.5 ms,
    // training parts of agent 0 at 25 and 26 ms, of agent 1 at 25.5 and 27 ms; state 3 at 30 ms.
    w.write_message("/qvec/q_values", &q(0, 2, QValues::KIND_ACTING), t0 + 22 * MS + d, t0 + 22 * MS).unwrap();
    w.write_message("/qvec/q_values", &q(1, 2, QValues::KIND_ACTING), t0 + 23 * MS + d, t0 + 23 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(0, 2), t0 + 24 * MS + d, t0 + 24 * MS).unwrap();
    w.write_message("/qvec/agent_action", &action(1, 2), t0 + 49 * MS / 2 + d, t0 + 49 * MS / 2).unwrap();
    for (agent, at) in [(0, 25 * MS), (0, 26 * MS), (1, 51 * MS / 2), (1, 27 * MS)] {
        w.write_message("/qvec/q_values", &q(agent, 2, QValues::KIND_TRAINING), t0 + at + d, t0 + at).unwrap();
    }
    w.write_message("/qvec/sim_state", &state(3), t0 + 30 * MS + d, t0 + 30 * MS).unwrap();
    // A re-published state 1 later than the first: ignored (the first write counts).
    w.write_message("/qvec/sim_state", &state(1), t0 + 19 * MS, t0 + 19 * MS).unwrap();
    w.finish().unwrap();

    let t = qvec_tools::timeline::timeline(&Bag::open(&path).unwrap(), 0).unwrap();
    assert_eq!(t.agents, 2);
    let with = t.kinds.iter().find(|k| k.kind == "with an update (learning before acting)").unwrap();
    let without = t.kinds.iter().find(|k| k.kind == "without an update").unwrap();
    let overlapped = t.kinds.iter().find(|k| k.kind == "with an update (learning during the physics)").unwrap();
    assert_eq!((with.steps, without.steps, overlapped.steps), (1, 1, 1));
    let us: Vec<f64> = with.phases.iter().map(|p| p.mean_us).collect();
    // c0 9, c2 10.5 (last first write), c3 12, c5 16, c7 17.5, c9 20 ms.
    assert_eq!(us, vec![1500.0, 1500.0, 4000.0, 1500.0, 2500.0], "{:?}", with.phases);
    assert_eq!(with.step_mean_us, 11_000.0);
    assert!((with.phases.iter().map(|p| p.share).sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(with.deliveries.iter().all(|p| p.mean_us == 500.0), "{:?}", with.deliveries);
    // Without an update: c0 0, c2 = c5 = 3, c7 5, c9 9 ms.
    let us: Vec<f64> = without.phases.iter().map(|p| p.mean_us).collect();
    assert_eq!(us, vec![3000.0, 2000.0, 4000.0], "{:?}", without.phases);
    // During the physics: c0 20, c5 23, c7 24.5, c9 30 ms; the last training part at 27 ms.
    let us: Vec<f64> = overlapped.phases.iter().map(|p| p.mean_us).collect();
    assert_eq!(us, vec![3000.0, 1500.0, 5500.0], "{:?}", overlapped.phases);
    assert_eq!(overlapped.beside_path.iter().map(|p| p.mean_us).collect::<Vec<_>>(), vec![2500.0]);
    assert!(with.beside_path.is_empty() && without.beside_path.is_empty());
}
