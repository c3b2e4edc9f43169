//! The numerics fingerprint of this build: one SHA-256 over the bits that a fixed set of small
//! computations gives, each made through the code a run takes (the core's draws, operators,
//! networks, Adam, replay and step routine, the in-process runner the nodes equal bit for bit,
//! and the MuJoCo scenes built as `qvec train` builds them). Two builds with the same
//! fingerprint compute alike on every path a run depends on; a change that moves a run's
//! numbers moves it. Every run records it (the run manifest, hence every bag's metadata, and the
//! reproduction's results), so that a result made by other numerics is known to be outdated.
//!
//! Parts, each hashed on its own so that a difference can be named ([`Fingerprint::differing`]):
//! - `draws`: the shared draws of every purpose, the tie-break keys and leader of each
//!   tie-break rule, epsilon-greedy exploration, and the replay buffer's batch indices;
//! - `operators`: every operator's acting choice (the distribution operators' distributions
//!   too), their batched target form and NashConv, on fixed tables full of ties, for two and
//!   three agents;
//! - `network`: for 2, 3 and 4 arms, the agents of the MuJoCo runs' configuration
//!   (`nodes/config/arms.toml`): the dueling network's forward pass, and one update (a batch
//!   drawn from the replay buffer, the operator's targets, Adam);
//! - `mock`: a few training episodes and a greedy one of the in-process runner per method, on a
//!   two-agent game and (the methods defined for three) a three-agent game, under four
//!   configurations that together take every value of `tie_break`, `exploration`,
//!   `step_order`, `loss` and `head`;
//! - `scenes`: a few control steps of each MuJoCo scene (every preset, of two and three arms,
//!   and four arms) under fixed actions: states, rewards, reward terms and diagnostics;
//! - `arms`: one training episode of the runner on the two-arm scene with `arms.toml`.
//!
//! The hash reads only bit patterns, lengths and counts, in a fixed order, so it is the same in
//! every process; libtorch runs on one intra-op thread, as in every agent
//! ([`qvec_core::net::one_intra_op_thread`]).

use anyhow::{anyhow, Context, Result};
use qvec_core::draw::{derive_seed, DrawKey, Purpose};
use qvec_core::net::Head;
use qvec_core::operators::{select_batch, strategy, strategy_for_target, strategy_outcome};
use qvec_core::replay::{ReplayBuffer, Transition};
use qvec_core::runner::{EpisodeLog, Runner};
use qvec_core::{Agent, Config, Environment, Exploration, JointSpace, Method, Operator, Outcome, StepOrder, TieBreak};
use sha2::{Digest, Sha256};
use std::path::Path;
use std::sync::OnceLock;

/// The committed file that holds the fingerprint of the code that made the committed results
/// (`docs/results/runs/`), relative to the repository: `qvec fingerprint` writes its form.
pub const GOLDEN: &str = "docs/results/fingerprint.txt";

/// The part names, in the order they are computed and hashed.
pub const PARTS: [&str; 6] = ["draws", "operators", "network", "mock", "scenes", "arms"];

/// A fingerprint: the whole digest and each part's, as lowercase hex.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fingerprint {
    pub digest: String,
    pub parts: Vec<(String, String)>,
}

impl Fingerprint {
    /// The first 12 hex digits, for tables and log lines.
    pub fn short(&self) -> &str {
        short(&self.digest)
    }

    /// The text form (what `qvec fingerprint` prints and [`GOLDEN`] holds): `fingerprint HEX`,
    /// then one `PART HEX` line per part.
    pub fn to_text(&self) -> String {
        let mut s = format!("fingerprint {}\n", self.digest);
        for (name, hex) in &self.parts {
            s.push_str(&format!("{name} {hex}\n"));
        }
        s
    }

    /// Reads [`Fingerprint::to_text`]'s form; lines starting with `#` and blank lines are
    /// comments.
    pub fn parse(text: &str) -> Result<Fingerprint> {
        let mut digest = None;
        let mut parts = Vec::new();
        for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#')) {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let [name, hex] = fields[..] else {
                return Err(anyhow!("line {}: {line:?}; expected NAME HEX", n + 1));
            };
            anyhow::ensure!(hex.len() == 64 && hex.bytes().all(|b| b.is_ascii_hexdigit()), "line {}: {hex:?} is not a SHA-256 in hex (64 digits)", n + 1);
            match name {
                "fingerprint" => digest = Some(hex.to_ascii_lowercase()),
                part => parts.push((part.to_string(), hex.to_ascii_lowercase())),
            }
        }
        let digest = digest.ok_or_else(|| anyhow!("no `fingerprint HEX` line"))?;
        Ok(Fingerprint { digest, parts })
    }

    /// The parts whose digests differ from `other`'s, or that only one of them has.
    pub fn differing(&self, other: &Fingerprint) -> Vec<String> {
        let names: std::collections::BTreeSet<&String> = self.parts.iter().chain(&other.parts).map(|(n, _)| n).collect();
        let get = |f: &Fingerprint, n: &str| f.parts.iter().find(|(m, _)| m == n).map(|(_, h)| h.clone());
        names.into_iter().filter(|n| get(self, n) != get(other, n)).cloned().collect()
    }
}

