//! The agent node: one arm, its private networks (qvec_core::Agent), and its side of the
//! lock-step protocol.
//!
//! Per SimState(e, t) of the run, in this order (the in-process runner's order):
//! 1. if t > 0: check the joint action the sim applied is the one this agent computed for t-1,
//!    store the transition with this agent's reward, and if an update is due publish
//!    Q^i_phi(batch next states) (TRAINING, round = update), gather every agent's, learn;
//! 2. if the episode is not over: publish Q^i_phi(s_t) (ACTING), gather every agent's, decide
//!    a_t with the shared draws, publish only this agent's component (AgentAction).
//! A repeated SimState (the sim resends when a step stalls) is answered with the same messages.

use crate::protocol::{validate_sim, QKey, QStore, Shape};
use crate::session::{RunArgs, Session, WaitError};
use crate::{batch_digest, digest_hex, Incoming, Topic};
use qvec_core::dqn::{Agent, Config, Decision, Transition};
use qvec_core::env::EnvSpec;
use qvec_msgs::{AgentAction, EpisodeControl, Header, NodeStatus, QValues, SimState};
use ros2_client::Publisher;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug, clap::Parser)]
#[command(name = "agent", about = "One Q-vector DQN agent (one arm) of a qvec-arms run, over DDS.")]
pub struct AgentArgs {
    /// This agent's index (0 = left arm).
    #[arg(long)]
    pub agent_id: usize,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Folder for checkpoints (agent<i>-ep<E>.ckpt after episode E, agent<i>-last.ckpt at exit).
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// Checkpoint every this many episodes (0: only at exit).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Continue from this checkpoint (the sim must start at the episode after it).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Greedy evaluation: no exploration, no learning (use with --resume).
    #[arg(long)]
    pub eval: bool,
    /// Per-episode CSV of returns (all agents and total), epsilon, updates, loss.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write Agent::weights_bytes() here at exit (bitwise comparisons).
    #[arg(long)]
    pub weights_out: Option<PathBuf>,
    /// Per-step negotiation latencies (microseconds) to this CSV (benchmarks).
    #[arg(long)]
    pub latency_csv: Option<PathBuf>,
}

impl AgentArgs {
    pub fn load_config(&self) -> anyhow::Result<Config> {
        self.cfg.load()
    }
}

/// Values per TRAINING message (about 1 KB of f32).
pub const TRAINING_MSG_FLOATS: usize = 256;

/// What this agent sent for the latest SimState, re-sent if the sim repeats it.
struct Sent {
    episode: u64,
    step: u64,
    q: Vec<QValues>,
    action: Option<AgentAction>,
}

struct Pending {
    episode: u64,
    step: u64,
    state: Vec<f32>,
    decision: Decision,
}

struct EpisodeStats {
    returns: Vec<f64>,
    steps: u64,
    explored: u64,
    no_pure_nash: u64,
    updates: u64,
    loss_sum: f64,
    epsilon: f64,
    started: Instant,
}

impl EpisodeStats {
    fn new(n: usize) -> Self {
        Self { returns: vec![0.0; n], steps: 0, explored: 0, no_pure_nash: 0, updates: 0, loss_sum: 0.0, epsilon: 0.0, started: Instant::now() }
    }
}

struct AgentNode {
    args: AgentArgs,
    cfg: Config,
    q_pub: Publisher<QValues>,
    action_pub: Publisher<AgentAction>,
    agent: Option<Agent>,
    spec: Option<EnvSpec>,
    store: Option<QStore>,
    episodes: u64,
    pending: Option<Pending>,
    sent: Option<Sent>,
    last_sim: Option<(u64, u64)>,
    stats: Option<EpisodeStats>,
    csv: Option<std::fs::File>,
    latency: Option<std::fs::File>,
    finished: bool,
    /// The sim said "finished" at this episode count before this agent got there.
    stop_at: Option<u64>,
    // Last: dropped after the publishers above.
    s: Session,
}

pub enum Outcome {
    Finished,
    Interrupted,
}

