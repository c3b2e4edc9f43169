//! A node taking part in one run: its DDS node, status and heartbeats, what it knows of its
//! peers, the counters of ignored messages, and shutdown on SIGINT/SIGTERM ([`crate::stop`]).

use crate::dds::{DdsNode, Topic};
use crate::inbox::{IgnoredCounts, Filed, QKey, QStore};
use crate::peer::{participant_of, Participant, PeerId};
use crate::pins::{Claim, Pins};
use crate::Incoming;
use qvec_msgs::{Header, NodeStatus, QValues, Role, StopReason};
use crate::dds::Pub;
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use qvec_args::RunArgs;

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

pub struct Session {
    pub args: RunArgs,
    /// Who this node is.
    pub me: PeerId,
    pub status_pub: Pub<NodeStatus>,
    /// Template of the node's status: progress fields are kept up to date by the caller.
    pub status: NodeStatus,
    pub counters: IgnoredCounts,
    pub peers: BTreeMap<PeerId, PeerInfo>,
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
    /// The session of node `me`; on the `unechoed` topics it never hears its own samples
    /// ([`DdsNode::new`]).
    pub fn new(args: RunArgs, me: PeerId, unechoed: &[Topic]) -> anyhow::Result<Self> {
        let node_name = me.role.node_name(me.agent);
        let node_name = node_name.as_str();
        let agent_id = me.agent.map_or(-1, |i| i as i32);
        let shutdown = crate::stop::on_signals(node_name).map_err(|e| anyhow::anyhow!("{node_name}: cannot install the SIGINT/SIGTERM handlers: {e}"))?;
        let settings = args.dds.resolve()?;
        let domain = settings.domain_id;
        let mut dds = DdsNode::new(&settings, &args.namespace, node_name, unechoed)?;
        let status_pub = dds.publisher::<NodeStatus>(Topic::NodeStatus)?;
        dds.subscribe::<NodeStatus>(Topic::NodeStatus, Incoming::Status)?;
        let status = NodeStatus {
            run_id: args.run_id.clone(),
            node_name: node_name.to_string(),
            role: me.role.wire().to_string(),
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
        pins.pin(Claim::of_peer(me), participant_of(status_pub.gid().as_bytes()));
        Ok(Self {
            args,
            me,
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

    /// What this node has heard so far, for a start timeout's message: a peer silent altogether
    /// (discovery) reads differently from one whose status came but not the awaited topic.
    pub fn heard(&self) -> String {
        let peers: Vec<String> = self.peers.iter().map(|(p, i)| format!("{p} ({})", NodeStatus::state_name(i.status.state))).collect();
        let c = self.counters;
        format!(
            "heard the statuses of {}; ignored {} samples of other runs and {} foreign",
            if peers.is_empty() { "no peer".to_string() } else { peers.join(", ") },
            c.other_run_ignored,
            c.foreign_ignored
        )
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

    /// A new state, with what the node is doing (`reason`: empty while running, the
    /// [`StopReason`] once stopped).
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
        if self.args.unpinned {
            // The negative control: no pins at all.
        } else if let Err(f) = self.pins.admit(&msg, writer) {
            self.counters.foreign_ignored += 1;
            if self.counters.foreign_ignored == 1 || self.counters.foreign_ignored % 1000 == 0 {
                tracing::warn!("{}: ignoring {f} ({} foreign so far)", self.name(), self.counters.foreign_ignored);
            }
            return None;
        }
        if let Incoming::Q(q) = &msg {
            if self.me.agent == Some(q.agent_id as usize) {
                return None; // our own Q-values, filed when published
            }
        }
        if let Incoming::Status(s) = &msg {
            let peer = PeerId::of_status(s);
            if peer == Some(self.me) && s.node_name == self.status.node_name {
                return None; // our own heartbeat
            }
            if let Some(p) = peer {
                self.peers.insert(p, PeerInfo { status: s.clone(), last_seen: Instant::now() });
            }
        }
        Some(msg)
    }

    /// The error to stop with when a needed peer (one whose role `needed` selects) has stopped
    /// or failed: a peer stopped by a signal (the user stopping the run) is a clean stop here too.
    pub fn peer_error(&self, needed: impl Fn(PeerId) -> bool, context: &str) -> Option<WaitError> {
        self.peer_error_where(needed, context, |_, _| true)
    }

    /// [`Session::peer_error`] for the stopped peers `still_needed` selects by their reason: a
    /// peer that stopped because the run finished is only an error for whoever still waits for it.
    pub fn peer_error_where(
        &self,
        needed: impl Fn(PeerId) -> bool,
        context: &str,
        still_needed: impl Fn(PeerId, Option<StopReason>) -> bool,
    ) -> Option<WaitError> {
        self.peers.iter().find_map(|(&id, p)| {
            let s = &p.status;
            let dead = s.state == NodeStatus::STATE_ERROR || s.state == NodeStatus::STATE_STOPPED;
            let reason = StopReason::from_wire(&s.reason);
            if !(dead && needed(id) && still_needed(id, reason.clone())) {
                return None;
            }
            Some(match reason {
                Some(StopReason::Interrupted) => WaitError::Interrupted,
                r => WaitError::PeerFailed(format!(
                    "{id} ({}) {}: {}{context}",
                    s.node_name,
                    NodeStatus::state_name(s.state),
                    r.map(|r| r.wire()).unwrap_or_else(|| "no reason given".into())
                )),
            })
        })
    }

    /// File a Q-value message, counting and logging what is not stored.
    pub fn file_q(&mut self, store: &mut QStore, msg: QValues) {
        let from = msg.agent_id;
        let key = crate::inbox::QKey::of(&msg);
        match store.file(msg) {
            Filed::Stored => {}
            Filed::Stale => self.counters.stale_ignored += 1,
            Filed::Duplicate => self.counters.duplicates_ignored += 1,
            Filed::Overflow => {
                self.counters.malformed_rejected += 1;
                tracing::warn!("{}: rejected Q-values from agent {from} for {key}: too far ahead of {}", self.name(), store.floor_of(&key));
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
            if let Some(e) = self.peer_error_where(|p| p.role == Role::Agent, &context, |p, reason| {
                // A peer that finished may still have messages on the way (another writer): wait.
                reason != Some(StopReason::Finished) && p.agent.is_some_and(|i| missing.contains(&i))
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
            .filter_map(|&i| self.peers.get(&PeerId::agent(i)).filter(|p| p.last_seen.elapsed() < recent).map(|p| (i, p)))
            .map(|(i, p)| format!("agent {i} (status {:.1} s ago)", p.last_seen.elapsed().as_secs_f64()))
            .collect();
        if alive.is_empty() {
            return String::new();
        }
        let sim = self
            .peers
            .iter()
            .filter(|(id, _)| id.role.is_sim())
            .map(|(id, p)| (id.role, p.last_seen))
            .max_by_key(|(_, t)| *t);
        let sim = match sim {
            Some((role, t)) => format!("the sim ({role}) was last heard {:.1} s ago", t.elapsed().as_secs_f64()),
            None => "the sim has not been heard".to_string(),
        };
        format!("; {} still alive but silent: did it get the sim's state? {sim}", alive.join(", "))
    }

    /// Give the last reliable messages a moment to leave before the node is dropped.
    pub fn linger(&mut self) {
        let _doing = crate::stop::doing("lingering after its last status", "");
        std::thread::sleep(Duration::from_millis(100));
    }
}
