//! Rendered episodes of the pot-lift scene, offscreen and headless.
//!
//! The frames come from [`qvec_scene::render::SceneRenderer`] (MuJoCo's offscreen renderer on
//! EGL, headless).
//!
//! A recorded episode is re-created exactly by re-simulating its applied joint actions from its
//! reset ([`crate::resim::replay_episode`]): the bag holds the arms' joints but not the pot's pose
//! or the fingers, and every re-simulated state is checked against the recorded one, so a frame
//! shows the recorded episode or the command fails naming the first divergence.

use crate::resim::{replay_episode, scene_of, states_by_episode, ResimReport, DEFAULT_REWARD_TOL, DEFAULT_STATE_TOL};
use anyhow::{anyhow, bail, Context, Result};
use image::{imageops, Rgb, RgbImage};
use qvec_bag::Bag;
use qvec_scene::{SceneConfig, PotLift};
use std::path::{Path, PathBuf};

pub use qvec_scene::render::{cameras, PixelBox, SceneRenderer};

/// What to render of a bag.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// The episode (default: the bag's first).
    pub episode: Option<u64>,
    pub cameras: Vec<String>,
    pub width: u32,
    pub height: u32,
    /// Every k-th control step becomes a frame (the last step always does).
    pub every: u64,
    /// Frames per second of the animation (the scene runs at 4 control steps per second).
    pub fps: f64,
    pub out: PathBuf,
    /// Write every frame as a PNG too (frames/CAMERA-STEP.png).
    pub png_frames: bool,
}

/// The files one camera's rendering wrote.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub camera: String,
    pub episode: u64,
    /// Control steps drawn, in order.
    pub steps: Vec<u64>,
    pub animation: PathBuf,
    pub sheet: PathBuf,
    pub first: PathBuf,
    pub last: PathBuf,
    pub frames_dir: Option<PathBuf>,
}

/// The scene's qpos after the reset and after each step of one recorded episode, re-simulated
/// and checked against the recording (see the module docs).
pub fn episode_qpos(bag: &Bag, episode: Option<u64>) -> Result<(SceneConfig, u64, Vec<(u64, Vec<f64>)>)> {
    let (cfg, seed) = scene_of(bag, None, None, None)?;
    let states = qvec_bag::summary::sim_states(bag)?;
    let by_ep = states_by_episode(&states);
    let e = match episode {
        Some(e) => e,
        None => *by_ep.keys().next().ok_or_else(|| anyhow!("{}: no SimState messages (not a run's bag?)", bag.path.display()))?,
    };
    let steps = by_ep.get(&e).ok_or_else(|| {
        anyhow!("--episode {e}: {} holds episodes {:?}", bag.path.display(), by_ep.keys().collect::<Vec<_>>())
    })?;
    let mut env = PotLift::new(cfg.clone(), seed).map_err(|x| anyhow!("{x}"))?;
    let mut rep = ResimReport::default();
    let mut out = Vec::new();
    replay_episode(&mut env, e, steps, DEFAULT_STATE_TOL, DEFAULT_REWARD_TOL, &mut rep, &mut |t, env| {
        out.push((t, env.data().qpos().to_vec()));
        Ok(())
    })?;
    if let Some(d) = rep.divergence {
        bail!("{}: the scene does not re-create the recorded episode ({d}); frames would not show it", bag.path.display());
    }
    Ok((cfg, e, out))
}

/// Renders one recorded episode from each camera: an animated GIF, a contact sheet of key
/// frames, the first and last frames, and with `png_frames` every frame.
pub fn render_bag(bag_path: &Path, o: &RenderOptions, progress: &crate::progress::Progress) -> Result<Vec<Rendered>> {
    if o.every == 0 {
        bail!("--every 0: expected a step stride of at least 1");
    }
    if !(o.fps.is_finite() && o.fps > 0.0 && o.fps <= 100.0) {
        bail!("--fps {}: expected a frame rate in (0, 100]", o.fps);
    }
    let bag = Bag::open(bag_path).with_context(|| format!("cannot read {}", bag_path.display()))?;
    let (cfg, episode, qpos) = episode_qpos(&bag, o.episode)?;
    render_episode(&cfg, episode, &qpos, o, progress)
}

