//! Pre-training (the auto-decoder): one latent per training object and both decoders, trained
//! jointly on `L = L_rgb + L_gscore + L_grot` with RMSprop. Batches draw rays from random views
//! of random objects and grasp labels of the same objects. Samples in the empty cells of each
//! object's occupancy grid are left out (nerfacc's empty-space skipping): the grids are built
//! from every latent and the decoders every `occupancy_every` steps, and the checkpoint keeps
//! what they were built from. Every step's batch is a function of the seed and the step alone,
//! so a resumed run retraces an uninterrupted one. Checkpoints are written atomically; a JSONL
//! log records the losses.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{Mat3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use super::data::Background;
use super::data::{RayBatch, TrainObject, ViewCache, sample_pixels};
use super::model::{LatentTable, Model, ModelRecord};
use super::optim::RmsProp;
use crate::data::dataset::DatasetManifest;
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::field::cpu::backward::{Gradients, Wanted};
use crate::field::cpu::grasp::{GraspLabels, GraspWeights};
use crate::field::{DecoderParams, FieldConfig};
use crate::raymarch::Placement;
use crate::render::rounds::MarchedRays;
use crate::render::{OccupancyConfig, OccupancyGrid, place_samples};
use crate::rng::Rng;
use crate::tensorfile::TensorFile;

/// Settings of a pre-training run; stored in its checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PretrainConfig {
    /// Optimisation steps.
    pub steps: usize,
    /// Rays per step, drawn evenly from `images_per_step` views.
    pub rays_per_step: usize,
    /// Training views drawn per step.
    pub images_per_step: usize,
    /// Grasp labels drawn per step (with `grasps`).
    pub grasps_per_step: usize,
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// RMSprop learning rate of the decoders.
    pub lr_decoder: f32,
    /// RMSprop learning rate of the latents.
    pub lr_latent: f32,
    /// Weight of over-prediction in the score loss (the paper's λ ≪ 1).
    pub lambda: f32,
    /// Weight of the rotation loss `L_grot` (the paper: 1).
    #[serde(default = "one")]
    pub rotation_weight: f32,
    /// Standard deviation of the latents' normal initialisation.
    pub latent_init_std: f32,
    /// Steps between checkpoints (and at the last step).
    pub checkpoint_every: usize,
    /// Steps between log lines (and at the last step and every validation).
    pub log_every: usize,
    /// The run's seed: initialisation and every step's draws.
    pub seed: u64,
    /// Train the grasp head on `grasps.json` labels.
    pub grasps: bool,
    /// The decoders' architecture.
    pub field: FieldConfig,
    /// The last this-many views of every training object are never trained on: they are the
    /// validation views, whose PSNR says whether a longer run still helps. 0 (what runs made
    /// before validation existed read as) trains on every view.
    #[serde(default)]
    pub validation_views: usize,
    /// Training objects whose held-out views are scored, spread over the split.
    #[serde(default)]
    pub validation_objects: usize,
    /// Rays drawn from each validation view (the same rays every time).
    #[serde(default)]
    pub validation_rays: usize,
    /// Steps between validations (and at the last step).
    #[serde(default)]
    pub validate_every: usize,
    /// What the training images are composited over and the renders integrated against.
    /// Runs made before this setting read as `white`.
    #[serde(default)]
    pub background: Background,
    /// Train only on samples in occupied cells of occupancy grids of the latents and decoders
    /// (`None`: every sample; runs made before this setting read as `None`). What is left out
    /// is where the field is empty, so it neither adds to a render nor gets a gradient.
    #[serde(default)]
    pub occupancy: Option<OccupancyConfig>,
    /// Steps between rebuilding the grids (from every object's latent, at multiples of it).
    #[serde(default = "default_occupancy_every")]
    pub occupancy_every: usize,
    /// Leave out of training every sample of a ray past the one where a density-only pass
    /// through the kept samples finds its transmittance below this (0: never; runs made before
    /// this setting read as 0). What is left out adds less than it to the ray's colour.
    #[serde(default)]
    pub termination: f32,
}

fn one() -> f32 {
    1.0
}

