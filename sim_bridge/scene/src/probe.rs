//! Payoff probe: the empirical 2x2 stage game of the four constant policies (nobody lifts,
//! left only, right only, both) and what the core's operators pick on it.

use qvec_core::draw::DrawKey;
use qvec_core::env::{EnvError, Environment};
use qvec_core::operators::{select, Operator};
use qvec_core::JointSpace;

use crate::config::SceneConfig;
use crate::env::{PotLift, LIFT};

/// One constant joint policy over a full episode, averaged over seeds. Per-arm fields in agent
/// order.
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// Per arm: whether its joint 2 lifts.
    pub lifts: Vec<bool>,
    /// Mean undiscounted return R^i over the seeds.
    pub returns: Vec<f64>,
    /// The same without the action term, and the mean number of steps in which arm i's
    /// joint 2 elevated: R^i = gross^i + c^i * lift_steps^i, so any cost vector can be
    /// evaluated without re-simulating.
    pub gross: Vec<f64>,
    pub lift_steps: Vec<f64>,
    pub max_height: f64,
    pub final_height: f64,
    pub max_tilt_deg: f64,
    pub final_tilt_deg: f64,
    /// Fraction of seeds in which each grasp is still held at the last step.
    pub grasp_held: Vec<f64>,
}

/// A lift/hold game of n arms: 2^n cells.
#[derive(Clone, Debug)]
pub struct ProbedGame {
    pub costs: Vec<f64>,
    /// Row-major, arm 0 most significant: (0,0), (0,L), (L,0), (L,L) for two arms
    /// ([`lift_masks`]).
    pub cells: Vec<CellResult>,
    /// Joint actions picked (decoded: per arm, true = lift), for Max, Nash, Maximin, with the
    /// number of candidates the tie-break chose among.
    pub picks: Vec<(Operator, Vec<bool>, usize)>,
    /// The distribution operators' distributions over the cells (row-major as `cells`), where
    /// defined for this many arms (nash_mixed: two).
    pub distributions: Vec<(Operator, Vec<f64>)>,
}

/// The 2^n lift masks of n arms in the networks' row-major order (arm 0 most significant).
pub fn lift_masks(n: usize) -> Vec<Vec<bool>> {
    (0..1usize << n).map(|j| (0..n).map(|i| (j >> (n - 1 - i)) & 1 == 1).collect()).collect()
}

fn lift_joint(lifts: &[bool]) -> Vec<usize> {
    lifts.iter().map(|&l| if l { LIFT } else { 0 }).collect()
}

pub fn run_cell(cfg: &SceneConfig, lifts: &[bool], seeds: u64) -> Result<CellResult, EnvError> {
    run_cell_after(cfg, lifts, seeds, 0)
}

/// [`run_cell`] from the state reached after `left_lead` steps in which arm 0 (the left arm)
/// alone lifts (not counted): the continuation game of the paper's Table III, where the left arm
/// has already lifted and the question is which arm should move next.
pub fn run_cell_after(cfg: &SceneConfig, lifts: &[bool], seeds: u64, left_lead: u64) -> Result<CellResult, EnvError> {
    if left_lead >= cfg.horizon {
        return Err(EnvError::new(format!(
            "probe lead-in of {left_lead} steps leaves no step of the {}-step episode",
            cfg.horizon
        )));
    }
    let n = cfg.arms;
    if lifts.len() != n {
        return Err(EnvError::new(format!("probe cell {lifts:?} has {} arms; the scene has {n}", lifts.len())));
    }
    let mut acc = CellResult {
        lifts: lifts.to_vec(),
        returns: vec![0.0; n],
        gross: vec![0.0; n],
        lift_steps: vec![0.0; n],
        max_height: f64::MIN,
        final_height: 0.0,
        max_tilt_deg: 0.0,
        final_tilt_deg: 0.0,
        grasp_held: vec![0.0; n],
    };
    let joint = lift_joint(lifts);
    let first_alone = lift_joint(&(0..n).map(|i| i == 0).collect::<Vec<_>>());
    for seed in 0..seeds {
        let mut env = PotLift::new(cfg.clone(), seed)?;
        env.reset(0)?;
        for _ in 0..left_lead {
            env.step(&first_alone)?;
        }
        loop {
            let s = env.step(&joint)?;
            for i in 0..n {
                acc.returns[i] += s.rewards[i] as f64 / seeds as f64;
                let action_term = s.reward_terms[i][3] as f64;
                acc.gross[i] += (s.rewards[i] as f64 - action_term) / seeds as f64;
                acc.lift_steps[i] += lifts[i] as u8 as f64 / seeds as f64;
            }
            acc.max_height = acc.max_height.max(s.diagnostics[0]);
            acc.max_tilt_deg = acc.max_tilt_deg.max(s.diagnostics[1]);
            if s.done() {
                acc.final_height += s.diagnostics[0] / seeds as f64;
                acc.final_tilt_deg += s.diagnostics[1] / seeds as f64;
                for (held, &g) in acc.grasp_held.iter_mut().zip(&env.reading().grasp) {
                    *held += g as u8 as f64 / seeds as f64;
                }
                break;
            }
        }
    }
    Ok(acc)
}

