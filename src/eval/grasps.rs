//! `eval grasps`: the paper's grasp protocol. Per test object, a latent is fitted from one image
//! (decoders frozen; no grasp labels at test time), grasps are proposed on the grid and passed
//! through the collision filter, and the top 1 and top 5 are executed in the grasp-physics
//! trials on the ground-truth object. Top-1 success is whether the best grasp holds; top-5 is
//! the fraction of the five that hold (a missing proposal counts as a failure). The unfiltered
//! ranking is the ablation. Also here: choosing the filter's thresholds on training objects.
//!
//! With `diagnose`, rows that say where the percent goes: the label ceiling (does an object
//! have a labelled grasp that holds?), the grasp head's ceiling (training objects with their
//! pre-trained latents, no fitting), the fitting cost (the same objects fitted from one view),
//! and test objects fitted from several views. Every row counts the executed grasps whose open
//! gripper starts inside the true object, and inside the fitted shape (the filter's view).

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cached;
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::grasp::annotate::{GraspFile, labels_file_name, object_dir_parts};
use crate::grasp::filter::{FilterCalibration, FilterConfig, GraspFilter, GripperClouds};
use crate::grasp::gripper::Gripper;
use crate::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES, propose_in_scene};
use crate::grasp::propose::{
    Proposal, ProposalConfig, ProposalObject, grid_proposals, top_proposals,
};
use crate::grasp::refine::{RefineConfig, refine};
use crate::grasp::rehearsal::RehearsalConfig;
use crate::grasp::trial::{GraspObject, TrialConfig, verify};
use crate::grasp::{Grasp, filter::FilterVerdict};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::train::data::TrainObject;
use crate::train::fit::FitConfig;
use crate::train::model::Model;

/// Settings of `eval grasps`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspEvalConfig {
    /// The input view of every test object.
    pub input_view: usize,
    /// How each test object's latent is fitted from its input view.
    pub fit: FitConfig,
    /// How grasps are proposed on the fitted object.
    pub proposal: ProposalConfig,
    /// The collision filter on the fitted shape.
    pub filter: FilterConfig,
    /// Perturbed physics trials per executed grasp…
    pub trials: usize,
    /// …and the fraction of them that must hold for the grasp to count as a success.
    pub success_score: f32,
    /// Seed of the trials' perturbations.
    pub seed: u64,
    /// Test objects evaluated, the first in the split's order (`None`: all).
    pub max_objects: Option<usize>,
    /// Also compute the diagnostic rows ([`DiagnosticRow`]).
    #[serde(default)]
    pub diagnose: bool,
    /// The rehearsed row: how many surface candidates are tried on the fitted shape, and in
    /// how many trials.
    #[serde(default)]
    pub rehearsal: RehearsalConfig,
}

/// The top five must be five different grasps: tool centres at least this far apart (metres)
/// on one object. With 0 they are often five copies of one grasp a grid cell apart.
pub const EVAL_MIN_SEPARATION: f32 = 0.03;

/// Input views of the many-view diagnostic row.
pub const DIAGNOSTIC_VIEWS: usize = 4;

/// Bumped when an object's results gain a row, so that cached ones are recomputed.
const EVAL_VERSION: u32 = 5;

/// Training objects in the diagnostic rows (as many as the paper's test split).
pub const DIAGNOSTIC_TRAIN_OBJECTS: usize = 16;

impl GraspEvalConfig {
    /// What a cached object was computed with (the object limit changes none of them).
    fn cache_key(&self) -> Self {
        GraspEvalConfig {
            max_objects: None,
            diagnose: false,
            ..self.clone()
        }
    }

    /// The defaults, with `filter` (the model's calibrated filter).
    pub fn new(filter: FilterConfig) -> Self {
        GraspEvalConfig {
            input_view: 0,
            fit: FitConfig::default(),
            proposal: ProposalConfig {
                min_separation: EVAL_MIN_SEPARATION,
                ..ProposalConfig::default()
            },
            filter,
            trials: 50,
            success_score: 0.5,
            seed: 0,
            max_objects: None,
            diagnose: false,
            rehearsal: RehearsalConfig::default(),
        }
    }
}

/// One ranking's executed grasps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Executed {
    /// Proposals in rank order (object frame = world frame here), with their physics scores.
    pub grasps: Vec<Grasp>,
    /// Each grasp's physics score: the fraction of its perturbed trials that held.
    pub physics_scores: Vec<f32>,
    /// What the collision filter measured of each grasp, where it ran.
    pub filter: Vec<Option<FilterVerdict>>,
    /// Whether the open gripper at the grasp pose already intersects the true object's collider.
    #[serde(default)]
    pub starts_in_object: Vec<bool>,
    /// Whether the fitted shape says so: the open gripper's density sum exceeds `T_open`.
    #[serde(default)]
    pub starts_in_fitted: Vec<bool>,
    /// Each grasp's score when it was rehearsed on the fitted shape.
    #[serde(default)]
    pub rehearsal: Vec<Option<f32>>,
    /// Each grasp's score when it was rehearsed among the fitted neighbours.
    #[serde(default)]
    pub clutter: Vec<Option<f32>>,
}

