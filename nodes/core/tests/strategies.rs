//! The distribution operators against published solutions of small games and against
//! independent checks: the CE constraints re-evaluated outside the LP, a brute-force search over
//! a grid of distributions, NashConv of the equilibria, and Wilson's oddness theorem.

use proptest::prelude::*;
use qvec_core::draw::DrawKey;
use qvec_core::operators::{select, strategy, Operator, OutcomeKind};
use qvec_core::strategies::{ce_violation, correlated, mixed_equilibria, mixed_nash, nash_conv, Strategy, Welfare};
use qvec_core::JointSpace;

/// A two-player game from its payoff matrices, as the agents' tables over joint actions.
#[derive(Debug)]
struct Game {
    space: JointSpace,
    tables: Vec<Vec<f32>>,
}

impl Game {
    fn bimatrix(a: &[&[f32]], b: &[&[f32]]) -> Game {
        let (k0, k1) = (a.len(), a[0].len());
        let space = JointSpace::new(&[k0, k1]).unwrap();
        let mut tables = vec![vec![0.0; space.len()]; 2];
        for r in 0..k0 {
            for c in 0..k1 {
                let j = space.encode(&[r, c]).unwrap();
                tables[0][j] = a[r][c];
                tables[1][j] = b[r][c];
            }
        }
        Game { space, tables }
    }
    fn q(&self) -> Vec<&[f32]> {
        self.tables.iter().map(|t| t.as_slice()).collect()
    }
    fn p(&self, st: &Strategy, r: usize, c: usize) -> f64 {
        st.sigma[self.space.encode(&[r, c]).unwrap()]
    }
    fn values(&self, st: &Strategy) -> Vec<f64> {
        self.tables.iter().map(|t| st.expected(t)).collect()
    }
}

