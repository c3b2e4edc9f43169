//! Smoke test of `launch_scripts/reproduce.sh`: one cell, one seed, two training
//! episodes on the MuJoCo scene, into a temporary --out; then the same command again must resume,
//! i.e. find the run's result marker and do nothing but rewrite results.md.
//!
//! A two-episode run cannot learn, so the smoke test checks the plumbing (a classified row, the
//! marker, the bag, resuming); the classifier and the success rule are checked on the
//! reproduction's own committed evaluation bags: each must classify, with the rule of its cell,
//! as docs/results/runs/ records, and pass.
//!
//! Uses DDS domains `QVEC_TEST_DOMAIN_BASE` (default 60) + 150 and + 151 (the other system
//! tests use offsets below 150) and run tags unique to this process. A --out other than docs/
//! is a sandbox: the runs and bags go under it, and the test checks that the repository's runs/
//! and bags/ got nothing (removing whatever did).

use qvec_system_tests::{committed, root};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn reproduce(out: &Path, tag: &str, extra: &[&str]) -> (bool, String) {
    let domain = qvec_system_tests::domain(150);
    let mut cmd = Command::new(root().join("launch_scripts/reproduce.sh"));
    qvec_system_tests::outside_cargo_test(&mut cmd);
    let o = cmd
        .args(["--cells", "case1-maximin", "--seeds", "0-0", "--episodes", "2", "--eval-episodes", "2", "--jobs", "1"])
        .args(["--tag", tag, "--domain-base", &domain.to_string(), "--out"])
        .arg(out)
        .args(extra)
        .env_remove("ROS_DOMAIN_ID")
        // The binaries this suite built, not a second (release) build of everything.
        .env("QVEC_PROFILE", qvec_system_tests::cargo_profile())
        .current_dir(root())
        .output()
        .expect("run reproduce.sh");
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    (o.status.success(), text)
}

/// The files of runs of tag `tag` in the repository's runs/ and bags/ (a sandboxed reproduction
/// leaves none).
fn in_repository(tag: &str) -> Vec<PathBuf> {
    let prefix = format!("{tag}-case1-maximin-");
    ["runs", "bags"]
        .iter()
        .flat_map(|dir| std::fs::read_dir(root().join(dir)).into_iter().flatten().flatten())
        .filter(|f| f.file_name().to_string_lossy().starts_with(&prefix))
        .map(|f| f.path())
        .collect()
}

/// Removes whatever runs of tag `.0` left in the repository's runs/ and bags/.
struct Cleanup(String);
impl Drop for Cleanup {
    fn drop(&mut self) {
        for p in in_repository(&self.0) {
            let _ = std::fs::remove_dir_all(&p);
            let _ = std::fs::remove_file(&p);
        }
    }
}

