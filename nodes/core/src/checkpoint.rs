//! Agent checkpoints: one safetensors file holding everything that determines the rest of a
//! run, so that save -> load -> continue is bitwise the same as never stopping:
//!
//! - `phi.*`, `theta.*`: prediction and target network parameters;
//! - `adam.m.*`, `adam.v.*` and `adam.t`: optimiser state;
//! - `replay.*`: the whole replay buffer and its write position;
//! - `counters`: environment steps, updates, episodes. Every random draw is a pure function of
//!   the run seed and these counters (see [`crate::draw`]), so they are the RNG state;
//! - `config`: the run's configuration as TOML bytes; loading checks it against the caller's,
//!   so a checkpoint is never silently continued with other hyper-parameters.
//!
//! This is the one place the core touches files. Writes go to a temporary file renamed into
//! place, so a crash or a full disk mid-write leaves the previous checkpoint intact (the
//! temporary file is removed when the write fails).

use crate::dqn::{Adam, Agent, Config, CoreError, Counters};
use crate::env::EnvSpec;
use std::path::Path;
use tch::{Kind, Tensor};

fn err(path: &Path, msg: impl Into<String>) -> CoreError {
    CoreError::Checkpoint { path: path.display().to_string(), msg: msg.into() }
}

fn ints(v: &[i64]) -> Tensor {
    Tensor::from_slice(v)
}

/// A checkpoint's tensor `name` as integers; any other element type is an error (reading it
/// as i64 would make torch abort).
fn read_ints(path: &Path, name: &str, t: &Tensor) -> Result<Vec<i64>, CoreError> {
    if t.kind() != Kind::Int64 {
        return Err(err(path, format!("tensor {name:?} holds {:?}; expected Int64", t.kind())));
    }
    let t = t.contiguous();
    let n = t.numel();
    let mut v = vec![0i64; n];
    t.copy_data(&mut v, n);
    Ok(v)
}

/// A checkpoint's tensor `name` as f32 values, all finite.
fn read_floats(path: &Path, name: &str, t: &Tensor) -> Result<Vec<f32>, CoreError> {
    if t.kind() != Kind::Float {
        return Err(err(path, format!("tensor {name:?} holds {:?}; expected Float", t.kind())));
    }
    let v = crate::net::tensor_to_vec(t);
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(err(path, format!("tensor {name:?} has a non-finite value {} at index {i}", v[i])));
    }
    Ok(v)
}

/// Every element of a float tensor is finite (network and optimiser state).
fn check_finite(path: &Path, name: &str, t: &Tensor) -> Result<(), CoreError> {
    read_floats(path, name, t).map(|_| ())
}

/// Flushes a written file to the disk, so that a full disk is an error here and not a short
/// file later.
fn sync(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(path)?.sync_all()
}

