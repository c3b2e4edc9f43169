//! The sim side of a run: the options both sims share ([`SimArgs`]), the matrix-game mock
//! ([`MockSimArgs`]), the MuJoCo bridge ([`SimBridgeArgs`]), and what a sim reports at the end
//! ([`SimReport`], written as JSON with `--report`).

use crate::RunArgs;
use qvec_core::games::MatrixGame;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Options of a sim node (mock or MuJoCo).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, clap::Args)]
pub struct SimArgs {
    #[command(flatten)]
    #[serde(flatten)]
    pub run: RunArgs,
    /// Episodes to play.
    #[arg(long, default_value_t = 100)]
    pub episodes: u64,
    /// First episode (continue a run whose agents resume from checkpoints of this many episodes).
    #[arg(long, default_value_t = 0)]
    pub start_episode: u64,
    /// Re-publish the current state if not every action arrived within this time.
    #[arg(long, default_value_t = 1000)]
    pub resend_ms: u64,
    /// Log every applied joint action here (CSV: episode,step,joint,a_0,...,r_0,...).
    #[arg(long)]
    pub joint_log: Option<PathBuf>,
    /// Per-episode CSV of returns (per agent and total).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Per-episode CSV of each agent's reward terms, summed over the episode
    /// (`episode,agent0_TERM,...`).
    #[arg(long)]
    pub reward_terms_csv: Option<PathBuf>,
    /// Write the per-episode returns and reward terms as TensorBoard scalars into this folder.
    #[arg(long)]
    pub tensorboard: Option<PathBuf>,
    /// Per-step latency at the sim (state published -> every action held), microseconds, CSV.
    #[arg(long)]
    pub step_latency_csv: Option<PathBuf>,
    /// Write the run's summary here at the end (JSON, [`SimReport`]).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print one progress line per this many episodes (0: none).
    #[arg(long, default_value_t = 1)]
    pub progress_every: u64,
    /// Hold the run until a recorder of this run is ready and subscribed to the states (a run
    /// that is recorded from its first message, with no fixed discovery sleep).
    #[arg(long)]
    pub wait_for_recorder: bool,
}

impl Default for SimArgs {
    fn default() -> Self {
        crate::defaults()
    }
}

impl SimArgs {
    /// The defaults of a sim of `run` playing `episodes`.
    pub fn new(run: RunArgs, episodes: u64) -> Self {
        Self { run, episodes, ..Self::default() }
    }
}

/// A finished sim run, as `--report` writes it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimReport {
    pub episodes: u64,
    pub steps: u64,
    /// From the first state published to the last action applied, s.
    pub wall_s: f64,
    pub steps_per_s: f64,
    /// States published again because an action was late.
    pub resends: u64,
    /// Per step, from publishing the state to holding every agent's action.
    pub step: Durations,
    /// Per step, the environment's own `step` (physics, reward).
    pub env_step: Durations,
}

/// Durations in bins of [`Durations::BIN_US`], the longest kept exactly: a fixed, small record
/// of millions of steps (a run's memory does not grow with its length).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Durations {
    pub count: u64,
    pub max_us: u64,
    /// Bin (duration / BIN_US) -> count.
    pub bins: std::collections::BTreeMap<u64, u64>,
}

impl Durations {
    pub const BIN_US: u64 = 10;

    pub fn add(&mut self, us: u64) {
        self.count += 1;
        self.max_us = self.max_us.max(us);
        *self.bins.entry(us / Self::BIN_US).or_default() += 1;
    }

