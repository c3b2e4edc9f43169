//! The action-selection operators P of section II: a* = P{Q(s, .)}.
//!
//! A Q-vector for one state is n tables, `q[i][j]` = Q^i(s, joint action j), joint actions
//! numbered as in [`JointSpace`]. Every operator returns one joint action, and how it got there.
//!
//! **Ties.** Where several joint actions are optimal (several argmax entries, several maximin
//! actions, several pure equilibria) the choice is random among them, as in the paper: each
//! candidate j gets the priority [`DrawKey::u64`]`(TieBreak, j)` and the highest wins. Every
//! agent holds the same key, so every process picks the same joint action without exchanging
//! anything beyond the Q-values. With a key of (run seed, episode, step, sample)
//! ([`TieBreak::PerStep`]) the pick is uniform and fresh at every state; with one key per run
//! ([`TieBreak::PerRun`]) the priorities are one random order of the joint actions, a
//! convention that picks the same equilibrium wherever the same ones compete. With
//! [`TieBreak::Leader`] one agent drawn per run chooses among several pure equilibria by its
//! own values before the order applies ([`select_led`]; the leader sees only the Q-vector every
//! agent holds, so the choice stays shared).
//! Values are compared exactly (no epsilon) for Max and Maximin; Nash takes a tolerance.
//!
//! **No pure equilibrium** (matching pennies): P_nash falls back to the joint action of least
//! maximum regret, argmin_a max_i [max_{a'_i} Q^i(a'_i, a_-i) - Q^i(a)], i.e. the pure profile
//! that is an epsilon-equilibrium for the smallest epsilon (ties drawn as above). It always
//! exists, costs the same O(n |A|) as the equilibrium search, and equals a pure Nash
//! equilibrium whenever one exists, so the fallback is the same rule with the tolerance relaxed.
//! The outcome's kind says [`OutcomeKind::NoPureNash`] so that callers count and log it.

use crate::draw::{DrawKey, Purpose};
use crate::space::JointSpace;
use crate::strategies::{self, Strategy, Welfare};
pub use crate::strategies::max_regret;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Operator {
    /// P_max: agent i takes its own component of argmax_a Q^i(a).
    Max,
    /// P_nash: a pure-strategy Nash equilibrium of the stage game Q.
    Nash,
    /// P_mm: a*_i = argmax_{a_i} min_{a_-i} Q^i(a_i, a_-i).
    Maximin,
    /// Not one of the paper's: the welfare maximum a* = argmax_a sum_i Q^i(a), a cooperative
    /// reference (every agent maximises the team's total, exchanged like the others).
    Welfare,
    /// Not one of the paper's: the correlated equilibrium of Q maximising the agents' summed
    /// expected value (Greenwald & Hall's uCE-Q), a* sampled from it ([`crate::strategies`]).
    CeUtilitarian,
    /// The correlated equilibrium maximising the smallest expected value (eCE-Q).
    CeEgalitarian,
    /// A mixed Nash equilibrium of the two-player stage game (the one of largest summed value),
    /// a* sampled from it. Two agents only.
    NashMixed,
}

/// Which key ranks tied candidates (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TieBreak {
    /// A fresh uniform draw at every state (acting) and every batch sample (targets).
    PerStep,
    /// One random priority order of the joint actions per run seed. Where a stage game has
    /// two symmetric equilibria at every state of a path (one arm lifts, either arm), a fresh
    /// draw per step switches between them step by step; the fixed order follows one.
    PerRun,
    /// As `PerRun`, and where a state has several pure equilibria, one agent drawn from the run
    /// seed (the leader) picks the one it values most; the per-run order breaks what is left.
    /// With several actions per arm, one equilibrium "the left arm lifts" is several joint
    /// actions (the elbow variants) and which variant the learned Q-values make an equilibrium
    /// changes from state to state, so a fixed order of joint actions alone switches between
    /// "left lifts" and "right lifts" along a path. The leader's values tell the two apart by
    /// the cost of a lift, far above the noise between variants.
    Leader,
}

