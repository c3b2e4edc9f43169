//! The Python package `qvec_arms` (nodes/python), built and installed into the project's
//! environment by `launch_scripts/setup_python.sh` (the suite's profile), checked by its pytest
//! suite (nodes/python/tests) against cases this test writes from the Rust crates:
//! - `operators.json`: random games of 2-4 agents (1,200 of them), with each operator's choice
//!   (joint action, kind, candidates) and each distribution operator's sigma, as the core computes
//!   them for a drawn key, tie-break leader and tolerance;
//! - `rollouts.json`: every scene preset (and four arms) stepped by the Rust scene under fixed
//!   joint actions, and episodes of committed evaluation bags (the states, rewards, reward terms
//!   and diagnostics the sim recorded), each with its scene and seed; the bags and their results
//!   are copied beside the cases as committed at HEAD.
//!
//! Python must give the same numbers bit for bit (f32 as their bits, f64 exactly), besides
//! PettingZoo's own API, seed and render tests on every scene and game.

use qvec_core::draw::{splitmix64, DrawKey};
use qvec_core::env::{Environment, Preset};
use qvec_core::operators::{self, Operator};
use qvec_core::JointSpace;
use qvec_scene::{PotLift, PresetScene, SceneConfig};
use qvec_system_tests::{cargo_profile, committed, outside_cargo_test, root};
use serde_json::{json, Value};
use std::process::Command;

/// A deterministic stream of draws for the random games.
struct Stream(u64);

