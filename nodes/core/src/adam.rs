//! The optimiser.

use crate::config::Config;
use crate::net::QNet;
use tch::Tensor;

/// Adam (Kingma & Ba 2015), written out so its state can be checkpointed and compared.
pub(crate) struct Adam {
    pub(crate) m: Vec<Tensor>,
    pub(crate) v: Vec<Tensor>,
    pub(crate) t: u64,
}

impl Adam {
    pub(crate) fn new(net: &QNet) -> Self {
        let zeros = || net.params().iter().map(|(_, p)| p.zeros_like()).collect();
        Self { m: zeros(), v: zeros(), t: 0 }
    }

    pub(crate) fn step(&mut self, net: &QNet, cfg: &Config) {
        self.t += 1;
        let (b1, b2) = (cfg.adam_beta1, cfg.adam_beta2);
        let c1 = 1.0 - b1.powi(self.t as i32);
        let c2 = 1.0 - b2.powi(self.t as i32);
        tch::no_grad(|| {
            for (k, (_, p)) in net.params().iter().enumerate() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                // m <- b1 m + (1 - b1) g ;  v <- b2 v + (1 - b2) g^2
                let _ = self.m[k].g_mul_scalar_(b1).g_add_(&(&g * (1.0 - b1)));
                let _ = self.v[k].g_mul_scalar_(b2).g_add_(&(&g * &g * (1.0 - b2)));
                // p <- p - lr (m / c1) / (sqrt(v / c2) + eps)
                let update = (&self.m[k] / c1) / ((&self.v[k] / c2).sqrt() + cfg.adam_eps) * cfg.learning_rate;
                let mut p = p.shallow_clone();
                let _ = p.g_sub_(&update);
            }
        });
    }
}

