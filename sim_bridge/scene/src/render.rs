//! An offscreen renderer of the pot-lift scene: a qpos in, an image out, headless.
//!
//! MuJoCo draws the scene through an OpenGL context that mujoco-rs opens on EGL; without a GPU,
//! Mesa's software EGL (Debian `libegl1 libegl-mesa0 libgl1-mesa-dri`, installed by
//! `launch_scripts/setup.sh`, with `EGL_PLATFORM=surfaceless`) renders on the CPU. The cameras
//! are the MJCF's (`front`, as the paper's Figures 2-3; `close`, on the pot and the grippers,
//! where a lift shows; `side`, which shows the tilt).

use crate::SceneConfig;
use anyhow::{anyhow, bail, Result};
use image::RgbImage;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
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
