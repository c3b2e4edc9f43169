//! The hyper-parameter options of every node that needs the run's configuration (the agents
//! train with it, the recorder stores it): one TOML file, then `--set`, `--operator`, `--seed`.

use qvec_core::Config;
use std::path::PathBuf;

#[derive(Clone, Debug, Default, clap::Args)]
pub struct ConfigArgs {
    /// Hyper-parameters (TOML, qvec_core::dqn::Config); defaults where absent.
    #[arg(long = "config", visible_alias = "config-file")]
    pub config: Option<PathBuf>,
    /// Override one hyper-parameter: --set key=value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Shortcut for --set operator=...
    #[arg(long)]
    pub operator: Option<String>,
    /// Shortcut for --set seed=...
    #[arg(long)]
    pub seed: Option<u64>,
}

impl ConfigArgs {
    /// The effective configuration; errors name the option and the bad value.
    pub fn load(&self) -> anyhow::Result<Config> {
        let mut cfg = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", p.display()))?;
                Config::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None => Config::default(),
        };
        for s in &self.sets {
            cfg.set_pair(s).map_err(|e| anyhow::anyhow!("--set {s}: {e}"))?;
        }
        if let Some(op) = &self.operator {
            cfg.set_method(op).map_err(|e| anyhow::anyhow!("--operator {op}: {e}"))?;
        }
        if let Some(seed) = self.seed {
            cfg.set("seed", &seed.to_string()).map_err(|e| anyhow::anyhow!("--seed {seed}: {e}"))?;
        }
        Ok(cfg)
    }
}
