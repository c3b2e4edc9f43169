//! Matrix games as repeated-game environments: the stage games of the paper's Tables I-III, or
//! any n-player game from a TOML file.
//!
//! Paper convention for the tables: agent 0 is the left arm (rows), agent 1 the right arm
//! (columns); action 0 is "stay" (0) and action 1 is "elevate" (-0.1). With h(0) = 0,
//! h(1) = p1, h(2) = p2 the pot-height reward for the number of arms lifting, and c^i the cost
//! of agent i's elevation:
//!
//!   R^i(a) = h(#lifting) + c^i [a_i = elevate]                    (Tables I and II)
//!
//! Table III adds the delta effect of section IV-B, Case 2: if only the left arm lifts, the
//! right arm's gripper reward drops by delta; if only the right arm lifts, the tilt reduction
//! adds delta to both.
//!
//! The state of the repeated game is [1, t / horizon]: the stage game does not depend on it, so
//! the true Q-vector is the stage game plus a constant, and the operators' picks are the
//! stage game's. Reaching the horizon truncates the episode (see [`crate::env`]).

use crate::env::{check_joint_action, EnvError, EnvSpec, Environment, StepResult};
use crate::space::JointSpace;
use serde::{Deserialize, Serialize};

/// Parameters of the paper's stage games.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableParams {
    /// Reward when one arm lifts.
    pub p1: f32,
    /// Reward when both arms lift.
    pub p2: f32,
    /// Table III's gripper/tilt effect (0 for Tables I and II).
    pub delta: f32,
    /// Elevation cost of each arm, c = (c^1, c^2).
    pub costs: [f32; 2],
}

impl Default for TableParams {
    /// p1 = 6, p2 = 10 satisfy the paper's p2 > p1 > p2 - 5 and p1 > 5.
    fn default() -> Self {
        Self { p1: 6.0, p2: 10.0, delta: 0.0, costs: [-5.0, -5.0] }
    }
}

/// An n-player normal-form game: `payoffs[i][j]` is agent i's reward for joint action j.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageGame {
    pub name: String,
    pub space: JointSpace,
    pub payoffs: Vec<Vec<f32>>,
    pub action_labels: Vec<Vec<String>>,
}

/// The TOML form of a game file.
///
/// ```toml
/// name = "matching_pennies"
/// actions = [2, 2]                 # k_i per agent
/// labels = [["heads", "tails"], ["heads", "tails"]]   # optional
/// # one row per joint action, row-major with agent 0 most significant: (0,0), (0,1), (1,0), (1,1)
/// payoffs = [[1, -1], [-1, 1], [-1, 1], [1, -1]]
/// horizon = 10                     # optional, default 10
/// ```
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GameFile {
    name: String,
    actions: Vec<usize>,
    #[serde(default)]
    labels: Option<Vec<Vec<String>>>,
    payoffs: Vec<Vec<f32>>,
    #[serde(default)]
    horizon: Option<u64>,
}

const STAY_ELEVATE: [&str; 2] = ["0", "-0.1"];

impl StageGame {
    /// The paper's two-arm stage game with parameters `p` (Tables I/II, III when delta != 0).
    pub fn table(name: &str, p: &TableParams) -> Self {
        let space = JointSpace::new(&[2, 2]).expect("2x2 space");
        let h = |lifting: usize| [0.0, p.p1, p.p2][lifting];
        let mut payoffs = vec![vec![0.0; 4]; 2];
        for j in 0..4 {
            let a = space.decode(j);
            let lifting = a[0] + a[1];
            for i in 0..2 {
                payoffs[i][j] = h(lifting) + if a[i] == 1 { p.costs[i] } else { 0.0 };
            }
            match (a[0], a[1]) {
                (1, 0) => payoffs[1][j] -= p.delta,
                (0, 1) => {
                    payoffs[0][j] += p.delta;
                    payoffs[1][j] += p.delta;
                }
                _ => {}
            }
        }
        let labels = vec![STAY_ELEVATE.iter().map(|s| s.to_string()).collect(); 2];
        Self { name: name.to_string(), space, payoffs, action_labels: labels }
    }

