//! The options of `qvec reproduce`: what to run, where the results go, and where the runs run.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, clap::Args, Serialize, Deserialize)]
pub struct ReproduceArgs {
    /// Cells, comma-separated (default all six).
    #[arg(long)]
    pub cells: Option<String>,
    /// Seeds: a range "A-B" (0-5: seeds 0 to 5) or a comma list "0,1,4"; one seed alone is
    /// "N-N". A single number is refused (seed N, or N seeds?).
    #[arg(long, default_value = "0-5")]
    pub seeds: String,
    /// Training episodes per run.
    #[arg(long, default_value_t = 150)]
    pub episodes: u64,
    /// Greedy evaluation episodes per run, each from its own reset noise.
    #[arg(long, default_value_t = 5)]
    pub eval_episodes: u64,
    /// Runs in parallel (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Where results.md, the plots and the per-run results go. Any other folder than the
    /// default is a sandbox: the runs and bags go under it too (DIR/runs, DIR/bags), and
    /// nothing of the repository is written.
    #[arg(long, default_value = super::store::DEFAULT_OUT)]
    pub out: PathBuf,
    /// Run-name prefix: runs/TAG-CELL-sSEED-eEPISODES.
    #[arg(long, default_value = "repro")]
    pub tag: String,
    /// DDS domain of run slot 0 (slot k: base + k; each run its own domain). The default keeps
    /// the slots below the test suite's domains (60-230), so the suite can run beside a
    /// reproduction.
    #[arg(long, default_value_t = 10)]
    pub domain_base: u16,
    /// localhost (default) | subnet: every run's discovery range.
    #[arg(long)]
    pub discovery: Option<String>,
    /// DDS Security keystore every run's nodes join from (default $ROS_SECURITY_KEYSTORE, as
    /// `qvec train`).
    #[arg(long)]
    pub keystore: Option<PathBuf>,
    /// Hyper-parameter override for every run (repeatable; part of the record).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Discard the selected runs' results and folders and run them again.
    #[arg(long)]
    pub redo: bool,
    /// Only rebuild OUT/results.md from the per-run results.
    #[arg(long)]
    pub report_only: bool,
    /// Instead of reproducing: make K of the page's current results again from scratch, in a
    /// scratch folder, picked at random with a seed it prints, and compare them bit for bit with
    /// what is recorded (the evaluation bag and the result). Exit status 1 at the first
    /// difference, which it names.
    #[arg(long, value_name = "K", conflicts_with_all = ["report_only", "redo"])]
    pub verify: Option<usize>,
    /// As --verify, for these runs (comma-separated names, e.g. repro-case1-nash-s3-e150).
    #[arg(long, value_name = "NAMES", conflicts_with_all = ["verify", "report_only", "redo"])]
    pub verify_runs: Option<String>,
    /// The seed that picks --verify's runs (default: from the clock, printed).
    #[arg(long, value_name = "SEED")]
    pub verify_seed: Option<u64>,
    #[arg(long)]
    pub quiet: bool,
    /// Where the runs go: local slots (default) or Slurm job arrays (docs/deployment.md).
    #[command(flatten)]
    pub slurm: SlurmArgs,
}

/// Where `qvec reproduce` runs its runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Launcher {
    /// Parallel slots on this machine (--jobs), slot k on DDS domain --domain-base + k.
    #[default]
    Local,
    /// One sbatch job array per arm count, one task per run.
    Slurm,
}

/// The Slurm options of `qvec reproduce` (used with `--launcher slurm` only).
#[derive(Clone, Debug, Default, clap::Args, Serialize, Deserialize)]
pub struct SlurmArgs {
    /// local (parallel slots here) or slurm (one sbatch job array per arm count, one task per run).
    #[arg(long, value_enum, default_value_t = Launcher::Local)]
    pub launcher: Launcher,
    /// Slurm: the partition (sbatch --partition; default the cluster's default partition).
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm: the account to charge (sbatch --account).
    #[arg(long)]
    pub account: Option<String>,
    /// Slurm: time limit of one task (sbatch --time: MINUTES, HH:MM:SS, D-HH:MM:SS). Default 30
    /// minutes plus 10 s per training episode per arm (1:20:00 for 150 two-arm episodes).
    #[arg(long)]
    pub time_limit: Option<String>,
    /// Slurm: CPUs of one task (sbatch --cpus-per-task). Default: one per arm (the sim's physics
    /// runs beside the agents' updates).
    #[arg(long)]
    pub cpus_per_task: Option<u32>,
    /// Slurm: memory of one task in MB (sbatch --mem). Default 512 per node of the run (the
    /// agents, the sim, the recorder; each peaks at about 150 MB).
    #[arg(long)]
    pub mem_mb: Option<u64>,
    /// Slurm: an extra sbatch option for every task, e.g. --sbatch=--qos=short or
    /// --sbatch="--array-throttle" (written as an #SBATCH line; repeatable).
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Slurm: at most this many tasks of an array running at once (sbatch's --array=0-N%M).
    #[arg(long)]
    pub max_running: Option<u32>,
    /// Slurm: submit and return; the same command again attaches to the arrays and reports.
    #[arg(long)]
    pub no_wait: bool,
}

impl SlurmArgs {
    /// Slurm's options without --launcher slurm are a mistake, not something to ignore.
    pub fn check(&self) -> Result<()> {
        if self.launcher == Launcher::Slurm {
            for line in &self.sbatch {
                anyhow::ensure!(line.starts_with('-') && !line.contains('\n'), "--sbatch {line:?}: expected one sbatch option such as --qos=short");
            }
            if let Some(t) = &self.time_limit {
                anyhow::ensure!(!t.is_empty() && t.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-'), "--time-limit {t:?}: expected MINUTES, HH:MM:SS or D-HH:MM:SS");
            }
            anyhow::ensure!(self.cpus_per_task != Some(0), "--cpus-per-task 0: expected at least 1");
            anyhow::ensure!(self.mem_mb != Some(0), "--mem-mb 0: expected at least 1");
            anyhow::ensure!(self.max_running != Some(0), "--max-running 0: expected at least 1");
            return Ok(());
        }
        let given = [
            ("--partition", self.partition.is_some()),
            ("--account", self.account.is_some()),
            ("--time-limit", self.time_limit.is_some()),
            ("--cpus-per-task", self.cpus_per_task.is_some()),
            ("--mem-mb", self.mem_mb.is_some()),
            ("--sbatch", !self.sbatch.is_empty()),
            ("--max-running", self.max_running.is_some()),
            ("--no-wait", self.no_wait),
        ];
        match given.iter().find(|g| g.1) {
            Some((flag, _)) => bail!("{flag} is an option of --launcher slurm; add --launcher slurm or leave it out"),
            None => Ok(()),
        }
    }
}