fn default_occupancy_every() -> usize {
    250
}

impl Default for PretrainConfig {
    fn default() -> Self {
        PretrainConfig {
            steps: 20_000,
            rays_per_step: 2048,
            images_per_step: 32,
            grasps_per_step: 512,
            samples_per_ray: 64,
            // Chosen by 600-step runs on a 24-shoe set (training PSNR 15.7 dB against 14.7 dB
            // for 5e-4 / 1e-3, and 13.0 dB before the rotation loss became the paper's MSE).
            lr_decoder: 1e-3,
            lr_latent: 1e-2,
            lambda: 0.01,
            rotation_weight: 1.0,
            latent_init_std: 0.01,
            checkpoint_every: 500,
            log_every: 25,
            seed: 0,
            grasps: true,
            field: FieldConfig::default(),
            validation_views: 4,
            validation_objects: 16,
            validation_rays: 512,
            validate_every: 500,
            background: Background::White,
            occupancy: Some(OccupancyConfig::default()),
            occupancy_every: default_occupancy_every(),
            // The shipped run resumed from step 30,000 for 1,000 steps three ways: every sample
            // 76.4 s, the grids 56.9 s, the grids and this 48.1 s (1.59×), with the validation
            // PSNR at 26.826, 26.813 and 26.819 dB and the same mean loss (0.002187).
            termination: 1e-3,
        }
    }
}

/// The most samples one step may place (rays × samples per ray): 16 M, about 600 MB of batch.
pub const MAX_STEP_SAMPLES: usize = 1 << 24;

impl PretrainConfig {
    /// Check the settings: the field's, and steps, rays, images, samples and intervals at least 1
    /// (at most [`MAX_STEP_SAMPLES`] samples a step, no more images than rays) with a finite
    /// rotation weight ≥ 0 and a termination in [0, 1).
    pub fn validate(&self) -> Result<()> {
        self.field.validate()?;
        if self.steps == 0
            || self.rays_per_step == 0
            || self.images_per_step == 0
            || self.samples_per_ray == 0
        {
            return Err(Error::invalid(
                "pretrain",
                "steps, rays, images and samples per ray must be at least 1",
            ));
        }
        if self.rays_per_step.saturating_mul(self.samples_per_ray) > MAX_STEP_SAMPLES
            || self.images_per_step > self.rays_per_step
        {
            return Err(Error::invalid(
                "pretrain",
                format!(
                    "{} rays of {} samples a step from {} images: at most {MAX_STEP_SAMPLES} samples a step, and no more images than rays",
                    self.rays_per_step, self.samples_per_ray, self.images_per_step
                ),
            ));
        }
        if !(self.rotation_weight.is_finite() && self.rotation_weight >= 0.0) {
            return Err(Error::invalid(
                "--rotation-weight",
                format!("{} is not a finite weight ≥ 0", self.rotation_weight),
            ));
        }
        if self.checkpoint_every == 0 || self.log_every == 0 || self.occupancy_every == 0 {
            return Err(Error::invalid(
                "pretrain",
                "checkpoint, log and occupancy intervals must be at least 1",
            ));
        }
        if let Some(occupancy) = &self.occupancy {
            occupancy.validate()?;
        }
        if !(0.0..1.0).contains(&self.termination) {
            return Err(Error::invalid(
                "--termination",
                format!(
                    "must be a transmittance in [0, 1), got {}",
                    self.termination
                ),
            ));
        }
        Ok(())
    }
}

/// One step's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// The step, from 1.
    pub step: usize,
    /// The step's total loss: colour, score, and rotation times `rotation_weight`.
    pub loss: f64,
    /// The colour loss: mean squared error over the rays' channels.
    pub rgb: f64,
    /// The grasp score loss (over-prediction weighted by `lambda`).
    pub grasp_score: f64,
    /// The grasp rotation loss, unweighted.
    pub grasp_rotation: f64,
    /// Of the step's training rays.
    pub psnr: f64,
    /// Wall seconds of training so far, resumed runs included.
    pub seconds: f64,
    /// PSNR on the held-out views of training objects, on validation steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_psnr: Option<f64>,
    /// The share of the step's samples trained on (1 without occupancy grids).
    #[serde(default = "all_kept")]
    pub kept: f64,
    /// The share of the step's samples whose density the termination pass decoded (0 without
    /// termination).
    #[serde(default)]
    pub density_decoded: f64,
    /// Seconds spent building the occupancy grids before this step (0 on most steps).
    #[serde(default)]
    pub grid_seconds: f64,
    /// Where the step's time went (measured by `bench pretrain`; not logged).
    #[serde(skip)]
    pub stages: StepStages,
}

