//! The agent node: one arm, its private networks, and its side of the lock-step protocol.
//!
//! The paper's step order is not here: it is [`qvec_core::step::AgentStep`], the routine the
//! in-process runner drives too. This node moves its messages: per SimState(e, t) of the run it
//! hands the state to the routine and answers what the routine needs,
//! - training Q-values (Q^i_phi on the batch's next states, split into messages of at most `--training-part-floats` values): publish
//!   them, gather every agent's for (run, e, t, update), let the routine learn;
//! - acting Q-values (Q^i_phi(s_t)): publish, gather every agent's, let the routine decide,
//!   publish only this agent's component (AgentAction); with `learn_during_physics` the
//!   training exchange follows here, while the sim computes the next state;
//! - the episode's end: write its CSV row and checkpoint.
//! A repeated SimState (the sim resends when a step stalls) is answered with the same messages;
//! an older one is ignored and counted.

use crate::inbox::{validate_sim, QKey, QStore, Shape};
use crate::peer::PeerId;
use crate::session::{Session, WaitError};
use crate::{digest_hex, Incoming, Topic};
use qvec_core::dqn::{Agent, Config, Decision};
use qvec_core::env::EnvSpec;
use qvec_core::step::{AgentStep, EpisodeRecord, Need, Observation};
use qvec_msgs::{AgentAction, EpisodeControl, Header, NodeStatus, QValues, Role, SimState, StopReason};
use crate::dds::Pub;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use qvec_args::agent::TRAINING_MSG_FLOATS;
pub use qvec_args::{AgentArgs, Fault};

/// What this agent sent for the latest SimState, re-sent if the sim repeats it.
struct Sent {
    episode: u64,
    step: u64,
    q: Vec<QValues>,
    action: Option<AgentAction>,
}

struct AgentNode {
    args: AgentArgs,
    cfg: Config,
    q_pub: Pub<QValues>,
    action_pub: Pub<AgentAction>,
    /// The step routine (it owns the agent's networks), from the sim's START on.
    step: Option<AgentStep>,
    spec: Option<EnvSpec>,
    store: Option<QStore>,
    /// Episodes played so far in this run (for the end-of-run check).
    episodes: u64,
    sent: Option<Sent>,
    last_sim: Option<(u64, u64)>,
    /// When the episode in progress started (the CSV's wall time).
    episode_started: Instant,
    csv: Option<std::fs::File>,
    /// TensorBoard event file (`--tensorboard`), opened with the CSV.
    tensorboard: Option<qvec_tensorboard::EventWriter>,
    latency: Option<std::fs::File>,
    finished: bool,
    /// The sim said "finished" at this episode count before this agent got there.
    stop_at: Option<u64>,
    // Last: dropped after the publishers above.
    s: Session,
}

pub enum AgentExit {
    Finished,
    Interrupted,
}

/// Run an agent node to the end of the run. Errors carry the reason (also published).
pub fn run(args: AgentArgs) -> anyhow::Result<AgentExit> {
    let cfg = args.cfg.load()?;
    let mut s = Session::new(args.run.clone(), PeerId::agent(args.agent_id), &[Topic::QValues])?;
    // What the watchdog names where no DDS call or stage is marked.
    let _running = crate::stop::doing("running (between its DDS calls)", "");
    s.status.config_digest = digest_hex(cfg.to_toml_string().as_bytes());
    let q_pub = s.dds.publisher::<QValues>(Topic::QValues)?;
    let action_pub = s.dds.publisher::<AgentAction>(Topic::AgentAction)?;
    s.dds.subscribe::<SimState>(Topic::SimState, Incoming::Sim)?;
    s.dds.subscribe::<QValues>(Topic::QValues, Incoming::Q)?;
    s.dds.subscribe::<EpisodeControl>(Topic::EpisodeControl, Incoming::Control)?;
    let latency = open_csv(args.latency_csv.as_ref(), "episode,step,negotiation_us")?;
    let mut node = AgentNode {
        args,
        cfg,
        s,
        q_pub,
        action_pub,
        step: None,
        spec: None,
        store: None,
        episodes: 0,
        sent: None,
        last_sim: None,
        episode_started: Instant::now(),
        csv: None,
        tensorboard: None,
        latency,
        finished: false,
        stop_at: None,
    };
    let result = node.main();
    node.finish(&result)
}

