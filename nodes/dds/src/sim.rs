//! The sim side of the lock-step protocol, for any [`Environment`]: the mock sim (matrix games)
//! uses it, and the MuJoCo bridge can too.
//!
//! 1. Publish START (the environment spec) until every agent of the run reports READY.
//! 2. Per episode: RESET, `env.reset(e)`, SimState(e, 0).
//! 3. Per step: wait for every agent's AgentAction for (e, t) (resending SimState(e, t) if the
//!    step stalls), check they computed the same joint action, apply it, publish SimState(e,
//!    t+1) with the rewards, the flags and the applied joint action.
//! 4. After the last episode: STOP ([`StopReason::Finished`]) until every agent reports STOPPED.
//! Any failure: STOP with the reason, so that the agents stop too.

use crate::inbox::{validate_action, Shape};
use crate::peer::PeerId;
use crate::session::{Session, WaitError};
use crate::{Incoming, Topic};
use qvec_core::env::{EnvSpec, Environment, RobotState};
use qvec_core::space::JointSpace;
use qvec_msgs::{AgentAction, EpisodeControl, Header, JointState, NodeStatus, Role, RosString, SimState, StopReason, TFMessage};
use crate::dds::Pub;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use qvec_args::{Durations, SimArgs, SimReport};
use qvec_args::sim_msgs::SimStates;

pub struct SimNode<'a> {
    args: SimArgs,
    env: &'a mut dyn Environment,
    spec: EnvSpec,
    space: JointSpace,
    shape: Shape,
    state_pub: Pub<SimState>,
    states: SimStates,
    control_pub: Pub<EpisodeControl>,
    /// The logs beside DDS: per step and per episode.
    sinks: SimSinks,
    /// Actions received for (episode, step), by agent.
    actions: BTreeMap<(u64, u64), Vec<Option<AgentAction>>>,
    floor: (u64, u64),
    pub resends: u64,
    pub steps_total: u64,
    started: Option<Instant>,
    /// Per step, from publishing a state to holding every action, and the environment's own
    /// `step` (the report's figures).
    step_times: Durations,
    env_step_times: Durations,
    /// The standard robot topics, for an environment with a robot model.
    robot: Option<RobotTopics>,
    // Last: dropped after the publishers above.
    s: Session,
}

/// Run a sim node over `env` until the run ends. `Ok(None)` means interrupted by a signal.
pub fn run(args: SimArgs, env: &mut dyn Environment, role: Role) -> anyhow::Result<Option<SimReport>> {
    let spec = env.spec().clone();
    let space = JointSpace::new(&spec.action_sizes).map_err(|e| anyhow::anyhow!("{e}"))?;
    let shape = Shape::new(&spec.action_sizes, spec.state_dim);
    let mut s = Session::new(args.run.clone(), PeerId::node(role), &[])?;
    // What the watchdog names where no DDS call or stage is marked.
    let _running = crate::stop::doing("running (between its DDS calls)", "");
    // EpisodeControl claims the sim: this sim hears its own, and a supervisor's STOP from any
    // participant stops the run (only DDS Security's permissions restrict who may send it).
    s.pins.leave_open(crate::pins::Claim::Sim);
    let state_pub = s.dds.publisher::<SimState>(Topic::SimState)?;
    let control_pub = s.dds.publisher::<EpisodeControl>(Topic::EpisodeControl)?;
    s.dds.subscribe::<AgentAction>(Topic::AgentAction, Incoming::Action)?;
    s.dds.subscribe::<EpisodeControl>(Topic::EpisodeControl, Incoming::Control)?;
    let sinks = SimSinks::open(&args, &spec)?;
    let robot = RobotTopics::start(&mut s, &*env)?;
    let states = SimStates::new(&args.run.run_id, &spec);
    let mut node = SimNode {
        floor: (args.start_episode, 0),
        args,
        env,
        spec,
        space,
        shape,
        s,
        state_pub,
        states,
        control_pub,
        sinks,
        actions: BTreeMap::new(),
        resends: 0,
        steps_total: 0,
        started: None,
        step_times: Durations::default(),
        env_step_times: Durations::default(),
        robot,
    };
    let result = node.main();
    node.finish(result)
}

