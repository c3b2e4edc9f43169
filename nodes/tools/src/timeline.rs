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

fn stamp(m: &qvec_bag::BagMessage) -> Stamp {
    Stamp { write: m.publish_time as i64, recv: m.log_time as i64 }
}

/// The kinds of step, each timed on its own critical path.
#[derive(Clone, Copy)]
enum Kind {
    WithoutUpdate,
    LearnBeforeActing,
    LearnDuringPhysics,
}

impl Kind {
    /// In the order of the report.
    const REPORTED: [Kind; 3] = [Kind::LearnBeforeActing, Kind::LearnDuringPhysics, Kind::WithoutUpdate];

    fn index(self) -> usize {
        self as usize
    }

    fn name(self) -> &'static str {
        match self {
            Kind::WithoutUpdate => "without an update",
            Kind::LearnBeforeActing => "with an update (learning before acting)",
            Kind::LearnDuringPhysics => "with an update (learning during the physics)",
        }
    }

    /// The segments of its critical path.
    fn phases(self) -> &'static [&'static str] {
        match self {
            Kind::WithoutUpdate | Kind::LearnBeforeActing => &PHASES,
            Kind::LearnDuringPhysics => &OVERLAPPED_PHASES,
        }
    }
}

/// The bag's messages of the control protocol, by step: the first write of each (the sim
/// re-publishes a state whose actions are late) and its receipt at the recorder.
struct Stamps {
    states: BTreeMap<(u64, u64), Stamp>,
    acting: BTreeMap<(u64, u64, u32), Stamp>,
    /// Training parts: first write, and the last part's write and receipt.
    training: BTreeMap<(u64, u64, u32), (i64, Stamp)>,
    actions: BTreeMap<(u64, u64, u32), Stamp>,
    agents: usize,
}

impl Stamps {
    fn read(bag: &Bag) -> Result<Stamps> {
        let mut states: BTreeMap<(u64, u64), Stamp> = BTreeMap::new();
        for m in bag.on_topic("sim_state") {
            let s: SimState = cdr_decode(&m.data)?;
            let e = states.entry((s.episode, s.step)).or_insert(stamp(m));
            if (m.publish_time as i64) < e.write {
                *e = stamp(m);
            }
        }
        let mut acting: BTreeMap<(u64, u64, u32), Stamp> = BTreeMap::new();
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
        Ok(Stamps { states, acting, training, actions, agents })
    }

    /// Every agent's message of step (e, t) in `of`, or None if one is missing.
    fn all<T: Copy>(&self, of: &BTreeMap<(u64, u64, u32), T>, e: u64, t: u64) -> Option<Vec<T>> {
        (0..self.agents as u32).map(|i| of.get(&(e, t, i)).copied()).collect()
    }

    /// The pass of step (e, t) through the nodes, if the step is complete (a state, every
    /// agent's acting Q-values and action, and the next state) and in order.
    fn pass(&self, e: u64, t: u64, s0: &Stamp) -> Option<Pass> {
        let s1 = self.states.get(&(e, t + 1))?;
        let aq = self.all(&self.acting, e, t)?;
        let act = self.all(&self.actions, e, t)?;
        let tq = self.all(&self.training, e, t);
        let c0 = s0.write;
        let c5 = aq.iter().map(|s| s.write).max().unwrap();
        let c7 = act.iter().map(|s| s.write).max().unwrap();
        let c9 = s1.write;
        let first_action = act.iter().map(|s| s.write).min().unwrap();
        let (kind, segments, beside_path) = match &tq {
            None => (Kind::WithoutUpdate, vec![c5 - c0, 0, 0, c7 - c5, c9 - c7], None),
            // Every agent's training parts after its action (a part before any action means
            // the paper's order): learning during the physics.
            Some(tq) if tq.iter().map(|x| x.0).min().unwrap() >= first_action => {
                let c3 = tq.iter().map(|x| x.1.write).max().unwrap();
                (Kind::LearnDuringPhysics, vec![c5 - c0, c7 - c5, c9 - c7], Some(c3 - c7))
            }
            Some(tq) => {
                let (c2, c3) = (tq.iter().map(|x| x.0).max().unwrap(), tq.iter().map(|x| x.1.write).max().unwrap());
                (Kind::LearnBeforeActing, vec![c2 - c0, c3 - c2, c5 - c3, c7 - c5, c9 - c7], None)
            }
        };
        if segments.iter().any(|&d| d < 0) {
            return None; // a re-published state or a resent message out of order: not one pass
        }
        // Per entry of DELIVERIES, the receipts minus the writes.
        let delay = |s: &Stamp| s.recv - s.write;
        let deliveries = [
            vec![delay(s0)],
            tq.iter().flatten().map(|x| delay(&x.1)).collect(),
            aq.iter().map(delay).collect(),
            act.iter().map(delay).collect(),
        ];
        Some(Pass { kind, segments, beside_path, deliveries, step: c9 - c0 })
    }
}

