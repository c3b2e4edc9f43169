//! The discovery range of a run's DDS participants by ROS 2's rules (`ROS_AUTOMATIC_DISCOVERY_RANGE`,
//! `ROS_STATIC_PEERS`, `ROS_LOCALHOST_ONLY`), resolved without DDS so that the launcher and
//! every node agree; the nodes build their participants from it (`qvec_nodes::discovery`,
//! which documents what each range does to RustDDS).

use std::fmt;
use std::str::FromStr;

pub const ROS_AUTOMATIC_DISCOVERY_RANGE_ENV: &str = "ROS_AUTOMATIC_DISCOVERY_RANGE";
pub const ROS_LOCALHOST_ONLY_ENV: &str = "ROS_LOCALHOST_ONLY";
pub const ROS_STATIC_PEERS_ENV: &str = "ROS_STATIC_PEERS";
/// The environment variable ROS 2 takes the domain id from.
pub const ROS_DOMAIN_ID_ENV: &str = "ROS_DOMAIN_ID";
/// The largest domain id: RTPS's port mapping (7400 + 250 * domain plus the participants' ports)
/// must fit a u16 port.
pub const MAX_DOMAIN_ID: u16 = 232;

/// `cli` (`--domain-id`) if given, else `ROS_DOMAIN_ID` (read through `env`; empty counts as
/// unset), else 0; checked to be at most [`MAX_DOMAIN_ID`].
pub fn resolve_domain_id_with(cli: Option<u16>, env: impl Fn(&str) -> Option<String>) -> Result<u16, String> {
    let d = match cli {
        Some(d) => d,
        None => match env(ROS_DOMAIN_ID_ENV).filter(|v| !v.trim().is_empty()) {
            Some(v) => v
                .trim()
                .parse()
                .map_err(|_| format!("{ROS_DOMAIN_ID_ENV}={v:?} is not a domain id; expected an integer 0..={MAX_DOMAIN_ID}"))?,
            None => 0,
        },
    };
    if d > MAX_DOMAIN_ID {
        let from = if cli.is_some() { "--domain-id" } else { ROS_DOMAIN_ID_ENV };
        return Err(format!("domain id {d} (from {from}) out of range; expected 0..={MAX_DOMAIN_ID} (RTPS port mapping)"));
    }
    Ok(d)
}

/// [`resolve_domain_id_with`] on this process's environment.
pub fn resolve_domain_id(cli: Option<u16>) -> Result<u16, String> {
    resolve_domain_id_with(cli, |k| std::env::var(k).ok())
}

/// How far a participant looks for peers (ROS 2's `ROS_AUTOMATIC_DISCOVERY_RANGE`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DiscoveryRange {
    /// Only this host, over loopback (our default).
    Localhost,
    /// Every interface, as DDS normally does (multicast on the subnet).
    Subnet,
    /// No discovery at all.
    Off,
    /// The DDS implementation's own settings (for RustDDS the same as SUBNET).
    SystemDefault,
}

impl DiscoveryRange {
    pub const ALL: [DiscoveryRange; 4] = [Self::Localhost, Self::Subnet, Self::Off, Self::SystemDefault];

    /// The name ROS 2 uses in `ROS_AUTOMATIC_DISCOVERY_RANGE`.
    pub fn ros_name(self) -> &'static str {
        match self {
            Self::Localhost => "LOCALHOST",
            Self::Subnet => "SUBNET",
            Self::Off => "OFF",
            Self::SystemDefault => "SYSTEM_DEFAULT",
        }
    }

    /// The lower-case name the launch scripts and `--discovery` use.
    pub fn cli_name(self) -> &'static str {
        match self {
            Self::Localhost => "localhost",
            Self::Subnet => "subnet",
            Self::Off => "off",
            Self::SystemDefault => "system_default",
        }
    }
}

impl fmt::Display for DiscoveryRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.ros_name())
    }
}

/// Written as the command line spells it (`--discovery localhost`).
impl serde::Serialize for DiscoveryRange {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.cli_name())
    }
}