/// [`GOLDEN`]'s text: what the file is and what to do when the code's fingerprint differs,
/// then the fingerprint's text form.
pub fn golden_text(fp: &Fingerprint) -> String {
    format!(
        "# The numerics fingerprint (`qvec fingerprint`, qvec_tools::fingerprint) of the code that made the committed\n\
         # results (docs/results/runs/): every result must carry it, and the golden test (nodes/tools/tests/fingerprint.rs)\n\
         # fails when the code computes another. A change that moves it moves the numbers of runs: rerun the affected\n\
         # cells (`qvec reproduce` reruns every result made by other numerics), then write this file with\n\
         # `qvec fingerprint --write-golden` in the same commit.\n{}",
        fp.to_text()
    )
}

/// The first 12 hex digits of a digest.
pub fn short(digest: &str) -> &str {
    &digest[..digest.len().min(12)]
}

/// This build's fingerprint, computed once per process (the first call pays for it: 1.6-1.9 s
/// on the 2-core development machine, dev and release build alike) and then shared.
pub fn current() -> Result<&'static Fingerprint> {
    static CURRENT: OnceLock<Result<Fingerprint, String>> = OnceLock::new();
    CURRENT
        .get_or_init(|| {
            let root = crate::launch::repo_root().map_err(|e| format!("{e:#}"))?;
            compute(&root).map_err(|e| format!("{e:#}"))
        })
        .as_ref()
        .map_err(|e| anyhow!("the numerics fingerprint: {e}"))
}