/// Seconds of one step's stages, in the order they run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepStages {
    /// Drawing the views and pixels and placing every ray's samples.
    pub sample: f64,
    /// Leaving out samples in empty cells and behind opaque ones (the termination pass).
    pub skip: f64,
    /// The colour loss's forward and backward pass on the kept samples.
    pub gradients: f64,
    /// The grasp terms and the optimiser's update.
    pub update: f64,
}

impl StepStages {
    /// The stages' sum.
    pub fn total(&self) -> f64 {
        self.sample + self.skip + self.gradients + self.update
    }
}

fn all_kept() -> f64 {
    1.0
}

/// PSNR of a mean squared error of values in [0, 1].
pub fn psnr_of_mse(mse: f64) -> f64 {
    -10.0 * mse.max(1e-12).log10()
}

const CHECKPOINT_FORMAT: &str = "nerfgrasp-checkpoint";
const CHECKPOINT_VERSION: &str = "1";

/// Everything needed to continue training.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// Steps done.
    pub step: usize,
    /// The decoders now.
    pub params: DecoderParams,
    /// The latent table now, objects × D, row-major.
    pub latents: Vec<f32>,
    /// RMSprop state of the decoders.
    pub decoder_opt: RmsProp,
    /// RMSprop state of the latents.
    pub latent_opt: RmsProp,
    /// Wall seconds of training so far.
    pub elapsed: f64,
    /// What the occupancy grids now in use were built from (`None`: none built yet).
    pub grid_source: Option<GridSource>,
}

/// The decoders and latents as they were at the step the occupancy grids were built, kept so
/// that a resumed run builds the grids the uninterrupted run used.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSource {
    /// The step they were taken at.
    pub step: usize,
    /// The decoders then.
    pub params: DecoderParams,
    /// The latent table then.
    pub latents: Vec<f32>,
}

impl GridSource {
    /// One grid per training object (in their order, as the batches index latents).
    fn grids(&self, objects: &[TrainObject], config: &OccupancyConfig) -> Vec<OccupancyGrid> {
        let kernel = CpuDecoder::new(&self.params);
        let dim = self.params.config.latent_dim;
        let field = kernel.bind(&self.latents.chunks_exact(dim).collect::<Vec<_>>());
        objects
            .iter()
            .enumerate()
            .map(|(o, object)| {
                OccupancyGrid::build(&field, o as u32, &object.placed().volume, config)
            })
            .collect()
    }
}

impl TrainState {
    fn save(&self, path: &Path, config: &PretrainConfig, ids: &[String]) -> Result<()> {
        let mut file = TensorFile::new(CHECKPOINT_FORMAT, CHECKPOINT_VERSION);
        file.metadata.insert("step".into(), self.step.to_string());
        file.metadata
            .insert("elapsed".into(), self.elapsed.to_string());
        file.metadata.insert(
            "config".into(),
            serde_json::to_string(config).expect("config serialises"),
        );
        file.metadata.insert(
            "ids".into(),
            serde_json::to_string(ids).expect("ids serialise"),
        );
        let n = self.params.num_params();
        file.insert("decoder", vec![n], self.params.flatten());
        file.insert(
            "decoder_square_avg",
            vec![n],
            self.decoder_opt.square_avg.clone(),
        );
        file.insert("latents", vec![self.latents.len()], self.latents.clone());
        file.insert(
            "latents_square_avg",
            vec![self.latents.len()],
            self.latent_opt.square_avg.clone(),
        );
        if let Some(source) = &self.grid_source {
            file.metadata
                .insert("grid_step".into(), source.step.to_string());
            file.insert("grid_decoder", vec![n], source.params.flatten());
            file.insert(
                "grid_latents",
                vec![source.latents.len()],
                source.latents.clone(),
            );
        }
        file.save(path)
    }

