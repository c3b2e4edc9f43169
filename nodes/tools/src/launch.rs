//! Starting and supervising node processes: the one place runs, tests and benchmarks start
//! nodes from. A [`NodeProc`] is one child process with its output in a log file, killed if it
//! is still running when dropped; [`node_args`] builds the command lines of a run's nodes from
//! its [`RunManifest`], so that `qvec train`, `qvec eval`, the reproduction, the tests and the
//! benchmark all start them the same way.

use crate::manifest::{RunManifest, Sim};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The folder of the node binaries: beside the running executable (target/<profile>/), or its
/// parent for a test binary (target/<profile>/deps/).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe.parent().expect("exe dir").to_path_buf();
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir.parent().expect("profile dir").to_path_buf()
    } else {
        dir
    }
}

/// The repository root this build belongs to.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
}

/// The ROS 2 variables that would change how a node finds its peers: cleared for the tests,
/// whose nodes must run with the defaults.
pub const DDS_ENV: [&str; 4] = ["ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS"];

/// How to start one node.
#[derive(Clone, Debug)]
pub struct NodeSpec {
    /// Its name in logs and messages ("sim", "agent0", "recorder").
    pub name: String,
    /// The binary's name in [`bin_dir`], or a path.
    pub program: String,
    pub args: Vec<String>,
}

/// A running (or finished) node process.
pub struct NodeProc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
    status: Option<ExitStatus>,
}

/// Options of [`NodeProc::spawn`].
#[derive(Clone, Debug, Default)]
pub struct SpawnOptions {
    /// A command to run the node under, e.g. `ip netns exec NS`.
    pub wrapper: Vec<String>,
    /// Environment variables to remove (e.g. [`DDS_ENV`]).
    pub env_remove: Vec<String>,
    /// Environment variables to set.
    pub env: Vec<(String, String)>,
}

impl NodeProc {
    /// Start `spec` with stdout and stderr into `log`.
    pub fn spawn(spec: &NodeSpec, log: &Path, opts: &SpawnOptions) -> Result<NodeProc> {
        let program = if spec.program.contains('/') { PathBuf::from(&spec.program) } else { bin_dir().join(&spec.program) };
        anyhow::ensure!(program.exists(), "{} not found: build the nodes first (cargo build --release)", program.display());
        if let Some(d) = log.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        let out = std::fs::File::create(log).with_context(|| format!("cannot create {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = match opts.wrapper.split_first() {
            None => Command::new(&program),
            Some((w, rest)) => {
                let mut c = Command::new(w);
                c.args(rest).arg(&program);
                c
            }
        };
        cmd.args(&spec.args).stdin(Stdio::null()).stdout(out).stderr(err);
        for k in &opts.env_remove {
            cmd.env_remove(k);
        }
        for (k, v) in &opts.env {
            cmd.env(k, v);
        }
        let child = cmd.spawn().with_context(|| format!("cannot start {}", program.display()))?;
        Ok(NodeProc { name: spec.name.clone(), child, log: log.to_path_buf(), status: None })
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// The exit status if the process has ended (without waiting).
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status
    }

    /// The exit status, waiting at most `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_status() {
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Send a signal (SIGTERM: a clean stop with exit checkpoints).
    pub fn signal(&self, sig: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid.
            unsafe {
                libc::kill(self.pid(), sig);
            }
        }
    }

    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The node's last "error: ..." line, if it printed one.
    pub fn error_line(&self) -> Option<String> {
        self.output().lines().rev().find(|l| l.starts_with("error:")).map(str::to_string)
    }
}

