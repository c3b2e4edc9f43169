//! `qvec reproduce --launcher slurm`: the reproduction's runs as Slurm job arrays, one task per
//! run (docs/deployment.md).
//!
//! The submitting `qvec reproduce` writes, per arm count, a plan (the reproduction's arguments
//! and the runs, by array index) and an sbatch script, submits the script, records the array
//! beside them (runs/slurm/TAG-STAMP-Narms.json) and waits for it (or returns at once with --no-wait). Each task is
//! `qvec slurm-task PLAN`: it runs exactly what a local slot runs ([`super::run`]: train or resume, evaluate, classify), on a DDS domain it holds alone on its host,
//! and writes the run's result whole or not at all. The results decide, as for local runs: a run
//! is done when its result exists, failed otherwise, whatever Slurm says of its task; the same
//! command again attaches to arrays still queued or running and submits only the runs that have
//! neither a result nor a live task.


use super::args::{ReproduceArgs, SlurmArgs};
use super::run::{run_guarded, verdict_line};
use super::store::{write_result, Layout, RunResult};
use crate::experiment::Cell;
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A task's resources for a run of `arms` arms and `episodes` training episodes.
pub(crate) fn resources(s: &SlurmArgs, arms: usize, episodes: u64) -> Resources {
    let minutes = 30 + (episodes * arms as u64 * 10).div_ceil(60);
    Resources {
        cpus: s.cpus_per_task.unwrap_or(arms as u32),
        mem_mb: s.mem_mb.unwrap_or(512 * (arms as u64 + 2)),
        time: s.time_limit.clone().unwrap_or_else(|| format!("{}-{:02}:{:02}:00", minutes / 1440, minutes % 1440 / 60, minutes % 60)),
    }
}

pub(crate) struct Resources {
    cpus: u32,
    mem_mb: u64,
    time: String,
}

/// One run of a plan: array task `index` runs `cell` with `seed`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct PlannedRun {
    index: usize,
    cell: String,
    seed: u64,
    name: String,
}

/// What every task of one array reads: the reproduction's arguments, its runs, and where its
/// DDS domains are taken from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Plan {
    args: ReproduceArgs,
    runs: Vec<PlannedRun>,
    /// Task i starts looking for a free domain at domain_base + (domain_offset + i) % domain_span.
    domain_offset: usize,
    domain_span: usize,
}

/// A submitted array, as runs/slurm/TAG-STAMP-Narms.json records it (beside its plan and
/// script; not named by the job id, which another cluster may give again).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct Record {
    job_id: String,
    submitted_utc: String,
    out: PathBuf,
    tag: String,
    episodes: u64,
    plan: PathBuf,
    script: PathBuf,
    runs: Vec<PlannedRun>,
}

impl Record {
    fn log(&self, l: &Layout, index: usize) -> PathBuf {
        logs_dir(l).join(format!("{}-{}_{index}.out", self.tag, self.job_id))
    }
}

pub(crate) fn job_name(tag: &str) -> String {
    format!("qvec-{tag}")
}

pub(crate) fn slurm_dir(l: &Layout) -> PathBuf {
    l.runs().join("slurm")
}

pub(crate) fn logs_dir(l: &Layout) -> PathBuf {
    slurm_dir(l).join("logs")
}

/// What a Slurm reproduction did: runs done and failed, the arrays it submitted or attached
/// to, and whether it only submitted (--no-wait).
pub(crate) struct Outcome {
    pub done: usize,
    pub failed: Vec<String>,
    pub arrays: Vec<String>,
    pub submitted_only: bool,
}