    fn load(path: &Path, config: &PretrainConfig, ids: &[String]) -> Result<Self> {
        let file = TensorFile::load(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION)?;
        let bad = |message: String| Error::Weights {
            path: path.to_path_buf(),
            message,
        };
        let stored: PretrainConfig = serde_json::from_str(file.meta("config").map_err(bad)?)
            .map_err(|e| bad(format!("config: {e}")))?;
        // The step count only says where to stop, so a run can be extended or cut short; the
        // background may change, so that a run made on white is fine-tuned on random ones; the
        // occupancy grids and termination may be turned on or changed, so that a run goes on
        // faster.
        let same = PretrainConfig {
            steps: config.steps,
            background: config.background,
            occupancy: config.occupancy,
            occupancy_every: config.occupancy_every,
            termination: config.termination,
            ..stored
        };
        if same != *config {
            return Err(bad("the checkpoint was made with other settings; resume with the same options (--steps may differ) or start a new --out".into()));
        }
        let stored_ids: Vec<String> = serde_json::from_str(file.meta("ids").map_err(bad)?)
            .map_err(|e| bad(format!("ids: {e}")))?;
        if stored_ids != ids {
            return Err(bad(
                "the checkpoint was made for other training objects".into()
            ));
        }
        let mut params = DecoderParams::zeros(config.field);
        let n = params.num_params();
        params.unflatten(file.tensor("decoder", &[n]).map_err(bad)?);
        let m = ids.len() * config.field.latent_dim;
        let mut decoder_opt = RmsProp::new(n, config.lr_decoder);
        decoder_opt.square_avg = file
            .tensor("decoder_square_avg", &[n])
            .map_err(bad)?
            .to_vec();
        let mut latent_opt = RmsProp::new(m, config.lr_latent);
        latent_opt.square_avg = file
            .tensor("latents_square_avg", &[m])
            .map_err(bad)?
            .to_vec();
        Ok(TrainState {
            step: file
                .meta("step")
                .map_err(bad)?
                .parse()
                .map_err(|e| bad(format!("step: {e}")))?,
            params,
            latents: file.tensor("latents", &[m]).map_err(bad)?.to_vec(),
            grid_source: match file.metadata.get("grid_step") {
                None => None,
                Some(step) => {
                    let mut params = DecoderParams::zeros(config.field);
                    params.unflatten(file.tensor("grid_decoder", &[n]).map_err(bad)?);
                    Some(GridSource {
                        step: step.parse().map_err(|e| bad(format!("grid_step: {e}")))?,
                        params,
                        latents: file.tensor("grid_latents", &[m]).map_err(bad)?.to_vec(),
                    })
                }
            },
            decoder_opt,
            latent_opt,
            elapsed: file.meta("elapsed").map_err(bad)?.parse().unwrap_or(0.0),
        })
    }
}

/// The settings a checkpoint was made with, and the step it holds.
pub fn checkpoint_config(path: &Path) -> Result<(PretrainConfig, usize)> {
    let file = TensorFile::load(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION)?;
    let bad = |message: String| Error::Weights {
        path: path.to_path_buf(),
        message,
    };
    let config = serde_json::from_str(file.meta("config").map_err(bad)?)
        .map_err(|e| bad(format!("config: {e}")))?;
    let step = file
        .meta("step")
        .map_err(bad)?
        .parse()
        .map_err(|e| bad(format!("step: {e}")))?;
    Ok((config, step))
}

/// The `pretrain` job.
pub struct PretrainJob {
    /// The dataset folder.
    pub dataset: PathBuf,
    /// The output folder: checkpoint, log and finally the model.
    pub out: PathBuf,
    /// The run's settings.
    pub config: PretrainConfig,
    /// Recorded in `model.json`.
    pub command: String,
}

impl PretrainJob {
    fn checkpoint_path(&self) -> PathBuf {
        self.out.join("checkpoint.safetensors")
    }