pub fn stage_game(cfg: &SceneConfig, seeds: u64) -> Result<ProbedGame, EnvError> {
    stage_game_after(cfg, seeds, 0)
}

/// The stage game from the state after `left_lead` steps of arm 0 lifting alone (Table III).
pub fn stage_game_after(cfg: &SceneConfig, seeds: u64, left_lead: u64) -> Result<ProbedGame, EnvError> {
    if seeds == 0 {
        return Err(EnvError::new("probe needs at least one seed"));
    }
    let mut cells = Vec::new();
    for lifts in lift_masks(cfg.arms) {
        cells.push(run_cell_after(cfg, &lifts, seeds, left_lead)?);
    }
    ProbedGame::from_cells(cfg.costs.clone(), cells)
}

/// A lead-in to a state of the lifting path, as a list of joint actions, parts joined by
/// commas: `b10` = every arm lifts 10 steps; `101x3` = the arms marked 1 lift 3 steps (one digit
/// per arm, arm 0 first); two arms also `l3` = the left alone 3, `r3` = the right alone 3.
/// `b0` is the reset state.
pub fn lead_in(spec: &str, arms: usize) -> Result<Vec<Vec<usize>>, EnvError> {
    let mut steps = Vec::new();
    for part in spec.split(',') {
        let bad = || {
            let two = if arms == 2 { ", l or r" } else { "" };
            EnvError::new(format!(
                "lead-in {spec:?}: part {part:?}; expected b{two} then a step count, or {arms} digits 0/1 (one per arm), x and a step count"
            ))
        };
        let (lifts, count) = if let Some((mask, count)) = part.split_once('x') {
            if mask.len() != arms || !mask.chars().all(|c| c == '0' || c == '1') {
                return Err(bad());
            }
            (mask.chars().map(|c| c == '1').collect::<Vec<_>>(), count)
        } else {
            let who = part.get(..1).ok_or_else(bad)?;
            let lifts = match who {
                "b" => vec![true; arms],
                "l" if arms == 2 => vec![true, false],
                "r" if arms == 2 => vec![false, true],
                _ => return Err(bad()),
            };
            (lifts, &part[1..])
        };
        let n: usize = count.parse().map_err(|_| bad())?;
        steps.extend(std::iter::repeat(lift_joint(&lifts)).take(n));
    }
    Ok(steps)
}

/// What one step of a joint-2 joint action does from a lead-in state.
#[derive(Clone, Debug)]
pub struct StepCell {
    pub lifts: Vec<bool>,
    /// Pot centre rise in the step, m; tilt change, deg.
    pub rise: f64,
    pub tilt_deg: f64,
    /// Per arm: the height, angle and gripper terms of the step's reward.
    pub terms: Vec<[f32; 3]>,
}