/// Computes the fingerprint afresh ([`current`] caches it); `root` is the repository, for
/// `nodes/config/arms.toml` and the MJCF.
pub fn compute(root: &Path) -> Result<Fingerprint> {
    qvec_core::net::one_intra_op_thread();
    let arms_config = qvec_args::ConfigArgs::default().load_or(&root.join("nodes/config/arms.toml"))?;
    let mut parts = Vec::new();
    for name in PARTS {
        let mut h = Bits::default();
        match name {
            "draws" => draws(&mut h),
            "operators" => operators(&mut h),
            "network" => network(&mut h, &arms_config)?,
            "mock" => mock(&mut h)?,
            "scenes" => scenes(&mut h)?,
            "arms" => arms(&mut h, &arms_config)?,
            _ => unreachable!("PARTS names every part"),
        }
        parts.push((name.to_string(), h.hex()));
    }
    let mut whole = Sha256::new();
    for (name, hex) in &parts {
        whole.update(format!("{name} {hex}\n"));
    }
    Ok(Fingerprint { digest: hex(&whole.finalize()), parts })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A hash of values by their bits, each sequence prefixed by its length.
#[derive(Default)]
struct Bits(Sha256);

impl Bits {
    fn u64(&mut self, x: u64) {
        self.0.update(x.to_le_bytes());
    }
    fn f64(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        v.iter().for_each(|x| self.0.update(x.to_bits().to_le_bytes()));
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        v.iter().for_each(|&x| self.f64(x));
    }
    fn usizes(&mut self, v: &[usize]) {
        self.u64(v.len() as u64);
        v.iter().for_each(|&x| self.u64(x as u64));
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        self.0.update(b);
    }
    fn outcome(&mut self, o: &Outcome) {
        self.u64(o.joint as u64);
        self.u64(o.kind as u64);
        self.u64(o.candidates as u64);
    }
    fn hex(self) -> String {
        hex(&self.0.finalize())
    }
}

const PURPOSES: [Purpose; 7] = [Purpose::TieBreak, Purpose::Explore, Purpose::RandomAction, Purpose::Replay, Purpose::Init, Purpose::EnvReset, Purpose::Mix];
const TIE_BREAKS: [TieBreak; 3] = [TieBreak::PerStep, TieBreak::PerRun, TieBreak::Leader];

/// A fixed stream of numbers (splitmix64 of a counter), for tables and states.
fn stream(seed: u64) -> impl FnMut() -> u64 {
    let mut state = seed;
    move || {
        state = qvec_core::draw::splitmix64(state);
        state
    }
}

fn draws(h: &mut Bits) {
    for seed in [0u64, 1, 7, u64::MAX] {
        let keys = [DrawKey::acting(seed, 3, 11), DrawKey::training(seed, 42, 5), DrawKey::per_run(seed), DrawKey::acting(seed, 0, 0).with_sample(9)];
        for key in keys {
            for p in PURPOSES {
                for sub in 0..3 {
                    h.u64(key.u64(p, sub));
                    h.f64(key.unit(p, sub));
                    h.u64(key.below(p, sub, 16) as u64);
                }
            }
        }
        for tb in TIE_BREAKS {
            for key in [tb.acting_key(seed, 2, 5), tb.training_key(seed, 9, 3)] {
                h.u64(key.u64(Purpose::TieBreak, 0));
            }
            for n in 2..=4 {
                h.u64(tb.leader(seed, n).map_or(u64::MAX, |l| l as u64));
            }
        }
        (0..4).for_each(|i| h.u64(derive_seed(seed, Purpose::Init, i)));
        let space = JointSpace::new(&[4, 4, 4]).expect("a 4x4x4 space");
        for exploration in [Exploration::Joint, Exploration::PerAgent] {
            for step in 0..8 {
                let (joint, explored) = qvec_core::dqn::explore(exploration, &space, DrawKey::acting(seed, 1, step), 0.4, 21);
                h.u64(joint as u64);
                h.u64(explored as u64);
            }
        }
    }
    // A buffer that has wrapped: its indices depend on its length, its rows on the overwrite.
    let mut replay = ReplayBuffer::new(3, 10);
    for t in 0..13u32 {
        let x = t as f32;
        replay.push(&Transition { state: vec![x, -x, 0.5 * x], joint: t as usize % 16, reward: 0.25 * x, next_state: vec![x + 1.0, -x - 1.0, 0.5 * x + 0.5], terminal: t % 5 == 4 });
    }
    for update in 1..6 {
        h.usizes(&replay.sample_indices(3, update, 8));
    }
}

/// Agent i's table over `space` with small integers (ties everywhere) or, with `fine`,
/// quarter steps.
fn tables(space: &JointSpace, next: &mut impl FnMut() -> u64, fine: bool) -> Vec<Vec<f32>> {
    let scale = if fine { 0.25 } else { 1.0 };
    (0..space.n_agents()).map(|_| (0..space.len()).map(|_| ((next() % 9) as f32 - 4.0) * scale).collect()).collect()
}

fn operators(h: &mut Bits) {
    let mut next = stream(11);
    for sizes in [vec![2, 2], vec![4, 4], vec![4, 4, 4]] {
        let space = JointSpace::new(&sizes).expect("a joint space");
        for trial in 0..6u64 {
            let q = tables(&space, &mut next, trial % 2 == 1);
            let rows: Vec<&[f32]> = q.iter().map(Vec::as_slice).collect();
            for op in Operator::EVERY.into_iter().filter(|op| op.max_agents().is_none_or(|m| m >= sizes.len())) {
                for (k, tb) in TIE_BREAKS.into_iter().enumerate() {
                    let cfg = Config { seed: trial, method: Method::QVector(op), tie_break: tb, nash_tolerance: [0.0, 0.5, 1.0][k], ..Config::default() };
                    let (outcome, chosen) = qvec_core::dqn::choice(&cfg, &space, &rows, trial, k as u64);
                    h.outcome(&outcome);
                    h.f64s(&chosen.sigma);
                    h.f64(qvec_core::strategies::nash_conv(&space, &rows, &chosen.sigma));
                }
                let key = DrawKey::training(trial, 5, 1);
                if let (Some(a), Some(b)) = (strategy(op, &space, &rows, key), strategy_for_target(op, &space, &rows, key)) {
                    h.f64s(&a.sigma);
                    h.f64s(&b.sigma);
                    h.outcome(&strategy_outcome(&a, DrawKey::acting(trial, 0, 3)));
                    h.f64(qvec_core::strategies::ce_violation(&space, &rows, &a.sigma));
                }
            }
        }
        // The batched form of the targets: four samples' tables side by side.
        let batch: Vec<Vec<Vec<f32>>> = (0..4).map(|b| tables(&space, &mut next, b % 2 == 0)).collect();
        let flat: Vec<Vec<f32>> = (0..space.n_agents()).map(|i| batch.iter().flat_map(|t| t[i].iter().copied()).collect()).collect();
        let rows: Vec<&[f32]> = flat.iter().map(Vec::as_slice).collect();
        for op in Operator::ALL {
            for tb in TIE_BREAKS {
                let leader = tb.leader(2, space.n_agents());
                select_batch(op, &space, &rows, batch.len(), |s| tb.training_key(2, 7, s), 0.0, leader).iter().for_each(|o| h.outcome(o));
            }
        }
    }
}

/// A MuJoCo scene as `qvec train --costs PRESET` (or `--arms N`) builds it.
fn scene(preset: Option<qvec_scene::Preset>, arms: Option<usize>) -> Result<qvec_scene::PotLift> {
    let cfg = qvec_scene::SceneChoice { preset, arms, ..Default::default() }.build()?;
    qvec_scene::PotLift::new(cfg, 3).map_err(|e| anyhow!("{e}"))
}


fn network(h: &mut Bits, arms_config: &Config) -> Result<()> {
    for arms in 2..=4 {
        let spec = scene(None, Some(arms))?.spec().clone();
        let cfg = Config { learning_starts: arms_config.batch_size as u64, ..arms_config.clone() };
        let mut agents = (0..arms).map(|i| Agent::new(i, &spec, &cfg)).collect::<Result<Vec<_>, _>>()?;
        let space = agents[0].space().clone();
        let mut next = stream(arms as u64);
        let state = |next: &mut dyn FnMut() -> u64| (0..spec.state_dim).map(|_| (next() >> 40) as f32 / (1u64 << 23) as f32 - 1.0).collect::<Vec<f32>>();
        let mut s = state(&mut next);
        for t in 0..cfg.batch_size + 3 {
            let s2 = state(&mut next);
            for a in agents.iter_mut() {
                let reward = (t % 7) as f32 - 3.0 + 0.5 * a.id() as f32;
                a.observe(Transition { state: s.clone(), joint: (t * 5) % space.len(), reward, next_state: s2.clone(), terminal: false });
            }
            s = s2;
        }
        for a in &agents {
            h.f32s(&a.q_values(&s));
        }
        let batches: Vec<_> = agents.iter_mut().map(|a| a.next_update()).collect::<Option<Vec<_>>>().ok_or_else(|| anyhow!("{arms} arms: no update was due"))?;
        let q_next: Vec<Vec<f32>> = agents.iter().zip(&batches).map(|(a, b)| a.q_next(b)).collect();
        for (a, b) in agents.iter_mut().zip(&batches) {
            h.usizes(&b.indices);
            let st = a.learn(b, &q_next);
            h.u64(st.update);
            h.f64(st.loss);
            h.f64(st.mean_q);
            h.usizes(&[st.ties, st.no_pure_nash, st.target_synced as usize]);
            h.bytes(&a.weights_bytes());
            h.f32s(&a.q_values(&s));
        }
    }
    Ok(())
}

/// The configuration of mock case `k`: short schedules and small networks (updates from the
/// 17th step, a buffer that wraps, target copies every 5 updates), and one of four styles.
fn mock_config(method: Method, k: usize) -> Config {
    let mut c = Config {
        seed: k as u64,
        method,
        learning_starts: 16,
        batch_size: 8,
        buffer_size: 40,
        target_every: 5,
        epsilon_decay_steps: 40,
        hidden: vec![16, 16],
        ..Config::default()
    };
    match k % 4 {
        0 => {}
        1 => (c.gamma, c.tie_break, c.exploration, c.step_order) = (0.5, TieBreak::Leader, Exploration::PerAgent, StepOrder::LearnDuringPhysics),
        2 => (c.tie_break, c.step_order, c.loss, c.head) = (TieBreak::PerRun, StepOrder::LearnDuringPhysics, qvec_core::dqn::Loss::Mse, Head::Plain),
        _ => (c.tie_break, c.exploration, c.nash_tolerance, c.train_every) = (TieBreak::Leader, Exploration::PerAgent, 0.25, 2),
    }
    c
}

fn episode(h: &mut Bits, log: &EpisodeLog) {
    let r = &log.record;
    for x in [r.episode, r.steps, r.explored, r.no_pure_nash, r.updates] {
        h.u64(x);
    }
    h.f64s(&r.returns);
    h.usizes(&r.joints);
    for x in [r.epsilon, r.mean_loss, r.mean_nash_conv, r.mean_q] {
        h.f64(x);
    }
    r.outcomes.iter().for_each(|&o| h.u64(o));
    h.f64s(&log.final_diagnostics);
}

/// Training episodes of each mock case, then a greedy one.
const MOCK_EPISODES: u64 = 5;

fn mock(h: &mut Bits) -> Result<()> {
    let mut k = 0;
    for (sizes, seed) in [(vec![4usize, 4], 1u64), (vec![4, 4, 4], 2)] {
        let space = JointSpace::new(&sizes).expect("a joint space");
        let q = tables(&space, &mut stream(seed), false);
        let rows: Vec<Vec<f32>> = (0..space.len()).map(|j| q.iter().map(|t| t[j]).collect()).collect();
        let game = qvec_core::games::StageGame::from_rows("fingerprint", &sizes, &rows)?;
        for method in Method::ALL.into_iter().filter(|m| m.operator().max_agents().is_none_or(|most| most >= sizes.len())) {
            let env = qvec_core::games::MatrixGame::new(game.clone(), 10)?;
            let mut runner = Runner::new(env, &mock_config(method, k)).with_context(|| format!("mock {method}"))?;
            for _ in 0..MOCK_EPISODES {
                episode(h, &runner.train_episode()?);
            }
            episode(h, &runner.greedy_episode(MOCK_EPISODES)?);
            runner.agents.iter().for_each(|a| h.bytes(&a.weights_bytes()));
            k += 1;
        }
    }
    Ok(())
}

/// Control steps of each scene, every arm cycling through its actions.
const SCENE_STEPS: usize = 6;

fn scenes(h: &mut Bits) -> Result<()> {
    // Every preset (two and three arms), then four arms, which has none.
    let presets = qvec_scene::Preset::ALL.map(|p| (Some(p), None));
    for (preset, arms) in presets.into_iter().chain([(None, Some(4))]) {
        let mut env = scene(preset, arms)?;
        let n = env.arms();
        h.f32s(&env.reset(1).map_err(|e| anyhow!("{e}"))?);
        h.f64s(&env.diagnostics());
        for t in 0..SCENE_STEPS {
            let joint: Vec<usize> = (0..n).map(|i| (t + 2 * i) % qvec_scene::ARM_ACTIONS.len()).collect();
            let r = env.step(&joint).map_err(|e| anyhow!("{e}"))?;
            h.f32s(&r.state);
            h.f32s(&r.rewards);
            r.reward_terms.iter().for_each(|terms| h.f32s(terms));
            h.f64s(&r.diagnostics);
            h.usizes(&[r.terminal as usize, r.truncated as usize]);
        }
    }
    Ok(())
}

fn arms(h: &mut Bits, arms_config: &Config) -> Result<()> {
    let cfg = Config { learning_starts: arms_config.batch_size as u64, ..arms_config.clone() };
    let mut runner = Runner::new(scene(Some(qvec_scene::Preset::Case1), None)?, &cfg)?;
    episode(h, &runner.train_episode()?);
    runner.agents.iter().for_each(|a| h.bytes(&a.weights_bytes()));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(digest: char, parts: &[(&str, char)]) -> Fingerprint {
        Fingerprint { digest: digest.to_string().repeat(64), parts: parts.iter().map(|(n, c)| (n.to_string(), c.to_string().repeat(64))).collect() }
    }

    #[test]
    fn the_text_form_reads_back_and_names_what_differs() {
        let a = fp('a', &[("draws", '1'), ("scenes", '2')]);
        let text = format!("# a comment\n\n{}", a.to_text());
        assert_eq!(Fingerprint::parse(&text).unwrap(), a);
        let b = fp('b', &[("draws", '1'), ("scenes", '3'), ("mock", '4')]);
        assert_eq!(a.differing(&b), ["mock", "scenes"]);
        assert_eq!(a.short(), "aaaaaaaaaaaa");
        let e = Fingerprint::parse("fingerprint 12ab\n").unwrap_err().to_string();
        assert!(e.contains("\"12ab\"") && e.contains("64 digits"), "{e}");
        let e = Fingerprint::parse("draws ".to_string().as_str()).unwrap_err().to_string();
        assert!(e.contains("expected NAME HEX"), "{e}");
        let e = Fingerprint::parse(&format!("draws {}\n", "1".repeat(64))).unwrap_err().to_string();
        assert!(e.contains("no `fingerprint HEX` line"), "{e}");
    }
}
