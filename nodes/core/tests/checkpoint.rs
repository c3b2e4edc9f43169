//! Broken checkpoints are refused with an error naming the file and what is wrong, never a
//! panic: truncated and garbage files, tensors of the wrong shape or type, non-finite values,
//! an out-of-range replay head or joint action, counters out of range, another configuration.

use qvec_core::games::MatrixGame;
use qvec_core::runner::Runner;
use qvec_core::{Agent, Config, CoreError, Environment};
use std::path::Path;
use tch::Tensor;

fn cfg() -> Config {
    let mut c = Config::default();
    for kv in ["hidden=[16]", "batch_size=8", "buffer_size=64", "learning_starts=20"] {
        c.set_pair(kv).unwrap();
    }
    c
}

/// A trained agent 0's checkpoint (its replay buffer full and wrapped), in `dir`.
fn saved(dir: &Path) -> (std::path::PathBuf, qvec_core::EnvSpec) {
    let game = MatrixGame::preset("table1").unwrap();
    let spec = game.spec().clone();
    let mut r = Runner::new(game, &cfg()).unwrap();
    for _ in 0..10 {
        r.train_episode().unwrap();
    }
    let p = dir.join("agent0.ckpt");
    r.agents[0].save_checkpoint(&p).unwrap();
    (p, spec)
}

/// Load without panicking (a panic fails the test with its message), expecting an error that
/// names the file and contains `want`.
fn refused(p: &Path, spec: &qvec_core::EnvSpec, c: &Config, want: &str) {
    let got = std::panic::catch_unwind(|| Agent::load_checkpoint(p, 0, spec, c).map(|_| ()));
    match got {
        Err(_) => panic!("loading {} panicked (expected an error containing {want:?})", p.display()),
        Ok(Ok(())) => panic!("loading {} succeeded (expected an error containing {want:?})", p.display()),
        Ok(Err(e)) => {
            assert!(matches!(e, CoreError::Checkpoint { .. }), "{e:?}");
            let msg = e.to_string();
            assert!(msg.contains(&p.display().to_string()), "the error does not name the file: {msg}");
            assert!(msg.contains(want), "expected {want:?} in: {msg}");
        }
    }
}

/// The checkpoint's tensors with `edit` applied, written to a new file.
fn edited(p: &Path, name: &str, edit: impl Fn(&mut Vec<(String, Tensor)>)) -> std::path::PathBuf {
    let mut named = Tensor::read_safetensors(p).unwrap();
    edit(&mut named);
    let out = p.with_file_name(name);
    Tensor::write_safetensors(&named, &out).unwrap();
    out
}

fn replace(named: &mut [(String, Tensor)], key: &str, t: Tensor) {
    let slot = named.iter_mut().find(|(n, _)| n == key).unwrap_or_else(|| panic!("no tensor {key}"));
    slot.1 = t;
}

#[test]
fn a_good_checkpoint_loads() {
    let dir = tempfile::tempdir().unwrap();
    let (p, spec) = saved(dir.path());
    assert!(Agent::load_checkpoint(&p, 0, &spec, &cfg()).is_ok());
}

#[test]
fn an_independent_learners_checkpoint_round_trips_and_is_not_a_q_vector_agents() {
    let dir = tempfile::tempdir().unwrap();
    let game = MatrixGame::preset("table1").unwrap();
    let spec = game.spec().clone();
    let mut ind = cfg();
    ind.set("method", "independent").unwrap();
    let mut r = Runner::new(game, &ind).unwrap();
    for _ in 0..10 {
        r.train_episode().unwrap();
    }
    let p = dir.path().join("agent1.ckpt");
    r.agents[1].save_checkpoint(&p).unwrap();
    let back = Agent::load_checkpoint(&p, 1, &spec, &ind).unwrap();
    assert_eq!(back.weights_bytes(), r.agents[1].weights_bytes());
    assert_eq!(back.q_space().len(), spec.action_sizes[1]);
    // Networks over one agent's actions do not load as a Q-vector agent's (over joint actions).
    assert!(Agent::load_checkpoint(&p, 1, &spec, &cfg()).is_err());
}

