//! Shared random draws.
//!
//! Separate processes must make the same "random" choices (tie-breaks, epsilon-greedy
//! exploration, replay-batch indices) without talking about them. So no draw comes from a
//! stateful generator: each is a pure hash of *what it is for* and *where it happens*:
//!
//! `u64 = splitmix64-chain(run_seed, purpose, a, b, c)`
//!
//! with `(a, b, c)` = (episode, step, sample index) for acting and (update number, 0, sample
//! index) for training. Every agent that knows the run seed and the counters gets the same
//! number, and a resumed run gets the same numbers as an uninterrupted one, so the counters are
//! the whole RNG state (see [`crate::checkpoint`]).

/// What a draw is for; part of the hash so that different uses never share a number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Choosing among several optimal joint actions (or equilibria).
    TieBreak = 1,
    /// Whether this step explores (epsilon test).
    Explore = 2,
    /// The random joint action used when exploring.
    RandomAction = 3,
    /// Replay-buffer indices of a training batch.
    Replay = 4,
    /// Per-agent network initialisation seed.
    Init = 5,
    /// Environment noise at reset.
    EnvReset = 6,
    /// The joint action sampled from a distribution operator's distribution.
    Mix = 7,
}

/// Where a draw happens. `sample` is the index in a batch (0 when acting), `sub` separates
/// several draws made at one place (e.g. one tie-break per agent in P_max).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct DrawKey {
    pub seed: u64,
    pub episode: u64,
    pub step: u64,
    pub sample: u64,
}

impl DrawKey {
    pub fn acting(seed: u64, episode: u64, step: u64) -> Self {
        Self { seed, episode, step, sample: 0 }
    }
    /// Keys for a training batch: `episode` carries the update number.
    pub fn training(seed: u64, update: u64, sample: u64) -> Self {
        Self { seed, episode: update, step: u64::MAX, sample }
    }
    /// One key for a whole run (see [`crate::operators::TieBreak::PerRun`]).
    pub fn per_run(seed: u64) -> Self {
        Self { seed, episode: u64::MAX, step: u64::MAX - 1, sample: 0 }
    }
    pub fn with_sample(self, sample: u64) -> Self {
        Self { sample, ..self }
    }

    pub fn u64(&self, purpose: Purpose, sub: u64) -> u64 {
        let mut h = splitmix64(self.seed ^ 0x5156_4543_4152_4d53); // "QVECARMS"
        for word in [purpose as u64, self.episode, self.step, self.sample, sub] {
            h = splitmix64(h ^ word);
        }
        h
    }

    /// Uniform in [0, 1) with 53 bits.
    pub fn unit(&self, purpose: Purpose, sub: u64) -> f64 {
        (self.u64(purpose, sub) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in 0..n (n > 0), by Lemire's multiply-shift (bias < n / 2^64).
    pub fn below(&self, purpose: Purpose, sub: u64, n: usize) -> usize {
        assert!(n > 0, "draw below 0");
        ((self.u64(purpose, sub) as u128 * n as u128) >> 64) as usize
    }
}

/// splitmix64 finaliser (Steele, Lea, Flood 2014): a bijective, well-mixed 64-bit hash.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a 64 of some bytes: the fingerprint of configs, batches and weights in logs and status.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A seed derived from the run seed for a named purpose and index (e.g. agent i's init).
pub fn derive_seed(seed: u64, purpose: Purpose, index: u64) -> u64 {
    DrawKey { seed, episode: 0, step: 0, sample: 0 }.u64(purpose, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_reproducible_and_distinct() {
        let k = DrawKey::acting(7, 3, 11);
        assert_eq!(k.u64(Purpose::TieBreak, 0), DrawKey::acting(7, 3, 11).u64(Purpose::TieBreak, 0));
        assert_ne!(k.u64(Purpose::TieBreak, 0), k.u64(Purpose::Explore, 0));
        assert_ne!(k.u64(Purpose::TieBreak, 0), k.u64(Purpose::TieBreak, 1));
        assert_ne!(k.u64(Purpose::TieBreak, 0), DrawKey::acting(8, 3, 11).u64(Purpose::TieBreak, 0));
    }

    #[test]
    fn below_is_roughly_uniform() {
        let mut counts = [0usize; 3];
        for s in 0..30_000 {
            counts[DrawKey::acting(1, 0, s).below(Purpose::TieBreak, 0, 3)] += 1;
        }
        for c in counts {
            assert!((9_000..11_000).contains(&c), "{counts:?}");
        }
        let u = DrawKey::acting(1, 2, 3).unit(Purpose::Explore, 0);
        assert!((0.0..1.0).contains(&u));
    }
}