impl Executed {
    fn successes(&self, k: usize, success: f32) -> f64 {
        self.physics_scores
            .iter()
            .take(k)
            .filter(|&&s| s >= success)
            .count() as f64
    }
    /// Whether the best grasp held.
    pub fn top1(&self, success: f32) -> f64 {
        self.successes(1, success)
    }
    /// Fraction of the top `k` that held, missing proposals counting as failures.
    pub fn top_k(&self, k: usize, success: f32) -> f64 {
        self.successes(k, success) / k as f64
    }
}

/// One test object's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectGrasps {
    /// The object's id.
    pub object: String,
    /// The fit's PSNR on its input views; `None` for pre-trained latents, which are not fitted.
    pub fit_psnr: Option<f64>,
    /// The grid's proposals, collision-filtered (the paper's row).
    pub filtered: Executed,
    /// The grid's proposals, unfiltered (the ablation).
    pub unfiltered: Executed,
    /// The ablation beyond the paper: the ranking refined with the field's geometry
    /// ([`crate::grasp::refine`]), then filtered.
    #[serde(default)]
    pub refined: Option<Executed>,
    /// Beyond the paper too: candidates drawn on the fitted surface as labels are drawn on
    /// the true one, ranked by Φ ([`crate::grasp::surface`]), then filtered.
    #[serde(default)]
    pub surface: Option<Executed>,
    /// The surface candidates that pass the filter, the best rehearsed on the fitted shape and
    /// ranked by rehearsal and Φ together ([`crate::grasp::rehearsal`]).
    #[serde(default)]
    pub rehearsed: Option<Executed>,
    /// The same without the density filter: the rehearsal, on the fitted shape grown by its
    /// margin, is the only collision check.
    #[serde(default)]
    pub rehearsed_unfiltered: Option<Executed>,
    /// How far the physics collider the grasps were executed on stands proud of the mesh.
    #[serde(default)]
    pub collider: Option<crate::physics::collider::ProudDistance>,
}

/// Success rates of one ranking.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuccessRates {
    /// Fraction of the objects whose best grasp is a success.
    pub top1: f64,
    /// Mean over the objects of the fraction of their top K grasps that are successes, a missing
    /// proposal counting as a failure.
    pub top5: f64,
    /// Mean physics score of the top-1 grasp (the fraction of perturbed trials it held).
    pub top1_score: f64,
    /// Executed grasps, and how many of them start with the open gripper inside the true
    /// object and inside the fitted shape.
    #[serde(default)]
    pub executed: usize,
    /// Of them, those starting inside the true object.
    #[serde(default)]
    pub start_in_object: usize,
    /// Of them, those starting inside the fitted shape.
    #[serde(default)]
    pub start_in_fitted: usize,
}

/// Where an evaluated object's latent comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LatentSource {
    /// Fitted through the frozen decoders from these views (decoders frozen, latent only).
    Fit {
        /// Indices of the object's views fitted from.
        views: Vec<usize>,
    },
    /// The latent pre-training learnt for a training object: the grasp head's ceiling.
    Trained,
}

/// One diagnostic row: a set of objects, where their latents come from, and what it measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticRow {
    /// The row's name (`test, 1 view`, ...).
    pub name: String,
    /// The split its objects come from: `test` or `train`.
    pub split: String,
    /// Where the objects' latents come from.
    pub latents: LatentSource,
    /// Every object's results.
    pub objects: Vec<ObjectGrasps>,
    /// Fraction of the objects with a labelled grasp scoring at least the success score (the
    /// labels' ceiling); `None` where the objects have no labels.
    pub label_ceiling: Option<f64>,
    /// Rates of the filtered ranking.
    pub filtered: SuccessRates,
    /// Rates of the unfiltered ranking.
    pub unfiltered: SuccessRates,
}

