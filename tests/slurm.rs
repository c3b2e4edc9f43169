//! `qvec reproduce --launcher slurm` on a real Slurm: each test starts a one-host
//! cluster of its own (`launch_scripts/slurm_cluster.sh`: munge key, slurm.conf, slurmctld and
//! slurmd in a temporary folder, own ports) and stops it, leaving no daemon, job or task behind.
//!
//! - The same sweep on Slurm and in local slots gives the same runs: class of every episode,
//!   returns, training CSV (the runs are deterministic given their seed, whoever runs them).
//! - A task cancelled with scancel is reported failed with its Slurm state and log, and the same
//!   command again runs only that run.
//!
//! Domains: `QVEC_TEST_DOMAIN_BASE` (default 60) + 160-161 (sweep on Slurm), + 164-165 (the same
//! sweep locally), + 170-171 (the cancelled task). Run tags unique to the process; their runs/,
//! bags/ and runs/slurm/ files are removed.

use qvec_system_tests::root;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// A one-host Slurm cluster in a temporary folder, stopped when dropped.
struct Cluster {
    dir: tempfile::TempDir,
    stopped: bool,
}

impl Cluster {
    fn start() -> Cluster {
        let dir = tempfile::Builder::new().prefix("qvec-slurm-").tempdir().unwrap();
        let o = Command::new(root().join("launch_scripts/slurm_cluster.sh")).arg("start").arg(dir.path()).output().expect("run slurm_cluster.sh");
        let c = Cluster { dir, stopped: false };
        assert!(o.status.success(), "slurm_cluster.sh start failed:\n{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        c
    }
    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }
    fn slurm(&self, program: &str, args: &[&str]) -> Output {
        Command::new(program).args(args).env("SLURM_CONF", self.conf()).output().unwrap_or_else(|e| panic!("cannot run {program}: {e}"))
    }
    /// Stops the cluster and checks that none of its daemons is left.
    fn stop(mut self) {
        self.stopped = true;
        let pids: Vec<String> =
            ["munged", "slurmctld", "slurmd"].iter().filter_map(|d| std::fs::read_to_string(self.dir.path().join(format!("{d}.pid"))).ok()).map(|p| p.trim().to_string()).collect();
        assert_eq!(pids.len(), 3, "the cluster's pid files");
        let o = Command::new(root().join("launch_scripts/slurm_cluster.sh")).arg("stop").arg(self.dir.path()).output().unwrap();
        assert!(o.status.success(), "slurm_cluster.sh stop failed: {}", String::from_utf8_lossy(&o.stderr));
        for p in pids {
            assert!(!Path::new(&format!("/proc/{p}")).exists(), "daemon {p} still running after stop");
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if !self.stopped {
            let _ = Command::new(root().join("launch_scripts/slurm_cluster.sh")).arg("stop").arg(self.dir.path()).output();
        }
    }
}

/// Removes whatever runs of tag `.0` left in the repository's runs/, bags/ and runs/slurm/ (a
/// reproduction into a scratch --out leaves nothing there).
struct Cleanup(String);
impl Drop for Cleanup {
    fn drop(&mut self) {
        let prefix = format!("{}-", self.0);
        for dir in ["runs", "bags", "runs/slurm", "runs/slurm/logs"] {
            for f in std::fs::read_dir(root().join(dir)).into_iter().flatten().flatten() {
                if f.file_name().to_string_lossy().starts_with(&prefix) {
                    let _ = std::fs::remove_dir_all(f.path());
                    let _ = std::fs::remove_file(f.path());
                }
            }
        }
    }
}

/// The processes whose command line mentions `what`.
fn processes_of(what: &str) -> Vec<String> {
    let me = std::process::id().to_string();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().chars().all(|c| c.is_ascii_digit()) && e.file_name().to_string_lossy() != me)
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok().map(|c| (e.file_name().to_string_lossy().to_string(), String::from_utf8_lossy(&c).replace('\0', " "))))
        .filter(|(_, c)| c.contains(what))
        .map(|(p, c)| format!("{p}: {c}"))
        .collect()
}

