//! One control step's timeline, from the timestamps a recorded run already carries.
//!
//! Every message in a bag has two clocks of the same host: the writer's DDS source timestamp
//! (`publish_time`: when the node called write, after building the message) and the recorder's
//! receive time (`log_time`). On one host both are the same clock, so for each step (e, t) the
//! critical path through the nodes can be read off:
//!
//! ```text
//! c0  sim writes SimState(e,t)
//! c2  the last agent writes its first message for (e,t): its training Q-values if an update
//!     is due, else its acting Q-values
//! c3  the last training part is written (the batch's Q-values go out in ~1 KB parts)
//! c5  the last agent writes its acting Q-values
//! c7  the last agent writes its action
//! c9  sim writes SimState(e,t+1)
//! ```
//!
//! With `learn_during_physics` the training parts follow the action (c7 <= c2 <= c3): the path
//! is then c0-c5 (state delivery, observe, Q(s_t)), c5-c7 and c7-c9, and the training exchange
//! runs beside the physics; c3 - c7 (last action to last training part written) is reported
//! beside the path. An update that outlasts the physics shows as a longer c0-c5 at the next
//! step (the state waits for the agent).
//!
//! The five segments c0-c2, c2-c3, c3-c5, c5-c7, c7-c9 are exact and add up to the step. Each
//! holds one DDS delivery and the work the receiver then does (state delivery + observe, and Q
//! on the batch's next states when an update is due; training delivery + update + Q(s_t);
//! acting delivery + operator; action delivery + physics + the next state). How much of a
//! segment is the delivery is estimated apart: the recorder's receipt minus the write, one
//! delivery of that message to a third process on the same host (the agents' own receipts are
//! not recorded). That estimate is an upper bound for the agents' deliveries when the recorder
//! lags (on a loaded machine it can exceed the whole segment). Serialisation happens inside the
//! write and the decode in the receiver, so both are inside the segment's delivery part.

use anyhow::{bail, Result};
use qvec_bag::{cdr_decode, Bag};
use qvec_msgs::{AgentAction, QValues, RosMessage, SimState};
use serde::Serialize;
use std::collections::BTreeMap;

/// The exact segments of the critical path, in order.
pub const PHASES: [&str; 5] = [
    "state delivery + observe (+ Q on the batch's next states)",
    "training Q parts written",
    "training Q delivery + update + Q(s_t)",
    "acting Q delivery + operator + action",
    "action delivery + physics + next state",
];

/// The critical path's segments when the update runs during the physics.
pub const OVERLAPPED_PHASES: [&str; 3] =
    ["state delivery + observe + Q(s_t)", "acting Q delivery + operator + action", "action delivery + physics + next state"];

/// Beside the critical path when the update runs during the physics.
pub const BESIDE_PATH: [&str; 1] = ["last action to last training Q part written (beside the physics)"];

/// One-way deliveries measured at the recorder, per message type.
pub const DELIVERIES: [&str; 4] = ["SimState", "training QValues (last part)", "acting QValues", "AgentAction"];