/// Everything `eval grasps` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspEvalReport {
    /// The settings it ran with.
    pub config: GraspEvalConfig,
    /// Every test object's results.
    pub objects: Vec<ObjectGrasps>,
    /// Rates of the grid's proposals, collision-filtered.
    pub filtered: SuccessRates,
    /// Rates of the grid's proposals, unfiltered.
    pub unfiltered: SuccessRates,
    /// Rates of the refined ranking (see [`ObjectGrasps::refined`]).
    #[serde(default)]
    pub refined: SuccessRates,
    /// Rates of the surface candidates (see [`ObjectGrasps::surface`]).
    #[serde(default)]
    pub surface: SuccessRates,
    /// Rates of the rehearsed ranking (see [`ObjectGrasps::rehearsed`]).
    #[serde(default)]
    pub rehearsed: SuccessRates,
    /// Rates of the rehearsed ranking without the density filter.
    #[serde(default)]
    pub rehearsed_unfiltered: SuccessRates,
    /// The label ceiling of the test objects.
    #[serde(default)]
    pub label_ceiling: Option<f64>,
    /// The labels' top-5 ceiling of the test objects (`label_top_k_ceiling`).
    #[serde(default)]
    pub label_ceiling_top_k: Option<f64>,
    /// With `diagnose`: the rows that say where the percent goes.
    #[serde(default)]
    pub diagnostics: Vec<DiagnosticRow>,
}

pub(crate) fn rates(rows: &[&Executed], k: usize, success: f32) -> SuccessRates {
    let n = rows.len().max(1) as f64;
    let count = |flags: fn(&Executed) -> &Vec<bool>| {
        rows.iter()
            .map(|e| flags(e).iter().filter(|&&f| f).count())
            .sum()
    };
    SuccessRates {
        executed: rows.iter().map(|e| e.grasps.len()).sum(),
        start_in_object: count(|e| &e.starts_in_object),
        start_in_fitted: count(|e| &e.starts_in_fitted),
        top1: rows.iter().map(|e| e.top1(success)).sum::<f64>() / n,
        top5: rows.iter().map(|e| e.top_k(k, success)).sum::<f64>() / n,
        top1_score: rows
            .iter()
            .map(|e| e.physics_scores.first().copied().unwrap_or(0.0) as f64)
            .sum::<f64>()
            / n,
    }
}

