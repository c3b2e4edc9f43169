//! What the arms did in an evaluation episode, what happened to the pot, and whether that is
//! what the paper expects.
//!
//! The behaviour is read from the per-step time series of the episode (step 0 = the reset state,
//! then one value per control step), the scene's diagnostics: joint-2 travel of each arm
//! (`left_j2_travel`, `right_j2_travel`, rad of elevation from the reset pose), each handle's
//! rise (`left_handle_rise`, `right_handle_rise`, m), the pot's rise and tilt (`pot_height`,
//! `tilt_deg`), how far the pot moved in the step (`pot_step_move`, m) and the grasp tests
//! (`left_grasp`, `right_grasp`). All thresholds are in [`Thresholds`]:
//!
//! - **dropped** first: the pot was thrown (moved more than [`Thresholds::thrown_step`] in one
//!   control step), fell (its centre sank more than [`Thresholds::fallen`] below its rest
//!   height: off the table or through it), tipped past [`Thresholds::tipped_deg`], or a grasp
//!   slipped ([`crate::grasp`], the definition the physics audit uses: the grasp test failing
//!   for more than one control step in a row, or at the episode's last step). Such an episode is [`Behaviour::Dropped`] whatever
//!   the joints did, and no cell expects it;
//! - an arm **lifted the pot** when its joint-2 travel reaches [`Thresholds::lifted`] (0.1 rad
//!   of the 0.45 rad soft limit: 8 steps of the lift action; a holding arm that the pot drags
//!   moves a few hundredths at most) *and* its handle rose at least [`Thresholds::handle_rise`]:
//!   the pot went up with it. Joint 3 does not count (the cost c^i is paid for joint 2);
//! - an arm's **lift phase** starts at the first step its travel exceeds
//!   [`Thresholds::start`] (0.03 rad) and has **mostly finished** at the first step its travel
//!   reaches [`Thresholds::finished`] (80 %) of the largest travel it reaches in the episode;
//! - no arm lifted: [`Behaviour::NoArm`]; one: [`Behaviour::Left`] / [`Behaviour::Right`];
//!   both, the later arm's lift starting no earlier than the step the earlier arm's has mostly
//!   finished: [`Behaviour::OneThenOther`]; both, overlapping: [`Behaviour::Both`] when the pot
//!   ended at least [`Thresholds::both_min_height`] up and never tilted past
//!   [`Thresholds::both_max_tilt_deg`] (the paper: Maximin lifts the pot "to its highest
//!   position", as level as possible), else [`Behaviour::Uneven`].
//!
//! Several episodes: each is classified, the run's behaviour is the most frequent class (ties:
//! the earliest episode's), reported with its share ("5/5 both") and the number of dropped
//! episodes.
//!
//! The success rule of issue 6 (the paper's Tables I-III and section IV-B) is [`EXPECTED`], the
//! one table the reproduction script asks through `sim_bridge classify --expect CELL`.

use qvec_core::Method;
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

/// What the two arms did in one episode (the classes of the two-arm scene).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Behaviour {
    NoArm,
    Left,
    Right,
    Both,
    /// Both lifted, the second only after the first had mostly finished.
    OneThenOther { first: Arm },
    /// Both lifted together, but the pot ended too low or tilted too far to count as "both".
    Uneven,
    /// The pot was thrown, fell, tipped over or slipped out of a grasp.
    Dropped,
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
            Behaviour::Uneven => "uneven",
            Behaviour::Dropped => "dropped",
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
            "uneven" => Behaviour::Uneven,
            "dropped" => Behaviour::Dropped,
            _ => bail!("unknown behaviour {s:?}; expected no_arm, left, right, both, left_then_right, right_then_left, uneven or dropped"),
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
            Behaviour::Uneven => write!(f, "both, uneven"),
            Behaviour::Dropped => write!(f, "dropped"),
        }
    }
}

