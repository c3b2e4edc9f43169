//! The run manifest: one typed record of everything that defines a run, written once per run
//! (`runs/NAME/run.toml`) and into every bag's metadata (`qvec_run.run_manifest`), and read by
//! evaluation, classification, re-simulation and the reports.

use anyhow::{anyhow, bail, Context, Result};
use qvec_core::Config;
use qvec_scene::SceneConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Key of the manifest's TOML text in the bag's `qvec_run` metadata.
pub const BAG_KEY: &str = "run_manifest";
/// File of the manifest in a run folder.
pub const FILE: &str = "run.toml";

/// What plays the environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Sim {
    /// A matrix game (`mock_sim`): a preset name, or a game file's whole text.
    Mock {
        game: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        game_file: Option<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        costs: Option<[f32; 2]>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        horizon: Option<u64>,
    },
    /// The MuJoCo scene (`sim_bridge_node`) with its whole configuration; the env seed is the
    /// run seed.
    Mujoco { scene: SceneConfig },
}

impl Sim {
    /// A short label for run names: the game, or "arms" ("arms3" for three arms).
    pub fn label(&self) -> String {
        match self {
            Sim::Mock { game, .. } => game.clone(),
            Sim::Mujoco { scene } if scene.arms == 2 => "arms".into(),
            Sim::Mujoco { scene } => format!("arms{}", scene.arms),
        }
    }
}

/// Versions of what produced the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Versions {
    pub qvec: String,
    pub ros2_client: String,
    pub mujoco: String,
    pub libtorch: String,
    pub git_commit: String,
}

impl Versions {
    /// This build's versions and the checkout's git commit ("unknown" outside git).
    pub fn current(root: &Path) -> Versions {
        let commit = std::process::Command::new("git")
            .arg("-C")
            .arg(root)
            .args(["rev-parse", "--short", "HEAD"])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_else(|| "unknown".into());
        let dirty = std::process::Command::new("git").arg("-C").arg(root).args(["diff", "--quiet"]).status().is_ok_and(|s| !s.success());
        Versions {
            qvec: env!("CARGO_PKG_VERSION").into(),
            ros2_client: "0.12.1".into(),
            mujoco: "3.17.0".into(),
            libtorch: "2.13.0".into(),
            git_commit: if dirty { format!("{commit} (with uncommitted changes)") } else { commit },
        }
    }
}

fn all_profile() -> qvec_bag::RecordProfile {
    qvec_bag::RecordProfile::All
}

/// The machine's 1, 5 and 15 minute load averages ("" where /proc has none): every figure
/// this project reports says how loaded the machine was.
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg").map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" ")).unwrap_or_default()
}

/// Everything that defines a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunManifest {
    /// The run folder's name (runs/NAME) and, for training, the DDS run id.
    pub name: String,
    pub run_id: String,
    /// "train" or "eval".
    pub purpose: String,
    /// For an evaluation: the training run and the checkpoint it evaluates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_of: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<String>,
    pub agents: usize,
    /// Episodes of the run, and the first one this invocation plays (resumed runs).
    pub episodes: u64,
    pub start_episode: u64,
    pub domain_id: u16,
    /// ROS 2's name of the discovery range the nodes ran with.
    pub discovery: String,
    pub namespace: String,
    pub record: bool,
    /// What the recorder keeps (qvec_bag::RecordProfile); runs recorded before the profiles
    /// kept everything.
    #[serde(default = "all_profile")]
    pub record_profile: qvec_bag::RecordProfile,
    pub created_at: String,
    /// The numerics fingerprint of the build that ran it ([`crate::fingerprint`]); absent in
    /// manifests written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    pub versions: Versions,
    /// The agents' effective hyper-parameters (seed and operator included).
    pub config: Config,
    pub sim: Sim,
}

impl RunManifest {
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a manifest serialises")
    }

    pub fn from_toml(text: &str) -> Result<Self> {
        // Manifests written before the method was one value name it by `learner` and `operator`.
        let mut table: toml::Table = toml::from_str(text).context("run manifest")?;
        if let Some(toml::Value::Table(cfg)) = table.get_mut("config") {
            qvec_core::config::migrate_legacy(cfg).map_err(|e| anyhow!("run manifest: {e}"))?;
        }
        let m: RunManifest = table.try_into().context("run manifest")?;
        m.config.validate().map_err(|e| anyhow!("run manifest: {e}"))?;
        if let Sim::Mujoco { scene } = &m.sim {
            scene.validate().map_err(|e| anyhow!("run manifest: {e}"))?;
        }
        Ok(m)
    }

    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        Self::from_toml(&text).with_context(|| path.display().to_string())
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_toml()).with_context(|| format!("cannot write {}", path.display()))
    }

    /// The manifest a bag carries (None for bags recorded before manifests existed).
    pub fn of_bag(bag: &qvec_bag::Bag) -> Result<Option<Self>> {
        match bag.metadata_named(qvec_bag::RUN_METADATA).and_then(|m| m.get(BAG_KEY)) {
            None => Ok(None),
            Some(text) => Self::from_toml(text).map(Some).with_context(|| format!("{}: metadata {BAG_KEY}", bag.path.display())),
        }
    }

    /// The MuJoCo scene and env seed of the run (an error for a mock run).
    pub fn scene(&self) -> Result<(SceneConfig, u64)> {
        match &self.sim {
            Sim::Mujoco { scene } => Ok((scene.clone(), self.config.seed)),
            Sim::Mock { game, .. } => bail!("run {} plays the matrix game {game:?}, not the MuJoCo scene", self.name),
        }
    }
}

/// Now as "YYYY-MM-DDTHH:MM:SSZ" (UTC).
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}
