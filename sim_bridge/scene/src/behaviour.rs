//! What the arms did in an evaluation episode, what happened to the pot, and whether that is
//! what the paper expects, for any number of arms around the pot.
//!
//! The behaviour is read from the per-step time series of the episode (step 0 = the reset state,
//! then one value per control step), the scene's diagnostics ([`crate::diagnostics`]): each arm's
//! joint-2 travel (`{arm}_j2_travel`, rad of elevation from the reset pose), each handle's rise
//! (`{arm}_handle_rise`, m), the pot's rise and tilt (`pot_height`, `tilt_deg`), how far the pot
//! moved in the step (`pot_step_move`, m) and each arm's grasp test (`{arm}_grasp`); the arms are
//! named as the scene names them (two arms: left, right; more: arm0, arm1, ...). All thresholds
//! are in [`Thresholds`]:
//!
//! - **dropped** first: the pot was thrown (moved more than [`Thresholds::thrown_step`] in one
//!   control step), fell (its centre sank more than [`Thresholds::fallen`] below its rest
//!   height: off the table or through it), tipped past [`Thresholds::tipped_deg`], or a grasp
//!   slipped ([`crate::grasp`], the definition the physics audit uses: the grasp test failing
//!   for more than one control step in a row, or at the episode's last step). Such an episode is
//!   [`Behaviour::Dropped`] whatever the joints did, and no cell expects it;
//! - an arm **lifted the pot** when its joint-2 travel reaches [`Thresholds::lifted`] (0.1 rad:
//!   8 steps of the lift action; a holding arm that the pot drags moves a few hundredths at
//!   most) *and* its handle rose at least [`Thresholds::handle_rise`]: the pot went up with it.
//!   Joint 3 does not count (the cost c^i is paid for joint 2);
//! - an arm's **lift phase** starts at the first step its travel exceeds
//!   [`Thresholds::start`] (0.03 rad) and has **mostly finished** at the first step its travel
//!   reaches [`Thresholds::finished`] (80 %) of the largest travel it reaches in the episode;
//! - the arms that lifted, in the order their lifts started, form **phases**: an arm joins the
//!   current phase unless its lift starts no earlier than the step every arm of that phase has
//!   mostly finished, where it opens the next phase;
//! - no arm lifted: [`Behaviour::NoArm`]; every arm in one phase: [`Behaviour::All`] ("both" for
//!   two arms) when the pot ended at least [`Thresholds::both_min_height`] up and never tilted
//!   past [`Thresholds::both_max_tilt_deg`] (the paper: Maximin lifts the pot "to its highest
//!   position", as level as possible), else [`Behaviour::Uneven`]; otherwise
//!   [`Behaviour::Lifts`], the phases in order: "left", "right", "left_then_right" for two arms,
//!   "arm0", "arm0+arm1", "arm0_then_arm2", "arm1_then_arm0+arm2" for more (`+` joins the arms
//!   of a phase, `_then_` the phases).
//!
//! Several episodes: each is classified, the run's behaviour is the most frequent class (ties:
//! the earliest episode's), reported with its share ("5/5 both") and the number of dropped
//! episodes.
//!
//! Which behaviours pass for which cell is the reproduction's plan (`qvec_tools::experiment`);
//! a [`Report`] records the [`Expectation`] it was judged against.

use anyhow::{anyhow, bail, Context, Result};
use qvec_core::env::Environment;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// The most arms a class names (the generated scenes' largest count).
pub const MAX_ARMS: usize = *crate::mjcf::ARM_COUNTS.end();

/// A set of arms: bit i is arm i (agent i).
pub type ArmSet = u8;

fn arm_name(arms: usize, i: usize) -> String {
    crate::arm_names(arms).swap_remove(i)
}

fn set_code(arms: usize, set: ArmSet) -> String {
    (0..arms).filter(|i| set >> i & 1 == 1).map(|i| arm_name(arms, i)).collect::<Vec<_>>().join("+")
}

/// What the arms did in one episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Behaviour {
    NoArm,
    /// Some arms lifted, not all of them in one phase: `phases[k]` the arms of the k-th phase
    /// (unused entries 0). The lifts of a phase overlap; a phase starts once every arm of the
    /// one before has mostly finished.
    Lifts { arms: u8, phases: [ArmSet; MAX_ARMS] },
    /// Every arm lifted in one phase, and the pot ended high and level ("both" for two arms).
    All { arms: u8 },
    /// Every arm lifted in one phase, but the pot ended too low or tilted too far for [`Behaviour::All`].
    Uneven { arms: u8 },
    /// The pot was thrown, fell, tipped over or slipped out of a grasp.
    Dropped,
}

