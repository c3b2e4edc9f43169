//! A passive DDS listener for the discovery-range tests: on one interface it joins the RTPS
//! multicast group 239.255.0.1, listens on the domain's well-known ports (SPDP and user
//! traffic, multicast and the unicast ports of the first `--participants` participant ids),
//! counts every datagram that arrives, and when its stdin closes prints one JSON line:
//! `{"total": N, "spdp_multicast": N, "per_port": {"7400": N, ...}, "sources": ["10.0.0.1", ...]}`.
//! It answers nothing, so it never becomes a DDS peer.

use clap::Parser;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::net::{Ipv4Addr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(Parser)]
struct Args {
    /// Address of the interface to join the multicast group on.
    #[arg(long)]
    iface: Ipv4Addr,
    /// DDS domain id whose ports to listen on.
    #[arg(long)]
    domain: u16,
    /// Listen on the unicast ports of participant ids 0..N.
    #[arg(long, default_value_t = 12)]
    participants: u16,
}

/// RTPS 9.6.2.3 port mapping (PB 7400, DG 250, PG 2, d0 0, d1 10, d2 1, d3 11).
fn ports(domain: u16, participants: u16) -> Vec<(u16, bool)> {
    let base = 7400 + 250 * domain;
    let mut v = vec![(base, true), (base + 1, true)];
    for p in 0..participants {
        v.push((base + 10 + 2 * p, false));
        v.push((base + 11 + 2 * p, false));
    }
    v
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let group = Ipv4Addr::new(239, 255, 0, 1);
    let stop = Arc::new(AtomicBool::new(false));
    let counts: Arc<Mutex<BTreeMap<u16, u64>>> = Default::default();
    let sources: Arc<Mutex<BTreeSet<String>>> = Default::default();
    let mut threads = Vec::new();
    for (port, multicast) in ports(a.domain, a.participants) {
        let sock = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, port)).map_err(|e| anyhow::anyhow!("bind port {port}: {e}"))?;
        if multicast {
            sock.join_multicast_v4(&group, &a.iface).map_err(|e| anyhow::anyhow!("join {group} on {}: {e}", a.iface))?;
        }
        sock.set_read_timeout(Some(Duration::from_millis(100)))?;
        let (stop, counts, sources) = (stop.clone(), counts.clone(), sources.clone());
        threads.push(std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !stop.load(Ordering::Relaxed) {
                if let Ok((_, from)) = sock.recv_from(&mut buf) {
                    *counts.lock().unwrap().entry(port).or_default() += 1;
                    sources.lock().unwrap().insert(from.ip().to_string());
                }
            }
        }));
    }
    println!("listening");
    // Run until the test closes our stdin.
    let _ = std::io::stdin().read_to_end(&mut Vec::new());
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    let counts = counts.lock().unwrap();
    let spdp = counts.get(&(7400 + 250 * a.domain)).copied().unwrap_or(0);
    let json = serde_json::json!({
        "total": counts.values().sum::<u64>(),
        "spdp_multicast": spdp,
        "per_port": counts.iter().map(|(k, v)| (k.to_string(), *v)).collect::<BTreeMap<_, _>>(),
        "sources": sources.lock().unwrap().iter().cloned().collect::<Vec<_>>(),
    });
    println!("{json}");
    Ok(())
}
