//! No silent loss on a full disk: a run whose disk fills mid-run stops with an error naming the
//! file it could not write, `qvec train` exits non-zero and says the run failed, the newest
//! checkpoint every agent has still loads, and once there is room again `--resume` finishes
//! the run. The disk is a small tmpfs mounted for the test (root, as CI runs), unmounted
//! whatever happens.

use qvec_system_tests::{bin, domain, root, DDS_ENV};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A tmpfs of `size` mounted on a fresh folder; unmounted (lazily) when dropped.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    fn new(tag: &str, size: &str) -> Tmpfs {
        let dir = tempfile::Builder::new().prefix(&format!("qvec-disk-{tag}-")).tempdir().unwrap();
        let st = Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"]).arg(dir.path()).status().expect("run mount");
        assert!(st.success(), "cannot mount a tmpfs on {} (this test needs root, as CI has)", dir.path().display());
        Tmpfs { dir }
    }
    fn path(&self) -> &Path {
        self.dir.path()
    }
    /// More room, keeping what is there.
    fn grow(&self, size: &str) {
        let st = Command::new("mount").args(["-o", &format!("remount,size={size}")]).arg(self.path()).status().unwrap();
        assert!(st.success(), "cannot remount {}", self.path().display());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.dir.path()).status();
    }
}

fn qvec_train(runs: &Path, bags: &Path, name: &str, episodes: u64, extra: &[&str], dom: u16) -> Output {
    let mut c = Command::new(bin("qvec"));
    c.args(["train", "--mock", "table1", "--name", name, "--episodes", &episodes.to_string(), "--quiet", "--checkpoint-every", "2"]);
    c.args(["--domain-id", &dom.to_string()]).arg("--runs-dir").arg(runs).arg("--bags-dir").arg(bags).args(extra);
    for k in DDS_ENV {
        c.env_remove(k);
    }
    c.output().expect("run qvec train")
}

/// The newest episode whose checkpoint both agents have, loaded as the agents would.
fn newest_checkpoint_loads(run: &Path) -> u64 {
    let ck = run.join("checkpoints");
    let mut eps: Vec<u64> = std::fs::read_dir(&ck)
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().strip_prefix("agent0-ep")?.strip_suffix(".ckpt")?.parse().ok())
        .filter(|e| ck.join(format!("agent1-ep{e:06}.ckpt")).exists())
        .collect();
    eps.sort_unstable();
    let e = *eps.last().expect("no checkpoint both agents have");
    let cfg = qvec_core::Config::from_toml_str(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    let game = qvec_core::games::MatrixGame::preset("table1").unwrap();
    let spec = qvec_core::Environment::spec(&game).clone();
    for i in 0..2 {
        let p = ck.join(format!("agent{i}-ep{e:06}.ckpt"));
        let a = qvec_core::Agent::load_checkpoint(&p, i, &spec, &cfg).unwrap_or_else(|err| panic!("{} does not load: {err}", p.display()));
        assert_eq!(a.counters().episodes, e, "{}", p.display());
    }
    e
}

/// `qvec train` failed because of the full disk: exit 1, the run reported as failed, a node's
/// error naming a file on the disk and why.
fn failed_on_full_disk(o: &Output, disk: &Path) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "qvec train on a full disk: {}\n{err}", o.status);
    assert!(err.contains("failed"), "qvec train did not report the run as failed:\n{err}");
    assert!(err.contains(&disk.display().to_string()), "the error names no file on the full disk {}:\n{err}", disk.display());
    assert!(err.contains("No space left on device"), "the error does not say the disk is full:\n{err}");
}

#[test]
fn a_full_disk_for_the_bag_stops_the_run_with_the_bag_named_and_resume_finishes_it() {
    let disk = Tmpfs::new("bag", "256k");
    let home = tempfile::tempdir().unwrap();
    let runs = home.path().join("runs");
    let dom = domain(54);
    let o = qvec_train(&runs, disk.path(), "fullbag", 400, &[], dom);
    failed_on_full_disk(&o, disk.path());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("fullbag.mcap"), "the error does not name the bag:\n{err}");
    let e = newest_checkpoint_loads(&runs.join("fullbag"));
    assert!(e < 400, "the run finished on a full disk");
    // Room again: the run continues from its checkpoints to the end.
    disk.grow("64m");
    let o = qvec_train(&runs, disk.path(), "fullbag", 400, &["--resume"], dom);
    assert!(o.status.success(), "--resume after the disk was freed failed:\n{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(runs.join("fullbag/returns.csv")).unwrap().lines().count(), 401);
}

#[test]
fn a_full_disk_for_checkpoints_and_logs_stops_the_run_naming_the_file_and_resume_finishes_it() {
    let disk = Tmpfs::new("run", "1m");
    let bags = tempfile::tempdir().unwrap();
    let dom = domain(55);
    let runs: PathBuf = disk.path().join("runs");
    let o = qvec_train(&runs, bags.path(), "fullrun", 400, &["--no-record"], dom);
    failed_on_full_disk(&o, disk.path());
    let e = newest_checkpoint_loads(&runs.join("fullrun"));
    assert!(e < 400, "the run finished on a full disk");
    disk.grow("64m");
    let o = qvec_train(&runs, bags.path(), "fullrun", 400, &["--no-record", "--resume"], dom);
    assert!(o.status.success(), "--resume after the disk was freed failed:\n{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_to_string(runs.join("fullrun/returns.csv")).unwrap().lines().count(), 401);
    let _ = root();
}