impl Behaviour {
    /// Two arms: the left arm alone (arm 0, agent 0).
    pub const LEFT: Behaviour = Behaviour::phases(2, &[0b01]);
    /// Two arms: the right arm alone.
    pub const RIGHT: Behaviour = Behaviour::phases(2, &[0b10]);
    pub const LEFT_THEN_RIGHT: Behaviour = Behaviour::phases(2, &[0b01, 0b10]);
    pub const RIGHT_THEN_LEFT: Behaviour = Behaviour::phases(2, &[0b10, 0b01]);
    /// Two arms together, the pot high and level.
    pub const BOTH: Behaviour = Behaviour::All { arms: 2 };

    /// Arms lifted in these phases, each a set of arms (bit i = arm i), of a scene of `arms`
    /// arms: a constant form of [`Behaviour::lifts`] for tables of expected behaviours.
    pub const fn phases(arms: u8, sets: &[ArmSet]) -> Behaviour {
        let mut p = [0; MAX_ARMS];
        let mut k = 0;
        while k < sets.len() {
            p[k] = sets[k];
            k += 1;
        }
        Behaviour::Lifts { arms, phases: p }
    }

    /// The arms of the scene it is a class of (None: no arm, dropped: any).
    pub fn arms(&self) -> Option<usize> {
        match *self {
            Behaviour::Lifts { arms, .. } | Behaviour::All { arms } | Behaviour::Uneven { arms } => Some(arms as usize),
            Behaviour::NoArm | Behaviour::Dropped => None,
        }
    }

    /// Arms lifted in these phases (each a set of arm indices), of a scene of `arms` arms.
    pub fn lifts(arms: usize, phases: &[&[usize]]) -> Behaviour {
        let mut p = [0; MAX_ARMS];
        for (k, set) in phases.iter().enumerate() {
            p[k] = set.iter().fold(0, |s, &i| s | 1 << i);
        }
        Behaviour::Lifts { arms: arms as u8, phases: p }
    }

    /// Machine-readable name: no_arm, left, right, both, left_then_right, right_then_left,
    /// uneven, dropped for two arms; no_arm, arm0, arm0+arm1, arm0_then_arm1, all, uneven,
    /// dropped for more (see the module docs).
    pub fn code(&self) -> String {
        match *self {
            Behaviour::NoArm => "no_arm".into(),
            Behaviour::Lifts { arms, phases } => {
                phases.iter().take_while(|&&s| s != 0).map(|&s| set_code(arms as usize, s)).collect::<Vec<_>>().join("_then_")
            }
            Behaviour::All { arms: 2 } => "both".into(),
            Behaviour::All { .. } => "all".into(),
            Behaviour::Uneven { .. } => "uneven".into(),
            Behaviour::Dropped => "dropped".into(),
        }
    }

    /// The class of `code` in a scene of `arms` arms.
    pub fn parse(code: &str, arms: usize) -> Result<Behaviour> {
        anyhow::ensure!((2..=MAX_ARMS).contains(&arms), "behaviour {code:?}: {arms} arms; expected 2 to {MAX_ARMS}");
        let names = crate::arm_names(arms);
        let bad = || {
            anyhow!(
                "unknown behaviour {code:?} for {arms} arms; expected no_arm, {}, uneven or dropped, or phases of arms ({}) joined by + within a phase and _then_ between phases",
                if arms == 2 { "both" } else { "all" },
                names.join(", ")
            )
        };
        Ok(match code {
            "no_arm" => Behaviour::NoArm,
            "both" if arms == 2 => Behaviour::All { arms: 2 },
            "all" if arms > 2 => Behaviour::All { arms: arms as u8 },
            "uneven" => Behaviour::Uneven { arms: arms as u8 },
            "dropped" => Behaviour::Dropped,
            _ => {
                let mut phases = [0; MAX_ARMS];
                let mut seen: ArmSet = 0;
                for (k, phase) in code.split("_then_").enumerate() {
                    for name in phase.split('+') {
                        let i = names.iter().position(|n| n == name).ok_or_else(bad)?;
                        anyhow::ensure!(seen >> i & 1 == 0, "behaviour {code:?}: arm {name} in two places");
                        seen |= 1 << i;
                        phases[k] |= 1 << i;
                    }
                }
                anyhow::ensure!(!(phases[1] == 0 && seen.count_ones() as usize == arms), "behaviour {code:?}: every arm in one phase is \"{}\" or \"uneven\"", if arms == 2 { "both" } else { "all" });
                Behaviour::Lifts { arms: arms as u8, phases }
            }
        })
    }
}

