//! `qvec_arms._native`: the Rust side of the Python package `qvec_arms` (nodes/python/python/).
//!
//! Thin wiring, as the nodes are: every number comes from the same functions the runs call.
//! - [`Env`]: a [`qvec_core::Environment`] (the MuJoCo pot lift of `qvec_scene`, or a matrix
//!   game of `qvec_core::games`), stepped with one action per agent. The PettingZoo
//!   `ParallelEnv`s (`qvec_arms.env`) sit on it.
//! - [`select`], [`strategy`], [`choices`]: the core's operators on n agents' Q-tables over the
//!   joint actions (row-major, agent 0 most significant, as `qvec_core::space`), with the shared
//!   draws' keys ([`DrawKey`] as a 4-tuple). `qvec_arms.operators` takes numpy arrays or torch
//!   tensors and calls these.
//!
//! - [`Env::record`]: the episodes an `Env` plays, written as an evaluation bag of our MCAP
//!   layout (the sim's SimStates and robot topics, built by `qvec_args::sim_msgs` as the sim node
//!   builds them), and [`classify`]: a bag's behaviour classes, by the reproduction's classifier.
//!
//! Errors are Python `ValueError`s naming the value and what was expected.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use qvec_core::draw::DrawKey;
use qvec_core::env::{Environment, Preset};
use qvec_core::games::build_game;
use qvec_core::operators::{self, Operator, OutcomeKind, TieBreak};
use qvec_core::JointSpace;
use qvec_scene::render::SceneRenderer;
use qvec_scene::{PotLift, SceneChoice, SceneConfig};
use qvec_args::sim_msgs::{self, SimStates};
use qvec_bag::{now_ns, BagWriter, WriterOptions, ENV_METADATA, RUN_METADATA};
use qvec_msgs::{RosMessage, SimState, Topic, DEFAULT_NAMESPACE};
use std::collections::BTreeMap;

