//! Operator agreement: did the networks learn the game their operator needs?
//!
//! For every state a recorded greedy episode visited, the true one-step game is computed by
//! simulation ([`qvec_scene::probe::one_step_game`]: from that state's full MuJoCo state, one
//! step of every joint action, each arm's reward), and the joint action the agents took there
//! is checked against each operator's choices on that game ([`qvec_core::operators::choices`],
//! ties within [`TIE_TOLERANCE`]). The states are the recording's, reached by re-simulating its
//! applied joint actions and checked against it step by step ([`crate::resim`]).
//!
//! The one-step game is r(s, a), not the learned Q(s, a) = r + gamma V(s'): with gamma > 0 an
//! operator applied to the true Q may choose otherwise where the next state's value differs
//! between joint actions. Agreement is therefore the share of states where the learned choice
//! is also the immediate game's, a direct measure beside the behaviour class, not a pass mark.
//!
//! **Which arms lift.** The joint action counts whole, elbow components included. With three
//! arms most of a holding arm's elbow moves change its reward by more than the tie tolerance,
//! so the whole-action agreement mostly measures the holding arms' elbow habit. Beside it, the
//! agreement on the lift components alone ([`qvec_scene::lifts`]): whether the arms that
//! elevated joint 2 are exactly those of one of the operator's choices.
//!
//! **Exploitability.** At every state also the NashConv of the operator's choice
//! ([`qvec_core::strategies::nash_conv`]: what the arms together could gain by each deviating
//! alone): on the learned game, the recorded acting Q-values, with the choice recomputed from
//! them as the agents made it ([`qvec_core::dqn::choice`]); and on the true one-step game,
//! for that same choice. Zero on the learned game for a Nash or correlated equilibrium
//! operator (up to the Nash tolerance); Max and Maximin may leave a gain. Each agent also
//! records the learned figure with its action (`AgentAction.nash_conv`); it must equal the
//! recomputed one bit for bit, or the agreement fails naming the step.

use crate::resim::{replay_episode, scene_of, states_by_episode, ResimReport, DEFAULT_REWARD_TOL, DEFAULT_STATE_TOL};
use anyhow::{anyhow, bail, Result};
use qvec_bag::{summary::sim_states, Bag};
use qvec_core::operators::{choices, Operator};
use qvec_core::strategies::{nash_conv, Strategy};
use qvec_msgs::{AgentAction, QValues};
use qvec_core::{Environment, JointSpace};
use qvec_scene::probe::one_step_game;
use qvec_scene::{lifts, PotLift};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Rewards within this of the best count as ties on the simulated game (reward units; the
/// per-step rewards are O(1)-O(10), and a simulated game is not exact to the last bit).
pub const TIE_TOLERANCE: f32 = 1e-3;

/// How often the learned joint action was each operator's choice on the true one-step game.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Agreement {
    /// States visited (every step of every episode, the last state excluded: no action there).
    pub states: usize,
    pub tie_tolerance: f32,
    /// Per operator ("max", "nash", "maximin", "welfare"): states where the learned joint action
    /// was among its choices.
    pub matched: BTreeMap<String, usize>,
    /// Per operator: states where the arms that lifted were those of one of its choices, the
    /// elbow components aside (absent in results computed before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_matched: Option<BTreeMap<String, usize>>,
    /// Mean NashConv of the run's choice over the states, on the learned Q-game (absent where
    /// the bag holds no acting Q-values or no manifest) and on the true one-step game (absent
    /// in results computed before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nash_conv_learned: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nash_conv_true: Option<f64>,
}

impl Agreement {
    /// The share of states where the learned joint action was `op`'s choice.
    pub fn rate(&self, op: &str) -> Option<f64> {
        (self.states > 0).then(|| self.matched.get(op).copied().unwrap_or(0) as f64 / self.states as f64)
    }

    /// The share of states where the arms that lifted were those of one of `op`'s choices
    /// (None where not computed).
    pub fn lift_rate(&self, op: &str) -> Option<f64> {
        let m = self.lift_matched.as_ref()?;
        (self.states > 0).then(|| m.get(op).copied().unwrap_or(0) as f64 / self.states as f64)
    }
}

/// One visited state: the joint action taken and each operator's choices on the true game.
#[derive(Clone, Debug, Serialize)]
pub struct StateCheck {
    pub episode: u64,
    pub step: u64,
    /// Per-arm action indices of the joint action taken.
    pub taken: Vec<usize>,
    /// Per operator, its choices (per-arm action indices).
    pub choices: BTreeMap<String, Vec<Vec<usize>>>,
    /// The true one-step game, one table per arm over the joint actions (row-major).
    pub game: Vec<Vec<f32>>,
    /// NashConv of the run's choice on the learned game (the recorded Q-values) and on the
    /// true one.
    pub nash_conv_learned: Option<f64>,
    pub nash_conv_true: f64,
}

/// The operator agreement of a recorded MuJoCo evaluation (or training) bag.
pub fn agreement(bag: &Bag) -> Result<Agreement> {
    agreement_with(bag, &mut |_| {})
}

