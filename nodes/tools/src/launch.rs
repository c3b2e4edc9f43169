//! Starting and supervising node processes: the one place runs, tests and benchmarks start
//! nodes from. A [`NodeProc`] is one child process with its output in a log file, killed if it
//! is still running when dropped; [`node_args`] builds the typed command lines
//! ([`qvec_args::NodeCommand`]) of a run's nodes from its [`RunManifest`], so that `qvec train`,
//! `qvec eval`, the reproduction, the tests and the benchmark all start them the same way.

use crate::manifest::{RunManifest, Sim};
use anyhow::{Context, Result};
use qvec_args::{AgentArgs, ConfigArgs, DdsArgs, GameSource, MockSimArgs, NodeCommand, RecorderArgs, RunArgs, SimArgs, SimBridgeArgs};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The DDS Security settings every node of a run is started with.
#[derive(Clone, Debug, Default)]
pub struct NodeDds {
    pub keystore: Option<PathBuf>,
    pub enclave: Option<String>,
}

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

/// The repository root, by the rule of [`qvec_scene::root`] ($QVEC_ROOT, then the executable's
/// location, then the current folder).
pub fn repo_root() -> Result<PathBuf> {
    qvec_scene::root::repo_root().map_err(|e| anyhow::anyhow!(e))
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

impl NodeSpec {
    /// One of the run's node binaries, named `name`.
    pub fn node(name: &str, command: &NodeCommand) -> Self {
        Self { name: name.into(), program: command.program().into(), args: command.argv() }
    }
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
    /// The cores the node may run on (None: wherever the kernel schedules it).
    pub cores: Option<Vec<usize>>,
}

/// Which cores a run's node processes may use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Placement {
    /// Wherever the kernel schedules them.
    #[default]
    Shared,
    /// The sim alone on the first core the launcher may use, every other node on the others:
    /// the physics, on every step's critical path, never shares its core with an agent's update
    /// (docs/performance.md, "The use of the cores"). Only for one run at a time on the cores
    /// the launcher may use: two runs placed so would share their sims' core.
    SimApart,
}

impl Placement {
    /// The cores of node `name` ("sim", "agent0", "recorder", ...) under this placement.
    pub fn cores(self, name: &str) -> Result<Option<Vec<usize>>> {
        match self {
            Placement::Shared => Ok(None),
            Placement::SimApart => {
                let allowed = allowed_cores()?;
                anyhow::ensure!(allowed.len() >= 2, "--placement sim-apart needs at least 2 cores, but this process may use only {allowed:?}");
                Ok(Some(if name == "sim" { vec![allowed[0]] } else { allowed[1..].to_vec() }))
            }
        }
    }

    /// [`SpawnOptions`] of node `name`.
    pub fn spawn_options(self, name: &str) -> Result<SpawnOptions> {
        Ok(SpawnOptions { cores: self.cores(name)?, ..SpawnOptions::default() })
    }
}

