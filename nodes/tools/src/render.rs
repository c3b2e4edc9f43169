//! Rendered episodes of the pot-lift scene, offscreen and headless.
//!
//! MuJoCo draws the scene through an OpenGL context that mujoco-rs opens on EGL; without a GPU,
//! Mesa's software EGL (Debian `libegl1 libegl-mesa0 libgl1-mesa-dri`, installed by
//! `launch_scripts/setup.sh`, with `EGL_PLATFORM=surfaceless`) renders on the CPU. The cameras
//! are the MJCF's (`front`, as the paper's Figures 2-3; `close`, on the pot and the grippers,
//! where a lift shows; `side`, which shows the tilt).
//!
//! A recorded episode is re-created exactly by re-simulating its applied joint actions from its
//! reset ([`crate::resim::replay_episode`]): the bag holds the arms' joints but not the pot's pose
//! or the fingers, and every re-simulated state is checked against the recorded one, so a frame
//! shows the recorded episode or the command fails naming the first divergence.

use crate::resim::{replay_episode, scene_of, states_by_episode, ResimReport, DEFAULT_REWARD_TOL, DEFAULT_STATE_TOL};
use anyhow::{anyhow, bail, Context, Result};
use image::{imageops, Rgb, RgbImage};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use qvec_bag::Bag;
use qvec_scene::{SceneConfig, PotLift};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The cameras of a scene of `arms` arms: `assets/two_arm_lift.xml`'s, or the generated
/// scenes' ([`qvec_scene::mjcf`]: `top` looks straight down on every arm).
pub fn cameras(arms: usize) -> &'static [&'static str] {
    if arms == 2 { &["front", "close", "side"] } else { &["front", "close", "top", "side"] }
}

/// Pixel box (x0, y0, x1, y1), inclusive, clipped to the image.
pub type PixelBox = (u32, u32, u32, u32);

/// An offscreen renderer of the scene's MJCF at a camera: give it a qpos (the scene's), get an image.
pub struct SceneRenderer {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    renderer: MjRenderer,
    camera: usize,
    width: u32,
    height: u32,
}

impl SceneRenderer {
    pub fn new(cfg: &SceneConfig, camera: &str, width: u32, height: u32) -> Result<Self> {
        // Mesa's EGL picks its platform from this; surfaceless needs no display server.
        if std::env::var_os("EGL_PLATFORM").is_none() && std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
            std::env::set_var("EGL_PLATFORM", "surfaceless");
        }
        let path = cfg.model_path()?;
        let model = Arc::new(MjModel::from_xml(&path).map_err(|e| anyhow!("cannot load scene {}: {e}", path.display()))?);
        let camera_id = model.name_to_id(MjtObjBase::mjOBJ_CAMERA, camera).ok_or_else(|| {
            anyhow!("--camera {camera:?}: the scene {} has no such camera; expected one of {}", path.display(), cameras(cfg.arms).join(", "))
        })?;
        let (max_w, max_h) = (model.vis().global.offwidth as u32, model.vis().global.offheight as u32);
        if width == 0 || height == 0 || width > max_w || height > max_h {
            bail!("image size {width}x{height}: expected 1x1 to {max_w}x{max_h} (the MJCF's offscreen buffer, <visual><global offwidth offheight>)");
        }
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .camera(MjvCamera::new_fixed(camera_id))
            .build(&model)
            .map_err(|e| {
                anyhow!(
                    "cannot open an offscreen OpenGL context ({e:?}); rendering needs EGL: on Debian the packages libegl1, \
                     libegl-mesa0 and libgl1-mesa-dri (launch_scripts/setup.sh installs them), and EGL_PLATFORM=surfaceless without a display"
                )
            })?;
        let data = MjData::new(Arc::clone(&model));
        Ok(Self { model, data, renderer, camera: camera_id, width, height })
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Poses the scene at `qpos` (positions only: the image needs no velocities) and draws it.
    pub fn render(&mut self, qpos: &[f64]) -> Result<RgbImage> {
        self.pose(qpos)?;
        self.renderer.sync_data(&mut self.data).map_err(|e| anyhow!("render: {e:?}"))?;
        self.renderer.render().map_err(|e| anyhow!("render: {e:?}"))?;
        let rgb = self.renderer.rgb_flat().ok_or_else(|| anyhow!("render: RGB output disabled"))?;
        RgbImage::from_raw(self.width, self.height, rgb.to_vec()).ok_or_else(|| anyhow!("render: {} bytes for {}x{}", rgb.len(), self.width, self.height))
    }

