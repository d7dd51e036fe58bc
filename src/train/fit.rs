//! One-shot fitting: recover latents for unseen objects from one image (or a few) by inverse
//! volume rendering, with the decoders frozen (`latent`), with a fixed random latent and the
//! decoders tuned (`decoder`), or both tuned (`both`). Several objects of one scene fit
//! jointly through the compositional renderer; instance masks say which pixels are objects.

use serde::{Deserialize, Serialize};

use super::data::{RayBatch, TargetImage, load_mask, pixels_hitting};
use super::model::Model;
use super::optim::RmsProp;
use super::pretrain::psnr_of_mse;
use super::region::{LatentBound, LatentRegion};
use std::path::Path;

use crate::camera::{Camera, Frame, Transforms};
use crate::error::{Error, Result};
use crate::field::DecoderParams;
use crate::field::cpu::CpuDecoder;
use crate::field::cpu::backward::Wanted;
use crate::raymarch::Placement;
use crate::raytrace::PlacedVolume;
use crate::render::rounds::MarchedRays;
use crate::render::{OccupancyConfig, OccupancyGrid};
use crate::rng::Rng;

/// What is optimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum FitMode {
    /// The latents, decoders frozen (the paper's method).
    Latent,
    /// The decoders, from a random fixed latent.
    Decoder,
    /// Both.
    Both,
}

impl FitMode {
    fn wanted(self) -> Wanted {
        Wanted {
            latents: self != FitMode::Decoder,
            decoder: self != FitMode::Latent,
        }
    }
}

/// Most epochs a fit runs: 100 times the paper's, hours on a CPU; a bound for every flag and
/// script that sets one.
pub const MAX_EPOCHS: usize = 10_000;

/// Settings of a fit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// What is optimised.
    pub mode: FitMode,
    /// Passes over all the pixels that see an object.
    pub epochs: usize,
    /// Rays per optimisation step.
    pub batch_rays: usize,
    /// RMSprop learning rate of the latents.
    pub lr_latent: f32,
    /// RMSprop learning rate of the decoders (modes `decoder` and `both`).
    pub lr_decoder: f32,
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// Seed of the fit's randomness: the pixel order and the sample placement.
    pub seed: u64,
    /// The latent learning rate at the last epoch as a fraction of `lr_latent`, reached
    /// geometrically epoch by epoch (1: constant, the paper's).
    #[serde(default = "one")]
    pub lr_final: f32,
    /// Train only on samples in occupied cells of occupancy grids of the current latents,
    /// rebuilt every `occupancy_every` epochs (`None`: every sample). A sample left out counts
    /// as empty space.
    #[serde(default)]
    pub occupancy: Option<OccupancyConfig>,
    /// Epochs between rebuilding the occupancy grids (fits made before it read as 1).
    #[serde(default = "one_epoch")]
    pub occupancy_every: usize,
    /// Leave out a ray's samples past the one where its transmittance, by a density-only pass,
    /// falls below this (0: none).
    #[serde(default)]
    pub termination: f32,
    /// Keep the latents inside this bound of the training codes' region
    /// ([`LatentRegion`]); `None`: unbounded, the paper's.
    #[serde(default)]
    pub latent_bound: Option<LatentBound>,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            mode: FitMode::Latent,
            // 30 epochs of 128 rays on the occupied samples reach the image PSNR of the paper's
            // 100 epochs of 1024 rays on every sample in 0.28–0.31× the time (`bench fit`, BENCHMARKS.md).
            epochs: 30,
            batch_rays: 128,
            lr_latent: 1e-2,
            lr_decoder: 1e-4,
            samples_per_ray: 64,
            seed: 0,
            lr_final: 1.0,
            occupancy: Some(OccupancyConfig::default()),
            // Every epoch. Every third reaches the dense PSNR 8 % sooner (`bench fit
            // --occupancy-every`: 1, 3, 5, 10 epochs: 5.2–5.3, 4.6–4.9, 4.7, 5.1 s), but moved
            // two of the 16 test shoes' first grasps across the 0.5 line (`eval grasps` top-1
            // 62.5 % → 50.0 %, while the mean first score rose 0.488 → 0.509): kept until it is
            // measured on more shoes.
            occupancy_every: 1,
            // Off. With the termination pass in rounds (`render::rounds`) it repays its density
            // pass: `bench fit` (three rounds each) reaches the dense PSNR at 0.21× the dense
            // fit's time instead of 0.29×, the image 41.26 dB against 41.27. But the grasps
            // moved: `eval grasps`' surface ranking 68.8 % / 30.0 % → 56.2 % / 26.2 % (first
            // score 0.552 → 0.529), as `occupancy_every` 3 did: kept off until it is measured
            // on more shoes.
            termination: 0.0,
            latent_bound: None,
        }
    }
}

