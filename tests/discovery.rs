//! Discovery range: by default nothing of a run leaves the host, and loopback-only
//! discovery holds more participants per domain than RustDDS's upstream 12.
//!
//! - `default_run_sends_nothing_off_host`: a short default run (mock sim, two agents, recorder)
//!   inside a network namespace of the test's own, whose only link besides loopback is a veth
//!   to a second namespace where `dds_listener` has joined the RTPS multicast group and listens
//!   on the domain's ports. With the default (LOCALHOST) the listener receives nothing and the
//!   link's transmit counter stays at 0; the same run with `--discovery subnet` is seen there
//!   (SPDP multicast from the run's address), which proves the listener would have heard it.
//!   Namespaces are named after this process and always removed. Needs root (as CI runs).
//! - `localhost_discovery_holds_more_than_twelve_participants`: 24 participants on one domain,
//!   loopback only, each sees the other 23 (upstream RustDDS lost every pair of ids >= 12).
//! - `cyclone_dds_peer_joins_a_default_run`: Eclipse Cyclone DDS (PyPI `cyclonedds`, its own C
//!   implementation), configured for loopback as docs/nodes.md says, decodes the sim states of a
//!   default run, and the run's nodes receive (and count as another run's) its NodeStatus.

use qvec_nodes::discovery::{Discovery, DiscoveryRange};
use qvec_system_tests::{domain, pytools, read_joints, root, tail, AgentArgs, Capture, DdsArgs, NodeCommand, RecorderArgs, Run, TEST_CONFIG};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Two network namespaces joined by a veth pair: `host` (where the run goes, 10.231.0.1) and
/// `lan` (the listener, 10.231.0.2). Removed on drop, whatever happened.
struct Netns {
    host: String,
    lan: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("cannot run ip {args:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl Netns {
    fn new(tag: &str) -> Netns {
        let id = format!("{}-{}", std::process::id(), tag);
        let ns = Netns { host: format!("qvec-{id}-host"), lan: format!("qvec-{id}-lan") };
        let setup = || -> Result<(), String> {
            ip(&["netns", "add", &ns.host])?;
            ip(&["netns", "add", &ns.lan])?;
            // The veth ends are created inside the namespaces: nothing appears on the host.
            ip(&["link", "add", "lan0", "netns", &ns.host, "type", "veth", "peer", "name", "lan0", "netns", &ns.lan])?;
            for (n, addr) in [(&ns.host, "10.231.0.1/24"), (&ns.lan, "10.231.0.2/24")] {
                // No IPv6: its router and neighbour solicitations would be traffic of the kernel's own.
                for key in ["all", "default", "lo", "lan0"] {
                    let _ = Command::new("ip")
                        .args(["netns", "exec", n, "sysctl", "-q", "-w", &format!("net.ipv6.conf.{key}.disable_ipv6=1")])
                        .status();
                }
                ip(&["-n", n, "addr", "add", addr, "dev", "lan0"])?;
                ip(&["-n", n, "link", "set", "lo", "up"])?;
                ip(&["-n", n, "link", "set", "lan0", "up"])?;
            }
            Ok(())
        };
        if let Err(e) = setup() {
            drop(ns);
            panic!(
                "cannot set up the test's network namespaces ({e}); this test needs root with `ip netns` \
                 (Debian package iproute2), as CI has"
            );
        }
        ns
    }

    /// `ip netns exec NS`, as a command prefix.
    fn exec(ns: &str) -> Vec<String> {
        ["ip", "netns", "exec", ns].iter().map(|s| s.to_string()).collect()
    }

    /// Packets the host namespace has sent out of its link so far.
    fn host_tx_packets(&self) -> u64 {
        let out = Command::new("ip")
            .args(["netns", "exec", &self.host, "cat", "/sys/class/net/lan0/statistics/tx_packets"])
            .output()
            .expect("read tx_packets");
        String::from_utf8_lossy(&out.stdout).trim().parse().expect("tx_packets is a number")
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth, and with it the other end.
        for n in [&self.host, &self.lan] {
            let _ = Command::new("ip").args(["netns", "del", n]).stderr(Stdio::null()).status();
        }
    }
}

/// The listener in the `lan` namespace; `finish` closes its stdin and returns its counts.
struct Listener {
    child: Child,
}

impl Listener {
    fn start(ns: &Netns, dom: u16) -> Listener {
        let mut child = Command::new("ip")
            .args(["netns", "exec", &ns.lan, env!("CARGO_BIN_EXE_dds_listener"), "--iface", "10.231.0.2"])
            .args(["--domain", &dom.to_string(), "--participants", "12"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start dds_listener");
        let mut first = String::new();
        BufReader::new(child.stdout.as_mut().unwrap()).read_line(&mut first).expect("listener output");
        assert_eq!(first.trim(), "listening", "dds_listener did not start");
        Listener { child }
    }

    fn finish(mut self) -> serde_json::Value {
        drop(self.child.stdin.take());
        let mut out = String::new();
        std::io::Read::read_to_string(self.child.stdout.as_mut().unwrap(), &mut out).unwrap();
        let _ = self.child.wait();
        serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("listener printed {out:?}: {e}"))
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A run as train.sh starts it (recorder, mock sim, two agents), inside `ns.host`, every node
/// with the discovery range `discovery` (None: the default).
fn run_in_host(ns: &Netns, dom: u16, run_id: &str, discovery: Option<DiscoveryRange>) -> Run {
    let mut run = Run::new(dom, run_id);
    run.wrapper = Netns::exec(&ns.host);
    let cfg = run.write_config(TEST_CONFIG);
    let dds = DdsArgs { domain_id: Some(dom), discovery, ..DdsArgs::default() };
    run.start_node("recorder", &NodeCommand::Recorder(RecorderArgs::new(dds, run_id, run.path("run.mcap"))));
    run.start_sim("table1", 10, 10_000, |s| {
        s.sim.wait_for_recorder = true;
        s.sim.run.dds.discovery = discovery;
    });
    for i in 0..2 {
        run.start_agent(i, &cfg, 10_000, |a| a.run.dds.discovery = discovery);
    }
    run.expect_success(Duration::from_secs(120));
    // The recorder stops by itself after the sim's STOP.
    run
}

#[test]
fn default_run_sends_nothing_off_host() {
    let ns = Netns::new("disc");
    let dom = domain(30);

    // Default discovery: nothing reaches the listener, nothing leaves through the link.
    let listener = Listener::start(&ns, dom);
    let tx0 = ns.host_tx_packets();
    let run = run_in_host(&ns, dom, "disc-default", None);
    let tx1 = ns.host_tx_packets();
    let heard = listener.finish();
    assert_eq!(heard["total"], 0, "the default run reached the listener on the other side of the link: {heard}");
    assert_eq!(tx1 - tx0, 0, "the default run sent {} packets out of the namespace's link", tx1 - tx0);
    let log = run.procs.iter().find(|p| p.name == "agent0").unwrap().output();
    assert!(log.contains("discovery LOCALHOST"), "agent 0 did not log its discovery range:\n{}", tail(&log, 20));
    let bag = qvec_bag::Bag::open(&run.path("run.mcap")).unwrap();
    let meta = bag.metadata_named(qvec_bag::RUN_METADATA).expect("run metadata");
    assert_eq!(meta.get("discovery").map(String::as_str), Some("LOCALHOST"), "bag metadata: {meta:?}");
    drop(run);

    // The same run with SUBNET is heard: the listener works, and the default is what kept it quiet.
    let listener = Listener::start(&ns, dom);
    let run = run_in_host(&ns, dom, "disc-subnet", Some(DiscoveryRange::Subnet));
    let heard = listener.finish();
    assert!(heard["spdp_multicast"].as_u64().unwrap() > 0, "SUBNET discovery was not heard on the link: {heard}");
    assert!(heard["sources"].as_array().unwrap().iter().any(|s| s == "10.231.0.1"), "{heard}");
    let log = run.procs.iter().find(|p| p.name == "mock_sim").unwrap().output();
    assert!(log.contains("discovery SUBNET"), "{}", tail(&log, 20));
}

#[test]
fn localhost_discovery_holds_more_than_twelve_participants() {
    use ros2_client::dds::rustdds::{policy, Duration as DdsDuration, QosPolicyBuilder, RTPSEntity, TopicKind};
    const N: usize = 24;
    let dom = domain(31);
    let d = Discovery { range: DiscoveryRange::Localhost, source: "test" };
    let qos = QosPolicyBuilder::new().reliability(policy::Reliability::Reliable { max_blocking_time: DdsDuration::from_millis(100) }).build();
    let mut keep = Vec::new();
    for _ in 0..N {
        let dp = qvec_nodes::discovery::participant(&d, dom, None, &[]).expect("participant");
        let topic = dp.create_topic("qvec_discovery_probe".into(), "std_msgs::msg::dds_::String_".into(), &qos, TopicKind::NoKey).unwrap();
        let publisher = dp.create_publisher(&qos).unwrap();
        let writer = publisher.create_datawriter_no_key_cdr::<String>(&topic, None).unwrap();
        keep.push((dp, publisher, writer));
    }
    let ids: Vec<u16> = keep.iter().map(|(dp, _, _)| dp.participant_id()).collect();
    assert!(ids.iter().any(|&i| i >= 13), "participant ids {ids:?}: expected some above upstream's 12 slots");
    // Each participant must see the writers of all the others.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let seen: Vec<usize> = keep
            .iter()
            .map(|(dp, _, _)| {
                let own = dp.guid().prefix;
                dp.discovered_writers()
                    .iter()
                    .filter(|w| w.publication_topic_data.topic_name == "qvec_discovery_probe" && w.publication_topic_data.key.prefix != own)
                    .count()
            })
            .collect();
        if seen.iter().all(|&n| n == N - 1) {
            break;
        }
        if Instant::now() > deadline {
            let missing: Vec<(u16, usize)> = ids.iter().copied().zip(seen).filter(|(_, n)| *n != N - 1).collect();
            panic!("after 60 s, participants (id, writers seen of {}) did not see every other: {missing:?}", N - 1);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = std::io::stdout().flush();
}

#[test]
fn cyclone_dds_peer_joins_a_default_run() {
    let root = root();
    let pypath = pytools(&["--cyclone"]);
    let dom = domain(32);
    let mut run = Run::new(dom, "cyclone32");
    // The peer first (Python and Cyclone take a moment), with the loopback configuration the
    // script documents (it sets CYCLONEDDS_URI itself; ours must not leak in). It waits for what
    // this test asserts: 100 states, every node's status, and the sim's status counting the
    // peer's own status as another run's (the direction Cyclone -> RustDDS).
    let mut peer = Command::new("python3")
        .arg(root.join("launch_scripts/cyclone_peer.py"))
        .args(["--domain-id", &dom.to_string(), "--run-id", "cyclone32", "--seconds", "120", "--want", "100"])
        .args(["--want-nodes", "agent_0,agent_1,mock_sim", "--want-ignored", "mock_sim"])
        .env("PYTHONPATH", &pypath)
        .env_remove("CYCLONEDDS_URI")
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3");
    let cfg = run.write_config(TEST_CONFIG);
    // A run longer than the peer needs: it is stopped (SIGTERM, a clean stop) once the peer has
    // everything, so its length never decides the outcome.
    run.start_sim("table1", 1_000_000, 10_000, |_| {});
    run.start_agent(0, &cfg, 10_000, |_| {});
    run.start_agent(1, &cfg, 10_000, |_| {});
    let mut text = String::new();
    std::io::Read::read_to_string(peer.stdout.as_mut().unwrap(), &mut text).unwrap();
    let status = peer.wait().unwrap();
    for p in &run.procs {
        p.signal(libc::SIGTERM);
    }
    run.expect_success(Duration::from_secs(60));
    assert!(status.success(), "cyclone_peer.py failed: {text}");
    let got: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("peer printed {text:?}: {e}"));
    assert!(got["complete"].as_bool().unwrap(), "the Cyclone DDS peer did not get all it waited for in 120 s: {got}");
    assert!(got["sim_states"].as_u64().unwrap() >= 100, "Cyclone DDS decoded too few sim states: {got}");
    for n in ["agent_0", "agent_1", "mock_sim"] {
        assert!(got["nodes"].as_array().unwrap().iter().any(|x| x == n), "Cyclone DDS never heard {n}: {got}");
    }
    let log = run.procs.iter().find(|p| p.name == "mock_sim").unwrap().output();
    assert!(log.contains("ignoring messages of run \"cyclone-peer\""), "the sim never received the Cyclone peer's status:\n{}", tail(&log, 20));
}

/// Across a link with a 1500-byte MTU (SUBNET discovery; the sim and agent 0 in one namespace,
/// agent 1 in the other), RustDDS sends samples above ~1.35 KB as 256-byte fragments (see the
/// next test for what that did to a reliable stream). The agents send their training Q-values in parts of at most
/// 256 floats (1 KB, one datagram each; the default `agent::TRAINING_MSG_FLOATS` is 1024): this run of 2700
/// updates with batch 256 (4 parts per agent and update) ends cleanly.
#[test]
fn training_exchange_across_a_1500_byte_link_does_not_stall() {
    let frags = across_a_1500_byte_link("mtu", 256, domain(33));
    assert_eq!(frags, 0, "1 KB parts were fragmented on a 1500-byte link");
}

/// The same run with each agent's training Q-values in one ~4 KB message per update, which a
/// 1500-byte link fragments into 256-byte DATAFRAGs: before the vendored RustDDS dropped
/// fragments of samples it already had (`QVEC-PATCHES.md`), every such sample left an assembly
/// buffer behind and the 129th stalled the stream (3 of 3 runs, at update 129).
#[test]
fn fragmented_training_messages_across_a_1500_byte_link_do_not_stall() {
    let frags = across_a_1500_byte_link("frag", 1024, domain(34));
    // 2700 updates x 2 agents x one ~4 KB message each: every one in several fragments.
    assert!(frags >= 2 * 2700, "only {frags} DATA_FRAG submessages crossed the link: the test did not fragment");
}

/// `tag` names the test's namespaces (tests run in parallel). Returns the DATA_FRAG submessages
/// of user writers that crossed the link (captured on the host's end of it).
fn across_a_1500_byte_link(tag: &str, part_floats: usize, dom: u16) -> usize {
    let ns = Netns::new(tag);
    let mut run = Run::new(dom, &format!("mtu{dom}"));
    let config = TEST_CONFIG.replace("batch_size = 16", "batch_size = 256").replace("learning_starts = 50", "learning_starts = 300");
    assert!(config.contains("batch_size = 256") && config.contains("learning_starts = 300"), "TEST_CONFIG changed:\n{config}");
    let cfg = run.write_config(&config);
    let subnet = Some(DiscoveryRange::Subnet);
    let agent = |a: &mut AgentArgs| {
        a.run.dds.discovery = subnet;
        a.training_part_floats = part_floats as u32;
    };
    run.wrapper = Netns::exec(&ns.host);
    let capture = Capture::start(&run.wrapper, "lan0", &run.path("link.pcap"));
    run.start_sim("table1", 300, 10_000, |s| s.sim.run.dds.discovery = subnet);
    run.start_agent(0, &cfg, 10_000, agent);
    run.wrapper = Netns::exec(&ns.lan);
    run.start_agent(1, &cfg, 10_000, agent);
    run.expect_success(Duration::from_secs(240));
    assert_eq!(read_joints(&run.path("joints.csv")).len(), 3000, "the run did not play its 3000 steps");
    let (messages, frags) = capture.stop_and_count_user_data_frags();
    assert!(messages > 1000, "the capture saw only {messages} RTPS messages on the link: it missed the run");
    frags
}