impl<'a> SimNode<'a> {
    fn control(&self, command: u8, episode: u64, reason: &str) -> EpisodeControl {
        EpisodeControl {
            header: Header::now(),
            run_id: self.s.args.run_id.clone(),
            command,
            episode,
            episodes: self.args.start_episode.max(self.args.episodes),
            reason: reason.to_string(),
            env_name: self.spec.name.clone(),
            action_sizes: self.spec.action_sizes.iter().map(|&k| k as u32).collect(),
            state_dim: self.spec.state_dim as u32,
            horizon: self.spec.horizon,
            spec_json: serde_json::to_string(&self.spec).expect("spec serialises"),
        }
    }

    fn publish_control(&mut self, c: EpisodeControl) -> Result<(), WaitError> {
        self.control_pub
            .publish(c)
            .map_err(|e| WaitError::Fatal(format!("cannot publish on {}: {e:?}", self.s.dds.topic_name(Topic::EpisodeControl))))
    }

    fn main(&mut self) -> Result<(), WaitError> {
        self.s.set_state(NodeStatus::STATE_WAITING, "waiting for the agents");
        self.wait_agents()?;
        // Every agent is ready: only the participants heard so far speak for them.
        self.s.pins.lock();
        self.s.set_state(NodeStatus::STATE_RUNNING, "");
        self.started = Some(Instant::now());
        for e in self.args.start_episode..self.args.episodes {
            self.episode(e)?;
        }
        Ok(())
    }

    fn ready_agents(&self) -> Vec<bool> {
        (0..self.shape.n_agents)
            .map(|i| {
                self.s.peers.get(&PeerId::agent(i)).is_some_and(|p| p.status.state == NodeStatus::STATE_READY)
            })
            .collect()
    }

    fn wait_agents(&mut self) -> Result<(), WaitError> {
        let deadline = Instant::now() + self.s.args.start_timeout();
        let mut last = Instant::now() - Duration::from_secs(1);
        loop {
            if last.elapsed() >= Duration::from_millis(200) {
                let c = self.control(EpisodeControl::START, self.args.start_episode, "");
                self.publish_control(c)?;
                last = Instant::now();
            }
            let ready = self.ready_agents();
            if ready.iter().all(|&r| r) && self.recorder_ready() {
                let digests: Vec<&str> = (0..self.shape.n_agents)
                    .map(|i| self.s.peers[&PeerId::agent(i)].status.config_digest.as_str())
                    .collect();
                if digests.iter().any(|d| *d != digests[0]) {
                    return Err(WaitError::Fatal(format!(
                        "the agents were started with different configurations (digests {digests:?}); every agent of a run needs the same one"
                    )));
                }
                tracing::info!("{}: all {} agents ready", self.s.name(), self.shape.n_agents);
                return Ok(());
            }
            if let Some(e) = self.s.peer_error(|p| p.role == Role::Agent, "") {
                return Err(e);
            }
            match self.s.recv_raw((Instant::now() + Duration::from_millis(50)).min(deadline))? {
                Some(Incoming::Control(c)) if c.command == EpisodeControl::STOP && c.header.frame_id != SIM_FRAME => {
                    return Err(WaitError::Fatal(format!("stopped by a supervisor before the start: {}", c.reason)))
                }
                _ => {}
            }
            if Instant::now() >= deadline {
                let mut missing: Vec<String> =
                    ready.iter().enumerate().filter(|(_, r)| !**r).map(|(i, _)| format!("agent {i}")).collect();
                if !self.recorder_ready() {
                    missing.push("the recorder (--wait-for-recorder)".into());
                }
                return Err(WaitError::Timeout(format!(
                    "timed out after {:.1} s waiting for {} to report ready on {} (run {:?}, domain {}); {}",
                    self.s.args.start_timeout().as_secs_f64(),
                    missing.join(", "),
                    self.s.dds.topic_name(Topic::NodeStatus),
                    self.s.args.run_id,
                    self.s.dds.domain_id,
                    self.s.heard()
                )));
            }
        }
    }

