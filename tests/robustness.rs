//! Failure behaviour of the node system: a killed agent stops the others with a message that
//! names it, and the run resumed from its newest checkpoints ends bitwise equal to an
//! uninterrupted run; the same after SIGTERM; runs on different domains do not interfere, runs of
//! different ids on one domain ignore each other (and say so); a peer publishing malformed
//! Q-values, or a pinned agent sending bad contents, is rejected and counted while the run goes
//! on unchanged; without the pins, a forger stops the run (the negative control).
//!
//! No wall-clock assertions: every wait is on an event, with a generous timeout that only bounds
//! a hang (the machine may be loaded).

use qvec_system_tests::{bin, counter as count, domain, error_line, read_joints, reference_of, spawn, table1_reference as reference, tail, wait_for_line, Fault, Run, TEST_CONFIG};
use std::time::{Duration, Instant};

/// Bounds a hang, not a speed.
const HANG: Duration = Duration::from_secs(120);

/// Wait until both agents have written the checkpoint of `episode`.
fn wait_checkpoint(run: &Run, episode: u64, sim: usize) {
    let t0 = Instant::now();
    while !(0..2).all(|i| run.path(&format!("ckpt/agent{i}-ep{episode:06}.ckpt")).exists()) {
        assert!(t0.elapsed() < HANG, "no checkpoint of episode {episode}:\n{}", tail(&run.procs[sim].output(), 20));
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Wait until the sim's joint log holds `steps` steps.
fn wait_steps(run: &Run, steps: usize, sim: usize) {
    let t0 = Instant::now();
    while std::fs::read_to_string(run.path("joints.csv")).map(|t| t.lines().count().saturating_sub(1)).unwrap_or(0) < steps {
        assert!(t0.elapsed() < HANG, "the run did not reach step {steps}:\n{}", tail(&run.procs[sim].output(), 20));
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The newest episode both agents have a periodic checkpoint of.
fn newest_common_checkpoint(run: &Run, episodes: u64) -> u64 {
    (1..=episodes / 5)
        .rev()
        .map(|j| j * 5)
        .find(|k| (0..2).all(|i| run.path(&format!("ckpt/agent{i}-ep{k:06}.ckpt")).exists()))
        .expect("no common checkpoint")
}

/// Resume a stopped run from its newest common checkpoint to `episodes`; then the sim's joint
/// log (the stopped part truncated to the checkpoint, then the resumed part) and the agents'
/// final weights must equal the uninterrupted in-process run's.
fn resume_and_compare(run: &Run, config: &std::path::Path, episodes: u64, timeout_ms: u64) {
    let e = newest_common_checkpoint(run, episodes);
    let mut resumed = Run::new(run.domain, &run.run_id);
    resumed.dir = run.dir.clone();
    resumed.log_prefix = "resumed-".into();
    // The resumed sim appends to the same joint log: the stopped part is its first lines.
    let stopped = read_joints(&run.path("joints.csv"));
    resumed.start_sim("table1", episodes, timeout_ms, |s| s.sim.start_episode = e);
    for i in 0..2 {
        let ckpt = run.path(&format!("ckpt/agent{i}-ep{e:06}.ckpt"));
        resumed.start_agent(i, config, timeout_ms, |a| {
            a.resume = Some(ckpt);
            a.checkpoint_every = 5;
        });
    }
    resumed.expect_success(HANG);
    let (weights, joints) = reference(episodes);
    let steps_before = e as usize * 10;
    assert!(stopped.len() >= steps_before, "the stopped run logged {} steps, fewer than its checkpoint's {steps_before}", stopped.len());
    let all = read_joints(&run.path("joints.csv"));
    let mut got: Vec<usize> = stopped[..steps_before].to_vec();
    got.extend(&all[stopped.len()..]);
    assert_eq!(got.len(), joints.len(), "steps of the stopped + resumed run");
    assert!(got == joints, "the stopped and resumed run took other joint actions than an uninterrupted one");
    for (i, w) in weights.iter().enumerate() {
        let got = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert!(got == *w, "agent {i}: weights after resuming from episode {e} differ from an uninterrupted run's");
    }
}

/// The crash matrix: SIGKILL one node (`victim`: 0 the sim, 1 + i agent i) at a step drawn from
/// `seed` (after the checkpoint of episode 10, 15 or 20, plus 0-190 ms): every surviving node
/// stops with an error naming the dead one within the timeout, nothing is left running, and
/// resuming every node from the newest common checkpoint ends bitwise equal to an uninterrupted
/// run.
fn crash_case(victim: usize, seed: u64, dom: u16) {
    const EPISODES: u64 = 60;
    let names = ["the sim", "agent 0", "agent 1"];
    let mut run = Run::new(dom, &format!("kill{victim}-{seed}"));
    let config = run.write_config(TEST_CONFIG);
    let timeout_ms = 2000;
    let sim = run.start_sim("table1", EPISODES, timeout_ms, |s| s.sim.resend_ms = 500);
    run.start_agent(0, &config, timeout_ms, |a| a.checkpoint_every = 5);
    run.start_agent(1, &config, timeout_ms, |a| a.checkpoint_every = 5);
    let at = 10 + 5 * (seed % 3);
    wait_checkpoint(&run, at, sim);
    // Then a few more steps, a number drawn from the seed (0-46), so that the kill falls at
    // another point of an episode each time; an event in the sim's joint log, not a sleep.
    let steps = at as usize * 10 + (seed.wrapping_mul(37) % 47) as usize;
    wait_steps(&run, steps, sim);
    run.procs[victim].signal(libc::SIGKILL);
    for i in (0..3).filter(|&i| i != victim) {
        let st = run.procs[i].wait_timeout(HANG);
        let out = run.procs[i].output();
        let st = st.unwrap_or_else(|| panic!("{} still running after {} was killed:\n{}", run.procs[i].name, names[victim], tail(&out, 20)));
        assert!(!st.success(), "{} exited successfully after {} was killed", run.procs[i].name, names[victim]);
        let line = error_line(&out);
        let named = if victim == 0 { line.contains("sim") } else { line.contains(names[victim]) };
        assert!(named, "{}'s error does not name {}: {line}", run.procs[i].name, names[victim]);
    }
    let done_before = std::fs::read_to_string(run.path("returns.csv")).unwrap().lines().count() - 1;
    assert!(done_before < EPISODES as usize, "the run finished before the kill");
    resume_and_compare(&run, &config, EPISODES, timeout_ms);
}

#[test]
fn killed_agent_stops_the_others_naming_it_and_resume_equals_uninterrupted() {
    for seed in [1, 2] {
        crash_case(2, seed, domain(4));
    }
}

#[test]
fn killed_first_agent_stops_the_others_naming_it_and_resume_equals_uninterrupted() {
    for seed in [3, 4] {
        crash_case(1, seed, domain(39));
    }
}

#[test]
fn killed_sim_stops_the_agents_naming_it_and_resume_equals_uninterrupted() {
    for seed in [5, 6] {
        crash_case(0, seed, domain(40));
    }
}

#[test]
fn sigterm_stops_every_node_cleanly_and_resume_equals_uninterrupted() {
    const EPISODES: u64 = 60;
    let dom = domain(8);
    let mut run = Run::new(dom, "term");
    let config = run.write_config(TEST_CONFIG);
    let sim = run.start_sim("table1", EPISODES, 10_000, |_| {});
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, |a| a.checkpoint_every = 5);
    }
    wait_checkpoint(&run, 10, sim);
    for p in &run.procs {
        p.signal(libc::SIGTERM);
    }
    run.expect_success(HANG);
    let done = std::fs::read_to_string(run.path("returns.csv")).unwrap().lines().count() - 1;
    assert!(done < EPISODES as usize, "the run finished before SIGTERM");
    for i in 0..2 {
        assert!(run.path(&format!("ckpt/agent{i}-last.ckpt")).exists(), "agent {i} wrote no exit checkpoint");
        let out = run.procs[1 + i].output();
        assert!(out.contains("interrupted by signal"), "agent {i} did not report the signal:\n{}", tail(&out, 5));
    }
    resume_and_compare(&run, &config, EPISODES, 10_000);
}

/// Two runs of table2 with different run ids started side by side, each checked against its
/// in-process reference (bitwise) and by the agents' closing counters of other runs' messages.
fn twin_runs(doms: [u16; 2]) -> [Run; 2] {
    let (weights, joints) = reference_of("table2", 20);
    let mut runs = [Run::new(doms[0], "twin-a"), Run::new(doms[1], "twin-b")];
    for r in runs.iter_mut() {
        let config = r.write_config(TEST_CONFIG);
        r.start_sim("table2", 20, 10_000, |_| {});
        for i in 0..2 {
            r.start_agent(i, &config, 10_000, |_| {});
        }
    }
    for r in runs.iter_mut() {
        r.expect_success(HANG);
        assert!(r.joints() == joints, "run {} on domain {} took other joint actions than the in-process runner", r.run_id, r.domain);
        for (i, w) in weights.iter().enumerate() {
            assert!(std::fs::read(r.path(&format!("weights{i}.bin"))).unwrap() == *w, "run {}: agent {i}'s weights differ from the in-process runner's", r.run_id);
        }
    }
    runs
}

#[test]
fn runs_on_different_domains_do_not_interfere() {
    // Different run ids, so that a message of the other run reaching a node would be counted.
    for r in twin_runs([domain(5), domain(6)]) {
        for p in r.procs.iter().filter(|p| p.name.starts_with("agent")) {
            let out = p.output();
            for what in ["duplicate", "stale", "other-run", "foreign", "malformed"] {
                assert_eq!(count(&out, what), 0, "{} of run {} on domain {} saw {what} messages:\n{}", p.name, r.run_id, r.domain, tail(&out, 5));
            }
        }
    }
}

#[test]
fn runs_of_different_ids_on_one_domain_hear_and_ignore_each_other() {
    // The same domain: each run's nodes receive the other's messages, count them as another
    // run's and ignore them; both runs are still bitwise their references.
    for r in twin_runs([domain(56), domain(56)]) {
        for p in &r.procs {
            let out = p.output();
            assert!(count(&out, "other-run") > 0, "{} of run {} heard nothing of the other run:\n{}", p.name, r.run_id, tail(&out, 5));
            assert_eq!(count(&out, "foreign"), 0, "{} of run {}:\n{}", p.name, r.run_id, tail(&out, 5));
        }
    }
}

/// Agent 0 of a table1 run sends, before each of its acting Q-value messages of episode 0, a
/// bad one for the same position from its own (pinned) participant: agent 1 rejects each by its
/// contents and counts it, and the run is bitwise unchanged.
fn malformed_from_a_pinned_agent(fault: Fault, dom: u16) {
    const EPISODES: u64 = 20;
    let (weights, joints) = reference(EPISODES);
    let mut run = Run::new(dom, &format!("fault{dom}"));
    let config = run.write_config(TEST_CONFIG);
    run.start_sim("table1", EPISODES, 10_000, |_| {});
    run.start_agent(0, &config, 10_000, |a| a.fault = Some(fault));
    run.start_agent(1, &config, 10_000, |_| {});
    run.expect_success(HANG);
    assert!(read_joints(&run.path("joints.csv")) == joints, "the bad messages changed the run");
    for (i, w) in weights.iter().enumerate() {
        assert!(std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap() == *w, "agent {i}'s weights differ from the in-process runner's");
    }
    let out = run.procs[2].output();
    // Episode 0 has 10 decisions; each bad message is rejected by content (not as foreign).
    assert_eq!(count(&out, "malformed"), 10, "agent 1 did not reject agent 0's 10 bad messages:\n{}", tail(&out, 5));
    assert_eq!(count(&out, "foreign"), 0, "agent 0's own participant counted as foreign:\n{}", tail(&out, 5));
    assert!(out.contains("rejected Q-values from agent 0"), "agent 1 did not say what it rejected:\n{}", tail(&out, 20));
}

#[test]
fn short_q_values_from_a_pinned_agent_are_rejected_by_content() {
    malformed_from_a_pinned_agent(Fault::ShortActingQ, domain(57));
}

#[test]
fn non_finite_q_values_from_a_pinned_agent_are_rejected_by_content() {
    malformed_from_a_pinned_agent(Fault::NanActingQ, domain(58));
}

/// A 20-episode table1 run on `dom` with `rogue_peer ROGUE_ARGS` on the same domain, started
/// first (it speaks only once it sees the first state, after the START handshake pinned the
/// real nodes); the run must succeed. Returns the run and the in-process reference.
fn run_beside_rogue(dom: u16, run_id: &str, rogue_args: &[&str]) -> (Run, Vec<Vec<u8>>, Vec<usize>) {
    let (weights, joints) = reference(20);
    let mut run = start_beside_rogue(dom, run_id, rogue_args, false);
    run.expect_success(HANG);
    (run, weights, joints)
}

/// The run of [`run_beside_rogue`], started (its nodes with pinning off if `unpinned`).
fn start_beside_rogue(dom: u16, run_id: &str, rogue_args: &[&str], unpinned: bool) -> Run {
    let mut run = Run::new(dom, run_id);
    let config = run.write_config(TEST_CONFIG);
    let mut args: Vec<String> = vec!["--domain-id".into(), dom.to_string(), "--run-id".into(), run_id.into()];
    args.extend(rogue_args.iter().map(|s| s.to_string()));
    // The rogue runs until killed (dropped with the run).
    run.extra.push(spawn("rogue", std::path::Path::new(env!("CARGO_BIN_EXE_rogue_peer")), &args, &run.path("rogue.log"), &[]));
    let _ = bin("agent");
    run.start_sim("table1", 20, 10_000, |s| s.sim.run.unpinned = unpinned);
    // The run lasts 200 steps, a second or two: the rogue must be in it from its start, so
    // the agents start once the rogue has heard the sim (under load its discovery took longer
    // than the whole run, and nothing of it was heard).
    wait_for_line(&run.extra[0], "rogue_peer: heard the sim's START", HANG);
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, |a| a.run.unpinned = unpinned);
    }
    run
}

