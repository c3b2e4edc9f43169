//! DDS Security, end to end: keystores made by `launch_scripts/keystore.sh` (the SROS2 layout),
//! nodes started with `--keystore`, and peers that should get nothing.
//!
//! - a secure mock run is bitwise equal to the in-process runner, while a RustDDS peer without a
//!   certificate (the rogue peer, forging agent 0) and a Cyclone DDS participant without one
//!   receive no sample of it and reach no node;
//! - a Cyclone DDS participant with DDS Security (Debian's libddsc, C: tests/cyclone) joins as the
//!   keystore's observer and decodes every sim state from the moment it joined to the last, with
//!   payload protection on; Cyclone participants without a certificate or with one of another
//!   CA decode none, and their refusal is in the nodes' logs (or Cyclone's trace);
//! - a peer with a valid identity but read-only permissions (the keystore's observer) is refused
//!   its publishers, and one that presents permissions signed by its own CA is refused by the
//!   run's nodes: neither changes the run;
//! - a secured `replay republish --fast` into a secured recorder delivers every sample of a bag,
//!   byte for byte;
//! - a node whose enclave is wrong (a certificate of another CA, a document signed by another
//!   permissions CA or altered, a missing file, an unknown enclave) stops at start with an error
//!   naming the file.

use qvec_system_tests::{bin, counter, domain, error_line, pytools, read_joints, root, spawn, table1_reference, tail, Proc, Run, TEST_CONFIG};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const HANG: Duration = Duration::from_secs(180);
/// Long enough (3000 steps) for the peers started beside it to try their worst.
const EPISODES: u64 = 300;

/// A keystore made by launch_scripts/keystore.sh in `dir`.
fn keystore(dir: &Path) -> PathBuf {
    let out = Command::new(root().join("launch_scripts/keystore.sh")).arg(dir).output().expect("run keystore.sh");
    assert!(out.status.success(), "keystore.sh failed:\n{}", String::from_utf8_lossy(&out.stderr));
    dir.to_path_buf()
}

fn enclave(ks: &Path, role: &str) -> PathBuf {
    ks.join("enclaves/qvec").join(role)
}

fn copy_dir(from: &Path, to: &Path) {
    let st = Command::new("cp").arg("-r").arg(from).arg(to).status().unwrap();
    assert!(st.success());
}

/// Sign `xml` with `ks`'s permissions CA into `out` (S/MIME, as keystore.sh signs).
fn sign(ks: &Path, xml: &Path, out: &Path) {
    let st = Command::new("openssl")
        .args(["smime", "-sign", "-text", "-in"])
        .arg(xml)
        .arg("-out")
        .arg(out)
        .arg("-signer")
        .arg(ks.join("public/permissions_ca.cert.pem"))
        .arg("-inkey")
        .arg(ks.join("private/permissions_ca.key.pem"))
        .status()
        .unwrap();
    assert!(st.success());
}

/// The in-process runner's weights and joint actions of the secure run (computed before any
/// peer starts, so that a peer's window is the run's).
type Reference = (Vec<Vec<u8>>, Vec<usize>);

/// The run's nodes (mock sim, two agents) with `--keystore ks`, checked against the in-process
/// runner once they end: bitwise equal weights and joint actions, no foreign sample counted,
/// every node secured from its role's enclave.
fn secure_run(run: &mut Run, ks: &Path, reference: &Reference) {
    secure_run_after_sim(run, ks, reference, |_| {})
}

