//! The launcher's command line as a user meets it (the built `qvec` binary): bad input refused
//! before any node starts, naming the value or file; the seed from `--set`, a config file and
//! `--seed` reaching the manifest and the agents; Ctrl-C during `qvec eval`; a node stuck in DDS
//! ended on SIGTERM by its watchdog or the launcher.

use qvec_system_tests::{bin, domain, tail, DDS_ENV};
use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::Duration;

/// A folder for one test's runs and bags.
struct Home {
    dir: tempfile::TempDir,
}

impl Home {
    fn new(tag: &str) -> Home {
        Home { dir: tempfile::Builder::new().prefix(&format!("qvec-cli-{tag}-")).tempdir().unwrap() }
    }
    fn runs(&self) -> PathBuf {
        self.dir.path().join("runs")
    }
    fn run_dir(&self, name: &str) -> PathBuf {
        self.runs().join(name)
    }
    /// `qvec COMMAND ARGS` with this folder's runs and bags, on `dom`.
    fn command(&self, cmd: &str, args: &[&str], dom: u16) -> Command {
        let mut c = Command::new(bin("qvec"));
        c.arg(cmd).args(args);
        c.args(["--domain-id", &dom.to_string(), "--runs-dir"]).arg(self.runs()).arg("--bags-dir").arg(self.dir.path().join("bags"));
        for k in DDS_ENV {
            c.env_remove(k);
        }
        c
    }
    fn qvec(&self, cmd: &str, args: &[&str], dom: u16) -> Output {
        self.command(cmd, args, dom).output().expect("run qvec")
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// Refused with exit status 2 and an error containing every one of `expect`, no run started.
fn refused(home: &Home, args: &[&str], expect: &[&str]) {
    let o = home.qvec("train", args, domain(50));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "qvec train {args:?} was not refused:\n{err}");
    for e in expect {
        assert!(err.contains(e), "qvec train {args:?}: the error does not say {e:?}:\n{err}");
    }
    assert!(!err.contains("qvec train: run "), "qvec train {args:?} started nodes:\n{err}");
}

#[test]
fn bad_input_is_refused_before_any_node_starts() {
    let home = Home::new("bad");
    refused(&home, &["--mock", "table1", "--agents", "0"], &["--agents 0", "at least 1"]);
    refused(&home, &["--mock", "table1", "--agents", "3"], &["--agents 3", "2 agents"]);
    refused(&home, &["--mock", "table1", "--config", "/nonexistent/cfg.toml"], &["/nonexistent/cfg.toml", "cannot read"]);
    refused(&home, &["--mock", "table1", "--set", "gama=0.5"], &["--set gama=0.5", "unknown key \"gama\""]);
    refused(&home, &["--mock", "table1", "--set", "gamma=2"], &["--set gamma=2", "gamma = 2", "[0, 1]"]);
    refused(&home, &["--mock", "table1", "--operator", "minimax"], &["minimax", "max, nash, maximin, welfare, ce_utilitarian, ce_egalitarian, nash_mixed, independent"]);
    refused(&home, &["--mock", "table9"], &["table9"]);
    refused(&home, &["--mock", "table1", "--resume", "--name", "never"], &["--resume", "holds no run"]);
    assert!(!home.runs().join("never").join("returns.csv").exists());
}

/// A three-episode mock run `name` with a checkpoint after every episode.
fn train(home: &Home, name: &str, extra: &[&str], dom: u16) -> Output {
    let mut args = vec!["--mock", "table1", "--episodes", "3", "--checkpoint-every", "1", "--name", name, "--quiet"];
    args.extend(extra);
    home.qvec("train", &args, dom)
}

#[test]
fn resume_refuses_damaged_or_mismatched_checkpoints_naming_the_file() {
    let home = Home::new("resume");
    let dom = domain(51);
    let o = train(&home, "r", &[], dom);
    assert!(o.status.success(), "the first run failed:\n{}", stderr(&o));
    let ck = home.run_dir("r").join("checkpoints");
    let resume = |episodes: &str| home.qvec("train", &["--mock", "table1", "--episodes", episodes, "--checkpoint-every", "1", "--name", "r", "--resume", "--quiet"], dom);
    // Agent 1's newest checkpoint truncated.
    let newest = ck.join("agent1-ep000003.ckpt");
    let bytes = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &bytes[..bytes.len() / 2]).unwrap();
    let o = resume("6");
    assert_eq!(o.status.code(), Some(2), "resumed from a truncated checkpoint:\n{}", stderr(&o));
    assert!(stderr(&o).contains("agent1-ep000003.ckpt"), "the error does not name the file:\n{}", stderr(&o));
    // Agent 1's file of episode 3 holding episode 2.
    std::fs::copy(ck.join("agent1-ep000002.ckpt"), &newest).unwrap();
    let o = resume("6");
    assert_eq!(o.status.code(), Some(2), "resumed from checkpoints of different episodes:\n{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("agent1-ep000003.ckpt") && err.contains("episode"), "the error does not say which file holds which episode:\n{err}");
    // Put right, it resumes.
    std::fs::write(&newest, &bytes).unwrap();
    let o = resume("6");
    assert!(o.status.success(), "resume failed:\n{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(home.run_dir("r").join("returns.csv")).unwrap().lines().count(), 7);
}

fn manifest_seed(home: &Home, name: &str) -> u64 {
    let text = std::fs::read_to_string(home.run_dir(name).join("run.toml")).unwrap();
    let v: toml::Table = toml::from_str(&text).unwrap();
    v["config"]["seed"].as_integer().unwrap() as u64
}

fn agents_logged_seed(home: &Home, name: &str, seed: u64) {
    for i in 0..2 {
        let log = std::fs::read_to_string(home.run_dir(name).join(format!("logs/agent{i}.log"))).unwrap();
        assert!(log.contains(&format!(", seed {seed},")), "agent {i} of {name} did not run with seed {seed}:\n{}", tail(&log, 10));
    }
}

#[test]
fn the_seed_reaches_the_manifest_and_the_agents() {
    let home = Home::new("seed");
    let dom = domain(52);
    // --set seed=5.
    let o = home.qvec("train", &["--mock", "table1", "--set", "seed=5", "--episodes", "3", "--name", "set5", "--quiet"], dom);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(manifest_seed(&home, "set5"), 5);
    agents_logged_seed(&home, "set5", 5);
    // A config file's seed.
    let cfg = home.dir.path().join("seed7.toml");
    let base = std::fs::read_to_string(qvec_system_tests::root().join("nodes/config/mock.toml")).unwrap();
    std::fs::write(&cfg, base.replace("seed = 0", "seed = 7")).unwrap();
    let cfg_s = cfg.display().to_string();
    let o = home.qvec("train", &["--mock", "table1", "--config", &cfg_s, "--episodes", "3", "--name", "file7", "--quiet"], dom);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(manifest_seed(&home, "file7"), 7);
    agents_logged_seed(&home, "file7", 7);
    // --seed wins over both.
    let o = home.qvec("train", &["--mock", "table1", "--config", &cfg_s, "--set", "seed=5", "--seed", "9", "--episodes", "3", "--name", "flag9", "--quiet"], dom);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(manifest_seed(&home, "flag9"), 9);
    agents_logged_seed(&home, "flag9", 9);
    // The default run name carries the seed.
    let o = home.qvec("train", &["--mock", "table1", "--set", "seed=5", "--episodes", "1", "--quiet"], dom);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(manifest_seed(&home, "table1-nash-s5"), 5);
}

/// Processes whose command line holds `needle` (the nodes of one run, by their run id).
fn processes_with(needle: &str) -> Vec<String> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().chars().all(|c| c.is_ascii_digit()))
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .filter(|c| c.contains(needle))
        .collect()
}

