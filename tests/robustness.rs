//! Failure behaviour of the node system: a killed agent stops the others with a message that
//! names it, and a restart from checkpoints continues the run; runs on different domains do not
//! interfere; a peer publishing malformed Q-values is rejected and counted while the run goes
//! on unchanged; SIGTERM shuts every node down cleanly.

use qvec_core::dqn::Config;
use qvec_core::games::MatrixGame;
use qvec_core::runner::Runner;
use qvec_system_tests::{bin, domain, read_joints, tail, Proc, Run, TEST_CONFIG};
use std::time::{Duration, Instant};

fn count(log: &str, what: &str) -> u64 {
    // "...; rejected 12 malformed" / "ignored: 3 other-run"
    log.lines()
        .filter(|l| l.contains("episodes,") || l.contains("steps,"))
        .filter_map(|l| {
            let i = l.find(what)?;
            l[..i].split_whitespace().last()?.parse().ok()
        })
        .last()
        .unwrap_or(0)
}

#[test]
fn killed_agent_stops_the_others_naming_it_and_restart_continues() {
    const EPISODES: u64 = 60;
    let dom = domain(4);
    let mut run = Run::new(dom, "kill");
    let config = run.write_config(TEST_CONFIG);
    let timeout_ms = 2000;
    let sim = run.start_sim("table1", EPISODES, timeout_ms, &["--resend-ms", "500"]);
    let a0 = run.start_agent(0, &config, timeout_ms, &["--checkpoint-every", "5"]);
    let a1 = run.start_agent(1, &config, timeout_ms, &["--checkpoint-every", "5"]);
    // Slow the run down enough to kill it mid-way: wait for the checkpoint of episode 10.
    let ck = run.path("ckpt/agent1-ep000010.ckpt");
    let t0 = Instant::now();
    while !ck.exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no checkpoint after 60 s:\n{}", tail(&run.procs[sim].output(), 20));
        std::thread::sleep(Duration::from_millis(5));
    }
    run.procs[a1].signal(libc::SIGKILL);
    let killed = Instant::now();
    for i in [a0, sim] {
        let st = run.procs[i].wait_timeout(Duration::from_millis(3 * timeout_ms + 3000));
        let out = run.procs[i].output();
        let st = st.unwrap_or_else(|| panic!("{} still running {:?} after the kill:\n{}", run.procs[i].name, killed.elapsed(), tail(&out, 20)));
        assert!(!st.success(), "{} exited successfully after a peer was killed", run.procs[i].name);
        assert!(out.contains("agent 1"), "{}'s error does not name agent 1:\n{}", run.procs[i].name, tail(&out, 10));
    }
    eprintln!("others stopped {:?} after the kill", killed.elapsed());
    let returns = std::fs::read_to_string(run.path("returns.csv")).unwrap();
    let done_before = returns.lines().count() - 1;
    assert!(done_before < EPISODES as usize, "the run finished before the kill");

    // Restart everything from the newest checkpoint both agents have.
    let mut e = 0;
    for k in (1..EPISODES / 5).rev().map(|j| j * 5) {
        if (0..2).all(|i| run.path(&format!("ckpt/agent{i}-ep{k:06}.ckpt")).exists()) {
            e = k;
            break;
        }
    }
    assert!(e >= 10, "no common checkpoint");
    let mut resumed = Run::new(dom, "kill");
    resumed.dir = run.dir.clone();
    resumed.log_prefix = "resumed-".into();
    let start = e.to_string();
    resumed.start_sim("table1", EPISODES, timeout_ms, &["--start-episode", &start]);
    for i in 0..2 {
        let ckpt = run.path(&format!("ckpt/agent{i}-ep{e:06}.ckpt")).display().to_string();
        resumed.start_agent(i, &config, timeout_ms, &["--resume", &ckpt, "--checkpoint-every", "5"]);
    }
    resumed.expect_success(Duration::from_secs(120));
    let returns = std::fs::read_to_string(run.path("returns.csv")).unwrap();
    let last: u64 = returns.lines().last().unwrap().split(',').next().unwrap().parse().unwrap();
    assert_eq!(last, EPISODES - 1, "the resumed run did not reach the last episode");
}