/// A CSV to append to (its header written when it is new); errors name the file.
pub fn open_csv(p: Option<&PathBuf>, header: &str) -> anyhow::Result<Option<std::fs::File>> {
    let Some(p) = p else { return Ok(None) };
    let open = || -> std::io::Result<std::fs::File> {
        if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d)?;
        }
        drop_torn_line(p)?;
        let fresh = !p.exists() || std::fs::metadata(p)?.len() == 0;
        if !fresh && !header.is_empty() {
            // Appending rows of other columns would leave a CSV no reader can parse.
            let first = std::fs::read_to_string(p)?.lines().next().unwrap_or("").to_string();
            if first != header {
                return Err(std::io::Error::other(format!(
                    "its header is {first:?} and this build writes {header:?}: continue it with the build that started it, or move it away"
                )));
            }
        }
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(p)?;
        if fresh && !header.is_empty() {
            csv_line(&mut f, format_args!("{header}"))?;
        }
        Ok(f)
    };
    open().map(Some).map_err(|e| anyhow::anyhow!("cannot open {}: {e}", p.display()))
}

/// One CSV line, written with a single write(2): a node killed (SIGKILL) between the pieces
/// of a formatted `writeln!` on a file left half a line, which a resumed run appending to the
/// same file then glued to its first line.
pub fn csv_line(f: &mut std::fs::File, line: std::fmt::Arguments) -> std::io::Result<()> {
    let mut s = line.to_string();
    s.push('\n');
    f.write_all(s.as_bytes())
}

/// A log that does not end with a newline ends with the torn line of a node that was killed
/// while writing it (or cut by a full disk): the step it describes never completed, so a run
/// that appends (a resumed one) drops it first, and says so.
fn drop_torn_line(p: &std::path::Path) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    // Only the last byte is read unless the line is torn: a resumed run's log can be large.
    let Ok(mut f) = std::fs::File::open(p) else { return Ok(()) };
    let len = f.metadata()?.len();
    let mut last = [0u8];
    if len == 0 || (f.seek(SeekFrom::Start(len - 1)).is_ok() && f.read_exact(&mut last).is_ok() && last[0] == b'\n') {
        return Ok(());
    }
    let Ok(bytes) = std::fs::read(p) else { return Ok(()) };
    if bytes.is_empty() || bytes.ends_with(b"\n") {
        return Ok(());
    }
    let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    tracing::warn!("{}: dropping its torn last line {:?} (a node stopped while writing it)", p.display(), String::from_utf8_lossy(&bytes[keep..]));
    std::fs::OpenOptions::new().write(true).open(p)?.set_len(keep as u64)
}

/// Batch rows per training Q-values message: at most `part_floats` Q-values
/// ([`TRAINING_MSG_FLOATS`] by default), whole rows, at least one.
fn rows_per_part(n_joint: usize, part_floats: u32) -> usize {
    (part_floats as usize / n_joint).max(1)
}

/// Column names of the agent's per-episode CSV for n agents.
pub fn csv_header(n: usize) -> String {
    let r: Vec<String> = (0..n).map(|i| format!("return_{i}")).collect();
    let outcomes: Vec<String> = outcome_words().map(|w| format!("outcome_{w}")).collect();
    format!("episode,steps,{},total,epsilon,explored,no_pure_nash,updates,mean_loss,wall_s,mean_nash_conv,mean_q,{}", r.join(","), outcomes.join(","))
}

impl AgentNode {
    fn id(&self) -> usize {
        self.args.agent_id
    }