#[test]
fn ctrl_c_during_eval_stops_every_node_and_presents_no_result() {
    let home = Home::new("ctrlc");
    let dom = domain(53);
    let o = train(&home, "c", &[], dom);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut eval = home.command("eval", &["--name", "c", "--episodes", "1000000", "--quiet"], dom).stdout(std::process::Stdio::piped()).spawn().unwrap();
    // Once the evaluation is under way (its first episode in the sim's returns), Ctrl-C.
    let returns = home.run_dir("c").join("eval/returns.csv");
    let playing = || std::fs::read_to_string(&returns).map(|t| t.lines().count() > 1).unwrap_or(false);
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while !playing() {
        assert!(std::time::Instant::now() < deadline, "the evaluation did not start within 120 s");
        assert!(eval.try_wait().unwrap().is_none(), "qvec eval ended before it was interrupted");
        std::thread::sleep(Duration::from_millis(50));
    }
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(eval.id() as i32, libc::SIGINT);
    }
    let out = eval.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "qvec eval after Ctrl-C: {}\n{}", out.status, stderr(&out));
    assert!(processes_with("--run-id=c-eval").is_empty(), "nodes of the evaluation still run: {:?}", processes_with("--run-id=c-eval"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!stdout.contains("Greedy evaluation"), "an interrupted evaluation printed a result:\n{stdout}");
    assert!(!home.run_dir("c").join("eval/behaviour.json").exists());
}