/// Runs the queue's runs on Slurm: attaches to arrays of earlier calls whose tasks for them are
/// still queued or running, submits the rest (one array per arm count), waits for them all.
pub(crate) fn launch(l: &Layout, a: &ReproduceArgs, queue: Vec<(Cell, u64)>, stop: &AtomicBool) -> Result<Outcome> {
    std::fs::create_dir_all(logs_dir(l)).with_context(|| format!("cannot create {}", logs_dir(l).display()))?;
    let wanted: BTreeSet<String> = queue.iter().map(|(c, s)| l.name(&c.to_string(), *s)).collect();
    // Arrays of earlier calls with live tasks for runs of this queue.
    let mut watched: Vec<(Record, BTreeSet<usize>)> = Vec::new();
    let mut in_flight = BTreeSet::new();
    for r in records(l)? {
        if r.out != l.out || r.tag != l.tag || r.episodes != l.episodes {
            continue;
        }
        let live = active_tasks(&r.job_id, &r.tag)?;
        let mine: BTreeSet<usize> = r.runs.iter().filter(|p| live.contains_key(&p.index) && wanted.contains(&p.name)).map(|p| p.index).collect();
        if !mine.is_empty() {
            for p in r.runs.iter().filter(|p| mine.contains(&p.index)) {
                in_flight.insert(p.name.clone());
            }
            eprintln!("qvec reproduce: attached to Slurm array {} ({} of its tasks queued or running)", r.job_id, mine.len());
            watched.push((r, mine));
        }
    }
    let todo: Vec<(Cell, u64)> = queue.into_iter().filter(|(c, s)| !in_flight.contains(&l.name(&c.to_string(), *s))).collect();
    let mut by_arms: BTreeMap<usize, Vec<(Cell, u64)>> = BTreeMap::new();
    for (c, s) in todo {
        by_arms.entry(c.arms()).or_default().push((c, s));
    }
    anyhow::ensure!(a.domain_base <= 232, "--domain-base {}: DDS domains end at 232", a.domain_base);
    let span_all: usize = by_arms.values().map(Vec::len).sum();
    let span = span_all.clamp(1, 233 - a.domain_base as usize);
    let mut offset = 0;
    for (arms, runs) in by_arms {
        let r = submit(l, a, arms, &runs, offset, span)?;
        offset += runs.len();
        eprintln!(
            "qvec reproduce: submitted Slurm array {} ({} task(s), {arms} arms each; script {}, logs {})",
            r.job_id,
            r.runs.len(),
            rel(l, &r.script),
            rel(l, &r.log(l, 0)).replace("_0.out", "_%a.out")
        );
        let all = r.runs.iter().map(|p| p.index).collect();
        watched.push((r, all));
    }
    let arrays: Vec<String> = watched.iter().map(|(r, _)| r.job_id.clone()).collect();
    // With nothing on Slurm (every run has its result) there is nothing to wait for either.
    if a.slurm.no_wait && !arrays.is_empty() {
        eprintln!(
            "qvec reproduce: not waiting (--no-wait). Follow with `squeue -j {ids}`; the same command again waits for the arrays and writes the report; `scancel {ids}` cancels them.",
            ids = arrays.join(",")
        );
        return Ok(Outcome { done: 0, failed: Vec::new(), arrays, submitted_only: true });
    }
    let (done, failed) = wait(l, a, &watched, stop)?;
    Ok(Outcome { done, failed, arrays, submitted_only: false })
}

pub(crate) fn rel(l: &Layout, p: &Path) -> String {
    p.strip_prefix(&l.base).unwrap_or(p).display().to_string()
}

/// The records of earlier submissions (runs/slurm/*.json), oldest first.
pub(crate) fn records(l: &Layout) -> Result<Vec<Record>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(slurm_dir(l))?.flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "json") && !p.to_string_lossy().ends_with(".plan.json") {
            let text = std::fs::read_to_string(&p)?;
            v.push(serde_json::from_str::<Record>(&text).with_context(|| format!("{}: not a Slurm array record of qvec reproduce", p.display()))?);
        }
    }
    v.sort_by(|a, b| (a.submitted_utc.as_str(), a.job_id.as_str()).cmp(&(b.submitted_utc.as_str(), b.job_id.as_str())));
    Ok(v)
}

/// `base` with `suffix` appended (a tag may hold dots, which `with_extension` would cut at).
pub(crate) fn with_suffix(base: &Path, suffix: &str) -> PathBuf {
    PathBuf::from(format!("{}{suffix}", base.display()))
}

