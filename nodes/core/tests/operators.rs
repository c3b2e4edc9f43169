//! Operators on hand-checked games and, by property tests, against brute force.

use proptest::prelude::*;
use qvec_core::draw::{DrawKey, Purpose};
use qvec_core::games::{StageGame, TableParams};
use qvec_core::operators::{max_regret, pure_equilibria, select, select_led, Operator, OutcomeKind, TieBreak};
use qvec_core::JointSpace;

const STAY: usize = 0;
const LIFT: usize = 1;

fn pick(game: &StageGame, op: Operator, key: DrawKey) -> (Vec<usize>, OutcomeKind) {
    let o = select(op, &game.space, &game.tables(), key, 0.0);
    (game.space.decode(o.joint), o.kind)
}

fn picks_over_keys(game: &StageGame, op: Operator) -> std::collections::BTreeSet<Vec<usize>> {
    (0..200).map(|s| pick(game, op, DrawKey::acting(s, 0, s)).0).collect()
}

#[test]
fn table_one_balanced_costs() {
    // p2 > p1 > p2 - 5 and p1 > 5, for several admissible (p1, p2).
    for (p1, p2) in [(6.0, 10.0), (5.5, 7.0), (9.0, 13.9)] {
        let g = StageGame::table("t1", &TableParams { p1, p2, delta: 0.0, costs: [-5.0, -5.0] });
        assert_eq!(picks_over_keys(&g, Operator::Max), [vec![STAY, STAY]].into(), "p1={p1} p2={p2}");
        assert_eq!(picks_over_keys(&g, Operator::Maximin), [vec![LIFT, LIFT]].into());
        // Two equilibria, both reached by the shared tie-break.
        assert_eq!(picks_over_keys(&g, Operator::Nash), [vec![STAY, LIFT], vec![LIFT, STAY]].into());
        assert_eq!(pick(&g, Operator::Nash, DrawKey::acting(1, 2, 3)).1, OutcomeKind::Tie);
    }
}

#[test]
fn table_two_unbalanced_costs() {
    let g = StageGame::preset("table2").unwrap();
    assert_eq!(picks_over_keys(&g, Operator::Max), [vec![LIFT, STAY]].into());
    assert_eq!(picks_over_keys(&g, Operator::Nash), [vec![LIFT, STAY]].into());
    assert_eq!(picks_over_keys(&g, Operator::Maximin), [vec![LIFT, LIFT]].into());
}

#[test]
fn table_three_delta_effect() {
    let g = StageGame::preset("table3").unwrap();
    let (a, kind) = pick(&g, Operator::Nash, DrawKey::acting(0, 0, 0));
    assert_eq!((a, kind), (vec![STAY, LIFT], OutcomeKind::Unique));
    // And for any delta in the paper's window p1 - delta < p2 - 5, p1 + delta > p2.
    for delta in [4.5, 6.0, 20.0] {
        let g = StageGame::table("t3", &TableParams { p1: 6.0, p2: 10.0, delta, costs: [0.0, -5.0] });
        assert_eq!(picks_over_keys(&g, Operator::Nash), [vec![STAY, LIFT]].into(), "delta={delta}");
    }
}

#[test]
fn prisoners_dilemma() {
    let g = StageGame::preset("pd").unwrap();
    let defect = vec![1, 1];
    assert_eq!(pick(&g, Operator::Nash, DrawKey::acting(0, 0, 0)), (defect.clone(), OutcomeKind::Unique));
    assert_eq!(pick(&g, Operator::Maximin, DrawKey::acting(0, 0, 0)).0, defect);
    // Each player's best cell is the other cooperating while it defects: Max plays (defect, defect).
    assert_eq!(pick(&g, Operator::Max, DrawKey::acting(0, 0, 0)).0, defect);
}