/// [`render_bag`] for an episode already re-created ([`episode_qpos`]).
pub fn render_episode(cfg: &SceneConfig, episode: u64, qpos: &[(u64, Vec<f64>)], o: &RenderOptions, progress: &crate::progress::Progress) -> Result<Vec<Rendered>> {
    let last_step = qpos.last().map(|(t, _)| *t).unwrap_or(0);
    let drawn: Vec<&(u64, Vec<f64>)> = qpos.iter().filter(|(t, _)| t % o.every == 0 || *t == last_step).collect();
    std::fs::create_dir_all(&o.out).with_context(|| format!("cannot create {}", o.out.display()))?;
    let mut done = Vec::new();
    progress.set_length((drawn.len() * o.cameras.len()) as u64);
    for camera in &o.cameras {
        let mut r = SceneRenderer::new(cfg, camera, o.width, o.height)?;
        let frames_dir = o.png_frames.then(|| o.out.join("frames"));
        if let Some(d) = &frames_dir {
            std::fs::create_dir_all(d)?;
        }
        let mut images = Vec::with_capacity(drawn.len());
        for (t, q) in &drawn {
            let img = r.render(q)?;
            if let Some(d) = &frames_dir {
                img.save(d.join(format!("{camera}-{t:03}.png")))?;
            }
            images.push((*t, img));
            progress.inc(1);
        }
        let stem = format!("ep{episode}-{camera}");
        let animation = o.out.join(format!("{stem}.gif"));
        write_gif(&animation, &images, o.fps)?;
        let sheet = o.out.join(format!("{stem}-sheet.png"));
        contact_sheet(&images, 5)?.save(&sheet)?;
        let first = o.out.join(format!("{stem}-first.png"));
        let last = o.out.join(format!("{stem}-last.png"));
        images.first().unwrap().1.save(&first)?;
        images.last().unwrap().1.save(&last)?;
        done.push(Rendered { camera: camera.clone(), episode, steps: images.iter().map(|(t, _)| *t).collect(), animation, sheet, first, last, frames_dir });
    }
    Ok(done)
}

/// An animated GIF (browsers and Markdown pages show it), looping, `fps` frames per second.
pub fn write_gif(path: &Path, frames: &[(u64, RgbImage)], fps: f64) -> Result<()> {
    let (w, h) = frames.first().map(|(_, f)| f.dimensions()).ok_or_else(|| anyhow!("no frames to animate"))?;
    let file = std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let delay = (100.0 / fps).round().max(1.0) as u16; // hundredths of a second
    for (_, img) in frames {
        // Speed 10 of 30: NeuQuant's colour choice per frame, good for shaded scenes.
        let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, img.as_raw(), 10);
        frame.delay = delay;
        enc.write_frame(&frame)?;
    }
    Ok(())
}

/// Key frames side by side: the first, the last and evenly spaced ones between, `n` in all,
/// left to right in time, separated by a white gap.
pub fn contact_sheet(frames: &[(u64, RgbImage)], n: usize) -> Result<RgbImage> {
    let (w, h) = frames.first().map(|(_, f)| f.dimensions()).ok_or_else(|| anyhow!("no frames for a contact sheet"))?;
    let n = n.min(frames.len()).max(1);
    let picks: Vec<usize> = (0..n).map(|k| if n == 1 { 0 } else { k * (frames.len() - 1) / (n - 1) }).collect();
    let gap = 4;
    let mut sheet = RgbImage::from_pixel(n as u32 * w + (n as u32 - 1) * gap, h, Rgb([255, 255, 255]));
    for (k, &i) in picks.iter().enumerate() {
        imageops::overlay(&mut sheet, &frames[i].1, (k as u32 * (w + gap)) as i64, 0);
    }
    Ok(sheet)
}

/// Two images side by side with a white gap (the results page's first and last frames).
pub fn side_by_side(a: &RgbImage, b: &RgbImage) -> RgbImage {
    let gap = 4;
    let mut out = RgbImage::from_pixel(a.width() + gap + b.width(), a.height().max(b.height()), Rgb([255, 255, 255]));
    imageops::overlay(&mut out, a, 0, 0);
    imageops::overlay(&mut out, b, (a.width() + gap) as i64, 0);
    out
}