impl Agent {
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), CoreError> {
        let mut named: Vec<(String, Tensor)> = Vec::new();
        for (prefix, net) in [("phi.", &self.q_phi), ("theta.", &self.q_theta)] {
            for (n, p) in net.params() {
                named.push((format!("{prefix}{n}"), p.detach().copy()));
            }
        }
        for (k, (n, _)) in self.q_phi.params().iter().enumerate() {
            named.push((format!("adam.m.{n}"), self.adam.m[k].copy()));
            named.push((format!("adam.v.{n}"), self.adam.v[k].copy()));
        }
        let c = self.counters;
        named.push(("counters".into(), ints(&[c.env_steps as i64, c.updates as i64, c.episodes as i64, self.adam.t as i64, self.id as i64])));
        let r = &self.replay;
        named.push(("replay.head".into(), ints(&[r.head as i64])));
        named.push(("replay.states".into(), Tensor::from_slice(&r.states)));
        named.push(("replay.next_states".into(), Tensor::from_slice(&r.next_states)));
        named.push(("replay.joints".into(), ints(&r.joints)));
        named.push(("replay.rewards".into(), Tensor::from_slice(&r.rewards)));
        named.push(("replay.terminals".into(), Tensor::from_slice(&r.terminals)));
        named.push(("config".into(), Tensor::from_slice(self.cfg.to_toml_string().as_bytes())));

        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(path, format!("cannot create folder: {e}")))?;
        }
        let tmp = path.with_extension("tmp");
        let written = Tensor::write_safetensors(&named, &tmp)
            .map_err(|e| err(path, format!("cannot write {}: {e}", tmp.display())))
            .and_then(|()| sync(&tmp).map_err(|e| err(path, format!("cannot write {} to disk: {e}", tmp.display()))))
            .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| err(path, format!("cannot move {} into place: {e}", tmp.display()))));
        if written.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        written
    }

    /// Load agent `id`'s checkpoint; `cfg` must equal the configuration it was saved with.
    /// A truncated, garbled or inconsistent file is an error naming the file and what is wrong
    /// (never a panic): tensors of the wrong type or shape, non-finite values, counters out of
    /// range, a replay buffer whose columns, write position or joint actions do not fit.
    pub fn load_checkpoint(path: &Path, id: usize, spec: &EnvSpec, cfg: &Config) -> Result<Agent, CoreError> {
        let meta = std::fs::metadata(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
        if meta.len() < 8 {
            return Err(err(path, format!("{} bytes: not a safetensors checkpoint (truncated?)", meta.len())));
        }
        let named = Tensor::read_safetensors(path).map_err(|e| err(path, format!("not a readable safetensors file (truncated or corrupt?): {e}")))?;
        let get = |name: &str| {
            named.iter().find(|(n, _)| n == name).map(|(_, t)| t).ok_or_else(|| err(path, format!("no tensor {name:?}")))
        };
        let saved_cfg = {
            let t = get("config")?;
            if t.kind() != Kind::Uint8 {
                return Err(err(path, format!("tensor \"config\" holds {:?}; expected the configuration's TOML bytes (Uint8)", t.kind())));
            }
            let mut bytes = vec![0u8; t.numel()];
            t.copy_data(&mut bytes, t.numel());
            let text = String::from_utf8(bytes).map_err(|_| err(path, "the saved configuration is not UTF-8 text"))?;
            Config::from_toml_str(&text).map_err(|e| err(path, format!("the saved configuration does not parse: {e}")))?
        };
        if &saved_cfg != cfg {
            return Err(err(
                path,
                format!(
                    "saved with a different configuration;\n--- saved ---\n{}--- given ---\n{}",
                    saved_cfg.to_toml_string(),
                    cfg.to_toml_string()
                ),
            ));
        }
        let counters = read_ints(path, "counters", get("counters")?)?;
        if counters.len() != 5 {
            return Err(err(path, format!("counters has {} values; expected 5 (env steps, updates, episodes, Adam steps, agent id)", counters.len())));
        }
        if counters[4] != id as i64 {
            return Err(err(path, format!("holds agent {}; expected agent {id}", counters[4])));
        }
        if let Some(bad) = counters[..4].iter().find(|&&c| c < 0) {
            return Err(err(path, format!("counters {counters:?} has a negative count {bad}")));
        }
        let mut agent = Agent::new(id, spec, cfg)?;
        agent.q_phi.load_named("phi.", &named).map_err(|e| err(path, e))?;
        agent.q_theta.load_named("theta.", &named).map_err(|e| err(path, e))?;
        for (prefix, net) in [("phi.", &agent.q_phi), ("theta.", &agent.q_theta)] {
            for (n, p) in net.params() {
                check_finite(path, &format!("{prefix}{n}"), p)?;
            }
        }
        let mut adam = Adam { m: Vec::new(), v: Vec::new(), t: counters[3] as u64 };
        for (n, p) in agent.q_phi.params() {
            for (dst, which) in [(&mut adam.m, "m"), (&mut adam.v, "v")] {
                let name = format!("adam.{which}.{n}");
                let t = get(&name)?;
                if t.size() != p.size() {
                    return Err(err(path, format!("{name} has shape {:?}; expected {:?}", t.size(), p.size())));
                }
                check_finite(path, &name, t)?;
                dst.push(t.copy());
            }
        }
        agent.adam = adam;
        agent.counters = Counters { env_steps: counters[0] as u64, updates: counters[1] as u64, episodes: counters[2] as u64 };

        let r = &mut agent.replay;
        r.states = read_floats(path, "replay.states", get("replay.states")?)?;
        r.next_states = read_floats(path, "replay.next_states", get("replay.next_states")?)?;
        r.joints = read_ints(path, "replay.joints", get("replay.joints")?)?;
        r.rewards = read_floats(path, "replay.rewards", get("replay.rewards")?)?;
        r.terminals = read_floats(path, "replay.terminals", get("replay.terminals")?)?;
        let head = read_ints(path, "replay.head", get("replay.head")?)?;
        let n = r.joints.len();
        let d = spec.state_dim;
        if r.states.len() != n * d || r.next_states.len() != n * d || r.rewards.len() != n || r.terminals.len() != n || n > cfg.buffer_size {
            return Err(err(path, format!("replay buffer of {n} transitions has inconsistent columns for state_dim {d}")));
        }
        // The write position: the next free slot while filling, any slot once full.
        let expected = if n < cfg.buffer_size { format!("{n}") } else { format!("0..{}", cfg.buffer_size) };
        match head.as_slice() {
            [h] if (n < cfg.buffer_size && *h == n as i64) || (n == cfg.buffer_size && (0..n as i64).contains(h)) => r.head = *h as usize,
            _ => return Err(err(path, format!("replay.head {head:?} is out of range for {n} transitions in a buffer of {}; expected {expected}", cfg.buffer_size))),
        }
        let m = agent.q_space.len() as i64;
        if let Some((k, j)) = r.joints.iter().enumerate().find(|(_, j)| !(0..m).contains(*j)) {
            return Err(err(path, format!("replay.joints[{k}] = {j} is not an action of this agent's networks (0..{m})")));
        }
        if let Some((k, t)) = r.terminals.iter().enumerate().find(|(_, t)| **t != 0.0 && **t != 1.0) {
            return Err(err(path, format!("replay.terminals[{k}] = {t}; expected 0 or 1")));
        }
        Ok(agent)
    }
}
