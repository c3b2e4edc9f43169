//! Where a node looks for its peers: the discovery range by ROS 2's rules, and the one place
//! every DDS participant of qvec-arms is built.
//!
//! ROS 2 (Iron and later) reads `ROS_AUTOMATIC_DISCOVERY_RANGE` (LOCALHOST, SUBNET, OFF,
//! SYSTEM_DEFAULT), `ROS_STATIC_PEERS`, and the older `ROS_LOCALHOST_ONLY=1`, which, when set,
//! wins over the other two (rcl: "'localhost_only' is enabled, 'automatic_discovery_range' and
//! 'static_peers' will be ignored"). ros2-client reads none of them, so we do, here.
//!
//! **Our default is LOCALHOST** (ROS 2's is SUBNET): a training run on one machine has no
//! business sending anything off the host. RustDDS by default joins and sends multicast on every
//! interface, the Ethernet one included (seen with tcpdump; docs/nodes.md, "Discovery").
//!
//! How each range maps onto RustDDS 0.15 (`DomainParticipantBuilder`):
//! - LOCALHOST: `with_only_networks([127.0.0.1])`, so multicast is joined and sent only on
//!   loopback (which has no MULTICAST flag here: none at all) and only 127.0.0.1 is advertised;
//!   plus `same_host_loopback(true)`, RustDDS's unicast SPDP to the well-known discovery ports
//!   of the first [`SAME_HOST_PARTICIPANT_SLOTS`] participant ids on 127.0.0.1. Upstream
//!   covers 12 ids, which limited a domain to 12 participants per host (four runs of four nodes
//!   failed); our vendored RustDDS makes the count a setting (nodes/vendor/rustdds/
//!   QVEC-PATCHES.md), and we use every id RustDDS can give (docs/nodes.md, "Discovery").
//! - SUBNET and SYSTEM_DEFAULT: RustDDS's own defaults, every interface (it has no narrower
//!   notion of a subnet; both mean "as DDS normally does").
//! - OFF: no interface and no same-host announcements, so the participant discovers no one,
//!   "not even on the same machine" (ROS 2's words). Every participant qvec-arms builds belongs to
//!   a node that needs peers, so [`participant`] refuses OFF with an error instead of
//!   letting the node wait for peers it can never find.
//! - `ROS_STATIC_PEERS`: RustDDS 0.15 has no list of unicast initial peers (its only unicast
//!   discovery targets are the 127.0.0.1 ports above), so static peers cannot be honoured; a
//!   non-empty value is refused with an error rather than silently ignored.

use std::net::{IpAddr, Ipv4Addr};

pub use qvec_args::{DdsArgs, DdsSettings};

pub use qvec_msgs::discovery::{
    Discovery, DiscoveryRange, ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, ROS_LOCALHOST_ONLY_ENV, ROS_STATIC_PEERS_ENV,
};

/// How many participant ids on this host our unicast SPDP announcements cover: all 120 that
/// RustDDS hands out (RTPS 9.6.2.3's port mapping; a 121st participant of a domain on one host
/// cannot start). Under LOCALHOST this is the limit of participants per domain and host.
pub const SAME_HOST_PARTICIPANT_SLOTS: u16 = 120;

/// The DDS participant of a node on `domain_id` with the discovery range `d`. Every node, the
/// recorder and the replay tool build theirs here.
/// With `enclave`, the participant is secured from it (DDS Security, [`crate::security`]).
/// On the `unechoed` DDS topics its readers never match its own writers: the node files its own
/// samples there directly, so their echo would only cost it CPU.
pub fn participant(
    d: &Discovery,
    domain_id: u16,
    enclave: Option<&crate::security::Enclave>,
    unechoed: &[String],
) -> anyhow::Result<ros2_client::dds::rustdds::DomainParticipant> {
    use ros2_client::dds::rustdds::DomainParticipantBuilder;
    let builder = DomainParticipantBuilder::new(domain_id).unechoed_topics(unechoed.iter().cloned());
    let builder = match enclave {
        None => builder,
        Some(e) => crate::security::secure(builder, e)?,
    };
    let builder = match d.range {
        DiscoveryRange::Localhost => builder
            .with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)])
            .same_host_loopback(true)
            .same_host_peer_slots(SAME_HOST_PARTICIPANT_SLOTS),
        // Multicast finds same-host peers too (it loops back), but it is the network's to
        // carry; the loopback announcements keep a host's own participants together.
        DiscoveryRange::Subnet => builder.same_host_loopback(true).same_host_peer_slots(SAME_HOST_PARTICIPANT_SLOTS),
        DiscoveryRange::SystemDefault => builder,
        DiscoveryRange::Off => anyhow::bail!(
            "discovery range OFF (from {}): the node would discover no peer, not even on this host (ROS 2's OFF), so a \
             run cannot start; use localhost (the default) or subnet",
            d.source
        ),
    };
    let secured = enclave.map(|e| format!(", secured from enclave {} ({})", e.name, e.dir.display())).unwrap_or_default();
    builder
        .build()
        .map_err(|e| anyhow::anyhow!("cannot create DDS participant on domain {domain_id} ({}{secured}): {e:?}", d.describe()))
}

