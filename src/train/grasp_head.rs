//! Training the grasp head Φ alone on a pre-trained model: the backbone, the radiance heads and
//! the latents stay as they are, and only Φ's own layers learn from the grasp labels.
//!
//! Why a stage of its own: at test time Φ reads a latent fitted to pixels, never one shaped by
//! grasp labels, and labels are far slower to make than views. Training Φ after the radiance
//! decoder lets labels (of any gripper) arrive later and costs seconds, not hours. Labelled
//! training objects are split: some are held out, and the validation figures (the held-out
//! losses and the true score of the labelled candidate Φ ranks first) say whether a setting
//! generalises to shoes Φ has not seen.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use super::model::{Model, ModelRecord};
use super::optim::RmsProp;
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::field::cpu::backward::Wanted;
use crate::field::cpu::grasp::{GraspLabels, GraspWeights};
use crate::field::{DecoderParams, DenseParams};
use crate::grasp::Grasp;
use crate::grasp::annotate::GraspFile;
use crate::rng::Rng;

/// Settings of a grasp-head run; stored beside the model it writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspHeadConfig {
    /// Optimisation steps.
    pub steps: usize,
    /// Labelled grasps drawn per step.
    pub grasps_per_step: usize,
    /// RMSprop learning rate of Φ.
    pub lr: f32,
    /// Weight of over-prediction in the score loss (the paper's λ ≪ 1).
    pub lambda: f32,
    /// Weight of the rotation loss (the paper: 1).
    pub rotation_weight: f32,
    /// Start Φ from fresh weights (true) or from the model's own.
    pub reinit: bool,
    /// Labelled training objects held out of training and scored.
    pub validation_objects: usize,
    /// Use only the first this-many labelled training objects (a fixed set while labelling
    /// goes on); `None`: all.
    #[serde(default)]
    pub max_objects: Option<usize>,
    /// Steps between validations (and at the last step).
    pub validate_every: usize,
    /// Seed of the fresh weights and of each step's grasps.
    pub seed: u64,
}

impl Default for GraspHeadConfig {
    fn default() -> Self {
        GraspHeadConfig {
            steps: 4000,
            grasps_per_step: 512,
            lr: 1e-3,
            lambda: 0.01,
            rotation_weight: 1.0,
            reinit: true,
            validation_objects: 16,
            max_objects: None,
            validate_every: 250,
            seed: 0,
        }
    }
}

impl GraspHeadConfig {
    /// Check the settings: steps, grasps per step and the interval at least 1, the rates and
    /// weights finite and not negative.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.grasps_per_step == 0 || self.validate_every == 0 {
            return Err(Error::invalid(
                "grasp head",
                "steps, grasps per step and the validation interval must be at least 1",
            ));
        }
        let positive = |name: &str, v: f32| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    name,
                    format!("{v} is not a finite value ≥ 0"),
                ))
            }
        };
        positive("--lr", self.lr)?;
        positive("--lambda", self.lambda)?;
        positive("--rotation-weight", self.rotation_weight)
    }
}

/// Validation figures of one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadValidation {
    /// Score loss on the held-out objects' labels.
    pub score_loss: f64,
    /// Rotation loss on the held-out objects' labels.
    pub rotation_loss: f64,
    /// Mean over held-out objects of the true score of the candidate Φ ranks first.
    pub top1_label_score: f64,
    /// The same for the mean of its first five.
    pub top5_label_score: f64,
    /// What a perfect ranking would reach (the best label's score), for scale.
    pub oracle_top1: f64,
    /// What a random ranking reaches (the mean label score).
    pub random: f64,
}

/// One logged step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadStep {
    /// The step, from 1.
    pub step: usize,
    /// The step's score loss on its batch.
    pub score_loss: f64,
    /// The step's rotation loss on its batch.
    pub rotation_loss: f64,
    /// Wall seconds since training started.
    pub seconds: f64,
    /// Held-out figures, on validation steps only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<HeadValidation>,
}

/// What a finished run writes beside the model (`grasp_head.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadRecord {
    /// The model Φ was trained on (its folder).
    pub source_model: String,
    /// The dataset folder.
    pub dataset: String,
    /// File name of the labels in each object folder.
    pub labels: String,
    /// The settings it ran with.
    pub config: GraspHeadConfig,
    /// Objects trained on.
    pub train_objects: usize,
    /// Labelled grasps of those objects.
    pub train_labels: usize,
    /// Ids of the held-out objects.
    pub validation_objects: Vec<String>,
    /// The last step's figures.
    pub last: HeadStep,
}

/// Labels of one training object, with its row in the latent table.
struct Labelled {
    id: String,
    row: u32,
    grasps: Vec<Grasp>,
}