pub(crate) fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Writes one array's plan and script, submits it, records it.
pub(crate) fn submit(l: &Layout, a: &ReproduceArgs, arms: usize, runs: &[(Cell, u64)], domain_offset: usize, domain_span: usize) -> Result<Record> {
    let stamp = format!("{}-{}", crate::manifest::utc_now().replace([':', ' '], "").replace('-', ""), std::process::id());
    let base = slurm_dir(l).join(format!("{}-{stamp}-{arms}arms", l.tag));
    let planned: Vec<PlannedRun> =
        runs.iter().enumerate().map(|(index, (c, s))| PlannedRun { index, cell: c.to_string(), seed: *s, name: l.name(&c.to_string(), *s) }).collect();
    let mut args = a.clone();
    // Every task resolves the same paths whatever its working directory.
    args.out = l.out.clone();
    if let Some(k) = &args.keystore {
        args.keystore = Some(std::path::absolute(k).with_context(|| format!("--keystore {}", k.display()))?);
    }
    let plan = Plan { args, runs: planned.clone(), domain_offset, domain_span };
    let plan_path = with_suffix(&base, ".plan.json");
    std::fs::write(&plan_path, serde_json::to_string_pretty(&plan)? + "\n").with_context(|| format!("cannot write {}", plan_path.display()))?;
    let res = resources(&a.slurm, arms, a.episodes);
    let exe = std::env::current_exe().context("the qvec executable's path (every task runs it)")?;
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str("# Written by `qvec reproduce --launcher slurm` (docs/deployment.md): task i runs run i of the plan\n");
    s.push_str(&format!("# beside this script ({}), exactly as a local slot runs it.\n", plan_path.file_name().unwrap().to_string_lossy()));
    s.push_str(&format!("#SBATCH --job-name={}\n", job_name(&l.tag)));
    s.push_str(&format!("#SBATCH --array=0-{}{}\n", runs.len() - 1, a.slurm.max_running.map(|m| format!("%{m}")).unwrap_or_default()));
    s.push_str(&format!("#SBATCH --output={}/{}-%A_%a.out\n", logs_dir(l).display(), l.tag));
    s.push_str(&format!("#SBATCH --chdir={}\n", std::env::current_dir()?.display()));
    s.push_str("#SBATCH --nodes=1\n#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n#SBATCH --mem={}\n#SBATCH --time={}\n", res.cpus, res.mem_mb, res.time));
    if let Some(p) = &a.slurm.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(p) = &a.slurm.account {
        s.push_str(&format!("#SBATCH --account={p}\n"));
    }
    for line in &a.slurm.sbatch {
        s.push_str(&format!("#SBATCH {line}\n"));
    }
    s.push_str(&format!("export QVEC_ROOT={}\n", shell_quote(&l.root.display().to_string())));
    s.push_str(&format!("exec {} slurm-task {}\n", shell_quote(&exe.display().to_string()), shell_quote(&plan_path.display().to_string())));
    let script = with_suffix(&base, ".sbatch");
    std::fs::write(&script, s).with_context(|| format!("cannot write {}", script.display()))?;
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(&script)
        .output()
        .map_err(|e| anyhow!("cannot run sbatch ({e}): --launcher slurm needs Slurm's client commands (Debian slurm-client) and a cluster (SLURM_CONF)"))?;
    anyhow::ensure!(o.status.success(), "sbatch {} failed ({}): {}", script.display(), o.status, String::from_utf8_lossy(&o.stderr).trim());
    // --parsable: "JOBID" or "JOBID;CLUSTER".
    let out = String::from_utf8_lossy(&o.stdout);
    let job_id = out.trim().split(';').next().unwrap_or("").to_string();
    anyhow::ensure!(!job_id.is_empty() && job_id.chars().all(|c| c.is_ascii_digit()), "sbatch {}: expected a job id, got {:?}", script.display(), out.trim());
    let r = Record {
        job_id: job_id.clone(),
        submitted_utc: crate::manifest::utc_now(),
        out: l.out.clone(),
        tag: l.tag.clone(),
        episodes: l.episodes,
        plan: plan_path,
        script,
        runs: planned,
    };
    let path = with_suffix(&base, ".json");
    std::fs::write(&path, serde_json::to_string_pretty(&r)? + "\n").with_context(|| format!("cannot write {} (array {job_id} is submitted)", path.display()))?;
    Ok(r)
}

/// How long the Slurm commands may fail in a row before the wait gives up, naming them.
pub(crate) const SLURM_SILENCE: Duration = Duration::from_secs(300);