    fn main(&mut self) -> Result<(), WaitError> {
        self.wait_start()?;
        self.wait_peers()?;
        // The sim (its START) and every other agent (its status) have been heard: only their
        // participants speak for them from now on.
        self.s.pins.lock();
        self.s.set_state(NodeStatus::STATE_READY, "");
        // The sim's silence is measured from the last thing heard from it (or the end of our
        // own work on its last state), not from any message: other agents' heartbeats must not
        // keep this wait alive when the sim is gone.
        let mut sim_heard = Instant::now();
        loop {
            if self.finished {
                return Ok(());
            }
            let deadline = sim_heard + self.idle_timeout();
            match self.s.next(deadline)? {
                Some(Incoming::Sim(m)) => {
                    self.on_sim(m)?;
                    sim_heard = Instant::now();
                }
                Some(Incoming::Q(m)) => {
                    let store = self.store.as_mut().expect("started");
                    self.s.file_q(store, m);
                }
                Some(Incoming::Control(c)) => {
                    self.on_control(c)?;
                    sim_heard = Instant::now();
                }
                Some(_) => {}
                None => {
                    let (e, t) = self.last_sim.unwrap_or((self.episodes, 0));
                    return Err(WaitError::Timeout(format!(
                        "timed out after {:.1} s waiting for the sim's state on {} (run {:?}, after episode {e} step {t})",
                        self.idle_timeout().as_secs_f64(),
                        self.s.dds.topic_name(Topic::SimState),
                        self.s.args.run_id
                    )));
                }
            }
            // Between steps, a peer that finished the run is no failure (the sim's STOP follows).
            if let Some(e) = self.s.peer_error_where(|p| p.role == Role::Agent || p.role.is_sim(), "", |_, r| r != Some(StopReason::Finished)) {
                if !self.finished {
                    return Err(e);
                }
            }
        }
    }

    /// Between steps the sim may be slow (MuJoCo, or another agent's training): allow more.
    fn idle_timeout(&self) -> Duration {
        self.s.args.peer_timeout() * 2
    }

    fn wait_start(&mut self) -> Result<(), WaitError> {
        self.s.set_state(NodeStatus::STATE_WAITING, "waiting for the sim's START");
        let deadline = Instant::now() + self.s.args.start_timeout();
        loop {
            match self.s.next(deadline)? {
                Some(Incoming::Control(c)) if c.command == EpisodeControl::START => return self.on_start(c),
                Some(Incoming::Control(c)) if c.command == EpisodeControl::STOP => {
                    return Err(WaitError::PeerFailed(format!("the sim stopped the run before it started: {}", c.reason)))
                }
                Some(_) => {}
                None => {
                    return Err(WaitError::Timeout(format!(
                        "timed out after {:.1} s waiting for the sim's START on {} (run {:?}, domain {}); {}",
                        self.s.args.start_timeout().as_secs_f64(),
                        self.s.dds.topic_name(Topic::EpisodeControl),
                        self.s.args.run_id,
                        self.s.dds.domain_id,
                        self.s.heard()
                    )))
                }
            }
        }
    }

    fn on_start(&mut self, c: EpisodeControl) -> Result<(), WaitError> {
        let spec: EnvSpec = serde_json::from_str(&c.spec_json)
            .map_err(|e| WaitError::Fatal(format!("the sim's START has an unreadable environment spec: {e}")))?;
        if self.id() >= spec.n_agents() {
            return Err(WaitError::Fatal(format!("agent id {} out of range: {} has agents 0..{}", self.id(), spec.name, spec.n_agents())));
        }
        let agent = match &self.args.resume {
            Some(p) => Agent::load_checkpoint(p, self.id(), &spec, &self.cfg).map_err(|e| WaitError::Fatal(e.to_string()))?,
            None => Agent::new(self.id(), &spec, &self.cfg).map_err(|e| WaitError::Fatal(e.to_string()))?,
        };
        // A reader keeps the topic's last `depth` samples: every agent's training parts and
        // acting Q-values around one step must fit, or the oldest are lost before they are taken.
        let n_joint: usize = spec.action_sizes.iter().product();
        let parts = self.cfg.batch_size.div_ceil(rows_per_part(n_joint, self.args.training_part_floats));
        let in_flight = spec.n_agents() * (parts + 2);
        if in_flight > Topic::QValues.depth() {
            return Err(WaitError::Fatal(format!(
                "{} agents x ({parts} training parts (batch {} x {n_joint} joint actions at --training-part-floats {}) + 2 acting \
                 messages) = {in_flight} q_values messages in flight, more than the topic's history depth {}; raise --training-part-floats",
                spec.n_agents(),
                self.cfg.batch_size,
                self.args.training_part_floats,
                Topic::QValues.depth()
            )));
        }
        let done = agent.counters().episodes;
        if !self.args.eval && c.episode != done {
            return Err(WaitError::Fatal(format!(
                "the sim starts at episode {} but this agent has completed {done} episodes{}; start the sim with --start-episode {done}",
                c.episode,
                self.args.resume.as_ref().map(|p| format!(" (checkpoint {})", p.display())).unwrap_or_default()
            )));
        }
        tracing::info!(
            "agent {}: {} with {} agents, actions {:?}, state {}; {}, seed {}, from episode {}{}",
            self.id(),
            spec.name,
            spec.n_agents(),
            spec.action_sizes,
            spec.state_dim,
            self.cfg.method.describe(),
            self.cfg.seed,
            c.episode,
            if self.args.eval { " (greedy evaluation)" } else { "" }
        );
        self.csv = open_csv(self.args.csv.as_ref(), &csv_header(spec.n_agents()))
            .map_err(|e| WaitError::Fatal(format!("per-episode CSV: {e}")))?;
        if let Some(dir) = &self.args.tensorboard {
            self.tensorboard = Some(qvec_tensorboard::EventWriter::create(dir, c.episode).map_err(|e| WaitError::Fatal(format!("TensorBoard: {e}")))?);
        }
        self.store = Some(QStore::new(Shape::new(&spec.action_sizes, spec.state_dim), self.cfg.batch_size));
        self.episodes = c.episode;
        self.spec = Some(spec);
        self.step = Some(AgentStep::new(agent, !self.args.eval));
        self.s.status.episode = c.episode;
        Ok(())
    }