impl fmt::Display for Behaviour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Behaviour::NoArm => write!(f, "no arm"),
            Behaviour::Lifts { arms, phases } => {
                let named: Vec<String> = phases.iter().take_while(|&&s| s != 0).map(|&s| set_code(arms as usize, s).replace('+', " and ")).collect();
                write!(f, "{}", named.join(" then "))
            }
            Behaviour::All { arms: 2 } => write!(f, "both"),
            Behaviour::All { .. } => write!(f, "all"),
            Behaviour::Uneven { arms: 2 } => write!(f, "both, uneven"),
            Behaviour::Uneven { .. } => write!(f, "all, uneven"),
            Behaviour::Dropped => write!(f, "dropped"),
        }
    }
}

/// The thresholds of the classification, all in one place (see the module docs). The pot
/// figures come from the scene (docs/scene.md, docs/physics.md): both arms lifting tilt it at
/// most ~5 deg, one arm alone ~31 deg at its soft limit; a lifting step moves it 2-5 mm; the
/// reward stops paying for height at 8 cm. Three arms (docs/three-arms.md): a lone lifter
/// tilts it ~32 deg at its 0.35 rad limit, all three raise it 12.7 cm.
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
    /// "Both"/"all": the pot's centre ends at least this high above its rest height, m.
    pub both_min_height: f64,
    /// "Both"/"all": the pot never tilts more than this, deg (half of one arm's lone lift).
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

/// Per-step time series of one episode (index = step; all the same length; the per-arm ones
/// indexed [arm][step], arm i = agent i).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    pub j2: Vec<Vec<f64>>,
    pub handle_rise: Vec<Vec<f64>>,
    /// 1 while the arm's grasp test passes, else 0.
    pub grasp: Vec<Vec<f64>>,
    pub pot_height: Vec<f64>,
    pub tilt_deg: Vec<f64>,
    pub pot_step_move: Vec<f64>,
}

impl Series {
    /// The number of arms (0 before the first step).
    pub fn arms(&self) -> usize {
        self.j2.len()
    }

    /// Append the step's diagnostics (named by [`crate::diagnostics`] or the recorded names);
    /// the arm count is that of the names.
    pub fn push_diagnostics(&mut self, names: &[String], values: &[f64]) -> Result<()> {
        let get = |n: &str| -> Result<f64> {
            let i = names.iter().position(|x| x == n).ok_or_else(|| anyhow!("diagnostic {n:?} missing (have {names:?})"))?;
            values.get(i).copied().ok_or_else(|| anyhow!("diagnostic {n:?} has no value ({} values for {} names)", values.len(), names.len()))
        };
        let arms = names.iter().filter(|n| n.ends_with("_j2_travel")).count();
        anyhow::ensure!((2..=MAX_ARMS).contains(&arms), "diagnostics of {arms} arms (names {names:?}); expected 2 to {MAX_ARMS} arms' *_j2_travel");
        if self.j2.is_empty() && self.pot_height.is_empty() {
            self.j2 = vec![Vec::new(); arms];
            self.handle_rise = vec![Vec::new(); arms];
            self.grasp = vec![Vec::new(); arms];
        }
        anyhow::ensure!(arms == self.arms(), "diagnostics of {arms} arms in an episode of {} arms", self.arms());
        for (i, a) in crate::arm_names(arms).iter().enumerate() {
            self.j2[i].push(get(&format!("{a}_j2_travel"))?);
            self.handle_rise[i].push(get(&format!("{a}_handle_rise"))?);
            self.grasp[i].push(get(&format!("{a}_grasp"))?);
        }
        self.pot_height.push(get("pot_height")?);
        self.tilt_deg.push(get("tilt_deg")?);
        self.pot_step_move.push(get("pot_step_move")?);
        Ok(())
    }
}