impl TieBreak {
    /// The key of the draw when acting at (episode, step).
    pub fn acting_key(self, seed: u64, episode: u64, step: u64) -> DrawKey {
        match self {
            TieBreak::PerStep => DrawKey::acting(seed, episode, step),
            TieBreak::PerRun | TieBreak::Leader => DrawKey::per_run(seed),
        }
    }
    /// The agent whose values choose among equilibria (`Leader`), drawn from the run seed.
    pub fn leader(self, seed: u64, n_agents: usize) -> Option<usize> {
        (self == TieBreak::Leader).then(|| DrawKey::per_run(seed).below(Purpose::TieBreak, LEADER_SUB, n_agents))
    }
    /// The key of the draw for sample `sample` of training batch `update`.
    pub fn training_key(self, seed: u64, update: u64, sample: u64) -> DrawKey {
        match self {
            TieBreak::PerStep => DrawKey::training(seed, update, sample),
            TieBreak::PerRun | TieBreak::Leader => DrawKey::per_run(seed),
        }
    }
}

/// `sub` of the leader draw, apart from the per-agent tie-break subs (agent indices).
const LEADER_SUB: u64 = u32::MAX as u64;

impl Operator {
    /// The operators that choose one joint action: the paper's three and the welfare baseline.
    pub const ALL: [Operator; 4] = [Operator::Max, Operator::Nash, Operator::Maximin, Operator::Welfare];
    /// The operators that choose a distribution over joint actions ([`crate::strategies`]).
    pub const STRATEGIES: [Operator; 3] = [Operator::CeUtilitarian, Operator::CeEgalitarian, Operator::NashMixed];
    /// Every operator.
    pub const EVERY: [Operator; 7] = [
        Operator::Max,
        Operator::Nash,
        Operator::Maximin,
        Operator::Welfare,
        Operator::CeUtilitarian,
        Operator::CeEgalitarian,
        Operator::NashMixed,
    ];
    /// The paper's three (section II).
    pub const PAPER: [Operator; 3] = [Operator::Max, Operator::Nash, Operator::Maximin];
    pub fn name(self) -> &'static str {
        match self {
            Operator::Max => "max",
            Operator::Nash => "nash",
            Operator::Maximin => "maximin",
            Operator::Welfare => "welfare",
            Operator::CeUtilitarian => "ce_utilitarian",
            Operator::CeEgalitarian => "ce_egalitarian",
            Operator::NashMixed => "nash_mixed",
        }
    }
    /// Whether the operator's choice is a distribution (sampled when acting, its expectation in
    /// the targets).
    pub fn is_mixed(self) -> bool {
        Operator::STRATEGIES.contains(&self)
    }
    /// The most agents the operator handles (`None`: any number).
    pub fn max_agents(self) -> Option<usize> {
        (self == Operator::NashMixed).then_some(2)
    }
}

impl fmt::Display for Operator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Operator {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "max" => Ok(Operator::Max),
            "nash" => Ok(Operator::Nash),
            "maximin" | "mm" => Ok(Operator::Maximin),
            other => Operator::EVERY.into_iter().find(|o| o.name() == other).ok_or_else(|| {
                format!("unknown operator {other:?}; expected one of {}", Operator::EVERY.map(Operator::name).join(", "))
            }),
        }
    }
}

/// How an operator reached its joint action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutcomeKind {
    /// Exactly one optimal choice everywhere it mattered.
    Unique,
    /// Several optimal choices; one was drawn with the shared tie-break.
    Tie,
    /// P_nash only: the stage game has no pure equilibrium; least-maximum-regret fallback
    /// (nash_mixed: support enumeration found no equilibrium, a degenerate game; the same
    /// fallback).
    NoPureNash,
    /// A distribution operator: its distribution has several joint actions; one was sampled
    /// with the shared draw.
    Mixed,
}