    /// Ready once every other agent of the run has been heard from (its status), so that the
    /// first exchange is not lost to discovery.
    fn wait_peers(&mut self) -> Result<(), WaitError> {
        let n = self.spec.as_ref().expect("started").n_agents();
        let deadline = Instant::now() + self.s.args.start_timeout();
        let mut last_announce = Instant::now();
        loop {
            let missing: Vec<usize> =
                (0..n).filter(|&i| i != self.id() && !self.s.peers.contains_key(&PeerId::agent(i))).collect();
            if missing.is_empty() {
                return Ok(());
            }
            if last_announce.elapsed() > Duration::from_millis(200) {
                self.s.publish_status();
                last_announce = Instant::now();
            }
            match self.s.recv_raw((Instant::now() + Duration::from_millis(100)).min(deadline))? {
                Some(m @ (Incoming::Sim(_) | Incoming::Q(_))) => self.s.deferred.push_back(m),
                Some(Incoming::Control(c)) if c.command == EpisodeControl::STOP => self.s.deferred.push_back(Incoming::Control(c)),
                _ => {}
            }
            if Instant::now() >= deadline {
                return Err(WaitError::Timeout(format!(
                    "timed out after {:.1} s waiting for agents {missing:?} to appear on {}; {}",
                    self.s.args.start_timeout().as_secs_f64(),
                    self.s.dds.topic_name(Topic::NodeStatus),
                    self.s.heard()
                )));
            }
        }
    }

    fn on_control(&mut self, c: EpisodeControl) -> Result<(), WaitError> {
        match c.command {
            EpisodeControl::STOP => match StopReason::from_wire(&c.reason) {
                Some(StopReason::Finished) => {
                    // STOP and the last state come from two writers: finish only once every
                    // episode of the run has been played here too.
                    if self.episodes < c.episodes {
                        self.stop_at = Some(c.episodes);
                    } else {
                        tracing::info!("agent {}: the sim finished the run after episode {}", self.id(), c.episode);
                        self.finished = true;
                    }
                    Ok(())
                }
                Some(StopReason::Interrupted) => {
                    tracing::info!("agent {}: the sim was interrupted; stopping", self.id());
                    Err(WaitError::Interrupted)
                }
                _ => Err(WaitError::PeerFailed(format!("the sim stopped the run: {}", c.reason))),
            },
            _ => Ok(()),
        }
    }

