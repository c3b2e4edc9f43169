//! Payoff probe: the empirical 2x2 stage game of the four constant policies (nobody lifts,
//! left only, right only, both) and what the core's operators pick on it.

use qvec_core::draw::DrawKey;
use qvec_core::env::{EnvError, Environment};
use qvec_core::operators::{select, Operator};
use qvec_core::JointSpace;

use crate::config::SceneConfig;
use crate::env::{TwoArmLift, LIFT};

/// One constant joint policy over a full episode, averaged over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// (left lifts, right lifts).
    pub lifts: [bool; 2],
    /// Mean undiscounted return R^i over the seeds.
    pub returns: [f64; 2],
    /// The same without the action term, and the mean number of steps in which arm i's
    /// joint 2 elevated: R^i = gross^i + c^i * lift_steps^i, so any cost vector can be
    /// evaluated without re-simulating.
    pub gross: [f64; 2],
    pub lift_steps: [f64; 2],
    pub max_height: f64,
    pub final_height: f64,
    pub max_tilt_deg: f64,
    pub final_tilt_deg: f64,
    /// Fraction of seeds in which each grasp is still held at the last step.
    pub grasp_held: [f64; 2],
}

#[derive(Clone, Debug)]
pub struct ProbedGame {
    pub costs: [f64; 2],
    /// Row-major, left arm most significant: (0,0), (0,L), (L,0), (L,L).
    pub cells: Vec<CellResult>,
    /// Joint actions picked (decoded: per arm, true = lift), for Max, Nash, Maximin.
    pub picks: Vec<(Operator, [bool; 2], usize)>,
}

pub fn run_cell(cfg: &SceneConfig, lifts: [bool; 2], seeds: u64) -> Result<CellResult, EnvError> {
    run_cell_after(cfg, lifts, seeds, 0)
}

/// [`run_cell`] from the state reached after `left_lead` steps in which the left arm alone
/// lifts (not counted): the continuation game of the paper's Table III, where the left arm has
/// already lifted and the question is which arm should move next.
pub fn run_cell_after(cfg: &SceneConfig, lifts: [bool; 2], seeds: u64, left_lead: u64) -> Result<CellResult, EnvError> {
    if left_lead >= cfg.horizon {
        return Err(EnvError::new(format!(
            "probe lead-in of {left_lead} steps leaves no step of the {}-step episode",
            cfg.horizon
        )));
    }
    let mut acc = CellResult {
        lifts,
        returns: [0.0; 2],
        gross: [0.0; 2],
        lift_steps: [0.0; 2],
        max_height: f64::MIN,
        final_height: 0.0,
        max_tilt_deg: 0.0,
        final_tilt_deg: 0.0,
        grasp_held: [0.0; 2],
    };
    let action = |l: bool| if l { LIFT } else { 0 };
    let joint = [action(lifts[0]), action(lifts[1])];
    for seed in 0..seeds {
        let mut env = TwoArmLift::new(cfg.clone(), seed)?;
        env.reset(0)?;
        for _ in 0..left_lead {
            env.step(&[LIFT, 0])?;
        }
        loop {
            let s = env.step(&joint)?;
            for i in 0..2 {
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
                acc.grasp_held[0] += s.diagnostics[4] / seeds as f64;
                acc.grasp_held[1] += s.diagnostics[5] / seeds as f64;
                break;
            }
        }
    }
    Ok(acc)
}

pub fn stage_game(cfg: &SceneConfig, seeds: u64) -> Result<ProbedGame, EnvError> {
    stage_game_after(cfg, seeds, 0)
}

/// The stage game from the state after `left_lead` left-only lifting steps (Table III).
pub fn stage_game_after(cfg: &SceneConfig, seeds: u64, left_lead: u64) -> Result<ProbedGame, EnvError> {
    if seeds == 0 {
        return Err(EnvError::new("probe needs at least one seed"));
    }
    let mut cells = Vec::new();
    for lifts in [[false, false], [false, true], [true, false], [true, true]] {
        cells.push(run_cell_after(cfg, lifts, seeds, left_lead)?);
    }
    ProbedGame::from_cells(cfg.costs, cells)
}