/// One episode's class and what it was read from (per-arm vectors indexed by arm).
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    pub behaviour: Behaviour,
    pub max_travel: Vec<f64>,
    /// Each arm's joint 2 travelled far enough and its handle went up with it.
    pub lifted: Vec<bool>,
    pub max_handle_rise: Vec<f64>,
    /// Why the episode is [`Behaviour::Dropped`] (None: it is not).
    pub dropped: Option<String>,
    pub max_step_move: f64,
    pub min_height: f64,
    /// Every grasp held through the episode ([`crate::grasp::held`]).
    pub held_at_end: bool,
    /// Step each arm's lift phase started / mostly finished (None: never).
    pub start_step: Vec<Option<usize>>,
    pub finish_step: Vec<Option<usize>>,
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
    let n = s.arms();
    let held: Vec<bool> = s.grasp.iter().map(|g| crate::grasp::held(g)).collect();
    let mut c = Classification {
        behaviour: Behaviour::NoArm,
        max_travel: vec![0.0; n],
        lifted: vec![false; n],
        start_step: vec![None; n],
        finish_step: vec![None; n],
        max_handle_rise: s.handle_rise.iter().map(|h| max(h)).collect(),
        dropped: None,
        max_step_move: max(&s.pot_step_move),
        min_height: s.pot_height.iter().copied().fold(f64::NAN, f64::min),
        held_at_end: held.iter().all(|&h| h),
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
        Some(format!(
            "grasp lost: held ({}) = ({})",
            crate::arm_names(n).join(", "),
            held.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(", ")
        ))
    } else {
        None
    };
    for a in 0..n {
        let j2 = &s.j2[a];
        let m = j2.iter().copied().fold(0.0f64, f64::max);
        c.max_travel[a] = m;
        c.lifted[a] = m >= th.lifted && max(&s.handle_rise[a]) >= th.handle_rise;
        c.start_step[a] = j2.iter().position(|&x| x > th.start);
        c.finish_step[a] = if c.start_step[a].is_some() { j2.iter().position(|&x| x >= th.finished * m) } else { None };
    }
    // The lifting arms in the order their lifts started (a lifted arm's travel passed `start`).
    let mut order: Vec<usize> = (0..n).filter(|&a| c.lifted[a]).collect();
    order.sort_by_key(|&a| (c.start_step[a].unwrap_or(0), a));
    let mut phases: Vec<Vec<usize>> = Vec::new();
    for a in order {
        let start = c.start_step[a].unwrap_or(0);
        match phases.last_mut() {
            // Lifts that start together are one phase whatever their speed.
            Some(p) if p.iter().any(|&b| start < c.finish_step[b].unwrap_or(usize::MAX) || Some(start) == c.start_step[b]) => p.push(a),
            _ => phases.push(vec![a]),
        }
    }
    c.behaviour = match phases.len() {
        0 => Behaviour::NoArm,
        1 if phases[0].len() == n => {
            if c.final_height >= th.both_min_height && c.max_tilt_deg <= th.both_max_tilt_deg {
                Behaviour::All { arms: n as u8 }
            } else {
                Behaviour::Uneven { arms: n as u8 }
            }
        }
        _ => Behaviour::lifts(n, &phases.iter().map(Vec::as_slice).collect::<Vec<_>>()),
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

/// The episodes of a sim joint log (`episode,step,joint,a_0,...,a_{n-1},r_0,...,r_{n-1}`),
/// re-simulated in the scene `cfg` (n = its arms) with env seed `seed` to get the diagnostics
/// (resets are a function of (seed, episode), so this is the run the log came from on the same
/// build). Returns are the logged rewards.
pub fn episodes_from_joint_log(path: &Path, cfg: crate::SceneConfig, seed: u64) -> Result<Vec<Episode>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or_else(|| anyhow!("{}: empty", path.display()))?.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).ok_or_else(|| anyhow!("{}: no column {n:?} in {header:?} (a scene of {} arms)", path.display(), cfg.arms));
    let n = cfg.arms;
    let (ce, ct) = (col("episode")?, col("step")?);
    let ca: Vec<usize> = (0..n).map(|i| col(&format!("a_{i}"))).collect::<Result<_>>()?;
    let cr: Vec<usize> = (0..n).map(|i| col(&format!("r_{i}"))).collect::<Result<_>>()?;
    let mut rows: BTreeMap<u64, BTreeMap<u64, (Vec<usize>, Vec<f64>)>> = BTreeMap::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let parse = |i: usize| f.get(i).copied().ok_or_else(|| anyhow!("{}:{}: too few columns", path.display(), k + 2));
        let num = |i: usize| -> Result<f64> { parse(i)?.trim().parse::<f64>().map_err(|e| anyhow!("{}:{}: {e}", path.display(), k + 2)) };
        let e = num(ce)? as u64;
        let t = num(ct)? as u64;
        let a = ca.iter().map(|&i| num(i).map(|x| x as usize)).collect::<Result<Vec<_>>>()?;
        let r = cr.iter().map(|&i| num(i)).collect::<Result<Vec<_>>>()?;
        rows.entry(e).or_default().insert(t, (a, r));
    }
    anyhow::ensure!(!rows.is_empty(), "{}: no steps logged", path.display());
    let mut env = crate::PotLift::new(cfg, seed).map_err(|e| anyhow!("{e}"))?;
    let names: Vec<String> = env.spec().diagnostics.clone();
    let mut out = Vec::new();
    for (e, steps) in rows {
        env.reset(e).map_err(|err| anyhow!("reset of episode {e}: {err}"))?;
        let mut ep = Episode { episode: e, series: Series::default(), returns: vec![0.0; n] };
        ep.series.push_diagnostics(&names, &env.diagnostics())?;
        for (expect, (t, (a, r))) in steps.into_iter().enumerate() {
            anyhow::ensure!(t == expect as u64, "{}: episode {e} has no step {expect} (next logged: {t})", path.display());
            let res = env.step(&a).map_err(|err| anyhow!("episode {e} step {t}: {err}"))?;
            ep.series.push_diagnostics(&names, &res.diagnostics)?;
            for (sum, x) in ep.returns.iter_mut().zip(r) {
                *sum += x;
            }
        }
        out.push(ep);
    }
    Ok(out)
}