/// A ros2-client context over a participant built by [`participant`] from resolved DDS settings;
/// logs the discovery range (every node says at start how far it looks for peers). Secured
/// from the node's enclave when there is a keystore (`who`: the node name, which picks the
/// enclave by role). `unechoed`: as [`participant`].
pub fn context(settings: &DdsSettings, who: &str, unechoed: &[String]) -> anyhow::Result<ros2_client::Context> {
    let enclave = settings.keystore.as_ref().map(|k| k.enclave(who));
    let dp = participant(&settings.discovery, settings.domain_id, enclave.as_ref(), unechoed)?;
    let secured = match &enclave {
        Some(e) => format!(", DDS Security from enclave {} ({})", e.name, e.dir.display()),
        None => ", no DDS Security".into(),
    };
    tracing::info!("{who}: DDS domain {}, {}{secured}", settings.domain_id, settings.discovery.describe());
    ros2_client::Context::from_domain_participant(dp)
        .map_err(|e| anyhow::anyhow!("cannot create DDS context on domain {}: {e:?}", settings.domain_id))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn resolve(cli: Option<DiscoveryRange>, env: &[(&str, &str)]) -> Result<Discovery, String> {
        let env: HashMap<String, String> = env.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Discovery::resolve_with(cli, |k| env.get(k).cloned()).map(|(d, _)| d)
    }

    #[test]
    fn default_is_localhost() {
        assert_eq!(resolve(None, &[]).unwrap(), Discovery { range: DiscoveryRange::Localhost, source: "default" });
        // Empty variables count as unset, as in rcl.
        let d = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, ""), (ROS_STATIC_PEERS_ENV, " ")]).unwrap();
        assert_eq!(d.range, DiscoveryRange::Localhost);
    }

    #[test]
    fn environment_and_precedence() {
        let d = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, "SUBNET")]).unwrap();
        assert_eq!((d.range, d.source), (DiscoveryRange::Subnet, ROS_AUTOMATIC_DISCOVERY_RANGE_ENV));
        let d = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, "SYSTEM_DEFAULT")]).unwrap();
        assert_eq!(d.range, DiscoveryRange::SystemDefault);
        // ROS_LOCALHOST_ONLY=1 wins over the range variable; other values leave it off.
        let d = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, "SUBNET"), (ROS_LOCALHOST_ONLY_ENV, "1")]).unwrap();
        assert_eq!((d.range, d.source), (DiscoveryRange::Localhost, "ROS_LOCALHOST_ONLY=1"));
        let d = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, "SUBNET"), (ROS_LOCALHOST_ONLY_ENV, "0")]).unwrap();
        assert_eq!(d.range, DiscoveryRange::Subnet);
        // The command line wins over both.
        let d = resolve(Some(DiscoveryRange::Subnet), &[(ROS_LOCALHOST_ONLY_ENV, "1")]).unwrap();
        assert_eq!((d.range, d.source), (DiscoveryRange::Subnet, "--discovery"));
    }

    #[test]
    fn bad_values_name_the_variable_and_the_choices() {
        let e = resolve(None, &[(ROS_AUTOMATIC_DISCOVERY_RANGE_ENV, "LAN")]).unwrap_err();
        assert!(e.contains("ROS_AUTOMATIC_DISCOVERY_RANGE=\"LAN\"") && e.contains("localhost, subnet, off"), "{e}");
        let e = resolve(None, &[(ROS_STATIC_PEERS_ENV, "192.168.0.1;remote.com")]).unwrap_err();
        assert!(e.contains("ROS_STATIC_PEERS=\"192.168.0.1;remote.com\"") && e.contains("subnet"), "{e}");
        // Ignored (with a warning) when ROS_LOCALHOST_ONLY=1 decides, as rcl does.
        assert!(resolve(None, &[(ROS_STATIC_PEERS_ENV, "10.0.0.2"), (ROS_LOCALHOST_ONLY_ENV, "1")]).is_ok());
    }

    #[test]
    fn names_parse_both_ways() {
        for r in DiscoveryRange::ALL {
            assert_eq!(r.ros_name().parse::<DiscoveryRange>().unwrap(), r);
            assert_eq!(r.cli_name().parse::<DiscoveryRange>().unwrap(), r);
        }
        assert_eq!("system-default".parse::<DiscoveryRange>().unwrap(), DiscoveryRange::SystemDefault);
        assert!("".parse::<DiscoveryRange>().is_err());
    }

    #[test]
    fn off_is_refused_when_building_a_participant() {
        let d = Discovery { range: DiscoveryRange::Off, source: "--discovery" };
        let e = participant(&d, 200, None, &[]).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("OFF") && e.contains("localhost"), "{e}");
    }
}
