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
//! place, so a crash mid-write leaves the previous checkpoint intact.

use crate::dqn::{Adam, Agent, Config, CoreError, Counters};
use crate::env::EnvSpec;
use std::path::Path;
use tch::Tensor;

fn err(path: &Path, msg: impl Into<String>) -> CoreError {
    CoreError::Checkpoint { path: path.display().to_string(), msg: msg.into() }
}

fn ints(v: &[i64]) -> Tensor {
    Tensor::from_slice(v)
}

fn read_ints(t: &Tensor) -> Vec<i64> {
    let t = t.contiguous();
    let n = t.numel();
    let mut v = vec![0i64; n];
    t.copy_data(&mut v, n);
    v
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
        Tensor::write_safetensors(&named, &tmp).map_err(|e| err(path, e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| err(path, format!("cannot move into place: {e}")))
    }

    /// Load agent `id`'s checkpoint; `cfg` must equal the configuration it was saved with.
    pub fn load_checkpoint(path: &Path, id: usize, spec: &EnvSpec, cfg: &Config) -> Result<Agent, CoreError> {
        let named = Tensor::read_safetensors(path).map_err(|e| err(path, e.to_string()))?;
        let get = |name: &str| {
            named.iter().find(|(n, _)| n == name).map(|(_, t)| t).ok_or_else(|| err(path, format!("no tensor {name:?}")))
        };
        let saved_cfg = {
            let t = get("config")?;
            let mut bytes = vec![0u8; t.numel()];
            t.copy_data(&mut bytes, t.numel());
            Config::from_toml_str(&String::from_utf8_lossy(&bytes)).map_err(|e| err(path, e.to_string()))?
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
        let counters = read_ints(get("counters")?);
        if counters.len() != 5 || counters[4] != id as i64 {
            return Err(err(path, format!("holds agent {:?}; expected agent {id}", counters.get(4))));
        }
        let mut agent = Agent::new(id, spec, cfg)?;
        agent.q_phi.load_named("phi.", &named).map_err(|e| err(path, e))?;
        agent.q_theta.load_named("theta.", &named).map_err(|e| err(path, e))?;
        let mut adam = Adam { m: Vec::new(), v: Vec::new(), t: counters[3] as u64 };
        for (n, p) in agent.q_phi.params() {
            for (dst, which) in [(&mut adam.m, "m"), (&mut adam.v, "v")] {
                let t = get(&format!("adam.{which}.{n}"))?;
                if t.size() != p.size() {
                    return Err(err(path, format!("adam.{which}.{n} has shape {:?}; expected {:?}", t.size(), p.size())));
                }
                dst.push(t.copy());
            }
        }
        agent.adam = adam;
        agent.counters = Counters { env_steps: counters[0] as u64, updates: counters[1] as u64, episodes: counters[2] as u64 };

        let floats = |name: &str| -> Result<Vec<f32>, CoreError> { Ok(crate::net::tensor_to_vec(get(name)?)) };
        let r = &mut agent.replay;
        r.states = floats("replay.states")?;
        r.next_states = floats("replay.next_states")?;
        r.joints = read_ints(get("replay.joints")?);
        r.rewards = floats("replay.rewards")?;
        r.terminals = floats("replay.terminals")?;
        r.head = read_ints(get("replay.head")?)[0] as usize;
        let n = r.joints.len();
        let d = spec.state_dim;
        if r.states.len() != n * d || r.next_states.len() != n * d || r.rewards.len() != n || r.terminals.len() != n || n > cfg.buffer_size {
            return Err(err(path, format!("replay buffer of {n} transitions has inconsistent columns for state_dim {d}")));
        }
        Ok(agent)
    }
}