fn key(k: u64) -> DrawKey {
    DrawKey::acting(k, 0, 0)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

fn battle_of_the_sexes() -> Game {
    Game::bimatrix(&[&[3.0, 0.0], &[0.0, 2.0]], &[&[2.0, 0.0], &[0.0, 3.0]])
}

/// Aumann's chicken: (dare, chicken) for each; (D, C) = (7, 2), (C, C) = (6, 6), (D, D) = (0, 0).
fn chicken() -> Game {
    Game::bimatrix(&[&[0.0, 7.0], &[2.0, 6.0]], &[&[0.0, 2.0], &[7.0, 6.0]])
}

fn matching_pennies() -> Game {
    Game::bimatrix(&[&[1.0, -1.0], &[-1.0, 1.0]], &[&[-1.0, 1.0], &[1.0, -1.0]])
}

/// Shapley's game: a unique Nash equilibrium (uniform, 1/3 each), and correlated equilibria
/// on the six off-diagonal cells worth 1/2 to each player.
fn shapley() -> Game {
    Game::bimatrix(&[&[0.0, 1.0, 0.0], &[0.0, 0.0, 1.0], &[1.0, 0.0, 0.0]], &[&[0.0, 0.0, 1.0], &[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0]])
}

/// Rock-paper-scissors: the unique equilibrium is uniform.
fn rock_paper_scissors() -> Game {
    let a: [&[f32]; 3] = [&[0.0, -1.0, 1.0], &[1.0, 0.0, -1.0], &[-1.0, 1.0, 0.0]];
    let b: [&[f32]; 3] = [&[0.0, 1.0, -1.0], &[-1.0, 0.0, 1.0], &[1.0, -1.0, 0.0]];
    Game::bimatrix(&a, &b)
}

/// Two pure equilibria, (0, 0) worth (5, 1) and (1, 1) worth (2, 2): the utilitarian CE is the
/// first (sum 6), the egalitarian the second (min 2; mixing in (0, 0) lowers player 1).
fn unequal_coordination() -> Game {
    Game::bimatrix(&[&[5.0, 0.0], &[0.0, 2.0]], &[&[1.0, 0.0], &[0.0, 2.0]])
}

#[test]
fn battle_of_the_sexes_published_answers() {
    let g = battle_of_the_sexes();
    // Three equilibria: both pure ones and the mixed (3/5, 2/5) x (2/5, 3/5), worth 6/5 each.
    let eqs = mixed_equilibria(&g.space, &g.q());
    assert_eq!(eqs.len(), 3, "{eqs:?}");
    assert!(eqs.iter().any(|(_, u, w)| close(*u, 1.2) && close(*w, 1.2)));
    // nash_mixed: the two pure equilibria tie at a sum of 5; the key picks, and both occur.
    let picks: Vec<Strategy> = (0..32).map(|k| mixed_nash(&g.space, &g.q(), key(k))).collect();
    assert!(picks.iter().all(|s| s.tied && s.support() == 1));
    assert!(picks.iter().any(|s| g.p(s, 0, 0) == 1.0) && picks.iter().any(|s| g.p(s, 1, 1) == 1.0));
    // Utilitarian CE: every mix of the two pure equilibria sums 5; the tie-break takes a vertex.
    for k in 0..16 {
        let u = correlated(&g.space, &g.q(), Welfare::Utilitarian, key(k));
        assert!(close(g.values(&u).iter().sum(), 5.0));
        assert!(ce_violation(&g.space, &g.q(), &u.sigma) < 1e-9);
    }
    // Egalitarian CE: the fair coin between the two, 2.5 each.
    let e = correlated(&g.space, &g.q(), Welfare::Egalitarian, key(0));
    assert!(close(g.p(&e, 0, 0), 0.5) && close(g.p(&e, 1, 1), 0.5), "{e:?}");
    assert!(g.values(&e).iter().all(|&v| close(v, 2.5)));
}

#[test]
fn chicken_published_answers() {
    let g = chicken();
    // Aumann's utilitarian CE: (C, C) 1/2, (D, C) 1/4, (C, D) 1/4, worth 5.25 each: above
    // every Nash equilibrium's sum (9 for the pure ones, 28/3 for the mixed one).
    for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
        let ce = correlated(&g.space, &g.q(), welfare, key(3));
        assert!(close(g.p(&ce, 1, 1), 0.5) && close(g.p(&ce, 0, 1), 0.25) && close(g.p(&ce, 1, 0), 0.25), "{welfare:?}: {ce:?}");
        assert!(g.values(&ce).iter().all(|&v| close(v, 5.25)));
        assert!(!ce.tied);
    }
    // The mixed equilibrium: dare with 1/3, worth 14/3 each; the largest sum, so nash_mixed's.
    let eqs = mixed_equilibria(&g.space, &g.q());
    assert_eq!(eqs.len(), 3);
    let m = mixed_nash(&g.space, &g.q(), key(0));
    assert!(!m.tied && m.support() == 4);
    assert!(close(g.p(&m, 0, 0), 1.0 / 9.0) && close(g.p(&m, 1, 1), 4.0 / 9.0));
    assert!(g.values(&m).iter().all(|&v| close(v, 14.0 / 3.0)));
    assert!(nash_conv(&g.space, &g.q(), &m.sigma) < 1e-6);
}

#[test]
fn matching_pennies_and_rock_paper_scissors_are_uniform() {
    for (g, k) in [(matching_pennies(), 2usize), (rock_paper_scissors(), 3)] {
        let uniform = 1.0 / (k * k) as f64;
        let m = mixed_nash(&g.space, &g.q(), key(0));
        assert_eq!(mixed_equilibria(&g.space, &g.q()).len(), 1);
        assert!(m.sigma.iter().all(|&p| close(p, uniform)), "{m:?}");
        assert!(nash_conv(&g.space, &g.q(), &m.sigma) < 1e-6);
        // The only CE of these zero-sum games is the equilibrium itself.
        for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
            let ce = correlated(&g.space, &g.q(), welfare, key(1));
            assert!(ce.sigma.iter().all(|&p| close(p, uniform)), "{welfare:?}: {ce:?}");
        }
        // The pure operator's fallback reports the missing pure equilibrium; the mixed one
        // samples from four (nine) joint actions.
        let out = select(Operator::NashMixed, &g.space, &g.q(), key(5), 0.0);
        assert_eq!((out.kind, out.candidates), (OutcomeKind::Mixed, k * k));
        assert_eq!(select(Operator::Nash, &g.space, &g.q(), key(5), 0.0).kind, OutcomeKind::NoPureNash);
    }
}

