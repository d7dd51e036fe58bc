//! Evaluation with the paper's protocols: novel-view synthesis from one image (Table 1), grasp
//! success on single objects and in clutter, and clearing a table.

pub mod ceiling;
pub mod clear;
pub mod grasps;
pub mod pick;
mod scenes;
pub mod sheet;
pub mod views;

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::Result;
use crate::field::RadianceField;
use crate::metrics::lpips::Lpips;
use crate::metrics::{RgbImage, psnr, psnr_masked, ssim};
use crate::raytrace::PlacedVolume;
use crate::render::image::DEPTH_MIN_OPACITY;
use crate::render::{RenderOptions, render_rays};
use crate::train::fit::FitView;

/// Where a long evaluation is, for a progress bar: item `index` (0-based, the one now
/// starting) of the `total` of `stage`, and what is being done within it.
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The stage's name (`objects`, `falling scenes`, ...).
    pub stage: &'a str,
    /// The item now starting, from 0.
    pub index: usize,
    /// Items in the stage.
    pub total: usize,
    /// The item's id.
    pub item: &'a str,
    /// What is being done within the item (empty: nothing to add).
    pub note: &'a str,
}

impl std::fmt::Display for Step<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {}/{} {}",
            self.stage,
            self.index + 1,
            self.total,
            self.item
        )?;
        if !self.note.is_empty() {
            write!(f, ": {}", self.note)?;
        }
        Ok(())
    }
}

/// Mean image metrics over a set of views; LPIPS only when its weights are present.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Mean PSNR, dB (a view's capped at 60 dB).
    pub psnr: f64,
    /// Mean SSIM.
    pub ssim: f64,
    /// Mean LPIPS (AlexNet); `None` without its weights.
    pub lpips: Option<f64>,
    /// PSNR over the object's pixels only (the union of the truth's and the render's
    /// masks), so that figures on white and on a table compare. `None` in results cached
    /// before it existed.
    #[serde(default)]
    pub object_psnr: Option<f64>,
    /// Views averaged over.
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
            object_psnr: rows
                .iter()
                .map(|r| r.object_psnr.map(|p| w(r) * p))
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

    /// Whether LPIPS is scored.
    pub fn has_lpips(&self) -> bool {
        self.lpips.is_some()
    }

    /// Metrics of each rendered view against its truth, averaged over views.
    pub fn score(&self, pairs: &[ViewPair]) -> Result<Metrics> {
        let n = pairs.len().max(1) as f64;
        let mut m = Metrics {
            views: pairs.len(),
            lpips: self.lpips.as_ref().map(|_| 0.0),
            object_psnr: Some(0.0),
            ..Metrics::default()
        };
        let mut object_views = 0usize;
        for p in pairs {
            let (a, b) = (&p.rendered.image, &p.truth.image);
            // Identical views would give an infinite PSNR; cap it as NeRF evaluations do (60 dB).
            m.psnr += psnr(a, b)?.min(60.0) / n;
            m.ssim += ssim(a, b)? / n;
            if let (Some(l), Some(total)) = (&self.lpips, &mut m.lpips) {
                *total += l.distance(a, b)? / n;
            }
            let union: Vec<bool> = p
                .truth
                .object
                .iter()
                .zip(&p.rendered.opacity)
                .map(|(&t, &o)| t || o >= DEPTH_MIN_OPACITY)
                .collect();
            if let (Some(v), Some(total)) = (psnr_masked(a, b, &union)?, &mut m.object_psnr) {
                *total += v.min(60.0);
                object_views += 1;
            }
        }
        // The mean over the views that show an object at all.
        m.object_psnr = m
            .object_psnr
            .filter(|_| object_views > 0)
            .map(|t| t / object_views as f64);
        Ok(m)
    }
}

/// A rendered view and its ground truth, to be scored.
pub struct ViewPair {
    /// The render.
    pub rendered: RenderedView,
    /// Its ground truth.
    pub truth: TruthView,
}

/// A render over white with its opacity per pixel.
#[derive(Clone, Debug)]
pub struct RenderedView {
    /// The rendered colours over white.
    pub image: RgbImage,
    /// Opacity per pixel, row-major, 0 to 1.
    pub opacity: Vec<f32>,
}

/// A ground-truth view over white and which of its pixels show an object.
#[derive(Clone, Debug)]
pub struct TruthView {
    /// The true colours over white.
    pub image: RgbImage,
    /// Per pixel, row-major: whether it shows an object.
    pub object: Vec<bool>,
}

/// Render `field` over white from `camera`, with its opacity.
pub fn render_view(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    camera: &Camera,
    samples_per_ray: usize,
) -> RenderedView {
    let options = RenderOptions {
        samples_per_ray,
        ..RenderOptions::default()
    };
    let colors = render_rays(volumes, field, &camera.rays(), [1.0; 3], &options, &|_| {});
    RenderedView {
        image: RgbImage::new(
            camera.intrinsics.width,
            camera.intrinsics.height,
            colors.iter().map(|c| c.rgb).collect(),
        ),
        opacity: colors.iter().map(|c| c.opacity).collect(),
    }
}