    fn log_path(&self) -> PathBuf {
        self.out.join("train_log.jsonl")
    }

    /// Train (or, with `resume`, continue from the last checkpoint). `on_step` sees every
    /// step's figures and may return `false` to stop after writing a checkpoint. Returns the
    /// model when all steps are done.
    pub fn run(
        &self,
        resume: bool,
        on_step: &dyn Fn(&StepReport) -> bool,
    ) -> Result<Option<Model>> {
        let c = &self.config;
        c.validate()?;
        let manifest = DatasetManifest::load(&self.dataset)?;
        let _lock = crate::job::JobLock::acquire(&self.out, "pretrain")?;
        let ids = manifest.split.train.clone();
        if ids.is_empty() {
            return Err(Error::invalid(
                "split.train",
                format!("{} has no training objects", self.dataset.display()),
            ));
        }
        let objects: Vec<TrainObject> = ids
            .iter()
            .map(|id| TrainObject::load(&self.dataset, id, c.grasps))
            .collect::<Result<_>>()?;
        let dim = c.field.latent_dim;
        let mut state = if resume && self.checkpoint_path().exists() {
            let state = TrainState::load(&self.checkpoint_path(), c, &ids)?;
            truncate_log(&self.log_path(), state.step)?;
            state
        } else {
            if self.checkpoint_path().exists() && !resume {
                return Err(Error::invalid(
                    "--out",
                    format!(
                        "{} already holds a training run; pass --resume to continue it or choose another --out",
                        self.out.display()
                    ),
                ));
            }
            std::fs::create_dir_all(&self.out).map_err(|e| Error::io(&self.out, e))?;
            let mut rng = Rng::new(c.seed ^ 0x1A7E);
            let _ = std::fs::remove_file(self.log_path());
            TrainState {
                step: 0,
                params: DecoderParams::init(c.field, c.seed)?,
                latents: (0..ids.len() * dim)
                    .map(|_| rng.normal() * c.latent_init_std)
                    .collect(),
                decoder_opt: RmsProp::new(DecoderParams::zeros(c.field).num_params(), c.lr_decoder),
                latent_opt: RmsProp::new(ids.len() * dim, c.lr_latent),
                elapsed: 0.0,
                grid_source: None,
            }
        };
        if state.step > c.steps {
            return Err(Error::invalid(
                "--steps",
                format!(
                    "the checkpoint is at step {}, past the {} asked for",
                    state.step, c.steps
                ),
            ));
        }
        if resume && state.step == c.steps && self.out.join("model.json").exists() {
            // Already finished: the model on disk is this run's; rewriting it would lose its
            // final figures, which only the last step knew.
            return Err(Error::invalid(
                "--resume",
                format!(
                    "{} already finished all {} steps; pass a larger --steps to train on",
                    self.out.display(),
                    c.steps
                ),
            ));
        }
        let validation = ValidationSet::new(&objects, c);
        let mut cache = ViewCache::for_objects(&objects);
        // Every training view decoded up front when they all fit: steps then never wait on an
        // image, and a broken one fails the run before its first step rather than hours in.
        let views: Vec<(usize, usize)> = objects
            .iter()
            .enumerate()
            .flat_map(|(o, object)| (0..training_views(object, c)).map(move |v| (o, v)))
            .collect();
        if views.len() <= cache.capacity() {
            cache.preload(&objects, &views)?;
        }
        let mut last = None;
        let mut grids: Option<(usize, Vec<OccupancyGrid>)> = None;
        let mut grid_seconds = 0.0;
        while state.step < c.steps {
            let started = Instant::now();
            if let Some(occupancy) = &c.occupancy {
                let due = state.step.is_multiple_of(c.occupancy_every);
                if due || state.grid_source.is_none() {
                    state.grid_source = Some(GridSource {
                        step: state.step,
                        params: state.params.clone(),
                        latents: state.latents.clone(),
                    });
                }
                if let Some(source) = &state.grid_source
                    && grids.as_ref().is_none_or(|(step, _)| *step != source.step)
                {
                    let building = Instant::now();
                    grids = Some((source.step, source.grids(&objects, occupancy)));
                    grid_seconds = building.elapsed().as_secs_f64();
                }
            }
            let in_use = grids.as_ref().map(|(_, g)| g.as_slice());
            let report = self.step(&objects, &mut state, &mut cache, in_use)?;
            state.elapsed += started.elapsed().as_secs_f64();
            let validate = !validation.is_empty()
                && (state.step.is_multiple_of(c.validate_every.max(1)) || state.step == c.steps);
            let report = StepReport {
                seconds: state.elapsed,
                grid_seconds: std::mem::take(&mut grid_seconds),
                val_psnr: if validate {
                    Some(validation.psnr(&objects, &state, c, &mut cache)?)
                } else {
                    None
                },
                ..report
            };
            // A step that rebuilt the grids is logged too, so that `grid_seconds` reaches the log.
            if state.step.is_multiple_of(c.log_every)
                || state.step == c.steps
                || report.val_psnr.is_some()
                || report.grid_seconds > 0.0
            {
                append_log(&self.log_path(), &report)?;
            }
            let keep_going = on_step(&report);
            if state.step.is_multiple_of(c.checkpoint_every) || state.step == c.steps || !keep_going
            {
                state.save(&self.checkpoint_path(), c, &ids)?;
            }
            last = Some(report);
            if !keep_going {
                return Ok(None);
            }
        }
        let model = Model {
            params: state.params.clone(),
            latents: LatentTable {
                ids: ids.clone(),
                dim,
                codes: state.latents.clone(),
            },
        };
        let last = last.unwrap_or(StepReport {
            step: state.step,
            loss: 0.0,
            rgb: 0.0,
            grasp_score: 0.0,
            grasp_rotation: 0.0,
            psnr: 0.0,
            seconds: state.elapsed,
            val_psnr: None,
            kept: 1.0,
            density_decoded: 0.0,
            grid_seconds: 0.0,
            stages: StepStages::default(),
        });
        let record = ModelRecord {
            dataset: self.dataset.display().to_string(),
            steps: c.steps,
            seed: c.seed,
            command: self.command.clone(),
            final_loss: last.loss,
            final_psnr: last.psnr,
            training_seconds: state.elapsed,
        };
        model.save(&self.out, &record)?;
        crate::io::save_json(self.out.join("pretrain_config.json"), c)?;
        Ok(Some(model))
    }