/// `qvec train` with agent 1 blocked for good where it writes to DDS (`--agent-fault`), stopped
/// by SIGTERM once the fault is in place; returns the launcher's output and how long it took to
/// end after the signal.
fn stop_a_stuck_run(home: &Home, fault: &str, name: &str, dom: u16) -> (Output, Duration) {
    let mut train = home
        .command("train", &["--mock", "table1", "--episodes", "5", "--agent-fault", fault, "--name", name, "--quiet"], dom)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let log = home.run_dir(name).join("logs/agent1.log");
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    while !std::fs::read_to_string(&log).unwrap_or_default().contains("fault injected") {
        assert!(std::time::Instant::now() < deadline, "agent 1 did not reach its fault within 120 s:\n{}", tail(&std::fs::read_to_string(&log).unwrap_or_default(), 10));
        assert!(train.try_wait().unwrap().is_none(), "qvec train ended before agent 1 reached its fault");
        std::thread::sleep(Duration::from_millis(20));
    }
    let signalled = std::time::Instant::now();
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(train.id() as i32, libc::SIGTERM);
    }
    let out = train.wait_with_output().unwrap();
    (out, signalled.elapsed())
}

/// A node whose thread never comes back from DDS still ends on SIGTERM: its watchdog exits it
/// non-zero within its grace, naming what it was stuck in, and the launcher passes that on. A
/// node deaf to signals is killed by the launcher, which names it. Either way the launcher ends
/// within 5 s of its own signal with every node gone.
#[test]
fn a_node_stuck_in_dds_ends_on_sigterm_and_the_launcher_names_it() {
    let home = Home::new("stuck");
    let dom = domain(60);
    let (out, took) = stop_a_stuck_run(&home, "hang-in-dds", "stuck", dom);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(130), "qvec train after SIGTERM: {}\n{err}", out.status);
    assert!(err.contains("agent1: error: agent_1 did not stop within 1.5 s of SIGTERM: stuck writing to DDS on q_values"), "the launcher did not pass on what agent 1 was stuck in:\n{err}");
    let agent_log = std::fs::read_to_string(home.run_dir("stuck").join("logs/agent1.log")).unwrap();
    assert!(agent_log.contains("exiting without a clean shutdown"), "agent 1's own log has no word of its watchdog:\n{}", tail(&agent_log, 10));
    assert!(took < Duration::from_secs(5), "qvec train took {took:?} to end after SIGTERM:\n{err}");
    assert!(processes_with("--run-id=stuck ").is_empty(), "nodes of the run still run: {:?}", processes_with("--run-id=stuck "));

    let (out, took) = stop_a_stuck_run(&home, "hang-deaf", "deaf", dom);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(130), "qvec train after SIGTERM: {}\n{err}", out.status);
    assert!(err.contains("qvec: agent1 did not end within 3 s of SIGTERM; killed"), "the launcher did not name the node it killed:\n{err}");
    assert!(took < Duration::from_secs(5), "qvec train took {took:?} to end after SIGTERM:\n{err}");
    assert!(processes_with("--run-id=deaf ").is_empty(), "nodes of the run still run: {:?}", processes_with("--run-id=deaf "));
}