/// The `grasps train` job.
pub struct GraspHeadJob {
    /// The model whose latents and Ψ Φ is trained on (its folder).
    pub model: PathBuf,
    /// The dataset folder with the labels.
    pub dataset: PathBuf,
    /// File name of the labels in each object folder (`annotate::labels_file_name`).
    pub labels: String,
    /// Where the model with the new Φ is written.
    pub out: PathBuf,
    /// The run's settings.
    pub config: GraspHeadConfig,
    /// The command line, appended to the model's record.
    pub command: String,
}

impl GraspHeadJob {
    /// Train Φ and write the model (the source's files with Φ replaced) to `out`. `on_step`
    /// sees every step. Returns the last step's figures.
    pub fn run(&self, on_step: &dyn Fn(&HeadStep)) -> Result<HeadStep> {
        let c = &self.config;
        c.validate()?;
        let source = &self.model;
        let mut model = Model::load(source, None)?;
        let mut labelled = self.load_labels(&model)?;
        labelled.truncate(c.max_objects.unwrap_or(usize::MAX));
        let held = c.validation_objects.min(labelled.len().saturating_sub(1));
        let (validation, train) = split(labelled, held);
        let train_labels: usize = train.iter().map(|o| o.grasps.len()).sum();
        if train_labels == 0 {
            return Err(Error::invalid(
                "labels",
                format!(
                    "no {} labels of physics version {} to train on in {} (label the training split first: `nerfgrasp grasps annotate --split train`, which also makes older labels again)",
                    self.labels,
                    crate::physics::PHYSICS_VERSION,
                    self.dataset.display()
                ),
            ));
        }
        if c.reinit {
            let fresh = DecoderParams::init(model.params.config, c.seed)?;
            model.params.grasp = fresh.grasp;
        }
        let mut flat = head_flatten(&model.params.grasp);
        let mut opt = RmsProp::new(flat.len(), c.lr);
        let weights = GraspWeights {
            lambda: c.lambda,
            rotation: c.rotation_weight,
        };
        let wanted = Wanted {
            latents: false,
            decoder: true,
        };
        std::fs::create_dir_all(&self.out).map_err(|e| Error::io(&self.out, e))?;
        let log_path = self.out.join("grasp_head_log.jsonl");
        let mut log = Vec::new();
        let started = Instant::now();
        let mut last = None;
        for step in 1..=c.steps {
            let mut rng = Rng::stream(c.seed ^ 0x6AA5, step as u64);
            let batch = sample(&train, c.grasps_per_step, &mut rng);
            let kernel = CpuDecoder::new(&model.params);
            let (grads, parts) =
                kernel.grasp_gradients(&batch.view(), &model.latents.codes, weights, wanted);
            let grads = grads
                .decoder
                .ok_or_else(|| Error::invalid("grasp head", "the kernel gave no gradients"))?;
            opt.step(&mut flat, &head_flatten(&grads.grasp));
            head_unflatten(&mut model.params.grasp, &flat);
            let validate = step % c.validate_every == 0 || step == c.steps;
            let report = HeadStep {
                step,
                score_loss: parts.score,
                rotation_loss: parts.rotation,
                seconds: started.elapsed().as_secs_f64(),
                validation: if validate && !validation.is_empty() {
                    Some(validate_head(&model, &validation, weights))
                } else {
                    None
                },
            };
            if validate || step % 25 == 0 {
                log.push(
                    serde_json::to_string(&report)
                        .map_err(|e| Error::invalid("grasp head", format!("log line: {e}")))?,
                );
            }
            on_step(&report);
            last = Some(report);
        }
        let last = last.ok_or_else(|| Error::invalid("--steps", "no steps were run"))?;
        let mut text = String::new();
        for line in &log {
            text.push_str(line);
            text.push('\n');
        }
        crate::io::write_bytes_atomic(&log_path, text.as_bytes())?;
        let mut record = crate::io::load_json::<ModelRecord>(source.join("model.json"))?;
        record.command = format!("{} && {}", record.command, self.command);
        model.save(&self.out, &record)?;
        // Φ reads the same density as before, so the filter's thresholds still hold.
        if *source != self.out {
            for name in ["filter.json", "pretrain_config.json"] {
                let from = source.join(name);
                if from.exists() {
                    crate::io::write_bytes_atomic(self.out.join(name), &crate::io::read(&from)?)?;
                }
            }
        }
        crate::io::save_json(
            self.out.join("grasp_head.json"),
            &HeadRecord {
                source_model: source.display().to_string(),
                dataset: self.dataset.display().to_string(),
                labels: self.labels.clone(),
                config: c.clone(),
                train_objects: train.len(),
                train_labels,
                validation_objects: validation.iter().map(|o| o.id.clone()).collect(),
                last: last.clone(),
            },
        )?;
        Ok(last)
    }