/// Run the evaluation on the dataset's test split; with `out`, finished objects are kept and a
/// rerun skips them.
pub fn evaluate_grasps(
    model: &Model,
    dataset: &Path,
    gripper: &Gripper,
    config: &GraspEvalConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<GraspEvalReport> {
    config.filter.validate()?;
    config.rehearsal.validate()?;
    let _lock = out
        .map(|o| crate::job::JobLock::acquire(o, "eval grasps"))
        .transpose()?;
    let test = super::test_objects(dataset, config.max_objects)?;
    let labels = labels_file_name(&gripper.name);
    let clouds = GripperClouds::sample(gripper, &config.filter)?;
    let eval = |kind: &str, ids: &[String], latents: &LatentSource| -> Result<Vec<ObjectGrasps>> {
        let mut objects = Vec::new();
        for (n, id) in ids.iter().enumerate() {
            progress(&super::Step {
                stage: kind,
                index: n,
                total: ids.len(),
                item: id,
                note: "",
            });
            objects.push(cached(
                out,
                kind,
                id,
                &(
                    config.cache_key(),
                    latents.clone(),
                    model.fingerprint(),
                    gripper.fingerprint(),
                    (
                        EVAL_VERSION,
                        crate::physics::PHYSICS_VERSION,
                        crate::grasp::planner::PLANNER_VERSION,
                    ),
                ),
                || {
                    let latent = object_latent(model, dataset, id, config, latents, out, kind)?;
                    evaluate_object(model, dataset, id, gripper, &clouds, config, latent)
                },
            )?);
        }
        Ok(objects)
    };
    let one_view = LatentSource::Fit {
        views: vec![config.input_view],
    };
    let objects = eval("objects", &test, &one_view)?;
    let k = config.proposal.top_k;
    let test_ceiling = label_ceiling(dataset, &labels, &test, config.success_score)?;
    let test_ceiling_top_k = label_top_k_ceiling(
        dataset,
        &labels,
        &test,
        config.success_score,
        k,
        config.proposal.min_separation,
    )?;
    let mut diagnostics = Vec::new();
    if config.diagnose {
        let train = training_objects(model, dataset, DIAGNOSTIC_TRAIN_OBJECTS)?;
        let train_ceiling = label_ceiling(dataset, &labels, &train, config.success_score)?;
        let views = diagnostic_views(dataset, &test[0], config.input_view)?;
        let rows = [
            (
                "test, 1 view",
                "test",
                &test,
                test_ceiling,
                one_view.clone(),
            ),
            (
                "test, 4 views",
                "test",
                &test,
                test_ceiling,
                LatentSource::Fit { views },
            ),
            (
                "train, pre-trained latents (head ceiling)",
                "train",
                &train,
                train_ceiling,
                LatentSource::Trained,
            ),
            (
                "train, 1 view (fit cost)",
                "train",
                &train,
                train_ceiling,
                one_view.clone(),
            ),
        ];
        for (n, (name, split, ids, ceiling, latents)) in rows.into_iter().enumerate() {
            let objects = if n == 0 {
                objects.clone()
            } else {
                eval(&format!("diagnose/{n}"), ids, &latents)?
            };
            let (filtered, unfiltered) = both_rates(&objects, k, config.success_score);
            diagnostics.push(DiagnosticRow {
                name: name.to_string(),
                split: split.to_string(),
                latents,
                label_ceiling: ceiling,
                objects,
                filtered,
                unfiltered,
            });
        }
    }
    Ok(GraspEvalReport::new(
        config.clone(),
        objects,
        (test_ceiling, test_ceiling_top_k),
        diagnostics,
    ))
}

impl GraspEvalReport {
    /// The report of `objects`, every ranking's rates counted from them.
    fn new(
        config: GraspEvalConfig,
        objects: Vec<ObjectGrasps>,
        (label_ceiling, label_ceiling_top_k): (Option<f64>, Option<f64>),
        diagnostics: Vec<DiagnosticRow>,
    ) -> Self {
        let (k, success) = (config.proposal.top_k, config.success_score);
        let (filtered, unfiltered) = both_rates(&objects, k, success);
        let of = |ranking: fn(&ObjectGrasps) -> Option<&Executed>| {
            let rows: Vec<&Executed> = objects.iter().filter_map(ranking).collect();
            rates(&rows, k, success)
        };
        GraspEvalReport {
            filtered,
            unfiltered,
            refined: of(|o| o.refined.as_ref()),
            surface: of(|o| o.surface.as_ref()),
            rehearsed: of(|o| o.rehearsed.as_ref()),
            rehearsed_unfiltered: of(|o| o.rehearsed_unfiltered.as_ref()),
            label_ceiling,
            label_ceiling_top_k,
            config,
            objects,
            diagnostics,
        }
    }
}

/// `eval rescore`: every grasp an `eval grasps` report executed, executed again in this
/// build's trials on the same true objects (the same trial count and seed): what the report
/// says under other physics, the planning left as it was. The diagnostic rows are left out
/// (their grasps are not rescored); the label ceilings are the report's.
pub fn rescore(
    report: &GraspEvalReport,
    dataset: &Path,
    gripper: &Gripper,
    progress: &dyn Fn(&super::Step),
) -> Result<GraspEvalReport> {
    let config = &report.config;
    let mut objects = report.objects.clone();
    let n = objects.len();
    for (i, o) in objects.iter_mut().enumerate() {
        progress(&super::Step {
            stage: "rescore",
            index: i,
            total: n,
            item: &o.object,
            note: "",
        });
        let (_, parts) = object_dir_parts(&crate::data::dataset::object_dir(dataset, &o.object))?;
        let object = GraspObject::new(parts.shape()?);
        let rankings = [&mut o.filtered, &mut o.unfiltered]
            .into_iter()
            .chain(o.refined.as_mut())
            .chain(o.surface.as_mut())
            .chain(o.rehearsed.as_mut())
            .chain(o.rehearsed_unfiltered.as_mut());
        for executed in rankings {
            executed.physics_scores = verify(
                gripper,
                &object,
                &executed.grasps,
                config.trials,
                config.seed,
                &TrialConfig::default(),
            )?;
        }
    }
    Ok(GraspEvalReport::new(
        config.clone(),
        objects,
        (report.label_ceiling, report.label_ceiling_top_k),
        Vec::new(),
    ))
}

fn both_rates(objects: &[ObjectGrasps], k: usize, success: f32) -> (SuccessRates, SuccessRates) {
    let filtered: Vec<&Executed> = objects.iter().map(|o| &o.filtered).collect();
    let unfiltered: Vec<&Executed> = objects.iter().map(|o| &o.unfiltered).collect();
    (rates(&filtered, k, success), rates(&unfiltered, k, success))
}

/// The first `n` training objects that have a pre-trained latent.
fn training_objects(model: &Model, dataset: &Path, n: usize) -> Result<Vec<String>> {
    let split = crate::data::dataset::DatasetManifest::load(dataset)?.split;
    let ids: Vec<String> = split
        .train
        .into_iter()
        .filter(|id| model.latents.get(id).is_some())
        .take(n)
        .collect();
    if ids.is_empty() {
        return Err(Error::invalid(
            "split.train",
            format!(
                "no training object of {} has a latent in the model",
                dataset.display()
            ),
        ));
    }
    Ok(ids)
}

/// The many-view row's input views: the 1-view row's view and others spread evenly over the
/// object's views (as many as it has, up to [`DIAGNOSTIC_VIEWS`]).
fn diagnostic_views(dataset: &Path, id: &str, input_view: usize) -> Result<Vec<usize>> {
    let frames = TrainObject::load(dataset, id, false)?.frames.len();
    let n = DIAGNOSTIC_VIEWS.min(frames).max(1);
    Ok((0..n)
        .map(|k| (input_view + k * frames / n) % frames)
        .collect())
}

/// The labelled grasps of those of `ids` that have labels.
fn labelled_grasps(dataset: &Path, labels: &str, ids: &[String]) -> Result<Vec<Vec<Grasp>>> {
    let mut out = Vec::new();
    for id in ids {
        let path = crate::data::dataset::object_dir(dataset, id).join(labels);
        if path.exists() {
            // Only labels of this build's physics bound what its trials can hold.
            let file = GraspFile::load(&path)?;
            if file.settings.current_physics() {
                out.push(file.grasps);
            }
        }
    }
    Ok(out)
}

/// Fraction of `ids` with a labelled grasp scoring at least `success`; `None` if none has labels.
fn label_ceiling(
    dataset: &Path,
    labels: &str,
    ids: &[String],
    success: f32,
) -> Result<Option<f64>> {
    let objects = labelled_grasps(dataset, labels, ids)?;
    let holding = objects
        .iter()
        .filter(|grasps| grasps.iter().any(|g| g.score >= success))
        .count();
    Ok((!objects.is_empty()).then(|| holding as f64 / objects.len() as f64))
}

/// The labels' top-k ceiling: the fraction of the `k` slots per object that labelled grasps
/// scoring at least `success`, each `min_separation` from the others, can fill (taken best
/// first). `None` if no object has labels.
fn label_top_k_ceiling(
    dataset: &Path,
    labels: &str,
    ids: &[String],
    success: f32,
    k: usize,
    min_separation: f32,
) -> Result<Option<f64>> {
    let objects = labelled_grasps(dataset, labels, ids)?;
    let filled: usize = objects
        .iter()
        .map(|grasps| distinct_holding(grasps, success, k, min_separation))
        .sum();
    Ok((!objects.is_empty()).then(|| filled as f64 / (k * objects.len()).max(1) as f64))
}

/// How many of `grasps` scoring at least `success`, taken best first, are each
/// `min_separation` from those taken before (at most `k`).
fn distinct_holding(grasps: &[Grasp], success: f32, k: usize, min_separation: f32) -> usize {
    let mut holding: Vec<&Grasp> = grasps.iter().filter(|g| g.score >= success).collect();
    holding.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<&Grasp> = Vec::with_capacity(k);
    for g in holding {
        if kept.len() == k {
            break;
        }
        if kept
            .iter()
            .all(|q| q.position.distance(g.position) >= min_separation)
        {
            kept.push(g);
        }
    }
    kept.len()
}

/// An object's latent for a row: its pre-trained code, or one fitted to its views (kept in
/// `<out>/fits/<kind>/`, see [`super::fitted_latent`]).
fn object_latent(
    model: &Model,
    dataset: &Path,
    id: &str,
    config: &GraspEvalConfig,
    source: &LatentSource,
    out: Option<&Path>,
    kind: &str,
) -> Result<(Vec<f32>, Option<f64>)> {
    match source {
        LatentSource::Trained => {
            let latent = model.latents.get(id).ok_or_else(|| {
                Error::invalid("latents", format!("the model has no latent for {id}"))
            })?;
            Ok((latent.to_vec(), None))
        }
        LatentSource::Fit { views } => {
            super::fitted_latent(model, dataset, id, views, &config.fit, out, kind)
        }
    }
}

fn evaluate_object(
    model: &Model,
    dataset: &Path,
    id: &str,
    gripper: &Gripper,
    clouds: &GripperClouds,
    config: &GraspEvalConfig,
    (latent, fit_psnr): (Vec<f32>, Option<f64>),
) -> Result<ObjectGrasps> {
    let o = TrainObject::load(dataset, id, false)?;
    let volumes = [o.placed()];
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.bind(&[latent.as_slice()]);
    let objects = [ProposalObject {
        pose: Pose::IDENTITY,
        volume: o.record.volume,
        latent: &latent,
    }];
    let density = config.filter.density_source(&volumes, &field)?;
    let filter = GraspFilter {
        clouds,
        config: &config.filter,
        density: density.as_ref(),
    };
    // One ranking serves both the filtered list and the unfiltered ablation.
    let ranked = grid_proposals(
        &decoder,
        &objects,
        config.proposal.resolution,
        gripper.max_opening(),
    )?;
    let k = config.proposal.top_k;
    let (mesh, parts) = object_dir_parts(&crate::data::dataset::object_dir(dataset, id))?;
    let collider = parts.proud_distance(&mesh)?;
    let object = GraspObject::new(parts.shape()?);
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let execute = |proposals: Vec<Proposal>| -> Result<Executed> {
        let grasps: Vec<Grasp> = proposals.iter().map(|p| p.grasp).collect();
        let starts_in_object = grasps
            .iter()
            .map(|g| {
                let palm = gripper.palm_pose(&g.pose()?);
                Ok(gripper.intersects(&palm, open, object.shape.as_ref(), &Pose::IDENTITY))
            })
            .collect::<Result<Vec<bool>>>()?;
        let starts_in_fitted = filter
            .judge(&grasps)?
            .iter()
            .map(|v| v.open_density.is_some_and(|d| d >= config.filter.t_open))
            .collect();
        let physics_scores = verify(
            gripper,
            &object,
            &grasps,
            config.trials,
            config.seed,
            &TrialConfig::default(),
        )?;
        Ok(Executed {
            grasps,
            physics_scores,
            filter: proposals.iter().map(|p| p.filter).collect(),
            starts_in_object,
            starts_in_fitted,
            rehearsal: proposals.iter().map(|p| p.rehearsal).collect(),
            clutter: proposals.iter().map(|p| p.clutter).collect(),
        })
    };
    let separation = config.proposal.min_separation;
    let refined = refine_ranking(&ranked, density.as_ref(), gripper);
    // The methods beyond the paper, through the planner the CLI and the plugin use, on the
    // object alone.
    let scene = crate::scene::Scene::new(
        [1.0; 3],
        vec![crate::scene::NeuralObject::new(
            id,
            Pose::IDENTITY,
            o.record.volume,
            latent.clone(),
        )?],
    )?;
    let planned = |method: ProposalMethod, filtered: bool| {
        propose_in_scene(
            &decoder,
            &scene,
            gripper,
            &config.proposal,
            &method,
            filtered.then_some((clouds, &config.filter)),
        )
    };
    let surface = planned(
        ProposalMethod::Surface {
            candidates: SURFACE_CANDIDATES,
        },
        true,
    )?;
    let rehearsal = ProposalMethod::Rehearsed {
        candidates: SURFACE_CANDIDATES,
        rehearsal: config.rehearsal,
    };
    let rehearsed = planned(rehearsal, true)?;
    let rehearsed_unfiltered = planned(rehearsal, false)?;
    Ok(ObjectGrasps {
        object: id.to_string(),
        fit_psnr,
        filtered: execute(top_proposals(&ranked, k, separation, Some(&filter))?)?,
        unfiltered: execute(top_proposals(&ranked, k, separation, None)?)?,
        refined: Some(execute(top_proposals(
            &refined,
            k,
            separation,
            Some(&filter),
        )?)?),
        surface: Some(execute(surface)?),
        rehearsed: Some(execute(rehearsed)?),
        rehearsed_unfiltered: Some(execute(rehearsed_unfiltered)?),
        collider: Some(collider),
    })
}

/// How many of the best-ranked proposals are refined (each costs about a thousand density
/// queries, so not the whole grid).
const REFINED_PROPOSALS: usize = 256;

/// The head of the ranking, each proposal moved to the middle of the matter between its pads
/// and squared up ([`refine`]); a proposal with no matter between free pads stays as it was
/// (the filter still judges it), so that refinement re-places grasps but never removes one.
fn refine_ranking(
    ranked: &[Proposal],
    density: &dyn crate::occupancy::DensitySource,
    gripper: &Gripper,
) -> Vec<Proposal> {
    let config = RefineConfig::for_gripper(gripper);
    ranked
        .iter()
        .take(REFINED_PROPOSALS)
        .map(|p| match refine(&p.grasp, density, &config) {
            Some(r) => Proposal {
                grasp: Grasp {
                    width: p.grasp.width,
                    ..r.grasp
                },
                ..*p
            },
            None => *p,
        })
        .collect()
}

impl GraspEvalReport {
    /// The report as Markdown: the protocol in words, then a row per ranking.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Grasps on {} test objects, each fitted from view {} (latent only, {} epochs); top {} (the grid rows: of a {}³ grid; the others: of surface candidates), at least {} cm apart; each grasp executed in {} perturbed trials, a success when at least {:.0} % hold.\n",
            self.objects.len(),
            c.input_view,
            c.fit.epochs,
            c.proposal.top_k,
            c.proposal.resolution,
            100.0 * c.proposal.min_separation,
            c.trials,
            100.0 * c.success_score
        );
        let _ = writeln!(
            s,
            "| proposals | top-1 success | top-5 success | top-1 physics score | open gripper starts in the object / in the fitted shape |\n|---|---|---|---|---|"
        );
        for (name, r) in [
            ("collision-filtered", &self.filtered),
            ("unfiltered (ablation)", &self.unfiltered),
            (
                "refined with the field's geometry, then filtered",
                &self.refined,
            ),
            (
                "candidates on the fitted surface ranked by Φ, then filtered",
                &self.surface,
            ),
            (
                "the same, the best rehearsed on the fitted shape and ranked by rehearsal and Φ",
                &self.rehearsed,
            ),
            (
                "the same without the density filter (rehearsal the only collision check)",
                &self.rehearsed_unfiltered,
            ),
        ] {
            let _ = writeln!(s, "| {name} | {} |", rate_cells(r));
        }
        let _ = writeln!(
            s,
            "\nRehearsal: {} surface candidates down Φ's ranking (at most {} within {} cm; half as many of those the filter rejects), {} perturbed trials each (the labels' trial) on a collider carved from the fitted surface and grown by {} mm; {} more on an object left with fewer than {} places that held half their rehearsals; a grasp that held in under {:.0} % of them is refused, so a slot may stay empty.",
            c.rehearsal.proposals,
            c.rehearsal.per_region,
            100.0 * c.rehearsal.region,
            c.rehearsal.trials,
            1000.0 * c.rehearsal.margin,
            c.rehearsal.extra,
            c.proposal.top_k,
            100.0 * c.rehearsal.min_score
        );
        let proud: Vec<_> = self.objects.iter().filter_map(|o| o.collider).collect();
        if !proud.is_empty() {
            let worst = proud.iter().map(|d| d.max).fold(0.0, f32::max);
            let mean = proud.iter().map(|d| d.mean).sum::<f32>() / proud.len() as f32;
            let _ = writeln!(
                s,
                "\nCollider: its hulls stand up to {:.1} mm proud of the mesh (mean {:.1} mm over the points outside it), per object in `grasps.json`.",
                1e3 * worst,
                1e3 * mean
            );
        }
        if let Some(ceiling) = self.label_ceiling {
            let _ = writeln!(
                s,
                "\nLabel ceiling: {:.1} % of the test objects have a labelled grasp scoring at least {:.2}.",
                100.0 * ceiling,
                c.success_score
            );
        }
        if let Some(ceiling) = self.label_ceiling_top_k {
            let _ = writeln!(
                s,
                "Labels' top-{} ceiling: {:.1} % of the {} slots can be filled with labelled grasps scoring at least {:.2}, each at least {} cm from the others.",
                c.proposal.top_k,
                100.0 * ceiling,
                c.proposal.top_k * self.objects.len(),
                c.success_score,
                100.0 * c.proposal.min_separation
            );
        }
        if !self.diagnostics.is_empty() {
            let _ = writeln!(
                s,
                "\nDiagnostics (collision-filtered top {}):\n\n| row | objects | label ceiling | top-1 success | top-5 success | top-1 physics score | open gripper starts in the object / in the fitted shape |\n|---|---|---|---|---|---|---|",
                c.proposal.top_k
            );
            for row in &self.diagnostics {
                let ceiling = row
                    .label_ceiling
                    .map_or("n/a".to_string(), |l| format!("{:.1} %", 100.0 * l));
                let _ = writeln!(
                    s,
                    "| {} | {} | {ceiling} | {} |",
                    row.name,
                    row.objects.len(),
                    rate_cells(&row.filtered)
                );
            }
        }
        let _ = writeln!(
            s,
            "\nFilter: T_open = {}, T_closed = {} (density sums over {} points).",
            c.filter.t_open, c.filter.t_closed, c.filter.points
        );
        s
    }
}