#[test]
fn truncated_and_garbage_files() {
    let dir = tempfile::tempdir().unwrap();
    let (p, spec) = saved(dir.path());
    let bytes = std::fs::read(&p).unwrap();
    for (name, len) in [("empty", 0), ("tiny", 5), ("header-cut", 40), ("half", bytes.len() / 2), ("last-byte", bytes.len() - 1)] {
        let q = dir.path().join(name);
        std::fs::write(&q, &bytes[..len]).unwrap();
        refused(&q, &spec, &cfg(), if len < 8 { "truncated" } else { "safetensors" });
    }
    let garbage: Vec<u8> = (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    let q = dir.path().join("garbage");
    std::fs::write(&q, garbage).unwrap();
    refused(&q, &spec, &cfg(), "safetensors");
    // A header that claims more data than there is.
    let mut lie = 1_000_000u64.to_le_bytes().to_vec();
    lie.extend(b"{\"a\":{\"dtype\":\"F32\",\"shape\":[1000000],\"data_offsets\":[0,4000000]}}");
    let q = dir.path().join("lying-header");
    std::fs::write(&q, lie).unwrap();
    refused(&q, &spec, &cfg(), "safetensors");
}

#[test]
fn wrong_shapes_and_types() {
    let dir = tempfile::tempdir().unwrap();
    let (p, spec) = saved(dir.path());
    let c = cfg();
    let q = edited(&p, "phi-shape", |n| {
        let key = n.iter().find(|(k, _)| k.starts_with("phi.")).unwrap().0.clone();
        replace(n, &key, Tensor::zeros([3, 3], (tch::Kind::Float, tch::Device::Cpu)));
    });
    refused(&q, &spec, &c, "has shape");
    let q = edited(&p, "adam-shape", |n| {
        let key = n.iter().find(|(k, _)| k.starts_with("adam.m.")).unwrap().0.clone();
        replace(n, &key, Tensor::zeros([2], (tch::Kind::Float, tch::Device::Cpu)));
    });
    refused(&q, &spec, &c, "has shape");
    let q = edited(&p, "counters-float", |n| replace(n, "counters", Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 0.0])));
    refused(&q, &spec, &c, "expected Int64");
    let q = edited(&p, "counters-short", |n| replace(n, "counters", Tensor::from_slice(&[1i64, 2])));
    refused(&q, &spec, &c, "expected 5");
    let q = edited(&p, "counters-negative", |n| replace(n, "counters", Tensor::from_slice(&[-5i64, 2, 3, 4, 0])));
    refused(&q, &spec, &c, "negative");
    let q = edited(&p, "replay-columns", |n| replace(n, "replay.rewards", Tensor::from_slice(&[1.0f32; 3])));
    refused(&q, &spec, &c, "inconsistent columns");
    let q = edited(&p, "replay-states-int", |n| replace(n, "replay.states", Tensor::from_slice(&[1i64; 4])));
    refused(&q, &spec, &c, "expected Float");
    let q = edited(&p, "config-floats", |n| replace(n, "config", Tensor::from_slice(&[1.0f32])));
    refused(&q, &spec, &c, "TOML bytes");
    let q = edited(&p, "config-garbage", |n| replace(n, "config", Tensor::from_slice(&[0xffu8, 0xfe, 0x00])));
    refused(&q, &spec, &c, "not UTF-8");
    let q = edited(&p, "no-theta", |n| n.retain(|(k, _)| !k.starts_with("theta.")));
    refused(&q, &spec, &c, "no tensor");
}

#[test]
fn values_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    let (p, spec) = saved(dir.path());
    let c = cfg();
    for (name, head) in [("head-far", vec![1_000_000i64]), ("head-negative", vec![-1]), ("head-empty", vec![]), ("head-two", vec![1, 2])] {
        let q = edited(&p, name, |n| replace(n, "replay.head", Tensor::from_slice(&head)));
        refused(&q, &spec, &c, "replay.head");
    }
    let q = edited(&p, "joint-out-of-range", |n| {
        let j = n.iter().find(|(k, _)| k == "replay.joints").unwrap().1.copy();
        let _ = j.get(0).fill_(99);
        replace(n, "replay.joints", j);
    });
    refused(&q, &spec, &c, "is not an action of this agent's networks (0..4)");
    let q = edited(&p, "nan-reward", |n| {
        let r = n.iter().find(|(k, _)| k == "replay.rewards").unwrap().1.copy();
        let _ = r.get(3).fill_(f64::NAN);
        replace(n, "replay.rewards", r);
    });
    refused(&q, &spec, &c, "non-finite");
    let q = edited(&p, "inf-weight", |n| {
        let key = n.iter().find(|(k, _)| k.starts_with("phi.")).unwrap().0.clone();
        let w = n.iter().find(|(k, _)| *k == key).unwrap().1.copy();
        let _ = w.view([-1]).get(0).fill_(f64::INFINITY);
        replace(n, &key, w);
    });
    refused(&q, &spec, &c, "non-finite");
    let q = edited(&p, "terminal-2", |n| {
        let t = n.iter().find(|(k, _)| k == "replay.terminals").unwrap().1.copy();
        let _ = t.get(0).fill_(2.0);
        replace(n, "replay.terminals", t);
    });
    refused(&q, &spec, &c, "expected 0 or 1");
}

#[test]
fn another_configuration_or_agent() {
    let dir = tempfile::tempdir().unwrap();
    let (p, spec) = saved(dir.path());
    let mut other = cfg();
    other.set("seed", "5").unwrap();
    refused(&p, &spec, &other, "different configuration");
    let e = Agent::load_checkpoint(&p, 1, &spec, &cfg()).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("holds agent 0; expected agent 1"), "{e}");
}
