//! The DDS options every node takes ([`DdsArgs`]), resolved by ROS 2's rules without DDS
//! ([`DdsSettings`]), and the options of a node taking part in a run ([`RunArgs`]).

use qvec_msgs::discovery::{Discovery, DiscoveryRange};
use qvec_msgs::security::Keystore;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

/// The DDS options every node, the recorder and the replay tool take.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, clap::Args)]
pub struct DdsArgs {
    /// DDS domain id (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Discovery range: localhost (default: DDS stays on loopback), subnet (every interface, for
    /// runs across machines), off, system_default. Default: $ROS_AUTOMATIC_DISCOVERY_RANGE, or
    /// localhost with $ROS_LOCALHOST_ONLY=1, else localhost.
    #[arg(long, value_parser = clap::builder::ValueParser::new(|s: &str| s.parse::<DiscoveryRange>()))]
    pub discovery: Option<DiscoveryRange>,
    /// DDS Security keystore (SROS2 layout, launch_scripts/keystore.sh): the node joins
    /// authenticated, encrypted and with its role's permissions only. Default:
    /// $ROS_SECURITY_KEYSTORE (unless $ROS_SECURITY_ENABLE is not "true"), else unsecured.
    #[arg(long)]
    pub keystore: Option<PathBuf>,
    /// Enclave within the keystore (default: $ROS_SECURITY_ENCLAVE_OVERRIDE, else the node's
    /// role: /qvec/agent_<i>, /qvec/sim, /qvec/recorder, /qvec/replay).
    #[arg(long)]
    pub enclave: Option<String>,
}

/// Resolved [`DdsArgs`]: what a node's participant is built from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DdsSettings {
    pub domain_id: u16,
    pub discovery: Discovery,
    /// `Some`: every participant is secured from its enclave in this keystore.
    pub keystore: Option<Keystore>,
}

impl DdsArgs {
    /// The command line over the ROS 2 environment (warnings logged), checked.
    pub fn resolve(&self) -> anyhow::Result<DdsSettings> {
        let (keystore, mut warnings) =
            Keystore::resolve_env(self.keystore.as_deref(), self.enclave.as_deref()).map_err(|e| anyhow::anyhow!(e))?;
        let (discovery, w) = Discovery::resolve_env(self.discovery).map_err(|e| anyhow::anyhow!(e))?;
        warnings.extend(w);
        for w in warnings {
            tracing::warn!("{w}");
        }
        let domain_id = qvec_msgs::discovery::resolve_domain_id(self.domain_id).map_err(|e| anyhow::anyhow!(e))?;
        Ok(DdsSettings { domain_id, discovery, keystore })
    }
}

/// Options every node of a run takes.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    #[serde(flatten)]
    pub dds: DdsArgs,
    /// ROS 2 namespace of the run's topics.
    #[arg(long, default_value = qvec_msgs::topics::DEFAULT_NAMESPACE)]
    pub namespace: String,
    /// Run id: messages of other runs are ignored (and counted).
    #[arg(long, default_value = "run")]
    pub run_id: String,
    /// How long to wait for a peer's message within a step before stopping with an error.
    #[arg(long, default_value_t = 10_000)]
    pub peer_timeout_ms: u64,
    /// How long to wait for the run to start (all nodes present).
    #[arg(long, default_value_t = 60_000)]
    pub start_timeout_ms: u64,
    /// Heartbeat period (NodeStatus): a peer that joins late hears every node within it.
    #[arg(long, default_value_t = 500)]
    pub heartbeat_ms: u64,
    /// Testing only (the pins' negative control): take every sample from any participant,
    /// pinning no one. A run with it is open to any process on the domain speaking for a node.
    #[arg(long, hide = true)]
    pub unpinned: bool,
}

impl Default for RunArgs {
    fn default() -> Self {
        crate::defaults()
    }
}

impl RunArgs {
    /// The defaults with this domain and run id.
    pub fn on(domain_id: u16, run_id: &str) -> Self {
        Self { dds: DdsArgs { domain_id: Some(domain_id), ..DdsArgs::default() }, run_id: run_id.into(), ..Self::default() }
    }
    pub fn peer_timeout(&self) -> Duration {
        Duration::from_millis(self.peer_timeout_ms)
    }
    pub fn start_timeout(&self) -> Duration {
        Duration::from_millis(self.start_timeout_ms)
    }
}