    fn on_sim(&mut self, m: SimState) -> Result<(), WaitError> {
        let shape = self.store.as_ref().expect("started").shape.clone();
        if let Err(e) = validate_sim(&m, &shape) {
            self.s.counters.malformed_rejected += 1;
            tracing::warn!("agent {}: rejected {e}", self.id());
            return Ok(());
        }
        let pos = (m.episode, m.step);
        if let Some(last) = self.last_sim {
            if pos == last {
                // The sim repeats a state when a step stalls: answer with what was sent.
                self.s.counters.duplicates_ignored += 1;
                if let Some(sent) = &self.sent {
                    if (sent.episode, sent.step) == pos {
                        for q in &sent.q {
                            let _ = self.q_pub.publish(q.clone());
                        }
                        if let Some(a) = &sent.action {
                            let _ = self.action_pub.publish(a.clone());
                        }
                    }
                }
                return Ok(());
            }
            if pos < last {
                self.s.counters.stale_ignored += 1;
                return Ok(());
            }
        }
        self.last_sim = Some(pos);
        self.sent = Some(Sent { episode: m.episode, step: m.step, q: Vec::new(), action: None });
        self.s.status.episode = m.episode;
        self.s.status.step = m.step;
        if m.step == 0 {
            self.episode_started = Instant::now();
        } else {
            self.s.status.steps_total += 1;
        }
        let applied: Vec<usize> = m.applied_actions.iter().map(|&a| a as usize).collect();
        let obs = Observation {
            episode: m.episode,
            step: m.step,
            state: &m.observation,
            applied: &applied,
            rewards: &m.rewards,
            terminal: m.terminal,
            done: m.done,
        };
        let mut need = self.routine().observe(&obs).map_err(|e| WaitError::Fatal(e.to_string()))?;
        loop {
            need = match need {
                Need::TrainingQ { update, batch_digest, mine } => {
                    let all = self.exchange_training(&m, update, batch_digest, mine)?;
                    let digests: Vec<u64> = all.iter().map(|q| q.batch_digest).collect();
                    let tables: Vec<Vec<f32>> = all.into_iter().map(|q| q.values).collect();
                    self.s.status.updates = update;
                    self.routine().learn(&tables, Some(&digests)).map_err(|e| WaitError::Fatal(e.to_string()))?
                }
                Need::ActingQ { mine } => {
                    let (decision, negotiation) = self.exchange_acting(&m, mine)?;
                    self.send_action(&m, &decision, Some(negotiation))?;
                    self.routine().acted().map_err(|e| WaitError::Fatal(e.to_string()))?
                }
                Need::Act(decision) => {
                    self.send_action(&m, &decision, None)?;
                    self.routine().acted().map_err(|e| WaitError::Fatal(e.to_string()))?
                }
                Need::EpisodeEnd(record) => return self.end_episode(record),
                Need::NextState => return Ok(()),
            };
        }
    }

    fn routine(&mut self) -> &mut AgentStep {
        self.step.as_mut().expect("started")
    }

    /// Publish this agent's training Q-values in parts of at most `--training-part-floats` values and gather every agent's.
    fn exchange_training(&mut self, m: &SimState, update: u64, digest: u64, values: Vec<f32>) -> Result<Vec<QValues>, WaitError> {
        let id = self.id();
        let n_joint = self.routine().agent().q_space().len();
        let b = values.len() / n_joint;
        let rows_per_msg = rows_per_part(n_joint, self.args.training_part_floats);
        for first in (0..b).step_by(rows_per_msg) {
            let rows = rows_per_msg.min(b - first);
            self.publish_q(QValues {
                header: Header::now(),
                run_id: self.s.args.run_id.clone(),
                agent_id: id as u32,
                episode: m.episode,
                step: m.step,
                round: update,
                kind: QValues::KIND_TRAINING,
                batch_digest: digest,
                batch_size: b as u32,
                row_offset: first as u32,
                rows: rows as u32,
                n_joint: n_joint as u32,
                values: values[first * n_joint..(first + rows) * n_joint].to_vec(),
            })?;
        }
        let timeout = self.s.args.peer_timeout();
        self.s.gather_q(self.store.as_mut().expect("started"), QKey::training(m.episode, m.step, update), timeout)
    }

    fn publish_q(&mut self, msg: QValues) -> Result<(), WaitError> {
        // Our own message goes into our store directly: our participant does not match our own
        // writer on this topic (Session::new), so no echo costs a delivery.
        self.q_pub
            .publish(msg.clone())
            .map_err(|e| WaitError::Fatal(format!("cannot publish Q-values on {}: {e:?}", self.s.dds.topic_name(Topic::QValues))))?;
        if let Some(sent) = self.sent.as_mut() {
            sent.q.push(msg.clone());
        }
        let store = self.store.as_mut().expect("started");
        let filed = store.file(msg);
        debug_assert_eq!(filed, crate::inbox::Filed::Stored);
        Ok(())
    }

