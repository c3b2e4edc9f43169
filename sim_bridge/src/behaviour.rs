//! What the arms did in an evaluation episode, and whether that is what the paper expects.
//!
//! The behaviour is read from the per-step time series of the episode (step 0 = the reset state,
//! then one value per control step), the scene's diagnostics `left_j2_travel`,
//! `right_j2_travel` (rad of joint-2 elevation from the reset pose), `pot_height` (m) and
//! `tilt_deg`:
//!
//! - an arm **lifted** when its joint-2 travel reaches [`Thresholds::lifted`] (0.1 rad of the
//!   0.45 rad soft limit: 8 steps of the lift action at 0.0125 rad/step; a holding arm that the
//!   pot drags moves a few hundredths at most). Joint 3 does not count: the cost c^i is paid
//!   for joint 2 and joint 3 alone barely raises the grip;
//! - an arm's **lift phase** starts at the first step its travel exceeds
//!   [`Thresholds::start`] (0.03 rad) and has **mostly finished** at the first step its travel
//!   reaches [`Thresholds::finished`] (80 %) of the largest travel it reaches in the episode;
//! - no arm lifted: [`Behaviour::NoArm`]; one: [`Behaviour::Left`] / [`Behaviour::Right`];
//!   both: [`Behaviour::OneThenOther`] when the later arm's lift starts no earlier than the step
//!   the earlier arm's lift has mostly finished, else [`Behaviour::Both`] (overlapping phases).
//!
//! Pot height and tilt do not enter the class; they are reported beside it. Several episodes:
//! each is classified, the run's behaviour is the most frequent class (ties: the earliest
//! episode's).
//!
//! The success rule of issue 6 (the paper's Tables I-III and section IV-B) is [`EXPECTED`], the
//! one table the reproduction script asks through `sim_bridge classify --expect CELL`.

use anyhow::{anyhow, bail, Context, Result};
use qvec_core::env::Environment;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arm {
    Left,
    Right,
}

impl Arm {
    pub fn other(self) -> Arm {
        match self {
            Arm::Left => Arm::Right,
            Arm::Right => Arm::Left,
        }
    }
    fn index(self) -> usize {
        match self {
            Arm::Left => 0,
            Arm::Right => 1,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Arm::Left => "left",
            Arm::Right => "right",
        }
    }
}

/// What the two arms did in one episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Behaviour {
    NoArm,
    Left,
    Right,
    Both,
    /// Both lifted, the second only after the first had mostly finished.
    OneThenOther { first: Arm },
}

impl Behaviour {
    /// Machine-readable name: no_arm, left, right, both, left_then_right, right_then_left.
    pub fn code(&self) -> &'static str {
        match self {
            Behaviour::NoArm => "no_arm",
            Behaviour::Left => "left",
            Behaviour::Right => "right",
            Behaviour::Both => "both",
            Behaviour::OneThenOther { first: Arm::Left } => "left_then_right",
            Behaviour::OneThenOther { first: Arm::Right } => "right_then_left",
        }
    }

    pub fn parse(s: &str) -> Result<Behaviour> {
        Ok(match s {
            "no_arm" => Behaviour::NoArm,
            "left" => Behaviour::Left,
            "right" => Behaviour::Right,
            "both" => Behaviour::Both,
            "left_then_right" => Behaviour::OneThenOther { first: Arm::Left },
            "right_then_left" => Behaviour::OneThenOther { first: Arm::Right },
            _ => bail!("unknown behaviour {s:?}; expected no_arm, left, right, both, left_then_right or right_then_left"),
        })
    }
}

impl fmt::Display for Behaviour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Behaviour::NoArm => write!(f, "no arm"),
            Behaviour::Left => write!(f, "left"),
            Behaviour::Right => write!(f, "right"),
            Behaviour::Both => write!(f, "both"),
            Behaviour::OneThenOther { first } => write!(f, "{} then {}", first.name(), first.other().name()),
        }
    }
}

/// The thresholds of the classification (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// Joint-2 travel (rad) at which an arm counts as lifted.
    pub lifted: f64,
    /// Joint-2 travel (rad) above which an arm's lift phase has started.
    pub start: f64,
    /// Share of an arm's largest travel at which its lift phase has mostly finished.
    pub finished: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self { lifted: 0.1, start: 0.03, finished: 0.8 }
    }
}