impl Stream {
    fn next(&mut self) -> u64 {
        self.0 = splitmix64(self.0);
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// Random games as the core's proptests draw them: 2-4 agents, 1-4 actions each (at most 64
/// joint actions), values either on a coarse grid (ties, several equilibria) or continuous.
fn operator_cases(games: usize) -> Value {
    let mut s = Stream(0x5059_5448_4f4e); // "PYTHON"
    let mut cases = Vec::new();
    while cases.len() < games {
        let n = 2 + s.below(3) as usize;
        let sizes: Vec<usize> = (0..n).map(|_| 1 + s.below(4) as usize).collect();
        let space = JointSpace::new(&sizes).unwrap();
        if space.len() > 64 {
            continue;
        }
        let grid = s.below(2) == 0;
        let q: Vec<Vec<f32>> = (0..n)
            .map(|_| {
                (0..space.len())
                    .map(|_| if grid { s.below(5) as f32 - 2.0 } else { ((s.next() >> 40) as f32 / (1u64 << 24) as f32) * 20.0 - 10.0 })
                    .collect()
            })
            .collect();
        let tables: Vec<&[f32]> = q.iter().map(Vec::as_slice).collect();
        let key = DrawKey { seed: s.next(), episode: s.below(1000), step: s.below(100), sample: s.below(4) };
        let sample_key = DrawKey::acting(key.seed, key.episode, key.step + 1);
        let leader = (s.below(3) == 0).then(|| s.below(n as u64) as usize);
        let tolerance = if s.below(4) == 0 { 0.5 } else { 0.0 };
        let mut choices = serde_json::Map::new();
        for op in Operator::EVERY {
            if op.max_agents().is_some_and(|m| n > m) {
                continue;
            }
            let o = operators::select_sampled(op, &space, &tables, key, sample_key, tolerance, leader);
            let mut c = json!({"joint": o.joint, "kind": o.kind, "candidates": o.candidates});
            if let Some(st) = operators::strategy(op, &space, &tables, key) {
                c["sigma_bits"] = json!(st.sigma.iter().map(|p| p.to_bits()).collect::<Vec<_>>());
                c["tied"] = json!(st.tied);
            } else {
                c["choices"] = json!(operators::choices(op, &space, &tables, tolerance));
            }
            choices.insert(op.name().into(), c);
        }
        cases.push(json!({
            "sizes": sizes,
            "q_bits": q.iter().map(|t| t.iter().map(|v| v.to_bits()).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "key": [key.seed, key.episode, key.step, key.sample],
            "sample_key": [sample_key.seed, sample_key.episode, sample_key.step, sample_key.sample],
            "leader": leader,
            "tolerance": tolerance,
            "choices": choices,
        }));
    }
    Value::Array(cases)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// One step as the Python side must see it again.
fn step_json(actions: &[usize], state: &[f32], rewards: &[f32], terms: &[Vec<f32>], diagnostics: &[f64], truncated: bool) -> Value {
    json!({
        "actions": actions,
        "state_bits": bits(state),
        "reward_bits": bits(rewards),
        "reward_term_bits": terms.iter().map(|t| bits(t)).collect::<Vec<_>>(),
        "diagnostics": diagnostics,
        "truncated": truncated,
    })
}

/// The Rust scene under a fixed pattern of joint actions (lifts, holds and elbow moves of every
/// arm), one episode of `steps` steps.
fn fixed_rollout(name: &str, cfg: SceneConfig, seed: u64, episode: u64, steps: u64) -> Value {
    let toml_text = toml::to_string(&cfg).unwrap();
    let mut env = PotLift::new(cfg, seed).unwrap();
    let s0 = env.reset(episode).unwrap();
    let arms = env.arms();
    let mut out = Vec::new();
    for t in 0..steps {
        let actions: Vec<usize> = (0..arms).map(|i| ((t / 7 + i as u64 * 3 + t * (i as u64 + 1)) % 4) as usize).collect();
        let r = env.step(&actions).unwrap();
        out.push(step_json(&actions, &r.state, &r.rewards, &r.reward_terms, &r.diagnostics, r.truncated));
    }
    json!({"name": name, "scene_toml": toml_text, "seed": seed, "episode": episode, "reset_state_bits": bits(&s0), "steps": out})
}

/// The first `episodes` episodes of a committed evaluation bag (copied from HEAD into `dir`), as
/// the sim recorded them.
fn bag_rollouts(dir: &std::path::Path, bag_name: &str, episodes: usize) -> Vec<Value> {
    let path = dir.join(bag_name);
    let bag = qvec_bag::Bag::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (cfg, seed) = qvec_tools::resim::scene_of(&bag, None, None, None).unwrap();
    let toml_text = toml::to_string(&cfg).unwrap();
    let states = qvec_bag::summary::sim_states(&bag).unwrap();
    let by_ep = qvec_tools::resim::states_by_episode(&states);
    by_ep
        .iter()
        .take(episodes)
        .map(|(&e, steps)| {
            let s0 = steps.get(&0).expect("a reset state");
            let out: Vec<Value> = steps
                .iter()
                .filter(|(&t, _)| t > 0)
                .map(|(_, s)| {
                    let actions: Vec<usize> = s.applied_actions.iter().map(|&a| a as usize).collect();
                    let n = s.rewards.len();
                    let per = s.reward_terms.len() / n.max(1);
                    let terms: Vec<Vec<f32>> = s.reward_terms.chunks(per.max(1)).map(<[f32]>::to_vec).collect();
                    step_json(&actions, &s.observation, &s.rewards, &terms, &s.diagnostics, s.truncated)
                })
                .collect();
            json!({"name": format!("{bag_name} episode {e}"), "bag": bag_name, "scene_toml": toml_text, "seed": seed, "episode": e, "reset_state_bits": bits(&s0.observation), "steps": out})
        })
        .collect()
}

/// Committed evaluation bags of 2 and 3 arms whose first episodes Python replays.
const BAGS: [&str; 3] = ["repro-case1-welfare-s0-e150-eval.mcap", "repro-table3-nash-s2-e150-eval.mcap", "repro-tri_case2-nash-s0-e150-eval.mcap"];

/// The bag Python recorded while replaying `bag`'s first two episodes holds, for every step,
/// the committed bag's state bit for bit (all but the run id and the stamps), and a robot state
/// per SimState.
fn assert_recorded_replay_equals(dir: &std::path::Path, bag: &str) {
    use qvec_bag::summary::sim_states;
    let recorded = dir.join(format!("recorded-{bag}"));
    let mine = qvec_bag::Bag::open(&recorded).unwrap_or_else(|e| panic!("the bag Python recorded, {}: {e}", recorded.display()));
    let theirs = qvec_bag::Bag::open(&dir.join(bag)).unwrap();
    let (m, t) = (sim_states(&mine).unwrap(), sim_states(&theirs).unwrap());
    assert_eq!(m.len(), 2 * 101, "{bag}: two episodes of 100 steps and their resets");
    for ((e, step), s) in &m {
        let o = t.get(&(*e, *step)).unwrap_or_else(|| panic!("{bag}: episode {e} step {step} is not in the committed bag"));
        let at = format!("{bag}, episode {e} step {step}");
        assert_eq!(bits(&s.observation), bits(&o.observation), "{at}: the state");
        assert_eq!(bits(&s.rewards), bits(&o.rewards), "{at}: the rewards");
        assert_eq!(bits(&s.reward_terms), bits(&o.reward_terms), "{at}: the reward terms");
        assert_eq!(s.diagnostics.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), o.diagnostics.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), "{at}: the diagnostics");
        assert_eq!((&s.applied_actions, s.applied_joint_index), (&o.applied_actions, o.applied_joint_index), "{at}: the joint action");
        assert_eq!((s.done, s.terminal, s.truncated), (o.done, o.terminal, o.truncated), "{at}: the flags");
        assert_eq!((&s.reward_term_names, &s.diagnostic_names, &s.joint_state.name), (&o.reward_term_names, &o.diagnostic_names, &o.joint_state.name), "{at}: the names");
        assert_eq!(s.joint_state.position, o.joint_state.position, "{at}: the joint state");
    }
    assert_eq!(mine.on_topic("joint_states").count(), m.len(), "{bag}: a /joint_states per SimState");
    assert_eq!(mine.on_topic("tf").count(), m.len(), "{bag}: a /tf per SimState");
    assert_eq!(mine.on_topic("robot_description").count(), 1, "{bag}: the URDF once");
}

#[test]
fn the_python_package_passes_pettingzoo_and_equals_the_rust_crates() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("operators.json"), operator_cases(1200).to_string()).unwrap();
    let mut rollouts: Vec<Value> = Preset::ALL.iter().map(|&p| fixed_rollout(p.name(), p.scene(), 7, 3, 40)).collect();
    rollouts.push(fixed_rollout("four arms", SceneConfig::for_arms(4), 11, 0, 25));
    // The committed bags and their results as at HEAD: a reproduction beside the suite rewrites
    // the working tree's.
    for bag in BAGS {
        committed(&format!("bags/{bag}"), dir.path());
        committed(&format!("docs/results/runs/{}", bag.replace("-eval.mcap", ".json")), dir.path());
        rollouts.extend(bag_rollouts(dir.path(), bag, 2));
    }
    std::fs::write(dir.path().join("rollouts.json"), Value::Array(rollouts).to_string()).unwrap();