/// [`agreement`], handing every visited state's check to `visit`.
pub fn agreement_with(bag: &Bag, visit: &mut dyn FnMut(StateCheck)) -> Result<Agreement> {
    let (cfg, seed) = scene_of(bag, None, None, None)?;
    let states = sim_states(bag)?;
    anyhow::ensure!(!states.is_empty(), "{}: no SimState messages", bag.path.display());
    let by_ep = states_by_episode(&states);
    // The run's operator and draws, and the acting Q-values the agents exchanged.
    let config = crate::manifest::RunManifest::of_bag(bag)?.map(|m| m.config);
    let mut learned: BTreeMap<(u64, u64), BTreeMap<u32, Vec<f32>>> = BTreeMap::new();
    for (_, m) in bag.decode_all::<QValues>("q_values")? {
        if m.kind == QValues::KIND_ACTING {
            learned.entry((m.episode, m.step)).or_default().insert(m.agent_id, m.values);
        }
    }
    // The NashConv each agent recorded with its action (NaN in bags made before the field).
    let mut recorded: BTreeMap<(u64, u64), Vec<(u32, f64)>> = BTreeMap::new();
    for (_, a) in bag.decode_all::<AgentAction>("agent_action")? {
        if !a.nash_conv.is_nan() {
            recorded.entry((a.episode, a.step)).or_default().push((a.agent_id, a.nash_conv));
        }
    }
    let (mut sum_learned, mut n_learned, mut sum_true) = (0.0, 0usize, 0.0);
    let mut env = PotLift::new(cfg, seed).map_err(|e| anyhow!("{e}"))?;
    let space = JointSpace::new(&env.spec().action_sizes).map_err(|e| anyhow!("{e}"))?;
    let mut out = Agreement { tie_tolerance: TIE_TOLERANCE, ..Default::default() };
    let mut lift_matched = BTreeMap::new();
    for op in Operator::ALL {
        out.matched.insert(op.to_string(), 0);
        lift_matched.insert(op.to_string(), 0);
    }
    let lifting = |actions: &[usize]| -> Vec<bool> { actions.iter().map(|&a| lifts(a)).collect() };
    let mut rep = ResimReport::default();
    for (&e, steps) in &by_ep {
        replay_episode(&mut env, e, steps, DEFAULT_STATE_TOL, DEFAULT_REWARD_TOL, &mut rep, &mut |t, env| {
            // The joint action taken at s_t is the one applied in the state of step t + 1.
            let Some(next) = steps.get(&(t + 1)) else { return Ok(()) };
            let taken: Vec<usize> = next.applied_actions.iter().map(|&a| a as usize).collect();
            let j = space.encode(&taken).ok_or_else(|| anyhow!("episode {e} step {t}: applied {taken:?} outside the joint space"))?;
            let q = one_step_game(env).map_err(|x| anyhow!("episode {e} step {t}: {x}"))?;
            let tables: Vec<&[f32]> = q.iter().map(|v| v.as_slice()).collect();
            out.states += 1;
            // The choice as the agents made it, where the bag lets us recompute it; else the
            // joint action taken.
            let tables_at = learned.get(&(e, t)).filter(|a| a.len() == space.n_agents() && a.values().all(|v| v.len() == space.len()));
            let (chosen, nash_conv_learned) = match (config.as_ref().filter(|c| c.method.exchanges()), tables_at) {
                (Some(cfg), Some(a)) => {
                    let lq: Vec<&[f32]> = a.values().map(|v| v.as_slice()).collect();
                    let (_, st) = qvec_core::dqn::choice(cfg, &space, &lq, e, t);
                    let score = nash_conv(&space, &lq, &st.sigma);
                    // What the agents recorded must be what their Q-values give, to the bit.
                    for &(agent, x) in recorded.get(&(e, t)).into_iter().flatten() {
                        anyhow::ensure!(
                            x.to_bits() == score.to_bits(),
                            "episode {e} step {t}: agent {agent} recorded NashConv {x:e}, its recorded Q-values give {score:e}"
                        );
                    }
                    (st, Some(score))
                }
                _ => (Strategy::pure(space.len(), j), None),
            };
            let nash_conv_true = nash_conv(&space, &tables, &chosen.sigma);
            sum_true += nash_conv_true;
            if let Some(x) = nash_conv_learned {
                sum_learned += x;
                n_learned += 1;
            }
            let taken_lifts = lifting(&taken);
            let mut check = StateCheck { episode: e, step: t, taken, choices: BTreeMap::new(), game: Vec::new(), nash_conv_learned, nash_conv_true };
            for op in Operator::ALL {
                let set = choices(op, &space, &tables, TIE_TOLERANCE);
                if set.contains(&j) {
                    *out.matched.get_mut(op.name()).expect("every operator has a count") += 1;
                }
                let decoded: Vec<Vec<usize>> = set.iter().map(|&c| space.decode(c)).collect();
                if decoded.iter().any(|c| lifting(c) == taken_lifts) {
                    *lift_matched.get_mut(op.name()).expect("every operator has a count") += 1;
                }
                check.choices.insert(op.to_string(), decoded);
            }
            check.game = q;
            visit(check);
            Ok(())
        })?;
        if let Some(d) = &rep.divergence {
            bail!("{}: the re-simulation left the recording, so its states are not the visited ones: {d}", bag.path.display());
        }
    }
    out.lift_matched = Some(lift_matched);
    if out.states > 0 {
        out.nash_conv_true = Some(sum_true / out.states as f64);
        // Only where every visited state had its Q-values: a mean over some states is not the run's.
        out.nash_conv_learned = (n_learned == out.states).then(|| sum_learned / n_learned as f64);
    }
    Ok(out)
}