    /// Presets ([`PRESETS`]): "table1" (c = (-5,-5)), "table2" (c = (0,-5)), "table3" (c = (0,-5), delta = 5:
    /// p1 - delta < p2 - 5 and p1 + delta > p2), "pd" (prisoner's dilemma), "pennies" (matching
    /// pennies, no pure equilibrium).
    pub fn preset(name: &str) -> Result<Self, EnvError> {
        let base = TableParams::default();
        Ok(match name {
            "table1" => Self::table(name, &base),
            "table2" | "table3" => Self::preset_with_costs(name, [0.0, -5.0])?,
            // Cooperate = 0, defect = 1; T=5 > R=3 > P=1 > S=0.
            "pd" => Self::from_rows(name, &[2, 2], &[[3.0, 3.0], [0.0, 5.0], [5.0, 0.0], [1.0, 1.0]])?,
            "pennies" => Self::from_rows(name, &[2, 2], &[[1.0, -1.0], [-1.0, 1.0], [-1.0, 1.0], [1.0, -1.0]])?,
            other => {
                return Err(EnvError(format!("unknown game preset {other:?}; expected {} or a .toml game file", PRESETS.join(", "))))
            }
        })
    }

    /// A preset with other elevation costs: only the paper's tables have them.
    pub fn preset_with_costs(name: &str, costs: [f32; 2]) -> Result<Self, EnvError> {
        let base = TableParams::default();
        let params = match name {
            "table1" => base,
            "table2" => TableParams { costs: [0.0, -5.0], ..base },
            "table3" => TableParams { costs: [0.0, -5.0], delta: 5.0, ..base },
            other => return Err(EnvError(format!("costs apply to table1, table2, table3, not {other:?}"))),
        };
        Ok(Self::table(name, &TableParams { costs, ..params }))
    }

    /// A game from rows of payoffs, one row (one entry per agent) per joint action.
    pub fn from_rows<R: AsRef<[f32]>>(name: &str, actions: &[usize], rows: &[R]) -> Result<Self, EnvError> {
        let space = JointSpace::new(actions).map_err(|e| EnvError(format!("game {name:?}: {e}")))?;
        if rows.len() != space.len() {
            return Err(EnvError(format!(
                "game {name:?}: {} payoff rows, but actions {actions:?} make {} joint actions (one row each)",
                rows.len(),
                space.len()
            )));
        }
        let n = space.n_agents();
        let mut payoffs = vec![vec![0.0; space.len()]; n];
        for (j, row) in rows.iter().enumerate() {
            let row = row.as_ref();
            if row.len() != n {
                return Err(EnvError(format!(
                    "game {name:?}: payoff row {j} (joint action {:?}) has {} entries; expected one per agent ({n})",
                    space.decode(j),
                    row.len()
                )));
            }
            for (i, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(EnvError(format!(
                        "game {name:?}: payoff of agent {i} at joint action {:?} is {v}; expected a finite number",
                        space.decode(j)
                    )));
                }
                payoffs[i][j] = v;
            }
        }
        let labels = actions.iter().map(|&k| (0..k).map(|a| a.to_string()).collect()).collect();
        Ok(Self { name: name.to_string(), space, payoffs, action_labels: labels })
    }

    pub fn tables(&self) -> Vec<&[f32]> {
        self.payoffs.iter().map(|t| t.as_slice()).collect()
    }
}

/// A stage game repeated for `horizon` steps.
#[derive(Clone, Debug)]
pub struct MatrixGame {
    game: StageGame,
    spec: EnvSpec,
    step: u64,
}

pub const DEFAULT_HORIZON: u64 = 10;

/// The preset games' names ([`StageGame::preset`]).
pub const PRESETS: [&str; 5] = ["table1", "table2", "table3", "pd", "pennies"];