/// The array's tasks that are queued or running (squeue), with their state.
pub(crate) fn active_tasks(job_id: &str, tag: &str) -> Result<BTreeMap<usize, String>> {
    let o = Command::new("squeue")
        .args(["-h", "-r", "-j", job_id, "-o", "%F|%K|%T|%j"])
        .output()
        .map_err(|e| anyhow!("cannot run squeue ({e}): --launcher slurm needs Slurm's client commands (Debian slurm-client)"))?;
    let err = String::from_utf8_lossy(&o.stderr);
    if !o.status.success() {
        // An array slurmctld no longer knows has no live task.
        if err.contains("Invalid job id") {
            return Ok(BTreeMap::new());
        }
        bail!("squeue -j {job_id} failed ({}): {}", o.status, err.trim());
    }
    let mut v = BTreeMap::new();
    for line in String::from_utf8_lossy(&o.stdout).lines() {
        let f: Vec<&str> = line.split('|').collect();
        // The job name guards against another cluster's job of the same id.
        if f.len() == 4 && f[0] == job_id && f[3] == job_name(tag) {
            if let Ok(i) = f[1].parse::<usize>() {
                v.insert(i, f[2].to_string());
            }
        }
    }
    Ok(v)
}

/// The end state of an array's ended tasks: scontrol (slurmctld keeps ended jobs for MinJobAge),
/// else sacct (the accounting database, where there is one). Task index -> (state, exit code).
pub(crate) fn ended_states(job_id: &str) -> BTreeMap<usize, (String, String)> {
    let mut v = BTreeMap::new();
    if let Ok(o) = Command::new("scontrol").args(["show", "job", "-o", job_id]).output() {
        if o.status.success() {
            for line in String::from_utf8_lossy(&o.stdout).lines() {
                let kv: BTreeMap<&str, &str> = line.split_whitespace().filter_map(|w| w.split_once('=')).collect();
                if let (Some(i), Some(st)) = (kv.get("ArrayTaskId").and_then(|i| i.parse::<usize>().ok()), kv.get("JobState")) {
                    v.insert(i, (st.to_string(), kv.get("ExitCode").unwrap_or(&"?").to_string()));
                }
            }
        }
    }
    if let Ok(o) = Command::new("sacct").args(["-n", "-P", "-X", "-j", job_id, "-o", "JobID,State,ExitCode"]).output() {
        if o.status.success() {
            for line in String::from_utf8_lossy(&o.stdout).lines() {
                let f: Vec<&str> = line.split('|').collect();
                if let (3, Some(i)) = (f.len(), f[0].split_once('_').and_then(|(_, i)| i.parse::<usize>().ok())) {
                    v.entry(i).or_insert_with(|| (f[1].split_whitespace().next().unwrap_or(f[1]).to_string(), f[2].to_string()));
                }
            }
        }
    }
    v
}