/// The negative control of the pins: the same forger with pinning off in every node of the run
/// (`RunArgs::unpinned`) is believed: its status saying agent 0 failed stops the run, naming
/// agent 0.
#[test]
fn without_pins_a_second_process_speaking_for_an_agent_stops_the_run() {
    let mut run = start_beside_rogue(domain(59), "unpinned", &["--forge-agent", "0"], true);
    let mut failed = Vec::new();
    for p in run.procs.iter_mut() {
        let st = p.wait_timeout(HANG).unwrap_or_else(|| panic!("{} still runs beside an unpinned forger:\n{}", p.name, tail(&p.output(), 20)));
        if !st.success() {
            failed.push((p.name.clone(), error_line(&p.output())));
        }
    }
    assert!(!failed.is_empty(), "with pinning off the forged agent 0 stopped nothing: the pins are what protects the run");
    assert!(failed.iter().any(|(_, l)| l.contains("agent 0")), "no node's error names the forged agent 0: {failed:?}");
}

/// Without a keystore: a second process speaking for agent 0 with well-formed messages (its
/// acting Q-values and action for every state, and a status saying agent 0 failed) is ignored
/// and counted as foreign by the sim and both agents, and the run is bitwise unchanged.
#[test]
fn a_second_process_speaking_for_an_agent_is_ignored_and_counted() {
    let (run, weights, joints) = run_beside_rogue(domain(35), "forged", &["--forge-agent", "0"]);
    assert_eq!(read_joints(&run.path("joints.csv")), joints, "the forged agent 0 changed the run");
    for (k, p) in run.procs.iter().enumerate() {
        let out = p.output();
        assert!(count(&out, "foreign") > 0, "{} ignored no foreign sample:\n{}", p.name, tail(&out, 5));
        assert!(out.contains("claiming to be agent 0 from participant"), "{} did not name the forged identity:\n{}", p.name, tail(&out, 5));
        if k > 0 {
            let w = std::fs::read(run.path(&format!("weights{}.bin", k - 1))).unwrap();
            assert!(w == weights[k - 1], "agent {}'s weights differ from the in-process run", k - 1);
        }
    }
}