/// Per-step time series of one episode (index = step; all the same length).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    pub left_j2: Vec<f64>,
    pub right_j2: Vec<f64>,
    pub pot_height: Vec<f64>,
    pub tilt_deg: Vec<f64>,
}

impl Series {
    fn j2(&self, arm: Arm) -> &[f64] {
        match arm {
            Arm::Left => &self.left_j2,
            Arm::Right => &self.right_j2,
        }
    }

    /// Append the step's diagnostics (named by [`crate::DIAGNOSTICS`] or the recorded names).
    pub fn push_diagnostics(&mut self, names: &[String], values: &[f64]) -> Result<()> {
        let get = |n: &str| -> Result<f64> {
            let i = names.iter().position(|x| x == n).ok_or_else(|| anyhow!("diagnostic {n:?} missing (have {names:?})"))?;
            values.get(i).copied().ok_or_else(|| anyhow!("diagnostic {n:?} has no value ({} values for {} names)", values.len(), names.len()))
        };
        self.left_j2.push(get("left_j2_travel")?);
        self.right_j2.push(get("right_j2_travel")?);
        self.pot_height.push(get("pot_height")?);
        self.tilt_deg.push(get("tilt_deg")?);
        Ok(())
    }
}

/// One episode's class and what it was read from.
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    pub behaviour: Behaviour,
    pub max_travel: [f64; 2],
    pub lifted: [bool; 2],
    /// Step each arm's lift phase started / mostly finished (None: never).
    pub start_step: [Option<usize>; 2],
    pub finish_step: [Option<usize>; 2],
    pub final_height: f64,
    pub final_tilt_deg: f64,
    pub max_height: f64,
    pub max_tilt_deg: f64,
}

fn last(v: &[f64]) -> f64 {
    v.last().copied().unwrap_or(f64::NAN)
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

/// Classify one episode (see the module docs for the rule).
pub fn classify(s: &Series, th: &Thresholds) -> Classification {
    let arms = [Arm::Left, Arm::Right];
    let mut c = Classification {
        behaviour: Behaviour::NoArm,
        max_travel: [0.0; 2],
        lifted: [false; 2],
        start_step: [None; 2],
        finish_step: [None; 2],
        final_height: last(&s.pot_height),
        final_tilt_deg: last(&s.tilt_deg),
        max_height: max(&s.pot_height),
        max_tilt_deg: max(&s.tilt_deg),
    };
    for arm in arms {
        let j2 = s.j2(arm);
        let m = j2.iter().copied().fold(0.0f64, f64::max);
        let a = arm.index();
        c.max_travel[a] = m;
        c.lifted[a] = m >= th.lifted;
        c.start_step[a] = j2.iter().position(|&x| x > th.start);
        c.finish_step[a] = if c.start_step[a].is_some() { j2.iter().position(|&x| x >= th.finished * m) } else { None };
    }
    c.behaviour = match c.lifted {
        [false, false] => Behaviour::NoArm,
        [true, false] => Behaviour::Left,
        [false, true] => Behaviour::Right,
        [true, true] => {
            // Both started (lifted >= start), so both steps exist.
            let (sl, sr) = (c.start_step[0].unwrap_or(0), c.start_step[1].unwrap_or(0));
            let first = if sl < sr {
                Some(Arm::Left)
            } else if sr < sl {
                Some(Arm::Right)
            } else {
                None
            };
            match first {
                Some(f) if c.start_step[f.other().index()].unwrap_or(0) >= c.finish_step[f.index()].unwrap_or(usize::MAX) => {
                    Behaviour::OneThenOther { first: f }
                }
                _ => Behaviour::Both,
            }
        }
    };
    c
}

/// One evaluation episode: its series and the returns per arm.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub episode: u64,
    pub series: Series,
    pub returns: Vec<f64>,
}

