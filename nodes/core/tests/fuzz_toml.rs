//! Fuzzed configuration and game parsers (proptest; seconds in CI): arbitrary text, and valid
//! files with a line dropped, a value replaced by another TOML value or by garbage, never panic
//! in `Config::from_toml_str`, `Config::set_pair` or `MatrixGame::from_toml_str`: each gives a
//! valid configuration or game, or an error that names what was wrong.

use proptest::prelude::*;
use qvec_core::games::MatrixGame;
use qvec_core::Config;

const GAME: &str = r#"
name = "fuzz"
actions = [2, 3]
labels = [["a", "b"], ["x", "y", "z"]]
payoffs = [[1.0, 2.0], [0.0, 1.0], [3.0, 3.0], [1.0, 0.0], [2.0, 2.0], [0.5, 0.5]]
horizon = 10
"#;

/// Values a field may be set to: the TOML kinds, out-of-range and absurd sizes.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e308".to_string()),
        Just("nan".to_string()),
        Just("18446744073709551615".to_string()),
        Just("4294967296".to_string()),
        Just("\"nash\"".to_string()),
        Just("[]".to_string()),
        Just("[4294967295, 4294967295]".to_string()),
        Just("[[1.0]]".to_string()),
        Just("{ a = 1 }".to_string()),
        Just("true".to_string()),
        "[ -~]{0,12}".prop_map(|s| s),
        any::<f64>().prop_map(|f| format!("{f:?}")),
        any::<i64>().prop_map(|i| i.to_string()),
    ]
}

/// `text` with line `line` dropped or its value replaced by `v`.
fn mutate(text: &str, line: usize, v: Option<String>) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let k = line % lines.len();
    lines
        .iter()
        .enumerate()
        .filter_map(|(i, l)| {
            if i != k {
                return Some(l.to_string());
            }
            match (&v, l.split_once('=')) {
                (None, _) => None,
                (Some(v), Some((key, _))) => Some(format!("{key}= {v}")),
                (Some(v), None) => Some(v.clone()),
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn game(text: &str) {
    match MatrixGame::from_toml_str(text) {
        Ok(g) => {
            // A game that parses can be played.
            use qvec_core::Environment;
            let mut g = g;
            let n = g.spec().n_agents();
            let s = g.reset(0).unwrap();
            assert_eq!(s.len(), g.spec().state_dim);
            let joint = vec![0; n];
            g.step(&joint).unwrap();
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

fn config(text: &str) {
    match Config::from_toml_str(text) {
        Ok(c) => c.validate().unwrap(),
        Err(e) => assert!(e.to_string().starts_with("configuration: "), "{e}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "(?s).{0,300}") {
        config(&text);
        game(&text);
    }

    #[test]
    fn mutated_configs_never_panic(line in any::<usize>(), v in proptest::option::of(value())) {
        config(&mutate(&Config::default().to_toml_string(), line, v));
    }

    #[test]
    fn mutated_games_never_panic(line in any::<usize>(), v in proptest::option::of(value())) {
        game(&mutate(GAME, line, v));
    }

    #[test]
    fn overrides_never_panic(key in prop_oneof![Just("gamma".to_string()), Just("hidden".to_string()), Just("batch_size".to_string()), Just("step_order".to_string()), Just("operator".to_string()), "[a-z_]{0,12}"], v in value()) {
        let mut c = Config::default();
        match c.set_pair(&format!("{key}={v}")) {
            Ok(()) => c.validate().unwrap(),
            Err(e) => assert!(e.to_string().contains(&key) || e.to_string().contains("unknown key"), "{e}"),
        }
    }
}

#[test]
fn sizes_that_would_allocate_without_bound_are_refused() {
    for (kv, what) in [("hidden=[4294967295]", "hidden"), ("hidden=[8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8]", "hidden"), ("batch_size=4294967296", "batch_size")] {
        let mut c = Config::default();
        let e = c.set_pair(kv).unwrap_err().to_string();
        assert!(e.contains(what), "{kv}: {e}");
    }
}

#[test]
fn a_value_toml_cannot_hold_is_an_error_not_a_panic() {
    let mut c = Config { buffer_size: usize::MAX, ..Config::default() };
    assert!(c.set_pair("gamma=0.5").unwrap_err().to_string().contains("not representable in TOML"));
}