fn one() -> f32 {
    1.0
}

fn one_epoch() -> usize {
    1
}

impl FitConfig {
    /// The paper's fit: 100 epochs of batches of 1024 rays, every sample of every ray.
    pub fn dense() -> Self {
        FitConfig {
            epochs: 100,
            batch_rays: 1024,
            occupancy: None,
            termination: 0.0,
            ..FitConfig::default()
        }
    }
}

/// One input view: its camera, its image and optionally instance masks (0 = no object).
#[derive(Clone, Debug)]
pub struct FitView {
    /// The camera that took the image.
    pub camera: Camera,
    /// The image.
    pub image: TargetImage,
    /// Instance mask per pixel, row-major, 0 where no object shows (`None`: no mask).
    pub mask: Option<Vec<u8>>,
}

impl FitView {
    /// View `frame` of a dataset folder `dir`: its image, checked against its camera, and with
    /// `with_mask` its instance mask (`mask_path`), which must then exist.
    pub fn from_frame(dir: &Path, frame: &Frame, with_mask: bool) -> Result<Self> {
        let path = Transforms::image_path(dir, &frame.file_path);
        let image = TargetImage::load(&path)?;
        image.check_camera(&frame.camera, &path)?;
        let mask = if with_mask {
            let mask_path = frame
                .extra
                .get("mask_path")
                .and_then(|v| v.as_str())
                .ok_or_else(|| {
                    Error::invalid(
                        "mask_path",
                        format!(
                            "view {} of {} has no instance mask",
                            frame.file_path,
                            dir.display()
                        ),
                    )
                })?;
            Some(load_mask(&dir.join(mask_path), &frame.camera)?)
        } else {
            None
        };
        Ok(FitView {
            camera: frame.camera,
            image,
            mask,
        })
    }
}

/// The result of a fit.
#[derive(Clone, Debug)]
pub struct FitOutcome {
    /// One latent per object.
    pub latents: Vec<Vec<f32>>,
    /// The decoders afterwards (the model's, unless the mode tunes them).
    pub params: DecoderParams,
    /// PSNR over the fitted pixels after each epoch.
    pub psnr: Vec<f64>,
}

/// Background colour of renders and dataset images.
const WHITE: [f32; 3] = [1.0; 3];

/// The pixels a fit learns from: every pixel of every view whose ray meets an object volume,
/// with its target colour and the background seen through it. Where a mask says "no object",
/// the image itself is the background, so the objects must stay transparent there.
struct FitPixels {
    view: Vec<u32>,
    pixel: Vec<u32>,
    target: Vec<[f32; 3]>,
    background: Vec<[f32; 3]>,
}

fn fit_pixels(views: &[FitView], objects: &[PlacedVolume]) -> Result<FitPixels> {
    let mut out = FitPixels {
        view: Vec::new(),
        pixel: Vec::new(),
        target: Vec::new(),
        background: Vec::new(),
    };
    for (v, view) in views.iter().enumerate() {
        let k = view.camera.intrinsics;
        if (view.image.width, view.image.height) != (k.width, k.height) {
            return Err(Error::invalid(
                format!("views[{v}]"),
                format!(
                    "image is {}×{} but its camera is {}×{}",
                    view.image.width, view.image.height, k.width, k.height
                ),
            ));
        }
        if let Some(mask) = &view.mask
            && mask.len() != k.pixel_count()
        {
            return Err(Error::invalid(
                format!("views[{v}].mask"),
                format!("has {} pixels, the image {}", mask.len(), k.pixel_count()),
            ));
        }
        for p in pixels_hitting(&view.camera, objects) {
            let colour = view.image.over(p, WHITE);
            let empty = view.mask.as_ref().is_some_and(|m| m[p] == 0);
            out.view.push(v as u32);
            out.pixel.push(p as u32);
            out.target.push(colour);
            out.background.push(if empty { colour } else { WHITE });
        }
    }
    if out.pixel.is_empty() {
        return Err(Error::invalid(
            "objects",
            "no pixel of the input views sees any object volume: check the poses and cameras",
        ));
    }
    Ok(out)
}

