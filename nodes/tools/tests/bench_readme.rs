//! The README's benchmark figures are those of the committed docs/bench/nodes.json and
//! docs/bench/arms_scaling.json, as `launch_scripts/bench_readme.py` writes them: a benchmark
//! rerun without the README, or a figure typed in by hand, fails here.

#[test]
fn the_readme_shows_the_committed_benchmark_figures() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out = std::process::Command::new("python3")
        .arg(format!("{root}/launch_scripts/bench_readme.py"))
        .arg("--check")
        .output()
        .expect("python3 launch_scripts/bench_readme.py");
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}