    /// With --wait-for-recorder: a recorder of this run has said it is ready, and the states'
    /// topic has a reader beyond the agents' (the recorder's, matched to our writer).
    fn recorder_ready(&self) -> bool {
        if !self.args.wait_for_recorder {
            return true;
        }
        let announced = self
            .s
            .peers
            .get(&PeerId::node(Role::Recorder))
            .is_some_and(|p| p.status.state == NodeStatus::STATE_READY || p.status.state == NodeStatus::STATE_RUNNING);
        announced && self.s.dds.subscription_count(Topic::SimState) > self.shape.n_agents
    }

    /// Episode `e` of the protocol: RESET, then a state per step until it is done, each step's
    /// joint action gathered from the agents and applied.
    fn episode(&mut self, e: u64) -> Result<(), WaitError> {
        let c = self.control(EpisodeControl::RESET, e, "");
        self.publish_control(c)?;
        let obs = self.env.reset(e).map_err(|err| WaitError::Fatal(format!("reset of episode {e}: {err}")))?;
        let mut sums = EpisodeSums::new(self.shape.n_agents, self.spec.reward_terms.len());
        let mut msg = self.states.reset(e, obs, self.env.diagnostics());
        let mut step = 0u64;
        loop {
            self.s.status.episode = e;
            self.s.status.step = step;
            let published = Instant::now();
            self.publish_state(msg.clone())?;
            self.publish_robot(&msg.header)?;
            if msg.done {
                break;
            }
            let actions = self.wait_actions(e, step, &msg)?;
            let step_us = published.elapsed().as_micros() as u64;
            self.step_times.add(step_us);
            self.sinks.step_latency(e, step, step_us)?;
            let joint: Vec<usize> = actions.iter().map(|a| a.action as usize).collect();
            let index = self.space.encode(&joint).ok_or_else(|| WaitError::Fatal(format!("joint action {joint:?} outside the joint space")))?;
            let disagreeing: Vec<String> = actions
                .iter()
                // Agents that computed a joint action (an independent learner sends none).
                .filter(|a| !a.joint_actions.is_empty() && a.joint_index as usize != index)
                .map(|a| format!("agent {} computed {:?}", a.agent_id, a.joint_actions))
                .collect();
            let t_env = Instant::now();
            let result = self.env.step(&joint).map_err(|err| WaitError::Fatal(format!("episode {e} step {step}: {err}")))?;
            self.env_step_times.add(t_env.elapsed().as_micros() as u64);
            step += 1;
            self.steps_total += 1;
            self.s.status.steps_total = self.steps_total;
            sums.add(&result);
            self.sinks.joint(e, step - 1, index, &joint, &result.rewards)?;
            msg = self.states.after(e, step, &joint, index, result);
            if !disagreeing.is_empty() {
                // Let the agents see what was applied (they stop on it), then stop the run.
                self.publish_state(msg)?;
                return Err(WaitError::Fatal(format!(
                    "agents disagree at episode {e} step {}: applied {joint:?}, but {}",
                    step - 1,
                    disagreeing.join("; ")
                )));
            }
        }
        self.sinks.episode_end(e, step, &sums, self.steps_total, self.started)
    }

    fn publish_state(&mut self, msg: SimState) -> Result<(), WaitError> {
        self.state_pub
            .publish(msg)
            .map_err(|e| WaitError::Fatal(format!("cannot publish on {}: {e:?}", self.s.dds.topic_name(Topic::SimState))))
    }

    /// The robot's joints and moving frames in the state just published, with its stamp.
    fn publish_robot(&mut self, header: &Header) -> Result<(), WaitError> {
        let (Some(robot), Some(state)) = (&self.robot, self.env.robot_state()) else {
            return Ok(());
        };
        robot.publish_state(header, state).map_err(|e| WaitError::Fatal(format!("{}: {e}", self.s.name())))
    }

