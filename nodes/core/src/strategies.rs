//! Strategies beyond the paper's pure operators: distributions over joint actions that every
//! process computes from the same exchanged Q-values (see docs/strategies.md).
//!
//! - **Correlated equilibrium** (Greenwald & Hall's CE-Q): the distribution sigma over joint
//!   actions such that no agent, told its own action a_i by a mediator drawing from sigma,
//!   gains by switching to a'_i:
//!   `sum_{a_-i} sigma(a_i, a_-i) [Q^i(a_i, a_-i) - Q^i(a'_i, a_-i)] >= 0` for every i, a_i, a'_i,
//!   that maximises the sum (utilitarian) or the minimum (egalitarian) of the agents' expected
//!   values, solved as a linear program ([`microlp`], pure Rust).
//! - **Mixed Nash equilibrium of two players**: support enumeration of the bimatrix stage game,
//!   the equilibrium of the largest summed value chosen.
//! - **Regret** of each pure joint action ([`max_regret`]): P_nash's pure equilibria are those
//!   of regret within its tolerance, and where there is none, P_nash and the mixed Nash both
//!   fall back to the profile of least regret.
//!
//! **Agreement between processes.** The solvers are deterministic functions of their inputs,
//! so identical Q-values give identical distributions in every process. Where several
//! distributions are optimal (several CE of the best value, several equilibria of the best
//! sum), the shared tie-break key ranks them, as it ranks tied joint actions for the pure
//! operators: the LP's objective gains a priority per joint action drawn from the key, weighted
//! by [`TIE_TOLERANCE`]; among equilibria the highest priority wins.
//! The joint action is then sampled from the distribution with a shared draw
//! ([`Strategy::sample`]), so the mediator of a correlated equilibrium is the run's seed.

use crate::draw::{DrawKey, Purpose};
use crate::space::JointSpace;
use microlp::{ComparisonOp, LinearExpr, OptimizationDirection, Problem};

/// Values within this share of the value scale (the largest |Q|, at least 1) count as ties: an
/// f32 Q-value (the networks' output) cannot tell apart values closer than its precision,
/// 1.2e-7 of their size.
pub const TIE_TOLERANCE: f64 = 1e-7;

/// A probability below this is zero (what the simplex leaves of a non-basic variable).
const ZERO: f64 = 1e-12;

/// `sub` of the tie-break draws of a strategy (apart from the pure operators' per-agent subs).
const TIE_SUB: u64 = 0x5354_5241; // "STRA"

/// A distribution over the joint actions.
#[derive(Clone, Debug, PartialEq)]
pub struct Strategy {
    /// sigma(j) for every joint action j: non-negative, summing to 1.
    pub sigma: Vec<f64>,
    /// Several distributions were optimal; the shared priorities chose this one.
    pub tied: bool,
    /// Mixed Nash only: support enumeration found no equilibrium (a degenerate game); this is
    /// the pure profile of least maximum regret, as P_nash falls back to.
    pub fallback: bool,
}

impl Strategy {
    fn new(mut sigma: Vec<f64>, tied: bool, fallback: bool) -> Self {
        for p in sigma.iter_mut() {
            if !(*p > ZERO) {
                *p = 0.0;
            }
        }
        let total: f64 = sigma.iter().sum();
        sigma.iter_mut().for_each(|p| *p /= total);
        Self { sigma, tied, fallback }
    }

    pub fn pure(len: usize, joint: usize) -> Self {
        let mut sigma = vec![0.0; len];
        sigma[joint] = 1.0;
        Self { sigma, tied: false, fallback: false }
    }

    /// Joint actions of positive probability.
    pub fn support(&self) -> usize {
        self.sigma.iter().filter(|&&p| p > 0.0).count()
    }

    /// The joint action at quantile `u` in [0, 1): the first j whose cumulative probability
    /// exceeds u (a zero-probability action is never drawn).
    pub fn sample(&self, u: f64) -> usize {
        let mut cumulative = 0.0;
        let mut last = 0;
        for (j, &p) in self.sigma.iter().enumerate() {
            if p > 0.0 {
                cumulative += p;
                last = j;
                if u < cumulative {
                    return j;
                }
            }
        }
        last
    }

    /// The joint action drawn for `key`: every process holding `key` draws the same.
    pub fn sample_with(&self, key: DrawKey) -> usize {
        self.sample(key.unit(Purpose::Mix, 0))
    }

    /// The expected value under sigma of one agent's `table`, summed in joint-action order.
    pub fn expected(&self, table: &[f32]) -> f64 {
        self.sigma.iter().zip(table).map(|(&p, &v)| p * v as f64).sum()
    }
}