    /// One optimisation step, leaving out samples in the empty cells of `grids` (one per
    /// object).
    fn step(
        &self,
        objects: &[TrainObject],
        state: &mut TrainState,
        cache: &mut ViewCache,
        grids: Option<&[OccupancyGrid]>,
    ) -> Result<StepReport> {
        let c = &self.config;
        let dim = c.field.latent_dim;
        let mut rng = Rng::stream(c.seed, state.step as u64);
        let mut clock = Instant::now();
        let mut lap = || {
            let now = Instant::now();
            let took = now.duration_since(clock).as_secs_f64();
            clock = now;
            took
        };
        let mut stages = StepStages::default();
        let kernel = CpuDecoder::new(&state.params);
        let per_image = c.rays_per_step.div_ceil(c.images_per_step);
        let mut batch = RayBatch::with_capacity(c.samples_per_ray, per_image * c.images_per_step);
        // The views drawn in turn, those not cached decoded in parallel, and their rays placed
        // in parallel, each image from its own stream so that the batch does not depend on
        // scheduling.
        let draws: Vec<(usize, usize, u64)> = (0..c.images_per_step)
            .map(|_| {
                let object = rng.below(objects.len());
                let view = rng.below(training_views(&objects[object], c));
                (object, view, rng.next_u64())
            })
            .collect();
        let keys: Vec<(usize, usize)> = draws.iter().map(|&(o, v, _)| (o, v)).collect();
        cache.preload(objects, &keys)?;
        let mut drawn = Vec::with_capacity(draws.len());
        for (object, view, seed) in draws {
            let cached = cache.get(objects, object, view)?;
            if !cached.pixels.is_empty() {
                drawn.push((object, view, cached, seed));
            }
        }
        let placed: Vec<_> = drawn
            .par_iter()
            .map(|(object, view, cached, seed)| {
                let mut rng = Rng::new(*seed);
                let camera = objects[*object].frames[*view].camera;
                let (rays, targets, backgrounds) =
                    sample_pixels(&camera, cached, per_image, c.background, &mut rng);
                let volumes = [objects[*object].placed()];
                let mut placement = Placement::Stratified(&mut rng);
                let placed = place_samples(&rays, &volumes, c.samples_per_ray, &mut placement);
                (placed, targets, backgrounds)
            })
            .collect();
        let mut present = Vec::with_capacity(drawn.len());
        for (&(object, ..), (placed, targets, backgrounds)) in drawn.iter().zip(placed) {
            batch.push_placed(placed, &targets, &backgrounds, &[object as u32]);
            present.push(object);
        }
        let sampled = batch.volume.len();
        stages.sample = lap();
        let mut density_decoded = 0;
        if grids.is_some() || c.termination > 0.0 {
            let mut keep = match grids {
                Some(grids) => batch.occupied(grids),
                None => vec![true; sampled],
            };
            if c.termination > 0.0 {
                let field = kernel.bind(&state.latents.chunks_exact(dim).collect::<Vec<_>>());
                density_decoded = batch.terminate(&mut keep, &field, c.termination);
            }
            batch = batch.retain(&keep);
        }
        let kept = batch.volume.len() as f64 / sampled.max(1) as f64;
        stages.skip = lap();
        let wanted = Wanted {
            latents: true,
            decoder: true,
        };
        let rays = batch.num_rays().max(1);
        let mut grads = kernel.radiance_gradients(
            &batch.train_rays(),
            &state.latents,
            1.0 / (3 * rays) as f32,
            wanted,
        );
        let rgb_loss = grads.loss;
        let psnr = psnr_of_mse(grads.squared_error / (3 * rays) as f64);
        stages.gradients = lap();
        let (mut grasp_score, mut grasp_rotation) = (0.0, 0.0);
        if c.grasps && c.grasps_per_step > 0 {
            let labels = sample_grasps(objects, &present, c.grasps_per_step, &mut rng);
            if !labels.volume.is_empty() {
                let view = GraspLabels {
                    volume: &labels.volume,
                    position: &labels.position,
                    score: &labels.score,
                    rotation: &labels.rotation,
                };
                let weights = GraspWeights {
                    lambda: c.lambda,
                    rotation: c.rotation_weight,
                };
                let (g, parts) = kernel.grasp_gradients(&view, &state.latents, weights, wanted);
                grasp_score = parts.score;
                grasp_rotation = parts.rotation;
                grads.add_assign(&g);
            }
        }
        apply(state, &grads, &present, dim);
        state.step += 1;
        stages.update = lap();
        Ok(StepReport {
            step: state.step,
            loss: rgb_loss + grasp_score + f64::from(c.rotation_weight) * grasp_rotation,
            rgb: rgb_loss,
            grasp_score,
            grasp_rotation,
            psnr,
            seconds: 0.0,
            val_psnr: None,
            kept,
            density_decoded: density_decoded as f64 / sampled.max(1) as f64,
            grid_seconds: 0.0,
            stages,
        })
    }
}