    fn wait_actions(&mut self, e: u64, t: u64, state: &SimState) -> Result<Vec<AgentAction>, WaitError> {
        self.floor = (e, t);
        self.actions = self.actions.split_off(&(e, t));
        let start = Instant::now();
        let deadline = start + self.s.args.peer_timeout();
        let mut next_resend = start + Duration::from_millis(self.args.resend_ms);
        loop {
            if let Some(slot) = self.actions.get(&(e, t)) {
                if slot.iter().all(|a| a.is_some()) {
                    let slot = self.actions.remove(&(e, t)).expect("present");
                    return Ok(slot.into_iter().map(|a| a.expect("complete")).collect());
                }
            }
            if let Some(e) = self.s.peer_error(|p| p.role == Role::Agent, "") {
                return Err(e);
            }
            if Instant::now() >= next_resend {
                self.resends += 1;
                tracing::warn!("{}: resending the state of episode {e} step {t} (missing {:?})", self.s.name(), self.missing(e, t));
                self.publish_state(state.clone())?;
                next_resend = Instant::now() + Duration::from_millis(self.args.resend_ms);
            }
            match self.s.next(deadline.min(next_resend))? {
                Some(Incoming::Action(a)) => self.file_action(a),
                Some(Incoming::Control(c)) if c.command == EpisodeControl::STOP && c.header.frame_id != SIM_FRAME => {
                    return Err(WaitError::Fatal(format!("stopped by a supervisor: {}", c.reason)))
                }
                Some(_) => {}
                None if Instant::now() >= deadline => {
                    let missing: Vec<String> = self.missing(e, t).iter().map(|i| format!("agent {i}")).collect();
                    return Err(WaitError::Timeout(format!(
                        "timed out after {:.1} s waiting for {}'s action on {} (run {:?}, episode {e} step {t})",
                        start.elapsed().as_secs_f64(),
                        missing.join(", "),
                        self.s.dds.topic_name(Topic::AgentAction),
                        self.s.args.run_id
                    )));
                }
                None => {}
            }
        }
    }

    fn missing(&self, e: u64, t: u64) -> Vec<usize> {
        match self.actions.get(&(e, t)) {
            Some(s) => (0..self.shape.n_agents).filter(|&i| s[i].is_none()).collect(),
            None => (0..self.shape.n_agents).collect(),
        }
    }

    fn file_action(&mut self, a: AgentAction) {
        if let Err(reason) = validate_action(&a, &self.shape) {
            self.s.counters.malformed_rejected += 1;
            tracing::warn!("{}: rejected {reason}", self.s.name());
            return;
        }
        let pos = (a.episode, a.step);
        if pos < self.floor {
            self.s.counters.stale_ignored += 1;
            return;
        }
        if !self.actions.contains_key(&pos) && self.actions.len() > 1024 {
            self.s.counters.malformed_rejected += 1;
            return;
        }
        let n = self.shape.n_agents;
        let slot = self.actions.entry(pos).or_insert_with(|| vec![None; n]);
        let i = a.agent_id as usize;
        if slot[i].is_some() {
            self.s.counters.duplicates_ignored += 1;
        } else {
            slot[i] = Some(a);
        }
    }

    fn finish(mut self, result: Result<(), WaitError>) -> anyhow::Result<Option<SimReport>> {
        let last = self.s.status.episode;
        // What the sim must keep (its CSVs, the latency log, the report) is written first: a
        // file that cannot be written fails the run, naming the file.
        let wall_s = self.started.map(|s| s.elapsed().as_secs_f64()).unwrap_or(0.0);
        let report = SimReport {
            episodes: self.args.episodes - self.args.start_episode,
            steps: self.steps_total,
            wall_s,
            steps_per_s: self.steps_total as f64 / wall_s.max(1e-9),
            resends: self.resends,
            step: std::mem::take(&mut self.step_times),
            env_step: std::mem::take(&mut self.env_step_times),
        };
        let saved = self.save(&report);
        let (reason, out) = match (&result, saved) {
            (Ok(()), Ok(())) => (StopReason::Finished, Ok(())),
            (Err(WaitError::Interrupted), Ok(())) => (StopReason::Interrupted, Ok(())),
            (Ok(()) | Err(WaitError::Interrupted), Err(e)) => (StopReason::Failed(e.clone()), Err(anyhow::anyhow!("{}: {e}", self.s.name()))),
            (Err(e), _) => (StopReason::Failed(e.to_string()), Err(anyhow::anyhow!("{}: {e}", self.s.name()))),
        };
        let mut stop = self.control(EpisodeControl::STOP, last, &reason.wire());
        stop.header.frame_id = SIM_FRAME.into();
        // Repeat STOP until every agent has said it stopped, or a grace period ends: short after a
        // failure, and after a signal, which every node of the run has had too and must obey
        // within its own grace (crate::stop).
        let finished = result.is_ok() && out.is_ok();
        let deadline = Instant::now() + Duration::from_millis(if finished { 5000 } else { 1000 });
        let mut last_sent = Instant::now() - Duration::from_secs(1);
        self.s.shutdown.store(false, std::sync::atomic::Ordering::Relaxed);
        while Instant::now() < deadline {
            if last_sent.elapsed() >= Duration::from_millis(200) {
                let _ = self.control_pub.publish(stop.clone());
                last_sent = Instant::now();
            }
            let all_stopped = (0..self.shape.n_agents).all(|i| {
                self.s.peers.get(&PeerId::agent(i)).is_some_and(|p| {
                    p.status.state == NodeStatus::STATE_STOPPED || p.status.state == NodeStatus::STATE_ERROR
                })
            });
            if all_stopped {
                break;
            }
            let _ = self.s.recv_raw(Instant::now() + Duration::from_millis(50));
        }
        let state = if out.is_ok() { NodeStatus::STATE_STOPPED } else { NodeStatus::STATE_ERROR };
        self.s.set_state(state, &reason.wire());
        tracing::info!(
            "{}: {reason}; {} steps, {} resends; ignored: {} other-run, {} stale, {} duplicate, {} foreign; rejected {} malformed",
            self.s.name(),
            self.steps_total,
            self.resends,
            self.s.counters.other_run_ignored,
            self.s.counters.stale_ignored,
            self.s.counters.duplicates_ignored,
            self.s.counters.foreign_ignored,
            self.s.counters.malformed_rejected
        );
        self.s.linger();
        let interrupted = matches!(result, Err(WaitError::Interrupted));
        let _closing = crate::stop::doing("closing its DDS endpoints", "");
        drop(self);
        out.map(|()| if interrupted { None } else { Some(report) })
    }

