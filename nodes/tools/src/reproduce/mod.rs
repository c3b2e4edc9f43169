//! `qvec reproduce` and `qvec report`: the paper's section IV end to end. For each cell (cost
//! case x operator) and seed: train the two arms over DDS on the MuJoCo scene, evaluate the
//! greedy policy (several episodes, each from its own reset noise, recorded), classify the
//! behaviour against the cell's expectation, and store the typed result
//! (OUT/results/runs/NAME.json). The report (OUT/results.md, with plots) is built from those
//! results. An interrupted reproduction resumes: finished runs are skipped, stopped ones
//! continue from their checkpoints. A finished run made by other numerics (its result records
//! another numerics fingerprint than this build's, [`crate::fingerprint`], or none) or whose
//! evaluation bag records other settings (scene, reward, hyper-parameters) than its cell has now
//! is not skipped but made again; until then the report marks it outdated, with what differs.

pub mod agreement_tables;
pub mod args;
pub mod changes;
pub mod figures;
pub mod local;
pub mod plan;
pub mod report;
pub mod run;
pub mod slurm;
pub mod store;
pub mod three_arms_page;
pub mod verify;
#[cfg(test)]
mod tests;

pub use args::{Launcher, ReproduceArgs, SlurmArgs};
pub use report::wilson;
pub use store::RunResult;

use crate::experiment::Cell;
use anyhow::{anyhow, Result};
use plan::{parse_seeds, queue_runs, spell_seeds, Queued};
use report::{write_report, Ran};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use store::{load_results, Layout};

/// Run the reproduction (or with --report-only just the report). Returns the number of failed
/// runs.
pub fn reproduce(a: &ReproduceArgs, root: &Path, stop: &AtomicBool, cmdline: &str) -> Result<usize> {
    let cells: Vec<Cell> = match &a.cells {
        None => crate::experiment::default_cells(),
        Some(c) => crate::experiment::parse_cells(c).map_err(|e| anyhow!("--cells: {e}"))?,
    };
    if a.verify.is_some() || a.verify_runs.is_some() {
        return verify::verify(a, root, stop);
    }
    let seeds = parse_seeds(&a.seeds)?;
    anyhow::ensure!(a.episodes >= 1 && a.eval_episodes >= 1, "--episodes and --eval-episodes must be at least 1");
    anyhow::ensure!(a.tag.chars().all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '_') && !a.tag.is_empty(), "--tag {:?}: use letters, digits, . _", a.tag);
    a.slurm.check()?;
    let slurm = a.slurm.launcher == Launcher::Slurm;
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)).max(1);
    let discovery = a.discovery.as_deref().map(str::parse::<qvec_msgs::discovery::DiscoveryRange>).transpose().map_err(|e| anyhow!("--discovery: {e}"))?;
    anyhow::ensure!(
        !slurm || matches!(discovery, None | Some(qvec_msgs::discovery::DiscoveryRange::Localhost)),
        "--discovery {}: with --launcher slurm every run stays on its task's host (DDS domains are unique per host only)",
        a.discovery.as_deref().unwrap_or("")
    );
    anyhow::ensure!(!slurm || a.jobs.is_none(), "--jobs {jobs}: with --launcher slurm, Slurm decides how many runs run at once (--max-running N limits it)");
    anyhow::ensure!(slurm || a.domain_base as usize + jobs - 1 <= 232, "--domain-base {} + --jobs {jobs}: DDS domains end at 232", a.domain_base);
    let l = Layout::new(a, root);
    let out = l.out.clone();
    std::fs::create_dir_all(out.join("results/runs"))?;
    let started = Instant::now();
    // The checkout that built the runs, taken now: a commit made while they run is not theirs.
    let commit = crate::manifest::Versions::current(root).git_commit;
    let fingerprint = crate::fingerprint::current()?;
    if a.report_only {
        write_report(&l, a, Ran::Slots(jobs), (started, &commit), cmdline)?;
        return Ok(0);
    }
    let Queued { runs: queue, done_before, outdated: outdated_runs } = queue_runs(&l, a, &cells, &seeds, &fingerprint.digest)?;
    let total = cells.len() * seeds.len();
    let runs = format!("{} cell(s) x {} seed(s) ({}): {total} runs", cells.len(), seeds.len(), spell_seeds(&seeds));
    let (done, failed, ran) = if slurm {
        eprintln!(
            "qvec reproduce: {runs} ({done_before} done before), {} to go on Slurm, {outdated_runs} of them outdated, {} episodes each; results in {}",
            queue.len(),
            a.episodes,
            out.join("results.md").display()
        );
        let o = slurm::launch(&l, a, Vec::from(queue), stop)?;
        if o.submitted_only {
            // --no-wait: the tasks write the results; the same command again waits and reports.
            return Ok(0);
        }
        (o.done, o.failed, Ran::Slurm(o.arrays))
    } else {
        eprintln!(
            "qvec reproduce: {runs} ({done_before} done before), {} to go, {outdated_runs} of them outdated, {jobs} in parallel, {} episodes each; results in {}",
            queue.len(),
            a.episodes,
            out.join("results.md").display()
        );
        let (done, failed) = local::run_slots(&l, a, queue, jobs, total, done_before, stop);
        (done, failed, Ran::Slots(jobs))
    };
    if !stop.load(Ordering::Relaxed) {
        let selected: Vec<(String, u64)> = cells.iter().flat_map(|c| seeds.iter().map(move |&s| (c.to_string(), s))).collect();
        run::fill_agreement(&l, &selected, jobs, stop)?;
    }
    write_report(&l, a, ran, (started, &commit), cmdline)?;
    if stop.load(Ordering::Relaxed) {
        eprintln!("qvec reproduce: interrupted; {}/{total} runs done. Run the same command again to resume.", done_before + done);
        return Ok(failed.len());
    }
    let results = load_results(&l)?;
    let passed = results.iter().filter(|r| r.report.pass == Some(true)).count();
    eprintln!(
        "qvec reproduce: {}/{total} runs done, {} failed{}; {passed} pass the expected behaviour; see {}",
        done_before + done,
        failed.len(),
        if failed.is_empty() { String::new() } else { format!(" ({})", failed.join(" ")) },
        out.join("results.md").display()
    );
    Ok(failed.len())
}