/// The thresholds of the classification, all in one place (see the module docs). The pot
/// figures come from the scene (docs/scene.md, docs/physics.md): both arms lifting tilt it at
/// most ~5 deg, one arm alone ~31 deg at its soft limit; a lifting step moves it 2-5 mm; the
/// reward stops paying for height at 8 cm.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Thresholds {
    /// Joint-2 travel (rad) at which an arm counts as lifted.
    pub lifted: f64,
    /// Joint-2 travel (rad) above which an arm's lift phase has started.
    pub start: f64,
    /// Share of an arm's largest travel at which its lift phase has mostly finished.
    pub finished: f64,
    /// Rise of an arm's handle (m) for its lift to count: the pot went up with it.
    pub handle_rise: f64,
    /// "Both": the pot's centre ends at least this high above its rest height, m.
    pub both_min_height: f64,
    /// "Both": the pot never tilts more than this, deg (half of one arm's lone lift).
    pub both_max_tilt_deg: f64,
    /// Dropped: the pot tilted past this, deg (a pot this steep spills).
    pub tipped_deg: f64,
    /// Dropped: the pot moved more than this in one control step, m (thrown).
    pub thrown_step: f64,
    /// Dropped: the pot's centre sank more than this below its rest height, m (fell).
    pub fallen: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            lifted: 0.1,
            start: 0.03,
            finished: 0.8,
            handle_rise: 0.03,
            both_min_height: 0.05,
            both_max_tilt_deg: 15.0,
            tipped_deg: 60.0,
            thrown_step: crate::audit::MAX_STEP_DISPLACEMENT,
            fallen: crate::audit::LEFT_TABLE_DROP,
        }
    }
}

impl Thresholds {
    /// These thresholds with `NAME=VALUE` overrides (e.g. "both_min_height=0.06").
    pub fn with_overrides(mut self, pairs: &[String]) -> Result<Self> {
        let mut table = toml::Table::try_from(self)?;
        for p in pairs {
            let (k, v) = p.split_once('=').ok_or_else(|| anyhow!("threshold {p:?}: expected NAME=VALUE"))?;
            let x: f64 = v.trim().parse().map_err(|_| anyhow!("threshold {p:?}: {v:?} is not a number"))?;
            anyhow::ensure!(x.is_finite(), "threshold {p:?}: expected a finite number");
            anyhow::ensure!(table.contains_key(k.trim()), "unknown threshold {:?}; expected one of {:?}", k.trim(), table.keys().collect::<Vec<_>>());
            table.insert(k.trim().to_string(), toml::Value::Float(x));
        }
        self = table.try_into()?;
        Ok(self)
    }
}

/// Per-step time series of one episode (index = step; all the same length).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    pub left_j2: Vec<f64>,
    pub right_j2: Vec<f64>,
    pub pot_height: Vec<f64>,
    pub tilt_deg: Vec<f64>,
    pub left_handle_rise: Vec<f64>,
    pub right_handle_rise: Vec<f64>,
    pub pot_step_move: Vec<f64>,
    /// 1 while the grasp test passes, else 0.
    pub left_grasp: Vec<f64>,
    pub right_grasp: Vec<f64>,
}

impl Series {
    fn j2(&self, arm: Arm) -> &[f64] {
        match arm {
            Arm::Left => &self.left_j2,
            Arm::Right => &self.right_j2,
        }
    }

    fn handle_rise(&self, arm: Arm) -> &[f64] {
        match arm {
            Arm::Left => &self.left_handle_rise,
            Arm::Right => &self.right_handle_rise,
        }
    }

    /// Append the step's diagnostics (named by [`crate::diagnostics`] or the recorded names).
    pub fn push_diagnostics(&mut self, names: &[String], values: &[f64]) -> Result<()> {
        let get = |n: &str| -> Result<f64> {
            let i = names.iter().position(|x| x == n).ok_or_else(|| anyhow!("diagnostic {n:?} missing (have {names:?})"))?;
            values.get(i).copied().ok_or_else(|| anyhow!("diagnostic {n:?} has no value ({} values for {} names)", values.len(), names.len()))
        };
        self.left_j2.push(get("left_j2_travel")?);
        self.right_j2.push(get("right_j2_travel")?);
        self.pot_height.push(get("pot_height")?);
        self.tilt_deg.push(get("tilt_deg")?);
        self.left_handle_rise.push(get("left_handle_rise")?);
        self.right_handle_rise.push(get("right_handle_rise")?);
        self.pot_step_move.push(get("pot_step_move")?);
        self.left_grasp.push(get("left_grasp")?);
        self.right_grasp.push(get("right_grasp")?);
        Ok(())
    }
}