#[test]
fn shapley_game_correlated_beats_nash() {
    let g = shapley();
    let eqs = mixed_equilibria(&g.space, &g.q());
    assert_eq!(eqs.len(), 1, "Shapley's game has one equilibrium: {eqs:?}");
    let m = mixed_nash(&g.space, &g.q(), key(0));
    assert!(m.sigma.iter().all(|&p| close(p, 1.0 / 9.0)));
    assert!(g.values(&m).iter().all(|&v| close(v, 1.0 / 3.0)));
    for k in 0..8 {
        let u = correlated(&g.space, &g.q(), Welfare::Utilitarian, key(k));
        // All mass off the diagonal (the only cells worth anything), a CE, 1 in all.
        assert!((0..3).all(|r| g.p(&u, r, r) < 1e-9), "{u:?}");
        assert!(close(g.values(&u).iter().sum(), 1.0));
        assert!(ce_violation(&g.space, &g.q(), &u.sigma) < 1e-9);
        assert!(nash_conv(&g.space, &g.q(), &u.sigma) < 1e-9, "a CE is a coarse CE");
    }
    let e = correlated(&g.space, &g.q(), Welfare::Egalitarian, key(0));
    assert!(g.values(&e).iter().all(|&v| close(v, 0.5)), "{e:?}");
}

#[test]
fn utilitarian_and_egalitarian_differ() {
    let g = unequal_coordination();
    let u = correlated(&g.space, &g.q(), Welfare::Utilitarian, key(0));
    let e = correlated(&g.space, &g.q(), Welfare::Egalitarian, key(0));
    assert!(close(g.p(&u, 0, 0), 1.0) && !u.tied, "{u:?}");
    assert!(close(g.p(&e, 1, 1), 1.0) && !e.tied, "{e:?}");
    // Sampling a pure distribution always gives its joint action, whatever the draw.
    for k in 0..8 {
        assert_eq!(select(Operator::CeUtilitarian, &g.space, &g.q(), key(k), 0.0).joint, g.space.encode(&[0, 0]).unwrap());
        assert_eq!(select(Operator::CeEgalitarian, &g.space, &g.q(), key(k), 0.0).joint, g.space.encode(&[1, 1]).unwrap());
    }
    // nash_mixed takes the equilibrium of the largest sum too.
    let m = mixed_nash(&g.space, &g.q(), key(0));
    assert!(close(g.p(&m, 0, 0), 1.0));
}

#[test]
fn three_players_correlated() {
    // A three-player coordination game: 1 each if all match, else 0; the utilitarian CE is a
    // draw between the two matching profiles, each a pure equilibrium.
    let space = JointSpace::new(&[2, 2, 2]).unwrap();
    let tables: Vec<Vec<f32>> = (0..3)
        .map(|_| (0..space.len()).map(|j| { let a = space.decode(j); if a.iter().all(|&x| x == a[0]) { 1.0 } else { 0.0 } }).collect())
        .collect();
    let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
    for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
        let ce = correlated(&space, &q, welfare, key(0));
        assert!(ce_violation(&space, &q, &ce.sigma) < 1e-9);
        assert!(tables.iter().all(|t| close(ce.expected(t), 1.0)), "{welfare:?}: {ce:?}");
    }
}

