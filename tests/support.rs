//! Helpers for the multi-process system tests: build and find the node binaries, start them as
//! child processes (killed when dropped), give each test its own ROS domain id and folder.
//!
//! The node binaries live in another package (qvec-nodes), so `CARGO_BIN_EXE_*` does not see
//! them: [`bin`] builds them once with the same cargo and profile as the running test and
//! returns their path in the target folder.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The profile folder the running test binary lives in (target/<profile>/deps/<test>).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// Path of a node binary (`agent`, `mock_sim`, `recorder`, `sim_bridge_node`, ...), built on
/// first use.
pub fn bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let dir = profile_dir();
    let built = BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let profile = dir.file_name().unwrap().to_string_lossy().to_string();
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--quiet", "-p", "qvec-nodes", "-p", "qvec-sim-bridge", "-p", "qvec-tools", "--bins"]);
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            other => {
                cmd.args(["--profile", other]);
            }
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
        let status = cmd.current_dir(&root).status().map_err(|e| format!("cannot run cargo: {e}"))?;
        if status.success() {
            Ok(())
        } else {
            Err(format!("cargo build -p qvec-nodes -p qvec-sim-bridge -p qvec-tools --bins failed: {status}"))
        }
    });
    if let Err(e) = built {
        panic!("{e}");
    }
    let p = dir.join(name);
    assert!(p.exists(), "{} not found after building", p.display());
    p
}

/// A domain id for one test: `QVEC_TEST_DOMAIN_BASE` (default 60) plus the test's offset, so
/// that tests (and other runs on this host) never share a domain.
pub fn domain(offset: u16) -> u16 {
    let base: u16 = std::env::var("QVEC_TEST_DOMAIN_BASE").ok().and_then(|v| v.parse().ok()).unwrap_or(60);
    base + offset
}

/// A child process, SIGKILLed when dropped if still running. Output goes to `log`.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
    status: Option<ExitStatus>,
}