    /// The acting exchange at s_t: publish, gather every agent's, decide (and how long the
    /// exchange took).
    fn exchange_acting(&mut self, m: &SimState, values: Vec<f32>) -> Result<(Decision, Duration), WaitError> {
        let id = self.id();
        let msg = QValues::acting(&self.s.args.run_id, id as u32, m.episode, m.step, values);
        let t0 = Instant::now();
        match (self.args.fault, m.episode) {
            (Some(f @ (Fault::ShortActingQ | Fault::NanActingQ)), 0) => {
                // A test's fault: a bad message from this agent's own (pinned) participant first.
                let mut bad = msg.clone();
                match f {
                    Fault::ShortActingQ => drop(bad.values.pop()),
                    _ => bad.values[0] = f32::NAN,
                }
                self.q_pub.publish(bad).map_err(|e| WaitError::Fatal(format!("cannot publish Q-values: {e:?}")))?;
            }
            (Some(f @ (Fault::HangInDds | Fault::HangDeaf)), 1) => hang_in_dds(f == Fault::HangDeaf),
            _ => {}
        }
        self.publish_q(msg)?;
        let timeout = self.s.args.peer_timeout();
        let all = self.s.gather_q(self.store.as_mut().expect("started"), QKey::acting(m.episode, m.step), timeout)?;
        let negotiation = t0.elapsed();
        let tables: Vec<Vec<f32>> = all.into_iter().map(|q| q.values).collect();
        let decision = self.routine().decide(&tables).map_err(|e| WaitError::Fatal(e.to_string()))?;
        Ok((decision, negotiation))
    }

    /// Publish this agent's component of the decision at s_t (`negotiation`: the acting
    /// exchange's time, for the latency log; none for an independent learner).
    fn send_action(&mut self, m: &SimState, decision: &Decision, negotiation: Option<Duration>) -> Result<(), WaitError> {
        let id = self.id();
        let label = self.spec.as_ref().and_then(|s| s.action_labels.get(id)).and_then(|l| l.get(decision.own)).cloned().unwrap_or_default();
        // An independent learner computes no joint action: it sends none (AgentAction.msg).
        let exchanges = self.routine().agent().exchanges();
        let action = AgentAction {
            header: Header::now(),
            run_id: self.s.args.run_id.clone(),
            agent_id: id as u32,
            episode: m.episode,
            step: m.step,
            action: decision.own as u32,
            action_label: label,
            joint_index: if exchanges { decision.joint as u64 } else { 0 },
            joint_actions: if exchanges { decision.actions.iter().map(|&a| a as u32).collect() } else { Vec::new() },
            explored: decision.explored,
            epsilon: decision.epsilon,
            outcome: wire_outcome(decision.outcome.kind).wire().to_string(),
            nash_conv: decision.nash_conv,
        };
        self.action_pub
            .publish(action.clone())
            .map_err(|e| WaitError::Fatal(format!("cannot publish the action on {}: {e:?}", self.s.dds.topic_name(Topic::AgentAction))))?;
        if let (Some(f), Some(p), Some(negotiation)) = (self.latency.as_mut(), &self.args.latency_csv, negotiation) {
            csv_line(f, format_args!("{},{},{}", m.episode, m.step, negotiation.as_micros()))
                .map_err(|e| WaitError::Fatal(format!("cannot write {}: {e}", p.display())))?;
        }
        if let Some(sent) = self.sent.as_mut() {
            sent.action = Some(action);
        }
        if self.s.status.state != NodeStatus::STATE_RUNNING {
            self.s.set_state(NodeStatus::STATE_RUNNING, "");
        }
        Ok(())
    }