/// Fit latents (and, by mode, the decoders) of `objects` to `views`, starting from
/// `initial` latents (one per object). `on_epoch(epoch, psnr)` may return `false` to stop.
pub fn fit(
    model: &Model,
    objects: &[PlacedVolume],
    initial: &[Vec<f32>],
    views: &[FitView],
    config: &FitConfig,
    on_epoch: &dyn Fn(usize, f64) -> bool,
) -> Result<FitOutcome> {
    let dim = model.config().latent_dim;
    if objects.is_empty()
        || initial.len() != objects.len()
        || initial.iter().any(|z| z.len() != dim)
    {
        return Err(Error::invalid(
            "latents",
            format!("need one latent of {dim} values per object"),
        ));
    }
    if config.epochs == 0 || config.batch_rays == 0 {
        return Err(Error::invalid(
            "fit",
            "epochs and batch size must be at least 1",
        ));
    }
    if config.epochs > MAX_EPOCHS {
        return Err(Error::invalid(
            "epochs",
            format!("{} is more than {MAX_EPOCHS}", config.epochs),
        ));
    }
    let pixels = fit_pixels(views, objects)?;
    let n = pixels.pixel.len();
    let wanted = config.mode.wanted();
    let mut latents: Vec<f32> = initial.concat();
    let mut params = model.params.clone();
    let mut latent_opt = RmsProp::new(latents.len(), config.lr_latent);
    let mut decoder_opt = RmsProp::new(params.num_params(), config.lr_decoder);
    let latent_of: Vec<u32> = (0..objects.len() as u32).collect();
    let all_rows: Vec<usize> = (0..objects.len()).collect();
    let mut kernel = CpuDecoder::new(&params);
    let mut rng = Rng::new(config.seed ^ 0xF17);
    let mut order: Vec<usize> = (0..n).collect();
    let mut psnr = Vec::with_capacity(config.epochs);
    if let Some(occupancy) = &config.occupancy {
        occupancy.validate()?;
    }
    if config.occupancy_every == 0 {
        return Err(Error::invalid(
            "fit.occupancy_every",
            "must be at least 1 epoch",
        ));
    }
    for (name, lr) in [
        ("fit.lr_latent", config.lr_latent),
        ("fit.lr_decoder", config.lr_decoder),
    ] {
        if !(lr.is_finite() && lr > 0.0) {
            return Err(Error::invalid(
                name,
                format!("must be a finite learning rate > 0, got {lr}"),
            ));
        }
    }
    if !(config.lr_final.is_finite() && config.lr_final > 0.0 && config.lr_final <= 1.0) {
        return Err(Error::invalid(
            "fit.lr_final",
            format!("must be in (0, 1], got {}", config.lr_final),
        ));
    }
    if !(0.0..1.0).contains(&config.termination) {
        return Err(Error::invalid(
            "fit.termination",
            format!("must be in [0, 1), got {}", config.termination),
        ));
    }
    if let Some(bound) = &config.latent_bound {
        bound.validate()?;
    }
    let region = config
        .latent_bound
        .map(|bound| (LatentRegion::of(&model.latents), bound));
    let mut grids = None;
    for epoch in 0..config.epochs {
        let progress = epoch as f32 / (config.epochs - 1).max(1) as f32;
        latent_opt.lr = config.lr_latent * config.lr_final.powf(progress);
        if epoch % config.occupancy_every == 0 {
            grids = config.occupancy.map(|occupancy| {
                let field = kernel.bind(&latents.chunks_exact(dim).collect::<Vec<_>>());
                OccupancyGrid::build_all(&field, objects, &occupancy)
            });
        }
        // Shuffle (Fisher–Yates).
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut squared, mut rays_seen) = (0.0f64, 0usize);
        for chunk in order.chunks(config.batch_rays) {
            let mut batch = RayBatch::new(config.samples_per_ray);
            for (v, view) in views.iter().enumerate() {
                let mine: Vec<usize> = chunk
                    .iter()
                    .copied()
                    .filter(|&i| pixels.view[i] as usize == v)
                    .collect();
                if mine.is_empty() {
                    continue;
                }
                let rays = view
                    .camera
                    .rays_for_pixels(mine.iter().map(|&i| pixels.pixel[i] as usize));
                let targets: Vec<[f32; 3]> = mine.iter().map(|&i| pixels.target[i]).collect();
                let backgrounds: Vec<[f32; 3]> =
                    mine.iter().map(|&i| pixels.background[i]).collect();
                batch.push(
                    &rays,
                    &targets,
                    &backgrounds,
                    objects,
                    &latent_of,
                    &mut Placement::Stratified(&mut rng),
                );
            }
            if grids.is_some() || config.termination > 0.0 {
                batch = sparse_batch(&batch, grids.as_deref(), &kernel, &latents, config);
            }
            let rays = batch.num_rays().max(1);
            let grads = kernel.radiance_gradients(
                &batch.train_rays(),
                &latents,
                1.0 / (3 * rays) as f32,
                wanted,
            );
            squared += grads.squared_error;
            rays_seen += batch.num_rays();
            if wanted.latents {
                latent_opt.step_rows(&mut latents, &grads.latents, dim, &all_rows);
                if let Some((region, bound)) = &region {
                    for z in latents.chunks_exact_mut(dim) {
                        region.clamp(z, bound);
                    }
                }
            }
            if let Some(g) = &grads.decoder {
                let mut flat = params.flatten();
                decoder_opt.step(&mut flat, &g.flatten());
                params.unflatten(&flat);
                kernel = CpuDecoder::new(&params);
            }
        }
        let p = psnr_of_mse(squared / (3 * rays_seen.max(1)) as f64);
        psnr.push(p);
        if !on_epoch(epoch + 1, p) {
            break;
        }
    }
    Ok(FitOutcome {
        latents: latents.chunks_exact(dim).map(<[f32]>::to_vec).collect(),
        params,
        psnr,
    })
}