/// The one-step game the Q-values are built from (Q^i(s, a) = r^i(s, a) + gamma V^i(s')):
/// from the state `lead` reaches (from reset of episode 0), each arm's reward for one more
/// step of each joint-2 action, with the operators' picks. Where the episode-level
/// [`stage_game`] assumes constant policies, this is the game at one state of the path.
pub fn step_game(env: &mut PotLift, lead: &[Vec<usize>]) -> Result<(ProbedGame, Vec<StepCell>), EnvError> {
    if lead.len() as u64 >= env.config().horizon {
        return Err(EnvError::new(format!(
            "lead-in of {} steps leaves no step of the {}-step episode",
            lead.len(),
            env.config().horizon
        )));
    }
    let n = env.arms();
    let mut cells = Vec::new();
    let mut detail = Vec::new();
    env.reset(0)?;
    for a in lead {
        env.step(a)?;
    }
    let at = env.snapshot();
    for lifts in lift_masks(n) {
        let before = env.reading();
        let s = env.step(&lift_joint(&lifts));
        let after = env.reading();
        env.restore(&at)?;
        let s = s?;
        let t = &s.reward_terms;
        detail.push(StepCell {
            lifts: lifts.clone(),
            rise: after.height - before.height,
            tilt_deg: (after.tilt - before.tilt).to_degrees(),
            terms: (0..n).map(|i| [t[i][0], t[i][1], t[i][2]]).collect(),
        });
        cells.push(CellResult {
            lift_steps: lifts.iter().map(|&l| l as u8 as f64).collect(),
            lifts,
            returns: vec![0.0; n],
            gross: (0..n).map(|i| (s.rewards[i] - t[i][3]) as f64).collect(),
            max_height: after.height,
            final_height: after.height,
            max_tilt_deg: after.tilt.to_degrees(),
            final_tilt_deg: after.tilt.to_degrees(),
            grasp_held: after.grasp.iter().map(|&g| g as u8 as f64).collect(),
        });
    }
    Ok((ProbedGame::from_cells(env.config().costs.clone(), cells)?, detail))
}

/// The true one-step game at the scene's current state: each arm's reward r^i(s, a) for one
/// step of every joint action a (row-major over both arms' actions, left arm most significant:
/// the order of the networks' tables), simulated from a snapshot of s. The scene is back at s
/// afterwards. Where [`step_game`] looks at the four joint-2 actions of a lead-in state, this
/// covers the whole joint action space at any state (operator agreement).
pub fn one_step_game(env: &mut PotLift) -> Result<Vec<Vec<f32>>, EnvError> {
    let space = JointSpace::new(&env.spec().action_sizes).map_err(|e| EnvError::new(e.to_string()))?;
    let at = env.snapshot();
    let mut q = vec![vec![0.0f32; space.len()]; space.n_agents()];
    for j in 0..space.len() {
        let r = env.step(&space.decode(j));
        env.restore(&at)?;
        let r = r?;
        for (i, table) in q.iter_mut().enumerate() {
            table[j] = r.rewards[i];
        }
    }
    Ok(q)
}

/// One episode played on the true one-step game: at every state, the joint action `op` picks
/// on [`one_step_game`] (the shared tie-break of episode 0), i.e. what the operator would do if
/// the agents had learned the immediate game exactly (gamma = 0). Returns the joint actions
/// taken and the episode's behaviour class: what a reward design asks of each operator, before
/// any training.
pub fn one_step_rollout(env: &mut PotLift, op: Operator, episode: u64) -> Result<(Vec<usize>, crate::behaviour::Classification), EnvError> {
    let space = JointSpace::new(&env.spec().action_sizes).map_err(|e| EnvError::new(e.to_string()))?;
    let names = env.spec().diagnostics.clone();
    let mut series = crate::behaviour::Series::default();
    let bad = |e: anyhow::Error| EnvError::new(format!("{e:#}"));
    env.reset(episode)?;
    series.push_diagnostics(&names, &env.diagnostics()).map_err(bad)?;
    let mut joints = Vec::new();
    for step in 0.. {
        let q = one_step_game(env)?;
        let tables: Vec<&[f32]> = q.iter().map(|t| t.as_slice()).collect();
        let j = select(op, &space, &tables, DrawKey::acting(0, episode, step), 1e-3).joint;
        joints.push(j);
        let r = env.step(&space.decode(j))?;
        series.push_diagnostics(&names, &r.diagnostics).map_err(bad)?;
        if r.done() {
            break;
        }
    }
    Ok((joints, crate::behaviour::classify(&series, &crate::behaviour::Thresholds::default())))
}