/// One episode's class and what it was read from.
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    pub behaviour: Behaviour,
    pub max_travel: [f64; 2],
    /// Each arm's joint 2 travelled far enough and its handle went up with it.
    pub lifted: [bool; 2],
    pub max_handle_rise: [f64; 2],
    /// Why the episode is [`Behaviour::Dropped`] (None: it is not).
    pub dropped: Option<String>,
    pub max_step_move: f64,
    pub min_height: f64,
    /// Both grasps held through the episode ([`crate::grasp::held`]).
    pub held_at_end: bool,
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
        max_handle_rise: [max(&s.left_handle_rise), max(&s.right_handle_rise)],
        dropped: None,
        max_step_move: max(&s.pot_step_move),
        min_height: s.pot_height.iter().copied().fold(f64::NAN, f64::min),
        held_at_end: crate::grasp::held(&s.left_grasp) && crate::grasp::held(&s.right_grasp),
        final_height: last(&s.pot_height),
        final_tilt_deg: last(&s.tilt_deg),
        max_height: max(&s.pot_height),
        max_tilt_deg: max(&s.tilt_deg),
    };
    c.dropped = if c.max_step_move > th.thrown_step {
        Some(format!("thrown: moved {:.3} m in one step (> {} m)", c.max_step_move, th.thrown_step))
    } else if c.min_height < -th.fallen {
        Some(format!("fell: {:.3} m below its rest height (> {} m)", -c.min_height, th.fallen))
    } else if c.max_tilt_deg > th.tipped_deg {
        Some(format!("tipped: {:.1} deg (> {} deg)", c.max_tilt_deg, th.tipped_deg))
    } else if !c.held_at_end {
        Some(format!("grasp lost: held (left, right) = ({}, {})", crate::grasp::held(&s.left_grasp), crate::grasp::held(&s.right_grasp)))
    } else {
        None
    };
    for arm in arms {
        let j2 = s.j2(arm);
        let m = j2.iter().copied().fold(0.0f64, f64::max);
        let a = arm.index();
        c.max_travel[a] = m;
        c.lifted[a] = m >= th.lifted && max(s.handle_rise(arm)) >= th.handle_rise;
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
                _ if c.final_height >= th.both_min_height && c.max_tilt_deg <= th.both_max_tilt_deg => Behaviour::Both,
                _ => Behaviour::Uneven,
            }
        }
    };
    if c.dropped.is_some() {
        c.behaviour = Behaviour::Dropped;
    }
    c
}

/// One evaluation episode: its series and the returns per arm.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub episode: u64,
    pub series: Series,
    pub returns: Vec<f64>,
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
    let mut env = crate::PotLift::new(cfg, seed).map_err(|e| anyhow!("{e}"))?;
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

/// The Table III cells (issue 12): case 2 costs on the "table3" scene preset, where the one-step
/// game at the left-lifted states is the paper's Table III. Nash should then lift the left arm
/// and then the right in some seeds (the paper's Fig. "Nash05_1"; issue 12's bar: 2 of 6), so
/// only that passes here; Max should still lift the left alone (bar 5 of 6).
pub const TABLE_III: [(&str, &str, &[Behaviour]); 2] = [
    ("table3-nash", "left then right (Table III; bar 2 of 6 seeds)", &[Behaviour::OneThenOther { first: Arm::Left }]),
    ("table3-max", "left", &[Behaviour::Left]),
];