#[test]
fn per_run_tie_break_follows_one_equilibrium_per_seed() {
    let g = StageGame::table("t1", &TableParams { p1: 7.0, p2: 10.0, delta: 0.0, costs: [-5.0, -5.0] });
    let nash = |key: DrawKey| pick(&g, Operator::Nash, key).0;
    let mut per_seed = std::collections::BTreeSet::new();
    for seed in 0..40 {
        let first = nash(TieBreak::PerRun.acting_key(seed, 0, 0));
        per_seed.insert(first.clone());
        let mut per_step = std::collections::BTreeSet::new();
        for (episode, step) in [(0, 1), (3, 17), (99, 99), (1000, 0)] {
            assert_eq!(nash(TieBreak::PerRun.acting_key(seed, episode, step)), first, "seed {seed}");
            assert_eq!(nash(TieBreak::PerRun.training_key(seed, episode, step)), first, "seed {seed}");
        }
        for step in 0..40 {
            per_step.insert(nash(TieBreak::PerStep.acting_key(seed, 0, step)));
        }
        assert_eq!(per_step.len(), 2, "per-step draws reach both equilibria (seed {seed})");
    }
    // Across seeds the convention is still a fair draw: both equilibria occur.
    assert_eq!(per_seed, [vec![STAY, LIFT], vec![LIFT, STAY]].into());
}

/// Table I with two variants of each action (0, 1 stay; 2, 3 lift), as the arms' elbow makes
/// them, and small state-dependent noise on every cell, as learned Q-values have.
fn noisy_variant_game(state: u64) -> StageGame {
    let (p1, p2, c) = (7.0f32, 10.0f32, -5.0f32);
    let rows: Vec<[f32; 2]> = (0..16usize)
        .map(|j| {
            let lifts = [j / 4 >= 2, j % 4 >= 2];
            let pay = |i: usize| match (lifts[i], lifts[1 - i]) {
                (false, false) => 0.0,
                (true, false) => p1 + c,
                (false, true) => p1,
                (true, true) => p2 + c,
            };
            let noise = |i: usize| 0.6 * (DrawKey::acting(1000 + state, 0, 0).unit(Purpose::Init, (i * 16 + j) as u64) as f32 - 0.5);
            [pay(0) + noise(0), pay(1) + noise(1)]
        })
        .collect();
    StageGame::from_rows("variants", &[4, 4], &rows).unwrap()
}

#[test]
fn leader_tie_break_keeps_one_equilibrium_across_noisy_variants() {
    // Which arm lifts (0 left, 1 right) in joint action j.
    let class = |g: &StageGame, j: usize| {
        let a = g.space.decode(j);
        assert_ne!(a[0] >= 2, a[1] >= 2, "an equilibrium has one arm lifting: {a:?}");
        usize::from(a[1] >= 2)
    };
    let lifter = |g: &StageGame, tb: TieBreak, seed: u64| {
        let o = select_led(Operator::Nash, &g.space, &g.tables(), tb.acting_key(seed, 0, 0), 0.0, tb.leader(seed, 2));
        class(g, o.joint)
    };
    // The states where both classes have an equilibrium (noise can leave one class without).
    let games: Vec<StageGame> = (0..80)
        .map(noisy_variant_game)
        .filter(|g| {
            let classes: std::collections::BTreeSet<usize> =
                pure_equilibria(&g.space, &g.tables(), 0.0).into_iter().map(|j| class(g, j)).collect();
            classes.len() == 2
        })
        .collect();
    assert!(games.len() >= 20, "only {} of 80 states have both equilibria", games.len());
    let mut leaders = std::collections::BTreeSet::new();
    let mut per_run_switches = 0;
    for seed in 0..40 {
        let leader = TieBreak::Leader.leader(seed, 2).unwrap();
        leaders.insert(leader);
        for g in &games {
            // The leader takes the equilibrium it values most: the other arm lifts.
            assert_eq!(lifter(g, TieBreak::Leader, seed), 1 - leader, "seed {seed}");
        }
        let classes: std::collections::BTreeSet<usize> = games.iter().map(|g| lifter(g, TieBreak::PerRun, seed)).collect();
        per_run_switches += usize::from(classes.len() > 1);
    }
    assert_eq!(leaders.len(), 2, "both agents lead in some runs");
    // Why Leader exists: one fixed order of the 16 joint actions follows the noisy variants.
    assert!(per_run_switches > 0, "per_run never switched equilibrium class");
}