/// The episodes of a recorded evaluation (SimState diagnostics and rewards).
pub fn episodes_from_bag(bag: &qvec_nodes::bag::Bag) -> Result<Vec<Episode>> {
    let states = qvec_nodes::bag::summary::sim_states(bag)?;
    anyhow::ensure!(!states.is_empty(), "{}: no SimState messages", bag.path.display());
    let mut out: BTreeMap<u64, Episode> = BTreeMap::new();
    for ((e, t), s) in &states {
        let ep = out.entry(*e).or_insert_with(|| Episode { episode: *e, series: Series::default(), returns: vec![0.0; s.rewards.len().max(2)] });
        ep.series.push_diagnostics(&s.diagnostic_names, &s.diagnostics).with_context(|| format!("episode {e} step {t}"))?;
        if *t > 0 {
            for (i, r) in s.rewards.iter().enumerate() {
                ep.returns[i] += *r as f64;
            }
        }
    }
    Ok(out.into_values().collect())
}

/// The episodes of a sim joint log (`episode,step,joint,a_0,a_1,r_0,r_1`), re-simulated in the
/// scene `cfg` with env seed `seed` to get the diagnostics (resets are a function of (seed,
/// episode), so this is the run the log came from on the same build). Returns are the logged
/// rewards.
pub fn episodes_from_joint_log(path: &Path, cfg: crate::SceneConfig, seed: u64) -> Result<Vec<Episode>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or_else(|| anyhow!("{}: empty", path.display()))?.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).ok_or_else(|| anyhow!("{}: no column {n:?} in {header:?}", path.display()));
    let (ce, ct, a0, a1, r0, r1) = (col("episode")?, col("step")?, col("a_0")?, col("a_1")?, col("r_0")?, col("r_1")?);
    let mut rows: BTreeMap<u64, BTreeMap<u64, ([usize; 2], [f64; 2])>> = BTreeMap::new();
    for (n, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| f.get(i).copied().ok_or_else(|| anyhow!("{}:{}: too few columns", path.display(), n + 2));
        let num = |i: usize| -> Result<f64> { parse(i)?.trim().parse::<f64>().map_err(|e| anyhow!("{}:{}: {e}", path.display(), n + 2)) };
        let e = num(ce)? as u64;
        let t = num(ct)? as u64;
        rows.entry(e).or_default().insert(t, ([num(a0)? as usize, num(a1)? as usize], [num(r0)?, num(r1)?]));
    }
    anyhow::ensure!(!rows.is_empty(), "{}: no steps logged", path.display());
    let mut env = crate::TwoArmLift::new(cfg, seed).map_err(|e| anyhow!("{e}"))?;
    let names: Vec<String> = env.spec().diagnostics.clone();
    let mut out = Vec::new();
    for (e, steps) in rows {
        env.reset(e).map_err(|err| anyhow!("reset of episode {e}: {err}"))?;
        let mut ep = Episode { episode: e, series: Series::default(), returns: vec![0.0; 2] };
        ep.series.push_diagnostics(&names, &env.diagnostics())?;
        for (expect, (t, (a, r))) in steps.into_iter().enumerate() {
            anyhow::ensure!(t == expect as u64, "{}: episode {e} has no step {expect} (next logged: {t})", path.display());
            let res = env.step(&a).map_err(|err| anyhow!("episode {e} step {t}: {err}"))?;
            ep.series.push_diagnostics(&names, &res.diagnostics)?;
            ep.returns[0] += r[0];
            ep.returns[1] += r[1];
        }
        out.push(ep);
    }
    Ok(out)
}

/// The expected behaviours per cell (issue 6, from the paper's Tables I-III and section IV-B):
/// (cell, description, accepted behaviours).
pub const EXPECTED: [(&str, &str, &[Behaviour]); 6] = [
    ("case1-max", "no arm", &[Behaviour::NoArm]),
    (
        "case1-nash",
        "one arm (either), or one then the other",
        &[Behaviour::Left, Behaviour::Right, Behaviour::OneThenOther { first: Arm::Left }, Behaviour::OneThenOther { first: Arm::Right }],
    ),
    ("case1-maximin", "both", &[Behaviour::Both]),
    ("case2-max", "left", &[Behaviour::Left]),
    ("case2-nash", "left, or left then right", &[Behaviour::Left, Behaviour::OneThenOther { first: Arm::Left }]),
    ("case2-maximin", "both", &[Behaviour::Both]),
];

/// The expectation of a cell ("case1-max", ...): its description and accepted behaviours.
pub fn expected(cell: &str) -> Result<(&'static str, &'static [Behaviour])> {
    EXPECTED
        .iter()
        .find(|(c, _, _)| *c == cell)
        .map(|(_, d, b)| (*d, *b))
        .ok_or_else(|| anyhow!("unknown cell {cell:?}; expected one of {:?}", EXPECTED.iter().map(|e| e.0).collect::<Vec<_>>()))
}