    fn pose(&mut self, qpos: &[f64]) -> Result<()> {
        let nq = self.data.qpos().len();
        if qpos.len() != nq {
            bail!("render: qpos has {} values, the scene {nq}", qpos.len());
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.forward();
        Ok(())
    }

    /// Hides (`true`) or shows again the visible geoms of `body` and every body below it, for
    /// background images: the frame without them.
    pub fn set_hidden(&mut self, body: &str, hidden: bool) -> Result<()> {
        let geoms = self.subtree_geoms(body)?;
        // The data holds the model; rebuild both with the changed colours.
        let mut m: MjModel = (*self.model).clone();
        for g in geoms {
            m.geom_rgba_mut()[g][3] = if hidden { 0.0 } else { 1.0 };
            // A material's colour wins over geom_rgba; unset it while hidden.
            if hidden {
                unsafe { m.geom_matid_mut()[g] = -1 };
            }
        }
        let qpos = self.data.qpos().to_vec();
        self.model = Arc::new(m);
        self.data = MjData::new(Arc::clone(&self.model));
        self.pose(&qpos)
    }

    fn body_id(&self, body: &str) -> Result<usize> {
        self.model.name_to_id(MjtObjBase::mjOBJ_BODY, body).ok_or_else(|| anyhow!("the scene has no body {body:?}"))
    }

    /// Geoms of `body`'s subtree that the default visual options draw (groups 0-2).
    fn subtree_geoms(&self, body: &str) -> Result<Vec<usize>> {
        let root = self.body_id(body)?;
        let parent = self.model.body_parentid();
        let below = |mut b: usize| loop {
            if b == root {
                return true;
            }
            if b == 0 {
                return false;
            }
            b = parent[b] as usize;
        };
        Ok((0..self.model.geom_bodyid().len())
            .filter(|&g| below(self.model.geom_bodyid()[g] as usize) && self.model.geom_group()[g] <= 2)
            .collect())
    }

    /// The pixel box of `body`'s subtree at `qpos`: its drawn geoms' bounding boxes projected
    /// through the camera (MuJoCo's: looking along -z, y up, vertical field of view `cam_fovy`).
    pub fn project_body(&mut self, qpos: &[f64], body: &str) -> Result<Option<PixelBox>> {
        self.pose(qpos)?;
        let geoms = self.subtree_geoms(body)?;
        let c = self.camera;
        let cam_pos = self.data.cam_xpos()[c];
        let r = self.data.cam_xmat()[c];
        let f = (self.height as f64 / 2.0) / (self.model.cam_fovy()[c].to_radians() / 2.0).tan();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for g in geoms {
            let [cx, cy, cz, hx, hy, hz] = self.model.geom_aabb()[g];
            let (gp, gm) = (self.data.geom_xpos()[g], self.data.geom_xmat()[g]);
            for corner in 0..8 {
                let l = [
                    cx + if corner & 1 == 0 { -hx } else { hx },
                    cy + if corner & 2 == 0 { -hy } else { hy },
                    cz + if corner & 4 == 0 { -hz } else { hz },
                ];
                let w: Vec<f64> = (0..3).map(|i| gp[i] + gm[3 * i] * l[0] + gm[3 * i + 1] * l[1] + gm[3 * i + 2] * l[2] - cam_pos[i]).collect();
                // Camera frame: the columns of cam_xmat are its x, y, z axes in the world.
                let (xc, yc, zc) = (
                    r[0] * w[0] + r[3] * w[1] + r[6] * w[2],
                    r[1] * w[0] + r[4] * w[1] + r[7] * w[2],
                    r[2] * w[0] + r[5] * w[1] + r[8] * w[2],
                );
                if zc >= -1e-6 {
                    continue; // behind the camera
                }
                let u = self.width as f64 / 2.0 + f * xc / -zc;
                let v = self.height as f64 / 2.0 - f * yc / -zc;
                x0 = x0.min(u);
                x1 = x1.max(u);
                y0 = y0.min(v);
                y1 = y1.max(v);
            }
        }
        let clip = |v: f64, max: u32| v.clamp(0.0, (max - 1) as f64) as u32;
        if !x0.is_finite() || x1 < 0.0 || y1 < 0.0 || x0 >= self.width as f64 || y0 >= self.height as f64 {
            return Ok(None);
        }
        Ok(Some((clip(x0, self.width), clip(y0, self.height), clip(x1, self.width), clip(y1, self.height))))
    }
}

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