/// [`secure_run`], calling `after_sim` once the sim is started and before the agents are (the
/// run's states begin only when both agents are ready).
fn secure_run_after_sim(run: &mut Run, ks: &Path, (weights, joints): &Reference, after_sim: impl FnOnce(&Run)) {
    let config = run.write_config(TEST_CONFIG);
    let k = Some(ks.to_path_buf());
    run.start_sim("table1", EPISODES, 10_000, |s| s.sim.run.dds.keystore = k.clone());
    after_sim(run);
    for i in 0..2 {
        run.start_agent(i, &config, 10_000, |a| a.run.dds.keystore = k.clone());
    }
    run.expect_success(HANG);
    assert_eq!(&read_joints(&run.path("joints.csv")), joints, "the secure run's joint actions differ from the in-process runner's");
    for (p, enclave) in run.procs.iter().zip(["/qvec/sim", "/qvec/agent_0", "/qvec/agent_1"]) {
        let out = p.output();
        assert!(out.contains(&format!("DDS Security from enclave {enclave}")), "{} did not run secured from {enclave}:\n{}", p.name, tail(&out, 10));
        assert_eq!(counter(&out, "foreign"), 0, "{} received samples from outside the run:\n{}", p.name, tail(&out, 5));
    }
    for i in 0..2 {
        let w = std::fs::read(run.path(&format!("weights{i}.bin"))).unwrap();
        assert!(w == weights[i], "agent {i}'s weights differ from the in-process runner's");
    }
}

/// A rogue peer (tests/bin/rogue_peer.rs) on the run's domain, until it is stopped
/// ([`states_received`]) or at most 10 minutes.
fn rogue(run: &Run, name: &str, extra: &[&str]) -> Proc {
    let mut args: Vec<String> = vec!["--domain-id".into(), run.domain.to_string(), "--run-id".into(), run.run_id.clone(), "--seconds".into(), "600".into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    spawn(name, Path::new(env!("CARGO_BIN_EXE_rogue_peer")), &args, &run.path(&format!("{name}.log")), &[])
}

/// Stops a rogue peer (SIGTERM, once the run it watched is over) and returns its closing count
/// of the sim states it received.
fn states_received(p: &mut Proc) -> u64 {
    p.signal(libc::SIGTERM);
    let st = p.wait_timeout(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} did not end after SIGTERM", p.name));
    let out = p.output();
    assert!(st.success(), "{} failed:\n{}", p.name, tail(&out, 10));
    let line = out.lines().rev().find(|l| l.starts_with("rogue_peer: received ")).unwrap_or_else(|| panic!("{}: no closing line:\n{}", p.name, tail(&out, 10)));
    line["rogue_peer: received ".len()..].split_whitespace().next().unwrap().parse().unwrap()
}

/// The negative result proves something only if the peers were there: every peer starts after
/// the set-up and the reference run and is stopped after the run, a control peer with the
/// observer's certificate in the same window decodes states, and the Cyclone DDS peer (which
/// cannot have a certificate: PyPI's Cyclone has no security plugins) shows it was discovering
/// throughout by the run's participants it saw announce themselves (SPDP is never protected).
#[test]
fn a_secure_run_is_bitwise_equal_and_peers_without_a_certificate_get_nothing() {
    let mut run = Run::new(domain(42), "secure");
    let ks = keystore(&run.path("ks"));
    let reference = table1_reference(EPISODES);
    let pypath = pytools(&["--cyclone"]);
    // A RustDDS participant without a certificate, forging agent 0 (as in the pinned-writer
    // test without a keystore), one with the observer's certificate (the control), and a
    // Cyclone DDS one reading the run's topics.
    let mut forger = rogue(&run, "rogue", &["--forge-agent", "0"]);
    let k = ks.display().to_string();
    let mut control = rogue(&run, "control", &["--keystore", &k, "--enclave", "/qvec/observer", "--node-name", "observer"]);
    let mut cyclone = Command::new("python3")
        .arg(root().join("launch_scripts/cyclone_peer.py"))
        .args(["--domain-id", &run.domain.to_string(), "--run-id", "secure", "--seconds", "600", "--want", "1000000"])
        .env("PYTHONPATH", &pypath)
        .env_remove("CYCLONEDDS_URI")
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3");
    secure_run(&mut run, &ks, &reference);
    let log = run.procs[0].output();
    assert!(!log.contains("cyclone-peer"), "the Cyclone peer's status reached the secure sim:\n{}", tail(&log, 20));
    assert!(states_received(&mut control) > 0, "the control peer with a certificate decoded no state in the same window:\n{}", tail(&control.output(), 10));
    assert_eq!(states_received(&mut forger), 0, "the peer without a certificate received sim states");
    // SAFETY: kill(2) on our own child.
    unsafe {
        libc::kill(cyclone.id() as i32, libc::SIGTERM);
    }
    let mut text = String::new();
    std::io::Read::read_to_string(cyclone.stdout.as_mut().unwrap(), &mut text).unwrap();
    assert!(cyclone.wait().unwrap().success(), "cyclone_peer.py failed: {text}");
    let got: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("peer printed {text:?}: {e}"));
    assert_eq!(got["sim_states"].as_u64(), Some(0), "Cyclone DDS without a certificate decoded sim states: {got}");
    assert_eq!(got["nodes"].as_array().map(|a| a.len()), Some(0), "Cyclone DDS without a certificate heard node statuses: {got}");
    // The sim, both agents and the two rogue peers announced themselves to it.
    assert!(got["participants_seen"].as_u64().unwrap_or(0) >= 5, "the Cyclone peer saw too few participants to have been there: {got}");
}