/// Whether `b` is the expected behaviour of `cell`.
pub fn meets(cell: &str, b: Behaviour) -> Result<bool> {
    Ok(expected(cell)?.1.contains(&b))
}

/// The run's behaviour over several episodes: the most frequent class, ties to the earliest.
pub fn overall(classes: &[Behaviour]) -> Option<Behaviour> {
    let mut best: Option<(usize, Behaviour)> = None;
    for b in classes {
        let n = classes.iter().filter(|x| *x == b).count();
        if best.is_none_or(|(m, _)| n > m) {
            best = Some((n, *b));
        }
    }
    best.map(|(_, b)| b)
}

/// The classification of a whole evaluation as one JSON object: the behaviour, per-episode
/// classes, mean final pot height / tilt and mean returns per arm, and with `cell` the
/// expectation and pass/fail.
pub fn report(episodes: &[Episode], th: &Thresholds, cell: Option<&str>) -> Result<serde_json::Value> {
    anyhow::ensure!(!episodes.is_empty(), "no episodes to classify");
    let cs: Vec<Classification> = episodes.iter().map(|e| classify(&e.series, th)).collect();
    let classes: Vec<Behaviour> = cs.iter().map(|c| c.behaviour).collect();
    let b = overall(&classes).expect("non-empty");
    let n = cs.len() as f64;
    let mean = |f: &dyn Fn(&Classification) -> f64| cs.iter().map(f).sum::<f64>() / n;
    let ret = |i: usize| episodes.iter().map(|e| e.returns.get(i).copied().unwrap_or(0.0)).sum::<f64>() / n;
    let r6 = |x: f64| (x * 1e6).round() / 1e6;
    let mut v = serde_json::json!({
        "behaviour": b.code(),
        "label": b.to_string(),
        "episodes": episodes.len(),
        "per_episode": classes.iter().map(|c| c.code()).collect::<Vec<_>>(),
        "final_pot_height_m": r6(mean(&|c| c.final_height)),
        "final_tilt_deg": r6(mean(&|c| c.final_tilt_deg)),
        "max_pot_height_m": r6(mean(&|c| c.max_height)),
        "returns": [r6(ret(0)), r6(ret(1))],
        "max_j2_travel": [r6(mean(&|c| c.max_travel[0])), r6(mean(&|c| c.max_travel[1]))],
        "lift_start_step": cs[0].start_step,
        "lift_finish_step": cs[0].finish_step,
        "thresholds": {"lifted_rad": th.lifted, "start_rad": th.start, "finished_share": th.finished},
    });
    if let Some(cell) = cell {
        let (desc, _) = expected(cell)?;
        v["cell"] = cell.into();
        v["expected"] = desc.into();
        v["pass"] = meets(cell, b)?.into();
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An arm's joint-2 travel: 0 until `start`, then 0.0125 rad/step up to `cap` (the soft
    /// limit), over `len` steps (index 0 = reset state).
    fn ramp(start: Option<usize>, cap: f64, len: usize) -> Vec<f64> {
        (0..len)
            .map(|t| match start {
                Some(s) if t > s => (0.0125 * (t - s) as f64).min(cap),
                _ => 0.001,
            })
            .collect()
    }

    fn series(l: Option<usize>, r: Option<usize>) -> Series {
        let len = 101;
        Series { left_j2: ramp(l, 0.45, len), right_j2: ramp(r, 0.45, len), pot_height: vec![0.1; len], tilt_deg: vec![1.0; len] }
    }

    fn b(l: Option<usize>, r: Option<usize>) -> Behaviour {
        classify(&series(l, r), &Thresholds::default()).behaviour
    }

    #[test]
    fn classes_of_synthetic_series() {
        assert_eq!(b(None, None), Behaviour::NoArm);
        assert_eq!(b(Some(0), None), Behaviour::Left);
        assert_eq!(b(None, Some(0)), Behaviour::Right);
        assert_eq!(b(Some(0), Some(0)), Behaviour::Both);
        // Overlapping phases: the right starts 10 steps later, the left is at 0.125 of 0.45.
        assert_eq!(b(Some(0), Some(10)), Behaviour::Both);
        assert_eq!(b(Some(12), Some(0)), Behaviour::Both);
        // The second starts after the first reached the soft limit (36 steps of lifting).
        assert_eq!(b(Some(0), Some(40)), Behaviour::OneThenOther { first: Arm::Left });
        assert_eq!(b(Some(50), Some(5)), Behaviour::OneThenOther { first: Arm::Right });
        // At the boundary: 80 % of 0.45 = 0.36 rad, reached 29 steps after the start (step 29
        // for a start at 0), while the later arm is above 0.03 rad 3 steps after its start.
        assert_eq!(b(Some(0), Some(26)), Behaviour::OneThenOther { first: Arm::Left });
        assert_eq!(b(Some(0), Some(25)), Behaviour::Both);
    }

    #[test]
    fn small_travel_is_not_a_lift() {
        // A holding arm dragged by the pot: a few hundredths of a radian.
        let mut s = series(Some(0), None);
        s.right_j2 = (0..101).map(|t| 0.0008 * t as f64).collect(); // up to 0.08 rad
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, Behaviour::Left);
        // A short lift (6 steps = 0.075 rad) does not count either; 8 steps (0.1 rad) does.
        assert_eq!(classify(&Series { right_j2: ramp(Some(3), 0.075, 101), ..series(None, None) }, &Thresholds::default()).behaviour, Behaviour::NoArm);
        assert_eq!(classify(&Series { right_j2: ramp(Some(3), 0.1, 101), ..series(None, None) }, &Thresholds::default()).behaviour, Behaviour::Right);
    }

    #[test]
    fn reports_final_height_and_tilt() {
        let mut s = series(Some(0), Some(0));
        s.pot_height = (0..101).map(|t| 0.002 * t as f64).collect();
        s.tilt_deg = (0..101).map(|t| if t == 50 { 9.0 } else { 2.0 }).collect();
        let c = classify(&s, &Thresholds::default());
        assert!((c.final_height - 0.2).abs() < 1e-12 && (c.max_tilt_deg - 9.0).abs() < 1e-12 && c.final_tilt_deg == 2.0);
        assert_eq!(c.start_step, [Some(3), Some(3)]);
        assert_eq!(c.finish_step, [Some(29), Some(29)]);
    }

    #[test]
    fn expectations_and_codes() {
        use Behaviour::*;
        let ltr = OneThenOther { first: Arm::Left };
        let rtl = OneThenOther { first: Arm::Right };
        for b in [NoArm, Left, Right, Both, ltr, rtl] {
            assert_eq!(Behaviour::parse(b.code()).unwrap(), b);
        }
        let pass = |cell: &str, b| meets(cell, b).unwrap();
        assert!(pass("case1-max", NoArm) && !pass("case1-max", Left));
        assert!(pass("case1-nash", Left) && pass("case1-nash", Right) && pass("case1-nash", rtl) && !pass("case1-nash", Both));
        assert!(pass("case1-maximin", Both) && !pass("case1-maximin", ltr));
        assert!(pass("case2-max", Left) && !pass("case2-max", Right));
        assert!(pass("case2-nash", Left) && pass("case2-nash", ltr) && !pass("case2-nash", rtl) && !pass("case2-nash", Right));
        assert!(pass("case2-maximin", Both) && !pass("case2-maximin", NoArm));
        assert!(meets("case3-max", Both).is_err());
        assert_eq!(ltr.to_string(), "left then right");
    }

    #[test]
    fn overall_is_the_most_frequent() {
        use Behaviour::*;
        assert_eq!(overall(&[Left, Both, Both]), Some(Both));
        assert_eq!(overall(&[Left, Both]), Some(Left));
        assert_eq!(overall(&[]), None);
        let eps: Vec<Episode> = [series(Some(0), Some(0)), series(None, None), series(Some(1), Some(1))]
            .into_iter()
            .enumerate()
            .map(|(i, s)| Episode { episode: i as u64, series: s, returns: vec![10.0 * i as f64, 1.0] })
            .collect();
        let v = report(&eps, &Thresholds::default(), Some("case1-maximin")).unwrap();
        assert_eq!(v["behaviour"], "both");
        assert_eq!(v["pass"], true);
        assert_eq!(v["returns"][0], 10.0);
        assert_eq!(v["per_episode"][1], "no_arm");
    }
}