/// Baseline cells (issue 12): not the paper's, so no behaviour is expected of them; they are
/// trained and classified as the paper's cells are and reported beside them: (cell, what it is).
pub const BASELINES: [(&str, &str); 4] = [
    ("case1-welfare", "baseline: argmax of the summed Q-values (welfare maximum), no expectation"),
    ("case2-welfare", "baseline: argmax of the summed Q-values (welfare maximum), no expectation"),
    ("case1-independent", "baseline: independent DQN (own actions only, no Q exchange), no expectation"),
    ("case2-independent", "baseline: independent DQN (own actions only, no Q exchange), no expectation"),
];

/// Whether `cell` is one of the [`BASELINES`].
pub fn is_baseline(cell: &str) -> bool {
    BASELINES.iter().any(|(c, _)| *c == cell)
}

/// The expectation of a cell ("case1-max", ...): its description and accepted behaviours (none
/// for a baseline).
pub fn expected(cell: &str) -> Result<(&'static str, &'static [Behaviour])> {
    EXPECTED
        .iter()
        .chain(TABLE_III.iter())
        .find(|(c, _, _)| *c == cell)
        .map(|(_, d, b)| (*d, *b))
        .or_else(|| BASELINES.iter().find(|(c, _)| *c == cell).map(|(_, d)| (*d, &[][..])))
        .ok_or_else(|| {
            anyhow!(
                "unknown cell {cell:?}; expected one of {:?}",
                EXPECTED.iter().chain(TABLE_III.iter()).map(|e| e.0).chain(BASELINES.iter().map(|b| b.0)).collect::<Vec<_>>()
            )
        })
}

/// A cell of the reproduction: a scene preset ([`crate::PRESETS`]) and a method, written
/// `PRESET-METHOD` ("case1-nash", "case2-independent"). Parsing checks both parts, so a cell
/// that names no preset or method is an error where it is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Cell {
    /// The scene preset (its costs and reward weights).
    pub preset: &'static str,
    pub method: Method,
}

impl Cell {
    /// Whether it is one of the cells this crate knows an expectation (or a baseline) for.
    pub fn known(&self) -> bool {
        expected(&self.to_string()).is_ok()
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.preset, self.method)
    }
}

impl std::str::FromStr for Cell {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        let (preset, method) = s.trim().split_once('-').ok_or_else(|| anyhow!("cell {s:?}: expected PRESET-METHOD, e.g. case1-nash"))?;
        let preset = crate::PRESETS
            .iter()
            .find(|p| **p == preset)
            .ok_or_else(|| anyhow!("cell {s:?}: unknown scene preset {preset:?}; expected one of {:?}", crate::PRESETS))?;
        let method = method.parse::<Method>().map_err(|e| anyhow!("cell {s:?}: {e}"))?;
        Ok(Cell { preset, method })
    }
}

/// Whether `b` is the expected behaviour of `cell` (never, for a baseline).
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

/// A dropped episode and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DroppedEpisode {
    pub episode: u64,
    pub why: String,
}

/// The classification of a whole evaluation: the run's behaviour (the most frequent class),
/// its share, every episode's class, what happened to the pot, the returns, and with a cell the
/// expectation and pass/fail. `qvec classify` prints it as one JSON line; the reproduction
/// stores it per run and builds its report from it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Report {
    pub behaviour: String,
    pub label: String,
    pub episodes: usize,
    /// "k/n": episodes of the run's class out of all.
    pub share: String,
    pub majority_count: usize,
    pub dropped_episodes: usize,
    pub dropped: Vec<DroppedEpisode>,
    pub per_episode: Vec<String>,
    pub max_tilt_deg: f64,
    pub max_step_move_m: f64,
    pub max_handle_rise_m: [f64; 2],
    pub final_pot_height_m: f64,
    pub final_tilt_deg: f64,
    pub max_pot_height_m: f64,
    /// Mean return per arm.
    pub returns: [f64; 2],
    pub max_j2_travel: [f64; 2],
    /// Of the first episode: the step each arm's lift started and mostly finished.
    pub lift_start_step: [Option<usize>; 2],
    pub lift_finish_step: [Option<usize>; 2],
    pub thresholds: Thresholds,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pass: Option<bool>,
}