/// What a run is judged against, as its [`Report`] records it: the cell's name, what is
/// expected of it in words, and the behaviours that pass (`None`: a cell without a pass mark,
/// such as a baseline). The reproduction's plan says which cell expects what.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expectation<'a> {
    pub cell: &'a str,
    pub description: &'a str,
    pub accepts: Option<&'a [Behaviour]>,
}

impl Expectation<'_> {
    /// Whether `b` passes: None for a cell without a pass mark.
    pub fn passes(&self, b: Behaviour) -> Option<bool> {
        self.accepts.map(|a| a.contains(&b))
    }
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
    /// Arms in the scene (results made before n arms: 2).
    #[serde(default = "two_arms")]
    pub arms: usize,
    pub max_handle_rise_m: Vec<f64>,
    pub final_pot_height_m: f64,
    pub final_tilt_deg: f64,
    pub max_pot_height_m: f64,
    /// Mean return per arm.
    pub returns: Vec<f64>,
    pub max_j2_travel: Vec<f64>,
    /// Of the first episode: the step each arm's lift started and mostly finished.
    pub lift_start_step: Vec<Option<usize>>,
    pub lift_finish_step: Vec<Option<usize>>,
    pub thresholds: Thresholds,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pass: Option<bool>,
}

fn two_arms() -> usize {
    2
}

