//! The physics audit's fast version: 25 reset seeds of every policy kind, 10 with three arms
//! (constant lifts, random joint actions with the elbow, one arm then the other, alternation).
//! Fails on any
//! launch (a control step moving the pot more than 3 cm), drop (the pot leaving the table), lost
//! grasp, unconverged solver step or reset that is not a resting grasp. The full 1,000-seed audit
//! is `qvec audit --out docs/physics.md` (three arms: `qvec audit --arms 3 --out docs/physics.md`).

use qvec_scene::audit::{audit, Policy};
use qvec_scene::SceneConfig;

#[test]
fn twenty_five_seeds_of_every_policy_keep_the_pot_in_both_grippers() {
    let cfg = SceneConfig::preset("case1").unwrap();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let r = audit(&cfg, 25, &Policy::all(2), threads, &|_, _| {}).unwrap();
    assert_strict(&r);
}

/// Three arms, 10 reset seeds of each of the 16 policies (every order of the arms among them).
#[test]
fn ten_seeds_of_every_policy_keep_the_pot_in_three_grippers() {
    let cfg = SceneConfig::preset("tri_case1").unwrap();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let policies = Policy::all(3);
    assert_eq!(policies.len(), 16, "{:?}", policies.iter().map(|p| p.name()).collect::<Vec<_>>());
    let r = audit(&cfg, 10, &policies, threads, &|_, _| {}).unwrap();
    assert_strict(&r);
    for p in &r.policies {
        assert!(p.episodes.iter().all(|e| e.reset_grasped), "{}: a reset without every grasp", p.policy.name());
    }
}

fn assert_strict(r: &qvec_scene::audit::AuditReport) {
    println!("{}", r.markdown());
    let mut broken = r.violations();
    for p in &r.policies {
        // The fast version is stricter than the 1,000-seed targets: no lost grasp at all.
        if p.held_share() < 1.0 {
            broken.push(format!("{}: a grasp was lost (seeds {:?})", p.policy.name(), p.failing_seeds(5)));
        }
        if p.solver_capped() > 0 {
            broken.push(format!("{}: {} physics steps stopped at a solver cap", p.policy.name(), p.solver_capped()));
        }
    }
    assert!(broken.is_empty(), "physics audit failed:\n{}\n{}", broken.join("\n"), r.markdown());
}

#[test]
fn audit_catches_a_scene_that_throws_the_pot() {
    // The line-search cap this scene used to have (ls_iterations = 10): the audit must see the
    // launches it caused. A copy of the scene with only that option changed.
    let dir = tempfile::tempdir().unwrap();
    let assets = qvec_scene::root::repo_file("assets").unwrap();
    for f in ["two_arm_lift.xml", "ur5e_2f85.xml"] {
        let text = std::fs::read_to_string(assets.join(f)).unwrap();
        let text = text.replace(r#"iterations="100" ls_iterations="50""#, r#"iterations="30" ls_iterations="10""#);
        std::fs::write(dir.path().join(f), text).unwrap();
    }
    let scene = dir.path().join("two_arm_lift.xml");
    assert!(std::fs::read_to_string(&scene).unwrap().contains(r#"ls_iterations="10""#), "the scene's solver option moved; update this test");
    let cfg = SceneConfig { model_path: Some(scene), ..SceneConfig::preset("case1").unwrap() };
    let both = [Policy::Constant { lifts: vec![true, true] }];
    let r = audit(&cfg, 20, &both, 2, &|_, _| {}).unwrap();
    assert!(r.policies[0].solver_capped() > 0, "capped solver not detected:\n{}", r.markdown());
    let v = r.violations();
    assert!(v.iter().any(|l| l.contains("in one control step")), "no launch reported: {v:?}\n{}", r.markdown());
    assert!(v.iter().any(|l| l.contains("grasps held")), "no lost grasp reported: {v:?}");
}