/// Classify every episode of an evaluation (see [`Report`]).
pub fn report(episodes: &[Episode], th: &Thresholds, cell: Option<&str>) -> Result<Report> {
    anyhow::ensure!(!episodes.is_empty(), "no episodes to classify");
    let cs: Vec<Classification> = episodes.iter().map(|e| classify(&e.series, th)).collect();
    let classes: Vec<Behaviour> = cs.iter().map(|c| c.behaviour).collect();
    let b = overall(&classes).expect("non-empty");
    let n = cs.len() as f64;
    let mean = |f: &dyn Fn(&Classification) -> f64| cs.iter().map(f).sum::<f64>() / n;
    let ret = |i: usize| episodes.iter().map(|e| e.returns.get(i).copied().unwrap_or(0.0)).sum::<f64>() / n;
    let r6 = |x: f64| (x * 1e6).round() / 1e6;
    let share = classes.iter().filter(|c| **c == b).count();
    let dropped: Vec<DroppedEpisode> =
        cs.iter().zip(episodes).filter_map(|(c, e)| c.dropped.as_ref().map(|why| DroppedEpisode { episode: e.episode, why: why.clone() })).collect();
    let (expected_desc, pass) = match cell {
        Some(cell) if is_baseline(cell) => (Some(expected(cell)?.0.to_string()), None),
        Some(cell) => (Some(expected(cell)?.0.to_string()), Some(meets(cell, b)?)),
        None => (None, None),
    };
    Ok(Report {
        behaviour: b.code().into(),
        label: b.to_string(),
        episodes: episodes.len(),
        share: format!("{share}/{}", episodes.len()),
        majority_count: share,
        dropped_episodes: dropped.len(),
        dropped,
        per_episode: classes.iter().map(|c| c.code().to_string()).collect(),
        max_tilt_deg: r6(cs.iter().map(|c| c.max_tilt_deg).fold(f64::NAN, f64::max)),
        max_step_move_m: r6(cs.iter().map(|c| c.max_step_move).fold(f64::NAN, f64::max)),
        max_handle_rise_m: [r6(mean(&|c| c.max_handle_rise[0])), r6(mean(&|c| c.max_handle_rise[1]))],
        final_pot_height_m: r6(mean(&|c| c.final_height)),
        final_tilt_deg: r6(mean(&|c| c.final_tilt_deg)),
        max_pot_height_m: r6(mean(&|c| c.max_height)),
        returns: [r6(ret(0)), r6(ret(1))],
        max_j2_travel: [r6(mean(&|c| c.max_travel[0])), r6(mean(&|c| c.max_travel[1]))],
        lift_start_step: cs[0].start_step,
        lift_finish_step: cs[0].finish_step,
        thresholds: *th,
        cell: cell.map(str::to_string),
        expected: expected_desc,
        pass,
    })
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

    /// A handle that rises with its arm's travel (0.4 m per rad, as the grip point does).
    fn rise(j2: &[f64]) -> Vec<f64> {
        j2.iter().map(|x| 0.4 * x).collect()
    }

    fn series(l: Option<usize>, r: Option<usize>) -> Series {
        let len = 101;
        let (left_j2, right_j2) = (ramp(l, 0.45, len), ramp(r, 0.45, len));
        Series {
            left_handle_rise: rise(&left_j2),
            right_handle_rise: rise(&right_j2),
            left_j2,
            right_j2,
            pot_height: vec![0.1; len],
            tilt_deg: vec![1.0; len],
            pot_step_move: vec![0.004; len],
            left_grasp: vec![1.0; len],
            right_grasp: vec![1.0; len],
        }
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
        let arm = |cap: f64| {
            let j2 = ramp(Some(3), cap, 101);
            Series { right_handle_rise: rise(&j2), right_j2: j2, ..series(None, None) }
        };
        assert_eq!(classify(&arm(0.075), &Thresholds::default()).behaviour, Behaviour::NoArm);
        assert_eq!(classify(&arm(0.1), &Thresholds::default()).behaviour, Behaviour::Right);
    }

    #[test]
    fn an_arm_lifts_only_if_the_pot_goes_up_with_it() {
        // Joint 2 travels to its limit but the handle stays down (the gripper slid up the bar).
        let mut s = series(Some(0), None);
        s.left_handle_rise = vec![0.01; 101];
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, Behaviour::NoArm);
        s.left_handle_rise[60] = 0.031;
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, Behaviour::Left);
    }

    #[test]
    fn thrown_fallen_tipped_or_released_is_dropped() {
        let th = Thresholds::default();
        let ok = series(Some(0), Some(0));
        assert_eq!(classify(&ok, &th).behaviour, Behaviour::Both);
        let cases: [(&str, Box<dyn Fn(&mut Series)>); 4] = [
            ("thrown", Box::new(|s: &mut Series| s.pot_step_move[40] = 0.98)),
            ("fell", Box::new(|s: &mut Series| s.pot_height[70] = -0.8)),
            ("tipped", Box::new(|s: &mut Series| s.tilt_deg[50] = 99.0)),
            ("grasp lost", Box::new(|s: &mut Series| *s.right_grasp.last_mut().unwrap() = 0.0)),
        ];
        for (why, spoil) in cases {
            let mut s = ok.clone();
            spoil(&mut s);
            let c = classify(&s, &th);
            assert_eq!(c.behaviour, Behaviour::Dropped, "{why}");
            assert!(c.dropped.as_deref().unwrap().starts_with(why), "{why}: {:?}", c.dropped);
            for cell in EXPECTED.iter().map(|e| e.0) {
                assert!(!meets(cell, Behaviour::Dropped).unwrap(), "{cell} accepts a dropped pot");
            }
        }
        // Just inside every limit: not dropped.
        let mut s = ok.clone();
        s.pot_step_move[40] = 0.029;
        s.pot_height[70] = -0.019;
        s.tilt_deg[50] = 14.9;
        assert_eq!(classify(&s, &th).behaviour, Behaviour::Both);
    }

    #[test]
    fn both_needs_the_pot_high_and_level() {
        let th = Thresholds::default();
        let mut low = series(Some(0), Some(0));
        low.pot_height = vec![0.04; 101];
        assert_eq!(classify(&low, &th).behaviour, Behaviour::Uneven);
        let mut tilted = series(Some(0), Some(0));
        tilted.tilt_deg[30] = 20.0;
        assert_eq!(classify(&tilted, &th).behaviour, Behaviour::Uneven);
        assert!(!meets("case1-maximin", Behaviour::Uneven).unwrap());
        // One arm alone tilts the pot 31 deg: still "left", not dropped.
        let mut left = series(Some(0), None);
        left.tilt_deg = vec![31.0; 101];
        assert_eq!(classify(&left, &th).behaviour, Behaviour::Left);
    }

    #[test]
    fn threshold_overrides_name_the_bad_value() {
        let th = Thresholds::default().with_overrides(&["both_min_height=0.07".into()]).unwrap();
        assert_eq!(th.both_min_height, 0.07);
        let e = Thresholds::default().with_overrides(&["height=1".into()]).unwrap_err().to_string();
        assert!(e.contains("unknown threshold \"height\""), "{e}");
        let e = Thresholds::default().with_overrides(&["tipped_deg=steep".into()]).unwrap_err().to_string();
        assert!(e.contains("\"steep\" is not a number"), "{e}");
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
        for b in [NoArm, Left, Right, Both, ltr, rtl, Uneven, Dropped] {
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
        assert_eq!(v.behaviour, "both");
        assert_eq!(v.pass, Some(true));
        assert_eq!(v.returns[0], 10.0);
        assert_eq!(v.per_episode[1], "no_arm");
        assert_eq!(v.share, "2/3");
        let back: Report = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
        assert_eq!(back, v);
    }
}
