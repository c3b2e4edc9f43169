//! The hyper-parameter options of every program that needs a run's configuration (the agents
//! train with it, the recorder stores it, `qvec train` writes it into the manifest): one TOML
//! file, then `--set key=value` in order, then `--operator`, then `--seed`.

use qvec_core::{Config, Method};
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, clap::Args)]
pub struct ConfigArgs {
    /// Hyper-parameters (TOML, qvec_core::Config); absent keys keep their defaults. Nodes
    /// without it use qvec_core::Config::default(); `qvec train` uses nodes/config/mock.toml
    /// (--mock) or nodes/config/arms.toml (MuJoCo).
    #[arg(long = "config", visible_alias = "config-file")]
    pub config: Option<PathBuf>,
    /// Override one hyper-parameter: --set key=value (repeatable, applied in order).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// How the agents choose: max | nash | maximin (the paper's); baselines: welfare, or
    /// independent (independent DQN, no Q exchange); distributions (docs/strategies.md):
    /// ce_utilitarian | ce_egalitarian | nash_mixed. Wins over the file and --set.
    #[arg(long = "operator", visible_alias = "method", value_name = "METHOD")]
    pub method: Option<Method>,
    /// Run seed (network initialisation, draws, the MuJoCo reset noise). Wins over the file and
    /// --set seed=N.
    #[arg(long)]
    pub seed: Option<u64>,
}

impl ConfigArgs {
    /// The effective configuration from `--config` (else the defaults); errors name the option
    /// and the bad value.
    pub fn load(&self) -> anyhow::Result<Config> {
        self.load_over(self.config.as_deref())
    }

    /// The effective configuration from `--config`, else from `default_file`.
    pub fn load_or(&self, default_file: &Path) -> anyhow::Result<Config> {
        self.load_over(Some(self.config.as_deref().unwrap_or(default_file)))
    }

    fn load_over(&self, file: Option<&Path>) -> anyhow::Result<Config> {
        let mut cfg = match file {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("--config {}: cannot read it: {e}", p.display()))?;
                Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("--config {}: {e}", p.display()))?
            }
            None => Config::default(),
        };
        for s in &self.sets {
            cfg.set_pair(s).map_err(|e| anyhow::anyhow!("--set {s}: {e}"))?;
        }
        if let Some(m) = self.method {
            cfg.method = m;
        }
        if let Some(seed) = self.seed {
            cfg.seed = seed;
        }
        Ok(cfg)
    }

    /// Exactly `cfg`, for a node that must run with it: the file it was written to.
    pub fn file(path: &Path) -> Self {
        Self { config: Some(path.to_path_buf()), ..Self::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_then_sets_then_method_then_seed() {
        let dir = std::env::temp_dir().join(format!("qvec-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "seed = 3\nmethod = \"max\"\ngamma = 0.5\n").unwrap();
        let a = ConfigArgs { config: Some(f.clone()), sets: vec!["seed=5".into(), "gamma=0.25".into()], method: None, seed: None };
        let c = a.load().unwrap();
        assert_eq!((c.seed, c.gamma, c.method), (5, 0.25, Method::QVector(qvec_core::Operator::Max)));
        let a = ConfigArgs { seed: Some(9), method: Some(Method::Independent), ..a };
        let c = a.load().unwrap();
        assert_eq!((c.seed, c.method), (9, Method::Independent));
        let e = ConfigArgs { sets: vec!["nope=1".into()], ..ConfigArgs::default() }.load().unwrap_err().to_string();
        assert!(e.contains("--set nope=1") && e.contains("unknown key"), "{e}");
        let e = ConfigArgs { config: Some(dir.join("missing.toml")), ..ConfigArgs::default() }.load().unwrap_err().to_string();
        assert!(e.contains("missing.toml") && e.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
