//! The behaviour classes on the physics: scripted three-arm episodes (an arm lifts for a span of
//! control steps, else holds) land in the class their script names, so the thresholds that were
//! set on two arms also read three.

use qvec_core::env::Environment;
use qvec_scene::behaviour::{classify, Series, Thresholds};
use qvec_scene::{PotLift, SceneConfig, LIFT};

/// Plays one episode of `SceneConfig::for_arms(3)` in which arm i lifts during `spans[i]`
/// (control steps `start..end`; None: it holds) and returns its class code.
fn scripted(spans: &[Option<(usize, usize)>], seed: u64) -> String {
    let mut env = PotLift::new(SceneConfig::for_arms(spans.len()), seed).unwrap();
    let names = env.spec().diagnostics.clone();
    env.reset(0).unwrap();
    let mut s = Series::default();
    s.push_diagnostics(&names, &env.diagnostics()).unwrap();
    for t in 0.. {
        let a: Vec<usize> = spans.iter().map(|sp| if sp.is_some_and(|(b, e)| (b..e).contains(&t)) { LIFT } else { 0 }).collect();
        let r = env.step(&a).unwrap();
        s.push_diagnostics(&names, &r.diagnostics).unwrap();
        if r.done() {
            break;
        }
    }
    let c = classify(&s, &Thresholds::default());
    assert!(c.dropped.is_none(), "{spans:?}: dropped: {c:?}");
    c.behaviour.code()
}

#[test]
fn scripted_three_arm_episodes_land_in_their_classes() {
    // 28 steps of lifting take an arm to its 0.35 rad soft limit.
    let cases: [(&[Option<(usize, usize)>], &str); 5] = [
        (&[None, None, None], "no_arm"),
        (&[None, Some((0, 100)), None], "arm1"),
        (&[Some((0, 100)), Some((0, 100)), Some((0, 100))], "all"),
        (&[Some((0, 100)), Some((2, 100)), None], "arm0+arm1"),
        (&[Some((0, 100)), None, Some((40, 100))], "arm0_then_arm2"),
    ];
    for (k, (spans, expect)) in cases.iter().enumerate() {
        assert_eq!(scripted(spans, k as u64), *expect, "{spans:?}");
    }
}
