//! The reproduction's plan, store and report, on results made up here.

use super::agreement_tables::pool_lifts;
use super::plan::{json_diff, numerics_diff, outdated, queue_runs, train_args, Queued, Stale};
use super::report::{wilson, Outdated};
use super::store::{read_result, write_result, Layout, RunResult};
use super::ReproduceArgs;
use crate::agreement::Agreement;
use clap::Parser;

fn args(extra: &[&str]) -> ReproduceArgs {
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: ReproduceArgs,
    }
    Cli::parse_from(std::iter::once("reproduce").chain(extra.iter().copied())).a
}

/// A fingerprint for these tests (none is computed: only the comparison is under test).
fn fp(c: char) -> String {
    c.to_string().repeat(64)
}

/// A committed result, its evaluation bag replaced by one in `dir` whose manifest holds the
/// settings its cell has now (the repository's nodes/config/arms.toml and scene presets).
fn current_result(l: &Layout, dir: &std::path::Path) -> RunResult {
    current_result_and_manifest(l, dir).0
}

/// [`current_result`] and the manifest its bag holds.
fn current_result_and_manifest(l: &Layout, dir: &std::path::Path) -> (RunResult, crate::manifest::RunManifest) {
    let mut r = read_result(&l.root.join("docs/results/runs/repro-case1-maximin-s0-e150.json")).unwrap();
    let mut m = crate::manifest::RunManifest::of_bag(&qvec_bag::Bag::open(&l.source(&r)).unwrap()).unwrap().unwrap();
    let net = crate::run::NetArgs { dds: Default::default(), peer_timeout_ms: super::plan::PEER_TIMEOUT_MS };
    (m.sim, _, m.config, _) = crate::run::sim_and_config(&train_args(l, &args(&[]), r.cell().parse::<crate::experiment::Cell>().unwrap(), r.seed, net), &l.root).unwrap();
    let bag = dir.join(format!("{}-eval.mcap", r.name));
    let mut w = qvec_bag::BagWriter::create(&bag, &Default::default()).unwrap();
    w.write_metadata(qvec_bag::RUN_METADATA, [(crate::manifest::BAG_KEY.to_string(), m.to_toml())].into()).unwrap();
    w.finish().unwrap();
    r.source = bag.display().to_string();
    (r, m)
}

/// Removes run folders under the repository's runs/ when dropped.
struct RunDirs(Vec<std::path::PathBuf>);
impl Drop for RunDirs {
    fn drop(&mut self) {
        self.0.iter().for_each(|d| drop(std::fs::remove_dir_all(d)));
    }
}

/// Results in `out`, runs and bags the repository's (the committed evaluation bags).
fn layout(out: &std::path::Path, tag: &str) -> Layout {
    let root = crate::launch::repo_root().unwrap();
    Layout { base: root.clone(), root, out: out.to_path_buf(), tag: tag.into(), episodes: 150 }
}