    let mut setup = Command::new(root().join("launch_scripts/setup_python.sh"));
    setup.env("QVEC_PROFILE", cargo_profile());
    outside_cargo_test(&mut setup);
    let out = setup.output().expect("run launch_scripts/setup_python.sh");
    assert!(out.status.success(), "setup_python.sh failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let python = String::from_utf8(out.stdout).unwrap().trim().to_string();

    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "nodes/python/tests"])
        .current_dir(root())
        .env("QVEC_PY_CASES", dir.path())
        .env("EGL_PLATFORM", "surfaceless")
        .output()
        .expect("run pytest");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    println!("{text}");
    assert!(out.status.success(), "pytest nodes/python/tests failed:\n{text}");
    // Every Python test runs, but the torch one where torch is not installed (it comes with the
    // peers' set-up, 4 GB the suite does not need): any other skip is a failure.
    let other_skips: Vec<&str> = text.lines().filter(|l| l.starts_with("SKIPPED") && !l.contains("setup_python.sh --peers")).collect();
    assert!(other_skips.is_empty(), "the suite runs every Python test; these were skipped:\n{}\n{text}", other_skips.join("\n"));
    for bag in BAGS {
        assert_recorded_replay_equals(dir.path(), bag);
    }
}

/// The artefacts (file names carry cargo's hash of the features and the profile) of one cargo
/// invocation's compiled units, with each unit's package and features.
fn cargo_units(args: &[&str]) -> Vec<(String, String, String)> {
    let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    c.args(args).args(["--message-format=json", "--quiet"]).current_dir(root());
    outside_cargo_test(&mut c);
    let out = c.output().unwrap_or_else(|e| panic!("run cargo {args:?}: {e}"));
    assert!(out.status.success(), "cargo {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact")
        .filter_map(|m| {
            let file = m["filenames"][0].as_str()?.rsplit('/').next()?.to_string();
            let package = m["package_id"].as_str()?.rsplit('#').next()?.to_string();
            let features: Vec<&str> = m["features"].as_array()?.iter().filter_map(Value::as_str).collect();
            Some((package, features.join(","), file))
        })
        .collect()
}

/// maturin builds the package alone (`-p qvec-py`), where cargo resolves features for that
/// crate's graph only. Unless nodes/python/Cargo.toml asks for what the rest of the workspace
/// turns on, every crate whose features differ (and all above it: torch-sys, MuJoCo, the GL
/// stack) is compiled a second time, minutes of a fresh clone's suite.
#[test]
fn the_python_package_reuses_the_suites_build() {
    let profile = cargo_profile();
    // `cargo test`'s own default (the test profile, on dev) unless the suite runs another.
    let mut suite = vec!["test", "--workspace", "--no-run"];
    if profile != "dev" {
        suite.extend(["--profile", &profile]);
    }
    let workspace: std::collections::HashSet<String> = cargo_units(&suite).into_iter().map(|u| u.2).collect();
    let own = |p: &str| p.starts_with("pyo3") || p.starts_with("target-lexicon@") || p.starts_with("qvec-py@");
    let apart: Vec<String> = cargo_units(&["build", "-p", "qvec-py", "--features", "pyo3/extension-module", "--profile", &profile])
        .into_iter()
        .filter(|(p, _, f)| !own(p) && !f.starts_with("build-script") && !workspace.contains(f))
        .map(|(p, features, _)| format!("{p} [{features}]"))
        .collect();
    assert!(
        apart.is_empty(),
        "the Python package's build compiles these crates apart from the suite's build (other features, or a profile for build scripts only): {}; \
         give nodes/python/Cargo.toml the features the workspace turns on in them (compare `cargo test --workspace --no-run \
         --message-format=json` with `cargo build -p qvec-py --message-format=json`)",
        apart.join(", ")
    );
}