#[test]
fn matching_pennies_falls_back_without_panic() {
    let g = StageGame::preset("pennies").unwrap();
    assert!(pure_equilibria(&g.space, &g.tables(), 0.0).is_empty());
    let mut seen = std::collections::BTreeSet::new();
    for s in 0..100 {
        let o = select(Operator::Nash, &g.space, &g.tables(), DrawKey::acting(s, 0, 0), 0.0);
        assert_eq!(o.kind, OutcomeKind::NoPureNash);
        assert_eq!(o.candidates, 0);
        seen.insert(o.joint);
    }
    // Every profile has max regret 2, so the fallback is uniform over all four.
    assert_eq!(seen.len(), 4);
}

#[test]
fn three_player_game() {
    // Three agents with 2, 3 and 2 actions; agent i is paid 1 for matching agent 0's parity and
    // agent 1 gets a bonus for action 2. Built as rows by hand.
    let space = JointSpace::new(&[2, 3, 2]).unwrap();
    let rows: Vec<Vec<f32>> = (0..space.len())
        .map(|j| {
            let a = space.decode(j);
            let p0 = (a[0] == a[2]) as i32 as f32 * 2.0 + a[1] as f32 * 0.1; // agent 0 wants to match agent 2
            let p1 = if a[1] == 2 { 1.0 } else { 0.0 } - (a[0] as f32);
            let p2 = (a[2] == 1) as i32 as f32; // agent 2 prefers action 1
            vec![p0, p1, p2]
        })
        .collect();
    let g = StageGame::from_rows("three", &[2, 3, 2], &rows).unwrap();
    // Unique equilibrium: agent 2 plays 1, agent 0 matches (1), agent 1 plays 2.
    assert_eq!(pure_equilibria(&g.space, &g.tables(), 0.0), vec![space.encode(&[1, 2, 1]).unwrap()]);
    assert_eq!(pick(&g, Operator::Nash, DrawKey::acting(0, 0, 0)).0, vec![1, 2, 1]);
    // Max: agent 0's best cell is (x, 2, x) matched with a[1]=2 -> ties between (0,2,0),(1,2,1):
    // its own component is drawn; agent 1's best is a[0]=0,a[1]=2 -> 2; agent 2's best has a[2]=1.
    let maxes = picks_over_keys(&g, Operator::Max);
    assert!(maxes.iter().all(|a| a[1] == 2 && a[2] == 1), "{maxes:?}");
    assert_eq!(maxes.len(), 2, "agent 0's tie is drawn both ways: {maxes:?}");
    // Maximin: agent 0: worst of a0=0 is 0.0 (a2=1), of a0=1 is 0.0 -> tie; agent 1: a1=2 worst 0;
    // agent 2: action 1 worst 1.
    let mm = picks_over_keys(&g, Operator::Maximin);
    assert!(mm.iter().all(|a| a[1] == 2 && a[2] == 1), "{mm:?}");
}

