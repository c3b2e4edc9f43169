//! The parts of a step measured alone, and the limit they set on a node run's speed.
//!
//! A step of the node system is the physics in the sim and, in every agent, Q_phi(s_t), the
//! operator on every agent's Q(s_t) and (on the steps that update) Q_phi on the batch's next
//! states and the update; between them run the deliveries. Two bounds hold whatever the
//! scheduling:
//!
//! - **the work**: the CPU a step needs, W = physics + n (forward + operator + u (batch
//!   forward + update)), with u the updates per agent and step. On c cores a step takes at
//!   least W / c. It leaves out the DDS's own CPU, which is overhead to remove, not work.
//! - **the critical path**: what must happen one after another. Learning during the physics,
//!   P = forward + d + operator + u max(2d + physics, batch forward + d + update) +
//!   (1 - u)(2d + physics): s_t reaches the agents, their acting Q-values cross (one delivery
//!   d), each decides, and then the action's delivery, the physics and the next state's
//!   delivery run beside the training exchange and the update. In the paper's order the update
//!   comes first: P = u (batch forward + d + update) + forward + d + operator + 2d + physics.
//!
//! The limit on c cores is max(P, W / c) per step; the in-process runner does W on one core
//! with no delivery. d is one delivery through our DDS path (half a `dds_pingpong` round trip,
//! measured in the same invocation), so the limit charges our delivery's latency but none of
//! its CPU; the measured account shows that CPU apart.

use qvec_core::dqn::StepOrder;
use qvec_core::env::{EnvError, EnvSpec, Environment, RobotModel, RobotState, StepResult};
use qvec_core::Agent;
use serde::Serialize;
use std::time::{Duration, Instant};

/// An environment that times its own `step`: the physics (or the game's payoff) of the
/// in-process run, measured in that run.
pub struct Timed<E> {
    pub inner: E,
    pub step_time: Duration,
}

impl<E> Timed<E> {
    pub fn new(inner: E) -> Self {
        Timed { inner, step_time: Duration::ZERO }
    }
}

impl<E: Environment> Environment for Timed<E> {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }
    fn reset(&mut self, episode: u64) -> Result<Vec<f32>, EnvError> {
        self.inner.reset(episode)
    }
    fn step(&mut self, joint: &[usize]) -> Result<StepResult, EnvError> {
        let t = Instant::now();
        let r = self.inner.step(joint);
        self.step_time += t.elapsed();
        r
    }
    fn diagnostics(&self) -> Vec<f64> {
        self.inner.diagnostics()
    }
    fn robot_model(&self) -> Result<Option<RobotModel>, EnvError> {
        self.inner.robot_model()
    }
    fn robot_state(&self) -> Option<RobotState> {
        self.inner.robot_state()
    }
}

/// The parts of a step, each measured alone, in microseconds.
#[derive(Clone, Debug, Serialize)]
pub struct Components {
    pub agents: usize,
    /// The environment's step (125 MuJoCo substeps and the reward, or the game's payoff),
    /// timed inside the in-process run.
    pub physics_us: f64,
    /// Q_phi(s_t): one state through one agent's prediction network.
    pub forward_us: f64,
    /// One agent's decision from every agent's Q(s_t): the operator and the tie-break draw.
    pub operator_us: f64,
    /// Q_phi on a batch's next states (what an agent sends in the training exchange).
    pub batch_forward_us: f64,
    /// One update on a batch: a* from every agent's Q-values, the target, the loss, Adam.
    pub update_us: f64,
    /// Updates per agent and step in the measured run (the first steps do not learn).
    pub updates_per_step: f64,
    /// One delivery through our DDS path: half the p50 round trip of `dds_pingpong`.
    pub delivery_us: f64,
    /// One process's CPU per `dds_pingpong` round trip: sending a sample and receiving one.
    pub delivery_cpu_us: f64,
    /// The in-process runner's wall time per step (one core, no delivery).
    pub in_process_us_per_step: f64,
}

/// Times `f` over `n` calls after one unmeasured; the mean in us.
fn mean_us(n: u32, mut f: impl FnMut()) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() * 1e6 / n as f64
}