#[test]
fn seeds_are_a_range_or_a_list_and_a_single_number_is_refused() {
    use super::plan::{parse_seeds, spell_seeds};
    assert_eq!(parse_seeds("0-13").unwrap(), (0..14).collect::<Vec<u64>>());
    assert_eq!(parse_seeds("14-14").unwrap(), [14]);
    assert_eq!(parse_seeds("0, 4,7").unwrap(), [0, 4, 7]);
    let e = parse_seeds("14").unwrap_err().to_string();
    assert!(e.contains("--seeds 14: a single number is refused") && e.contains("--seeds 0-13 for the 14 seeds 0 to 13") && e.contains("--seeds 14-14 for seed 14 alone"), "{e}");
    let e = parse_seeds("0").unwrap_err().to_string();
    assert!(e.contains("write --seeds 0-0 for seed 0 alone"), "{e}");
    for (bad, says) in [("5-2", "the range is empty"), ("1,1", "seed 1 is listed twice"), ("a-b", "expected a range A-B"), ("1,x", "expected a range A-B")] {
        let e = parse_seeds(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
    assert_eq!((spell_seeds(&[0, 1, 2]), spell_seeds(&[3]), spell_seeds(&[0, 4, 7])), ("0-2".into(), "3".into(), "0,4,7".into()));
}

#[test]
fn a_result_of_other_numerics_or_of_none_is_outdated() {
    assert_eq!(numerics_diff(Some(&fp('a')), &fp('a')), None);
    assert_eq!(numerics_diff(None, &fp('b')).as_deref(), Some("numerics fingerprint: none -> bbbbbbbbbbbb"));
    assert_eq!(numerics_diff(Some(&fp('a')), &fp('b')).as_deref(), Some("numerics fingerprint: aaaaaaaaaaaa -> bbbbbbbbbbbb"));
}

#[test]
fn outdated_compares_the_numerics_and_the_settings() {
    let dir = tempfile::tempdir().unwrap();
    let l = layout(dir.path(), "repro");
    let r = current_result(&l, dir.path());
    let cell = r.cell().parse::<crate::experiment::Cell>().unwrap();
    let (a, other) = (args(&[]), args(&["--set", "gamma=0.6"]));
    let made = |fingerprint: Option<String>| RunResult { fingerprint, ..r.clone() };
    let now = fp('c');
    assert!(outdated(&l, &a, cell, &made(Some(now.clone())), &now).unwrap().is_current());
    let s = outdated(&l, &a, cell, &made(None), &now).unwrap();
    assert_eq!(s, Stale { numerics: Some("numerics fingerprint: none -> cccccccccccc".into()), settings: vec![] });
    assert_eq!(s.made(), "by other numerics");
    let s = outdated(&l, &a, cell, &made(Some(fp('d'))), &now).unwrap();
    assert_eq!(s.reasons(), ["numerics fingerprint: dddddddddddd -> cccccccccccc"]);
    // Settings changes stay outdated as they were, alone or beside the numerics.
    let s = outdated(&l, &other, cell, &made(Some(now.clone())), &now).unwrap();
    assert_eq!((s.numerics.as_deref(), s.settings.as_slice(), s.made()), (None, &["config.gamma: 0.5 -> 0.6".to_string()][..], "with other settings"));
    let s = outdated(&l, &other, cell, &made(None), &now).unwrap();
    assert_eq!(s.reasons().len(), 2, "{s:?}");
    assert_eq!(s.made(), "by other numerics and with other settings");
    // Without its bag the settings cannot be told: an error, unless the numerics already
    // make it outdated.
    let lost = RunResult { source: dir.path().join("gone.mcap").display().to_string(), ..made(Some(now.clone())) };
    assert!(outdated(&l, &a, cell, &lost, &now).is_err());
    let lost = RunResult { fingerprint: None, ..lost };
    assert_eq!(outdated(&l, &a, cell, &lost, &now).unwrap().reasons(), ["numerics fingerprint: none -> cccccccccccc"]);
}

#[test]
fn the_page_counts_the_outdated_and_reproduce_runs_them_again() {
    let dir = tempfile::tempdir().unwrap();
    // A tag of its own: queue_runs removes the run folders and training bags of what it reruns.
    let tag = format!("fptest{}", std::process::id());
    let l = layout(dir.path(), &tag);
    std::fs::create_dir_all(dir.path().join("results/runs")).unwrap();
    let (r, m) = current_result_and_manifest(&l, dir.path());
    let cell = r.cell().parse::<crate::experiment::Cell>().unwrap();
    let now = fp('c');
    // Seed 0 current, seed 1 made before fingerprints; seeds 2 and 3 stopped, 2 started by
    // other numerics, 3 by this build's.
    for (seed, fingerprint) in [(0, Some(now.clone())), (1, None)] {
        write_result(&l, cell, seed, &RunResult { seed, name: l.name(r.cell(), seed), fingerprint, ..r.clone() }).unwrap();
    }
    let stopped = RunDirs([2, 3].map(|s| l.run_dir(&l.name(r.cell(), s))).to_vec());
    for (d, fingerprint) in stopped.0.iter().zip([fp('d'), now.clone()]) {
        std::fs::create_dir_all(d).unwrap();
        crate::manifest::RunManifest { fingerprint: Some(fingerprint), ..m.clone() }.write(&d.join(crate::manifest::FILE)).unwrap();
    }
    let a = args(&[]);
    let queued = queue_runs(&l, &a, &[cell], &[0, 1, 2, 3], &now).unwrap();
    assert_eq!(queued, Queued { runs: [(cell, 1), (cell, 2), (cell, 3)].into(), done_before: 1, outdated: 1 });
    assert_eq!(stopped.0.iter().map(|d| d.exists()).collect::<Vec<_>>(), [false, true], "only the run of other numerics starts afresh");
    let results = super::load_results(&l).unwrap();
    let old = Outdated::of(&l, &a, &results, &now);
    assert_eq!(old.0.keys().collect::<Vec<_>>(), [&l.name(r.cell(), 1)]);
    assert_eq!(old.summary(results.len()), "1 of 2 results are outdated (1 made by other numerics)");
    let old = Outdated::of(&l, &args(&["--set", "gamma=0.6"]), &results, &now);
    assert_eq!(old.summary(results.len()), "2 of 2 results are outdated (1 made by other numerics)");
}

#[test]
fn lift_agreement_pools_only_where_every_run_has_it() {
    let run = |states: usize, lift: Option<usize>| Agreement {
        states,
        lift_matched: lift.map(|k| [("maximin".to_string(), k)].into_iter().collect()),
        ..Default::default()
    };
    let (a, b, old) = (run(100, Some(40)), run(300, Some(30)), run(200, None));
    assert_eq!(pool_lifts(&[&a, &b], "maximin"), Some((70, 400)));
    // An operator without a count matched in none of the states.
    assert_eq!(pool_lifts(&[&a, &b], "nash"), Some((0, 400)));
    assert_eq!(pool_lifts(&[&a, &old], "maximin"), None, "a run without lift counts leaves the cell without a pooled share");
    assert_eq!(pool_lifts(&[], "maximin"), None);
}

#[test]
fn json_diff_names_every_differing_leaf() {
    let old = serde_json::json!({"scene": {"arms": 3, "costs": [0, -5], "friction": 1.0}, "gamma": 0.5});
    let new = serde_json::json!({"scene": {"arms": 3, "costs": [0, -4], "grip_force": 45.0}, "gamma": 0.5});
    let mut d = Vec::new();
    json_diff("sim", Some(&old), Some(&new), &mut d);
    assert_eq!(d, ["sim.scene.costs: [0,-5] -> [0,-4]", "sim.scene.friction: 1.0 -> unset", "sim.scene.grip_force: unset -> 45.0"]);
    d.clear();
    json_diff("sim", Some(&old), Some(&old), &mut d);
    assert!(d.is_empty(), "{d:?}");
}

#[test]
fn wilson_intervals_match_the_formula() {
    // Reference values of the 95 % Wilson score interval (z = 1.96).
    for (k, n, lo, hi) in [(6, 6, 0.610, 1.0), (5, 6, 0.436, 0.970), (0, 6, 0.0, 0.390), (10, 10, 0.722, 1.0), (7, 10, 0.397, 0.892)] {
        let (l, h) = wilson(k, n);
        assert!((l - lo).abs() < 0.002 && (h - hi).abs() < 0.002, "{k}/{n}: {l:.3}-{h:.3}, expected {lo}-{hi}");
    }
    assert_eq!(wilson(0, 0), (0.0, 1.0));
}

#[test]
fn only_another_out_than_docs_is_a_sandbox() {
    let root = crate::launch::repo_root().unwrap();
    let layout = |out: &str| super::store::Layout::new(&args(&["--out", out]), &root);
    for default in ["docs", "./docs", root.join("docs").to_str().unwrap()] {
        assert_eq!(layout(default).base, root, "--out {default}");
    }
    let scratch = layout("/tmp/qvec-scratch");
    assert_eq!((scratch.base.as_path(), scratch.runs(), scratch.bags()), (std::path::Path::new("/tmp/qvec-scratch"), "/tmp/qvec-scratch/runs".into(), "/tmp/qvec-scratch/bags".into()));
}