    /// The labels of every training object of the model that has them.
    fn load_labels(&self, model: &Model) -> Result<Vec<Labelled>> {
        let mut out = Vec::new();
        for (row, id) in model.latents.ids.iter().enumerate() {
            let path = self.dataset.join("objects").join(id).join(&self.labels);
            if !path.exists() {
                continue;
            }
            let file = GraspFile::load(&path)?;
            // Labels simulated in other physics say how grasps held there, not here.
            if !file.settings.current_physics() {
                continue;
            }
            let grasps = file.grasps;
            if !grasps.is_empty() {
                out.push(Labelled {
                    id: id.clone(),
                    row: row as u32,
                    grasps,
                });
            }
        }
        Ok(out)
    }
}

/// Hold out `held` objects spread evenly over the list; train on the rest.
fn split(objects: Vec<Labelled>, held: usize) -> (Vec<Labelled>, Vec<Labelled>) {
    let n = objects.len();
    let chosen: Vec<usize> = (0..held).map(|k| k * n / held.max(1)).collect();
    let (mut validation, mut train) = (Vec::new(), Vec::new());
    for (i, o) in objects.into_iter().enumerate() {
        if chosen.contains(&i) {
            validation.push(o);
        } else {
            train.push(o);
        }
    }
    (validation, train)
}

/// Labels in the kernel's layout.
#[derive(Default)]
struct Batch {
    volume: Vec<u32>,
    position: Vec<Vec3>,
    score: Vec<f32>,
    rotation: Vec<Mat3>,
}

impl Batch {
    fn push(&mut self, row: u32, g: &Grasp) {
        self.volume.push(row);
        self.position.push(g.position);
        self.score.push(g.score);
        self.rotation.push(g.rotation);
    }

    fn view(&self) -> GraspLabels<'_> {
        GraspLabels {
            volume: &self.volume,
            position: &self.position,
            score: &self.score,
            rotation: &self.rotation,
        }
    }
}

/// `count` labels drawn uniformly over objects, then over each object's labels (every shoe
/// weighs the same, whatever number of clear candidates it had).
fn sample(objects: &[Labelled], count: usize, rng: &mut Rng) -> Batch {
    let mut batch = Batch::default();
    for _ in 0..count {
        let o = &objects[rng.below(objects.len())];
        batch.push(o.row, &o.grasps[rng.below(o.grasps.len())]);
    }
    batch
}

/// Held-out losses and ranking figures.
fn validate_head(model: &Model, objects: &[Labelled], weights: GraspWeights) -> HeadValidation {
    let kernel = CpuDecoder::new(&model.params);
    let mut batch = Batch::default();
    for o in objects {
        for g in &o.grasps {
            batch.push(o.row, g);
        }
    }
    let (_, loss) = kernel.grasp_gradients(
        &batch.view(),
        &model.latents.codes,
        weights,
        Wanted {
            latents: false,
            decoder: false,
        },
    );
    let predicted = kernel.grasp_predict(&batch.volume, &batch.position, &model.latents.codes);
    let (mut top1, mut top5, mut oracle, mut random) = (0.0, 0.0, 0.0, 0.0);
    let mut offset = 0;
    for o in objects {
        let n = o.grasps.len();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| predicted[offset + b].0.total_cmp(&predicted[offset + a].0));
        let truth = |i: usize| f64::from(o.grasps[i].score);
        top1 += truth(order[0]);
        top5 += order.iter().take(5).map(|&i| truth(i)).sum::<f64>() / n.min(5) as f64;
        oracle += (0..n).map(truth).fold(0.0, f64::max);
        random += (0..n).map(truth).sum::<f64>() / n as f64;
        offset += n;
    }
    let k = objects.len().max(1) as f64;
    HeadValidation {
        score_loss: loss.score,
        rotation_loss: loss.rotation,
        top1_label_score: top1 / k,
        top5_label_score: top5 / k,
        oracle_top1: oracle / k,
        random: random / k,
    }
}

fn head_flatten(layers: &[DenseParams; 3]) -> Vec<f32> {
    layers
        .iter()
        .flat_map(|l| l.weight.iter().chain(&l.bias).copied())
        .collect()
}

fn head_unflatten(layers: &mut [DenseParams; 3], values: &[f32]) {
    let mut offset = 0;
    for l in layers {
        let (w, b) = (l.weight.len(), l.bias.len());
        l.weight.copy_from_slice(&values[offset..offset + w]);
        l.bias.copy_from_slice(&values[offset + w..offset + w + b]);
        offset += w + b;
    }
}

/// Read a `grasp_head_log.jsonl`.
pub fn read_log(path: impl AsRef<Path>) -> Result<Vec<HeadStep>> {
    crate::io::read_jsonl(path)
}

#[cfg(test)]
mod tests;
