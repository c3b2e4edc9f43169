//! Per-agent Q-network Q^i(s, .): state in, one value per joint action out.
//!
//! A multilayer perceptron with ReLU, then either the dueling head of Wang et al. (2016),
//! Q = V + A - mean(A), which the paper uses, or a plain linear head. Parameters are plain
//! tensors owned here (no VarStore) so the optimiser, checkpoints and bitwise comparisons see
//! one ordered list. Initialisation draws from our own seeded generator, not torch's global
//! RNG, so agents built in different processes, or in any order, get the same weights.

use crate::draw::splitmix64;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Head {
    /// Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a').
    Dueling,
    /// Q(s, a) = W h + b.
    Plain,
}

/// Network shape: input, hidden widths, outputs, head.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NetShape {
    pub inputs: usize,
    pub hidden: Vec<usize>,
    pub outputs: usize,
    pub head: Head,
}

pub struct QNet {
    shape: NetShape,
    /// (name, tensor), in a fixed order: hidden layers, then the head.
    params: Vec<(String, Tensor)>,
}

impl QNet {
    /// PyTorch's default Linear initialisation, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights
    /// and biases, drawn from a splitmix64 stream seeded with `seed`.
    pub fn new(shape: NetShape, seed: u64) -> Self {
        one_intra_op_thread();
        let mut state = seed;
        let mut uniform = |n: usize, bound: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    state = splitmix64(state);
                    let u = (state >> 40) as f32 / (1u64 << 24) as f32; // [0, 1)
                    (2.0 * u - 1.0) * bound
                })
                .collect()
        };
        let mut params = Vec::new();
        let mut layer = |name: &str, fan_in: usize, fan_out: usize, params: &mut Vec<(String, Tensor)>| {
            let bound = 1.0 / (fan_in as f32).sqrt();
            let w = Tensor::from_slice(&uniform(fan_in * fan_out, bound)).view([fan_out as i64, fan_in as i64]);
            let b = Tensor::from_slice(&uniform(fan_out, bound));
            params.push((format!("{name}.weight"), w.set_requires_grad(true)));
            params.push((format!("{name}.bias"), b.set_requires_grad(true)));
        };
        let mut width = shape.inputs;
        for (l, &h) in shape.hidden.iter().enumerate() {
            layer(&format!("hidden{l}"), width, h, &mut params);
            width = h;
        }
        match shape.head {
            Head::Dueling => {
                layer("value", width, 1, &mut params);
                layer("advantage", width, shape.outputs, &mut params);
            }
            Head::Plain => layer("q", width, shape.outputs, &mut params),
        }
        Self { shape, params }
    }

    pub fn shape(&self) -> &NetShape {
        &self.shape
    }

    /// [batch, inputs] -> [batch, outputs].
    pub fn forward(&self, xs: &Tensor) -> Tensor {
        one_intra_op_thread();
        let affine = |x: &Tensor, k: usize| x.matmul(&self.params[k].1.tr()) + &self.params[k + 1].1;
        let mut h = xs.shallow_clone();
        let mut k = 0;
        for _ in &self.shape.hidden {
            h = affine(&h, k).relu();
            k += 2;
        }
        match self.shape.head {
            Head::Dueling => {
                let v = affine(&h, k);
                let a = affine(&h, k + 2);
                let mean_a = a.mean_dim(&[1i64][..], true, Kind::Float);
                v + a - mean_a
            }
            Head::Plain => affine(&h, k),
        }
    }

    pub fn params(&self) -> &[(String, Tensor)] {
        &self.params
    }

    /// theta <- phi (the target-network copy).
    pub fn copy_from(&mut self, other: &QNet) {
        tch::no_grad(|| {
            for ((_, dst), (_, src)) in self.params.iter_mut().zip(&other.params) {
                dst.copy_(src);
            }
        });
    }

    /// Replace parameter values by name (checkpoint load); every parameter must be present
    /// with its shape.
    pub fn load_named(&mut self, prefix: &str, named: &[(String, Tensor)]) -> Result<(), String> {
        tch::no_grad(|| {
            for (name, dst) in self.params.iter_mut() {
                let key = format!("{prefix}{name}");
                let src = named
                    .iter()
                    .find(|(n, _)| *n == key)
                    .map(|(_, t)| t)
                    .ok_or_else(|| format!("checkpoint has no tensor {key:?}"))?;
                if src.size() != dst.size() {
                    return Err(format!("tensor {key:?} has shape {:?}; this network needs {:?}", src.size(), dst.size()));
                }
                dst.copy_(src);
            }
            Ok(())
        })
    }

    /// All parameters as little-endian f32 bytes in parameter order: the bitwise identity.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        for (_, p) in &self.params {
            out.extend(tensor_to_vec(p).iter().flat_map(|x| x.to_le_bytes()));
        }
        out
    }
}

thread_local! {
    static ONE_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Pins libtorch to one intra-op thread in the calling thread. libtorch keeps that count per
/// thread (OpenMP's and MKL's thread-local settings): `set_num_threads` in one thread leaves a
/// thread that already used torch at the machine's core count, and there a reduction of the same
/// tensor gives other bits (a 4M-element sum differs between 1 and 2 threads). Every entry point that
/// computes with an agent's tensors calls this, so an agent computes alike in every thread and
/// on every machine, whatever ran in that thread before.
pub fn one_intra_op_thread() {
    ONE_THREAD.with(|pinned| {
        if !pinned.get() {
            tch::set_num_threads(1);
            pinned.set(true);
        }
    });
}

pub fn tensor_to_vec(t: &Tensor) -> Vec<f32> {
    let t = t.detach().contiguous().to_kind(Kind::Float);
    let n = t.numel();
    let mut v = vec![0f32; n];
    t.copy_data(&mut v, n);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(head: Head) -> NetShape {
        NetShape { inputs: 3, hidden: vec![8, 8], outputs: 5, head }
    }

    #[test]
    fn same_seed_same_weights() {
        assert_eq!(QNet::new(shape(Head::Dueling), 4).to_bytes(), QNet::new(shape(Head::Dueling), 4).to_bytes());
        assert_ne!(QNet::new(shape(Head::Dueling), 4).to_bytes(), QNet::new(shape(Head::Dueling), 5).to_bytes());
    }

    #[test]
    fn dueling_advantages_have_the_value_as_mean() {
        let net = QNet::new(shape(Head::Dueling), 1);
        let x = Tensor::from_slice(&[0.1f32, -0.2, 0.3, 1.0, 0.0, -1.0]).view([2, 3]);
        let q = net.forward(&x);
        assert_eq!(q.size(), vec![2, 5]);
        // mean_a Q(s, a) = V(s) for the dueling head.
        let h = x.matmul(&net.params[0].1.tr()) + &net.params[1].1;
        let h = (h.relu().matmul(&net.params[2].1.tr()) + &net.params[3].1).relu();
        let v = h.matmul(&net.params[4].1.tr()) + &net.params[5].1;
        let diff = (q.mean_dim(&[1i64][..], true, Kind::Float) - v).abs().max().double_value(&[]);
        assert!(diff < 1e-5, "{diff}");
        let plain = QNet::new(shape(Head::Plain), 1).forward(&x);
        assert_eq!(plain.size(), vec![2, 5]);
    }
}