#[test]
fn reproduce_one_cell_then_resume() {
    let tag = format!("smoke{}", std::process::id());
    let _cleanup = Cleanup(tag.clone());
    let out = tempfile::tempdir().unwrap();
    let name = format!("{tag}-case1-maximin-s0-e2");

    let (ok, log) = reproduce(out.path(), &tag, &[]);
    assert!(ok, "reproduce.sh failed:\n{log}");
    assert!(log.contains("1/1 runs done, 0 failed"), "{log}");
    let md = std::fs::read_to_string(out.path().join("results.md")).expect("results.md written");
    let row = md.lines().find(|l| l.starts_with("| case1-maximin |")).unwrap_or_else(|| panic!("no case1-maximin row:\n{md}"));
    let labels = ["no arm", "left", "right", "both", "left then right", "right then left", "both, uneven", "dropped"];
    assert!(labels.iter().any(|l| row.contains(&format!("s0: {l} "))), "no classified behaviour in {row:?}");
    assert!(row.contains("/1 |"), "no success count in {row:?}");
    assert!(md.contains("| case1-max | (-5,-5) | max | no arm | not run |"), "{md}");
    assert!(md.contains("## Hyper-parameters") && md.contains("learning_rate") && md.contains("[weights]"), "{md}");
    assert!(md.contains("## Command") && md.contains("launch_scripts/reproduce.sh --cells case1-maximin"), "{md}");
    let marker = out.path().join("results/runs").join(format!("{name}.json"));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&marker).expect("marker")).unwrap();
    assert!(v["behaviour"].is_string() && v["pass"].is_boolean() && v["returns"].as_array().unwrap().len() == 2, "{v}");
    // Operator agreement: every visited state of the evaluation (2 episodes x 100 steps).
    assert_eq!(v["agreement"]["states"], 200, "{v}");
    assert!(md.contains("## Operator agreement") && md.lines().any(|l| l.starts_with("| case1-maximin | 1 | 200 |")), "{md}");
    assert!(out.path().join("bags").join(format!("{name}-eval.mcap")).exists(), "no evaluation bag");
    assert_eq!(v["source"], format!("bags/{name}-eval.mcap"), "the source is relative to --out");
    assert_eq!(in_repository(&tag), Vec::<PathBuf>::new(), "a reproduction into a scratch --out wrote into the repository");
    let trained = std::fs::metadata(out.path().join("runs").join(&name).join("returns.csv")).unwrap().modified().unwrap();

    // Again: resumes, nothing to run.
    let t = Instant::now();
    let (ok, log) = reproduce(out.path(), &tag, &[]);
    assert!(ok, "second reproduce.sh failed:\n{log}");
    assert!(log.contains("1 runs (1 done before), 0 to go"), "{log}");
    assert!(!log.contains("running:"), "the second call ran something:\n{log}");
    assert_eq!(std::fs::metadata(out.path().join("runs").join(&name).join("returns.csv")).unwrap().modified().unwrap(), trained);
    assert!(std::fs::read_to_string(out.path().join("results.md")).unwrap().contains("| case1-maximin |"));
    eprintln!("second call: {:.1} s", t.elapsed().as_secs_f64());

    // The run made again from scratch in a scratch folder equals it bit for bit; a result that
    // says otherwise than its run is named, with the field.
    let (ok, log) = reproduce(out.path(), &tag, &["--verify-runs", &name]);
    assert!(ok, "--verify-runs failed:\n{log}");
    assert!(log.contains(&format!("{name}: bitwise equal")) && log.contains("every run bitwise equal"), "{log}");
    let text = std::fs::read_to_string(&marker).unwrap();
    let mut forged: serde_json::Value = serde_json::from_str(&text).unwrap();
    forged["max_pot_height_m"] = (forged["max_pot_height_m"].as_f64().unwrap() + 1e-6).into();
    std::fs::write(&marker, serde_json::to_string_pretty(&forged).unwrap()).unwrap();
    let (ok, log) = reproduce(out.path(), &tag, &["--verify-runs", &name]);
    assert!(!ok && log.contains(&format!("{name} DIFFERS: result.max_pot_height_m")), "a forged result was not named:\n{log}");
    std::fs::write(&marker, text).unwrap();
    assert_eq!(in_repository(&tag), Vec::<PathBuf>::new(), "--verify wrote into the repository");

    // Again with another hyper-parameter: the result is not this configuration's, so the run is
    // named, with what differs, and made again.
    let (ok, log) = reproduce(out.path(), &tag, &["--set", "gamma=0.6"]);
    assert!(ok, "third reproduce.sh failed:\n{log}");
    assert!(log.contains(&format!("{name} was made with other settings (config.gamma: 0.5 -> 0.6); it runs again")), "{log}");
    assert!(log.contains("1 runs (0 done before), 1 to go") && log.contains("1/1 runs done, 0 failed"), "{log}");
    assert_ne!(std::fs::metadata(out.path().join("runs").join(&name).join("returns.csv")).unwrap().modified().unwrap(), trained);
    let manifest = std::fs::read_to_string(out.path().join("runs").join(&name).join("run.toml")).unwrap();
    assert!(manifest.contains("gamma = 0.6"), "{manifest}");
    let md = std::fs::read_to_string(out.path().join("results.md")).unwrap();
    assert!(!md.contains("**Outdated**"), "the rerun run is current:\n{md}");
    assert_eq!(in_repository(&tag), Vec::<PathBuf>::new(), "a reproduction into a scratch --out wrote into the repository");
}

/// Ctrl-C of a reproduction with runs still queued: the running run stops (it resumes on the
/// next call), no queued run starts, and the process exits 130 once its slot is idle, leaving no
/// node behind. (It used to wait for the queue forever.)
#[test]
fn ctrl_c_ends_a_reproduction_with_runs_queued() {
    let tag = format!("stop{}", std::process::id());
    let _cleanup = Cleanup(tag.clone());
    let out = tempfile::tempdir().unwrap();
    let domain = qvec_system_tests::domain(151);
    let mut cmd = Command::new(root().join("launch_scripts/reproduce.sh"));
    qvec_system_tests::outside_cargo_test(&mut cmd);
    let mut child = cmd
        .args(["--cells", "case1-maximin", "--seeds", "0-1", "--episodes", "50", "--jobs", "1", "--quiet"])
        .args(["--tag", &tag, "--domain-base", &domain.to_string(), "--out"])
        .arg(out.path())
        .env_remove("ROS_DOMAIN_ID")
        .env("QVEC_PROFILE", qvec_system_tests::cargo_profile())
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run reproduce.sh");
    // Once seed 0 has played an episode (seed 1 is still queued), Ctrl-C.
    let returns = out.path().join("runs").join(format!("{tag}-case1-maximin-s0-e50")).join("returns.csv");
    let playing = || std::fs::read_to_string(&returns).map(|t| t.lines().count() > 1).unwrap_or(false);
    let deadline = Instant::now() + std::time::Duration::from_secs(300);
    while !playing() {
        assert!(Instant::now() < deadline, "seed 0 played no episode within 300 s");
        assert!(child.try_wait().unwrap().is_none(), "reproduce.sh ended before it was interrupted");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SAFETY: kill(2) on our own child (reproduce.sh execs qvec, so this is qvec).
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let deadline = Instant::now() + std::time::Duration::from_secs(120);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("qvec reproduce did not exit within 120 s of SIGINT");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    let mut log = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut log).unwrap();
    assert_eq!(status.code(), Some(130), "{log}");
    assert!(log.contains("interrupted; 0/2 runs done"), "{log}");
    assert!(!out.path().join("runs").join(format!("{tag}-case1-maximin-s1-e50")).exists(), "the queued run started:\n{log}");
}

