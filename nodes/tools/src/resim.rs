//! Re-simulation of a recorded run: feed the bag's applied joint actions to a fresh
//! [`PotLift`] and check every recorded state and reward.
//!
//! For each episode of the bag: `reset(episode)` with the run's scene config and seed (the reset
//! is a pure function of (seed, episode)) must give the recorded reset state (step 0); then for
//! each step t the joint action the sim applied (`applied_actions` of the SimState of step t)
//! must lead to the recorded SimState of step t: observation within `state_tol` (absolute,
//! per component), rewards within `reward_tol`, the same done flag. The first difference is the
//! report's [`Divergence`]: episode, step, component (a joint angle, velocity or pot reading, by
//! the env's state names) and size.
//!
//! The scene config and seed come from the bag's `qvec_run` metadata: `scene_config_json` (the
//! whole [`SceneConfig`] as JSON) if present, else `scene_preset` (default case1) with `costs`
//! ("c1,c2" or a preset name); the seed from `env_seed`, else `seed`. Command-line flags override.

use qvec_scene::{PotLift, Preset, SceneChoice, SceneConfig};
use anyhow::{anyhow, bail, Context, Result};
use qvec_core::env::Environment;
use qvec_msgs::SimState;
use qvec_bag::{summary::sim_states, Bag, RUN_METADATA};
use std::collections::BTreeMap;
use std::fmt;

/// Default tolerances: recorded observations and rewards are f32; a re-simulation on the same
/// build reproduces them exactly, and 1e-4 leaves room for another CPU's last-bit differences.
pub const DEFAULT_STATE_TOL: f64 = 1e-4;
pub const DEFAULT_REWARD_TOL: f64 = 1e-4;

/// The first place the re-simulation left the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    pub episode: u64,
    pub step: u64,
    /// "state", "reward" or "done".
    pub quantity: &'static str,
    pub index: usize,
    /// State component or agent name.
    pub name: String,
    pub recorded: f64,
    pub resimulated: f64,
    pub size: f64,
    pub tolerance: f64,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "first divergence: episode {}, step {}, {}[{}] ({}): recorded {}, re-simulated {}, |difference| {:.3e} > tolerance {:.0e}",
            self.episode, self.step, self.quantity, self.index, self.name, self.recorded, self.resimulated, self.size, self.tolerance
        )
    }
}

#[derive(Clone, Debug, Default)]
pub struct ResimReport {
    pub episodes: usize,
    pub steps: u64,
    pub max_state_diff: f64,
    pub max_reward_diff: f64,
    pub divergence: Option<Divergence>,
}

/// Scene config and seed of a bag's run (see the module docs); `None`s keep the bag's.
pub fn scene_of(bag: &Bag, preset: Option<Preset>, costs: Option<&str>, seed: Option<u64>) -> Result<(SceneConfig, u64)> {
    // The run manifest (bags from `qvec train`/`qvec eval`) says everything; flags still win.
    if let (Some(m), None, None) = (crate::manifest::RunManifest::of_bag(bag)?, preset, costs) {
        let (scene, run_seed) = m.scene()?;
        return Ok((scene, seed.unwrap_or(run_seed)));
    }
    let empty = BTreeMap::new();
    let meta = bag.metadata_named(RUN_METADATA).unwrap_or(&empty);
    // A bag's whole scene (scene_config_json) unless a preset is asked for; its preset otherwise.
    let base = match (preset, meta.get("scene_config_json")) {
        (None, Some(j)) => Some(serde_json::from_str::<SceneConfig>(j).context("bag metadata scene_config_json")?),
        _ => None,
    };
    // A bag's own preset and costs, unless its whole scene is recorded.
    let recorded = match base {
        None => SceneChoice::of_record(meta.get("scene_preset").map(String::as_str), meta.get("costs").map(String::as_str)).map_err(|e| anyhow!("bag metadata: {e}"))?,
        Some(_) => SceneChoice::default(),
    };
    let preset = preset.or(recorded.preset).or(base.is_none().then_some(Preset::Case1));
    let costs = costs.map(str::to_string).or(recorded.costs);
    let cfg = SceneChoice { base, preset, arms: None, costs }.build().map_err(|e| anyhow!("{e}"))?;
    let seed = match seed {
        Some(s) => s,
        None => match meta.get("env_seed").or(meta.get("seed")) {
            Some(s) => s.parse().map_err(|_| anyhow!("bag metadata seed {s:?} is not a number"))?,
            None => 0,
        },
    };
    Ok((cfg, seed))
}

fn first_over(rec: &[f32], sim: &[f32], tol: f64) -> (f64, Option<(usize, f64, f64, f64)>) {
    let mut max = 0.0f64;
    let mut first = None;
    for (i, (&a, &b)) in rec.iter().zip(sim).enumerate() {
        let d = (a as f64 - b as f64).abs();
        let d = if d.is_nan() { f64::INFINITY } else { d };
        max = max.max(d);
        if d > tol && first.is_none() {
            first = Some((i, a as f64, b as f64, d));
        }
    }
    (max, first)
}