#[test]
fn bad_game_files_are_clear_errors() {
    use qvec_core::games::MatrixGame;
    let e = MatrixGame::from_toml_str("name='x'\nactions=[2,2]\npayoffs=[[1,1],[1,1],[1,1]]").unwrap_err();
    assert!(e.0.contains("3 payoff rows") && e.0.contains("4 joint actions"), "{e}");
    let e = MatrixGame::from_toml_str("name='x'\nactions=[2,2]\npayoffs=[[1,1],[1,1],[1,1],[1]]").unwrap_err();
    assert!(e.0.contains("row 3") && e.0.contains("expected one per agent (2)"), "{e}");
    let e = MatrixGame::from_toml_str("name='x'\nactions=[2,2]\npayoffs=[[1,1],[1,1],[1,1],[1,nan]]").unwrap_err();
    assert!(e.0.contains("NaN") && e.0.contains("finite"), "{e}");
    let e = qvec_core::games::StageGame::preset("tabel1").unwrap_err();
    assert!(e.0.contains("\"tabel1\"") && e.0.contains("table1"), "{e}");
    let g = MatrixGame::from_toml_str(
        "name='pennies'\nactions=[2,2]\nlabels=[['h','t'],['h','t']]\npayoffs=[[1,-1],[-1,1],[-1,1],[1,-1]]\nhorizon=3",
    )
    .unwrap();
    use qvec_core::Environment;
    assert_eq!(g.spec().horizon, 3);
    assert_eq!(g.spec().action_labels[1], vec!["h", "t"]);
}

// ---- property tests against brute force ----

fn game_strategy() -> impl Strategy<Value = (Vec<usize>, Vec<Vec<f32>>)> {
    (2usize..=4)
        .prop_flat_map(|n| prop::collection::vec(1usize..=4, n))
        .prop_flat_map(|sizes| {
            let m: usize = sizes.iter().product();
            let n = sizes.len();
            // Small integers make ties and multiple equilibria common.
            (Just(sizes), prop::collection::vec(prop::collection::vec((-3i32..=3).prop_map(|v| v as f32), m), n))
        })
}

