//! Helpers for the multi-process system tests: build and find the node binaries, start them as
//! child processes (killed when dropped), give each test its own ROS domain id and folder.
//!
//! The node binaries live in another package (qvec-nodes), so `CARGO_BIN_EXE_*` does not see
//! them: [`bin`] builds them once with the same cargo and profile as the running test and
//! returns their path in the target folder.

pub use qvec_args::{AgentArgs, ConfigArgs, DdsArgs, Fault, GameSource, MockSimArgs, NodeCommand, RecorderArgs, RepublishArgs, RunArgs, SimArgs, SimBridgeArgs};
pub use qvec_msgs::discovery::DiscoveryRange;
pub use qvec_tools::launch::{NodeProc, NodeSpec, SpawnOptions, DDS_ENV};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The profile folder the running test binary lives in (target/<profile>/deps/<test>).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// The cargo profile these tests were built with (`dev` builds into target/debug): the node
/// binaries and the launch scripts' builds use the same one.
pub fn cargo_profile() -> String {
    match profile_dir().file_name().unwrap().to_string_lossy().as_ref() {
        "debug" => "dev".into(),
        other => other.into(),
    }
}

/// Leaves out of `cmd` the variables `cargo test` sets for a test binary (CARGO_MANIFEST_DIR,
/// CARGO_PKG_*, ...): a cargo build started with them differs from the suite's own build for
/// build scripts that watch them (ring's watches CARGO_MANIFEST_DIR) and rebuilds half the graph.
pub fn outside_cargo_test(cmd: &mut Command) {
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy().to_string();
        let set_by_cargo_test = k == "OUT_DIR"
            || ["CARGO_MANIFEST_", "CARGO_PKG_", "CARGO_CRATE_", "CARGO_BIN_", "CARGO_PRIMARY_PACKAGE", "CARGO_TARGET_TMPDIR"].iter().any(|p| k.starts_with(p));
        if set_by_cargo_test {
            cmd.env_remove(&k);
        }
    }
}