/// A ranking's table cells: success rates, mean top-1 score and the start-in-collision counts.
fn rate_cells(r: &SuccessRates) -> String {
    format!(
        "{:.1} % | {:.1} % | {:.3} | {} / {} of {}",
        100.0 * r.top1,
        100.0 * r.top5,
        r.top1_score,
        r.start_in_object,
        r.start_in_fitted,
        r.executed
    )
}

/// Labels at least this good calibrate the filter.
const GOOD_LABEL: f32 = 0.8;

/// Which latent of a training object the filter is calibrated on.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibrationLatents {
    /// The object's training latent: the field at its sharpest.
    Trained,
    /// A one-shot fit from the object's view 0, as the filter meets shapes at test time (fits
    /// are kept in `out`, when given, under `fits/calibration/`).
    Fitted {
        /// The fit's settings.
        fit: FitConfig,
        /// Where fits are kept and reused.
        out: Option<std::path::PathBuf>,
    },
}

/// Choose the thresholds on training objects: with each object's latent (its training latent,
/// or one fitted from one view), the open and closed sums of its good labelled grasps (score
/// ≥ 0.8, which physics showed hold and candidate sampling showed collision-free). `t_open`
/// keeps `keep` of them by the open sum and `t_closed` keeps `keep` of them by the closed sum.
#[allow(clippy::too_many_arguments)]
pub fn calibrate_filter(
    model: &Model,
    dataset: &Path,
    gripper: &Gripper,
    max_objects: usize,
    keep: f32,
    clearance: f32,
    latents: &CalibrationLatents,
    progress: &dyn Fn(usize, usize),
) -> Result<FilterCalibration> {
    let base = FilterConfig {
        clearance,
        ..FilterConfig::default()
    };
    base.validate()?;
    let clouds = GripperClouds::sample(gripper, &base)?;
    let decoder = CpuDecoder::new(&model.params);
    // The training objects labelled for this gripper (labelling may still be under way).
    let labels = labels_file_name(&gripper.name);
    let ids: Vec<&String> = model
        .latents
        .ids
        .iter()
        .filter(|id| {
            crate::data::dataset::object_dir(dataset, id)
                .join(&labels)
                .exists()
        })
        .take(max_objects)
        .collect();
    let (mut open, mut closed) = (Vec::new(), Vec::new());
    for (n, id) in ids.iter().enumerate() {
        progress(n, ids.len());
        let o = TrainObject::load(dataset, id, false)?;
        let grasps =
            GraspFile::load(crate::data::dataset::object_dir(dataset, id).join(&labels))?.grasps;
        let latent = match latents {
            CalibrationLatents::Trained => model
                .latents
                .get(id)
                .ok_or_else(|| {
                    Error::invalid("latents", format!("the model has no latent for {id}"))
                })?
                .to_vec(),
            CalibrationLatents::Fitted { fit, out } => {
                super::fitted_latent(model, dataset, id, &[0], fit, out.as_deref(), "calibration")?
                    .0
            }
        };
        let field = decoder.bind(&[latent.as_slice()]);
        let volumes = [PlacedVolume::new(Pose::IDENTITY, o.record.volume)];
        let no_thresholds = FilterConfig {
            t_open: f32::INFINITY,
            t_closed: f32::NEG_INFINITY,
            ..base.clone()
        };
        let density = base.density_source(&volumes, &field)?;
        let filter = GraspFilter {
            clouds: &clouds,
            config: &no_thresholds,
            density: density.as_ref(),
        };
        let good: Vec<Grasp> = grasps
            .iter()
            .copied()
            .filter(|g| g.score >= GOOD_LABEL)
            .collect();
        for v in filter.judge(&good)? {
            // The thresholds are open, so every sum was measured.
            open.extend(v.open_density);
            closed.extend(v.closed_density);
        }
    }
    if open.is_empty() {
        return Err(Error::invalid(
            labels,
            format!("no labelled training object has a label scoring ≥ {GOOD_LABEL}"),
        ));
    }
    open.sort_by(f32::total_cmp);
    closed.sort_by(f32::total_cmp);
    let quantile = |v: &[f32], q: f32| v[((v.len() - 1) as f32 * q).round() as usize];
    let qs = [0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0];
    Ok(FilterCalibration {
        config: FilterConfig {
            t_open: quantile(&open, keep),
            t_closed: quantile(&closed, 1.0 - keep),
            ..base
        },
        method: format!(
            "on {} training objects with {}: T_open keeps {:.0} % of the labelled grasps scoring ≥ {GOOD_LABEL} by their open-gripper sum ({} mm clearance), T_closed keeps {:.0} % by their closed-gripper sum",
            ids.len(),
            match latents {
                CalibrationLatents::Trained => "their training latents".to_string(),
                CalibrationLatents::Fitted { fit, .. } => format!(
                    "latents fitted from their view 0 ({} epochs of {} rays)",
                    fit.epochs, fit.batch_rays
                ),
            },
            100.0 * keep,
            1000.0 * clearance,
            100.0 * keep
        ),
        objects: ids.len(),
        grasps: open.len(),
        open_quantiles: qs.iter().map(|&q| (q, quantile(&open, q))).collect(),
        closed_quantiles: qs.iter().map(|&q| (q, quantile(&closed, q))).collect(),
    })
}

#[cfg(test)]
mod tests {
    use glam::{Mat3, Vec3};

    use super::*;

    #[test]
    fn the_top_k_label_ceiling_counts_distinct_holding_grasps() {
        let at = |x: f32, score: f32| Grasp {
            position: Vec3::new(x, 0.0, 0.0),
            rotation: Mat3::IDENTITY,
            width: 0.05,
            score,
        };
        // Two holding grasps 1 cm apart count once at 3 cm separation; a failing one not at all.
        let grasps = [at(0.0, 0.9), at(0.01, 0.8), at(0.05, 0.6), at(0.1, 0.2)];
        assert_eq!(distinct_holding(&grasps, 0.5, 5, 0.03), 2);
        assert_eq!(distinct_holding(&grasps, 0.5, 5, 0.0), 3);
        assert_eq!(distinct_holding(&grasps, 0.5, 1, 0.03), 1);
        assert_eq!(distinct_holding(&grasps, 0.95, 5, 0.03), 0);
    }
}
