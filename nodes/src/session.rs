//! A node taking part in one run: its DDS node, status and heartbeats, what it knows of its
//! peers, the counters of ignored messages, and clean shutdown on SIGINT/SIGTERM.

use crate::dds::{DdsNode, Topic, DEFAULT_NAMESPACE};
use crate::inbox::{IgnoredCounts, Filed, QKey, QStore};
use crate::pins::{participant_of, Claim, Participant, Pins};
use crate::Incoming;
use qvec_msgs::{Header, NodeStatus, QValues};
use ros2_client::Publisher;
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options every node of a run takes.
#[derive(Clone, Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub dds: crate::discovery::DdsArgs,
    /// ROS 2 namespace of the run's topics.
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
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
    /// Heartbeat period (NodeStatus).
    #[arg(long, default_value_t = 500)]
    pub heartbeat_ms: u64,
}

impl RunArgs {
    pub fn peer_timeout(&self) -> Duration {
        Duration::from_millis(self.peer_timeout_ms)
    }
    pub fn start_timeout(&self) -> Duration {
        Duration::from_millis(self.start_timeout_ms)
    }
}

/// Why a wait ended without what it waited for.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    #[error("interrupted by signal")]
    Interrupted,
    #[error("{0}")]
    Timeout(String),
    #[error("{0}")]
    PeerFailed(String),
    #[error("{0}")]
    Fatal(String),
}

/// The last status heard from a peer.
#[derive(Clone, Debug)]
pub struct PeerInfo {
    pub status: NodeStatus,
    pub last_seen: Instant,
}

/// Installs SIGINT/SIGTERM handlers that set the returned flag.
pub fn shutdown_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, flag.clone());
    }
    flag
}

pub struct Session {
    pub args: RunArgs,
    pub role: String,
    pub agent_id: i32,
    pub status_pub: Publisher<NodeStatus>,
    /// Template of the node's status: progress fields are kept up to date by the caller.
    pub status: NodeStatus,
    pub counters: IgnoredCounts,
    pub peers: BTreeMap<(String, i32), PeerInfo>,
    pub shutdown: Arc<AtomicBool>,
    /// Messages received while waiting for something else, in arrival order.
    pub deferred: VecDeque<Incoming>,
    /// Which participant speaks for which peer ([`crate::pins`]); the node locks it at START.
    pub pins: Pins,
    last_heartbeat: Instant,
    // Declared last: dropped after the publishers above.
    pub dds: DdsNode,
}

impl Session {
    pub fn new(args: RunArgs, role: &str, agent_id: i32, node_name: &str) -> anyhow::Result<Self> {
        let shutdown = shutdown_flag();
        let settings = args.dds.resolve()?;
        let domain = settings.domain_id;
        let mut dds = DdsNode::new(&settings, &args.namespace, node_name)?;
        let status_pub = dds.publisher::<NodeStatus>(Topic::NodeStatus)?;
        dds.subscribe::<NodeStatus>(Topic::NodeStatus, Incoming::Status)?;
        let status = NodeStatus {
            run_id: args.run_id.clone(),
            node_name: node_name.to_string(),
            role: role.to_string(),
            agent_id,
            state: NodeStatus::STATE_STARTING,
            ..Default::default()
        };
        tracing::info!(
            "{node_name}: domain {domain}, namespace {}, run {:?}",
            args.namespace,
            args.run_id
        );
        // This node speaks for itself from its own participant (its echoes come from there).
        let mut pins = Pins::new();
        pins.pin(Claim::status(role, agent_id), participant_of(status_pub.gid().as_bytes()));
        Ok(Self {
            args,
            role: role.to_string(),
            agent_id,
            status_pub,
            status,
            counters: IgnoredCounts::default(),
            peers: BTreeMap::new(),
            shutdown,
            deferred: VecDeque::new(),
            pins,
            last_heartbeat: Instant::now() - Duration::from_secs(3600),
            dds,
        })
    }

    pub fn name(&self) -> &str {
        &self.status.node_name
    }

    pub fn interrupted(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
    }

    /// Publish the status now (with the current counters).
    pub fn publish_status(&mut self) {
        let c = self.counters;
        self.status.header = Header::now();
        self.status.other_run_ignored = c.other_run_ignored;
        self.status.stale_ignored = c.stale_ignored;
        self.status.duplicates_ignored = c.duplicates_ignored;
        self.status.malformed_rejected = c.malformed_rejected;
        if let Err(e) = self.status_pub.publish(self.status.clone()) {
            tracing::warn!("{}: cannot publish status: {e:?}", self.name());
        }
        self.last_heartbeat = Instant::now();
    }