/// Whether a game argument (`qvec train --mock`, the tests) names a game file rather than a
/// preset: it ends in `.toml` or holds a `/`.
pub fn names_a_file(arg: &str) -> bool {
    arg.ends_with(".toml") || arg.contains('/')
}

/// The matrix game of a mock run, the one place it is built from its parts: the text of a game
/// file ([`GameFile`]) if given, else the preset `preset` with the paper's tables' cost override
/// `costs`; then `horizon` over the game's.
pub fn build_game(preset: &str, file_text: Option<&str>, costs: Option<[f32; 2]>, horizon: Option<u64>) -> Result<MatrixGame, EnvError> {
    let g = match file_text {
        Some(text) => {
            if costs.is_some() {
                return Err(EnvError("--costs applies to the paper's tables (table1, table2, table3), not to a game file".into()));
            }
            MatrixGame::from_toml_str(text)?
        }
        None => {
            let stage = match costs {
                Some(c) => StageGame::preset_with_costs(preset, c)?,
                None => StageGame::preset(preset)?,
            };
            MatrixGame::new(stage, DEFAULT_HORIZON)?
        }
    };
    match horizon {
        Some(h) => MatrixGame::new(g.game, h),
        None => Ok(g),
    }
}

impl MatrixGame {
    pub fn new(game: StageGame, horizon: u64) -> Result<Self, EnvError> {
        if horizon == 0 {
            return Err(EnvError("horizon 0: a repeated game needs at least one step".into()));
        }
        let spec = EnvSpec {
            name: game.name.clone(),
            action_sizes: game.space.sizes().to_vec(),
            action_labels: game.action_labels.clone(),
            state_dim: 2,
            state_names: vec!["bias".into(), "time_fraction".into()],
            horizon,
            reward_terms: vec!["payoff".into()],
            diagnostics: vec![],
        };
        Ok(Self { game, spec, step: 0 })
    }

    /// A preset (see [`StageGame::preset`]) with the default horizon.
    pub fn preset(name: &str) -> Result<Self, EnvError> {
        Self::new(StageGame::preset(name)?, DEFAULT_HORIZON)
    }

    /// A game file in the TOML form of [`GameFile`].
    pub fn from_toml_str(text: &str) -> Result<Self, EnvError> {
        let f: GameFile = toml::from_str(text).map_err(|e| EnvError(format!("game file: {e}")))?;
        let mut game = StageGame::from_rows(&f.name, &f.actions, &f.payoffs)?;
        if let Some(labels) = f.labels {
            let shape: Vec<usize> = labels.iter().map(|l| l.len()).collect();
            if shape != f.actions {
                return Err(EnvError(format!(
                    "game {:?}: labels have shape {shape:?}; expected one label per action, {:?}",
                    f.name, f.actions
                )));
            }
            game.action_labels = labels;
        }
        Self::new(game, f.horizon.unwrap_or(DEFAULT_HORIZON))
    }

    pub fn stage_game(&self) -> &StageGame {
        &self.game
    }

    fn state(&self) -> Vec<f32> {
        vec![1.0, self.step as f32 / self.spec.horizon as f32]
    }
}

impl Environment for MatrixGame {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _episode: u64) -> Result<Vec<f32>, EnvError> {
        self.step = 0;
        Ok(self.state())
    }

    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError> {
        check_joint_action(&self.spec, joint)?;
        if self.step >= self.spec.horizon {
            return Err(EnvError(format!(
                "step {} past the horizon {} of {}; reset first",
                self.step + 1,
                self.spec.horizon,
                self.spec.name
            )));
        }
        let j = self.game.space.encode(joint).expect("checked");
        let rewards: Vec<f32> = self.game.payoffs.iter().map(|t| t[j]).collect();
        self.step += 1;
        Ok(StepResult {
            state: self.state(),
            reward_terms: rewards.iter().map(|&r| vec![r]).collect(),
            rewards,
            terminal: false,
            truncated: self.step == self.spec.horizon,
            diagnostics: vec![],
        })
    }
}