    fn end_episode(&mut self, rec: EpisodeRecord) -> Result<(), WaitError> {
        let e = rec.episode;
        self.episodes = e + 1;
        if self.stop_at.is_some_and(|n| self.episodes >= n) {
            tracing::info!("agent {}: the sim finished the run after episode {e}", self.id());
            self.finished = true;
        }
        if let (Some(f), Some(p)) = (self.csv.as_mut(), &self.args.csv) {
            let returns: Vec<String> = rec.returns.iter().map(|r| format!("{r}")).collect();
            csv_line(
                f,
                format_args!(
                    "{e},{},{},{},{},{},{},{},{},{:.3},{},{},{}",
                    rec.steps,
                    returns.join(","),
                    rec.total_return(),
                    rec.epsilon,
                    rec.explored,
                    rec.no_pure_nash,
                    rec.updates,
                    rec.mean_loss,
                    self.episode_started.elapsed().as_secs_f64(),
                    rec.mean_nash_conv,
                    rec.mean_q,
                    rec.outcomes.map(|c| c.to_string()).join(",")
                ),
            )
            .and_then(|()| f.flush())
            .map_err(|e| WaitError::Fatal(format!("cannot write {}: {e}", p.display())))?;
        }
        if let Some(tb) = self.tensorboard.as_mut() {
            let i = self.args.agent_id;
            let mut scalars = vec![
                ("episode/return", rec.returns[i]),
                ("episode/total_return", rec.total_return()),
                ("episode/steps", rec.steps as f64),
                ("train/loss", rec.mean_loss),
                ("train/updates", rec.updates as f64),
                ("train/mean_q", rec.mean_q),
                ("explore/epsilon", rec.epsilon),
                ("explore/explored_steps", rec.explored as f64),
                ("operator/mean_nash_conv", rec.mean_nash_conv),
            ];
            let tags: Vec<String> = outcome_words().map(|w| format!("operator/outcome_{w}")).collect();
            scalars.extend(tags.iter().map(String::as_str).zip(rec.outcomes.map(|c| c as f64)));
            tb.scalars(e, &scalars).map_err(|err| WaitError::Fatal(format!("agent {i}: {err}")))?;
        }
        tracing::debug!("agent {}: episode {e} returns {:?} total {}", self.id(), rec.returns, rec.total_return());
        if !self.args.eval && self.args.checkpoint_every > 0 && (e + 1) % self.args.checkpoint_every == 0 {
            if let Some(dir) = &self.args.checkpoint_dir {
                let p = dir.join(format!("agent{}-ep{:06}.ckpt", self.id(), e + 1));
                self.step
                    .as_ref()
                    .expect("started")
                    .agent()
                    .save_checkpoint(&p)
                    .map_err(|err| WaitError::Fatal(format!("cannot write a checkpoint: {err}")))?;
            }
        }
        Ok(())
    }

    /// Save what there is to save and say goodbye, whatever the outcome. A file that cannot be
    /// written (exit checkpoint, weights, the CSVs' last rows) fails the node, naming the file:
    /// nothing it had to keep is lost silently.
    fn finish(mut self, result: &Result<(), WaitError>) -> anyhow::Result<AgentExit> {
        let saving = crate::stop::doing("writing its exit checkpoint and files", "");
        let mut saved: Result<(), String> = self.flush_csvs();
        let agent = self.step.as_ref().map(|s| s.agent());
        if let (Some(agent), false) = (agent, self.args.eval) {
            if let Some(dir) = &self.args.checkpoint_dir {
                let p = dir.join(format!("agent{}-last.ckpt", self.id()));
                if let Err(e) = agent.save_checkpoint(&p) {
                    saved = saved.and(Err(format!("cannot write the exit checkpoint: {e}")));
                }
            }
        }
        if let (Some(agent), Some(p)) = (agent, &self.args.weights_out) {
            if let Err(e) = write_file(p, &agent.weights_bytes()) {
                saved = saved.and(Err(format!("cannot write the weights: {e}")));
            }
        }
        drop(saving);
        let (state, reason, out) = match (result, saved) {
            (Ok(()), Ok(())) => (NodeStatus::STATE_STOPPED, StopReason::Finished, Ok(AgentExit::Finished)),
            (Err(WaitError::Interrupted), Ok(())) => (NodeStatus::STATE_STOPPED, StopReason::Interrupted, Ok(AgentExit::Interrupted)),
            (Ok(()) | Err(WaitError::Interrupted), Err(e)) => (NodeStatus::STATE_ERROR, StopReason::Failed(e.clone()), Err(anyhow::anyhow!("agent {}: {e}", self.id()))),
            (Err(e), _) => (NodeStatus::STATE_ERROR, StopReason::Failed(e.to_string()), Err(anyhow::anyhow!("agent {}: {e}", self.id()))),
        };
        if let Some(a) = agent {
            tracing::info!(
                "agent {}: {} after {} episodes, {} steps, {} updates (weights {:016x}); ignored: {} other-run, {} stale, {} duplicate, {} foreign; rejected {} malformed",
                self.id(),
                reason,
                a.counters().episodes,
                a.counters().env_steps,
                a.counters().updates,
                a.weights_digest(),
                self.s.counters.other_run_ignored,
                self.s.counters.stale_ignored,
                self.s.counters.duplicates_ignored,
                self.s.counters.foreign_ignored,
                self.s.counters.malformed_rejected
            );
        }
        self.s.set_state(state, &reason.wire());
        self.s.linger();
        let _closing = crate::stop::doing("closing its DDS endpoints", "");
        drop(self);
        out
    }