/// A dataset view as the ground truth: its image over white, with pixels whose instance mask
/// is 0 (the floor of a falling scene) also white when `objects_only`. Object pixels are those
/// at least half opaque (and, with `objects_only`, inside an instance).
pub fn truth_view(
    dir: &std::path::Path,
    frame: &crate::camera::Frame,
    objects_only: bool,
) -> Result<TruthView> {
    let FitView { image, mask, .. } = FitView::from_frame(dir, frame, objects_only)?;
    let floor = |i: usize| mask.as_ref().is_some_and(|m| m[i] == 0);
    let pixels = (0..image.rgba.len())
        .map(|i| {
            if floor(i) {
                [1.0; 3]
            } else {
                image.over(i, [1.0; 3])
            }
        })
        .collect();
    let object = (0..image.rgba.len())
        .map(|i| !floor(i) && image.rgba[i][3] >= 128)
        .collect();
    Ok(TruthView {
        image: RgbImage::new(image.width, image.height, pixels),
        object,
    })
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

/// A test or training object's latent fitted from some of its views (latent mode, decoders
/// frozen), with the fit's final PSNR. With `out` the fit is kept in `<out>/fits/<kind>/`,
/// keyed by what it reads (the radiance decoder and latent table, the views, the settings),
/// so that `eval grasps` runs of models that differ only in the grasp head, and the contact
/// sheet, share one fit.
pub(crate) fn fitted_latent(
    model: &crate::train::model::Model,
    dataset: &Path,
    id: &str,
    views: &[usize],
    config: &crate::train::fit::FitConfig,
    out: Option<&Path>,
    kind: &str,
) -> Result<(Vec<f32>, Option<f64>)> {
    use crate::train::fit::fit_latents;
    cached(
        out,
        &format!("fits/{kind}"),
        id,
        &(model.radiance_fingerprint(), views.to_vec(), *config),
        || {
            let o = crate::train::data::TrainObject::load(dataset, id, false)?;
            let views = views
                .iter()
                .map(|&v| {
                    let frame = o.frames.get(v).ok_or_else(|| {
                        crate::error::Error::invalid(
                            "input_view",
                            format!("{id} has {} views", o.frames.len()),
                        )
                    })?;
                    FitView::from_frame(&o.dir, frame, false)
                })
                .collect::<Result<Vec<_>>>()?;
            let mut fitted = fit_latents(model, &[o.placed()], &views, config)?;
            let psnr = fitted.psnr.last().copied();
            Ok((fitted.latents.swap_remove(0), psnr))
        },
    )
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

/// A falling scene's objects fitted jointly from its first views (latents only, decoders
/// frozen), as the falling-scene evaluation and the pick-and-place pipeline do.
pub(crate) struct SceneFit {
    pub transforms: crate::camera::Transforms,
    pub volumes: Vec<PlacedVolume>,
    /// The latents the fit started from (the no-fit baseline).
    pub start: Vec<Vec<f32>>,
    pub fitted: crate::train::fit::FitOutcome,
}

/// A falling scene's frames, refused unless it has `views` of them (and `views` ≥ 1).
pub(crate) fn input_views(dir: &Path, views: usize) -> Result<crate::camera::Transforms> {
    let transforms = crate::camera::Transforms::load(dir.join("transforms.json"))?;
    if views == 0 || views > transforms.frames.len() {
        return Err(crate::error::Error::invalid(
            "views",
            format!(
                "{views} input views asked, {} has {} (1 to that many)",
                dir.display(),
                transforms.frames.len()
            ),
        ));
    }
    Ok(transforms)
}

/// Fit a falling scene from its first `views` frames (at least 1, at most the scene's).
pub(crate) fn fit_scene_from_views(
    model: &crate::train::model::Model,
    dir: &Path,
    scene: &crate::data::falling::FallingScene,
    config: &crate::train::fit::FitConfig,
    views: usize,
) -> Result<SceneFit> {
    use crate::train::fit::{FitMode, fit_latents, initial_latents};
    let transforms = input_views(dir, views)?;
    let inputs = transforms.frames[..views]
        .iter()
        .map(|frame| FitView::from_frame(dir, frame, true))
        .collect::<Result<Vec<_>>>()?;
    let volumes: Vec<PlacedVolume> = scene
        .objects
        .iter()
        .map(|o| PlacedVolume::new(o.pose, o.volume))
        .collect();
    let start = initial_latents(model, volumes.len(), FitMode::Latent, config.seed);
    let fitted = fit_latents(model, &volumes, &inputs, config)?;
    Ok(SceneFit {
        transforms,
        volumes,
        start,
        fitted,
    })
}