/// Which CE of the polytope the operator takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Welfare {
    /// max sum_i E_sigma[Q^i].
    Utilitarian,
    /// max min_i E_sigma[Q^i].
    Egalitarian,
}

/// The largest |Q| of the tables, at least 1: LPs and tolerances work on Q / scale.
fn scale_of(q: &[&[f32]]) -> f64 {
    q.iter().flat_map(|t| t.iter()).fold(1.0f64, |m, &v| m.max((v as f64).abs()))
}

/// The shared priority of joint action j under `key`, in [0, 1).
fn priority(key: DrawKey, j: usize) -> f64 {
    key.unit(Purpose::TieBreak, (TIE_SUB << 32) | j as u64)
}

/// The correlated equilibrium of the stage game `q` that maximises `welfare`, ties broken by
/// the shared `key` (module docs). Always exists (every Nash equilibrium is one), so the LP is
/// feasible; where the solver still fails (numerically), the pure profile of least maximum
/// regret is taken with `fallback` set.
///
/// Ties: the LP's objective gains [`TIE_TOLERANCE`] x the shared priority of each joint
/// action (on Q / scale), so among vertices of the CE polytope whose values differ by less
/// than that the priorities decide; the answer is still a vertex, an exact CE. `tied` says the
/// priorities moved the answer from the one the plain objective gives.
pub fn correlated(space: &JointSpace, q: &[&[f32]], welfare: Welfare, key: DrawKey) -> Strategy {
    correlated_with(space, q, welfare, key, true)
}

/// [`correlated`]; with `detect_ties` false the plain LP that only tells whether the
/// priorities decided is skipped (half the cost; `tied` is then false): the training targets,
/// which count no ties, solve one LP per sample.
pub fn correlated_with(space: &JointSpace, q: &[&[f32]], welfare: Welfare, key: DrawKey, detect_ties: bool) -> Strategy {
    let m = space.len();
    let n = q.len();
    let s = scale_of(q);
    let v = |i: usize, j: usize| q[i][j] as f64 / s;
    let solve = |tie_weight: f64| {
        let mut lp = Problem::new(OptimizationDirection::Maximize);
        let objective = |j: usize| {
            let own = match welfare {
                Welfare::Utilitarian => (0..n).map(|i| v(i, j)).sum(),
                Welfare::Egalitarian => 0.0,
            };
            own + tie_weight * priority(key, j)
        };
        // No upper bound: sum sigma = 1 implies it, and microlp 0.2.11 declared feasible CE
        // programs infeasible with the bound (a 4 x 4 game of learned Q-values; kept in the tests).
        let sigma: Vec<_> = (0..m).map(|j| lp.add_var(objective(j), (0.0, f64::INFINITY))).collect();
        lp.add_constraint(sigma.iter().map(|&x| (x, 1.0)).collect::<LinearExpr>(), ComparisonOp::Eq, 1.0);
        for i in 0..n {
            for a in 0..space.sizes()[i] {
                for b in (0..space.sizes()[i]).filter(|&b| b != a) {
                    let expr: LinearExpr = (0..m)
                        .filter(|&j| space.component(j, i) == a)
                        .map(|j| (sigma[j], v(i, j) - v(i, space.with_component(j, i, b))))
                        .collect();
                    lp.add_constraint(expr, ComparisonOp::Ge, 0.0);
                }
            }
        }
        if welfare == Welfare::Egalitarian {
            // t <= E_sigma[Q^i] for every i; maximise t.
            let t = lp.add_var(1.0, (f64::NEG_INFINITY, f64::INFINITY));
            for i in 0..n {
                let mut expr: LinearExpr = (0..m).map(|j| (sigma[j], v(i, j))).collect();
                expr.add(t, -1.0);
                lp.add_constraint(expr, ComparisonOp::Ge, 0.0);
            }
        }
        let solution = lp.solve().ok()?;
        Some(sigma.iter().map(|&x| *solution.var_value(x)).collect::<Vec<f64>>())
    };
    let chosen = solve(TIE_TOLERANCE);
    let plain = if detect_ties { solve(0.0) } else { chosen.clone() };
    match (plain, chosen) {
        (Some(plain), Some(chosen)) => {
            let tied = plain.iter().zip(&chosen).any(|(a, b)| (a - b).abs() > 1e-9);
            Strategy::new(chosen, tied, false)
        }
        // A CE always exists, so this is the solver's numerical failure; every process fails
        // alike on the same input, and all fall back alike, to the pure profile of least maximum
        // regret (outcome `no_pure_nash`, counted in the logs), as P_nash does.
        _ => least_regret(space, q, key),
    }
}

