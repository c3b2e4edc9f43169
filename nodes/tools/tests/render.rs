//! Headless rendering of a recorded evaluation episode. Runs on the CPU through
//! Mesa's software EGL, which `launch_scripts/setup.sh` installs; it never skips.
//!
//! The episode: the committed evaluation bag of case1-maximin seed 0, whose first episode lifts
//! the pot with both arms ("both", 8 cm). Checks, from the front camera:
//! - the frame is not blank, and the pot and each arm are in it: inside the box their drawn
//!   geoms project to, the frame differs from the same frame drawn without them (the background
//!   there), by much more than it does elsewhere;
//! - the first and last frames differ where the pot moved, and the pot's box moved up.

use image::RgbImage;
use qvec_tools::render::{episode_qpos, PixelBox, SceneRenderer};
use std::path::Path;

const BAG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../bags/repro-case1-maximin-s0-e150-eval.mcap");

/// Mean absolute difference per channel (0-255) of two images inside `b` and outside it.
fn diff_in_out(a: &RgbImage, c: &RgbImage, b: PixelBox) -> (f64, f64) {
    let (mut si, mut ni, mut so, mut no) = (0.0, 0u64, 0.0, 0u64);
    for (x, y, p) in a.enumerate_pixels() {
        let q = c.get_pixel(x, y);
        let d: f64 = (0..3).map(|k| (p[k] as f64 - q[k] as f64).abs()).sum::<f64>() / 3.0;
        if x >= b.0 && x <= b.2 && y >= b.1 && y <= b.3 {
            si += d;
            ni += 1;
        } else {
            so += d;
            no += 1;
        }
    }
    (si / ni.max(1) as f64, so / no.max(1) as f64)
}

fn std_dev(img: &RgbImage) -> f64 {
    let v: Vec<f64> = img.pixels().map(|p| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0).collect();
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn a_recorded_episode_renders_with_the_pot_and_both_arms_visible() {
    let bag = qvec_bag::Bag::open(Path::new(BAG)).expect("the committed evaluation bag");
    let (cfg, episode, qpos) = episode_qpos(&bag, None).expect("re-simulated exactly");
    assert_eq!(episode, 0);
    assert_eq!(qpos.len(), 101, "reset + 100 steps");
    let (first, last) = (&qpos[0].1, &qpos[qpos.len() - 1].1);
    let mut r = SceneRenderer::new(&cfg, "front", 240, 180).expect("offscreen rendering (EGL) works here");

    let frame = r.render(first).unwrap();
    assert!(std_dev(&frame) > 20.0, "the first frame is (nearly) blank: grey-level std dev {:.1}", std_dev(&frame));
    for body in ["pot", "left_mount", "right_mount"] {
        let b = r.project_body(first, body).unwrap().unwrap_or_else(|| panic!("{body} projects outside the image"));
        let area = (b.2 - b.0 + 1) * (b.3 - b.1 + 1);
        assert!(area >= 50, "{body}'s box {b:?} is too small to check");
        r.set_hidden(body, true).unwrap();
        let without = r.render(first).unwrap();
        r.set_hidden(body, false).unwrap();
        let (inside, outside) = diff_in_out(&frame, &without, b);
        eprintln!("{body}: box {b:?}, mean |frame - background| inside {inside:.1}, outside {outside:.2}");
        assert!(inside > 8.0 && inside > 5.0 * outside, "{body} is not visible in its box {b:?}: difference inside {inside:.1}, outside {outside:.2}");
    }

    // The pot rose ~8 cm: its box moved up, and the frames differ there.
    let b0 = r.project_body(first, "pot").unwrap().unwrap();
    let b1 = r.project_body(last, "pot").unwrap().unwrap();
    assert!(b1.1 + 3 <= b0.1, "the pot's box did not move up: first {b0:?}, last {b1:?}");
    let end = r.render(last).unwrap();
    let union = (b0.0.min(b1.0), b0.1.min(b1.1), b0.2.max(b1.2), b0.3.max(b1.3));
    let (inside, outside) = diff_in_out(&frame, &end, union);
    eprintln!("first vs last: pot boxes {b0:?} -> {b1:?}; mean difference inside {inside:.1}, outside {outside:.2}");
    assert!(inside > 8.0 && inside > 2.0 * outside, "first and last frames do not differ where the pot moved: inside {inside:.1}, outside {outside:.2}");
}

#[test]
fn bad_render_requests_are_clear_errors() {
    let cfg = qvec_scene::SceneConfig::default();
    let e = SceneRenderer::new(&cfg, "top", 64, 48).err().expect("unknown camera").to_string();
    assert!(e.contains("\"top\"") && e.contains("front"), "{e}");
    let e = SceneRenderer::new(&cfg, "front", 5000, 48).err().expect("too large").to_string();
    assert!(e.contains("5000x48") && e.contains("offwidth"), "{e}");
    let bag = qvec_bag::Bag::open(Path::new(BAG)).unwrap();
    let e = episode_qpos(&bag, Some(99)).err().expect("no such episode").to_string();
    assert!(e.contains("--episode 99") && e.contains("[0, 1, 2, 3, 4]"), "{e}");
}