/// Confines the calling thread (in a child between fork and exec: the process) to `cores`.
/// Builds the set on the stack and makes one system call, so it is async-signal-safe.
pub fn confine_to(cores: &[usize]) -> std::io::Result<()> {
    // SAFETY: the set is a plain bit array on the stack; sched_setaffinity reads it, of the size
    // it is told, and acts on the calling thread only.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cores {
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// The cores this process may run on (its affinity mask: all of the machine's, or what a
/// batch system such as Slurm allotted).
pub fn allowed_cores() -> Result<Vec<usize>> {
    // SAFETY: sched_getaffinity fills the set it is given, of the size it is told.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    anyhow::ensure!(rc == 0, "sched_getaffinity: {}", std::io::Error::last_os_error());
    Ok((0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect())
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
        if let Some(cores) = opts.cores.clone() {
            use std::os::unix::process::CommandExt;
            // SAFETY: between fork and exec the closure only calls `confine_to`, which is
            // async-signal-safe.
            unsafe {
                cmd.pre_exec(move || confine_to(&cores));
            }
        }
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

    /// SIGKILL, and wait for the process to be gone.
    pub fn kill(&mut self) {
        if self.try_status().is_none() {
            let _ = self.child.kill();
            if let Ok(s) = self.child.wait() {
                self.status = Some(s);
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
        self.kill();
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
    /// The last `lines` lines of every node's log, for a failure's message: what each node was
    /// doing when the run ended, without opening the folder (or when it is a test's, gone after).
    pub fn log_tails(&self, lines: usize) -> String {
        let Ok(dir) = std::fs::read_dir(self.dir.join("logs")) else { return String::new() };
        let mut logs: Vec<PathBuf> = dir.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "log")).collect();
        logs.sort();
        let mut out = String::new();
        for p in logs {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            let all: Vec<&str> = text.lines().collect();
            let name = p.file_name().unwrap_or_default().to_string_lossy();
            out += &format!("--- {name}, its last {} of {} lines:\n", lines.min(all.len()), all.len());
            for l in &all[all.len().saturating_sub(lines)..] {
                out += &format!("    {l}\n");
            }
        }
        out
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
    /// DDS Security: the keystore every node joins from (its role's enclave, or the override).
    pub dds: NodeDds,
    /// Open MuJoCo's viewer on the sim's scene (MuJoCo runs).
    pub viewer: bool,
    /// A test's fault for the last agent (never in a real run).
    pub agent_fault: Option<qvec_args::Fault>,
    /// The cores of the node processes.
    pub placement: Placement,
}

/// The run's nodes, in start order: the recorder (when `paths.bag` is set; the sim then waits
/// for it), the sim, one agent per agent. Writes the files the nodes read (config.toml,
/// scene.toml or game.toml) and the manifest into the run folder.
pub fn node_commands(m: &RunManifest, paths: &RunPaths, opts: &NodeOptions) -> Result<Vec<(String, NodeCommand)>> {
    std::fs::create_dir_all(paths.dir.join("logs"))?;
    let config = paths.file("config.toml");
    write(&config, &m.config.to_toml_string())?;
    let manifest = paths.file(crate::manifest::FILE);
    m.write(&manifest)?;
    let discovery = m.discovery.parse().map_err(|e: String| anyhow::anyhow!("run manifest discovery: {e}"))?;
    let dds = DdsArgs { domain_id: Some(m.domain_id), discovery: Some(discovery), keystore: opts.dds.keystore.clone(), enclave: opts.dds.enclave.clone() };
    let run = RunArgs { dds: dds.clone(), namespace: m.namespace.clone(), run_id: m.run_id.clone(), peer_timeout_ms: opts.peer_timeout_ms, ..RunArgs::default() };
    let mut nodes = Vec::new();
    if let Some(bag) = &paths.bag {
        let mut meta = vec![format!("sim={}", m.sim.label()), format!("agents={}", m.agents)];
        meta.extend(m.eval_of.iter().map(|of| format!("eval_of={of}")));
        let r = RecorderArgs {
            namespace: m.namespace.clone(),
            cfg: ConfigArgs::file(&config),
            manifest: Some(manifest),
            meta,
            profile: m.record_profile,
            ..RecorderArgs::new(dds, &m.run_id, bag.clone())
        };
        nodes.push(("recorder".to_string(), NodeCommand::Recorder(r)));
    }
    let sim = SimArgs {
        start_episode: m.start_episode,
        progress_every: 0,
        csv: Some(paths.file("returns.csv")),
        reward_terms_csv: Some(paths.file("reward_terms.csv")),
        tensorboard: Some(paths.file(&format!("{TENSORBOARD_DIR}/sim"))),
        joint_log: Some(paths.file("joints.csv")),
        report: Some(paths.file(SIM_REPORT)),
        wait_for_recorder: paths.bag.is_some(),
        ..SimArgs::new(run.clone(), m.episodes)
    };
    let sim = match &m.sim {
        Sim::Mock { game, game_file, costs, horizon } => {
            let source = match game_file {
                Some(text) => {
                    let p = paths.file("game.toml");
                    write(&p, text)?;
                    GameSource::File(p)
                }
                None => GameSource::Preset(game.clone()),
            };
            let costs = costs.map(|c| format!("{},{}", c[0], c[1]));
            NodeCommand::MockSim(MockSimArgs { costs, horizon: *horizon, ..MockSimArgs::new(source, sim) })
        }
        Sim::Mujoco { scene } => {
            let p = paths.file("scene.toml");
            write(&p, &toml::to_string(scene)?)?;
            NodeCommand::SimBridge(SimBridgeArgs { viewer: opts.viewer, ..SimBridgeArgs::new(Some(p), m.config.seed, sim) })
        }
    };
    nodes.push(("sim".to_string(), sim));
    for i in 0..m.agents {
        let a = AgentArgs {
            csv: Some(paths.file(&format!("agent{i}.csv"))),
            tensorboard: Some(paths.file(&format!("{TENSORBOARD_DIR}/agent{i}"))),
            eval: opts.eval,
            checkpoint_dir: (!opts.eval).then(|| paths.checkpoints()),
            checkpoint_every: opts.checkpoint_every,
            resume: opts.resume.get(i).cloned(),
            fault: opts.agent_fault.filter(|_| i + 1 == m.agents),
            ..AgentArgs::new(i, run.clone(), ConfigArgs::file(&config))
        };
        nodes.push((format!("agent{i}"), NodeCommand::Agent(a)));
    }
    Ok(nodes)
}

/// [`node_commands`] as the specs [`NodeProc::spawn`] starts.
pub fn node_args(m: &RunManifest, paths: &RunPaths, opts: &NodeOptions) -> Result<Vec<NodeSpec>> {
    Ok(node_commands(m, paths, opts)?.iter().map(|(name, c)| NodeSpec::node(name, c)).collect())
}

/// The TensorBoard log folder of a run folder: one subfolder (a TensorBoard run) per node,
/// `sim` (returns, reward terms) and `agentI` (its learning figures).
pub const TENSORBOARD_DIR: &str = "tensorboard";

/// The sim's summary of a run in its run folder ([`qvec_args::SimReport`]).
pub const SIM_REPORT: &str = "sim_report.json";

fn write(p: &Path, text: &str) -> Result<()> {
    std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cores a running process may use, as its /proc status lists them ("0", "1-3", "0,2").
    fn cores_of(pid: i32) -> Vec<usize> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        let list = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap().trim().to_string();
        list.split(',')
            .flat_map(|r| {
                let (a, b) = r.split_once('-').unwrap_or((r, r));
                a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap()
            })
            .collect()
    }

    #[test]
    fn sim_apart_starts_the_sim_alone_on_the_first_core_and_the_others_on_the_rest() {
        let allowed = allowed_cores().unwrap();
        assert_eq!(Placement::Shared.cores("sim").unwrap(), None);
        if allowed.len() < 2 {
            let e = Placement::SimApart.cores("sim").unwrap_err().to_string();
            assert!(e.contains("at least 2 cores"), "{e}");
            return;
        }
        assert_eq!(Placement::SimApart.cores("sim").unwrap(), Some(vec![allowed[0]]));
        assert_eq!(Placement::SimApart.cores("agent1").unwrap(), Some(allowed[1..].to_vec()));
        let dir = tempfile::tempdir().unwrap();
        for (name, want) in [("sim", vec![allowed[0]]), ("agent0", allowed[1..].to_vec())] {
            let spec = NodeSpec { name: name.into(), program: "/bin/sleep".into(), args: vec!["30".into()] };
            let mut p = NodeProc::spawn(&spec, &dir.path().join(format!("{name}.log")), &Placement::SimApart.spawn_options(name).unwrap()).unwrap();
            let got = cores_of(p.pid());
            let _ = p.child.kill();
            let _ = p.child.wait();
            assert_eq!(got, want, "{name}");
        }
    }
}