/// A lead-in to a state of the lifting path, as a list of joint actions: `b10` = both arms lift
/// 10 steps, `l3` = the left alone 3, `r3` = the right alone 3, parts joined by commas; `b0`
/// is the reset state.
pub fn lead_in(spec: &str) -> Result<Vec<[usize; 2]>, EnvError> {
    let mut steps = Vec::new();
    for part in spec.split(',') {
        let bad = || EnvError::new(format!("lead-in {spec:?}: part {part:?}; expected b, l or r then a step count"));
        let who = part.get(..1).ok_or_else(bad)?;
        let n: usize = part[1..].parse().map_err(|_| bad())?;
        let a = match who {
            "b" => [LIFT, LIFT],
            "l" => [LIFT, 0],
            "r" => [0, LIFT],
            _ => return Err(bad()),
        };
        steps.extend(std::iter::repeat(a).take(n));
    }
    Ok(steps)
}

/// What one step of a joint-2 joint action does from a lead-in state.
#[derive(Clone, Debug)]
pub struct StepCell {
    pub lifts: [bool; 2],
    /// Pot centre rise in the step, m; tilt change, deg.
    pub rise: f64,
    pub tilt_deg: f64,
    /// Per arm: the height, angle and gripper terms of the step's reward.
    pub terms: [[f32; 3]; 2],
}

/// The one-step game the Q-values are built from (Q^i(s, a) = r^i(s, a) + gamma V^i(s')):
/// from the state `lead` reaches (from reset of episode 0), each arm's reward for one more
/// step of each joint-2 action, with the operators' picks. Where the episode-level
/// [`stage_game`] assumes constant policies, this is the game at one state of the path.
pub fn step_game(env: &mut TwoArmLift, lead: &[[usize; 2]]) -> Result<(ProbedGame, Vec<StepCell>), EnvError> {
    if lead.len() as u64 >= env.config().horizon {
        return Err(EnvError::new(format!(
            "lead-in of {} steps leaves no step of the {}-step episode",
            lead.len(),
            env.config().horizon
        )));
    }
    let mut cells = Vec::new();
    let mut detail = Vec::new();
    for lifts in [[false, false], [false, true], [true, false], [true, true]] {
        env.reset(0)?;
        for a in lead {
            env.step(a)?;
        }
        let before = env.reading();
        let s = env.step(&lifts.map(|l| if l { LIFT } else { 0 }))?;
        let after = env.reading();
        let t = &s.reward_terms;
        detail.push(StepCell {
            lifts,
            rise: after.height - before.height,
            tilt_deg: (after.tilt - before.tilt).to_degrees(),
            terms: [0, 1].map(|i| [t[i][0], t[i][1], t[i][2]]),
        });
        cells.push(CellResult {
            lifts,
            returns: [0.0; 2],
            gross: [0, 1].map(|i| (s.rewards[i] - t[i][3]) as f64),
            lift_steps: lifts.map(|l| l as u8 as f64),
            max_height: after.height,
            final_height: after.height,
            max_tilt_deg: after.tilt.to_degrees(),
            final_tilt_deg: after.tilt.to_degrees(),
            grasp_held: after.grasp.map(|g| g as u8 as f64),
        });
    }
    Ok((ProbedGame::from_cells(env.config().costs, cells)?, detail))
}