/// The repository root (the tests' own crate lives in its `tests/` folder).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The PYTHONPATH of the project's Python test tools (`launch_scripts/setup_pytools.sh ARGS`:
/// the PyPI MCAP readers, with `--cyclone` Cyclone DDS too), installed on first use.
pub fn pytools(args: &[&str]) -> String {
    let out = Command::new(root().join("launch_scripts/setup_pytools.sh")).args(args).output().expect("run setup_pytools.sh");
    assert!(out.status.success(), "setup_pytools.sh {} failed:\n{}", args.join(" "), String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("setup_pytools.sh printed a path").trim().to_string()
}

/// Path of a node binary (`agent`, `mock_sim`, `recorder`, `sim_bridge_node`, ...), built on
/// first use (launch_scripts/test.sh builds them beforehand).
///
/// The build selects the whole workspace, as `cargo test --workspace` does: cargo unifies
/// features over the selected packages only, so `-p qvec-nodes -p ...` gave regex, syn and their
/// dependents other features and a fresh clone's suite compiled RustDDS, the core and the nodes
/// a second time inside its first system test.
pub fn bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let dir = profile_dir();
    let built = BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--quiet", "--workspace", "--bins"]);
        cmd.args(["--profile", &cargo_profile()]);
        outside_cargo_test(&mut cmd);
        let status = cmd.current_dir(root()).status().map_err(|e| format!("cannot run cargo: {e}"))?;
        if status.success() {
            Ok(())
        } else {
            Err(format!("cargo build --workspace --bins failed: {status}"))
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

/// A child process, SIGKILLed when dropped if still running, output in its log: the
/// launcher's own [`qvec_tools::launch::NodeProc`], so the tests start nodes as `qvec train`
/// does, with the ROS 2 discovery variables cleared (every test runs with the nodes' defaults).
pub type Proc = NodeProc;

/// Start `program` (a path, or a node binary's name) as `name` with its output in `log`.
/// RustDDS logs warnings and errors only, but for its secure discovery, whose info lines say
/// which remote participants it refused and why (the security tests assert them).
pub fn spawn(name: &str, program: &Path, args: &[String], log: &Path, wrapper: &[String]) -> Proc {
    let spec = NodeSpec { name: name.into(), program: program.display().to_string(), args: args.to_vec() };
    let opts = SpawnOptions {
        wrapper: wrapper.to_vec(),
        env_remove: DDS_ENV.iter().map(|s| s.to_string()).collect(),
        env: vec![("RUST_LOG".into(), std::env::var("QVEC_TEST_LOG").unwrap_or_else(|_| "info,rustdds=warn,rustdds::discovery::secure_discovery=info,ros2_client=warn".into()))],
        cores: None,
    };
    NodeProc::spawn(&spec, log, &opts).unwrap_or_else(|e| panic!("cannot start {name}: {e:#}"))
}

/// One run of mock_sim + n agents in a temporary folder.
pub struct Run {
    pub dir: PathBuf,
    pub domain: u16,
    pub run_id: String,
    pub procs: Vec<Proc>,
    /// Processes beside the run's nodes (test peers), killed with the run.
    pub extra: Vec<Proc>,
    /// Prefix of log file names (to keep the logs of a restarted run apart).
    pub log_prefix: String,
    /// A command every node is started under, e.g. `ip netns exec NS` (empty: none).
    pub wrapper: Vec<String>,
    _tmp: Option<tempfile::TempDir>,
}

/// Hyper-parameters for the matrix-game tests: small and fast.
pub const TEST_CONFIG: &str = r#"
seed = 7
method = "nash"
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

/// The in-process runner's weights (every agent) and joint actions after `episodes` training
/// episodes of table1 with [`TEST_CONFIG`]: what a node run of the same must equal bitwise.
pub fn table1_reference(episodes: u64) -> (Vec<Vec<u8>>, Vec<usize>) {
    reference_of("table1", episodes)
}

/// [`table1_reference`] for another preset game.
pub fn reference_of(game: &str, episodes: u64) -> (Vec<Vec<u8>>, Vec<usize>) {
    let cfg = qvec_core::dqn::Config::from_toml_str(TEST_CONFIG).unwrap();
    let game = qvec_core::games::MatrixGame::preset(game).unwrap();
    let mut runner = qvec_core::runner::Runner::new(game, &cfg).unwrap();
    let mut joints = Vec::new();
    for _ in 0..episodes {
        joints.extend(runner.train_episode().unwrap().record.joints);
    }
    (runner.agents.iter().map(|a| a.weights_bytes()).collect(), joints)
}

impl Run {
    pub fn new(domain: u16, run_id: &str) -> Run {
        let tmp = tempfile::Builder::new().prefix(&format!("qvec-{run_id}-")).tempdir().expect("tempdir");
        let dir = tmp.path().to_path_buf();
        let keep = std::env::var("QVEC_TEST_KEEP").is_ok();
        Run { dir, domain, run_id: run_id.into(), procs: Vec::new(), extra: Vec::new(), log_prefix: String::new(), wrapper: Vec::new(), _tmp: if keep { std::mem::forget(tmp); None } else { Some(tmp) } }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn write_config(&self, text: &str) -> PathBuf {
        let p = self.path("config.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    /// The options every node of this run takes: its domain and run id, `peer_timeout_ms`, and
    /// a 30 s start timeout.
    pub fn run_args(&self, peer_timeout_ms: u64) -> RunArgs {
        RunArgs { peer_timeout_ms, start_timeout_ms: 30_000, ..RunArgs::on(self.domain, &self.run_id) }
    }

    /// Start `program` (a binary of the build) with raw arguments: for programs that are not
    /// the run's nodes (test peers), and for the command-line tests' deliberately bad input.
    pub fn start(&mut self, name: &str, program: &str, args: Vec<String>) -> usize {
        let log = self.path(&format!("{}{name}.log", self.log_prefix));
        let p = spawn(name, &bin(program), &args, &log, &self.wrapper);
        self.procs.push(p);
        self.procs.len() - 1
    }

    /// Start one of the run's nodes.
    pub fn start_node(&mut self, name: &str, command: &NodeCommand) -> usize {
        self.start(name, command.program(), command.argv())
    }

    /// The sim options of a run of `episodes`: its joint log and returns in the run folder, no
    /// progress lines.
    pub fn sim_args(&self, episodes: u64, peer_timeout_ms: u64) -> SimArgs {
        SimArgs {
            joint_log: Some(self.path("joints.csv")),
            csv: Some(self.path("returns.csv")),
            progress_every: 0,
            ..SimArgs::new(self.run_args(peer_timeout_ms), episodes)
        }
    }

    /// Start mock_sim with `game` for `episodes`, `edit` applied to its options.
    pub fn start_sim(&mut self, game: &str, episodes: u64, peer_timeout_ms: u64, edit: impl FnOnce(&mut MockSimArgs)) -> usize {
        let mut a = MockSimArgs::new(GameSource::from_arg(game), self.sim_args(episodes, peer_timeout_ms));
        edit(&mut a);
        self.start_node("mock_sim", &NodeCommand::MockSim(a))
    }

    /// Start a recorder of this run writing `out`, `edit` applied to its options. (No sleep for
    /// discovery: a sim started with `wait_for_recorder` holds the run until the recorder has
    /// announced itself and subscribed.)
    pub fn start_recorder(&mut self, name: &str, out: &Path, edit: impl FnOnce(&mut RecorderArgs)) -> usize {
        let dds = DdsArgs { domain_id: Some(self.domain), ..DdsArgs::default() };
        let mut a = RecorderArgs::new(dds, &self.run_id.clone(), out.to_path_buf());
        edit(&mut a);
        self.start_node(name, &NodeCommand::Recorder(a))
    }

    /// Agent `id` with the run's config: checkpoints, CSV and weights in the run folder.
    pub fn agent_args(&self, id: usize, config: &Path, peer_timeout_ms: u64) -> AgentArgs {
        AgentArgs {
            checkpoint_dir: Some(self.path("ckpt")),
            csv: Some(self.path(&format!("agent{id}.csv"))),
            weights_out: Some(self.path(&format!("weights{id}.bin"))),
            ..AgentArgs::new(id, self.run_args(peer_timeout_ms), ConfigArgs::file(config))
        }
    }

    /// Start agent `id` with the run's config, `edit` applied to its options.
    pub fn start_agent(&mut self, id: usize, config: &Path, peer_timeout_ms: u64, edit: impl FnOnce(&mut AgentArgs)) -> usize {
        let mut a = self.agent_args(id, config, peer_timeout_ms);
        edit(&mut a);
        self.start_node(&format!("agent{id}"), &NodeCommand::Agent(a))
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
    // Complete lines only: a killed sim's torn last line is dropped by the sim that resumes.
    text.split_inclusive('\n').filter(|l| l.ends_with('\n')).skip(1).map(|l| l.trim_end().split(',').nth(2).unwrap().parse().unwrap()).collect()
}

pub fn tail(text: &str, lines: usize) -> String {
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}

/// A counter from a node's closing summary line ("...; ignored: 3 other-run, 0 stale, ...;
/// rejected 12 malformed"). Panics if the node printed no summary: a missing line must not read
/// as a zero.
pub fn counter(log: &str, what: &str) -> u64 {
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains(" ignored: ") && l.contains(" malformed"))
        .unwrap_or_else(|| panic!("no closing summary line in the log:\n{}", tail(log, 10)));
    let i = line.find(&format!(" {what}")).unwrap_or_else(|| panic!("no {what:?} counter in {line:?}"));
    line[..i].split_whitespace().last().and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("no number before {what:?} in {line:?}"))
}

/// The node's final error line ("error: ...").
pub fn error_line(log: &str) -> String {
    log.lines().rev().find(|l| l.starts_with("error:")).unwrap_or_else(|| panic!("no error line in the log:\n{}", tail(log, 10))).to_string()
}

/// A packet capture (tcpdump) on one interface, run under `wrapper` (e.g. `ip netns exec NS`):
/// started before the traffic it is meant to see (it waits until tcpdump says it listens), and
/// read back as RTPS submessages once stopped.
pub struct Capture {
    child: std::process::Child,
    pub file: PathBuf,
}

impl Capture {
    pub fn start(wrapper: &[String], iface: &str, file: &Path) -> Capture {
        use std::io::BufRead;
        let mut cmd = Command::new(&wrapper[0]);
        cmd.args(&wrapper[1..]).args(["tcpdump", "-i", iface, "-U", "-s", "0", "-w"]).arg(file).arg("udp");
        let mut child = cmd.stderr(std::process::Stdio::piped()).stdout(std::process::Stdio::null()).spawn().expect("run tcpdump (Debian package tcpdump; setup.sh installs it)");
        // tcpdump says "listening on IFACE" once its capture is open: from then on it sees all.
        let stderr = child.stderr.take().unwrap();
        let mut lines = std::io::BufReader::new(stderr).lines();
        let mut said = Vec::new();
        loop {
            match lines.next() {
                Some(Ok(l)) if l.contains("listening on") => break,
                Some(Ok(l)) => said.push(l),
                _ => panic!("tcpdump ended before it listened on {iface}: {}", said.join("\n")),
            }
        }
        // Keep reading its stderr so that it never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Capture { child, file: file.to_path_buf() }
    }

    /// Stop the capture (SIGTERM: tcpdump writes what it has) and count, among the UDP
    /// payloads that are RTPS messages, the DATA_FRAG submessages of user (not built-in)
    /// writers.
    pub fn stop_and_count_user_data_frags(mut self) -> (usize, usize) {
        // SAFETY: kill(2) on our own child (the wrapper execs tcpdump).
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGTERM);
        }
        let _ = self.child.wait();
        let bytes = std::fs::read(&self.file).unwrap_or_else(|e| panic!("{}: {e}", self.file.display()));
        rtps_user_data_frags(&bytes)
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// In a pcap file (Ethernet link type): (RTPS messages, DATA_FRAG submessages of user
/// writers). RTPS 2.x, 9.4: a 20-byte header ("RTPS", version, vendor, GUID prefix), then
/// submessages of a 4-byte header (id, flags with the endianness in bit 0, length); DATA_FRAG
/// is id 0x16 and its writer's entity id ends with the entity kind, 0x02/0x03 for user writers
/// (0xc2/0xc3 built-in).
pub fn rtps_user_data_frags(pcap: &[u8]) -> (usize, usize) {
    assert!(pcap.len() >= 24, "not a pcap file ({} bytes)", pcap.len());
    let le = match &pcap[..4] {
        [0xd4, 0xc3, 0xb2, 0xa1] | [0x4d, 0x3c, 0xb2, 0xa1] => true,
        [0xa1, 0xb2, 0xc3, 0xd4] | [0xa1, 0xb2, 0x3c, 0x4d] => false,
        m => panic!("not a pcap file (magic {m:02x?})"),
    };
    let u32_at = |b: &[u8], i: usize, le: bool| {
        let w = [b[i], b[i + 1], b[i + 2], b[i + 3]];
        if le { u32::from_le_bytes(w) } else { u32::from_be_bytes(w) }
    };
    let link = u32_at(pcap, 20, le);
    assert_eq!(link, 1, "pcap link type {link}; expected Ethernet");
    let (mut messages, mut frags) = (0, 0);
    let mut pos = 24;
    while pos + 16 <= pcap.len() {
        let incl = u32_at(pcap, pos + 8, le) as usize;
        let pkt = &pcap[pos + 16..(pos + 16 + incl).min(pcap.len())];
        pos += 16 + incl;
        // Ethernet (14), IPv4 (IHL words), UDP (8).
        if pkt.len() < 14 + 20 || pkt[12..14] != [0x08, 0x00] {
            continue;
        }
        let ihl = (pkt[14] & 0x0f) as usize * 4;
        if pkt[14 + 9] != 17 || pkt.len() < 14 + ihl + 8 {
            continue;
        }
        let rtps = &pkt[14 + ihl + 8..];
        if rtps.len() < 20 || &rtps[..4] != b"RTPS" {
            continue;
        }
        messages += 1;
        let mut s = 20;
        while s + 4 <= rtps.len() {
            let (id, flags) = (rtps[s], rtps[s + 1]);
            let w = [rtps[s + 2], rtps[s + 3]];
            let len = if flags & 1 == 1 { u16::from_le_bytes(w) } else { u16::from_be_bytes(w) } as usize;
            // DATA_FRAG: extraFlags(2) octetsToInlineQos(2) readerId(4) writerId(4): the kind at +15.
            if id == 0x16 && s + 4 + 12 <= rtps.len() && matches!(rtps[s + 4 + 11], 0x02 | 0x03) {
                frags += 1;
            }
            if len == 0 {
                break; // the last submessage runs to the end of the message
            }
            s += 4 + len;
        }
    }
    (messages, frags)
}

/// The files of `pathspec` (a file, or a folder with a trailing `/`) as committed at HEAD,
/// written into `into` under their file names: what a test reads of the committed results stays
/// the same while a reproduction beside it rewrites the working tree's.
pub fn committed(pathspec: &str, into: &Path) -> Vec<PathBuf> {
    let git = |args: &[&str]| {
        let o = Command::new("git").arg("-C").arg(root()).args(args).output().expect("run git");
        assert!(o.status.success(), "git {} failed (this test reads the committed results from git): {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
        o.stdout
    };
    let names = git(&["ls-tree", "-z", "--name-only", "HEAD", pathspec]);
    let out: Vec<PathBuf> = names
        .split(|b| *b == 0)
        .filter(|n| !n.is_empty())
        .map(|n| {
            let path = String::from_utf8_lossy(n).to_string();
            let to = into.join(Path::new(&path).file_name().unwrap());
            std::fs::write(&to, git(&["show", &format!("HEAD:{path}")])).unwrap();
            to
        })
        .collect();
    assert!(!out.is_empty(), "nothing committed at HEAD under {pathspec}");
    out
}

/// Wait until `p`'s output (its log) has a line starting with `text`; panics after `timeout`
/// naming the process and showing its output.
pub fn wait_for_line(p: &Proc, text: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    loop {
        let out = p.output();
        if out.lines().any(|l| l.starts_with(text)) {
            return;
        }
        assert!(Instant::now() < deadline, "{} did not print {text:?} within {:.0} s:\n{}", p.name, timeout.as_secs_f64(), out);
        std::thread::sleep(Duration::from_millis(20));
    }
}