impl ProbedGame {
    /// The game for cost vector `costs` on already simulated cells (physics does not depend
    /// on the costs), with the operators' picks.
    pub fn from_cells(costs: Vec<f64>, mut cells: Vec<CellResult>) -> Result<Self, EnvError> {
        let n = costs.len();
        if cells.len() != 1 << n || cells.iter().any(|c| c.lifts.len() != n) {
            return Err(EnvError::new(format!(
                "a lift/hold game of {n} arms needs {} cells of {n} arms, got {}",
                1 << n,
                cells.len()
            )));
        }
        for c in &mut cells {
            for i in 0..n {
                c.returns[i] = c.gross[i] + costs[i] * c.lift_steps[i];
            }
        }
        let space = JointSpace::new(&vec![2; n]).map_err(|e| EnvError::new(format!("{e:?}")))?;
        let q: Vec<Vec<f32>> = (0..n).map(|i| cells.iter().map(|c| c.returns[i] as f32).collect()).collect();
        let qs: Vec<&[f32]> = q.iter().map(|v| v.as_slice()).collect();
        let mut picks = Vec::new();
        for op in Operator::ALL {
            let out = select(op, &space, &qs, DrawKey::acting(0, 0, 0), 1e-3);
            let a = space.decode(out.joint);
            picks.push((op, a.iter().map(|&x| x == 1).collect(), out.candidates));
        }
        let distributions = Operator::STRATEGIES
            .into_iter()
            .filter(|op| op.max_agents().is_none_or(|most| n <= most))
            .map(|op| (op, qvec_core::operators::strategy(op, &space, &qs, DrawKey::acting(0, 0, 0)).expect("a distribution operator").sigma))
            .collect();
        Ok(Self { costs, cells, picks, distributions })
    }

    pub fn with_costs(&self, costs: Vec<f64>) -> Result<Self, EnvError> {
        Self::from_cells(costs, self.cells.clone())
    }

    pub fn arms(&self) -> usize {
        self.costs.len()
    }
}

/// A lift mask as the paper writes joint actions: (-0.1, 0) = arm 0 lifts, arm 1 holds.
pub fn mask_label(lifts: &[bool]) -> String {
    format!("({})", lifts.iter().map(|&l| label(l)).collect::<Vec<_>>().join(", "))
}

/// One line per state: the cells and the picks, then each cell's rise, tilt and terms.
pub fn render_step(lead: &str, game: &ProbedGame, cells: &[StepCell]) -> String {
    let r = &game.cells;
    let picks: Vec<String> = game
        .picks
        .iter()
        .map(|(op, a, _)| format!("{op:?} {}", mask_label(a)))
        .chain(game.distributions.iter().map(|(op, sigma)| format!("{op:?} {}", game.distribution_label(sigma))))
        .collect();
    let mut s = if game.arms() == 2 {
        format!(
            "{lead:>10}: (0,0) ({:6.2},{:6.2})  (0,-.1) ({:6.2},{:6.2})  (-.1,0) ({:6.2},{:6.2})  (-.1,-.1) ({:6.2},{:6.2})   {}\n",
            r[0].returns[0], r[0].returns[1], r[1].returns[0], r[1].returns[1],
            r[2].returns[0], r[2].returns[1], r[3].returns[0], r[3].returns[1],
            picks.join("  ")
        )
    } else {
        let mut s = format!("{lead:>10}: {}\n", picks.join("  "));
        for c in r {
            let v: Vec<String> = c.returns.iter().map(|x| format!("{x:6.2}")).collect();
            s += &format!("    {:>20} ({})\n", mask_label(&c.lifts), v.join(","));
        }
        s
    };
    if game.arms() == 2 {
        // The paper's Table III in cell form (case 2 costs included in the returns): the left arm
        // gains more by holding while the right levels than by lifting with it (p1 + delta > p2),
        // the right arm loses more by holding while the left lifts on than by lifting with it
        // (p1 - delta < p2 - 5), and the Nash action is (0, -0.1).
        let nash = game.pick(qvec_core::Operator::Nash);
        let (a, b) = (r[1].returns[0] > r[3].returns[0], r[2].returns[1] < r[3].returns[1]);
        s += &format!(
            "    Table III {}: left (0,-.1) {:.2} {} (-.1,-.1) {:.2} [p1 + delta > p2]; right (-.1,0) {:.2} {} (-.1,-.1) {:.2} [p1 - delta < p2 - 5]; Nash (0, -0.1): {}\n",
            if a && b && nash == [false, true] { "holds" } else { "does not hold" },
            r[1].returns[0],
            if a { ">" } else { "<=" },
            r[3].returns[0],
            r[2].returns[1],
            if b { "<" } else { ">=" },
            r[3].returns[1],
            if nash == [false, true] { "yes" } else { "no" }
        );
    }
    for c in cells {
        let terms: Vec<String> = c.terms.iter().map(|t| format!("{t:+.2?}")).collect();
        s += &format!(
            "    {}: centre {:+.4} m, tilt {:+.2} deg; height/angle/gripper terms per arm {}\n",
            mask_label(&c.lifts), c.rise, c.tilt_deg, terms.join(" ")
        );
    }
    s
}

