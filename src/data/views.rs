//! Camera placement for datasets and the per-view files they write: RGBA images, depth and
//! instance masks, each written atomically so an interrupted job resumes view by view.

use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::groundtruth::{GtImage, GtScene};
use crate::camera::{Camera, Frame, Intrinsics, Transforms};
use crate::error::{Error, Result};
use crate::pose::Pose;
use crate::render::image::{depth_to_mm, save_gray8, save_gray16, save_rgba8};
use crate::rng::Rng;

/// How the views of an object or scene are taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewConfig {
    /// Views to take.
    pub views: usize,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal field of view, radians.
    pub fov_x: f32,
    /// Distance of every camera from the target, metres.
    pub radius: f32,
    /// Antialiasing samples per pixel.
    pub spp: u32,
    /// Only views from above the target's horizontal plane (falling scenes); otherwise the
    /// whole sphere.
    pub hemisphere: bool,
    /// Minimum elevation above the horizon for hemisphere views, radians.
    #[serde(default)]
    pub min_elevation: f32,
}

impl Default for ViewConfig {
    /// The paper's centred-object setting at the project's default resolution.
    fn default() -> Self {
        ViewConfig {
            views: 400,
            width: 128,
            height: 128,
            fov_x: 0.6911,
            radius: 1.0,
            spp: 4,
            hemisphere: false,
            min_elevation: 0.0,
        }
    }
}

/// Most views per object a dataset job renders: 250 times the default, far past what a
/// dataset needs, and small enough that the camera list stays a few megabytes.
pub const MAX_VIEWS: usize = 100_000;

impl ViewConfig {
    /// Check the settings: 1 to [`MAX_VIEWS`] views, 1 to `MAX_SPP` samples per pixel, a positive
    /// radius, and an image size and field of view [`Intrinsics::from_fov_x`] accepts.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.views == 0 || self.spp == 0 {
            return Err(Error::invalid(
                "views",
                "views, image size and spp must be at least 1",
            ));
        }
        if self.views > MAX_VIEWS {
            return Err(Error::invalid(
                "--views",
                format!("at most {MAX_VIEWS}, got {}", self.views),
            ));
        }
        if self.spp > crate::data::groundtruth::MAX_SPP {
            return Err(Error::invalid(
                "--spp",
                format!(
                    "at most {}, got {}",
                    crate::data::groundtruth::MAX_SPP,
                    self.spp
                ),
            ));
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(Error::invalid(
                "radius",
                format!("must be positive, got {}", self.radius),
            ));
        }
        Intrinsics::from_fov_x(self.width, self.height, self.fov_x)?;
        Ok(())
    }

    /// Cameras uniformly distributed on the sphere (or hemisphere) around `target`, looking at
    /// it, deterministic for `seed`.
    pub fn cameras(&self, target: Vec3, seed: u64) -> Result<Vec<Camera>> {
        let k = Intrinsics::from_fov_x(self.width, self.height, self.fov_x)?;
        let mut rng = Rng::new(seed);
        (0..self.views)
            .map(|_| {
                let dir = loop {
                    let z = if self.hemisphere {
                        rng.uniform(self.min_elevation.sin(), 1.0)
                    } else {
                        rng.uniform(-1.0, 1.0)
                    };
                    let phi = rng.uniform(0.0, std::f32::consts::TAU);
                    let r = (1.0 - z * z).max(0.0).sqrt();
                    let d = Vec3::new(r * phi.cos(), r * phi.sin(), z);
                    if d.z.abs() < 0.999 {
                        break d;
                    }
                };
                Ok(Camera::new(
                    k,
                    Pose::look_at(target + dir * self.radius, target, Vec3::Z)?,
                ))
            })
            .collect()
    }
}

/// Relative file names of view `i`.
pub fn view_files(i: usize, masks: bool) -> (String, String, Option<String>) {
    (
        format!("images/{i:04}.png"),
        format!("depth/{i:04}.png"),
        masks.then(|| format!("masks/{i:04}.png")),
    )
}

/// Write one rendered view's files under `dir`.
fn save_view(dir: &Path, i: usize, image: &GtImage, masks: bool) -> Result<()> {
    let (rgb, depth, mask) = view_files(i, masks);
    let rgba: Vec<u8> = image.rgba8().into_iter().flatten().collect();
    save_rgba8(&dir.join(rgb), image.width, image.height, rgba)?;
    save_gray16(
        &dir.join(depth),
        image.width,
        image.height,
        image.depth.iter().map(|&d| depth_to_mm(d)).collect(),
    )?;
    if let Some(mask) = mask {
        let ids = image
            .instance
            .iter()
            .map(|&i| {
                u8::try_from(i).map_err(|_| {
                    Error::invalid("instances", "at most 255 objects fit an 8-bit mask")
                })
            })
            .collect::<Result<Vec<u8>>>()?;
        save_gray8(&dir.join(mask), image.width, image.height, ids)?;
    }
    Ok(())
}

/// Whether every file of view `i` is already on disk (written atomically, so complete).
fn view_done(dir: &Path, i: usize, masks: bool) -> bool {
    let (rgb, depth, mask) = view_files(i, masks);
    dir.join(rgb).exists() && dir.join(depth).exists() && mask.is_none_or(|m| dir.join(m).exists())
}

/// What a view job reports after each view: return `false` to stop (the job resumes later).
pub type OnView<'a> = &'a (dyn Fn(usize) -> bool + Sync);

/// Render every camera of `scene` into `dir` (skipping views already on disk), then write
/// `transforms.json`, which marks the folder complete. Returns whether it completed.
pub fn render_views(
    dir: &Path,
    scene: &GtScene,
    cameras: &[Camera],
    spp: u32,
    masks: bool,
    on_view: OnView,
) -> Result<bool> {
    for (i, camera) in cameras.iter().enumerate() {
        if !view_done(dir, i, masks) {
            save_view(dir, i, &scene.render(camera, spp), masks)?;
        }
        if !on_view(i) {
            return Ok(false);
        }
    }
    let frames = cameras
        .iter()
        .enumerate()
        .map(|(i, camera)| {
            let (rgb, depth, mask) = view_files(i, masks);
            let mut extra = Map::new();
            extra.insert("depth_file_path".into(), Value::from(depth));
            if let Some(mask) = mask {
                extra.insert("mask_path".into(), Value::from(mask));
            }
            Frame {
                file_path: rgb,
                camera: *camera,
                extra,
            }
        })
        .collect();
    let mut extra = Map::new();
    extra.insert(
        "depth_unit".into(),
        Value::from("millimetres along the ray, 16-bit PNG, 0 = no surface"),
    );
    if masks {
        extra.insert(
            "mask_unit".into(),
            Value::from("8-bit PNG: object index + 1 (scene.json order), 0 = none"),
        );
    }
    Transforms { frames, extra }.save(dir.join("transforms.json"))?;
    Ok(true)
}

/// `dir/transforms.json`: the marker that a folder's views are complete.
pub fn transforms_path(dir: &Path) -> PathBuf {
    dir.join("transforms.json")
}