/// Waits until every watched task has ended, with a progress display of their states; each
/// run is then done if its result exists and failed otherwise.
pub(crate) fn wait(l: &Layout, a: &ReproduceArgs, watched: &[(Record, BTreeSet<usize>)], stop: &AtomicBool) -> Result<(usize, Vec<String>)> {
    let total: usize = watched.iter().map(|w| w.1.len()).sum();
    let progress = crate::progress::Progress::new("slurm", "runs", total as u64, a.quiet);
    let mut ended: BTreeSet<(String, usize)> = BTreeSet::new();
    let (mut done, mut failed) = (0usize, Vec::new());
    let mut last_answer = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            progress.println(&format!(
                "qvec reproduce: stopped waiting; the Slurm array(s) {ids} go on (`scancel {ids}` cancels them); the same command again attaches to them",
                ids = watched.iter().map(|w| w.0.job_id.as_str()).collect::<Vec<_>>().join(",")
            ));
            break;
        }
        let mut counts: BTreeMap<String, usize> = BTreeMap::new();
        let mut answered = true;
        for (r, tasks) in watched {
            let live = match active_tasks(&r.job_id, &r.tag) {
                Ok(live) => live,
                Err(e) => {
                    answered = false;
                    anyhow::ensure!(last_answer.elapsed() < SLURM_SILENCE, "Slurm's squeue gave no answer for {} s about array {}: {e:#}", SLURM_SILENCE.as_secs(), r.job_id);
                    continue;
                }
            };
            let newly: Vec<usize> = tasks.iter().copied().filter(|i| !live.contains_key(i) && !ended.contains(&(r.job_id.clone(), *i))).collect();
            let states = if newly.is_empty() { BTreeMap::new() } else { ended_states(&r.job_id) };
            for i in newly {
                ended.insert((r.job_id.clone(), i));
                let p = &r.runs[i];
                let result = l.result(&p.cell, p.seed);
                let (state, code) = states.get(&i).cloned().unwrap_or_else(|| ("(state unknown: not in scontrol or sacct)".into(), "?".into()));
                match std::fs::read_to_string(&result).ok().and_then(|t| serde_json::from_str::<RunResult>(&t).ok()) {
                    Some(res) => {
                        done += 1;
                        progress.println(&format!("qvec reproduce: {} (Slurm {}_{i} {state})", verdict_line(&res), r.job_id));
                    }
                    None => {
                        // A failure is shown even with --quiet: its Slurm state and log are
                        // nowhere else.
                        let say = |line: &str| if a.quiet { eprintln!("{line}") } else { progress.println(line) };
                        say(&format!(
                            "qvec reproduce: {} failed: Slurm task {}_{i} ended {state} (exit code {code}) without a result; log {}",
                            p.name,
                            r.job_id,
                            rel(l, &r.log(l, i))
                        ));
                        failed.push(p.name.clone());
                    }
                }
            }
            for i in tasks {
                if let Some(st) = live.get(i) {
                    *counts.entry(st.to_lowercase()).or_default() += 1;
                }
            }
        }
        if answered {
            last_answer = Instant::now();
        }
        if ended.len() == total {
            break;
        }
        progress.set_position(ended.len() as u64);
        let states = counts.iter().map(|(s, n)| format!("{n} {s}")).collect::<Vec<_>>().join(", ");
        progress.set_message(format!("runs {done} done, {} failed | tasks: {states}", failed.len()));
        std::thread::sleep(Duration::from_secs(1));
    }
    progress.set_position(ended.len() as u64);
    progress.set_message(format!("runs {done} done, {} failed", failed.len()));
    progress.finish();
    Ok((done, failed))
}

/// A DDS domain held by this process alone among the processes on this host that claim theirs
/// the same way: an exclusive flock on /tmp/qvec-dds-domains/D.lock, kept until it is dropped.
#[derive(Debug)]
pub struct DomainClaim {
    pub domain: u16,
    _file: std::fs::File,
}

/// Claims the first free domain of `base..=232`, starting at `first` and wrapping around.
pub fn claim_domain(base: u16, first: u16) -> Result<DomainClaim> {
    let dir = Path::new("/tmp/qvec-dds-domains");
    if !dir.exists() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        // Shared by every user's tasks on the host, like /tmp itself.
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o1777));
    }
    anyhow::ensure!(base <= 232 && (base..=232).contains(&first), "DDS domain {first} (base {base}): domains are 0-232");
    for d in (first..=232).chain(base..first) {
        let path = dir.join(format!("{d}.lock"));
        let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).or_else(|_| std::fs::File::open(&path)).with_context(|| format!("cannot open {}", path.display()))?;
        // SAFETY: flock(2) on a descriptor this function owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            return Ok(DomainClaim { domain: d, _file: file });
        }
    }
    bail!("every DDS domain {base}-232 is held by another run on this host ({})", dir.display())
}

/// One line to stderr in one write(2): a task killed at the end of its grace time (scancel,
/// the time limit) leaves whole lines in its log.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = std::io::stderr().write_all(format!("{}\n", format!($($t)*)).as_bytes());
    }};
}