fn bad(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// What an [`Env`] steps: the scene keeps its type for the qpos and the renderer.
enum Inner {
    Scene(Box<PotLift>),
    Game(qvec_core::games::MatrixGame),
}

impl Inner {
    fn env(&mut self) -> &mut dyn Environment {
        match self {
            Inner::Scene(s) => s.as_mut(),
            Inner::Game(g) => g,
        }
    }
    fn env_ref(&self) -> &dyn Environment {
        match self {
            Inner::Scene(s) => s.as_ref(),
            Inner::Game(g) => g,
        }
    }
}

/// One environment of n agents with discrete actions. Deterministic given its seed and the
/// episode number of each reset, as in the runs.
#[pyclass(unsendable, module = "qvec_arms._native")]
pub struct Env {
    inner: Inner,
    /// The scene's renderers, by (camera, width, height): opening one costs an OpenGL context.
    renderers: Vec<((String, u32, u32), SceneRenderer)>,
    recording: Option<Recording>,
}

/// An evaluation bag being written: every reset and step of the `Env` from [`Env::record`] on.
struct Recording {
    bag: BagWriter,
    states: SimStates,
    space: JointSpace,
    /// The episode and step of the last state written (none before the first reset).
    at: Option<(u64, u64)>,
    episodes: u64,
}

impl Recording {
    fn write<T: RosMessage>(&mut self, topic: Topic, msg: &T) -> PyResult<()> {
        let ch = self.bag.channel(&topic.full_name(DEFAULT_NAMESPACE), &T::ros_name(), topic.qos()).map_err(bad)?;
        let t = now_ns();
        self.bag.write_raw(ch, t, t, &qvec_msgs::cdr_encode(msg)).map_err(bad)
    }

    /// A state and, for the scene, its robot topics stamped alike.
    fn state(&mut self, msg: SimState, robot: Option<qvec_core::env::RobotState>) -> PyResult<()> {
        self.at = Some((msg.episode, msg.step));
        self.write(Topic::SimState, &msg)?;
        if let Some(r) = robot {
            let (joints, tf) = sim_msgs::robot_state(&msg.header, r);
            self.write(Topic::JointStates, &joints)?;
            self.write(Topic::Tf, &tf)?;
        }
        Ok(())
    }
}

#[pymethods]
impl Env {
    /// The MuJoCo pot lift: `preset` (case1, case2, table3, tri_case1, tri_case2, tri_asym), or
    /// case 1's scene of `arms` arms (2-4); `costs` "c1,...,cn" over it; `scene_toml` a whole
    /// scene (`qvec scene-config` prints one), the preset's costs over it. `seed`: the run seed
    /// of the reset noise (episode e resets from (seed, e)).
    #[staticmethod]
    #[pyo3(signature = (preset=None, arms=None, costs=None, scene_toml=None, seed=0))]
    fn pot_lift(preset: Option<&str>, arms: Option<usize>, costs: Option<String>, scene_toml: Option<&str>, seed: u64) -> PyResult<Self> {
        let preset = preset.map(str::parse::<Preset>).transpose().map_err(|e| bad(format!("preset: {e}")))?;
        let base = scene_toml.map(|t| toml::from_str::<SceneConfig>(t).map_err(|e| bad(format!("scene_toml: {e}")))).transpose()?;
        let cfg = SceneChoice { base, preset, arms, costs }.build().map_err(bad)?;
        let env = PotLift::new(cfg, seed).map_err(bad)?;
        Ok(Self { inner: Inner::Scene(Box::new(env)), renderers: Vec::new(), recording: None })
    }

    /// A matrix game, repeated: a preset (table1, table2, table3, pd, pennies) or the text of a
    /// game file (`game_toml`, qvec_core::games), `costs` (c1, c2) for the paper's tables,
    /// `horizon` steps per episode (default the game's).
    #[staticmethod]
    #[pyo3(signature = (game="table1", game_toml=None, costs=None, horizon=None))]
    fn matrix_game(game: &str, game_toml: Option<&str>, costs: Option<(f32, f32)>, horizon: Option<u64>) -> PyResult<Self> {
        let g = build_game(game, game_toml, costs.map(|(a, b)| [a, b]), horizon).map_err(bad)?;
        Ok(Self { inner: Inner::Game(g), renderers: Vec::new(), recording: None })
    }

    /// The environment's description: name, action_sizes, action_labels, state_dim,
    /// state_names, horizon, reward_terms, diagnostics; for the scene also arms and costs.
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.env_ref().spec();
        let d = PyDict::new(py);
        d.set_item("name", &s.name)?;
        d.set_item("action_sizes", &s.action_sizes)?;
        d.set_item("action_labels", &s.action_labels)?;
        d.set_item("state_dim", s.state_dim)?;
        d.set_item("state_names", &s.state_names)?;
        d.set_item("horizon", s.horizon)?;
        d.set_item("reward_terms", &s.reward_terms)?;
        d.set_item("diagnostics", &s.diagnostics)?;
        if let Inner::Scene(p) = &self.inner {
            d.set_item("arms", p.arms())?;
            d.set_item("costs", &p.config().costs)?;
            d.set_item("scene_toml", toml::to_string(p.config()).map_err(bad)?)?;
        }
        Ok(d)
    }

    /// The run seed of the reset noise from now on (the scene; a matrix game has none).
    fn set_seed(&mut self, seed: u64) {
        if let Inner::Scene(p) = &mut self.inner {
            p.set_seed(seed);
        }
    }

    /// Starts episode `episode` and returns s_0.
    fn reset(&mut self, episode: u64) -> PyResult<Vec<f32>> {
        let obs = self.inner.env().reset(episode).map_err(bad)?;
        if let Some(r) = &mut self.recording {
            let env = self.inner.env_ref();
            r.episodes += 1;
            r.state(r.states.reset(episode, obs.clone(), env.diagnostics()), env.robot_state())?;
        }
        Ok(obs)
    }

    /// One control step of the joint action (one action per agent): a dict of state, rewards,
    /// reward_terms (per agent, in spec's reward_terms order), terminal, truncated, diagnostics.
    fn step<'py>(&mut self, py: Python<'py>, joint: Vec<usize>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.inner.env().step(&joint).map_err(bad)?;
        if let Some(rec) = &mut self.recording {
            let Some((e, t)) = rec.at else { return Err(bad("step while recording, before any reset: reset the env first")) };
            let index = rec.space.encode(&joint).ok_or_else(|| bad(format!("joint action {joint:?} outside the joint space")))?;
            let env = self.inner.env_ref();
            rec.state(rec.states.after(e, t + 1, &joint, index, r.clone()), env.robot_state())?;
        }
        let d = PyDict::new(py);
        d.set_item("state", r.state)?;
        d.set_item("rewards", r.rewards)?;
        d.set_item("reward_terms", r.reward_terms)?;
        d.set_item("terminal", r.terminal)?;
        d.set_item("truncated", r.truncated)?;
        d.set_item("diagnostics", r.diagnostics)?;
        Ok(d)
    }

    /// Record every later reset and step into the MCAP bag `path` (replaced), as the recorder
    /// records a run's evaluation: SimStates on /qvec/sim_state (run id `run_id`), and for the
    /// scene /robot_description, /tf_static, /joint_states and /tf. `metadata` (str to str) goes
    /// into the bag's run metadata beside the run id; give the scene (scene_preset, costs), the
    /// seed and who acted (e.g. algorithm=qmix). [`Env::finish_recording`] closes the bag.
    #[pyo3(signature = (path, run_id, metadata=None))]
    fn record(&mut self, path: &str, run_id: &str, metadata: Option<BTreeMap<String, String>>) -> PyResult<()> {
        if self.recording.is_some() {
            return Err(bad("record: a recording is in progress; finish_recording() first"));
        }
        let mut meta = metadata.unwrap_or_default();
        meta.insert("run_id".into(), run_id.into());
        meta.insert("qvec_version".into(), env!("CARGO_PKG_VERSION").into());
        meta.insert("recorder".into(), format!("qvec_arms {} (Python, no DDS)", env!("CARGO_PKG_VERSION")));
        meta.insert("recorded_at_ns".into(), now_ns().to_string());
        let env = self.inner.env_ref();
        let spec = env.spec().clone();
        let mut bag = BagWriter::create(std::path::Path::new(path), &WriterOptions::default()).map_err(bad)?;
        bag.write_metadata(RUN_METADATA, meta).map_err(bad)?;
        let space = JointSpace::new(&spec.action_sizes).map_err(bad)?;
        let mut rec = Recording { bag, states: SimStates::new(run_id, &spec), space, at: None, episodes: 0 };
        if let Some(model) = env.robot_model().map_err(bad)? {
            let (urdf, fixed) = sim_msgs::robot_static(model);
            rec.write(Topic::RobotDescription, &urdf)?;
            rec.write(Topic::TfStatic, &fixed)?;
        }
        self.recording = Some(rec);
        Ok(())
    }

    /// Close the bag of [`Env::record`] (with the environment's metadata: its spec, the number
    /// of episodes) and return how many messages it holds.
    fn finish_recording(&mut self) -> PyResult<u64> {
        let Some(mut r) = self.recording.take() else { return Err(bad("finish_recording: nothing is being recorded (call record first)")) };
        let spec = self.inner.env_ref().spec();
        let sizes: Vec<u32> = spec.action_sizes.iter().map(|&k| k as u32).collect();
        let spec_json = serde_json::to_string(spec).map_err(bad)?;
        let m = qvec_bag::env_metadata(r.states.run_id(), &spec.name, &sizes, spec.state_dim as u32, spec.horizon, r.episodes, &spec_json);
        r.bag.write_metadata(ENV_METADATA, m).map_err(bad)?;
        let n = r.bag.messages;
        r.bag.finish().map_err(bad)?;
        Ok(n)
    }

    /// The diagnostics of the current state (spec's diagnostics order).
    fn diagnostics(&self) -> Vec<f64> {
        self.inner.env_ref().diagnostics()
    }

    /// The scene's MuJoCo qpos now (every joint of the model, the pot's free joint included).
    fn qpos(&self) -> PyResult<Vec<f64>> {
        match &self.inner {
            Inner::Scene(p) => Ok(p.data().qpos().to_vec()),
            Inner::Game(_) => Err(bad("qpos: a matrix game has no physics")),
        }
    }

    /// The scene now, through the MJCF camera `camera` (front, close, side; top with more than
    /// two arms), as `height * width * 3` RGB bytes (offscreen, EGL: no display needed).
    #[pyo3(signature = (camera="front", width=480, height=360))]
    fn render<'py>(&mut self, py: Python<'py>, camera: &str, width: u32, height: u32) -> PyResult<Bound<'py, PyBytes>> {
        let Inner::Scene(p) = &self.inner else { return Err(bad("render: a matrix game has no scene to draw")) };
        let qpos = p.data().qpos().to_vec();
        let key = (camera.to_string(), width, height);
        let i = match self.renderers.iter().position(|(k, _)| *k == key) {
            Some(i) => i,
            None => {
                let r = SceneRenderer::new(p.config(), camera, width, height).map_err(|e| bad(format!("{e:#}")))?;
                self.renderers.push((key, r));
                self.renderers.len() - 1
            }
        };
        let img = self.renderers[i].1.render(&qpos).map_err(|e| bad(format!("{e:#}")))?;
        Ok(PyBytes::new(py, img.as_raw()))
    }
}