    pub fn set_state(&mut self, state: u8, reason: &str) {
        self.status.state = state;
        self.status.reason = reason.to_string();
        self.publish_status();
    }

    fn heartbeat(&mut self) {
        if self.last_heartbeat.elapsed() >= Duration::from_millis(self.args.heartbeat_ms) {
            self.publish_status();
        }
    }

    /// Receive one message (not from `deferred`), handling statuses and other runs' messages on
    /// the way; `None` at the deadline. Checks the shutdown flag and sends heartbeats.
    pub fn recv_raw(&mut self, deadline: Instant) -> Result<Option<Incoming>, WaitError> {
        loop {
            if self.interrupted() {
                return Err(WaitError::Interrupted);
            }
            self.heartbeat();
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let slice = (deadline - now).min(Duration::from_millis(50));
            let Some((msg, writer)) = self.dds.recv_from_until(now + slice) else { continue };
            if let Some(msg) = self.screen(msg, writer) {
                return Ok(Some(msg));
            }
        }
    }

    /// Next message: deferred ones first.
    pub fn next(&mut self, deadline: Instant) -> Result<Option<Incoming>, WaitError> {
        if let Some(m) = self.deferred.pop_front() {
            return Ok(Some(m));
        }
        self.recv_raw(deadline)
    }

    /// Run-id filter, pinned participants and peer bookkeeping. Returns the message if the
    /// caller should see it.
    fn screen(&mut self, msg: Incoming, writer: Participant) -> Option<Incoming> {
        let run = match &msg {
            Incoming::Sim(m) => &m.run_id,
            Incoming::Action(m) => &m.run_id,
            Incoming::Q(m) => &m.run_id,
            Incoming::Control(m) => &m.run_id,
            Incoming::Status(m) => &m.run_id,
            Incoming::Undecodable { topic, error } => {
                self.counters.malformed_rejected += 1;
                tracing::warn!("{}: rejected an undecodable sample on {topic}: {error}", self.name());
                return None;
            }
        };
        if run != &self.args.run_id {
            self.counters.other_run_ignored += 1;
            if self.counters.other_run_ignored == 1 || self.counters.other_run_ignored % 1000 == 0 {
                tracing::warn!(
                    "{}: ignoring messages of run {run:?} (this is run {:?}; {} so far)",
                    self.name(),
                    self.args.run_id,
                    self.counters.other_run_ignored
                );
            }
            return None;
        }
        // First the writer: a sample claiming this node itself but written elsewhere is foreign.
        if let Err(f) = self.pins.admit(&msg, writer) {
            self.counters.foreign_ignored += 1;
            if self.counters.foreign_ignored == 1 || self.counters.foreign_ignored % 1000 == 0 {
                tracing::warn!("{}: ignoring {f} ({} foreign so far)", self.name(), self.counters.foreign_ignored);
            }
            return None;
        }
        if let Incoming::Q(q) = &msg {
            if self.role == "agent" && q.agent_id as i32 == self.agent_id {
                return None; // our own Q-values, filed when published
            }
        }
        if let Incoming::Status(s) = &msg {
            if s.node_name == self.status.node_name && s.role == self.role && s.agent_id == self.agent_id {
                return None; // our own heartbeat
            }
            self.peers
                .insert((s.role.clone(), s.agent_id), PeerInfo { status: s.clone(), last_seen: Instant::now() });
        }
        Some(msg)
    }

    /// The error to stop with when a needed peer has stopped or failed: a peer stopped by a
    /// signal (the user stopping the run) is a clean stop here too.
    pub fn peer_error(&self, roles: &[&str], context: &str) -> Option<WaitError> {
        self.peer_error_where(roles, context, |_| true)
    }

    /// [`Session::peer_error`] for the peers `needed` selects: a peer that stopped because the
    /// run finished is only an error for whoever still waits for it.
    pub fn peer_error_where(&self, roles: &[&str], context: &str, needed: impl Fn(&NodeStatus) -> bool) -> Option<WaitError> {
        let f = self.failed_peer_where(roles, needed)?;
        if f.contains(": interrupted by signal") {
            return Some(WaitError::Interrupted);
        }
        Some(WaitError::PeerFailed(format!("{f}{context}")))
    }

    /// A peer that has stopped or failed while this node still needs it.
    pub fn failed_peer(&self, roles: &[&str]) -> Option<String> {
        self.failed_peer_where(roles, |_| true)
    }