    /// Flushes the per-episode and latency CSVs to the disk.
    fn flush_csvs(&mut self) -> Result<(), String> {
        for (f, p) in [(self.csv.as_mut(), &self.args.csv), (self.latency.as_mut(), &self.args.latency_csv)] {
            if let (Some(f), Some(p)) = (f, p) {
                f.flush().and_then(|()| f.sync_all()).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
            }
        }
        Ok(())
    }
}

/// The wire names of the outcome kinds in [`qvec_core::OutcomeKind::ALL`] order: the order of
/// an [`EpisodeRecord`]'s outcome counts, as the CSV columns and TensorBoard tags name them.
fn outcome_words() -> impl Iterator<Item = &'static str> {
    qvec_core::OutcomeKind::ALL.into_iter().map(|k| wire_outcome(k).wire())
}

/// The wire name of the operator's outcome ([`qvec_msgs::OutcomeKind`]'s table).
fn wire_outcome(k: qvec_core::OutcomeKind) -> qvec_msgs::OutcomeKind {
    match k {
        qvec_core::OutcomeKind::Unique => qvec_msgs::OutcomeKind::Unique,
        qvec_core::OutcomeKind::Tie => qvec_msgs::OutcomeKind::Tie,
        qvec_core::OutcomeKind::NoPureNash => qvec_msgs::OutcomeKind::NoPureNash,
        qvec_core::OutcomeKind::Mixed => qvec_msgs::OutcomeKind::Mixed,
    }
}

/// Writes a whole file and flushes it to the disk; the error names the file.
pub fn write_file(p: &std::path::Path, bytes: &[u8]) -> Result<(), String> {
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(p)?;
        f.write_all(bytes)?;
        f.sync_all()
    };
    write().map_err(|e| format!("{}: {e}", p.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log left with half a line (its node killed while writing) is cut back to its last
    /// complete line before a resumed run appends, so the two runs' lines never merge.
    #[test]
    fn appending_drops_a_torn_last_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("joints.csv");
        std::fs::write(&p, "episode,step,joint\n0,0,3\n0,1,2\n0,2").unwrap();
        let mut f = open_csv(Some(&p), "episode,step,joint").unwrap().unwrap();
        csv_line(&mut f, format_args!("0,2,{}", 1)).unwrap();
        drop(f);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "episode,step,joint\n0,0,3\n0,1,2\n0,2,1\n");
        // A complete file is left as it is; a fresh one gets its header.
        let mut f = open_csv(Some(&p), "episode,step,joint").unwrap().unwrap();
        csv_line(&mut f, format_args!("0,3,0")).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "episode,step,joint\n0,0,3\n0,1,2\n0,2,1\n0,3,0\n");
        let q = dir.path().join("new.csv");
        drop(open_csv(Some(&q), "a,b").unwrap());
        assert_eq!(std::fs::read_to_string(&q).unwrap(), "a,b\n");
    }
}

/// A test's fault: the node's thread stops for good where a write of the acting Q-values would
/// be in DDS, deaf to SIGINT and SIGTERM too if `deaf`.
fn hang_in_dds(deaf: bool) -> ! {
    if deaf {
        // SAFETY: replaces the process's dispositions of two signals; nothing else runs here.
        unsafe {
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            libc::signal(libc::SIGTERM, libc::SIG_IGN);
        }
    }
    tracing::warn!("agent: fault injected: blocking for ever in a DDS write{}", if deaf { ", signals ignored" } else { "" });
    let _doing = crate::stop::doing("writing to DDS on", Topic::QValues.base_name());
    loop {
        std::thread::park();
    }
}