/// A draw key as Python passes it: (seed, episode, step, sample).
type Key = (u64, u64, u64, u64);

fn key(k: Key) -> DrawKey {
    DrawKey { seed: k.0, episode: k.1, step: k.2, sample: k.3 }
}

fn unkey(k: DrawKey) -> Key {
    (k.seed, k.episode, k.step, k.sample)
}

fn operator(name: &str) -> PyResult<Operator> {
    name.parse::<Operator>().map_err(bad)
}

fn tie_break(name: &str) -> PyResult<TieBreak> {
    match name {
        "per_step" => Ok(TieBreak::PerStep),
        "per_run" => Ok(TieBreak::PerRun),
        "leader" => Ok(TieBreak::Leader),
        other => Err(bad(format!("tie_break {other:?}: expected per_step, per_run or leader"))),
    }
}

/// The joint space of `sizes` and `q` checked against it: n tables of prod(sizes) values each.
fn game<'a>(sizes: &[usize], q: &'a [Vec<f32>]) -> PyResult<(JointSpace, Vec<&'a [f32]>)> {
    let space = JointSpace::new(sizes).map_err(|e| bad(format!("sizes {sizes:?}: {e}")))?;
    if q.len() != space.n_agents() {
        return Err(bad(format!("q has {} tables; expected one per agent ({}) for sizes {sizes:?}", q.len(), space.n_agents())));
    }
    if let Some((i, t)) = q.iter().enumerate().find(|(_, t)| t.len() != space.len()) {
        return Err(bad(format!("q[{i}] has {} values; expected {} (every joint action of sizes {sizes:?})", t.len(), space.len())));
    }
    if let Some(i) = q.iter().position(|t| t.iter().any(|v| !v.is_finite())) {
        return Err(bad(format!("q[{i}] holds a value that is not finite; expected finite Q-values")));
    }
    Ok((space, q.iter().map(Vec::as_slice).collect()))
}