fn brute_force_is_nash(space: &JointSpace, q: &[&[f32]], j: usize) -> bool {
    (0..space.n_agents()).all(|i| (0..space.sizes()[i]).all(|a| q[i][space.with_component(j, i, a)] <= q[i][j]))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn nash_returns_an_equilibrium_whenever_one_exists((sizes, tables) in game_strategy(), seed in 0u64..1000) {
        let space = JointSpace::new(&sizes).unwrap();
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        let brute: Vec<usize> = (0..space.len()).filter(|&j| brute_force_is_nash(&space, &q, j)).collect();
        prop_assert_eq!(pure_equilibria(&space, &q, 0.0), brute.clone());
        let o = select(Operator::Nash, &space, &q, DrawKey::acting(seed, 1, 2), 0.0);
        if brute.is_empty() {
            prop_assert_eq!(o.kind, OutcomeKind::NoPureNash);
            let regret = max_regret(&space, &q);
            let least = regret.iter().cloned().fold(f32::INFINITY, f32::min);
            prop_assert_eq!(regret[o.joint], least);
        } else {
            prop_assert!(brute.contains(&o.joint));
            prop_assert_eq!(o.candidates, brute.len());
        }
    }

    #[test]
    fn welfare_matches_brute_force((sizes, tables) in game_strategy(), seed in 0u64..1000) {
        let space = JointSpace::new(&sizes).unwrap();
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        let total = |j: usize| q.iter().map(|t| t[j]).sum::<f32>();
        let best = (0..space.len()).map(total).fold(f32::NEG_INFINITY, f32::max);
        let ties = (0..space.len()).filter(|&j| total(j) == best).count();
        let o = select(Operator::Welfare, &space, &q, DrawKey::acting(seed, 1, 2), 0.0);
        prop_assert_eq!(total(o.joint), best);
        prop_assert_eq!(o.candidates, ties);
    }

    #[test]
    fn max_and_maximin_match_brute_force((sizes, tables) in game_strategy(), seed in 0u64..1000) {
        let space = JointSpace::new(&sizes).unwrap();
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        let key = DrawKey::acting(seed, 3, 4);
        let max = space.decode(select(Operator::Max, &space, &q, key, 0.0).joint);
        let mm = space.decode(select(Operator::Maximin, &space, &q, key, 0.0).joint);
        for i in 0..space.n_agents() {
            // Max: agent i's component belongs to some argmax of Q^i.
            let best = q[i].iter().cloned().fold(f32::NEG_INFINITY, f32::max);
            prop_assert!((0..space.len()).any(|j| q[i][j] == best && space.component(j, i) == max[i]));
            // Maximin: agent i's component maximises its worst case.
            let worst = |a: usize| (0..space.len()).filter(|&j| space.component(j, i) == a).map(|j| q[i][j]).fold(f32::INFINITY, f32::min);
            let best_worst = (0..space.sizes()[i]).map(worst).fold(f32::NEG_INFINITY, f32::max);
            prop_assert_eq!(worst(mm[i]), best_worst);
        }
        // Same inputs, same key: the same pick in every process.
        prop_assert_eq!(space.decode(select(Operator::Max, &space, &q, key, 0.0).joint), max);
    }

    #[test]
    fn every_pick_is_among_the_operators_choices((sizes, tables) in game_strategy(), seed in 0u64..1000) {
        let space = JointSpace::new(&sizes).unwrap();
        let q: Vec<&[f32]> = tables.iter().map(|t| t.as_slice()).collect();
        for op in Operator::ALL {
            let set = qvec_core::operators::choices(op, &space, &q, 0.0);
            prop_assert!(!set.is_empty());
            for k in 0..8 {
                for leader in [None, Some(k as usize % space.n_agents())] {
                    let o = qvec_core::operators::select_led(op, &space, &q, DrawKey::acting(seed, k, 5), 0.0, leader);
                    prop_assert!(set.contains(&o.joint), "{op}: pick {} not in {set:?}", o.joint);
                }
            }
        }
        // Nash: exactly the brute-force equilibria when there are any.
        let brute: Vec<usize> = (0..space.len()).filter(|&j| brute_force_is_nash(&space, &q, j)).collect();
        if !brute.is_empty() {
            prop_assert_eq!(qvec_core::operators::choices(Operator::Nash, &space, &q, 0.0), brute);
        }
        // Welfare: exactly the joint actions of maximal total.
        let total = |j: usize| q.iter().map(|t| t[j]).sum::<f32>();
        let best = (0..space.len()).map(total).fold(f32::NEG_INFINITY, f32::max);
        let ties: Vec<usize> = (0..space.len()).filter(|&j| total(j) == best).collect();
        prop_assert_eq!(qvec_core::operators::choices(Operator::Welfare, &space, &q, 0.0), ties);
        // A tolerance only adds choices.
        for op in Operator::ALL {
            let exact = qvec_core::operators::choices(op, &space, &q, 0.0);
            let loose = qvec_core::operators::choices(op, &space, &q, 1.5);
            prop_assert!(exact.iter().all(|j| loose.contains(j)), "{op}: {exact:?} vs {loose:?}");
        }
    }

    #[test]
    fn batched_equals_one_by_one((sizes, tables) in game_strategy(), seed in 0u64..1000) {
        let space = JointSpace::new(&sizes).unwrap();
        // Stack the same game three times with shifted values.
        let batch = 3;
        let stacked: Vec<Vec<f32>> = tables.iter().map(|t| (0..batch).flat_map(|b| t.iter().map(move |v| v + b as f32)).collect()).collect();
        let q: Vec<&[f32]> = stacked.iter().map(|t| t.as_slice()).collect();
        let key = DrawKey::training(seed, 9, 0);
        for op in Operator::ALL {
            let outs = qvec_core::operators::select_batch(op, &space, &q, batch, |b| key.with_sample(b), 0.0, None);
            for (b, o) in outs.iter().enumerate() {
                let m = space.len();
                let rows: Vec<&[f32]> = q.iter().map(|t| &t[b * m..(b + 1) * m]).collect();
                prop_assert_eq!(*o, select(op, &space, &rows, key.with_sample(b as u64), 0.0));
            }
        }
    }
}