fn label(l: bool) -> &'static str {
    if l {
        "-0.1"
    } else {
        "0"
    }
}

impl ProbedGame {
    pub fn pick(&self, op: Operator) -> Vec<bool> {
        self.picks.iter().find(|p| p.0 == op).map(|p| p.1.clone()).expect("all three operators are probed")
    }

    pub fn render(&self) -> String {
        let n = self.arms();
        let mut s = String::new();
        let costs: Vec<String> = self.costs.iter().map(|c| c.to_string()).collect();
        if n == 2 {
            s += &format!(
                "stage game of constant policies, c = ({}); lift = joint 2 at -0.1 (action {LIFT}), returns (R1 left, R2 right)\n",
                costs.join(", ")
            );
            s += "                      right 0                right -0.1\n";
            for l in [false, true] {
                let row: Vec<String> = [false, true]
                    .iter()
                    .map(|&r| {
                        let c = &self.cells[(l as usize) * 2 + r as usize];
                        format!("({:8.1}, {:8.1})", c.returns[0], c.returns[1])
                    })
                    .collect();
                s += &format!("left {:>4}   {}   {}\n", label(l), row[0], row[1]);
            }
        } else {
            s += &format!(
                "stage game of constant policies, c = ({}); lift = joint 2 at -0.1 (action {LIFT}), returns (R1, ..., R{n}) per joint action (arm 0 first)\n",
                costs.join(", ")
            );
            for c in &self.cells {
                let v: Vec<String> = c.returns.iter().map(|x| format!("{x:8.1}")).collect();
                s += &format!("{:>24}   ({})\n", mask_label(&c.lifts), v.join(", "));
            }
        }
        s += "per cell: max/final pot height (m), max/final tilt (deg), grasps held at end (per arm)\n";
        for c in &self.cells {
            let held: Vec<String> = c.grasp_held.iter().map(|h| format!("{h:.2}")).collect();
            s += &format!(
                "  {:>20}  height {:.3}/{:.3}  tilt {:5.1}/{:5.1}  held ({})\n",
                mask_label(&c.lifts),
                c.max_height,
                c.final_height,
                c.max_tilt_deg,
                c.final_tilt_deg,
                held.join(", ")
            );
        }
        for (op, a, k) in &self.picks {
            s += &format!("{op:?}: {}  [candidates {k}]\n", mask_label(a));
        }
        for (op, sigma) in &self.distributions {
            s += &format!("{op:?}: {}\n", self.distribution_label(sigma));
        }
        s
    }

    /// A distribution over the cells as "(-0.1, 0) 0.50 + (0, -0.1) 0.50" (positive cells only).
    pub fn distribution_label(&self, sigma: &[f64]) -> String {
        let parts: Vec<String> = self.cells.iter().zip(sigma).filter(|(_, &p)| p > 0.0).map(|(c, p)| format!("{} {p:.2}", mask_label(&c.lifts))).collect();
        parts.join(" + ")
    }
}