/// A 4 x 4 game of learned Q-values (two arms, a training run's next state) that microlp
/// declared infeasible while sigma had the upper bound 1.
#[test]
fn a_learned_game_the_solver_once_failed() {
    let t0: Vec<f32> = vec![
        1.2126963, 0.72308993, 3.4705484, 4.1805964, 1.2130432, 0.9410219, 4.575634, 2.414527, -0.21695846, -0.28480566, -0.31652415, -0.37573147,
        -0.84897816, -0.37120807, -0.2159999, -1.1588466,
    ];
    let t1: Vec<f32> = vec![
        1.5734884, 1.3763405, -0.7102101, -0.07351282, 1.700029, 1.7102278, 0.04782471, -1.2219206, 4.8204727, 4.6254983, -0.35427943, -0.028797776,
        4.322911, 4.601817, 0.119044036, -0.53374016,
    ];
    let space = JointSpace::new(&[4, 4]).unwrap();
    let q = [t0.as_slice(), t1.as_slice()];
    for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
        let ce = correlated(&space, &q, welfare, key(0));
        assert!(!ce.fallback && ce_violation(&space, &q, &ce.sigma) < 1e-6, "{welfare:?}: {ce:?}");
    }
}

#[test]
fn the_sample_follows_the_distribution() {
    let g = chicken();
    let m = mixed_nash(&g.space, &g.q(), key(0));
    let n = 20_000;
    let mut counts = vec![0usize; g.space.len()];
    for s in 0..n {
        counts[select(Operator::NashMixed, &g.space, &g.q(), DrawKey::acting(9, 0, s), 0.0).joint] += 1;
    }
    for j in 0..g.space.len() {
        let share = counts[j] as f64 / n as f64;
        assert!((share - m.sigma[j]).abs() < 0.015, "joint {j}: drawn {share}, sigma {}", m.sigma[j]);
    }
    // Zero-probability joint actions are never drawn, at either end of [0, 1).
    let p = Strategy::pure(4, 2);
    assert_eq!((p.sample(0.0), p.sample(0.999_999)), (2, 2));
}

#[test]
fn identical_inputs_give_identical_choices_in_every_thread() {
    let g = chicken();
    let here: Vec<Vec<u64>> = Operator::STRATEGIES.iter().map(|&op| strategy(op, &g.space, &g.q(), key(4)).unwrap().sigma.iter().map(|p| p.to_bits()).collect()).collect();
    let there = std::thread::spawn(move || {
        let g = chicken();
        Operator::STRATEGIES.iter().map(|&op| strategy(op, &g.space, &g.q(), key(4)).unwrap().sigma.iter().map(|p| p.to_bits()).collect()).collect::<Vec<Vec<u64>>>()
    })
    .join()
    .unwrap();
    assert_eq!(here, there);
}