/// The files of folder `dir` as committed at HEAD, copied out of git into `into` (their names
/// kept): what a reproduction running beside the test adds, rewrites or removes in the working
/// tree is not what this test checks.
/// The committed evaluation bags of docs/results.md (`bags/repro-CELL-sSEED-eEPISODES-eval.mcap`,
/// one per result in docs/results/runs: the paper's cells and the baselines), classified again
/// with the rule of their cell: the class of every episode, the run's class, its expectation and
/// pass (none for a baseline) equal what the reproduction recorded; and one run's operator
/// agreement, computed again, is the recorded one. Bags and results are read as committed at
/// HEAD, so a reproduction running beside the test changes nothing it reads.
#[test]
fn committed_evaluation_bags_classify_as_the_reproduction_recorded() {
    let tmp = tempfile::Builder::new().prefix("qvec-committed-").tempdir().expect("tempdir");
    let (bag_dir, run_dir) = (tmp.path().join("bags"), tmp.path().join("runs"));
    std::fs::create_dir_all(&bag_dir).unwrap();
    std::fs::create_dir_all(&run_dir).unwrap();
    let bags: Vec<PathBuf> = committed("bags/", &bag_dir)
        .into_iter()
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("repro-") && p.to_string_lossy().ends_with("-e150-eval.mcap"))
        .collect();
    let results = committed("docs/results/runs/", &run_dir).iter().filter(|p| p.to_string_lossy().ends_with("-e150.json")).count();
    assert!(results >= 36, "expected at least the 36 results of 6 cells x 6 seeds in docs/results/runs, found {results}");
    assert_eq!(bags.len(), results, "one committed evaluation bag per result in docs/results/runs");
    let qvec = qvec_system_tests::bin("qvec");
    let mut failures = Vec::new();
    let first = bags.iter().min().expect("at least one bag");
    for bag in &bags {
        let file = bag.file_name().unwrap().to_string_lossy().to_string();
        let name = file.trim_end_matches("-eval.mcap");
        // repro-case1-maximin-s3-e150: the cell is between "repro-" and "-s<seed>".
        let cell_name = name.trim_start_matches("repro-").rsplitn(3, '-').nth(2).unwrap().to_string();
        let cell: qvec_tools::experiment::Cell = cell_name.parse().unwrap_or_else(|e| panic!("{file}: {e}"));
        // `qvec classify` computes this; a process start each (libtorch loads in half a second)
        // cost two minutes for 200 bags, so one bag goes through the command and is compared.
        let episodes = qvec_tools::episodes_from_bag(&qvec_bag::Bag::open(bag).unwrap_or_else(|e| panic!("{file}: {e}")))
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        let report = qvec_scene::behaviour::report(&episodes, &qvec_scene::behaviour::Thresholds::default(), Some(cell.spec().expectation(&cell_name)))
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        let got = serde_json::to_value(report).unwrap();
        if bag == first {
            let o = Command::new(&qvec).arg("classify").arg(bag).args(["--expect", &cell_name]).output().expect("run qvec classify");
            assert!(o.status.success(), "qvec classify {file} failed: {}", String::from_utf8_lossy(&o.stderr));
            let mut cli: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{file}: not JSON ({e})"));
            cli.as_object_mut().unwrap().remove("source");
            assert_eq!(cli, got, "{file}: qvec classify printed other than its library computes");
        }
        let marker = run_dir.join(format!("{name}.json"));
        let want: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&marker).unwrap_or_else(|e| panic!("docs/results/runs/{name}.json: {e}"))).unwrap();
        for key in ["behaviour", "per_episode", "share", "dropped_episodes", "expected", "pass"] {
            if got[key] != want[key] {
                failures.push(format!("{file}: {key} = {} now, {} in docs/results/runs/{name}.json", got[key], want[key]));
            }
        }
        let baseline = cell.spec().expected.is_none();
        if baseline != got["pass"].is_null() {
            failures.push(format!("{file}: pass = {} for a {} cell", got["pass"], if baseline { "baseline" } else { "paper" }));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    // The agreement of one committed run, computed again from its bag, is the recorded one.
    let name = first.file_name().unwrap().to_string_lossy().trim_end_matches("-eval.mcap").to_string();
    let want: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join(format!("{name}.json"))).unwrap()).unwrap();
    let o = Command::new(&qvec).arg("agreement").arg(first).output().expect("run qvec agreement");
    assert!(o.status.success(), "qvec agreement {name} failed: {}", String::from_utf8_lossy(&o.stderr));
    let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(got["matched"], want["agreement"]["matched"], "{name}: agreement now vs recorded");
    assert_eq!(got["states"], want["agreement"]["states"], "{name}");
}