#[test]
fn malformed_peer_is_rejected_counted_and_the_run_goes_on() {
    let (run, weights, joints) = run_beside_rogue(domain(7), "rogue", &[]);
    assert_eq!(read_joints(&run.path("joints.csv")), joints, "the rogue peer changed the run");
    for i in 0..2 {
        let out = run.procs[1 + i].output();
        // The rogue is not a participant of the run: its samples of this run are foreign before
        // their content is looked at (the content checks: the inbox's unit tests, for samples
        // of the run's own participants).
        assert!(count(&out, "foreign") > 0, "agent {i} ignored no foreign sample:\n{}", tail(&out, 5));
        assert!(count(&out, "other-run") > 0, "agent {i} ignored no other-run message:\n{}", tail(&out, 5));
        assert!(out.contains("claiming to be agent 7 from participant"), "agent {i} did not log the unknown agent 7");
        let w = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert!(w == weights[i], "agent {i}'s weights differ from the in-process runner's");
    }
}

#[test]
fn end_of_run_is_clean_every_time() {
    // The end of a run races two topics (the last state, the sim's STOP) and the peers'
    // statuses: 20 short recorded runs back to back must each end with every node exiting 0
    // and a complete bag (the reproduction once needed a retry for this).
    for k in 0..20u16 {
        let mut run = Run::new(domain(23), &format!("end{k}"));
        let cfg = run.write_config(TEST_CONFIG);
        let bag = run.path("run.mcap");
        run.start_recorder("recorder", &bag, |_| {});
        run.start_sim("table1", 3, 10_000, |s| s.sim.wait_for_recorder = true);
        for i in 0..2 {
            run.start_agent(i, &cfg, 10_000, |_| {});
        }
        run.expect_success(HANG);
        for p in &run.procs {
            assert!(!p.output().lines().any(|l| l.starts_with("error:")), "run {k}: {} printed an error:\n{}", p.name, tail(&p.output(), 10));
        }
        let b = qvec_bag::Bag::open(&bag).unwrap_or_else(|e| panic!("run {k}: {e}"));
        assert_eq!(qvec_bag::summary::episodes(&b).unwrap().len(), 3, "run {k}: the bag lacks episodes");
    }
}
