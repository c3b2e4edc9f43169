//! Where a reproduction keeps its runs and results (OUT/results/runs/NAME.json), and the typed
//! result of one run.

use super::args::ReproduceArgs;
use crate::agreement::Agreement;
use crate::experiment::Cell;
use anyhow::{anyhow, Context, Result};
use qvec_scene::behaviour::Report;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One run of the reproduction, as stored in OUT/results/runs/NAME.json: the run's facts and
/// its classification ([`Report`], flattened: one JSON object, the cell and pass among them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub name: String,
    pub seed: u64,
    pub train_episodes: u64,
    pub train_wall_s: f64,
    pub eval_wall_s: f64,
    pub domain: u16,
    /// The evaluation bag, relative to the repository.
    pub source: String,
    /// The numerics fingerprint of the build that made the run ([`crate::fingerprint`]);
    /// absent in results made before it, which are outdated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    #[serde(flatten)]
    pub report: Report,
    /// Operator agreement of the evaluation episodes ([`crate::agreement`]); absent in results
    /// made before it, which the next `qvec reproduce` of their cells fills in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agreement: Option<Agreement>,
    /// The Slurm task that ran it ("job 123_4 on node7"); absent for runs of local slots.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm: Option<String>,
}

impl RunResult {
    pub fn cell(&self) -> &str {
        self.report.cell.as_deref().unwrap_or("")
    }
}

/// The default `--out`, relative to the repository: the committed results page.
pub const DEFAULT_OUT: &str = "docs";

/// Where a reproduction's files go. With the default `--out` (the repository's docs/), the runs
/// and bags are the repository's runs/ and bags/; with any other `--out DIR`, everything goes
/// under DIR (DIR/runs, DIR/bags, DIR/results, DIR/results.md) and nothing of the repository is
/// written: a scratch reproduction cannot overwrite committed bags.
pub(crate) struct Layout {
    /// The repository (its code, configs, git commit).
    pub(crate) root: PathBuf,
    /// Where results/ and results.md go.
    pub(crate) out: PathBuf,
    /// The folder of runs/ and bags/, which results' `source` is relative to.
    pub(crate) base: PathBuf,
    pub(crate) tag: String,
    pub(crate) episodes: u64,
}

impl Layout {
    pub(crate) fn new(a: &ReproduceArgs, root: &Path) -> Layout {
        let out = if a.out.is_absolute() { a.out.clone() } else { root.join(&a.out) };
        // "docs", "./docs" and the absolute path alike are the default.
        let plain = |p: &Path| p.components().filter(|c| *c != std::path::Component::CurDir).collect::<PathBuf>();
        let base = if plain(&out) == plain(&root.join(DEFAULT_OUT)) { root.to_path_buf() } else { out.clone() };
        Layout { root: root.to_path_buf(), out, base, tag: a.tag.clone(), episodes: a.episodes }
    }
    pub(crate) fn name(&self, cell: &str, seed: u64) -> String {
        format!("{}-{cell}-s{seed}-e{}", self.tag, self.episodes)
    }
    pub(crate) fn result(&self, cell: &str, seed: u64) -> PathBuf {
        self.out.join("results/runs").join(format!("{}.json", self.name(cell, seed)))
    }
    /// The folder of run folders.
    pub(crate) fn runs(&self) -> PathBuf {
        self.base.join("runs")
    }
    pub(crate) fn run_dir(&self, name: &str) -> PathBuf {
        self.runs().join(name)
    }
    /// The folder of bags.
    pub(crate) fn bags(&self) -> PathBuf {
        self.base.join("bags")
    }
    /// Run `name`'s training bag (`suffix` "") or evaluation bag ("-eval").
    pub(crate) fn bag(&self, name: &str, suffix: &str) -> PathBuf {
        self.bags().join(format!("{name}{suffix}.mcap"))
    }
    /// A result's evaluation bag (its `source`).
    pub(crate) fn source(&self, r: &RunResult) -> PathBuf {
        self.base.join(&r.source)
    }
    /// How a result names its evaluation bag `bag`: relative to [`Layout::base`].
    pub(crate) fn source_of(&self, bag: &Path) -> String {
        bag.strip_prefix(&self.base).unwrap_or(bag).display().to_string()
    }
}

/// A run's result, written whole or not at all (a temporary file renamed into place): a run
/// stopped or killed while writing it leaves no result that counts it as done.
pub(crate) fn write_result(l: &Layout, cell: Cell, seed: u64, r: &RunResult) -> Result<PathBuf> {
    let path = l.result(&cell.to_string(), seed);
    let tmp = path.with_extension(format!("json.tmp{}", std::process::id()));
    let text = serde_json::to_string_pretty(r).expect("serialises") + "\n";
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            anyhow!("cannot write {}: {e}", path.display())
        })?;
    Ok(path)
}

pub(crate) fn read_result(path: &Path) -> Result<RunResult> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str::<RunResult>(&text).with_context(|| format!("{}: not a run result (from an older reproduction? rerun it)", path.display()))
}

pub(crate) fn load_results(l: &Layout) -> Result<Vec<RunResult>> {
    let mut v = Vec::new();
    let suffix = format!("-e{}.json", l.episodes);
    for e in std::fs::read_dir(l.out.join("results/runs"))?.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with(&format!("{}-", l.tag)) && n.ends_with(&suffix) {
            v.push(read_result(&e.path())?);
        }
    }
    v.sort_by(|a, b| (a.cell(), a.seed).cmp(&(b.cell(), b.seed)));
    Ok(v)
}