/// Run an agent node to the end of the run. Errors carry the reason (also published).
pub fn run(args: AgentArgs) -> anyhow::Result<Outcome> {
    let cfg = args.load_config()?;
    let name = format!("agent_{}", args.agent_id);
    let mut s = Session::new(args.run.clone(), "agent", args.agent_id as i32, &name)?;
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
        agent: None,
        spec: None,
        store: None,
        episodes: 0,
        pending: None,
        sent: None,
        last_sim: None,
        stats: None,
        csv: None,
        latency,
        finished: false,
        stop_at: None,
    };
    let result = node.main();
    node.finish(&result)
}

fn open_csv(p: Option<&PathBuf>, header: &str) -> anyhow::Result<Option<std::fs::File>> {
    let Some(p) = p else { return Ok(None) };
    if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)?;
    }
    let fresh = !p.exists() || std::fs::metadata(p)?.len() == 0;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(p)
        .map_err(|e| anyhow::anyhow!("cannot open {}: {e}", p.display()))?;
    if fresh && !header.is_empty() {
        writeln!(f, "{header}")?;
    }
    Ok(Some(f))
}

/// Column names of the agent's per-episode CSV for n agents.
pub fn csv_header(n: usize) -> String {
    let r: Vec<String> = (0..n).map(|i| format!("return_{i}")).collect();
    format!("episode,steps,{},total,epsilon,explored,no_pure_nash,updates,mean_loss,wall_s", r.join(","))
}

impl AgentNode {
    fn id(&self) -> usize {
        self.args.agent_id
    }

