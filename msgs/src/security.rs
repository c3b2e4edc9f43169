//! Which DDS Security keystore and enclave a node uses, by ROS 2's rules, resolved without DDS
//! so that the launcher and every node agree (the nodes check the enclave's files and build
//! their secure participants in `qvec_nodes::security`).
//!
//! ROS 2 (rcl) reads `ROS_SECURITY_ENABLE` (security only when "true"), `ROS_SECURITY_KEYSTORE`
//! (the keystore folder), `ROS_SECURITY_ENCLAVE_OVERRIDE` (the enclave, else `--enclave`, else
//! "/") and `ROS_SECURITY_STRATEGY` (Enforce: refuse to start without the files; Permissive:
//! start unsecured). Ours:
//! - `--keystore DIR` turns security on; else `ROS_SECURITY_KEYSTORE` does, unless
//!   `ROS_SECURITY_ENABLE` is set to something other than "true" (then it is off, as in ROS 2,
//!   with a warning). `ROS_SECURITY_ENABLE=true` without a keystore is an error.
//! - the enclave is `--enclave`, else `ROS_SECURITY_ENCLAVE_OVERRIDE`, else the node role's
//!   ([`default_enclave`]): `/qvec/agent_<i>`, `/qvec/sim`, `/qvec/recorder`, `/qvec/replay`
//!   (what `launch_scripts/keystore.sh` makes).
//! - always Enforce: a node asked to run secured never falls back to an unsecured start (a
//!   `ROS_SECURITY_STRATEGY` other than Enforce is refused, not silently followed).

use std::path::{Path, PathBuf};

pub const ROS_SECURITY_ENABLE_ENV: &str = "ROS_SECURITY_ENABLE";
pub const ROS_SECURITY_KEYSTORE_ENV: &str = "ROS_SECURITY_KEYSTORE";
pub const ROS_SECURITY_ENCLAVE_OVERRIDE_ENV: &str = "ROS_SECURITY_ENCLAVE_OVERRIDE";
pub const ROS_SECURITY_STRATEGY_ENV: &str = "ROS_SECURITY_STRATEGY";

/// The six files DDS Security's built-in plugins read from an enclave (SROS2's names, which
/// RustDDS's `with_ros_default_names` uses).
pub const ENCLAVE_FILES: [&str; 6] =
    ["identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"];

/// A keystore to run secured from, and where that choice came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keystore {
    pub dir: PathBuf,
    /// `--enclave` or `ROS_SECURITY_ENCLAVE_OVERRIDE`; `None`: the node role's enclave.
    pub enclave_override: Option<String>,
    /// "--keystore" or "ROS_SECURITY_KEYSTORE".
    pub source: &'static str,
}

/// A node's enclave: its name and folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Enclave {
    /// e.g. "/qvec/agent_0".
    pub name: String,
    /// `<keystore>/enclaves/qvec/agent_0`.
    pub dir: PathBuf,
}

/// The enclave of a node by its node name: both sims share `/qvec/sim`; every other node has
/// its own (`agent_0` -> `/qvec/agent_0`).
pub fn default_enclave(node_name: &str) -> String {
    match node_name {
        "sim_bridge" | "mock_sim" => "/qvec/sim".into(),
        n => format!("/qvec/{n}"),
    }
}

