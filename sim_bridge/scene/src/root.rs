//! Where the repository's files are (the scene's MJCF under `assets/`, the run configurations
//! under `nodes/config/`), found by one rule that does not depend on where the build folder sits:
//!
//! 1. `$QVEC_ROOT`, if set (it must hold the marker file, else that is an error);
//! 2. the executable's folder and its ancestors (a build inside the clone: `target/release/qvec`);
//! 3. the current folder and its ancestors (a build elsewhere, `CARGO_TARGET_DIR=/tmp/t`, run
//!    from inside the clone).
//!
//! The first folder holding [`MARKER`] is the root. When none does, the error says what was
//! looked for and where.

use std::path::{Path, PathBuf};

/// The file that marks the repository's root folder.
pub const MARKER: &str = "assets/two_arm_lift.xml";

/// The environment variable that names the root explicitly.
pub const ENV: &str = "QVEC_ROOT";

/// The repository root by the rule above.
pub fn repo_root() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().ok();
    let cwd = std::env::current_dir().ok();
    locate(std::env::var_os(ENV).map(PathBuf::from), exe.as_deref(), cwd.as_deref())
}

/// [`repo_root`] with its inputs given: `explicit` ($QVEC_ROOT), the executable, the current folder.
pub fn locate(explicit: Option<PathBuf>, exe: Option<&Path>, cwd: Option<&Path>) -> Result<PathBuf, String> {
    if let Some(dir) = explicit.filter(|d| !d.as_os_str().is_empty()) {
        return if dir.join(MARKER).is_file() {
            Ok(std::path::absolute(&dir).unwrap_or(dir))
        } else {
            Err(format!("{ENV}={} does not hold {MARKER}; expected the qvec-arms repository's folder", dir.display()))
        };
    }
    let starts: Vec<&Path> = exe.and_then(Path::parent).into_iter().chain(cwd).collect();
    for start in &starts {
        if let Some(root) = start.ancestors().find(|d| d.join(MARKER).is_file()) {
            return Ok(root.canonicalize().unwrap_or_else(|_| root.to_path_buf()));
        }
    }
    Err(format!(
        "cannot find the qvec-arms repository (a folder holding {MARKER}): {ENV} is not set and none of the folders above {} holds it; \
         set {ENV} to the clone's folder",
        starts.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" or ")
    ))
}

/// A path inside the repository root.
pub fn repo_file(rel: &str) -> Result<PathBuf, String> {
    Ok(repo_root()?.join(rel))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_in_order() {
        let clone = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(clone.path().join("assets")).unwrap();
        std::fs::write(clone.path().join(MARKER), "<mujoco/>").unwrap();
        let exe = clone.path().join("target/release/qvec");
        let outside = tempfile::tempdir().unwrap();
        let canon = clone.path().canonicalize().unwrap();
        // The executable's location.
        assert_eq!(locate(None, Some(&exe), Some(outside.path())).unwrap(), canon);
        // A build folder outside the clone, run from a folder inside it.
        let elsewhere = outside.path().join("t/release/qvec");
        assert_eq!(locate(None, Some(&elsewhere), Some(&clone.path().join("docs"))).unwrap(), canon);
        // $QVEC_ROOT wins, and a wrong one is an error naming it.
        let e = locate(Some(outside.path().to_path_buf()), Some(&exe), None).unwrap_err();
        assert!(e.contains("QVEC_ROOT=") && e.contains(MARKER), "{e}");
        // Nothing found: the error says what was looked for and where.
        let e = locate(None, Some(&elsewhere), Some(outside.path())).unwrap_err();
        assert!(e.contains(MARKER) && e.contains(&outside.path().display().to_string()), "{e}");
    }
}
