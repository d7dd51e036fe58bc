//! Evaluation with the paper's protocols: novel-view synthesis from one image (Table 1) and,
//! later, grasp success.

pub mod grasps;
pub mod views;

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::Result;
use crate::field::RadianceField;
use crate::metrics::lpips::Lpips;
use crate::metrics::{RgbImage, psnr, ssim};
use crate::raytrace::PlacedVolume;
use crate::render::{RenderOptions, render_rays};
use crate::train::fit::FitView;

/// Mean image metrics over a set of views; LPIPS only when its weights are present.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub psnr: f64,
    pub ssim: f64,
    pub lpips: Option<f64>,
    pub views: usize,
}

impl Metrics {
    /// The mean of several rows, weighted by their view counts.
    pub fn mean(rows: &[Metrics]) -> Metrics {
        let views: usize = rows.iter().map(|r| r.views).sum();
        let w = |r: &Metrics| r.views as f64 / views.max(1) as f64;
        Metrics {
            psnr: rows.iter().map(|r| w(r) * r.psnr).sum(),
            ssim: rows.iter().map(|r| w(r) * r.ssim).sum(),
            lpips: rows
                .iter()
                .map(|r| r.lpips.map(|l| w(r) * l))
                .sum::<Option<f64>>(),
            views,
        }
    }
}

/// Accumulates per-view metrics.
pub struct Scorer {
    lpips: Option<Lpips>,
}

impl Scorer {
    /// With LPIPS when `assets/lpips/alexnet.safetensors` exists.
    pub fn new() -> Result<Self> {
        Ok(Scorer {
            lpips: Lpips::find().transpose()?,
        })
    }

    pub fn has_lpips(&self) -> bool {
        self.lpips.is_some()
    }

    /// Metrics of `rendered` against `truth`, view by view, averaged.
    pub fn score(&self, pairs: &[(RgbImage, RgbImage)]) -> Result<Metrics> {
        let n = pairs.len().max(1) as f64;
        let mut m = Metrics {
            views: pairs.len(),
            lpips: self.lpips.as_ref().map(|_| 0.0),
            ..Metrics::default()
        };
        for (a, b) in pairs {
            // Identical views would give an infinite PSNR; cap it as NeRF evaluations do (60 dB).
            m.psnr += psnr(a, b)?.min(60.0) / n;
            m.ssim += ssim(a, b)? / n;
            if let (Some(l), Some(total)) = (&self.lpips, &mut m.lpips) {
                *total += l.distance(a, b)? / n;
            }
        }
        Ok(m)
    }
}

/// Render `field` over white from `camera`.
pub fn render_view(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    camera: &Camera,
    samples_per_ray: usize,
) -> RgbImage {
    let options = RenderOptions {
        samples_per_ray,
        ..RenderOptions::default()
    };
    let colors = render_rays(volumes, field, &camera.rays(), [1.0; 3], &options, &|_| {});
    RgbImage::new(
        camera.intrinsics.width,
        camera.intrinsics.height,
        colors.iter().map(|c| c.rgb).collect(),
    )
}

/// A dataset view as the ground truth: its image over white, with pixels whose instance mask
/// is 0 (the floor of a falling scene) also white when `objects_only`.
pub fn truth_view(
    dir: &std::path::Path,
    frame: &crate::camera::Frame,
    objects_only: bool,
) -> Result<RgbImage> {
    let FitView { image, mask, .. } = FitView::from_frame(dir, frame, objects_only)?;
    let pixels = (0..image.rgba.len())
        .map(|i| {
            if mask.as_ref().is_some_and(|m| m[i] == 0) {
                [1.0; 3]
            } else {
                image.over(i, [1.0; 3])
            }
        })
        .collect();
    Ok(RgbImage::new(image.width, image.height, pixels))
}

/// A finished item's results, kept in `<out>/<kind>/<id>.json` with the settings that made
/// them, so a killed evaluation resumes without redoing finished items; a file made with other
/// settings is recomputed.
#[derive(Serialize, Deserialize)]
struct Cached<C, T> {
    config: C,
    result: T,
}

pub(crate) fn cached<C, T>(
    out: Option<&Path>,
    kind: &str,
    id: &str,
    config: &C,
    compute: impl FnOnce() -> Result<T>,
) -> Result<T>
where
    C: Serialize + DeserializeOwned + PartialEq + Clone,
    T: Serialize + DeserializeOwned,
{
    let path = out.map(|o| o.join(kind).join(format!("{id}.json")));
    if let Some(p) = path.as_ref().filter(|p| p.exists()) {
        // A file in another shape was written by another version: recomputed, as one made with
        // other settings is. Only a file that cannot be read at all is an error.
        match crate::io::load_json::<Cached<C, T>>(p) {
            Ok(c) if c.config == *config => return Ok(c.result),
            Ok(_) | Err(crate::error::Error::Parse { .. }) => {}
            Err(e) => return Err(e),
        }
    }
    let result = compute()?;
    match path {
        Some(p) => {
            let c = Cached {
                config: config.clone(),
                result,
            };
            crate::io::save_json(&p, &c)?;
            Ok(c.result)
        }
        None => Ok(result),
    }
}

/// The dataset's test objects, the first `max` of them when given; none is an error.
pub(crate) fn test_objects(dataset: &Path, max: Option<usize>) -> Result<Vec<String>> {
    let mut test = crate::data::dataset::DatasetManifest::load(dataset)?
        .split
        .test;
    if let Some(n) = max {
        test.truncate(n);
    }
    if test.is_empty() {
        return Err(crate::error::Error::invalid(
            "split.test",
            format!("{} has no test objects", dataset.display()),
        ));
    }
    Ok(test)
}

/// A falling scene's objects fitted jointly from its first view (latents only, decoders
/// frozen), as the falling-scene evaluation and the pick-and-place pipeline do.
pub(crate) struct SceneFit {
    pub transforms: crate::camera::Transforms,
    pub volumes: Vec<PlacedVolume>,
    /// The latents the fit started from (the no-fit baseline).
    pub start: Vec<Vec<f32>>,
    pub fitted: crate::train::fit::FitOutcome,
}

pub(crate) fn fit_scene_from_first_view(
    model: &crate::train::model::Model,
    dir: &Path,
    scene: &crate::data::falling::FallingScene,
    config: &crate::train::fit::FitConfig,
) -> Result<SceneFit> {
    use crate::train::fit::{FitConfig, FitMode, fit, initial_latents};
    let transforms = crate::camera::Transforms::load(dir.join("transforms.json"))?;
    let input = transforms.frames.first().ok_or_else(|| {
        crate::error::Error::invalid("frames", format!("{} has no views", dir.display()))
    })?;
    let view = FitView::from_frame(dir, input, true)?;
    let volumes: Vec<PlacedVolume> = scene
        .objects
        .iter()
        .map(|o| PlacedVolume::new(o.pose, o.volume))
        .collect();
    let start = initial_latents(model, volumes.len(), FitMode::Latent, config.seed);
    let fitted = fit(
        model,
        &volumes,
        &start,
        &[view],
        &FitConfig {
            mode: FitMode::Latent,
            ..*config
        },
        &|_, _| true,
    )?;
    Ok(SceneFit {
        transforms,
        volumes,
        start,
        fitted,
    })
}
