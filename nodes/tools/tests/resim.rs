//! Re-simulation of a recorded MuJoCo episode: a bag written the way the bridge publishes
//! (SimState of the reset, then one per step with the applied joint action, state and rewards)
//! re-simulates within tolerance; the same bag with one joint action altered fails, and the
//! report names the episode, step, component and size of the first divergence.

use qvec_core::env::Environment;
use qvec_msgs::SimState;
use qvec_bag::{self as bag, Bag, BagWriter, WriterOptions};
use qvec_tools::resim::{resim, scene_of, DEFAULT_REWARD_TOL, DEFAULT_STATE_TOL};
use qvec_scene::{SceneConfig, PotLift};
use std::collections::BTreeMap;
use std::path::Path;

const ACTIONS: [[u32; 2]; 6] = [[2, 2], [2, 2], [3, 1], [0, 2], [2, 2], [1, 3]];

fn record(path: &Path, cfg: &SceneConfig, seed: u64, alter_step: Option<u64>) {
    let mut env = PotLift::new(cfg.clone(), seed).unwrap();
    let mut w = BagWriter::create(path, &WriterOptions::default()).unwrap();
    let mut meta = BTreeMap::new();
    meta.insert("seed".to_string(), seed.to_string());
    meta.insert("scene_config_json".to_string(), serde_json::to_string(cfg).unwrap());
    w.write_metadata(bag::RUN_METADATA, meta).unwrap();
    let mut t_ns = 1_000u64;
    for e in 0..2u64 {
        let obs = env.reset(e).unwrap();
        let s0 = SimState { episode: e, step: 0, observation: obs, ..Default::default() };
        w.write_message("/qvec/sim_state", &s0, t_ns, t_ns).unwrap();
        for (t, a) in ACTIONS.iter().enumerate().take(cfg.horizon as usize) {
            let r = env.step(&[a[0] as usize, a[1] as usize]).unwrap();
            let step = t as u64 + 1;
            let mut applied = a.to_vec();
            if e == 1 && alter_step == Some(step) {
                applied[0] = (applied[0] + 1) % 4; // the bag claims another action was applied
            }
            let s = SimState {
                episode: e,
                step,
                observation: r.state.clone(),
                applied_actions: applied,
                rewards: r.rewards.clone(),
                done: r.done(),
                truncated: r.truncated,
                terminal: r.terminal,
                ..Default::default()
            };
            t_ns += 50_000_000;
            w.write_message("/qvec/sim_state", &s, t_ns, t_ns).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn recorded_episode_resimulates_and_altered_actions_diverge() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SceneConfig::preset("case1").unwrap();
    cfg.horizon = ACTIONS.len() as u64;
    let good = dir.path().join("good.mcap");
    record(&good, &cfg, 5, None);
    let b = Bag::open(&good).unwrap();
    let (c, seed) = scene_of(&b, None, None, None).unwrap();
    assert_eq!((c.clone(), seed), (cfg.clone(), 5));
    let r = resim(&b, c, seed, DEFAULT_STATE_TOL, DEFAULT_REWARD_TOL, None).unwrap();
    assert_eq!(r.divergence, None, "{r:?}");
    assert_eq!((r.episodes, r.steps), (2, 12));
    assert!(r.max_state_diff <= DEFAULT_STATE_TOL);

    // The command line agrees (exit 0).
    let exe = env!("CARGO_BIN_EXE_qvec");
    let o = std::process::Command::new(exe).arg("resim").arg(&good).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("reproduced"), "{out}");

    // One altered joint action in episode 1: the first divergence is reported there.
    let bad = dir.path().join("bad.mcap");
    record(&bad, &cfg, 5, Some(3));
    let b = Bag::open(&bad).unwrap();
    let r = resim(&b, cfg.clone(), 5, DEFAULT_STATE_TOL, DEFAULT_REWARD_TOL, None).unwrap();
    let d = r.divergence.expect("altered actions must diverge");
    assert_eq!((d.episode, d.step), (1, 3), "{d}");
    assert!(d.size > DEFAULT_STATE_TOL);
    let o = std::process::Command::new(exe).arg("resim").arg(&bad).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("first divergence: episode 1, step 3"), "{out}");

    // A wrong seed diverges at the reset state; a truncated bag is a clear error.
    let r = resim(&Bag::open(&good).unwrap(), cfg.clone(), 6, DEFAULT_STATE_TOL, DEFAULT_REWARD_TOL, None).unwrap();
    assert_eq!(r.divergence.map(|d| (d.episode, d.step)), Some((0, 0)));
    let cut = dir.path().join("cut.mcap");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = std::process::Command::new(exe).arg("resim").arg(&cut).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bag recover") && !err.contains("panicked"), "{err}");
}
