//! A run across simulated hosts: every node in a Linux network namespace of its own,
//! joined by veth links to a bridge in a further namespace (one LAN, multicast discovery on,
//! `--discovery subnet`); the test's own namespaces only, named after this process and always
//! removed. Needs root with `ip` (iproute2) and `nft` (nftables), as CI has
//! (launch_scripts/setup.sh installs both).
//!
//! - `three_hosts_equal_the_in_process_runner`: the mock sim and the two agents on three hosts
//!   end with weights and joint actions bitwise equal to the in-process runner's.
//! - `two_percent_loss_on_every_link_changes_nothing`: the same run with 2 % of UDP packets
//!   dropped at random as they reach each host (nftables `numgen random`; this kernel has no
//!   `tc netem`): it completes, bitwise equal, and the drop counters show the loss happened.
//! - `a_three_second_link_cut_is_repaired_transparently`: agent 1's link to the bridge goes down
//!   for 3 s in the middle of the run (well inside the 10 s peer timeout): DDS repairs what was
//!   lost once the link is back, and the run ends bitwise equal to the in-process runner.

use qvec_system_tests::{domain, read_joints, table1_reference, DiscoveryRange, Run, TEST_CONFIG};
use std::process::{Command, Stdio};
use std::time::Duration;

fn run_cmd(program: &str, args: &[&str]) -> Result<String, String> {
    let out = Command::new(program).args(args).output().map_err(|e| format!("cannot run {program} {args:?}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).to_string())
    } else {
        Err(format!("{program} {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// `n` host namespaces (10.232.0.1..n on eth0) on a bridge in a switch namespace.
struct Lan {
    switch: String,
    hosts: Vec<String>,
}

impl Lan {
    fn new(tag: &str, n: usize) -> Lan {
        let id = format!("{}-{tag}", std::process::id());
        let lan = Lan { switch: format!("qvec-{id}-sw"), hosts: (0..n).map(|k| format!("qvec-{id}-h{k}")).collect() };
        let setup = || -> Result<(), String> {
            run_cmd("ip", &["netns", "add", &lan.switch])?;
            run_cmd("ip", &["-n", &lan.switch, "link", "add", "br0", "type", "bridge"])?;
            run_cmd("ip", &["-n", &lan.switch, "link", "set", "br0", "up"])?;
            for (k, h) in lan.hosts.iter().enumerate() {
                run_cmd("ip", &["netns", "add", h])?;
                let port = format!("p{k}");
                // Both veth ends are created inside the namespaces: nothing appears on the host.
                run_cmd("ip", &["link", "add", "eth0", "netns", h, "type", "veth", "peer", "name", &port, "netns", &lan.switch])?;
                run_cmd("ip", &["-n", &lan.switch, "link", "set", &port, "master", "br0"])?;
                run_cmd("ip", &["-n", &lan.switch, "link", "set", &port, "up"])?;
                for key in ["all", "default", "lo", "eth0"] {
                    let _ = Command::new("ip")
                        .args(["netns", "exec", h, "sysctl", "-q", "-w", &format!("net.ipv6.conf.{key}.disable_ipv6=1")])
                        .status();
                }
                run_cmd("ip", &["-n", h, "addr", "add", &format!("10.232.0.{}/24", k + 1), "dev", "eth0"])?;
                run_cmd("ip", &["-n", h, "link", "set", "lo", "up"])?;
                run_cmd("ip", &["-n", h, "link", "set", "eth0", "up"])?;
            }
            Ok(())
        };
        if let Err(e) = setup() {
            drop(lan);
            panic!("cannot set up the test's network namespaces ({e}); this test needs root with `ip netns` (Debian package iproute2), as CI has");
        }
        lan
    }

    /// Drop `per_mille` of the UDP packets that reach each host.
    fn drop_udp(&self, per_mille: u32) {
        for h in &self.hosts {
            let nft = |args: &[&str]| {
                let mut a = vec!["netns", "exec", h, "nft"];
                a.extend_from_slice(args);
                run_cmd("ip", &a).unwrap_or_else(|e| panic!("{e}; this test needs nftables (launch_scripts/setup.sh installs it)"))
            };
            nft(&["add", "table", "inet", "qvec_loss"]);
            nft(&["add", "chain", "inet", "qvec_loss", "input", "{ type filter hook input priority 0; }"]);
            nft(&["add", "rule", "inet", "qvec_loss", "input", "meta", "l4proto", "udp", "numgen", "random", "mod", "1000", "<", &per_mille.to_string(), "counter", "drop"]);
        }
    }

    /// Packets dropped so far on every host.
    fn dropped(&self) -> Vec<u64> {
        self.hosts
            .iter()
            .map(|h| {
                let out = run_cmd("ip", &["netns", "exec", h, "nft", "list", "table", "inet", "qvec_loss"]).unwrap_or_default();
                out.split("packets ").nth(1).and_then(|s| s.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap_or(0)
            })
            .collect()
    }

    fn exec(&self, k: usize) -> Vec<String> {
        ["ip", "netns", "exec", &self.hosts[k]].iter().map(|s| s.to_string()).collect()
    }
}

impl Drop for Lan {
    fn drop(&mut self) {
        for n in self.hosts.iter().chain(std::iter::once(&self.switch)) {
            let _ = Command::new("ip").args(["netns", "del", n]).stderr(Stdio::null()).status();
        }
    }
}

const EPISODES: u64 = 30;

/// The sim on host 0, agent i on host i + 1; `during` runs while the nodes do; compared bitwise
/// with the in-process runner.
fn across_three_hosts(lan: &Lan, dom: u16, run_id: &str, during: impl FnOnce(&Run)) {
    let (weights, joints) = table1_reference(EPISODES);
    let mut run = Run::new(dom, run_id);
    let cfg = run.write_config(TEST_CONFIG);
    let subnet = Some(DiscoveryRange::Subnet);
    run.wrapper = lan.exec(0);
    run.start_sim("table1", EPISODES, 10_000, |s| s.sim.run.dds.discovery = subnet);
    for i in 0..2 {
        run.wrapper = lan.exec(i + 1);
        run.start_agent(i, &cfg, 10_000, |a| a.run.dds.discovery = subnet);
    }
    during(&run);
    run.expect_success(Duration::from_secs(240));
    assert_eq!(read_joints(&run.path("joints.csv")), joints, "the joint actions differ from the in-process runner's");
    for (i, w) in weights.iter().enumerate() {
        assert!(std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap() == *w, "agent {i}'s weights differ from the in-process runner's");
    }
}

#[test]
fn three_hosts_equal_the_in_process_runner() {
    let lan = Lan::new("hosts", 3);
    across_three_hosts(&lan, domain(36), "hosts", |_| {});
}

#[test]
fn two_percent_loss_on_every_link_changes_nothing() {
    let lan = Lan::new("loss", 3);
    lan.drop_udp(20);
    across_three_hosts(&lan, domain(37), "loss", |_| {});
    let dropped = lan.dropped();
    eprintln!("UDP packets dropped per host (sim, agent 0, agent 1): {dropped:?}");
    assert!(dropped.iter().all(|&d| d > 0), "no packet was dropped on some host: {dropped:?}");
}

#[test]
fn a_link_cut_for_three_resends_is_repaired_transparently() {
    let lan = Lan::new("cut", 3);
    across_three_hosts(&lan, domain(38), "cut", |run| {
        // Once the run is under way (episode 5 of 30 in the sim's joint log), cut agent 1's link.
        let t0 = std::time::Instant::now();
        let steps = || std::fs::read_to_string(run.path("joints.csv")).map(|t| t.lines().count().saturating_sub(1)).unwrap_or(0);
        while steps() < 50 {
            assert!(t0.elapsed() < Duration::from_secs(120), "the run did not get going");
            std::thread::sleep(Duration::from_millis(20));
        }
        let before = steps();
        // Cut until the sim has resent its stalled state three times (it resends every second
        // without every action): the cut has been seen, whatever the machine's speed.
        let resends = || run.procs[0].output().matches("resending the state").count();
        let resent = resends();
        run_cmd("ip", &["-n", &lan.switch, "link", "set", "p2", "down"]).unwrap();
        while resends() < resent + 3 {
            assert!(t0.elapsed() < Duration::from_secs(240), "the sim never stalled while agent 1 was cut off");
            std::thread::sleep(Duration::from_millis(20));
        }
        let during = steps();
        run_cmd("ip", &["-n", &lan.switch, "link", "set", "p2", "up"]).unwrap();
        // The sim cannot have gone on without agent 1: at most the steps already under way
        // when the link went down (seen: 1 and 2).
        assert!(during <= before + 5, "the run went on while agent 1 was cut off: {before} -> {during} steps");
        eprintln!("link of agent 1 cut at step {before} for three resends; the sim played {} steps meanwhile", during - before);
    });
}