    /// The p-th percentile (0-100), to the bin's upper edge (never above the longest).
    pub fn percentile_us(&self, p: f64) -> u64 {
        let rank = ((p / 100.0) * self.count as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (&bin, &n) in &self.bins {
            seen += n;
            if seen >= rank {
                return ((bin + 1) * Self::BIN_US).min(self.max_us);
            }
        }
        self.max_us
    }

    /// The mean, each duration taken at the middle of its bin (0 when empty).
    pub fn mean_us(&self) -> f64 {
        let bin = Self::BIN_US as f64;
        self.bins.iter().map(|(&b, &n)| (b as f64 + 0.5) * bin * n as f64).sum::<f64>() / self.count.max(1) as f64
    }

    /// How many took longer than the bin that holds `us` (`us` rounded up to a multiple of
    /// [`Durations::BIN_US`], less one).
    pub fn over(&self, us: u64) -> u64 {
        self.bins.range(us / Self::BIN_US + 1..).map(|(_, n)| n).sum()
    }
}

/// `mock_sim`: a matrix game instead of MuJoCo.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, clap::Parser)]
#[command(name = "mock_sim", about = "Matrix-game stand-in for the MuJoCo sim bridge, over DDS.")]
pub struct MockSimArgs {
    /// Preset game: table1 (the default), table2, table3, pd, pennies.
    #[arg(long, conflicts_with = "game_file")]
    pub game: Option<String>,
    /// A game file (TOML; see qvec_core::games).
    #[arg(long)]
    pub game_file: Option<PathBuf>,
    /// Elevation costs "c1,c2" for the paper's tables (overrides the preset's).
    #[arg(long, allow_hyphen_values = true)]
    pub costs: Option<String>,
    /// Steps per episode (default: the game's).
    #[arg(long)]
    pub horizon: Option<u64>,
    #[command(flatten)]
    #[serde(flatten)]
    pub sim: SimArgs,
}

/// Where a mock run's game comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum GameSource {
    /// A preset by name.
    Preset(String),
    /// A game file.
    File(PathBuf),
}

impl GameSource {
    /// A preset name or a path to a game file ([`qvec_core::games::names_a_file`]).
    pub fn from_arg(arg: &str) -> Self {
        if qvec_core::games::names_a_file(arg) {
            Self::File(arg.into())
        } else {
            Self::Preset(arg.into())
        }
    }
}

impl MockSimArgs {
    /// A mock sim of `game` for `sim`.
    pub fn new(game: GameSource, sim: SimArgs) -> Self {
        let (game, game_file) = match game {
            GameSource::Preset(p) => (Some(p), None),
            GameSource::File(f) => (None, Some(f)),
        };
        Self { game, game_file, costs: None, horizon: None, sim }
    }

    /// The game these options describe; errors name the file or value.
    pub fn game(&self) -> anyhow::Result<MatrixGame> {
        let text = match &self.game_file {
            Some(p) => Some(read(p)?),
            None => None,
        };
        let costs = self.costs.as_deref().map(qvec_core::env::parse_costs).transpose()?.map(|[a, b]| [a as f32, b as f32]);
        let g = qvec_core::games::build_game(self.game.as_deref().unwrap_or("table1"), text.as_deref(), costs, self.horizon);
        match &self.game_file {
            Some(p) => g.map_err(|e| anyhow::anyhow!("{}: {e}", p.display())),
            None => Ok(g?),
        }
    }
}

fn read(p: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))
}

/// `sim_bridge_node`: the MuJoCo scene.
#[derive(Clone, Debug, PartialEq, Serialize, clap::Parser)]
#[command(name = "sim_bridge_node", about = "MuJoCo pot-lift sim bridge (two arms, or n arms: --preset tri_case1 or a scene config), over DDS.")]
pub struct SimBridgeArgs {
    /// Scene preset: case1 (c = (-5,-5), the default without --scene-config), case2 (c = (0,-5))
    /// or table3 (case 2 with the delta effect of the paper's Table III); three arms tri_case1
    /// (-5,-5,-5), tri_case2 (0,-5,-5), tri_asym (0,0,-5) (docs/three-arms.md); with
    /// --scene-config only its costs apply.
    #[arg(long)]
    pub preset: Option<qvec_core::env::Preset>,
    /// Elevation costs "c1,...,cn", one per arm of the scene, over the scene's.
    #[arg(long, allow_hyphen_values = true)]
    pub costs: Option<String>,
    /// Scene configuration (TOML, qvec_scene::SceneConfig); preset and costs apply on top.
    #[arg(long)]
    pub scene_config: Option<PathBuf>,
    /// Seed of the initial-joint noise (episode e uses (seed, e)): the run's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Open MuJoCo's viewer on the running scene (where a display exists; otherwise one line
    /// says so and the run goes on). It shows a copy of the scene, so the run is unchanged.
    #[arg(long)]
    pub viewer: bool,
    #[command(flatten)]
    #[serde(flatten)]
    pub sim: SimArgs,
}