/// How many of an object's views are trained on: all but the validation views (an object
/// keeps at least one).
fn training_views(object: &TrainObject, c: &PretrainConfig) -> usize {
    let views = object.frames.len();
    views - c.validation_views.min(views.saturating_sub(1))
}

/// The validation rays: for each validation object, fixed rays of its held-out views.
struct ValidationSet {
    /// (object, view, pixel seed)
    views: Vec<(usize, usize, u64)>,
    rays: usize,
}

impl ValidationSet {
    fn new(objects: &[TrainObject], c: &PretrainConfig) -> Self {
        let n = c.validation_objects.min(objects.len());
        let mut views = Vec::new();
        for k in 0..n {
            let object = k * objects.len() / n;
            for view in training_views(&objects[object], c)..objects[object].frames.len() {
                views.push((object, view, (object * 7919 + view) as u64));
            }
        }
        ValidationSet {
            views,
            rays: c.validation_rays,
        }
    }

    fn is_empty(&self) -> bool {
        self.views.is_empty() || self.rays == 0
    }

    /// PSNR over all validation rays with the current decoder and latents.
    fn psnr(
        &self,
        objects: &[TrainObject],
        state: &TrainState,
        c: &PretrainConfig,
        cache: &mut ViewCache,
    ) -> Result<f64> {
        let kernel = CpuDecoder::new(&state.params);
        let dim = c.field.latent_dim;
        let (mut error, mut values) = (0.0f64, 0usize);
        for &(object, view, seed) in &self.views {
            let cached = cache.get(objects, object, view)?;
            if cached.pixels.is_empty() {
                continue;
            }
            let camera = objects[object].frames[view].camera;
            let mut rng = Rng::new(seed);
            // On white whatever the run trains on, so that validation PSNRs of runs compare.
            let (rays, targets, _) =
                sample_pixels(&camera, &cached, self.rays, Background::White, &mut rng);
            let latent = &state.latents[object * dim..(object + 1) * dim];
            let field = kernel.bind(&[latent]);
            let colors = crate::render::render_rays_serial(
                &[objects[object].placed()],
                &field,
                &rays,
                [1.0; 3],
                c.samples_per_ray,
            );
            for (c, t) in colors.iter().zip(&targets) {
                for (a, b) in c.rgb.iter().zip(t) {
                    error += f64::from(a - b).powi(2);
                }
                values += 3;
            }
        }
        Ok(psnr_of_mse(error / values.max(1) as f64))
    }
}