/// Classify every episode of an evaluation (see [`Report`]), judged against `expect` if given.
pub fn report(episodes: &[Episode], th: &Thresholds, expect: Option<Expectation>) -> Result<Report> {
    anyhow::ensure!(!episodes.is_empty(), "no episodes to classify");
    let arms = episodes[0].series.arms();
    if let Some(e) = episodes.iter().find(|e| e.series.arms() != arms) {
        bail!("episode {} has {} arms, episode {} has {arms}", e.episode, e.series.arms(), episodes[0].episode);
    }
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
        arms,
        max_handle_rise_m: (0..arms).map(|i| r6(mean(&|c| c.max_handle_rise[i]))).collect(),
        final_pot_height_m: r6(mean(&|c| c.final_height)),
        final_tilt_deg: r6(mean(&|c| c.final_tilt_deg)),
        max_pot_height_m: r6(mean(&|c| c.max_height)),
        returns: (0..arms).map(|i| r6(ret(i))).collect(),
        max_j2_travel: (0..arms).map(|i| r6(mean(&|c| c.max_travel[i]))).collect(),
        lift_start_step: cs[0].start_step.clone(),
        lift_finish_step: cs[0].finish_step.clone(),
        thresholds: *th,
        cell: expect.map(|e| e.cell.to_string()),
        expected: expect.map(|e| e.description.to_string()),
        pass: expect.and_then(|e| e.passes(b)),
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

    /// Arms whose lifts start at these steps (None: holds), up to `cap` rad.
    fn series_n(starts: &[Option<usize>], cap: f64) -> Series {
        let len = 101;
        let j2: Vec<Vec<f64>> = starts.iter().map(|&s| ramp(s, cap, len)).collect();
        Series {
            handle_rise: j2.iter().map(|v| rise(v)).collect(),
            grasp: vec![vec![1.0; len]; starts.len()],
            j2,
            pot_height: vec![0.1; len],
            tilt_deg: vec![1.0; len],
            pot_step_move: vec![0.004; len],
        }
    }

    fn series(l: Option<usize>, r: Option<usize>) -> Series {
        series_n(&[l, r], 0.45)
    }

    fn b(l: Option<usize>, r: Option<usize>) -> Behaviour {
        classify(&series(l, r), &Thresholds::default()).behaviour
    }

    fn code(starts: &[Option<usize>]) -> String {
        classify(&series_n(starts, 0.35), &Thresholds::default()).behaviour.code()
    }

    const LEFT: Behaviour = Behaviour::LEFT;
    const RIGHT: Behaviour = Behaviour::RIGHT;
    const LEFT_THEN_RIGHT: Behaviour = Behaviour::LEFT_THEN_RIGHT;
    const RIGHT_THEN_LEFT: Behaviour = Behaviour::RIGHT_THEN_LEFT;
    const BOTH: Behaviour = Behaviour::BOTH;

    #[test]
    fn classes_of_synthetic_series() {
        assert_eq!(b(None, None), Behaviour::NoArm);
        assert_eq!(b(Some(0), None), LEFT);
        assert_eq!(b(None, Some(0)), RIGHT);
        assert_eq!(b(Some(0), Some(0)), BOTH);
        // Overlapping phases: the right starts 10 steps later, the left is at 0.125 of 0.45.
        assert_eq!(b(Some(0), Some(10)), BOTH);
        assert_eq!(b(Some(12), Some(0)), BOTH);
        // The second starts after the first reached the soft limit (36 steps of lifting).
        assert_eq!(b(Some(0), Some(40)), LEFT_THEN_RIGHT);
        assert_eq!(b(Some(50), Some(5)), RIGHT_THEN_LEFT);
        // At the boundary: 80 % of 0.45 = 0.36 rad, reached 29 steps after the start (step 29
        // for a start at 0), while the later arm is above 0.03 rad 3 steps after its start.
        assert_eq!(b(Some(0), Some(26)), LEFT_THEN_RIGHT);
        assert_eq!(b(Some(0), Some(25)), BOTH);
    }

    #[test]
    fn classes_of_three_arms() {
        assert_eq!(code(&[None, None, None]), "no_arm");
        assert_eq!(code(&[Some(0), None, None]), "arm0");
        assert_eq!(code(&[None, None, Some(4)]), "arm2");
        assert_eq!(code(&[Some(0), Some(3), None]), "arm0+arm1");
        assert_eq!(code(&[Some(0), Some(0), Some(0)]), "all");
        assert_eq!(code(&[Some(0), Some(5), Some(10)]), "all");
        // 80 % of 0.35 rad = 0.28 rad, 23 steps after the start.
        assert_eq!(code(&[Some(0), Some(30), None]), "arm0_then_arm1");
        assert_eq!(code(&[Some(30), None, Some(0)]), "arm2_then_arm0");
        assert_eq!(code(&[Some(0), Some(30), Some(60)]), "arm0_then_arm1_then_arm2");
        assert_eq!(code(&[Some(30), Some(0), Some(32)]), "arm1_then_arm0+arm2");
        // A phase ends when every arm of it has mostly finished: arm 2 starts after arm 0's
        // finish (step 23) but before arm 1's (step 28), so it joins them.
        assert_eq!(code(&[Some(0), Some(5), Some(24)]), "all");
        assert_eq!(code(&[Some(0), Some(5), Some(29)]), "arm0+arm1_then_arm2");
        // All three together but the pot low: uneven.
        let mut low = series_n(&[Some(0), Some(0), Some(0)], 0.35);
        low.pot_height = vec![0.03; 101];
        assert_eq!(classify(&low, &Thresholds::default()).behaviour, Behaviour::Uneven { arms: 3 });
        // A dropped grasp of the third arm names it.
        let mut lost = series_n(&[Some(0), None, None], 0.35);
        *lost.grasp[2].last_mut().unwrap() = 0.0;
        let c = classify(&lost, &Thresholds::default());
        assert_eq!(c.behaviour, Behaviour::Dropped);
        assert_eq!(c.dropped.as_deref(), Some("grasp lost: held (arm0, arm1, arm2) = (true, true, false)"));
    }

    #[test]
    fn codes_parse_back_and_bad_codes_are_named() {
        for arms in 2..=4 {
            let n = arms;
            let mut all = vec![Behaviour::NoArm, Behaviour::All { arms: n as u8 }, Behaviour::Uneven { arms: n as u8 }, Behaviour::Dropped];
            for a in 0..n {
                all.push(Behaviour::lifts(n, &[&[a]]));
                for b in (0..n).filter(|&b| b != a) {
                    all.push(Behaviour::lifts(n, &[&[a], &[b]]));
                    if n > 2 {
                        all.push(Behaviour::lifts(n, &[&[a, b]]));
                    }
                }
            }
            for b in all {
                assert_eq!(Behaviour::parse(&b.code(), n).unwrap(), b, "{} arms: {}", n, b.code());
            }
        }
        assert_eq!(LEFT_THEN_RIGHT.code(), "left_then_right");
        assert_eq!(Behaviour::lifts(3, &[&[1], &[0, 2]]).code(), "arm1_then_arm0+arm2");
        assert_eq!(Behaviour::lifts(3, &[&[1], &[0, 2]]).to_string(), "arm1 then arm0 and arm2");
        let e = Behaviour::parse("arm3", 3).unwrap_err().to_string();
        assert!(e.contains("unknown behaviour \"arm3\" for 3 arms") && e.contains("arm0, arm1, arm2"), "{e}");
        assert!(Behaviour::parse("left", 3).is_err() && Behaviour::parse("arm0", 2).is_err());
        assert!(Behaviour::parse("all", 2).is_err() && Behaviour::parse("both", 3).is_err());
        let e = Behaviour::parse("arm0_then_arm0", 3).unwrap_err().to_string();
        assert!(e.contains("arm arm0 in two places"), "{e}");
        let e = Behaviour::parse("arm0+arm1+arm2", 3).unwrap_err().to_string();
        assert!(e.contains("is \"all\" or \"uneven\""), "{e}");
    }

    #[test]
    fn constant_classes_are_the_parsed_ones() {
        assert_eq!(Behaviour::lifts(2, &[&[0], &[1]]), LEFT_THEN_RIGHT);
        assert_eq!(Behaviour::phases(3, &[0b001, 0b110]), Behaviour::parse("arm0_then_arm1+arm2", 3).unwrap());
        assert_eq!((LEFT.arms(), Behaviour::phases(3, &[0b100]).arms(), Behaviour::NoArm.arms()), (Some(2), Some(3), None));
    }

    #[test]
    fn small_travel_is_not_a_lift() {
        // A holding arm dragged by the pot: a few hundredths of a radian.
        let mut s = series(Some(0), None);
        s.j2[1] = (0..101).map(|t| 0.0008 * t as f64).collect(); // up to 0.08 rad
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, LEFT);
        // A short lift (6 steps = 0.075 rad) does not count either; 8 steps (0.1 rad) does.
        let arm = |cap: f64| {
            let j2 = ramp(Some(3), cap, 101);
            let mut s = series(None, None);
            s.handle_rise[1] = rise(&j2);
            s.j2[1] = j2;
            s
        };
        assert_eq!(classify(&arm(0.075), &Thresholds::default()).behaviour, Behaviour::NoArm);
        assert_eq!(classify(&arm(0.1), &Thresholds::default()).behaviour, RIGHT);
    }

    #[test]
    fn an_arm_lifts_only_if_the_pot_goes_up_with_it() {
        // Joint 2 travels to its limit but the handle stays down (the gripper slid up the bar).
        let mut s = series(Some(0), None);
        s.handle_rise[0] = vec![0.01; 101];
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, Behaviour::NoArm);
        s.handle_rise[0][60] = 0.031;
        assert_eq!(classify(&s, &Thresholds::default()).behaviour, LEFT);
    }

    #[test]
    fn thrown_fallen_tipped_or_released_is_dropped() {
        let th = Thresholds::default();
        let ok = series(Some(0), Some(0));
        assert_eq!(classify(&ok, &th).behaviour, BOTH);
        let cases: [(&str, Box<dyn Fn(&mut Series)>); 4] = [
            ("thrown", Box::new(|s: &mut Series| s.pot_step_move[40] = 0.98)),
            ("fell", Box::new(|s: &mut Series| s.pot_height[70] = -0.8)),
            ("tipped", Box::new(|s: &mut Series| s.tilt_deg[50] = 99.0)),
            ("grasp lost", Box::new(|s: &mut Series| *s.grasp[1].last_mut().unwrap() = 0.0)),
        ];
        for (why, spoil) in cases {
            let mut s = ok.clone();
            spoil(&mut s);
            let c = classify(&s, &th);
            assert_eq!(c.behaviour, Behaviour::Dropped, "{why}");
            assert!(c.dropped.as_deref().unwrap().starts_with(why), "{why}: {:?}", c.dropped);
        }
        // Just inside every limit: not dropped.
        let mut s = ok.clone();
        s.pot_step_move[40] = 0.029;
        s.pot_height[70] = -0.019;
        s.tilt_deg[50] = 14.9;
        assert_eq!(classify(&s, &th).behaviour, BOTH);
    }

    #[test]
    fn both_needs_the_pot_high_and_level() {
        let th = Thresholds::default();
        let mut low = series(Some(0), Some(0));
        low.pot_height = vec![0.04; 101];
        assert_eq!(classify(&low, &th).behaviour, Behaviour::Uneven { arms: 2 });
        let mut tilted = series(Some(0), Some(0));
        tilted.tilt_deg[30] = 20.0;
        assert_eq!(classify(&tilted, &th).behaviour, Behaviour::Uneven { arms: 2 });
        // One arm alone tilts the pot 31 deg: still "left", not dropped.
        let mut left = series(Some(0), None);
        left.tilt_deg = vec![31.0; 101];
        assert_eq!(classify(&left, &th).behaviour, LEFT);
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
    fn codes_and_labels() {
        use Behaviour::*;
        for (b, code) in [(NoArm, "no_arm"), (LEFT, "left"), (RIGHT, "right"), (BOTH, "both"), (LEFT_THEN_RIGHT, "left_then_right"), (RIGHT_THEN_LEFT, "right_then_left"), (Uneven { arms: 2 }, "uneven"), (Dropped, "dropped")] {
            assert_eq!(b.code(), code);
            assert_eq!(Behaviour::parse(code, 2).unwrap(), b);
        }
        assert_eq!(LEFT_THEN_RIGHT.to_string(), "left then right");
        assert_eq!(Uneven { arms: 2 }.to_string(), "both, uneven");
    }

    #[test]
    fn overall_is_the_most_frequent() {
        assert_eq!(overall(&[LEFT, BOTH, BOTH]), Some(BOTH));
        assert_eq!(overall(&[LEFT, BOTH]), Some(LEFT));
        assert_eq!(overall(&[]), None);
        let eps: Vec<Episode> = [series(Some(0), Some(0)), series(None, None), series(Some(1), Some(1))]
            .into_iter()
            .enumerate()
            .map(|(i, s)| Episode { episode: i as u64, series: s, returns: vec![10.0 * i as f64, 1.0] })
            .collect();
        let both = Expectation { cell: "case1-maximin", description: "both", accepts: Some(&[BOTH]) };
        let v = report(&eps, &Thresholds::default(), Some(both)).unwrap();
        assert_eq!(v.behaviour, "both");
        assert_eq!(v.pass, Some(true));
        assert_eq!(v.returns[0], 10.0);
        assert_eq!(v.per_episode[1], "no_arm");
        assert_eq!(v.share, "2/3");
        assert_eq!((v.cell.as_deref(), v.expected.as_deref()), (Some("case1-maximin"), Some("both")));
        let none = Expectation { accepts: None, ..both };
        assert_eq!(report(&eps, &Thresholds::default(), Some(none)).unwrap().pass, None);
        let back: Report = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
        assert_eq!(back, v);
        // Three arms: per-arm vectors of three.
        let eps: Vec<Episode> = (0..2).map(|i| Episode { episode: i, series: series_n(&[Some(0), Some(0), Some(0)], 0.35), returns: vec![1.0, 2.0, 3.0] }).collect();
        let all = Expectation { cell: "tri_case2-maximin", description: "all", accepts: Some(&[Behaviour::All { arms: 3 }]) };
        let v = report(&eps, &Thresholds::default(), Some(all)).unwrap();
        assert_eq!((v.arms, v.behaviour.as_str(), v.pass, v.returns.len(), v.lift_start_step.len()), (3, "all", Some(true), 3, 3));
        let mixed = vec![eps[0].clone(), Episode { episode: 7, series: series(None, None), returns: vec![0.0; 2] }];
        assert!(report(&mixed, &Thresholds::default(), None).unwrap_err().to_string().contains("episode 7 has 2 arms"));
    }
}