/// `qvec slurm-task PLAN`: one array task, run `$SLURM_ARRAY_TASK_ID` (or `index`) of the plan.
/// Returns the exit status: 0 with the run's result written, 1 failed, 143 stopped by a signal
/// (scancel, the time limit).
pub fn task(plan_path: &Path, index: Option<usize>, root: &Path, stop: &AtomicBool) -> Result<i32> {
    let plan: Plan = serde_json::from_str(&std::fs::read_to_string(plan_path).with_context(|| format!("cannot read the plan {}", plan_path.display()))?)
        .with_context(|| format!("{}: not a plan of qvec reproduce --launcher slurm", plan_path.display()))?;
    let index = match index {
        Some(i) => i,
        None => {
            let v = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| anyhow!("no task index: give --index or run as a Slurm array task ($SLURM_ARRAY_TASK_ID)"))?;
            v.parse().map_err(|_| anyhow!("$SLURM_ARRAY_TASK_ID {v:?}: expected a task index"))?
        }
    };
    let run = plan.runs.get(index).ok_or_else(|| anyhow!("task {index}: the plan {} has runs 0-{}", plan_path.display(), plan.runs.len().saturating_sub(1)))?;
    let a = &plan.args;
    let l = Layout::new(a, root);
    let cell: Cell = run.cell.parse().map_err(|e| anyhow!("{}: {e}", plan_path.display()))?;
    let job = format!("{}_{}", std::env::var("SLURM_ARRAY_JOB_ID").unwrap_or_else(|_| "-".into()), index);
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_default();
    if l.result(&run.cell, run.seed).exists() {
        say!("qvec slurm-task {job}: {} has its result already; nothing to do", run.name);
        return Ok(0);
    }
    let base = a.domain_base;
    let first = base + ((plan.domain_offset + index) % plan.domain_span.max(1)) as u16;
    let claim = claim_domain(base, first.min(232))?;
    say!("qvec slurm-task {job}: {} ({} seed {}) on {host}, DDS domain {}", run.name, run.cell, run.seed, claim.domain);
    let state = Mutex::new(String::new());
    match run_guarded(&l, a, cell, run.seed, claim.domain, stop, &state) {
        Ok(mut r) => {
            r.slurm = Some(format!("job {job} on {host}"));
            let path = write_result(&l, cell, run.seed, &r)?;
            say!("qvec slurm-task {job}: {}; result {}", verdict_line(&r), path.display());
            Ok(0)
        }
        Err(e) if stop.load(Ordering::Relaxed) => {
            say!("qvec slurm-task {job}: {} stopped by a signal ({e:#}); no result written, the next submission resumes it", run.name);
            Ok(143)
        }
        Err(e) => {
            say!("qvec slurm-task {job}: {} failed: {e:#}", run.name);
            Ok(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::Launcher;

    #[test]
    fn default_resources_follow_the_run() {
        let a = SlurmArgs { launcher: Launcher::Slurm, ..Default::default() };
        let r = resources(&a, 2, 150);
        assert_eq!((r.cpus, r.mem_mb, r.time.as_str()), (2, 2048, "0-01:20:00"));
        let r = resources(&a, 3, 1000);
        assert_eq!((r.cpus, r.mem_mb, r.time.as_str()), (3, 2560, "0-08:50:00"));
        let given = SlurmArgs { cpus_per_task: Some(8), mem_mb: Some(100), time_limit: Some("2:00:00".into()), ..a };
        let r = resources(&given, 2, 150);
        assert_eq!((r.cpus, r.mem_mb, r.time.as_str()), (8, 100, "2:00:00"));
    }

    #[test]
    fn slurm_options_without_the_slurm_launcher_are_refused() {
        let local = SlurmArgs { partition: Some("short".into()), ..Default::default() };
        assert!(local.check().unwrap_err().to_string().contains("--partition is an option of --launcher slurm"));
        let bad = SlurmArgs { launcher: Launcher::Slurm, time_limit: Some("1 hour".into()), ..Default::default() };
        assert!(bad.check().unwrap_err().to_string().contains("--time-limit \"1 hour\""));
        let bad = SlurmArgs { launcher: Launcher::Slurm, sbatch: vec!["qos=short".into()], ..Default::default() };
        assert!(bad.check().unwrap_err().to_string().contains("--sbatch \"qos=short\""));
        assert!(SlurmArgs { launcher: Launcher::Slurm, sbatch: vec!["--qos=short".into()], ..Default::default() }.check().is_ok());
    }

    #[test]
    fn a_claimed_domain_is_not_claimed_twice() {
        // Domains 232 and below are claimed from the top: this test's own corner.
        let first = claim_domain(231, 232).unwrap();
        assert_eq!(first.domain, 232);
        let second = claim_domain(231, 232).unwrap();
        assert_eq!(second.domain, 231, "232 is held: the search wraps to the base");
        assert!(claim_domain(231, 232).unwrap_err().to_string().contains("every DDS domain 231-232 is held"));
        drop(first);
        assert_eq!(claim_domain(231, 232).unwrap().domain, 232);
    }
}