    /// Flushes the CSVs and writes the latency log and the report; the error names the file.
    fn save(&mut self, report: &SimReport) -> Result<(), String> {
        self.sinks.save()?;
        if let Some(p) = &self.args.report {
            let text = serde_json::to_string(report).expect("the report serialises") + "\n";
            crate::agent::write_file(p, text.as_bytes()).map_err(|e| format!("cannot write {e}"))?;
        }
        Ok(())
    }
}

/// What one episode adds up to: each agent's return and reward terms, and its wall time.
struct EpisodeSums {
    returns: Vec<f64>,
    /// Each agent's reward terms summed over the episode, row-major [agent, term].
    terms: Vec<f64>,
    started: Instant,
}

impl EpisodeSums {
    fn new(n_agents: usize, n_terms: usize) -> Self {
        EpisodeSums { returns: vec![0.0; n_agents], terms: vec![0.0; n_agents * n_terms], started: Instant::now() }
    }

    fn add(&mut self, result: &qvec_core::env::StepResult) {
        for i in 0..self.returns.len() {
            self.returns[i] += result.rewards[i] as f64;
        }
        for (sum, t) in self.terms.iter_mut().zip(result.reward_terms.iter().flatten()) {
            *sum += *t as f64;
        }
    }
}

/// One CSV log the sim writes as the run goes; a line that cannot be written fails the run,
/// naming the file.
struct CsvLog {
    file: std::fs::File,
    path: PathBuf,
}

impl CsvLog {
    fn open(path: &Option<PathBuf>, header: &str) -> anyhow::Result<Option<CsvLog>> {
        let file = crate::agent::open_csv(path.as_ref(), header)?;
        Ok(file.zip(path.clone()).map(|(file, path)| CsvLog { file, path }))
    }

    fn failed(&self, err: std::io::Error) -> String {
        format!("cannot write {}: {err}", self.path.display())
    }

    fn line(&mut self, line: std::fmt::Arguments) -> Result<(), WaitError> {
        crate::agent::csv_line(&mut self.file, line).map_err(|err| WaitError::Fatal(self.failed(err)))
    }

    /// A line, flushed at once (a per-episode log: whole episodes on disk).
    fn flushed_line(&mut self, line: std::fmt::Arguments) -> Result<(), WaitError> {
        crate::agent::csv_line(&mut self.file, line).and_then(|()| self.file.flush()).map_err(|err| WaitError::Fatal(self.failed(err)))
    }