impl Keystore {
    /// From the command line (`--keystore`, `--enclave`) and the ROS 2 environment (`env`
    /// looks a variable up), with warnings to log. `Ok(None)`: run unsecured.
    pub fn resolve_with(
        cli_keystore: Option<&Path>,
        cli_enclave: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<(Option<Keystore>, Vec<String>), String> {
        let get = |k: &str| env(k).map(|v| v.trim().to_string()).filter(|v| !v.is_empty());
        let mut warnings = Vec::new();
        if let Some(s) = get(ROS_SECURITY_STRATEGY_ENV) {
            if !s.eq_ignore_ascii_case("enforce") {
                return Err(format!(
                    "{ROS_SECURITY_STRATEGY_ENV}={s:?}: qvec-arms only enforces (a node asked to run secured never starts \
                     unsecured); unset it or set Enforce"
                ));
            }
        }
        let enable = get(ROS_SECURITY_ENABLE_ENV);
        let (dir, source) = match (cli_keystore, get(ROS_SECURITY_KEYSTORE_ENV), enable.as_deref()) {
            (Some(d), _, _) => (d.to_path_buf(), "--keystore"),
            (None, Some(k), None | Some("true")) => (PathBuf::from(k), ROS_SECURITY_KEYSTORE_ENV),
            (None, Some(k), Some(e)) => {
                warnings.push(format!(
                    "{ROS_SECURITY_KEYSTORE_ENV}={k:?} is set but {ROS_SECURITY_ENABLE_ENV}={e:?} (not \"true\"): running \
                     without DDS Security, as ROS 2 does"
                ));
                return Ok((None, warnings));
            }
            (None, None, Some("true")) => {
                return Err(format!(
                    "{ROS_SECURITY_ENABLE_ENV}=true but no keystore: set {ROS_SECURITY_KEYSTORE_ENV} or pass --keystore DIR \
                     (a folder made by launch_scripts/keystore.sh)"
                ))
            }
            (None, None, _) => return Ok((None, warnings)),
        };
        let enclave_override = match cli_enclave.map(str::to_string).or_else(|| get(ROS_SECURITY_ENCLAVE_OVERRIDE_ENV)) {
            Some(e) => Some(check_enclave_name(&e)?),
            None => None,
        };
        Ok((Some(Keystore { dir, enclave_override, source }), warnings))
    }

    /// [`Keystore::resolve_with`] over the process environment.
    pub fn resolve_env(cli_keystore: Option<&Path>, cli_enclave: Option<&str>) -> Result<(Option<Keystore>, Vec<String>), String> {
        Self::resolve_with(cli_keystore, cli_enclave, |k| std::env::var(k).ok())
    }

    /// The enclave node `node_name` runs in.
    pub fn enclave(&self, node_name: &str) -> Enclave {
        let name = self.enclave_override.clone().unwrap_or_else(|| default_enclave(node_name));
        let dir = self.dir.join("enclaves").join(name.trim_start_matches('/'));
        Enclave { name, dir }
    }
}

/// An enclave name is an absolute ROS 2 path: "/" and then names of letters, digits and "_".
fn check_enclave_name(e: &str) -> Result<String, String> {
    let ok = e.starts_with('/')
        && e[1..].split('/').all(|part| !part.is_empty() && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
    if ok {
        Ok(e.to_string())
    } else {
        Err(format!("enclave {e:?}: expected an absolute name like /qvec/agent_0 (letters, digits, '_' between slashes)"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn resolve(cli: Option<&str>, enclave: Option<&str>, env: &[(&str, &str)]) -> Result<Option<Keystore>, String> {
        let env: HashMap<String, String> = env.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Keystore::resolve_with(cli.map(Path::new), enclave, |k| env.get(k).cloned()).map(|(k, _)| k)
    }

    #[test]
    fn off_unless_asked() {
        assert_eq!(resolve(None, None, &[]), Ok(None));
        assert_eq!(resolve(None, None, &[(ROS_SECURITY_ENABLE_ENV, "false")]), Ok(None));
        // ROS 2: a keystore without ROS_SECURITY_ENABLE=true is not used.
        assert_eq!(resolve(None, None, &[(ROS_SECURITY_KEYSTORE_ENV, "/k"), (ROS_SECURITY_ENABLE_ENV, "false")]), Ok(None));
    }

    #[test]
    fn keystore_from_the_command_line_or_the_environment() {
        let k = resolve(Some("/ks"), None, &[(ROS_SECURITY_KEYSTORE_ENV, "/other")]).unwrap().unwrap();
        assert_eq!((k.dir.as_path(), k.source), (Path::new("/ks"), "--keystore"));
        let k = resolve(None, None, &[(ROS_SECURITY_KEYSTORE_ENV, "/k"), (ROS_SECURITY_ENABLE_ENV, "true")]).unwrap().unwrap();
        assert_eq!((k.dir.as_path(), k.source), (Path::new("/k"), ROS_SECURITY_KEYSTORE_ENV));
        let k = resolve(None, None, &[(ROS_SECURITY_KEYSTORE_ENV, "/k")]).unwrap().unwrap();
        assert_eq!(k.dir, Path::new("/k"));
    }

    #[test]
    fn enclaves_by_role_or_override() {
        let k = resolve(Some("/ks"), None, &[]).unwrap().unwrap();
        assert_eq!(k.enclave("agent_1"), Enclave { name: "/qvec/agent_1".into(), dir: "/ks/enclaves/qvec/agent_1".into() });
        assert_eq!(k.enclave("sim_bridge").name, "/qvec/sim");
        assert_eq!(k.enclave("mock_sim").dir, Path::new("/ks/enclaves/qvec/sim"));
        let k = resolve(Some("/ks"), None, &[(ROS_SECURITY_ENCLAVE_OVERRIDE_ENV, "/lab/arm_a")]).unwrap().unwrap();
        assert_eq!(k.enclave("agent_0").dir, Path::new("/ks/enclaves/lab/arm_a"));
        let k = resolve(Some("/ks"), Some("/qvec/recorder"), &[(ROS_SECURITY_ENCLAVE_OVERRIDE_ENV, "/lab/x")]).unwrap().unwrap();
        assert_eq!(k.enclave("agent_0").name, "/qvec/recorder");
    }

    #[test]
    fn bad_settings_name_the_value() {
        let e = resolve(None, None, &[(ROS_SECURITY_ENABLE_ENV, "true")]).unwrap_err();
        assert!(e.contains("ROS_SECURITY_ENABLE=true") && e.contains("--keystore"), "{e}");
        let e = resolve(Some("/ks"), None, &[(ROS_SECURITY_STRATEGY_ENV, "Permissive")]).unwrap_err();
        assert!(e.contains("\"Permissive\"") && e.contains("Enforce"), "{e}");
        for bad in ["qvec/agent_0", "/qvec/../x", "/qvec//a", "/", "/a b"] {
            let e = resolve(Some("/ks"), Some(bad), &[]).unwrap_err();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
    }
}