fn qvec_reproduce_command(args: &[String], slurm_conf: Option<&Path>) -> Command {
    let mut cmd = Command::new(qvec_system_tests::bin("qvec"));
    qvec_system_tests::outside_cargo_test(&mut cmd);
    cmd.arg("reproduce").args(args).env_remove("ROS_DOMAIN_ID").env("QVEC_PROGRESS_SECS", "5").current_dir(root());
    if let Some(c) = slurm_conf {
        cmd.env("SLURM_CONF", c);
    }
    cmd
}

fn qvec_reproduce(args: &[String], slurm_conf: Option<&Path>) -> (Option<i32>, String) {
    let o = qvec_reproduce_command(args, slurm_conf).output().expect("run qvec reproduce");
    (o.status.code(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

fn sweep_args(tag: &str, out: &Path, cells: &str, seeds: &str, episodes: u64, domain_base: u16) -> Vec<String> {
    let mut v: Vec<String> = ["--cells", cells, "--seeds", seeds, "--episodes", &episodes.to_string(), "--eval-episodes", "2", "--tag", tag, "--quiet"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    v.extend(["--domain-base".into(), domain_base.to_string(), "--out".into(), out.display().to_string()]);
    v
}

fn slurm_args(mut v: Vec<String>) -> Vec<String> {
    // One CPU a task: both runs of a 2-CPU test host at once.
    v.extend(["--launcher", "slurm", "--cpus-per-task", "1", "--mem-mb", "3000"].iter().map(|s| s.to_string()));
    v
}

fn result(out: &Path, name: &str) -> serde_json::Value {
    let p = out.join("results/runs").join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// A result without what depends on who ran it and when: its name (the tag), wall times, the
/// domain, the bag's path, the Slurm task.
fn what_was_learned(mut v: serde_json::Value) -> serde_json::Value {
    for k in ["name", "train_wall_s", "eval_wall_s", "domain", "source", "slurm"] {
        v.as_object_mut().unwrap().remove(k);
    }
    v
}

/// The training returns CSV of run `name` of the reproduction into `out`, without its
/// wall-time column.
fn returns_csv(out: &Path, name: &str) -> Vec<String> {
    let p = out.join("runs").join(name).join("returns.csv");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    text.lines().map(|l| l.rsplit_once(',').map(|(a, _)| a).unwrap_or(l).to_string()).collect()
}

fn array_id(log: &str) -> String {
    let at = log.find("submitted Slurm array ").unwrap_or_else(|| panic!("no array submitted:\n{log}"));
    log[at + "submitted Slurm array ".len()..].split_whitespace().next().unwrap().to_string()
}

#[test]
fn a_slurm_sweep_equals_the_same_sweep_run_locally() {
    let tag = format!("slurm{}", std::process::id());
    let local_tag = format!("slurmlocal{}", std::process::id());
    let _cleanup = (Cleanup(tag.clone()), Cleanup(local_tag.clone()));
    let (out, local_out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cluster = Cluster::start();
    let (cells, seeds, episodes) = ("case1-nash,case2-max", "0-0", 2);

    let t = Instant::now();
    let (code, log) = qvec_reproduce(&slurm_args(sweep_args(&tag, out.path(), cells, seeds, episodes, qvec_system_tests::domain(160))), Some(&cluster.conf()));
    assert_eq!(code, Some(0), "qvec reproduce --launcher slurm failed:\n{log}");
    eprintln!("Slurm sweep: {:.0} s", t.elapsed().as_secs_f64());
    assert!(log.contains("2 runs (0 done before), 2 to go on Slurm"), "{log}");
    assert!(log.contains("(2 task(s), 2 arms each"), "one array of two tasks:\n{log}");
    assert!(log.contains("2/2 runs done, 0 failed"), "{log}");
    let job = array_id(&log);
    // The script asked for what the flags said: two tasks, one CPU each.
    let record = std::fs::read_dir(out.path().join("runs/slurm")).unwrap().flatten().map(|e| e.path()).find(|p| {
        let n = p.file_name().unwrap().to_string_lossy().to_string();
        n.starts_with(&format!("{tag}-")) && n.ends_with(".sbatch")
    });
    let script = std::fs::read_to_string(record.expect("the array's sbatch script in runs/slurm")).unwrap();
    for line in ["#SBATCH --array=0-1\n", "#SBATCH --cpus-per-task=1\n", "#SBATCH --mem=3000\n", "#SBATCH --job-name=qvec-"] {
        assert!(script.contains(line), "{line:?} not in the script:\n{script}");
    }
    // Slurm's own record: every task of the array completed.
    let o = cluster.slurm("scontrol", &["show", "job", "-o", &job]);
    let states = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(states.lines().filter(|l| l.contains("JobState=COMPLETED")).count(), 2, "{states}");

    let t = Instant::now();
    let mut local = sweep_args(&local_tag, local_out.path(), cells, seeds, episodes, qvec_system_tests::domain(164));
    local.extend(["--jobs".into(), "2".into()]);
    let (code, log) = qvec_reproduce(&local, None);
    assert_eq!(code, Some(0), "the local sweep failed:\n{log}");
    eprintln!("local sweep: {:.0} s", t.elapsed().as_secs_f64());

    for cell in cells.split(',') {
        for seed in 0..1 {
            let (name, local_name) = (format!("{tag}-{cell}-s{seed}-e{episodes}"), format!("{local_tag}-{cell}-s{seed}-e{episodes}"));
            let (on_slurm, here) = (result(out.path(), &name), result(local_out.path(), &local_name));
            assert!(on_slurm["slurm"].as_str().is_some_and(|s| s.starts_with(&format!("job {job}_"))), "{name}: no Slurm task recorded: {on_slurm}");
            assert!(here.get("slurm").is_none(), "{local_name}: {here}");
            assert_eq!(what_was_learned(on_slurm), what_was_learned(here), "{cell} seed {seed}: Slurm vs local");
            assert_eq!(returns_csv(out.path(), &name), returns_csv(local_out.path(), &local_name), "{cell} seed {seed}: training returns, Slurm vs local");
            assert!(out.path().join("bags").join(format!("{name}-eval.mcap")).exists(), "{name}: no evaluation bag");
        }
    }
    // The page, rebuilt from the Slurm runs' results alone, has their rows.
    let mut again = slurm_args(sweep_args(&tag, out.path(), cells, seeds, episodes, qvec_system_tests::domain(160)));
    again.push("--report-only".into());
    let (code, log) = qvec_reproduce(&again, Some(&cluster.conf()));
    assert_eq!(code, Some(0), "{log}");
    let md = std::fs::read_to_string(out.path().join("results.md")).unwrap();
    for cell in cells.split(',') {
        let row = md.lines().find(|l| l.starts_with(&format!("| {cell} |"))).unwrap_or_else(|| panic!("no {cell} row:\n{md}"));
        assert!(row.contains("s0: "), "{row}");
    }
    assert!(md.contains(&format!("as Slurm job array(s) {job}")), "the page names the array:\n{md}");
    cluster.stop();
    assert!(processes_of(&tag).is_empty(), "left running: {:?}", processes_of(&tag));
}

#[test]
fn a_cancelled_task_fails_and_is_the_only_run_submitted_again() {
    let tag = format!("slurmcancel{}", std::process::id());
    let _cleanup = Cleanup(tag.clone());
    let out = tempfile::tempdir().unwrap();
    let cluster = Cluster::start();
    let episodes = 12;
    let args = slurm_args(sweep_args(&tag, out.path(), "case1-nash", "0-1", episodes, qvec_system_tests::domain(170)));
    let name = |s: u64| format!("{tag}-case1-nash-s{s}-e{episodes}");

    let mut no_wait = args.clone();
    no_wait.push("--no-wait".into());
    let (code, log) = qvec_reproduce(&no_wait, Some(&cluster.conf()));
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("not waiting (--no-wait)"), "{log}");
    let job = array_id(&log);
    // The same command attaches to the array and waits; once it has attached and seed 1's task
    // has played an episode, that task alone is cancelled, and the command reports its run as
    // failed. (Cancelled before the command looks, the task could be gone, and its run would be
    // submitted again instead.) Attached first, the task has 11 episodes left when it is
    // cancelled.
    let log_path = out.path().join("attach.log");
    let mut attach = qvec_reproduce_command(&args, Some(&cluster.conf()))
        .stdout(std::fs::File::create(&log_path).unwrap())
        .stderr(std::fs::File::create(out.path().join("attach.err")).unwrap())
        .spawn()
        .expect("run qvec reproduce");
    let attached = format!("attached to Slurm array {job}");
    let deadline = Instant::now() + Duration::from_secs(600);
    while !std::fs::read_to_string(out.path().join("attach.err")).unwrap_or_default().contains(&attached) {
        assert!(Instant::now() < deadline, "qvec reproduce did not attach to array {job} within 600 s:\n{}", std::fs::read_to_string(out.path().join("attach.err")).unwrap_or_default());
        assert!(attach.try_wait().unwrap().is_none(), "qvec reproduce ended before it attached:\n{}", std::fs::read_to_string(out.path().join("attach.err")).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(100));
    }
    let returns = out.path().join("runs").join(name(1)).join("returns.csv");
    while std::fs::read_to_string(&returns).map(|t| t.lines().count() < 2).unwrap_or(true) {
        assert!(Instant::now() < deadline, "task {job}_1 played no episode within 600 s");
        assert!(attach.try_wait().unwrap().is_none(), "qvec reproduce ended before task {job}_1 played an episode:\n{}", std::fs::read_to_string(out.path().join("attach.err")).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = cluster.slurm("scancel", &[&format!("{job}_1")]);
    assert!(o.status.success(), "scancel: {}", String::from_utf8_lossy(&o.stderr));
    let code = attach.wait().unwrap().code();
    let log = format!("{}{}", std::fs::read_to_string(&log_path).unwrap(), std::fs::read_to_string(out.path().join("attach.err")).unwrap());
    assert_eq!(code, Some(1), "a cancelled run must fail the reproduction:\n{log}");
    assert!(log.contains(&format!("attached to Slurm array {job}")), "{log}");
    assert!(!log.contains("submitted Slurm array"), "it submitted again instead of waiting:\n{log}");
    let failed = log.lines().find(|l| l.contains(&format!("{} failed: Slurm task {job}_1 ended CANCELLED", name(1)))).unwrap_or_else(|| panic!("no failure line for the cancelled task:\n{log}"));
    assert!(failed.contains(&format!("log runs/slurm/logs/{tag}-{job}_1.out")), "{failed}");
    assert!(out.path().join(format!("runs/slurm/logs/{tag}-{job}_1.out")).exists(), "{failed}: no such log");
    assert!(log.contains("1/2 runs done, 1 failed"), "{log}");
    assert!(!out.path().join(format!("results/runs/{}.json", name(1))).exists(), "the cancelled run has a result");
    let first = std::fs::metadata(out.path().join(format!("results/runs/{}.json", name(0)))).unwrap().modified().unwrap();

    // Submitted again: only the cancelled run, which now finishes.
    let (code, log) = qvec_reproduce(&args, Some(&cluster.conf()));
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("2 runs (1 done before), 1 to go on Slurm"), "{log}");
    assert!(log.contains("(1 task(s), 2 arms each"), "{log}");
    let again = array_id(&log);
    assert_ne!(again, job);
    let r = result(out.path(), &name(1));
    assert_eq!(r["slurm"].as_str().map(|s| s.starts_with(&format!("job {again}_0 "))), Some(true), "{r}");
    assert_eq!(std::fs::metadata(out.path().join(format!("results/runs/{}.json", name(0)))).unwrap().modified().unwrap(), first, "seed 0 ran again");
    assert!(log.contains("2/2 runs done, 0 failed"), "{log}");
    cluster.stop();
    assert!(processes_of(&tag).is_empty(), "left running: {:?}", processes_of(&tag));
}