#[derive(Clone, Debug, Default, Serialize)]
pub struct PhaseStats {
    pub phase: String,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Share of the mean step.
    pub share: f64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct StepKind {
    /// "with an update" or "without an update".
    pub kind: String,
    pub steps: usize,
    pub step_mean_us: f64,
    pub step_p50_us: f64,
    pub step_p99_us: f64,
    pub phases: Vec<PhaseStats>,
    /// Work beside the critical path (share: of the mean step).
    pub beside_path: Vec<PhaseStats>,
    /// Recorder-measured one-way deliveries (share: of the mean step).
    pub deliveries: Vec<PhaseStats>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Timeline {
    pub bag: String,
    pub agents: usize,
    pub kinds: Vec<StepKind>,
}

#[derive(Clone, Copy)]
struct Stamp {
    write: i64,
    recv: i64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// The timeline of every complete step of `bag` from episode `from_episode` on (earlier ones
/// are start-up).
pub fn timeline(bag: &Bag, from_episode: u64) -> Result<Timeline> {
    let stamp = |m: &qvec_bag::BagMessage| Stamp { write: m.publish_time as i64, recv: m.log_time as i64 };
    // Keep the first write of each message (the sim re-publishes a state whose actions are late).
    let mut states: BTreeMap<(u64, u64), Stamp> = BTreeMap::new();
    for m in bag.on_topic("sim_state") {
        let s: SimState = cdr_decode(&m.data)?;
        let e = states.entry((s.episode, s.step)).or_insert(stamp(m));
        if (m.publish_time as i64) < e.write {
            *e = stamp(m);
        }
    }
    let mut acting: BTreeMap<(u64, u64, u32), Stamp> = BTreeMap::new();
    // Training parts: first write, last write and the last part's receipt.
    let mut training: BTreeMap<(u64, u64, u32), (i64, Stamp)> = BTreeMap::new();
    for m in bag.on_topic("q_values") {
        let q: QValues = cdr_decode(&m.data)?;
        let k = (q.episode, q.step, q.agent_id);
        if q.kind == QValues::KIND_ACTING {
            acting.entry(k).or_insert(stamp(m));
        } else {
            let e = training.entry(k).or_insert((m.publish_time as i64, stamp(m)));
            e.0 = e.0.min(m.publish_time as i64);
            if m.publish_time as i64 >= e.1.write {
                e.1 = stamp(m);
            }
        }
    }
    let mut actions: BTreeMap<(u64, u64, u32), Stamp> = BTreeMap::new();
    for m in bag.on_topic("agent_action") {
        let a = AgentAction::decode_recorded(&m.data)?;
        actions.entry((a.episode, a.step, a.agent_id)).or_insert(stamp(m));
    }
    let agents = acting.keys().map(|k| k.2).max().map(|a| a as usize + 1).unwrap_or(0);
    if agents == 0 {
        bail!("{}: no acting Q-values recorded; not a run's bag?", bag.path.display());
    }
    // Per kind (0: without an update, 1: with one before acting, 2: with one during the
    // physics): per segment and per delivery, the values (us); and the steps.
    let names: [&[&str]; 3] = [&PHASES, &PHASES, &OVERLAPPED_PHASES];
    let mut values: [Vec<Vec<f64>>; 3] = names.map(|n| vec![Vec::new(); n.len()]);
    // Beside the path (only steps that learn during the physics have it).
    let mut beside: Vec<f64> = Vec::new();
    let mut delivered: [Vec<Vec<f64>>; 3] = std::array::from_fn(|_| vec![Vec::new(); DELIVERIES.len()]);
    let mut totals: [Vec<f64>; 3] = Default::default();
    let us = |ns: i64| ns as f64 / 1e3;
    for (&(e, t), s0) in &states {
        if e < from_episode {
            continue;
        }
        let Some(s1) = states.get(&(e, t + 1)) else { continue };
        let ids: Vec<u32> = (0..agents as u32).collect();
        let (Some(aq), Some(act)) = (
            ids.iter().map(|&i| acting.get(&(e, t, i)).copied()).collect::<Option<Vec<_>>>(),
            ids.iter().map(|&i| actions.get(&(e, t, i)).copied()).collect::<Option<Vec<_>>>(),
        ) else {
            continue;
        };
        let tq: Option<Vec<(i64, Stamp)>> = ids.iter().map(|&i| training.get(&(e, t, i)).copied()).collect();
        let c0 = s0.write;
        let c5 = aq.iter().map(|s| s.write).max().unwrap();
        let c7 = act.iter().map(|s| s.write).max().unwrap();
        let c9 = s1.write;
        let first_action = act.iter().map(|s| s.write).min().unwrap();
        let (k, segments, beside_path) = match &tq {
            None => (0, vec![c5 - c0, 0, 0, c7 - c5, c9 - c7], None),
            // Every agent's training parts after its action (a part before any action means
            // the paper's order): learning during the physics.
            Some(tq) if tq.iter().map(|x| x.0).min().unwrap() >= first_action => {
                let c3 = tq.iter().map(|x| x.1.write).max().unwrap();
                (2, vec![c5 - c0, c7 - c5, c9 - c7], Some(c3 - c7))
            }
            Some(tq) => {
                let (c2, c3) = (tq.iter().map(|x| x.0).max().unwrap(), tq.iter().map(|x| x.1.write).max().unwrap());
                (1, vec![c2 - c0, c3 - c2, c5 - c3, c7 - c5, c9 - c7], None)
            }
        };
        if segments.iter().any(|&d| d < 0) {
            continue; // a re-published state or a resent message out of order: not one pass
        }
        beside.extend(beside_path.map(us));
        for (v, p) in values[k].iter_mut().zip(&segments) {
            v.push(us(*p));
        }
        let mut d = |i: usize, s: &Stamp| delivered[k][i].push(us(s.recv - s.write));
        d(0, s0);
        if let Some(tq) = &tq {
            tq.iter().for_each(|x| d(1, &x.1));
        }
        aq.iter().for_each(|s| d(2, s));
        act.iter().for_each(|s| d(3, s));
        totals[k].push(us(c9 - c0));
    }
    let stats = |name: &str, v: &[f64], step_mean: f64| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        PhaseStats {
            phase: name.to_string(),
            mean_us: mean,
            p50_us: percentile(&v, 0.5),
            p99_us: percentile(&v, 0.99),
            max_us: v.last().copied().unwrap_or(0.0),
            share: mean / step_mean,
        }
    };
    let mut kinds = Vec::new();
    for k in [1, 2, 0] {
        if totals[k].is_empty() {
            continue;
        }
        let mut tot = totals[k].clone();
        tot.sort_by(f64::total_cmp);
        let step_mean = tot.iter().sum::<f64>() / tot.len() as f64;
        kinds.push(StepKind {
            kind: ["without an update", "with an update (learning before acting)", "with an update (learning during the physics)"][k].into(),
            steps: tot.len(),
            step_mean_us: step_mean,
            step_p50_us: percentile(&tot, 0.5),
            step_p99_us: percentile(&tot, 0.99),
            phases: names[k].iter().zip(&values[k]).filter(|(_, v)| k > 0 || !v.iter().all(|x| *x == 0.0)).map(|(n, v)| stats(n, v, step_mean)).collect(),
            beside_path: if k == 2 { vec![stats(BESIDE_PATH[0], &beside, step_mean)] } else { Vec::new() },
            deliveries: DELIVERIES.iter().zip(&delivered[k]).filter(|(_, v)| !v.is_empty()).map(|(n, v)| stats(n, v, step_mean)).collect(),
        });
    }
    if kinds.is_empty() {
        bail!("{}: no complete step (a state, every agent's acting Q-values and action, and the next state)", bag.path.display());
    }
    Ok(Timeline { bag: bag.path.display().to_string(), agents, kinds })
}

impl Timeline {
    /// Markdown tables, one per kind of step.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        for k in &self.kinds {
            s += &format!(
                "Steps {} ({}): mean {:.0} us, p50 {:.0} us, p99 {:.0} us.\n\n| phase | mean (us) | p50 (us) | p99 (us) | max (us) | share of the mean step |\n|---|---|---|---|---|---|\n",
                k.kind, k.steps, k.step_mean_us, k.step_p50_us, k.step_p99_us
            );
            for p in &k.phases {
                s += &format!("| {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} % |\n", p.phase, p.mean_us, p.p50_us, p.p99_us, p.max_us, 100.0 * p.share);
            }
            for p in &k.beside_path {
                s += &format!("| *beside the path:* {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} % |\n", p.phase, p.mean_us, p.p50_us, p.p99_us, p.max_us, 100.0 * p.share);
            }
            s += "\nOne-way deliveries, measured at the recorder:\n\n| message | mean (us) | p50 (us) | p99 (us) | max (us) | share of the mean step |\n|---|---|---|---|---|---|\n";
            for p in &k.deliveries {
                s += &format!("| {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} % |\n", p.phase, p.mean_us, p.p50_us, p.p99_us, p.max_us, 100.0 * p.share);
            }
            s.push('\n');
        }
        s
    }
}