    fn sync(&mut self) -> Result<(), String> {
        self.file.flush().and_then(|()| self.file.sync_all()).map_err(|err| self.failed(err))
    }
}

/// Where a sim's run goes besides DDS, each optional: per step the latency log
/// (`--step-latency-csv`) and the joint actions (`--joint-log`); per episode the returns
/// (`--csv`), the reward terms (`--reward-terms-csv`), TensorBoard and the progress line.
struct SimSinks {
    returns: Option<CsvLog>,
    joints: Option<CsvLog>,
    latency: Option<CsvLog>,
    terms: Option<CsvLog>,
    tensorboard: Option<qvec_tensorboard::EventWriter>,
    reward_terms: Vec<String>,
    progress_every: u64,
    episodes: u64,
}

impl SimSinks {
    fn open(args: &SimArgs, spec: &EnvSpec) -> anyhow::Result<SimSinks> {
        let n = spec.n_agents();
        let returns_header = (0..n).map(|i| format!("return_{i}")).collect::<Vec<_>>().join(",");
        let returns = CsvLog::open(&args.csv, &format!("episode,steps,{returns_header},total,wall_s"))?;
        let joint_header = (0..n).map(|i| format!("a_{i}")).chain((0..n).map(|i| format!("r_{i}"))).collect::<Vec<_>>().join(",");
        let joints = CsvLog::open(&args.joint_log, &format!("episode,step,joint,{joint_header}"))?;
        let latency = CsvLog::open(&args.step_latency_csv, "episode,step,step_us")?;
        let terms_header: Vec<String> = (0..n).flat_map(|i| spec.reward_terms.iter().map(move |t| format!("agent{i}_{t}"))).collect();
        let terms = CsvLog::open(&args.reward_terms_csv, &std::iter::once("episode".to_string()).chain(terms_header).collect::<Vec<_>>().join(","))?;
        let tensorboard = args.tensorboard.as_deref().map(|d| qvec_tensorboard::EventWriter::create(d, args.start_episode)).transpose()?;
        Ok(SimSinks {
            returns,
            joints,
            latency,
            terms,
            tensorboard,
            reward_terms: spec.reward_terms.clone(),
            progress_every: args.progress_every,
            episodes: args.episodes,
        })
    }

    /// Step `step` of episode `e` took `step_us` from its state to every action.
    fn step_latency(&mut self, e: u64, step: u64, step_us: u64) -> Result<(), WaitError> {
        match self.latency.as_mut() {
            Some(log) => log.line(format_args!("{e},{step},{step_us}")),
            None => Ok(()),
        }
    }

    /// The joint action applied at step `step` of episode `e`, and the rewards it got.
    fn joint(&mut self, e: u64, step: u64, index: usize, joint: &[usize], rewards: &[f32]) -> Result<(), WaitError> {
        let Some(log) = self.joints.as_mut() else { return Ok(()) };
        let a: Vec<String> = joint.iter().map(|x| x.to_string()).chain(rewards.iter().map(|r| r.to_string())).collect();
        log.line(format_args!("{e},{step},{index},{}", a.join(",")))
    }

    /// Episode `e` ended after `steps` steps; the run, started at `run_started`, has made
    /// `steps_total`.
    fn episode_end(&mut self, e: u64, steps: u64, sums: &EpisodeSums, steps_total: u64, run_started: Option<Instant>) -> Result<(), WaitError> {
        let total: f64 = sums.returns.iter().sum();
        if let Some(log) = self.returns.as_mut() {
            let r: Vec<String> = sums.returns.iter().map(|x| x.to_string()).collect();
            log.flushed_line(format_args!("{e},{steps},{},{total},{:.3}", r.join(","), sums.started.elapsed().as_secs_f64()))?;
        }
        if let Some(log) = self.terms.as_mut() {
            let t: Vec<String> = std::iter::once(e.to_string()).chain(sums.terms.iter().map(|x| x.to_string())).collect();
            log.flushed_line(format_args!("{}", t.join(",")))?;
        }
        if let Some(tb) = self.tensorboard.as_mut() {
            let mut tags: Vec<(String, f64)> = sums.returns.iter().enumerate().map(|(i, r)| (format!("episode/return_agent{i}"), *r)).collect();
            tags.push(("episode/total_return".into(), total));
            tags.push(("episode/steps".into(), steps as f64));
            let names = &self.reward_terms;
            for i in 0..sums.returns.len() {
                for (t, name) in names.iter().enumerate() {
                    tags.push((format!("reward_terms/agent{i}/{name}"), sums.terms[i * names.len() + t]));
                }
            }
            let scalars: Vec<(&str, f64)> = tags.iter().map(|(t, v)| (t.as_str(), *v)).collect();
            tb.scalars(e, &scalars).map_err(|err| WaitError::Fatal(err.to_string()))?;
        }
        if self.progress_every > 0 && (e + 1) % self.progress_every == 0 {
            let el = run_started.map(|s| s.elapsed().as_secs_f64()).unwrap_or(0.0).max(1e-9);
            let r: Vec<String> = sums.returns.iter().map(|x| format!("{x:.2}")).collect();
            crate::say!(
                "episode {}/{} returns [{}] total {total:.2} steps {steps} | {:.0} steps/s",
                e + 1,
                self.episodes,
                r.join(", "),
                steps_total as f64 / el
            );
        }
        Ok(())
    }