impl SimBridgeArgs {
    /// The bridge for the scene file `scene_config` with reset seed `seed`.
    pub fn new(scene_config: Option<PathBuf>, seed: u64, sim: SimArgs) -> Self {
        Self { preset: None, costs: None, scene_config, seed, viewer: false, sim }
    }

    /// The scene file's text, if one is given.
    pub fn scene_text(&self) -> anyhow::Result<Option<String>> {
        self.scene_config.as_deref().map(read).transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim() -> SimArgs {
        SimArgs {
            start_episode: 4,
            resend_ms: 9,
            joint_log: Some("j.csv".into()),
            csv: Some("r.csv".into()),
            reward_terms_csv: Some("t.csv".into()),
            tensorboard: Some("tb".into()),
            step_latency_csv: Some("s.csv".into()),
            report: Some("rep.json".into()),
            progress_every: 0,
            wait_for_recorder: true,
            ..SimArgs::new(RunArgs::on(7, "x"), 12)
        }
    }

    #[test]
    fn round_trip() {
        let m = MockSimArgs { costs: Some("-5,-2.5".into()), horizon: Some(3), game: Some("table3".into()), ..MockSimArgs::new(GameSource::Preset("pd".into()), sim()) };
        crate::assert_round_trip("mock_sim", &m);
        crate::assert_round_trip("mock_sim", &MockSimArgs::new(GameSource::File("g.toml".into()), sim()));
        let b = SimBridgeArgs { preset: Some(qvec_core::env::Preset::Table3), costs: Some("0,-5".into()), viewer: true, ..SimBridgeArgs::new(Some("s.toml".into()), 5, sim()) };
        crate::assert_round_trip("sim_bridge_node", &b);
        crate::assert_round_trip("sim_bridge_node", &SimBridgeArgs::new(None, 0, SimArgs::default()));
    }

    #[test]
    fn an_unknown_preset_is_refused_naming_the_presets() {
        use clap::Parser;
        let e = SimBridgeArgs::try_parse_from(["sim_bridge_node", "--preset", "case3"]).unwrap_err().to_string();
        assert!(e.contains("\"case3\"") && e.contains("tri_asym"), "{e}");
        assert_eq!(SimBridgeArgs::try_parse_from(["sim_bridge_node", "--preset", "tri_case2"]).unwrap().preset, Some(qvec_core::env::Preset::TriCase2));
    }

    #[test]
    fn durations_in_bins() {
        let mut d = Durations::default();
        for us in [5, 15, 25, 35, 10_000] {
            d.add(us);
        }
        assert_eq!((d.count, d.max_us), (5, 10_000));
        assert_eq!(d.percentile_us(50.0), 30);
        assert_eq!(d.percentile_us(100.0), 10_000);
        assert_eq!(d.over(20_000), 0);
        assert_eq!(d.over(9_000), 1);
        assert_eq!(d.over(20), 2, "25 shares 20's bin");
        assert_eq!(d.over(19), 3);
        // Each at its bin's middle: 5, 15, 25, 35, 10,005.
        assert_eq!(d.mean_us(), (5.0 + 15.0 + 25.0 + 35.0 + 10_005.0) / 5.0);
        assert_eq!(Durations::default().mean_us(), 0.0);
    }

    #[test]
    fn the_game_is_built_in_one_place() {
        let m = MockSimArgs { costs: Some("-1,-2".into()), horizon: Some(4), ..MockSimArgs::new(GameSource::Preset("table1".into()), sim()) };
        let g = m.game().unwrap();
        assert_eq!(qvec_core::env::Environment::spec(&g).horizon, 4);
        let e = MockSimArgs { costs: Some("-1,-2".into()), ..MockSimArgs::new(GameSource::Preset("pd".into()), sim()) }.game().unwrap_err();
        assert!(e.to_string().contains("\"pd\""), "{e}");
        let e = MockSimArgs::new(GameSource::File("/nonexistent/g.toml".into()), sim()).game().unwrap_err();
        assert!(e.to_string().contains("/nonexistent/g.toml"), "{e}");
        assert_eq!(GameSource::from_arg("x/y"), GameSource::File("x/y".into()));
        assert_eq!(GameSource::from_arg("pennies"), GameSource::Preset("pennies".into()));
    }
}