/// How an operator reached its choice, in the core's own spelling (its serde names: unique, tie,
/// no_pure_nash, mixed).
fn kind_name(k: OutcomeKind) -> String {
    serde_json::to_value(k).ok().and_then(|v| v.as_str().map(str::to_string)).expect("an OutcomeKind serialises as its name")
}

/// a* = P{q}: the joint action (index, row-major), how it was reached (unique, tie,
/// no_pure_nash, mixed) and the number of candidates, exactly as the agents choose it.
/// `sample_key`: the draw that samples a distribution operator's joint action (default `key`);
/// `leader`: the agent whose values choose among several pure equilibria (tie_break leader).
#[pyfunction]
#[pyo3(signature = (op, sizes, q, key_, tolerance=0.0, leader=None, sample_key=None))]
fn select(op: &str, sizes: Vec<usize>, q: Vec<Vec<f32>>, key_: Key, tolerance: f32, leader: Option<usize>, sample_key: Option<Key>) -> PyResult<(usize, String, usize)> {
    let op = operator(op)?;
    let (space, tables) = game(&sizes, &q)?;
    if let Some(m) = op.max_agents().filter(|&m| space.n_agents() > m) {
        return Err(bad(format!("{op} takes at most {m} agents; sizes {sizes:?} has {}", space.n_agents())));
    }
    if let Some(l) = leader.filter(|&l| l >= space.n_agents()) {
        return Err(bad(format!("leader {l}: expected an agent, 0..{}", space.n_agents())));
    }
    if !(tolerance >= 0.0) {
        return Err(bad(format!("tolerance {tolerance}: expected >= 0")));
    }
    let k = key(key_);
    let o = operators::select_sampled(op, &space, &tables, k, sample_key.map_or(k, key), tolerance, leader);
    Ok((o.joint, kind_name(o.kind), o.candidates))
}

/// The distribution a distribution operator (ce_utilitarian, ce_egalitarian, nash_mixed) chooses
/// on q: sigma over the joint actions, and whether a tie-break chose it; None for the operators
/// that choose one joint action.
#[pyfunction]
#[pyo3(signature = (op, sizes, q, key_))]
fn strategy(op: &str, sizes: Vec<usize>, q: Vec<Vec<f32>>, key_: Key) -> PyResult<Option<(Vec<f64>, bool)>> {
    let op = operator(op)?;
    let (space, tables) = game(&sizes, &q)?;
    if let Some(m) = op.max_agents().filter(|&m| space.n_agents() > m) {
        return Err(bad(format!("{op} takes at most {m} agents; sizes {sizes:?} has {}", space.n_agents())));
    }
    Ok(operators::strategy(op, &space, &tables, key(key_)).map(|s| (s.sigma, s.tied)))
}