impl OutcomeKind {
    pub const ALL: [OutcomeKind; 4] = [OutcomeKind::Unique, OutcomeKind::Tie, OutcomeKind::NoPureNash, OutcomeKind::Mixed];
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Outcome {
    /// The selected joint action (index into the joint space).
    pub joint: usize,
    pub kind: OutcomeKind,
    /// For Nash: number of pure equilibria (0 when falling back). For Max and Maximin: the
    /// largest number of tied candidates any agent drew from. For Welfare: the number of joint
    /// actions of maximal total. For the distribution operators: the support's size.
    pub candidates: usize,
}

/// a* = P{q} for one state. `q[i]` is agent i's table over all joint actions.
pub fn select(op: Operator, space: &JointSpace, q: &[&[f32]], key: DrawKey, nash_tolerance: f32) -> Outcome {
    select_led(op, space, q, key, nash_tolerance, None)
}

/// [`select`] where `leader` (see [`TieBreak::Leader`]) chooses among several pure equilibria.
pub fn select_led(
    op: Operator,
    space: &JointSpace,
    q: &[&[f32]],
    key: DrawKey,
    nash_tolerance: f32,
    leader: Option<usize>,
) -> Outcome {
    select_sampled(op, space, q, key, key, nash_tolerance, leader)
}

/// [`select_led`] with the draw that samples a distribution operator's joint action keyed
/// apart from the tie-break: acting samples afresh at every step even where ties are broken
/// by one key per run.
pub fn select_sampled(
    op: Operator,
    space: &JointSpace,
    q: &[&[f32]],
    key: DrawKey,
    sample_key: DrawKey,
    nash_tolerance: f32,
    leader: Option<usize>,
) -> Outcome {
    debug_assert_eq!(q.len(), space.n_agents());
    debug_assert!(q.iter().all(|t| t.len() == space.len()));
    match op {
        Operator::Max => select_max(space, q, key),
        Operator::Nash => select_nash(space, q, key, nash_tolerance, leader),
        Operator::Maximin => select_maximin(space, q, key),
        Operator::Welfare => select_welfare(q, key),
        Operator::CeUtilitarian | Operator::CeEgalitarian | Operator::NashMixed => {
            strategy_outcome(&strategy(op, space, q, key).expect("a distribution operator"), sample_key)
        }
    }
}

/// The distribution a distribution operator chooses on `q` (ties by `key`); `None` for the
/// operators that choose one joint action.
pub fn strategy(op: Operator, space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Option<Strategy> {
    strategy_with(op, space, q, key, true)
}

/// [`strategy`] for a training target: the same distribution, without telling whether the
/// tie-break decided ([`strategies::correlated_with`]).
pub fn strategy_for_target(op: Operator, space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Option<Strategy> {
    strategy_with(op, space, q, key, false)
}

fn strategy_with(op: Operator, space: &JointSpace, q: &[&[f32]], key: DrawKey, detect_ties: bool) -> Option<Strategy> {
    match op {
        Operator::CeUtilitarian => Some(strategies::correlated_with(space, q, Welfare::Utilitarian, key, detect_ties)),
        Operator::CeEgalitarian => Some(strategies::correlated_with(space, q, Welfare::Egalitarian, key, detect_ties)),
        Operator::NashMixed => Some(strategies::mixed_nash(space, q, key)),
        _ => None,
    }
}

/// A distribution operator's outcome: the joint action drawn from `st` with `sample_key`.
pub fn strategy_outcome(st: &Strategy, sample_key: DrawKey) -> Outcome {
    Outcome { joint: st.sample_with(sample_key), kind: strategy_kind(st), candidates: st.support() }
}

/// How a distribution operator reached its distribution, in the pure operators' terms.
pub fn strategy_kind(st: &Strategy) -> OutcomeKind {
    if st.fallback {
        OutcomeKind::NoPureNash
    } else if st.tied {
        OutcomeKind::Tie
    } else if st.support() > 1 {
        OutcomeKind::Mixed
    } else {
        OutcomeKind::Unique
    }
}

/// Batched form for training targets: `q[i]` is agent i's [batch, |A|] row-major table; sample
/// b uses the draw key `key_of(b)`. Returns one joint action per sample.
pub fn select_batch(
    op: Operator,
    space: &JointSpace,
    q: &[&[f32]],
    batch: usize,
    key_of: impl Fn(u64) -> DrawKey,
    nash_tolerance: f32,
    leader: Option<usize>,
) -> Vec<Outcome> {
    let m = space.len();
    let mut rows: Vec<&[f32]> = Vec::with_capacity(q.len());
    (0..batch)
        .map(|b| {
            rows.clear();
            rows.extend(q.iter().map(|t| &t[b * m..(b + 1) * m]));
            select_led(op, space, &rows, key_of(b as u64), nash_tolerance, leader)
        })
        .collect()
}

/// The candidate of highest shared priority; `sub` separates the draws of one selection.
fn pick(candidates: &[usize], key: DrawKey, sub: u64) -> usize {
    match candidates {
        [only] => *only,
        _ => *candidates
            .iter()
            .max_by_key(|&&j| key.u64(Purpose::TieBreak, (sub << 32) | j as u64))
            .expect("a selection has at least one candidate"),
    }
}

/// Indices of the maximum of `values` (exact comparison), ascending. NaN never wins; if every
/// value is NaN (which the nodes reject before it gets here) all indices tie, so no caller panics.
fn argmax_all(values: impl Iterator<Item = f32>, out: &mut Vec<usize>) {
    out.clear();
    let mut best = f32::NEG_INFINITY;
    let mut count = 0;
    for (j, v) in values.enumerate() {
        count += 1;
        if v > best {
            best = v;
            out.clear();
            out.push(j);
        } else if v == best {
            out.push(j);
        }
    }
    if out.is_empty() {
        out.extend(0..count);
    }
}

fn select_max(space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Outcome {
    let mut joint = 0;
    let mut widest = 1;
    let mut best = Vec::new();
    for (i, table) in q.iter().enumerate() {
        argmax_all(table.iter().copied(), &mut best);
        widest = widest.max(best.len());
        let a_max_i = pick(&best, key, i as u64);
        joint = space.with_component(joint, i, space.component(a_max_i, i));
    }
    Outcome { joint, kind: if widest > 1 { OutcomeKind::Tie } else { OutcomeKind::Unique }, candidates: widest }
}

fn select_maximin(space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Outcome {
    let mut joint = 0;
    let mut widest = 1;
    let mut best = Vec::new();
    for (i, table) in q.iter().enumerate() {
        let k = space.sizes()[i];
        let mut worst = vec![f32::INFINITY; k];
        for (j, &v) in table.iter().enumerate() {
            let a_i = space.component(j, i);
            worst[a_i] = worst[a_i].min(v);
        }
        argmax_all(worst.into_iter(), &mut best);
        widest = widest.max(best.len());
        joint = space.with_component(joint, i, pick(&best, key, i as u64));
    }
    Outcome { joint, kind: if widest > 1 { OutcomeKind::Tie } else { OutcomeKind::Unique }, candidates: widest }
}

fn select_welfare(q: &[&[f32]], key: DrawKey) -> Outcome {
    let mut best = Vec::new();
    // Summed in agent order, the same in every process (f32 addition is not associative).
    argmax_all((0..q[0].len()).map(|j| q.iter().map(|t| t[j]).sum::<f32>()), &mut best);
    let kind = if best.len() > 1 { OutcomeKind::Tie } else { OutcomeKind::Unique };
    Outcome { joint: pick(&best, key, 0), kind, candidates: best.len() }
}

fn select_nash(space: &JointSpace, q: &[&[f32]], key: DrawKey, tolerance: f32, leader: Option<usize>) -> Outcome {
    let regret = max_regret(space, q);
    let equilibria = within(&regret, tolerance);
    if !equilibria.is_empty() {
        let kind = if equilibria.len() > 1 { OutcomeKind::Tie } else { OutcomeKind::Unique };
        let mut led = Vec::new();
        let chosen = match leader {
            Some(l) if equilibria.len() > 1 => {
                argmax_all(equilibria.iter().map(|&j| q[l][j]), &mut led);
                led.iter_mut().for_each(|k| *k = equilibria[*k]);
                &led
            }
            _ => &equilibria,
        };
        return Outcome { joint: pick(chosen, key, 0), kind, candidates: equilibria.len() };
    }
    let mut least = Vec::new();
    argmax_all(regret.iter().map(|r| -r), &mut least);
    Outcome { joint: pick(&least, key, 0), kind: OutcomeKind::NoPureNash, candidates: 0 }
}

/// Every joint action `op` may choose on the tables `q` under some tie-break, ascending: what
/// [`select`] picks from, with values within `tolerance` of the best counted as ties (a game
/// measured by simulation is not exact). Max and Maximin: the product of each agent's
/// candidates; Nash: the pure equilibria (regret <= tolerance), else the least-regret joint
/// actions; Welfare: the joint actions of maximal total. The leader refinement of
/// [`TieBreak::Leader`] is not applied: any equilibrium is a Nash choice.
pub fn choices(op: Operator, space: &JointSpace, q: &[&[f32]], tolerance: f32) -> Vec<usize> {
    let near_best = |values: &[f32]| -> Vec<usize> {
        let best = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        (0..values.len()).filter(|&j| values[j] >= best - tolerance).collect()
    };
    // Per agent, a value for each of its own actions; the product of the near-best sets.
    let product = |own_value: &dyn Fn(usize, &[f32], usize) -> f32| -> Vec<usize> {
        let sets: Vec<Vec<usize>> = q
            .iter()
            .enumerate()
            .map(|(i, t)| near_best(&(0..space.sizes()[i]).map(|a| own_value(i, t, a)).collect::<Vec<_>>()))
            .collect();
        (0..space.len()).filter(|&j| sets.iter().enumerate().all(|(i, set)| set.contains(&space.component(j, i)))).collect()
    };
    let over_line = |i: usize, t: &[f32], a: usize, f: fn(f32, f32) -> f32, init: f32| {
        (0..space.len()).filter(|&j| space.component(j, i) == a).map(|j| t[j]).fold(init, f)
    };
    match op {
        Operator::Max => product(&|i, t, a| over_line(i, t, a, f32::max, f32::NEG_INFINITY)),
        Operator::Maximin => product(&|i, t, a| over_line(i, t, a, f32::min, f32::INFINITY)),
        Operator::Nash => {
            let regret = max_regret(space, q);
            let eq = within(&regret, tolerance);
            if eq.is_empty() {
                near_best(&regret.iter().map(|r| -r).collect::<Vec<_>>())
            } else {
                eq
            }
        }
        Operator::Welfare => near_best(&(0..space.len()).map(|j| q.iter().map(|t| t[j]).sum::<f32>()).collect::<Vec<_>>()),
        // The support of the distribution chosen under one fixed tie-break.
        Operator::CeUtilitarian | Operator::CeEgalitarian | Operator::NashMixed => {
            let st = strategy(op, space, q, DrawKey::per_run(0)).expect("a distribution operator");
            (0..space.len()).filter(|&j| st.sigma[j] > 0.0).collect()
        }
    }
}

/// Every pure equilibrium (regret <= tolerance), ascending. For tests, probes and logs.
pub fn pure_equilibria(space: &JointSpace, q: &[&[f32]], tolerance: f32) -> Vec<usize> {
    within(&max_regret(space, q), tolerance)
}

/// Joint actions whose maximum regret is at most `tolerance`, ascending.
fn within(regret: &[f32], tolerance: f32) -> Vec<usize> {
    (0..regret.len()).filter(|&j| regret[j] <= tolerance).collect()
}