    fn failed_peer_where(&self, roles: &[&str], needed: impl Fn(&NodeStatus) -> bool) -> Option<String> {
        self.peers.values().find_map(|p| {
            let s = &p.status;
            let dead = (s.state == NodeStatus::STATE_ERROR || s.state == NodeStatus::STATE_STOPPED) && needed(s);
            (dead && roles.contains(&s.role.as_str())).then(|| {
                let who = if s.agent_id >= 0 { format!("agent {}", s.agent_id) } else { s.role.clone() };
                format!(
                    "{who} ({}) {}: {}",
                    s.node_name,
                    NodeStatus::state_name(s.state),
                    if s.reason.is_empty() { "no reason given" } else { &s.reason }
                )
            })
        })
    }

    /// File a Q-value message, counting and logging what is not stored.
    pub fn file_q(&mut self, store: &mut QStore, msg: QValues) {
        let from = msg.agent_id;
        let key = store.key_of(&msg);
        match store.file(msg) {
            Filed::Stored => {}
            Filed::Stale => self.counters.stale_ignored += 1,
            Filed::Duplicate => self.counters.duplicates_ignored += 1,
            Filed::Overflow => {
                self.counters.malformed_rejected += 1;
                tracing::warn!("{}: rejected Q-values from agent {from} for {key}: too far ahead of {}", self.name(), store.floor);
            }
            Filed::Malformed(reason) => {
                self.counters.malformed_rejected += 1;
                tracing::warn!("{}: rejected {reason} ({} rejected so far)", self.name(), self.counters.malformed_rejected);
            }
        }
    }

    /// Wait until every agent's Q-values for `key` are in `store`; other messages received
    /// meanwhile are deferred. The timeout error names the missing agents, topic and position.
    pub fn gather_q(&mut self, store: &mut QStore, key: QKey, timeout: Duration) -> Result<Vec<QValues>, WaitError> {
        store.advance(key);
        let start = Instant::now();
        let deadline = start + timeout;
        loop {
            if let Some(all) = store.take_complete(&key) {
                return Ok(all);
            }
            let missing = store.missing(&key);
            let context = format!(" (while waiting for its {} Q-values for {key})", key.kind_name());
            if let Some(e) = self.peer_error_where(&["agent"], &context, |s| {
                // A peer that finished may still have messages on the way (another writer): wait.
                s.reason != "finished" && s.agent_id >= 0 && missing.contains(&(s.agent_id as usize))
            }) {
                return Err(e);
            }
            match self.recv_raw(deadline)? {
                Some(Incoming::Q(m)) => self.file_q(store, m),
                Some(other @ (Incoming::Sim(_) | Incoming::Control(_) | Incoming::Action(_))) => self.deferred.push_back(other),
                Some(_) => {}
                None => {
                    let missing = store.missing(&key);
                    let names: Vec<String> = missing.iter().map(|i| format!("agent {i}")).collect();
                    return Err(WaitError::Timeout(format!(
                        "timed out after {:.1} s waiting for {}'s {} Q-values on {} (run {:?}, {key}){}",
                        start.elapsed().as_secs_f64(),
                        names.join(", "),
                        key.kind_name(),
                        self.dds.topic_name(Topic::QValues),
                        self.args.run_id,
                        self.silent_but_alive(&missing)
                    )));
                }
            }
        }
    }

    /// For a timeout on agents that still send their status: they are alive, so the likelier
    /// cause is that they never got the state this node acts on, e.g. the sim died while it
    /// sent it. Says so, with when the sim was last heard ("" if no missing agent is alive).
    fn silent_but_alive(&self, missing: &[usize]) -> String {
        let recent = Duration::from_millis(3 * self.args.heartbeat_ms);
        let alive: Vec<String> = missing
            .iter()
            .filter_map(|&i| self.peers.get(&("agent".to_string(), i as i32)).filter(|p| p.last_seen.elapsed() < recent).map(|p| (i, p)))
            .map(|(i, p)| format!("agent {i} (status {:.1} s ago)", p.last_seen.elapsed().as_secs_f64()))
            .collect();
        if alive.is_empty() {
            return String::new();
        }
        let sim = self
            .peers
            .iter()
            .filter(|((role, id), _)| *id < 0 && role != "recorder")
            .map(|((role, _), p)| (role.clone(), p.last_seen))
            .max_by_key(|(_, t)| *t);
        let sim = match sim {
            Some((role, t)) => format!("the sim ({role}) was last heard {:.1} s ago", t.elapsed().as_secs_f64()),
            None => "the sim has not been heard".to_string(),
        };
        format!("; {} still alive but silent: did it get the sim's state? {sim}", alive.join(", "))
    }

    /// Give the last reliable messages a moment to leave before the node is dropped.
    pub fn linger(&mut self) {
        std::thread::sleep(Duration::from_millis(100));
    }
}