impl FromStr for DiscoveryRange {
    type Err = String;
    /// Either spelling, any case: `localhost`, `LOCALHOST`, `system_default`, `system-default`.
    fn from_str(s: &str) -> Result<Self, String> {
        let norm = s.trim().to_ascii_uppercase().replace('-', "_");
        Self::ALL.into_iter().find(|r| r.ros_name() == norm).ok_or_else(|| {
            format!("discovery range {s:?} is not one of localhost, subnet, off, system_default (ROS 2's LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT)")
        })
    }
}

/// A resolved discovery setting and where it came from (for the start-up log line).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Discovery {
    pub range: DiscoveryRange,
    /// "--discovery", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY=1" or "default".
    pub source: &'static str,
}

impl Default for Discovery {
    fn default() -> Self {
        Discovery { range: DiscoveryRange::Localhost, source: "default" }
    }
}

impl Discovery {
    /// `cli` if given, else the ROS 2 environment variables (read through `env`), else
    /// LOCALHOST; with the warnings rcl would print (a losing variable, ignored static peers).
    pub fn resolve_with(cli: Option<DiscoveryRange>, env: impl Fn(&str) -> Option<String>) -> Result<(Self, Vec<String>), String> {
        let mut warnings = Vec::new();
        let set = |k: &str| env(k).filter(|v| !v.trim().is_empty());
        // rcl: ROS_LOCALHOST_ONLY is enabled by exactly "1"; any other value leaves it off.
        let localhost_only = env(ROS_LOCALHOST_ONLY_ENV).is_some_and(|v| v.trim() == "1");
        let range_env = set(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV);
        let resolved = if let Some(range) = cli {
            Discovery { range, source: "--discovery" }
        } else if localhost_only {
            if let Some(v) = &range_env {
                warnings.push(format!("{ROS_LOCALHOST_ONLY_ENV}=1 wins over {ROS_AUTOMATIC_DISCOVERY_RANGE_ENV}={v} (as in rcl)"));
            }
            Discovery { range: DiscoveryRange::Localhost, source: "ROS_LOCALHOST_ONLY=1" }
        } else if let Some(v) = range_env {
            let range = v.parse().map_err(|e: String| format!("{ROS_AUTOMATIC_DISCOVERY_RANGE_ENV}={v:?}: {e}"))?;
            Discovery { range, source: ROS_AUTOMATIC_DISCOVERY_RANGE_ENV }
        } else {
            Discovery::default()
        };
        if let Some(peers) = set(ROS_STATIC_PEERS_ENV) {
            // rcl drops static peers whenever ROS_LOCALHOST_ONLY=1; the launchers pass the
            // range they resolved by the same rules as --discovery, so the flag alone decides.
            if localhost_only {
                warnings.push(format!("{ROS_STATIC_PEERS_ENV}={peers:?} ignored: {ROS_LOCALHOST_ONLY_ENV}=1 (as in rcl)"));
            } else {
                return Err(format!(
                    "{ROS_STATIC_PEERS_ENV}={peers:?} cannot be honoured: RustDDS 0.15, the DDS under ros2-client, has no list of \
                     unicast initial peers; unset it, and for a run across machines use --discovery subnet on a network that \
                     carries multicast (docs/nodes.md, \"Discovery\")"
                ));
            }
        }
        Ok((resolved, warnings))
    }

    /// [`Discovery::resolve_with`] on this process's environment.
    pub fn resolve_env(cli: Option<DiscoveryRange>) -> Result<(Self, Vec<String>), String> {
        Self::resolve_with(cli, |k| std::env::var(k).ok())
    }

    /// One line for a node's start-up log.
    pub fn describe(&self) -> String {
        let what = match self.range {
            DiscoveryRange::Localhost => "loopback only, peers on this host",
            DiscoveryRange::Subnet => "every interface, multicast on the subnet",
            DiscoveryRange::SystemDefault => "RustDDS defaults, every interface",
            DiscoveryRange::Off => "no discovery",
        };
        format!("discovery {} ({what}; from {})", self.range, self.source)
    }
}