/// One step's pass through the nodes, ns.
struct Pass {
    kind: Kind,
    /// The critical path's segments ([`Kind::phases`]).
    segments: Vec<i64>,
    beside_path: Option<i64>,
    /// Per entry of [`DELIVERIES`], one per message.
    deliveries: [Vec<i64>; 4],
    step: i64,
}

fn us(ns: i64) -> f64 {
    ns as f64 / 1e3
}

/// The passes of one kind of step, us.
#[derive(Default)]
struct Samples {
    /// Per segment of the kind's critical path.
    segments: Vec<Vec<f64>>,
    beside_path: Vec<f64>,
    /// Per entry of [`DELIVERIES`].
    deliveries: [Vec<f64>; 4],
    steps: Vec<f64>,
}

impl Samples {
    fn add(&mut self, p: &Pass) {
        self.segments.resize(p.segments.len(), Vec::new());
        for (v, d) in self.segments.iter_mut().zip(&p.segments) {
            v.push(us(*d));
        }
        self.beside_path.extend(p.beside_path.map(us));
        for (v, d) in self.deliveries.iter_mut().zip(&p.deliveries) {
            v.extend(d.iter().map(|&x| us(x)));
        }
        self.steps.push(us(p.step));
    }

    /// The statistics of one kind of step (None without a step of it).
    fn summary(&self, kind: Kind) -> Option<StepKind> {
        if self.steps.is_empty() {
            return None;
        }
        let mut steps = self.steps.clone();
        steps.sort_by(f64::total_cmp);
        let step_mean = steps.iter().sum::<f64>() / steps.len() as f64;
        // A step without an update has no training segments (always zero): left out.
        let without = matches!(kind, Kind::WithoutUpdate);
        Some(StepKind {
            kind: kind.name().into(),
            steps: steps.len(),
            step_mean_us: step_mean,
            step_p50_us: percentile(&steps, 0.5),
            step_p99_us: percentile(&steps, 0.99),
            phases: kind.phases().iter().zip(&self.segments).filter(|(_, v)| !without || !v.iter().all(|x| *x == 0.0)).map(|(n, v)| stats(n, v, step_mean)).collect(),
            beside_path: match kind {
                Kind::LearnDuringPhysics => vec![stats(BESIDE_PATH[0], &self.beside_path, step_mean)],
                _ => Vec::new(),
            },
            deliveries: DELIVERIES.iter().zip(&self.deliveries).filter(|(_, v)| !v.is_empty()).map(|(n, v)| stats(n, v, step_mean)).collect(),
        })
    }
}

fn stats(name: &str, v: &[f64], step_mean: f64) -> PhaseStats {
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
    let stamps = Stamps::read(bag)?;
    let mut samples: [Samples; 3] = Default::default();
    for (&(e, t), s0) in stamps.states.range((from_episode, 0)..) {
        if let Some(p) = stamps.pass(e, t, s0) {
            samples[p.kind.index()].add(&p);
        }
    }
    let kinds: Vec<StepKind> = Kind::REPORTED.iter().filter_map(|&k| samples[k.index()].summary(k)).collect();
    if kinds.is_empty() {
        bail!("{}: no complete step (a state, every agent's acting Q-values and action, and the next state)", bag.path.display());
    }
    Ok(Timeline { bag: bag.path.display().to_string(), agents: stamps.agents, kinds })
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
                s += &p.row(&p.phase);
            }
            for p in &k.beside_path {
                s += &p.row(&format!("*beside the path:* {}", p.phase));
            }
            s += "\nOne-way deliveries, measured at the recorder:\n\n| message | mean (us) | p50 (us) | p99 (us) | max (us) | share of the mean step |\n|---|---|---|---|---|---|\n";
            for p in &k.deliveries {
                s += &p.row(&p.phase);
            }
            s.push('\n');
        }
        s
    }
}

impl PhaseStats {
    /// Its row of a markdown table, labelled `label`.
    fn row(&self, label: &str) -> String {
        format!("| {label} | {:.0} | {:.0} | {:.0} | {:.0} | {:.1} % |\n", self.mean_us, self.p50_us, self.p99_us, self.max_us, 100.0 * self.share)
    }
}