/// Every joint action the operator may choose on q (its optimal set before the tie-break).
#[pyfunction]
#[pyo3(signature = (op, sizes, q, tolerance=0.0))]
fn choices(op: &str, sizes: Vec<usize>, q: Vec<Vec<f32>>, tolerance: f32) -> PyResult<Vec<usize>> {
    let op = operator(op)?;
    if op.is_mixed() {
        return Err(bad(format!("choices: {op} chooses a distribution; use strategy()")));
    }
    let (space, tables) = game(&sizes, &q)?;
    Ok(operators::choices(op, &space, &tables, tolerance))
}

/// The key of the tie-break draw when acting at (episode, step) under `tie_break`.
#[pyfunction]
#[pyo3(signature = (seed, episode, step, tie_break="per_step"))]
fn acting_key(seed: u64, episode: u64, step: u64, tie_break: &str) -> PyResult<Key> {
    Ok(unkey(self::tie_break(tie_break)?.acting_key(seed, episode, step)))
}

/// The key of the draw for sample `sample` of training batch `update` under `tie_break`.
#[pyfunction]
#[pyo3(signature = (seed, update, sample, tie_break="per_step"))]
fn training_key(seed: u64, update: u64, sample: u64, tie_break: &str) -> PyResult<Key> {
    Ok(unkey(self::tie_break(tie_break)?.training_key(seed, update, sample)))
}

/// The key a distribution operator's acting sample is drawn with at (episode, step).
#[pyfunction]
fn sample_key(seed: u64, episode: u64, step: u64) -> Key {
    unkey(DrawKey::acting(seed, episode, step))
}

/// The leader of tie_break "leader" for a run seed (None for the other tie-breaks).
#[pyfunction]
#[pyo3(signature = (seed, n_agents, tie_break="leader"))]
fn leader(seed: u64, n_agents: usize, tie_break: &str) -> PyResult<Option<usize>> {
    Ok(self::tie_break(tie_break)?.leader(seed, n_agents))
}

/// Every operator's name: the paper's, the welfare baseline, the distribution operators.
#[pyfunction]
fn operator_names() -> Vec<&'static str> {
    Operator::EVERY.map(Operator::name).to_vec()
}

/// Every scene preset's name.
#[pyfunction]
fn preset_names() -> Vec<&'static str> {
    Preset::ALL.map(Preset::name).to_vec()
}

/// Every matrix-game preset's name.
#[pyfunction]
fn game_names() -> Vec<&'static str> {
    qvec_core::games::PRESETS.to_vec()
}

/// The checkout this module was built from (where its scenes' MJCF was, at build time).
/// The behaviour classes of a bag's episodes (an evaluation bag, ours or [`Env::record`]'s) by
/// the reproduction's classifier (`qvec classify BAG [--expect CELL]`, default thresholds): its
/// report as JSON; with `expect` (a cell of the reproduction's plan, e.g. case1-nash) also that
/// cell's expected behaviour and whether the episodes meet it.
#[pyfunction]
#[pyo3(signature = (bag, expect=None))]
fn classify(bag: &str, expect: Option<&str>) -> PyResult<String> {
    let cell = expect.map(str::parse::<qvec_tools::experiment::Cell>).transpose().map_err(|e| bad(format!("expect: {e}")))?;
    let b = qvec_bag::Bag::open(std::path::Path::new(bag)).map_err(|e| bad(format!("{bag}: {e}")))?;
    let episodes = qvec_tools::episodes_from_bag(&b).map_err(|e| bad(format!("{e:#}")))?;
    let name = cell.map(|c| c.to_string()).unwrap_or_default();
    let expectation = cell.map(|c| c.spec().expectation(&name));
    let report = qvec_scene::behaviour::report(&episodes, &qvec_scene::behaviour::Thresholds::default(), expectation).map_err(|e| bad(format!("{bag}: {e:#}")))?;
    serde_json::to_string(&report).map_err(bad)
}

#[pyfunction]
fn built_from() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../..").to_string()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    for f in [
        wrap_pyfunction!(select, m)?,
        wrap_pyfunction!(strategy, m)?,
        wrap_pyfunction!(choices, m)?,
        wrap_pyfunction!(acting_key, m)?,
        wrap_pyfunction!(training_key, m)?,
        wrap_pyfunction!(sample_key, m)?,
        wrap_pyfunction!(leader, m)?,
        wrap_pyfunction!(operator_names, m)?,
        wrap_pyfunction!(preset_names, m)?,
        wrap_pyfunction!(game_names, m)?,
        wrap_pyfunction!(built_from, m)?,
        wrap_pyfunction!(classify, m)?,
    ] {
        m.add_function(f)?;
    }
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