/// Solves `a x = b` (n x n, row-major) by Gaussian elimination with partial pivoting; `None`
/// if singular.
fn solve_linear(mut a: Vec<f64>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n).max_by(|&r, &s| a[r * n + c].abs().total_cmp(&a[s * n + c].abs()))?;
        if a[p * n + c].abs() < 1e-12 {
            return None;
        }
        for k in 0..n {
            a.swap(c * n + k, p * n + k);
        }
        b.swap(c, p);
        for r in (c + 1)..n {
            let f = a[r * n + c] / a[c * n + c];
            for k in c..n {
                a[r * n + k] -= f * a[c * n + k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let tail: f64 = ((r + 1)..n).map(|k| a[r * n + k] * x[k]).sum();
        x[r] = (b[r] - tail) / a[r * n + r];
    }
    Some(x)
}

/// Subsets of 0..k with `size` members, as index lists, in increasing bitmask order.
fn subsets(k: usize, size: usize) -> Vec<Vec<usize>> {
    (0u32..(1 << k)).filter(|m| m.count_ones() as usize == size).map(|m| (0..k).filter(|&i| m & (1 << i) != 0).collect()).collect()
}

/// The mixed strategy over `cols` that makes every row of `rows` score the same against it in
/// `pay(row, col)`: (probabilities over `cols`, the common score), if it exists.
fn indifference(rows: &[usize], cols: &[usize], pay: &dyn Fn(usize, usize) -> f64) -> Option<(Vec<f64>, f64)> {
    let s = cols.len();
    // Unknowns: p_c for c in cols, then the score w. Equations: sum_c pay(r, c) p_c - w = 0 per
    // row, sum_c p_c = 1.
    let mut a = vec![0.0; (s + 1) * (s + 1)];
    let mut b = vec![0.0; s + 1];
    for (e, &r) in rows.iter().enumerate() {
        for (k, &c) in cols.iter().enumerate() {
            a[e * (s + 1) + k] = pay(r, c);
        }
        a[e * (s + 1) + s] = -1.0;
    }
    for k in 0..s {
        a[s * (s + 1) + k] = 1.0;
    }
    b[s] = 1.0;
    let x = solve_linear(a, b)?;
    x[..s].iter().all(|&p| p >= -ZERO).then(|| (x[..s].to_vec(), x[s]))
}

/// Every Nash equilibrium of the two-player stage game `q` that support enumeration finds
/// (all of them in a non-degenerate game): (sigma over joint actions, value of agent 0,
/// value of agent 1), in enumeration order, duplicates removed. Values in Q's units.
pub fn mixed_equilibria(space: &JointSpace, q: &[&[f32]]) -> Vec<(Vec<f64>, f64, f64)> {
    assert_eq!(space.n_agents(), 2, "mixed Nash equilibria are computed for two players");
    let (k0, k1) = (space.sizes()[0], space.sizes()[1]);
    let s = scale_of(q);
    let joint = |a0: usize, a1: usize| space.with_component(space.with_component(0, 0, a0), 1, a1);
    let pay0 = |a0: usize, a1: usize| q[0][joint(a0, a1)] as f64 / s;
    let pay1 = |a1: usize, a0: usize| q[1][joint(a0, a1)] as f64 / s;
    let all0: Vec<usize> = (0..k0).collect();
    let all1: Vec<usize> = (0..k1).collect();
    let mut found: Vec<(Vec<f64>, f64, f64)> = Vec::new();
    for size in 1..=k0.min(k1) {
        for s0 in subsets(k0, size) {
            for s1 in subsets(k1, size) {
                // Player 1's mix over s1 makes player 0 indifferent over s0, and vice versa.
                let Some((y, u)) = indifference(&s0, &s1, &pay0) else { continue };
                let Some((x, w)) = indifference(&s1, &s0, &pay1) else { continue };
                let mut ys = vec![0.0; k1];
                s1.iter().zip(&y).for_each(|(&c, &p)| ys[c] = p.max(0.0));
                let mut xs = vec![0.0; k0];
                s0.iter().zip(&x).for_each(|(&r, &p)| xs[r] = p.max(0.0));
                // No better reply outside the supports.
                let best0 = all0.iter().all(|&r| all1.iter().map(|&c| pay0(r, c) * ys[c]).sum::<f64>() <= u + TIE_TOLERANCE);
                let best1 = all1.iter().all(|&c| all0.iter().map(|&r| pay1(c, r) * xs[r]).sum::<f64>() <= w + TIE_TOLERANCE);
                if !(best0 && best1) {
                    continue;
                }
                let mut sigma = vec![0.0; space.len()];
                for a0 in 0..k0 {
                    for a1 in 0..k1 {
                        sigma[joint(a0, a1)] = xs[a0] * ys[a1];
                    }
                }
                let st = Strategy::new(sigma, false, false);
                if !found.iter().any(|(f, _, _)| f.iter().zip(&st.sigma).all(|(a, b)| (a - b).abs() < 1e-9)) {
                    found.push((st.sigma, u * s, w * s));
                }
            }
        }
    }
    found
}

/// The mixed Nash equilibrium of largest summed value (ties: the shared priority of its
/// position in enumeration order), or, where support enumeration finds none, the pure
/// profile of least maximum regret (`fallback`).
pub fn mixed_nash(space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Strategy {
    let eqs = mixed_equilibria(space, q);
    if eqs.is_empty() {
        return least_regret(space, q, key);
    }
    let s = scale_of(q);
    let best = eqs.iter().map(|(_, u, w)| u + w).fold(f64::NEG_INFINITY, f64::max);
    let near: Vec<usize> = (0..eqs.len()).filter(|&e| eqs[e].1 + eqs[e].2 >= best - 2.0 * TIE_TOLERANCE * s).collect();
    let chosen = *near.iter().max_by(|&&a, &&b| priority(key, a).total_cmp(&priority(key, b))).expect("one equilibrium is the best");
    Strategy { tied: near.len() > 1, ..Strategy::new(eqs[chosen].0.clone(), false, false) }
}

/// The pure profile of least maximum regret (ties: the shared priority), marked as a fallback.
fn least_regret(space: &JointSpace, q: &[&[f32]], key: DrawKey) -> Strategy {
    let regret = max_regret(space, q);
    let least = (0..regret.len()).min_by(|&a, &b| regret[a].total_cmp(&regret[b]).then(priority(key, b).total_cmp(&priority(key, a))));
    Strategy { fallback: true, ..Strategy::pure(space.len(), least.expect("a game has a joint action")) }
}

/// Regret of each joint action: max_i [best response value of i against a_-i - Q^i(a)].
pub fn max_regret(space: &JointSpace, q: &[&[f32]]) -> Vec<f32> {
    let m = space.len();
    let mut regret = vec![0.0f32; m];
    for (i, table) in q.iter().enumerate() {
        let k = space.sizes()[i];
        let stride = space.stride(i);
        // Visit each line {a : a_-i fixed} once, from its member with a_i = 0.
        for base in (0..m).filter(|&j| space.component(j, i) == 0) {
            let best = (0..k).map(|a| table[base + a * stride]).fold(f32::NEG_INFINITY, f32::max);
            for a in 0..k {
                let j = base + a * stride;
                regret[j] = regret[j].max(best - table[j]);
            }
        }
    }
    regret
}

/// NashConv of a distribution on the stage game `q`: sum over agents of the most each gains
/// by playing one fixed action a'_i instead of its part of sigma (the others keep theirs),
/// max(0, max_{a'_i} E_sigma[Q^i(a'_i, a_-i)] - E_sigma[Q^i(a)]). Zero for every Nash
/// equilibrium (pure or mixed) and every correlated equilibrium; for a pure joint action, the
/// sum of the agents' regrets. In Q's units.
pub fn nash_conv(space: &JointSpace, q: &[&[f32]], sigma: &[f64]) -> f64 {
    (0..q.len())
        .map(|i| {
            let value: f64 = sigma.iter().zip(q[i]).map(|(&p, &v)| p * v as f64).sum();
            let deviation = (0..space.sizes()[i])
                .map(|b| sigma.iter().enumerate().map(|(j, &p)| p * q[i][space.with_component(j, i, b)] as f64).sum::<f64>())
                .fold(f64::NEG_INFINITY, f64::max);
            (deviation - value).max(0.0)
        })
        .sum()
}

/// The largest violation of sigma's correlated-equilibrium constraints on `q` (0 for a CE): an
/// independent check of the LP's answer, in Q's units.
pub fn ce_violation(space: &JointSpace, q: &[&[f32]], sigma: &[f64]) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..q.len() {
        for a in 0..space.sizes()[i] {
            for b in 0..space.sizes()[i] {
                let gain: f64 = (0..space.len())
                    .filter(|&j| space.component(j, i) == a)
                    .map(|j| sigma[j] * (q[i][space.with_component(j, i, b)] as f64 - q[i][j] as f64))
                    .sum();
                worst = worst.max(gain);
            }
        }
    }
    worst
}