/// Until `p`'s output holds `needle` (or [`HANG`] passes: a failure naming what was awaited).
fn wait_for_line(p: &Proc, needle: &str) {
    let deadline = std::time::Instant::now() + HANG;
    while !p.output().contains(needle) {
        assert!(std::time::Instant::now() < deadline, "{} never said {needle:?}:\n{}", p.name, tail(&p.output(), 10));
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The Cyclone DDS C peer (tests/cyclone/build.sh), built once per test binary.
fn cyclone_secure_peer() -> PathBuf {
    static BUILT: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    let built = BUILT.get_or_init(|| {
        let out = Command::new(root().join("tests/cyclone/build.sh")).arg(Path::new(env!("CARGO_TARGET_TMPDIR")).join("cyclone-peer")).output().map_err(|e| format!("cannot run tests/cyclone/build.sh: {e}"))?;
        if !out.status.success() {
            return Err(format!("tests/cyclone/build.sh failed:\n{}", String::from_utf8_lossy(&out.stderr)));
        }
        Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
    });
    built.clone().unwrap_or_else(|e| panic!("{e}"))
}

/// A Cyclone DDS participant on the run's domain (with `enclave`, secured from it), until it is
/// stopped ([`cyclone_report`]); its trace (discovery, handshakes) in NAME.trace.
fn cyclone(run: &Run, name: &str, enclave: Option<&Path>) -> Proc {
    let mut args: Vec<String> = vec!["--domain-id".into(), run.domain.to_string(), "--run-id".into(), run.run_id.clone(), "--seconds".into(), "600".into(), "--want".into(), "100000000".into()];
    args.extend(["--trace".into(), run.path(&format!("{name}.trace")).display().to_string()]);
    if let Some(e) = enclave {
        args.extend(["--enclave".into(), e.display().to_string()]);
    }
    spawn(name, &cyclone_secure_peer(), &args, &run.path(&format!("{name}.log")), &[])
}

/// Stops a Cyclone peer (SIGTERM) and returns its JSON report.
fn cyclone_report(p: &mut Proc) -> serde_json::Value {
    p.signal(libc::SIGTERM);
    let st = p.wait_timeout(Duration::from_secs(60)).unwrap_or_else(|| panic!("{} did not end after SIGTERM", p.name));
    let out = p.output();
    assert!(st.success(), "{} failed:\n{}", p.name, tail(&out, 10));
    let line = out.lines().rev().find(|l| l.starts_with("{\"sim_states\"")).unwrap_or_else(|| panic!("{}: no report:\n{}", p.name, tail(&out, 10)));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{}: report {line:?}: {e}", p.name))
}

/// What ROS 2 with SROS2 on rmw_cyclonedds would be: Cyclone DDS with its own DDS Security
/// plugins, given the keystore's observer enclave, against the project's default keystore and
/// governance (payload protection on). It may join after the first states (its handshakes take
/// a moment and a run waits for no observer), so "every state" is: each one from the first it
/// decoded to the run's last, none missing. Beside it, a Cyclone participant without a
/// certificate gets nothing, and every node logs its refusal of exactly that participant.
#[test]
fn a_secured_cyclone_dds_observer_decodes_every_state_and_cyclone_without_a_certificate_gets_nothing() {
    let mut run = Run::new(domain(29), "cyclone");
    let ks = keystore(&run.path("ks"));
    let governance = std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap();
    assert!(governance.contains("<data_protection_kind>ENCRYPT</data_protection_kind>"), "the default governance does not protect payloads");
    let reference = table1_reference(EPISODES);
    let mut observer = cyclone(&run, "cyclone_observer", Some(&enclave(&ks, "observer")));
    let mut nocert = cyclone(&run, "cyclone_nocert", None);
    // The run starts once the observer's reader is matched to the sim's states: a run waits for
    // no observer, and a fast one could otherwise end within the observer's handshakes.
    secure_run_after_sim(&mut run, &ks, &reference, |_| wait_for_line(&observer, "secure_peer: matched a writer of"));
    let (o, n) = (cyclone_report(&mut observer), cyclone_report(&mut nocert));

    // Every state from the first it decoded to the last (table1: 10 steps, states 0-10).
    let per_episode = 11u64;
    let index = |v: &serde_json::Value| v[0].as_u64().unwrap() * per_episode + v[1].as_u64().unwrap();
    let (first, last) = (index(&o["first"]), index(&o["last"]));
    assert!(o["sim_states"].as_u64().unwrap() > 0, "the secured Cyclone observer decoded no state: {o}");
    assert_eq!(last, EPISODES * per_episode - 1, "the secured Cyclone observer did not get the last state: {o}");
    assert_eq!(o["sim_states"].as_u64(), Some(last - first + 1), "the secured Cyclone observer missed states between its first and last: {o}");
    assert!(first < EPISODES * per_episode / 2, "the secured Cyclone observer joined after half the run: {o}");

    // The one without a certificate decoded nothing, though it was there and discovering all
    // along (it saw the run's three participants announce themselves), and every node refused
    // it for having no identity.
    assert_eq!(n["sim_states"].as_u64(), Some(0), "Cyclone DDS without a certificate decoded sim states: {n}");
    assert!(n["participants_seen"].as_u64().unwrap_or(0) >= 3, "the Cyclone peer without a certificate saw too few participants to have been there: {n}");
    let prefix = n["guid_prefix"].as_str().unwrap();
    for p in &run.procs {
        let out = p.output();
        let refused = out.lines().any(|l| l.contains("Remote participant has incompatible Security, not matching with it. Remote guid: GUID {") && l.contains(prefix));
        assert!(refused, "{} did not log its refusal of Cyclone participant {prefix}, which has no certificate:\n{}", p.name, tail(&out, 20));
    }
}

/// A Cyclone DDS participant with a certificate of another CA, there before a whole secured run
/// starts and until it ends, fails its handshake with every node: whichever side answers a
/// handshake request checks the other's certificate, so each node's refusal is in its own log
/// (it answered) or in Cyclone's trace, naming the node's certificate (Cyclone answered). The
/// run is bitwise the in-process runner's, the peer decodes nothing, and its refused handshakes
/// and unprotected messages are logged once per node, then only counted.
#[test]
fn a_cyclone_dds_participant_of_another_ca_beside_a_secured_run_is_refused_and_changes_nothing() {
    let mut run = Run::new(domain(11), "otherca");
    let ks = keystore(&run.path("ks"));
    let other = keystore(&run.path("other"));
    let reference = table1_reference(EPISODES);
    let mut peer = cyclone(&run, "cyclone_otherca", Some(&enclave(&other, "observer")));
    secure_run(&mut run, &ks, &reference);
    let x = cyclone_report(&mut peer);
    assert_eq!(x["sim_states"].as_u64(), Some(0), "a Cyclone peer of another CA decoded sim states: {x}");
    assert!(x["participants_seen"].as_u64().unwrap_or(0) >= 3, "the Cyclone peer of another CA saw too few of the run's participants to have been there: {x}");
    let prefix = x["guid_prefix"].as_str().unwrap();
    let trace = std::fs::read_to_string(run.path("cyclone_otherca.trace")).unwrap_or_default();
    for (p, enclave) in run.procs.iter().zip(["/qvec/sim", "/qvec/agent_0", "/qvec/agent_1"]) {
        let out = p.output();
        let refusals = out.lines().filter(|l| l.contains("Replying to a handshake request failed") && l.contains("Certificate signature verification failure")).count();
        let by_node = out.lines().any(|l| l.contains("Certificate signature verification failure") && l.contains(prefix));
        let cn = format!("CN={}(", enclave.replace('/', "\\/"));
        let by_cyclone = trace.lines().any(|l| l.contains("Begin handshake reply failed: Certificate not valid") && l.contains(&cn));
        assert!(by_node || by_cyclone, "{} was not refused by the Cyclone peer {prefix} of another CA, nor refused it:\n{}\nCyclone's trace:\n{}", p.name, tail(&out, 20), tail(&trace, 20));
        assert!(refusals <= 1, "{} logged {refusals} refused handshakes of one stranger in full, not once:\n{}", p.name, tail(&out, 20));
        let unprotected = out.lines().filter(|l| l.contains("Received an unprotected message from participant")).count();
        assert!(unprotected <= 1, "{} logged {unprotected} unprotected messages of one stranger in full, not once:\n{}", p.name, tail(&out, 20));
    }
}

/// As fast as it can, secured: the replay starts once the recorder's readers answered it (so
/// their keys are exchanged) and never has more samples unacknowledged on a topic than its
/// history holds, so the slower secured reader loses none.
#[test]
fn a_secured_fast_republish_delivers_every_sample() {
    use qvec_bag::{Bag, BagWriter, WriterOptions};
    use qvec_msgs::{EpisodeControl, QValues, SimState};
    let mut run = Run::new(domain(10), "fastrp");
    let ks = keystore(&run.path("ks"));
    let src = run.path("src.mcap");
    let mut w = BagWriter::create(&src, &WriterOptions::default()).unwrap();
    let t0 = qvec_bag::now_ns();
    let mut k = 0u64;
    for e in 0..100u64 {
        for t in 0..=10u64 {
            k += 2;
            let s = SimState { run_id: "fastrp".into(), episode: e, step: t, observation: vec![t as f32; 12], rewards: vec![1.0, 2.0], done: t == 10, ..Default::default() };
            w.write_message("/qvec/sim_state", &s, t0 + k, t0 + k).unwrap();
            let q = QValues { run_id: "fastrp".into(), episode: e, step: t, n_joint: 4, values: vec![t as f32; 4], ..Default::default() };
            w.write_message("/qvec/q_values", &q, t0 + k + 1, t0 + k + 1).unwrap();
        }
    }
    let stop = EpisodeControl { run_id: "fastrp".into(), command: EpisodeControl::STOP, reason: "finished".into(), ..Default::default() };
    w.write_message("/qvec/episode_control", &stop, t0 + k + 2, t0 + k + 2).unwrap();
    w.finish().unwrap();

    let out = run.path("copy.mcap");
    let k = Some(ks.clone());
    run.start_recorder("recorder", &out, |r| r.dds.keystore = k.clone());
    let dds = qvec_system_tests::DdsArgs { domain_id: Some(run.domain), keystore: Some(ks.clone()), ..Default::default() };
    let args = qvec_system_tests::RepublishArgs { fast: true, subscribers: 1, wait_ms: 120_000, ..qvec_system_tests::RepublishArgs::new(src.clone(), dds) };
    run.start_node("replay", &qvec_system_tests::NodeCommand::Republish(args));
    run.expect_success(HANG);
    for p in &run.procs {
        assert!(p.output().contains("DDS Security from enclave"), "{} ran unsecured", p.name);
    }
    let (orig, copy) = (Bag::open(&src).unwrap(), Bag::open(&out).unwrap_or_else(|e| panic!("{e}")));
    for base in ["sim_state", "q_values", "episode_control"] {
        let x: Vec<&Vec<u8>> = orig.on_topic(base).map(|m| &m.data).collect();
        let y: Vec<&Vec<u8>> = copy.on_topic(base).map(|m| &m.data).collect();
        assert_eq!(x.len(), y.len(), "{base}: {} of {} samples arrived", y.len(), x.len());
        assert!(x == y, "{base}: republished bytes differ");
    }
}

#[test]
fn read_only_permissions_cannot_publish_and_forged_permissions_are_refused() {
    let mut run = Run::new(domain(43), "readonly");
    let ks = keystore(&run.path("ks"));
    let reference = table1_reference(EPISODES);
    // A valid identity with read-only permissions (the observer's), forging agent 0.
    let k = ks.display().to_string();
    let mut reader = rogue(&run, "reader", &["--keystore", &k, "--enclave", "/qvec/observer", "--node-name", "observer", "--forge-agent", "0"]);
    // The same identity with permissions of its own making: agent 1's grants for the observer's
    // subject, signed by another permissions CA that the rogue's enclave trusts.
    let other = keystore(&run.path("other"));
    let forged = run.path("forged");
    std::fs::create_dir_all(forged.join("enclaves/qvec")).unwrap();
    copy_dir(&enclave(&ks, "observer"), &forged.join("enclaves/qvec/observer"));
    let e = enclave(&forged, "observer");
    let xml = std::fs::read_to_string(enclave(&ks, "agent_1").join("permissions.xml")).unwrap().replace("/qvec/agent_1", "/qvec/observer");
    std::fs::write(e.join("permissions.xml"), xml).unwrap();
    sign(&other, &e.join("permissions.xml"), &e.join("permissions.p7s"));
    std::fs::copy(other.join("public/permissions_ca.cert.pem"), e.join("permissions_ca.cert.pem")).unwrap();
    std::fs::copy(other.join("enclaves/governance.p7s"), e.join("governance.p7s")).unwrap();
    let f = forged.display().to_string();
    let mut forger = rogue(&run, "forger", &["--keystore", &f, "--enclave", "/qvec/observer", "--node-name", "observer", "--forge-agent", "1"]);
    secure_run(&mut run, &ks, &reference);

    // The read-only identity may read, and may publish nothing of the run.
    assert!(states_received(&mut reader) > 0, "the observer's identity received no sim state:\n{}", tail(&reader.output(), 10));
    let out = reader.output();
    for t in ["q_values", "agent_action", "node_status"] {
        assert!(out.contains(&format!("denied publisher on /qvec/{t}")), "the read-only identity was allowed to publish {t}:\n{}", tail(&out, 10));
    }
    // The forged permissions pass the forger's own checks (it created its publishers) and no
    // node of the run accepts them: it hears nothing.
    let out = forger.output();
    assert!(!out.contains("denied publisher"), "the forger's own checks refused it (the test would prove nothing):\n{}", tail(&out, 10));
    assert_eq!(states_received(&mut forger), 0, "a participant with forged permissions received sim states");
}

/// Agent 0 started alone from enclave `name` of `ks`: it must fail at once (before any peer
/// is awaited) with an error line containing every one of `expect`.
fn agent_fails_at_start(ks: &Path, name: &str, enclave_arg: Option<&str>, expect: &[&str]) {
    let mut run = Run::new(domain(44), name);
    let config = run.write_config(TEST_CONFIG);
    run.start_agent(0, &config, 10_000, |a| {
        a.run.dds.keystore = Some(ks.to_path_buf());
        a.run.dds.enclave = enclave_arg.map(str::to_string);
    });
    let p = &mut run.procs[0];
    let st = p.wait_timeout(Duration::from_secs(20)).unwrap_or_else(|| panic!("{name}: the agent did not stop at start:\n{}", tail(&p.output(), 10)));
    assert!(!st.success(), "{name}: the agent started from a bad enclave");
    let line = error_line(&p.output());
    for e in expect {
        assert!(line.contains(e), "{name}: the error does not say {e:?}: {line}");
    }
}

#[test]
fn a_bad_enclave_stops_the_node_at_start_naming_the_file() {
    let _ = bin("agent");
    let tmp = tempfile::tempdir().unwrap();
    let ks = keystore(&tmp.path().join("ks"));
    let other = keystore(&tmp.path().join("other"));
    let variant = |name: &str, change: &dyn Fn(&Path)| -> PathBuf {
        let v = tmp.path().join(name);
        copy_dir(&ks, &v);
        change(&enclave(&v, "agent_0"));
        v
    };
    // A certificate (and its key) issued by another keystore's identity CA.
    let v = variant("other-ca", &|e| {
        for f in ["cert.pem", "key.pem"] {
            std::fs::copy(enclave(&other, "agent_0").join(f), e.join(f)).unwrap();
        }
    });
    let cert = enclave(&v, "agent_0").join("cert.pem").display().to_string();
    agent_fails_at_start(&v, "other-ca", None, &[&cert, "not signed by the identity CA"]);
    // Permissions signed by another permissions CA.
    let v = variant("other-permissions-ca", &|e| {
        std::fs::copy(enclave(&other, "agent_0").join("permissions.p7s"), e.join("permissions.p7s")).unwrap();
    });
    let p7s = enclave(&v, "agent_0").join("permissions.p7s").display().to_string();
    agent_fails_at_start(&v, "other-permissions-ca", None, &[&p7s, "not signed by the permissions CA"]);
    // Permissions altered after signing (sim_state to publish as well).
    let v = variant("altered", &|e| {
        let p = e.join("permissions.p7s");
        let text = std::fs::read_to_string(&p).unwrap().replacen("<topic>rt/qvec/q_values</topic>", "<topic>rt/qvec/sim_state</topic>", 1);
        std::fs::write(&p, text).unwrap();
    });
    let p7s = enclave(&v, "agent_0").join("permissions.p7s").display().to_string();
    agent_fails_at_start(&v, "altered", None, &[&p7s, "not signed by the permissions CA"]);
    // A missing key.
    let v = variant("no-key", &|e| std::fs::remove_file(e.join("key.pem")).unwrap());
    let key = enclave(&v, "agent_0").join("key.pem").display().to_string();
    agent_fails_at_start(&v, "no-key", None, &[&key, "cannot read"]);
    // Another enclave's certificate: permissions without a grant for its subject.
    let v = variant("wrong-subject", &|e| {
        for f in ["cert.pem", "key.pem"] {
            std::fs::copy(enclave(&ks, "sim").join(f), e.join(f)).unwrap();
        }
    });
    agent_fails_at_start(&v, "wrong-subject", None, &["permissions.p7s", "no grant for the subject CN=/qvec/sim"]);
    // An enclave the keystore does not have.
    agent_fails_at_start(&ks, "unknown", Some("/qvec/nobody"), &["enclave /qvec/nobody not found"]);
}