/// The true one-step game at the scene's current state: each arm's reward r^i(s, a) for one
/// step of every joint action a (row-major over both arms' actions, left arm most significant:
/// the order of the networks' tables), simulated from a snapshot of s. The scene is back at s
/// afterwards. Where [`step_game`] looks at the four joint-2 actions of a lead-in state, this
/// covers the whole joint action space at any state (operator agreement).
pub fn one_step_game(env: &mut TwoArmLift) -> Result<Vec<Vec<f32>>, EnvError> {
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
pub fn one_step_rollout(env: &mut TwoArmLift, op: Operator, episode: u64) -> Result<(Vec<usize>, crate::behaviour::Classification), EnvError> {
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
    pub fn from_cells(costs: [f64; 2], mut cells: Vec<CellResult>) -> Result<Self, EnvError> {
        if cells.len() != 4 {
            return Err(EnvError::new(format!("a 2x2 stage game needs 4 cells, got {}", cells.len())));
        }
        for c in &mut cells {
            for i in 0..2 {
                c.returns[i] = c.gross[i] + costs[i] * c.lift_steps[i];
            }
        }
        let space = JointSpace::new(&[2, 2]).map_err(|e| EnvError::new(format!("{e:?}")))?;
        let q: Vec<Vec<f32>> = (0..2).map(|i| cells.iter().map(|c| c.returns[i] as f32).collect()).collect();
        let qs: Vec<&[f32]> = q.iter().map(|v| v.as_slice()).collect();
        let mut picks = Vec::new();
        for op in Operator::ALL {
            let out = select(op, &space, &qs, DrawKey::acting(0, 0, 0), 1e-3);
            let a = space.decode(out.joint);
            picks.push((op, [a[0] == 1, a[1] == 1], out.candidates));
        }
        Ok(Self { costs, cells, picks })
    }

    pub fn with_costs(&self, costs: [f64; 2]) -> Result<Self, EnvError> {
        Self::from_cells(costs, self.cells.clone())
    }
}

/// One line per state: the four cells and the picks, then each cell's rise, tilt and terms.
pub fn render_step(lead: &str, game: &ProbedGame, cells: &[StepCell]) -> String {
    let r = &game.cells;
    let picks: Vec<String> =
        game.picks.iter().map(|(op, a, _)| format!("{op:?} ({}, {})", label(a[0]), label(a[1]))).collect();
    let mut s = format!(
        "{lead:>10}: (0,0) ({:6.2},{:6.2})  (0,-.1) ({:6.2},{:6.2})  (-.1,0) ({:6.2},{:6.2})  (-.1,-.1) ({:6.2},{:6.2})   {}\n",
        r[0].returns[0], r[0].returns[1], r[1].returns[0], r[1].returns[1],
        r[2].returns[0], r[2].returns[1], r[3].returns[0], r[3].returns[1],
        picks.join("  ")
    );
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
    for c in cells {
        s += &format!(
            "    ({:>4}, {:>4}): centre {:+.4} m, tilt {:+.2} deg; height/angle/gripper terms left {:+.2?} right {:+.2?}\n",
            label(c.lifts[0]), label(c.lifts[1]), c.rise, c.tilt_deg, c.terms[0], c.terms[1]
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
    pub fn pick(&self, op: Operator) -> [bool; 2] {
        self.picks.iter().find(|p| p.0 == op).map(|p| p.1).expect("all three operators are probed")
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        s += &format!(
            "stage game of constant policies, c = ({}, {}); lift = joint 2 at -0.1 (action {LIFT}), returns (R1 left, R2 right)\n",
            self.costs[0], self.costs[1]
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
        s += "per cell: max/final pot height (m), max/final tilt (deg), grasps held at end (left, right)\n";
        for c in &self.cells {
            s += &format!(
                "  ({:>4}, {:>4})  height {:.3}/{:.3}  tilt {:5.1}/{:5.1}  held ({:.2}, {:.2})\n",
                label(c.lifts[0]),
                label(c.lifts[1]),
                c.max_height,
                c.final_height,
                c.max_tilt_deg,
                c.final_tilt_deg,
                c.grasp_held[0],
                c.grasp_held[1]
            );
        }
        for (op, a, n) in &self.picks {
            s += &format!("{op:?}: ({}, {})  [candidates {n}]\n", label(a[0]), label(a[1]));
        }
        s
    }
}