impl Drop for NodeProc {
    fn drop(&mut self) {
        if self.try_status().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Where a run's files go: the run folder (CSVs, logs, checkpoints) and its bag.
#[derive(Clone, Debug)]
pub struct RunPaths {
    pub dir: PathBuf,
    pub bag: Option<PathBuf>,
}

impl RunPaths {
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
    pub fn log(&self, node: &str) -> PathBuf {
        self.dir.join("logs").join(format!("{node}.log"))
    }
    pub fn checkpoints(&self) -> PathBuf {
        self.dir.join("checkpoints")
    }
}

/// Options of a run's nodes beyond the manifest.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    pub peer_timeout_ms: u64,
    pub checkpoint_every: u64,
    /// Per agent, the checkpoint to continue from.
    pub resume: Vec<PathBuf>,
    /// Greedy evaluation (no learning).
    pub eval: bool,
    /// DDS Security keystore every node joins from (its role's enclave).
    pub keystore: Option<PathBuf>,
}

/// The command lines of a run's nodes, in start order: the recorder (when `paths.bag` is set;
/// the sim then waits for it), the sim, one agent per agent. Writes the files the nodes read
/// (config.toml, scene.toml or game.toml) into the run folder.
pub fn node_args(m: &RunManifest, paths: &RunPaths, opts: &NodeOptions) -> Result<Vec<NodeSpec>> {
    std::fs::create_dir_all(paths.dir.join("logs"))?;
    let config = paths.file("config.toml");
    std::fs::write(&config, m.config.to_toml_string()).with_context(|| format!("cannot write {}", config.display()))?;
    let manifest = paths.file(crate::manifest::FILE);
    m.write(&manifest)?;
    let common = |v: &mut Vec<String>| {
        v.extend([
            "--domain-id".to_string(),
            m.domain_id.to_string(),
            "--discovery".into(),
            m.discovery.clone(),
            "--namespace".into(),
            m.namespace.clone(),
            "--run-id".into(),
            m.run_id.clone(),
        ]);
        if let Some(k) = &opts.keystore {
            v.extend(["--keystore".into(), k.display().to_string()]);
        }
    };
    let s = |x: &Path| x.display().to_string();
    let mut specs = Vec::new();
    if let Some(bag) = &paths.bag {
        let mut a = Vec::new();
        common(&mut a);
        a.extend(["--output".into(), s(bag), "--config-file".into(), s(&config), "--manifest".into(), s(&manifest)]);
        a.extend(["--meta".into(), format!("sim={}", m.sim.label()), "--meta".into(), format!("agents={}", m.agents)]);
        a.extend(["--profile".into(), m.record_profile.to_string()]);
        if let Some(of) = &m.eval_of {
            a.extend(["--meta".into(), format!("eval_of={of}")]);
        }
        specs.push(NodeSpec { name: "recorder".into(), program: "recorder".into(), args: a });
    }
    let mut a = Vec::new();
    common(&mut a);
    a.extend(["--peer-timeout-ms".into(), opts.peer_timeout_ms.to_string()]);
    a.extend(["--episodes".into(), m.episodes.to_string(), "--start-episode".into(), m.start_episode.to_string()]);
    a.extend(["--progress-every".into(), "0".into(), "--csv".into(), s(&paths.file("returns.csv")), "--joint-log".into(), s(&paths.file("joints.csv"))]);
    if paths.bag.is_some() {
        a.push("--wait-for-recorder".into());
    }
    let program = match &m.sim {
        Sim::Mock { game, game_file, costs, horizon } => {
            match game_file {
                Some(text) => {
                    let p = paths.file("game.toml");
                    std::fs::write(&p, text)?;
                    a.extend(["--game-file".into(), s(&p)]);
                }
                None => a.extend(["--game".into(), game.clone()]),
            }
            if let Some(c) = costs {
                a.extend(["--costs".into(), format!("{},{}", c[0], c[1])]);
            }
            if let Some(h) = horizon {
                a.extend(["--horizon".into(), h.to_string()]);
            }
            "mock_sim"
        }
        Sim::Mujoco { scene } => {
            let p = paths.file("scene.toml");
            std::fs::write(&p, toml::to_string(scene)?)?;
            a.extend(["--scene-config".into(), s(&p), "--seed".into(), m.config.seed.to_string()]);
            "sim_bridge_node"
        }
    };
    specs.push(NodeSpec { name: "sim".into(), program: program.into(), args: a });
    for i in 0..m.agents {
        let mut a = vec!["--agent-id".to_string(), i.to_string(), "--config".into(), s(&config)];
        common(&mut a);
        a.extend(["--peer-timeout-ms".into(), opts.peer_timeout_ms.to_string()]);
        a.extend(["--csv".into(), s(&paths.file(&format!("agent{i}.csv")))]);
        if opts.eval {
            a.push("--eval".into());
        } else {
            a.extend(["--checkpoint-dir".into(), s(&paths.checkpoints()), "--checkpoint-every".into(), opts.checkpoint_every.to_string()]);
        }
        if let Some(r) = opts.resume.get(i) {
            a.extend(["--resume".into(), s(r)]);
        }
        specs.push(NodeSpec { name: format!("agent{i}"), program: "agent".into(), args: a });
    }
    Ok(specs)
}
