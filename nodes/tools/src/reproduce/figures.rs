//! The results page's figures of one cell: an evaluation episode rendered from its bag, and the
//! course of the evaluation episodes.

use super::store::{Layout, RunResult};
use anyhow::{anyhow, Result};
use std::path::PathBuf;

/// OUT/results.md from the per-run results: the summary table, per-cell tables and return
/// plots, the hyper-parameters, the scene, wall time and machine, the command.
/// The files of one cell's figures on the results page.
pub(crate) struct EpisodeFigures {
    pub(crate) episode: u64,
    pub(crate) episodes: usize,
    pub(crate) frames: PathBuf,
    pub(crate) animation: PathBuf,
    pub(crate) sheet: PathBuf,
    /// The wide view's last frame (the `front` camera: the arms whole).
    pub(crate) wide_last: PathBuf,
    pub(crate) side_last: PathBuf,
    /// The camera of `side_last`.
    pub(crate) view: &'static str,
    pub(crate) course: PathBuf,
}

/// The camera of the results page's frames and animations: the pot and the grippers, where a
/// lift shows at a glance (the MJCF's `close`).
pub(crate) const PAGE_CAMERA: &str = "close";

/// Renders the first evaluation episode of run `r` (close camera: animation, key frames, first
/// and last frame side by side; the front and the side camera: last frame) and plots the course
/// of its evaluation episodes, into OUT/results/frames/TAG-CELL/.
pub(crate) fn episode_figures(l: &Layout, cell: &str, r: &RunResult) -> Result<EpisodeFigures> {
    let bag = qvec_bag::Bag::open(&l.source(r))?;
    let dir = l.out.join("results/frames").join(format!("{}-{cell}", l.tag));
    let o = crate::render::RenderOptions {
        episode: None,
        cameras: vec![PAGE_CAMERA.into()],
        width: 320,
        height: 240,
        every: 2,
        fps: 4.0,
        out: dir.clone(),
        png_frames: false,
    };
    // One re-simulation serves the close camera's frames and the other views' last frames.
    let (cfg, episode, qpos) = crate::render::episode_qpos(&bag, None)?;
    let front = crate::render::render_episode(&cfg, episode, &qpos, &o, &crate::progress::Progress::hidden())?.remove(0);
    let frames = dir.join(format!("ep{episode}-{PAGE_CAMERA}-first-last.png"));
    crate::render::side_by_side(&image::open(&front.first)?.to_rgb8(), &image::open(&front.last)?.to_rgb8()).save(&frames)?;
    // The last frame from a second camera: the side for two arms, from above for more (where
    // the side camera hides an arm behind the pot).
    let view = if cfg.arms > 2 { "top" } else { "side" };
    let side_last = dir.join(format!("ep{episode}-{view}-last.png"));
    let last = &qpos.last().ok_or_else(|| anyhow!("{}: an empty episode", r.source))?.1;
    crate::render::SceneRenderer::new(&cfg, view, o.width, o.height)?.render(last)?.save(&side_last)?;
    let wide_last = dir.join(format!("ep{episode}-front-last.png"));
    crate::render::SceneRenderer::new(&cfg, "front", o.width, o.height)?.render(last)?.save(&wide_last)?;
    let courses = crate::plot::courses_of_bag(&bag)?;
    let course = dir.join("episodes.png");
    crate::plot::plot_episodes(&courses, &format!("{cell} seed {}: {} evaluation episodes", r.seed, courses.len()), &course, (800, 600))?;
    Ok(EpisodeFigures {
        episode: front.episode,
        episodes: courses.len(),
        frames,
        animation: front.animation,
        sheet: front.sheet,
        wide_last,
        side_last,
        view,
        course,
    })
}