/// forward, operator, batch forward and update, measured on the in-process run's trained
/// agents at `state` (the updates change agent 0, which is used for nothing after).
pub fn agent_parts(agents: &mut [Agent], state: &[f32]) -> (f64, f64, f64, f64) {
    let forward = mean_us(300, || drop(agents[0].q_values(state)));
    let all_q: Vec<Vec<f32>> = agents.iter().map(|a| a.q_values(state)).collect();
    let operator = mean_us(300, || drop(agents[0].decide(&all_q, 0, 0)));
    let cfg = agents[0].config().clone();
    let len = agents[0].replay_len().max(1);
    let batch = qvec_core::replay::Batch {
        update: agents[0].counters().updates + 1,
        indices: (0..cfg.batch_size).map(|i| i * len / cfg.batch_size).collect(),
        next_states: state.iter().copied().cycle().take(state.len() * cfg.batch_size).collect(),
    };
    let batch_forward = mean_us(50, || drop(agents[0].q_next(&batch)));
    let all_next: Vec<Vec<f32>> = agents.iter().map(|a| a.q_next(&batch)).collect();
    let update = mean_us(50, || drop(agents[0].learn(&batch, &all_next)));
    (forward, operator, batch_forward, update)
}

/// The limit on `cores` cores.
#[derive(Clone, Debug, Serialize)]
pub struct CoresLimit {
    pub cores: usize,
    pub us_per_step: f64,
    pub steps_per_s: f64,
    /// Over the in-process runner measured beside it.
    pub vs_in_process: f64,
}

/// The bounds of one case.
#[derive(Clone, Debug, Serialize)]
pub struct Limit {
    pub step_order: String,
    /// W: CPU per step without the DDS's.
    pub work_us_per_step: f64,
    /// P: what must run one after another per step, deliveries included.
    pub critical_path_us: f64,
    /// max(P, W / c) for c = 1 ..= 8.
    pub by_cores: Vec<CoresLimit>,
    /// The same on this machine's cores.
    pub this_machine: CoresLimit,
    /// The measured node rate over this machine's limit.
    pub measured_share: Option<f64>,
}

impl Components {
    pub fn work(&self) -> f64 {
        let per_agent = self.forward_us + self.operator_us + self.updates_per_step * (self.batch_forward_us + self.update_us);
        self.physics_us + self.agents as f64 * per_agent
    }

    pub fn critical_path(&self, order: StepOrder) -> f64 {
        let (d, u) = (self.delivery_us, self.updates_per_step.min(1.0));
        let acting = self.forward_us + d + self.operator_us;
        let physics_leg = 2.0 * d + self.physics_us;
        let training = self.batch_forward_us + d + self.update_us;
        match order {
            StepOrder::LearnDuringPhysics => acting + u * physics_leg.max(training) + (1.0 - u) * physics_leg,
            StepOrder::LearnBeforeActing => u * training + acting + physics_leg,
        }
    }

    pub fn limit(&self, order: StepOrder, cores: usize, measured_steps_per_s: Option<f64>) -> Limit {
        let (w, p) = (self.work(), self.critical_path(order));
        let at = |c: usize| {
            let us = p.max(w / c as f64);
            CoresLimit { cores: c, us_per_step: us, steps_per_s: 1e6 / us, vs_in_process: self.in_process_us_per_step / us }
        };
        let this_machine = at(cores);
        Limit {
            step_order: order.to_string(),
            work_us_per_step: w,
            critical_path_us: p,
            by_cores: (1..=8).map(at).collect(),
            measured_share: measured_steps_per_s.map(|s| s / this_machine.steps_per_s),
            this_machine,
        }
    }

    pub fn print(&self, limit: &Limit) {
        println!(
            "parts (us): physics {:.0}, forward {:.0}, operator {:.0}, batch forward {:.0}, update {:.0} ({:.2} per agent and step), delivery {:.0} ({:.0} of CPU per round trip)",
            self.physics_us, self.forward_us, self.operator_us, self.batch_forward_us, self.update_us, self.updates_per_step, self.delivery_us, self.delivery_cpu_us
        );
        let m = &limit.this_machine;
        println!(
            "limit on {} cores: {:.0} us a step ({:.1} steps/s, {:.2}x in-process): work {:.0} us, critical path {:.0} us{}",
            m.cores,
            m.us_per_step,
            m.steps_per_s,
            m.vs_in_process,
            limit.work_us_per_step,
            limit.critical_path_us,
            limit.measured_share.map_or(String::new(), |s| format!("; measured {:.0} % of it", 100.0 * s))
        );
    }
}