    fn main(&mut self) -> Result<(), WaitError> {
        self.wait_start()?;
        self.wait_peers()?;
        self.s.set_state(NodeStatus::STATE_READY, "");
        loop {
            if self.finished {
                return Ok(());
            }
            let deadline = Instant::now() + self.idle_timeout();
            match self.s.next(deadline)? {
                Some(Incoming::Sim(m)) => self.on_sim(m)?,
                Some(Incoming::Q(m)) => {
                    let store = self.store.as_mut().expect("started");
                    self.s.file_q(store, m);
                }
                Some(Incoming::Control(c)) => self.on_control(c)?,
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
            if let Some(e) = self.s.peer_error_where(&["agent", "sim"], "", |s| s.reason != "finished") {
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
                        "timed out after {:.1} s waiting for the sim's START on {} (run {:?}, domain {})",
                        self.s.args.start_timeout().as_secs_f64(),
                        self.s.dds.topic_name(Topic::EpisodeControl),
                        self.s.args.run_id,
                        self.s.dds.domain_id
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
        let done = agent.counters().episodes;
        if !self.args.eval && c.episode != done {
            return Err(WaitError::Fatal(format!(
                "the sim starts at episode {} but this agent has completed {done} episodes{}; start the sim with --start-episode {done}",
                c.episode,
                self.args.resume.as_ref().map(|p| format!(" (checkpoint {})", p.display())).unwrap_or_default()
            )));
        }
        tracing::info!(
            "agent {}: {} with {} agents, actions {:?}, state {}; operator {}, seed {}, from episode {}{}",
            self.id(),
            spec.name,
            spec.n_agents(),
            spec.action_sizes,
            spec.state_dim,
            self.cfg.operator,
            self.cfg.seed,
            c.episode,
            if self.args.eval { " (greedy evaluation)" } else { "" }
        );
        self.csv = open_csv(self.args.csv.as_ref(), &csv_header(spec.n_agents()))
            .map_err(|e| WaitError::Fatal(format!("per-episode CSV: {e}")))?;
        self.store = Some(QStore::new(Shape::new(&spec.action_sizes, spec.state_dim), self.cfg.batch_size));
        self.episodes = c.episode;
        self.spec = Some(spec);
        self.agent = Some(agent);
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
                (0..n).filter(|&i| i != self.id() && !self.s.peers.contains_key(&("agent".to_string(), i as i32))).collect();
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
                    "timed out after {:.1} s waiting for agents {missing:?} to appear on {}",
                    self.s.args.start_timeout().as_secs_f64(),
                    self.s.dds.topic_name(Topic::NodeStatus)
                )));
            }
        }
    }

    fn on_control(&mut self, c: EpisodeControl) -> Result<(), WaitError> {
        match c.command {
            EpisodeControl::STOP => {
                if c.reason == "finished" {
                    // STOP and the last state come from two writers: finish only once every
                    // episode of the run has been played here too.
                    if self.episodes < c.episodes && !self.args.eval {
                        self.stop_at = Some(c.episodes);
                    } else {
                        tracing::info!("agent {}: the sim finished the run after episode {}", self.id(), c.episode);
                        self.finished = true;
                    }
                    Ok(())
                } else if c.reason.starts_with("interrupted") {
                    tracing::info!("agent {}: the sim was interrupted; stopping", self.id());
                    Err(WaitError::Interrupted)
                } else {
                    Err(WaitError::PeerFailed(format!("the sim stopped the run: {}", c.reason)))
                }
            }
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
            if self.pending.is_some() {
                return Err(WaitError::Fatal(format!(
                    "the sim reset to episode {} while this agent's action for episode {} step {} had no result",
                    m.episode,
                    self.pending.as_ref().unwrap().episode,
                    self.pending.as_ref().unwrap().step
                )));
            }
            if m.episode != self.episodes && !self.args.eval {
                return Err(WaitError::Fatal(format!(
                    "the sim started episode {} but this agent expected episode {}",
                    m.episode, self.episodes
                )));
            }
            self.stats = Some(EpisodeStats::new(shape.n_agents));
        } else {
            self.on_result(&m)?;
        }
        if m.done {
            self.end_episode(&m)?;
            return Ok(());
        }
        self.act(&m)
    }

    /// The result of this agent's last action: check, store, train.
    fn on_result(&mut self, m: &SimState) -> Result<(), WaitError> {
        let Some(p) = self.pending.take() else {
            return Err(WaitError::Fatal(format!(
                "got the sim's result for episode {} step {} but this agent sent no action for step {}",
                m.episode,
                m.step,
                m.step - 1
            )));
        };
        if (p.episode, p.step + 1) != (m.episode, m.step) {
            return Err(WaitError::Fatal(format!(
                "the sim moved to episode {} step {} but this agent's last action was for episode {} step {}",
                m.episode, m.step, p.episode, p.step
            )));
        }
        let applied: Vec<usize> = m.applied_actions.iter().map(|&a| a as usize).collect();
        if applied != p.decision.actions {
            return Err(WaitError::Fatal(format!(
                "agents disagree: the sim applied joint action {applied:?} at episode {} step {} but agent {} computed {:?}",
                p.episode,
                p.step,
                self.id(),
                p.decision.actions
            )));
        }
        let stats = self.stats.as_mut().expect("episode started");
        for (i, r) in m.rewards.iter().enumerate() {
            stats.returns[i] += *r as f64;
        }
        stats.steps += 1;
        stats.explored += p.decision.explored as u64;
        stats.no_pure_nash += (p.decision.outcome.kind == qvec_core::OutcomeKind::NoPureNash) as u64;
        stats.epsilon = p.decision.epsilon;
        self.s.status.steps_total += 1;
        if self.args.eval {
            return Ok(());
        }
        let id = self.id();
        let agent = self.agent.as_mut().expect("started");
        agent.observe(Transition {
            state: p.state,
            joint: p.decision.joint,
            reward: m.rewards[id],
            next_state: m.observation.clone(),
            terminal: m.terminal,
        });
        let Some(batch) = agent.next_update() else { return Ok(()) };
        let values = agent.q_next(&batch);
        let digest = batch_digest(batch.update, &batch.indices);
        let n_joint = agent.space().len();
        let b = batch.indices.len();
        // About 1 KB per message: larger samples stall RustDDS streams for seconds (docs/nodes.md).
        let rows_per_msg = (TRAINING_MSG_FLOATS / n_joint).max(1);
        let mut parts = Vec::new();
        for first in (0..b).step_by(rows_per_msg) {
            let rows = rows_per_msg.min(b - first);
            parts.push(QValues {
                header: Header::now(),
                run_id: self.s.args.run_id.clone(),
                agent_id: id as u32,
                episode: m.episode,
                step: m.step,
                round: batch.update,
                kind: QValues::KIND_TRAINING,
                batch_digest: digest,
                batch_size: b as u32,
                row_offset: first as u32,
                rows: rows as u32,
                n_joint: n_joint as u32,
                values: values[first * n_joint..(first + rows) * n_joint].to_vec(),
            });
        }
        let key = QKey::training(m.episode, m.step, batch.update);
        for part in parts {
            self.publish_q(part)?;
        }
        let timeout = self.s.args.peer_timeout();
        let all = self.s.gather_q(self.store.as_mut().expect("started"), key, timeout)?;
        if let Some(bad) = all.iter().find(|q| q.batch_digest != digest) {
            return Err(WaitError::Fatal(format!(
                "agents disagree on the replay batch of update {}: agent {} drew batch {:016x}, agent {} drew {digest:016x}",
                batch.update, bad.agent_id, bad.batch_digest, id
            )));
        }
        let tables: Vec<Vec<f32>> = all.into_iter().map(|q| q.values).collect();
        let agent = self.agent.as_mut().expect("started");
        let ls = agent.learn(&batch, &tables);
        let stats = self.stats.as_mut().expect("episode started");
        stats.updates += 1;
        stats.loss_sum += ls.loss;
        self.s.status.updates = ls.update;
        Ok(())
    }

    fn publish_q(&mut self, msg: QValues) -> Result<(), WaitError> {
        // Our own message goes into our store directly (DDS may or may not echo it back; the
        // echo is then a duplicate).
        self.q_pub
            .publish(msg.clone())
            .map_err(|e| WaitError::Fatal(format!("cannot publish Q-values on {}: {e:?}", self.s.dds.topic_name(Topic::QValues))))?;
        if let Some(sent) = self.sent.as_mut() {
            sent.q.push(msg.clone());
        }
        let store = self.store.as_mut().expect("started");
        let filed = store.file(msg);
        debug_assert_eq!(filed, crate::protocol::Filed::Stored);
        Ok(())
    }

    fn act(&mut self, m: &SimState) -> Result<(), WaitError> {
        let id = self.id();
        let agent = self.agent.as_ref().expect("started");
        let values = agent.q_values(&m.observation);
        let msg = QValues {
            header: Header::now(),
            run_id: self.s.args.run_id.clone(),
            agent_id: id as u32,
            episode: m.episode,
            step: m.step,
            round: 0,
            kind: QValues::KIND_ACTING,
            batch_digest: 0,
            batch_size: 1,
            row_offset: 0,
            rows: 1,
            n_joint: values.len() as u32,
            values,
        };
        let t0 = Instant::now();
        self.publish_q(msg)?;
        let timeout = self.s.args.peer_timeout();
        let all = self.s.gather_q(self.store.as_mut().expect("started"), QKey::acting(m.episode, m.step), timeout)?;
        let negotiation = t0.elapsed();
        let tables: Vec<Vec<f32>> = all.into_iter().map(|q| q.values).collect();
        let agent = self.agent.as_ref().expect("started");
        let decision = if self.args.eval {
            let outcome = agent.greedy(&tables, m.episode, m.step);
            Decision { joint: outcome.joint, actions: agent.space().decode(outcome.joint), explored: false, outcome, epsilon: 0.0 }
        } else {
            agent.decide(&tables, m.episode, m.step)
        };
        let label = self
            .spec
            .as_ref()
            .and_then(|s| s.action_labels.get(id))
            .and_then(|l| l.get(decision.actions[id]))
            .cloned()
            .unwrap_or_default();
        let action = AgentAction {
            header: Header::now(),
            run_id: self.s.args.run_id.clone(),
            agent_id: id as u32,
            episode: m.episode,
            step: m.step,
            action: decision.actions[id] as u32,
            action_label: label,
            joint_index: decision.joint as u64,
            joint_actions: decision.actions.iter().map(|&a| a as u32).collect(),
            explored: decision.explored,
            epsilon: decision.epsilon,
            outcome: format!("{:?}", decision.outcome.kind),
        };
        self.action_pub
            .publish(action.clone())
            .map_err(|e| WaitError::Fatal(format!("cannot publish the action on {}: {e:?}", self.s.dds.topic_name(Topic::AgentAction))))?;
        if let Some(f) = self.latency.as_mut() {
            let _ = writeln!(f, "{},{},{}", m.episode, m.step, negotiation.as_micros());
        }
        if let Some(sent) = self.sent.as_mut() {
            sent.action = Some(action);
        }
        self.pending = Some(Pending { episode: m.episode, step: m.step, state: m.observation.clone(), decision });
        if self.s.status.state != NodeStatus::STATE_RUNNING {
            self.s.set_state(NodeStatus::STATE_RUNNING, "");
        }
        Ok(())
    }

    fn end_episode(&mut self, m: &SimState) -> Result<(), WaitError> {
        let e = m.episode;
        if !self.args.eval {
            self.agent.as_mut().expect("started").end_episode();
        }
        self.episodes = e + 1;
        if self.stop_at.is_some_and(|n| self.episodes >= n) {
            tracing::info!("agent {}: the sim finished the run after episode {e}", self.id());
            self.finished = true;
        }
        let stats = self.stats.take().unwrap_or_else(|| EpisodeStats::new(m.rewards.len()));
        let total: f64 = stats.returns.iter().sum();
        if let Some(f) = self.csv.as_mut() {
            let returns: Vec<String> = stats.returns.iter().map(|r| format!("{r}")).collect();
            let mean_loss = if stats.updates > 0 { stats.loss_sum / stats.updates as f64 } else { 0.0 };
            let _ = writeln!(
                f,
                "{e},{},{},{total},{},{},{},{},{mean_loss},{:.3}",
                stats.steps,
                returns.join(","),
                stats.epsilon,
                stats.explored,
                stats.no_pure_nash,
                stats.updates,
                stats.started.elapsed().as_secs_f64()
            );
            let _ = f.flush();
        }
        tracing::debug!("agent {}: episode {e} returns {:?} total {total}", self.id(), stats.returns);
        if !self.args.eval && self.args.checkpoint_every > 0 && (e + 1) % self.args.checkpoint_every == 0 {
            if let Some(dir) = &self.args.checkpoint_dir {
                let p = dir.join(format!("agent{}-ep{:06}.ckpt", self.id(), e + 1));
                self.agent
                    .as_ref()
                    .expect("started")
                    .save_checkpoint(&p)
                    .map_err(|err| WaitError::Fatal(format!("cannot write checkpoint: {err}")))?;
            }
        }
        Ok(())
    }

    /// Save what there is to save and say goodbye, whatever the outcome.
    fn finish(mut self, result: &Result<(), WaitError>) -> anyhow::Result<Outcome> {
        if let (Some(agent), false) = (&self.agent, self.args.eval) {
            if let Some(dir) = &self.args.checkpoint_dir {
                let p = dir.join(format!("agent{}-last.ckpt", self.id()));
                if let Err(e) = agent.save_checkpoint(&p) {
                    tracing::error!("agent {}: cannot write exit checkpoint: {e}", self.id());
                }
            }
        }
        if let (Some(agent), Some(p)) = (&self.agent, &self.args.weights_out) {
            if let Err(e) = std::fs::write(p, agent.weights_bytes()) {
                tracing::error!("agent {}: cannot write weights to {}: {e}", self.id(), p.display());
            }
        }
        let (state, reason, out) = match result {
            Ok(()) => (NodeStatus::STATE_STOPPED, "finished".to_string(), Ok(Outcome::Finished)),
            Err(WaitError::Interrupted) => (NodeStatus::STATE_STOPPED, "interrupted by signal".to_string(), Ok(Outcome::Interrupted)),
            Err(e) => (NodeStatus::STATE_ERROR, e.to_string(), Err(anyhow::anyhow!("agent {}: {e}", self.id()))),
        };
        if let Some(a) = &self.agent {
            tracing::info!(
                "agent {}: {} after {} episodes, {} steps, {} updates (weights {:016x}); ignored: {} other-run, {} stale, {} duplicate; rejected {} malformed",
                self.id(),
                reason,
                a.counters().episodes,
                a.counters().env_steps,
                a.counters().updates,
                a.weights_digest(),
                self.s.counters.other_run_ignored,
                self.s.counters.stale_ignored,
                self.s.counters.duplicates_ignored,
                self.s.counters.malformed_rejected
            );
        }
        self.s.set_state(state, &reason);
        self.s.linger();
        drop(self);
        out
    }
}