impl Proc {
    pub fn spawn(name: &str, program: &Path, args: &[String], log: &Path) -> Proc {
        let out = std::fs::File::create(log).expect("log file");
        let err = out.try_clone().expect("log file");
        let child = Command::new(program)
            .args(args)
            .env_remove("ROS_DOMAIN_ID")
            // Every test runs with the nodes' default discovery (LOCALHOST: all on loopback).
            .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .env_remove("ROS_LOCALHOST_ONLY")
            .env_remove("ROS_STATIC_PEERS")
            .env("RUST_LOG", std::env::var("QVEC_TEST_LOG").unwrap_or_else(|_| "info,rustdds=warn,ros2_client=warn".into()))
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", program.display()));
        Proc { name: name.to_string(), child, log: log.to_path_buf(), status: None }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Exit status, waiting at most `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        if self.status.is_some() {
            return self.status;
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
                return self.status;
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn signal(&self, sig: i32) {
        unsafe {
            libc::kill(self.pid(), sig);
        }
    }

    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.status.is_none() {
            if let Ok(None) = self.child.try_wait() {
                let _ = self.child.kill();
            }
            let _ = self.child.wait();
        }
    }
}

/// One run of mock_sim + n agents in a temporary folder.
pub struct Run {
    pub dir: PathBuf,
    pub domain: u16,
    pub run_id: String,
    pub procs: Vec<Proc>,
    /// Prefix of log file names (to keep the logs of a restarted run apart).
    pub log_prefix: String,
    /// A command every node is started under, e.g. `ip netns exec NS` (empty: none).
    pub wrapper: Vec<String>,
    _tmp: Option<tempfile::TempDir>,
}

/// Hyper-parameters for the matrix-game tests: small and fast.
pub const TEST_CONFIG: &str = r#"
seed = 7
operator = "nash"
gamma = 0.5
learning_rate = 0.01
batch_size = 16
buffer_size = 5000
learning_starts = 50
train_every = 1
target_every = 50
epsilon_start = 1.0
epsilon_end = 0.05
epsilon_decay_steps = 800
hidden = [32]
"#;

impl Run {
    pub fn new(domain: u16, run_id: &str) -> Run {
        let tmp = tempfile::Builder::new().prefix(&format!("qvec-{run_id}-")).tempdir().expect("tempdir");
        let dir = tmp.path().to_path_buf();
        let keep = std::env::var("QVEC_TEST_KEEP").is_ok();
        Run { dir, domain, run_id: run_id.into(), procs: Vec::new(), log_prefix: String::new(), wrapper: Vec::new(), _tmp: if keep { std::mem::forget(tmp); None } else { Some(tmp) } }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn write_config(&self, text: &str) -> PathBuf {
        let p = self.path("config.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    /// Common arguments: domain, run id, timeouts.
    pub fn common(&self, peer_timeout_ms: u64) -> Vec<String> {
        vec![
            "--domain-id".into(),
            self.domain.to_string(),
            "--run-id".into(),
            self.run_id.clone(),
            "--peer-timeout-ms".into(),
            peer_timeout_ms.to_string(),
            "--start-timeout-ms".into(),
            "30000".into(),
        ]
    }

    pub fn start(&mut self, name: &str, program: &str, args: Vec<String>) -> usize {
        let log = self.path(&format!("{}{name}.log", self.log_prefix));
        let p = match self.wrapper.split_first() {
            None => Proc::spawn(name, &bin(program), &args, &log),
            Some((w, rest)) => {
                let mut all: Vec<String> = rest.to_vec();
                all.push(bin(program).display().to_string());
                all.extend(args);
                Proc::spawn(name, Path::new(w), &all, &log)
            }
        };
        self.procs.push(p);
        self.procs.len() - 1
    }

    /// Start mock_sim with `game` (a preset name, or a game file ending in .toml) for
    /// `episodes` (extra arguments appended).
    pub fn start_sim(&mut self, game: &str, episodes: u64, peer_timeout_ms: u64, extra: &[&str]) -> usize {
        let flag = if game.ends_with(".toml") { "--game-file" } else { "--game" };
        let mut a = vec![flag.into(), game.into(), "--episodes".into(), episodes.to_string()];
        a.extend(self.common(peer_timeout_ms));
        a.extend(["--joint-log".into(), self.path("joints.csv").display().to_string()]);
        a.extend(["--csv".into(), self.path("returns.csv").display().to_string()]);
        a.extend(["--progress-every".into(), "0".into()]);
        a.extend(extra.iter().map(|s| s.to_string()));
        self.start("mock_sim", "mock_sim", a)
    }

    /// Start agent `id` with the run's config (extra arguments appended).
    pub fn start_agent(&mut self, id: usize, config: &Path, peer_timeout_ms: u64, extra: &[&str]) -> usize {
        let mut a = vec!["--agent-id".into(), id.to_string(), "--config".into(), config.display().to_string()];
        a.extend(self.common(peer_timeout_ms));
        a.extend(["--checkpoint-dir".into(), self.path("ckpt").display().to_string()]);
        a.extend(["--csv".into(), self.path(&format!("agent{id}.csv")).display().to_string()]);
        a.extend(["--weights-out".into(), self.path(&format!("weights{id}.bin")).display().to_string()]);
        a.extend(extra.iter().map(|s| s.to_string()));
        self.start(&format!("agent{id}"), "agent", a)
    }

    /// Wait for every process to exit within `timeout`; panics with their logs otherwise or if
    /// any failed.
    pub fn expect_success(&mut self, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        for p in &mut self.procs {
            let left = deadline.saturating_duration_since(Instant::now());
            match p.wait_timeout(left) {
                Some(s) if s.success() => {}
                Some(s) => panic!("{} exited with {s}:\n{}", p.name, tail(&p.output(), 40)),
                None => panic!("{} still running after {timeout:?}:\n{}", p.name, tail(&p.output(), 40)),
            }
        }
    }

    /// The joint actions the sim applied, in order.
    pub fn joints(&self) -> Vec<usize> {
        read_joints(&self.path("joints.csv"))
    }
}

pub fn read_joints(p: &Path) -> Vec<usize> {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    text.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect()
}

pub fn tail(text: &str, lines: usize) -> String {
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}