/// `batch` without what the fit leaves out: samples in empty cells of `grids` (one per object,
/// indexed as the batch's latents), and with `config.termination` every sample of a ray past
/// the one where a density-only pass through the kept samples finds its transmittance below
/// it. What is left out contributes nothing and gets no gradient.
fn sparse_batch(
    batch: &RayBatch,
    grids: Option<&[OccupancyGrid]>,
    kernel: &CpuDecoder,
    latents: &[f32],
    config: &FitConfig,
) -> RayBatch {
    let mut keep: Vec<bool> = match grids {
        Some(grids) => batch.occupied(grids),
        None => vec![true; batch.volume.len()],
    };
    if config.termination > 0.0 {
        let dim = kernel.config().latent_dim;
        let field = kernel.bind(&latents.chunks_exact(dim).collect::<Vec<_>>());
        batch.terminate(&mut keep, &field, config.termination);
    }
    batch.retain(&keep)
}

/// The one-shot fit of objects the model has not seen: latents only (decoders frozen), from
/// the mean training latent.
pub fn fit_latents(
    model: &Model,
    objects: &[PlacedVolume],
    views: &[FitView],
    config: &FitConfig,
) -> Result<FitOutcome> {
    let start = initial_latents(model, objects.len(), FitMode::Latent, config.seed);
    fit(
        model,
        objects,
        &start,
        views,
        &FitConfig {
            mode: FitMode::Latent,
            ..*config
        },
        &|_, _| true,
    )
}

/// Starting latents for a mode: the mean training latent, or for `decoder` a fixed random code.
pub fn initial_latents(model: &Model, count: usize, mode: FitMode, seed: u64) -> Vec<Vec<f32>> {
    let dim = model.config().latent_dim;
    match mode {
        FitMode::Decoder => {
            let mut rng = Rng::new(seed ^ 0xDEC0);
            (0..count)
                .map(|_| (0..dim).map(|_| rng.normal() * 0.01).collect())
                .collect()
        }
        _ => vec![model.latents.mean(); count],
    }
}

#[cfg(test)]
mod tests;