    /// Flushes the CSV logs to disk (the returns, the reward terms, the joint actions, the
    /// latency, in that order); the error names the file.
    fn save(&mut self) -> Result<(), String> {
        for log in [self.returns.as_mut(), self.terms.as_mut(), self.joints.as_mut(), self.latency.as_mut()].into_iter().flatten() {
            log.sync()?;
        }
        Ok(())
    }
}

/// The standard robot topics of a sim whose environment has a robot model: the URDF and the
/// fixed frames once at the start (latched, so that a late reader gets them too), the joint
/// states and moving frames with every state, stamped as the state's SimState.
struct RobotTopics {
    joints: Pub<JointState>,
    tf: Pub<TFMessage>,
    // Kept alive for the run: a latched topic's writer serves late readers.
    _tf_static: Pub<TFMessage>,
    _description: Pub<RosString>,
}

impl RobotTopics {
    fn start(s: &mut Session, env: &dyn Environment) -> anyhow::Result<Option<RobotTopics>> {
        let Some(model) = env.robot_model().map_err(|e| anyhow::anyhow!("the robot model of {}: {e}", env.spec().name))? else {
            return Ok(None);
        };
        let description = s.dds.publisher::<RosString>(Topic::RobotDescription)?;
        let tf_static = s.dds.publisher::<TFMessage>(Topic::TfStatic)?;
        let (urdf, fixed) = qvec_args::sim_msgs::robot_static(model);
        description
            .publish(urdf)
            .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e:?}", s.dds.topic_name(Topic::RobotDescription)))?;
        tf_static.publish(fixed).map_err(|e| anyhow::anyhow!("cannot publish on {}: {e:?}", s.dds.topic_name(Topic::TfStatic)))?;
        Ok(Some(RobotTopics {
            joints: s.dds.publisher::<JointState>(Topic::JointStates)?,
            tf: s.dds.publisher::<TFMessage>(Topic::Tf)?,
            _tf_static: tf_static,
            _description: description,
        }))
    }

    fn publish_state(&self, header: &Header, state: RobotState) -> Result<(), String> {
        let (joints, tf) = qvec_args::sim_msgs::robot_state(header, state);
        self.joints.publish(joints).map_err(|e| format!("cannot publish on /joint_states: {e:?}"))?;
        self.tf.publish(tf).map_err(|e| format!("cannot publish on /tf: {e:?}"))
    }
}

/// `EpisodeControl.header.frame_id` of the STOP the sim itself sends (any other STOP comes from
/// a supervisor).
const SIM_FRAME: &str = "sim";

/// The end of a sim binary's `main`: run the protocol on the environment it built. Exit code 2
/// for an environment that could not be built (bad configuration), 1 for a failed run.
pub fn exit_with<E: Environment>(role: Role, args: SimArgs, env: anyhow::Result<E>) -> ! {
    let mut env = match env {
        Ok(e) => e,
        Err(e) => {
            crate::report!("error: {e:#}");
            crate::stop::end(2);
        }
    };
    let code = match run(args, &mut env, role) {
        Ok(_) => 0,
        Err(e) => {
            crate::report!("error: {e:#}");
            1
        }
    };
    crate::stop::end(code)
}