#[test]
fn runs_on_different_domains_do_not_interfere() {
    // Same namespace, same run id, same seed: only the domain separates them.
    let mut a = Run::new(domain(5), "twin");
    let mut b = Run::new(domain(6), "twin");
    for r in [&mut a, &mut b] {
        let config = r.write_config(TEST_CONFIG);
        r.start_sim("table2", 20, 10_000, &[]);
        for i in 0..2 {
            r.start_agent(i, &config, 10_000, &[]);
        }
    }
    a.expect_success(Duration::from_secs(120));
    b.expect_success(Duration::from_secs(120));
    assert_eq!(a.joints(), b.joints(), "twin runs on two domains diverged");
    assert_eq!(a.joints().len(), 200);
    for r in [&a, &b] {
        for p in &r.procs {
            let out = p.output();
            for what in ["duplicate", "stale", "other-run"] {
                assert_eq!(count(&out, what), 0, "{} of domain {} saw {what} messages:\n{}", p.name, r.domain, tail(&out, 5));
            }
        }
    }
}

#[test]
fn malformed_peer_is_rejected_counted_and_the_run_goes_on() {
    const EPISODES: u64 = 20;
    let dom = domain(7);
    let cfg = Config::from_toml_str(TEST_CONFIG).unwrap();
    let mut runner = Runner::new(MatrixGame::preset("table1").unwrap(), &cfg).unwrap();
    let mut joints = Vec::new();
    for _ in 0..EPISODES {
        joints.extend(runner.train_episode().unwrap().joints);
    }

    let mut run = Run::new(dom, "rogue");
    let config = run.write_config(TEST_CONFIG);
    let rogue_log = run.path("rogue.log");
    let _rogue = Proc::spawn(
        "rogue",
        std::path::Path::new(env!("CARGO_BIN_EXE_rogue_peer")),
        &["--domain-id".into(), dom.to_string(), "--run-id".into(), "rogue".into()],
        &rogue_log,
    );
    let _ = bin("agent");
    run.start_sim("table1", EPISODES, 10_000, &[]);
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, &[]);
    }
    run.expect_success(Duration::from_secs(120));
    assert_eq!(read_joints(&run.path("joints.csv")), joints, "the rogue peer changed the run");
    for i in 0..2 {
        let out = run.procs[1 + i].output();
        assert!(count(&out, "malformed") > 0, "agent {i} rejected nothing:\n{}", tail(&out, 5));
        assert!(count(&out, "other-run") > 0, "agent {i} ignored no other-run message:\n{}", tail(&out, 5));
        assert!(out.contains("unknown agent id 7"), "agent {i} did not log the unknown agent id");
        let w = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert!(w == runner.agents[i].weights_bytes(), "agent {i}'s weights differ from the in-process runner's");
    }
}

#[test]
fn sigterm_stops_every_node_cleanly() {
    let dom = domain(8);
    let mut run = Run::new(dom, "term");
    let config = run.write_config(TEST_CONFIG);
    run.start_sim("table1", 100_000, 10_000, &[]);
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, &[]);
    }
    let t0 = Instant::now();
    while !run.path("returns.csv").exists() || std::fs::read_to_string(run.path("returns.csv")).unwrap().lines().count() < 3 {
        assert!(t0.elapsed() < Duration::from_secs(60), "run did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in &run.procs {
        p.signal(libc::SIGTERM);
    }
    run.expect_success(Duration::from_secs(10));
    for i in 0..2 {
        assert!(run.path(&format!("ckpt/agent{i}-last.ckpt")).exists(), "agent {i} wrote no exit checkpoint");
    }
}