/// Grasp labels drawn uniformly from the labels of the objects in a step.
struct SampledGrasps {
    volume: Vec<u32>,
    position: Vec<Vec3>,
    score: Vec<f32>,
    rotation: Vec<Mat3>,
}

fn sample_grasps(
    objects: &[TrainObject],
    present: &[usize],
    count: usize,
    rng: &mut Rng,
) -> SampledGrasps {
    let mut out = SampledGrasps {
        volume: Vec::new(),
        position: Vec::new(),
        score: Vec::new(),
        rotation: Vec::new(),
    };
    let with_labels: Vec<usize> = present
        .iter()
        .copied()
        .filter(|&o| !objects[o].grasps.is_empty())
        .collect();
    if with_labels.is_empty() {
        return out;
    }
    for _ in 0..count {
        let o = with_labels[rng.below(with_labels.len())];
        let g = objects[o].grasps[rng.below(objects[o].grasps.len())];
        out.volume.push(o as u32);
        out.position.push(g.position);
        out.score.push(g.score);
        out.rotation.push(g.rotation);
    }
    out
}

/// RMSprop on the decoder and on the latents of the objects in the step.
fn apply(state: &mut TrainState, grads: &Gradients, present: &[usize], dim: usize) {
    let mut flat = state.params.flatten();
    let g = grads
        .decoder
        .as_ref()
        .expect("decoder gradients were wanted")
        .flatten();
    state.decoder_opt.step(&mut flat, &g);
    state.params.unflatten(&flat);
    let mut rows = present.to_vec();
    rows.sort_unstable();
    rows.dedup();
    state
        .latent_opt
        .step_rows(&mut state.latents, &grads.latents, dim, &rows);
}

fn append_log(path: &Path, report: &StepReport) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    writeln!(
        file,
        "{}",
        serde_json::to_string(report).expect("report serialises")
    )
    .map_err(|e| Error::io(path, e))
}

/// Drop log lines past `step` (written after the checkpoint a killed run resumes from).
fn truncate_log(path: &Path, step: usize) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text = String::from_utf8_lossy(&crate::io::read(path)?).into_owned();
    let kept: String = text
        .lines()
        .filter(|l| serde_json::from_str::<StepReport>(l).is_ok_and(|r| r.step <= step))
        .map(|l| format!("{l}\n"))
        .collect();
    crate::io::write_bytes_atomic(path, kept.as_bytes())
}

/// The training log, in order.
pub fn read_log(path: impl AsRef<Path>) -> Result<Vec<StepReport>> {
    crate::io::read_jsonl(path)
}

#[cfg(test)]
mod tests;