/// One recorded episode re-simulated step by step and checked against the recording: `visit`
/// sees the scene after the reset (step 0) and after each recorded step. Stops at the first
/// divergence, which it leaves in `rep` (the scene is then no longer the recorded one). A visitor
/// that steps the scene must leave it as it found it (`PotLift::snapshot`/`restore`).
pub fn replay_episode(
    env: &mut PotLift,
    e: u64,
    steps: &BTreeMap<u64, &SimState>,
    state_tol: f64,
    reward_tol: f64,
    rep: &mut ResimReport,
    visit: &mut dyn FnMut(u64, &mut PotLift) -> Result<()>,
) -> Result<()> {
    let names = env.spec().state_names.clone();
    let agent = |i: usize| match i {
        0 => "left arm".to_string(),
        1 => "right arm".to_string(),
        i => format!("agent {i}"),
    };
    let Some(s0) = steps.get(&0) else { bail!("episode {e} has no recorded reset state (step 0)") };
    rep.episodes += 1;
    let obs = env.reset(e).map_err(|x| anyhow!("reset({e}): {x}"))?;
    let diverge = |t: u64, quantity: &'static str, (i, a, b, d): (usize, f64, f64, f64), tol: f64, name: String| Divergence {
        episode: e,
        step: t,
        quantity,
        index: i,
        name,
        recorded: a,
        resimulated: b,
        size: d,
        tolerance: tol,
    };
    if s0.observation.len() != obs.len() {
        bail!("episode {e}: recorded state has {} components, the scene {}; wrong scene config?", s0.observation.len(), obs.len());
    }
    let (m, first) = first_over(&s0.observation, &obs, state_tol);
    rep.max_state_diff = rep.max_state_diff.max(m);
    if let Some(f) = first {
        rep.divergence = Some(diverge(0, "state", f, state_tol, names.get(f.0).cloned().unwrap_or_default()));
        return Ok(());
    }
    visit(0, env)?;
    let last = *steps.keys().next_back().unwrap();
    for t in 1..=last {
        let Some(s) = steps.get(&t) else { bail!("episode {e}: step {t} is missing from the bag (damaged or partial recording)") };
        let actions: Vec<usize> = s.applied_actions.iter().map(|&a| a as usize).collect();
        let r = env.step(&actions).map_err(|x| anyhow!("episode {e} step {t}: {x}"))?;
        rep.steps += 1;
        let (m, first) = first_over(&s.observation, &r.state, state_tol);
        rep.max_state_diff = rep.max_state_diff.max(m);
        if let Some(f) = first {
            rep.divergence = Some(diverge(t, "state", f, state_tol, names.get(f.0).cloned().unwrap_or_default()));
            return Ok(());
        }
        let (m, first) = first_over(&s.rewards, &r.rewards, reward_tol);
        rep.max_reward_diff = rep.max_reward_diff.max(m);
        if let Some(f) = first {
            rep.divergence = Some(diverge(t, "reward", f, reward_tol, agent(f.0)));
            return Ok(());
        }
        if s.done != r.done() {
            let f = (0, s.done as u8 as f64, r.done() as u8 as f64, 1.0);
            rep.divergence = Some(diverge(t, "done", f, 0.0, "episode end".into()));
            return Ok(());
        }
        visit(t, env)?;
    }
    Ok(())
}

/// The recorded states of a bag by episode and step.
pub fn states_by_episode(states: &BTreeMap<(u64, u64), SimState>) -> BTreeMap<u64, BTreeMap<u64, &SimState>> {
    let mut by_ep: BTreeMap<u64, BTreeMap<u64, &SimState>> = BTreeMap::new();
    for ((e, t), s) in states {
        by_ep.entry(*e).or_default().insert(*t, s);
    }
    by_ep
}

/// Re-simulate every episode of `bag` (or only `episodes`).
pub fn resim(bag: &Bag, cfg: SceneConfig, seed: u64, state_tol: f64, reward_tol: f64, episodes: Option<&[u64]>) -> Result<ResimReport> {
    let states = sim_states(bag)?;
    anyhow::ensure!(!states.is_empty(), "{}: no SimState messages to re-simulate", bag.path.display());
    let by_ep = states_by_episode(&states);
    let mut env = PotLift::new(cfg, seed).map_err(|e| anyhow!("{e}"))?;
    let mut rep = ResimReport::default();
    for (&e, steps) in &by_ep {
        if episodes.is_some_and(|v| !v.contains(&e)) {
            continue;
        }
        replay_episode(&mut env, e, steps, state_tol, reward_tol, &mut rep, &mut |_, _| Ok(()))?;
        if rep.divergence.is_some() {
            return Ok(rep);
        }
    }
    Ok(rep)
}