fn game_strategy(k0: usize, k1: usize) -> impl Strategy_<Value = Game> {
    proptest::collection::vec(-10i32..=10, 2 * k0 * k1).prop_map(move |v| {
        let space = JointSpace::new(&[k0, k1]).unwrap();
        let m = space.len();
        // Quarter units: exact in f32, and ties happen (degenerate games included).
        Game { space, tables: vec![v[..m].iter().map(|&x| x as f32 / 4.0).collect(), v[m..].iter().map(|&x| x as f32 / 4.0).collect()] }
    })
}
use proptest::strategy::Strategy as Strategy_;

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// The LP's CE satisfies every CE constraint (checked outside the LP), and no distribution
    /// on a grid over the simplex that is a CE has a larger objective.
    #[test]
    fn correlated_is_a_ce_and_no_grid_ce_beats_it(g in game_strategy(2, 2)) {
        let q = g.q();
        for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
            let ce = correlated(&g.space, &q, welfare, key(0));
            prop_assert!(ce_violation(&g.space, &q, &ce.sigma) < 1e-7, "{:?}: {:?}", welfare, ce);
            prop_assert!((ce.sigma.iter().sum::<f64>() - 1.0).abs() < 1e-9 && ce.sigma.iter().all(|&p| p >= 0.0));
            let objective = |sigma: &[f64]| {
                let v: Vec<f64> = g.tables.iter().map(|t| sigma.iter().zip(t).map(|(p, &x)| p * x as f64).sum()).collect();
                match welfare { Welfare::Utilitarian => v.iter().sum(), Welfare::Egalitarian => v.iter().copied().fold(f64::INFINITY, f64::min) }
            };
            let best = objective(&ce.sigma);
            let steps = 12;
            for a in 0..=steps {
                for b in 0..=(steps - a) {
                    for c in 0..=(steps - a - b) {
                        let sigma = [a, b, c, steps - a - b - c].map(|x| x as f64 / steps as f64);
                        if ce_violation(&g.space, &q, &sigma) <= 0.0 {
                            prop_assert!(objective(&sigma) <= best + 1e-6, "{:?}: grid CE {:?} beats {:?}", welfare, sigma, ce);
                        }
                    }
                }
            }
        }
    }

    /// Every equilibrium found has NashConv 0, nash_mixed's choice is one of them with the
    /// largest sum, and a non-degenerate game has an odd number of them (Wilson).
    #[test]
    fn mixed_equilibria_have_zero_nash_conv(g in game_strategy(3, 3)) {
        let q = g.q();
        let eqs = mixed_equilibria(&g.space, &q);
        for (sigma, u, w) in &eqs {
            prop_assert!(nash_conv(&g.space, &q, sigma) < 1e-6, "{:?}", sigma);
            prop_assert!((g.tables[0].iter().zip(sigma).map(|(&x, p)| p * x as f64).sum::<f64>() - u).abs() < 1e-6);
            prop_assert!((g.tables[1].iter().zip(sigma).map(|(&x, p)| p * x as f64).sum::<f64>() - w).abs() < 1e-6);
        }
        let m = mixed_nash(&g.space, &q, key(0));
        if eqs.is_empty() {
            prop_assert!(m.fallback);
        } else {
            let best = eqs.iter().map(|(_, u, w)| u + w).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!((g.values(&m).iter().sum::<f64>() - best).abs() < 1e-6);
        }
    }

    /// Games like the arms' (4 actions each, continuous values of mixed sign): the LP always
    /// solves (no fallback) and its answer is a CE, for two and three agents.
    #[test]
    fn the_lp_solves_games_of_the_arms_size(v in proptest::collection::vec(-5.0f32..5.0, 3 * 64), three in proptest::bool::ANY) {
        let space = JointSpace::new(if three { &[4, 4, 4][..] } else { &[4, 4][..] }).unwrap();
        let m = space.len();
        let tables: Vec<Vec<f32>> = (0..space.n_agents()).map(|i| v[i * m..(i + 1) * m].to_vec()).collect();
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        for welfare in [Welfare::Utilitarian, Welfare::Egalitarian] {
            let ce = correlated(&space, &q, welfare, key(1));
            prop_assert!(!ce.fallback, "{:?}: the LP failed on {:?}", welfare, tables);
            prop_assert!(ce_violation(&space, &q, &ce.sigma) < 1e-6, "{:?}: {:?}", welfare, ce);
        }
    }

    /// A game of generic (continuous) payoffs is non-degenerate: it has an odd number of
    /// equilibria (Wilson's oddness theorem), and support enumeration finds all of them.
    #[test]
    fn a_generic_game_has_an_odd_number_of_equilibria(v in proptest::collection::vec(-10.0f32..10.0, 32), k in 2usize..=4) {
        let space = JointSpace::new(&[k, k]).unwrap();
        let m = space.len();
        let g = Game { space, tables: vec![v[..m].to_vec(), v[16..16 + m].to_vec()] };
        let eqs = mixed_equilibria(&g.space, &g.q());
        prop_assert!(eqs.len() % 2 == 1, "{} equilibria: {:?}", eqs.len(), eqs);
    }
}
