//! `eval grasps`: the paper's grasp protocol. Per test object, a latent is fitted from one image
//! (decoders frozen; no grasp labels at test time), grasps are proposed on the grid and passed
//! through the collision filter, and the top 1 and top 5 are executed in the grasp-physics
//! trials on the ground-truth object. Top-1 success is whether the best grasp holds; top-5 is
//! the fraction of the five that hold (a missing proposal counts as a failure). The unfiltered
//! ranking is the ablation. Also here: choosing the filter's thresholds on training objects.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cached;
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::grasp::annotate::dataset_grasp_object;
use crate::grasp::filter::{FilterCalibration, FilterConfig, GraspFilter, GripperClouds};
use crate::grasp::gripper::Gripper;
use crate::grasp::propose::{
    Proposal, ProposalConfig, ProposalObject, grid_proposals, top_proposals,
};
use crate::grasp::trial::{TrialConfig, verify};
use crate::grasp::{Grasp, filter::FilterVerdict};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::train::data::TrainObject;
use crate::train::fit::{FitConfig, FitMode, FitView, fit, initial_latents};
use crate::train::model::Model;

/// Settings of `eval grasps`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspEvalConfig {
    /// The input view of every test object.
    pub input_view: usize,
    pub fit: FitConfig,
    pub proposal: ProposalConfig,
    pub filter: FilterConfig,
    /// Perturbed physics trials per executed grasp…
    pub trials: usize,
    /// …and the fraction of them that must hold for the grasp to count as a success.
    pub success_score: f32,
    pub seed: u64,
    pub max_objects: Option<usize>,
}

impl GraspEvalConfig {
    /// What a cached object was computed with (the object limit changes none of them).
    fn cache_key(&self) -> Self {
        GraspEvalConfig {
            max_objects: None,
            ..self.clone()
        }
    }

    pub fn new(filter: FilterConfig) -> Self {
        GraspEvalConfig {
            input_view: 0,
            fit: FitConfig::default(),
            proposal: ProposalConfig::default(),
            filter,
            trials: 50,
            success_score: 0.5,
            seed: 0,
            max_objects: None,
        }
    }
}

/// One ranking's executed grasps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Executed {
    /// Proposals in rank order (object frame = world frame here), with their physics scores.
    pub grasps: Vec<Grasp>,
    pub physics_scores: Vec<f32>,
    pub filter: Vec<Option<FilterVerdict>>,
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
    pub object: String,
    pub fit_psnr: f64,
    pub filtered: Executed,
    pub unfiltered: Executed,
}

/// Success rates of one ranking.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuccessRates {
    pub top1: f64,
    pub top5: f64,
    /// Mean physics score of the top-1 grasp (the fraction of perturbed trials it held).
    pub top1_score: f64,
}

/// Everything `eval grasps` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspEvalReport {
    pub config: GraspEvalConfig,
    pub objects: Vec<ObjectGrasps>,
    pub filtered: SuccessRates,
    pub unfiltered: SuccessRates,
}

fn rates(rows: &[&Executed], k: usize, success: f32) -> SuccessRates {
    let n = rows.len().max(1) as f64;
    SuccessRates {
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
    progress: &dyn Fn(&str),
) -> Result<GraspEvalReport> {
    config.filter.validate()?;
    let test = super::test_objects(dataset, config.max_objects)?;
    let clouds = GripperClouds::sample(gripper, config.filter.points, config.filter.seed)?;
    let mut objects = Vec::new();
    for (n, id) in test.iter().enumerate() {
        progress(&format!("object {}/{} {id}", n + 1, test.len()));
        objects.push(cached(out, "objects", id, &config.cache_key(), || {
            evaluate_object(model, dataset, id, gripper, &clouds, config)
        })?);
    }
    let k = config.proposal.top_k;
    let filtered: Vec<&Executed> = objects.iter().map(|o| &o.filtered).collect();
    let unfiltered: Vec<&Executed> = objects.iter().map(|o| &o.unfiltered).collect();
    Ok(GraspEvalReport {
        config: config.clone(),
        filtered: rates(&filtered, k, config.success_score),
        unfiltered: rates(&unfiltered, k, config.success_score),
        objects,
    })
}

fn evaluate_object(
    model: &Model,
    dataset: &Path,
    id: &str,
    gripper: &Gripper,
    clouds: &GripperClouds,
    config: &GraspEvalConfig,
) -> Result<ObjectGrasps> {
    let o = TrainObject::load(dataset, id, false)?;
    let frame = o.frames.get(config.input_view).ok_or_else(|| {
        Error::invalid("input_view", format!("{id} has {} views", o.frames.len()))
    })?;
    let volumes = [o.placed()];
    let start = initial_latents(model, 1, FitMode::Latent, config.fit.seed);
    let fitted = fit(
        model,
        &volumes,
        &start,
        &[FitView::from_frame(&o.dir, frame, false)?],
        &FitConfig {
            mode: FitMode::Latent,
            ..config.fit
        },
        &|_, _| true,
    )?;
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.bind(&[fitted.latents[0].as_slice()]);
    let objects = [ProposalObject {
        pose: Pose::IDENTITY,
        volume: o.record.volume,
        latent: &fitted.latents[0],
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
    let (_, object) = dataset_grasp_object(dataset, id)?;
    let execute = |proposals: Vec<Proposal>| -> Result<Executed> {
        let grasps: Vec<Grasp> = proposals.iter().map(|p| p.grasp).collect();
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
        })
    };
    Ok(ObjectGrasps {
        object: id.to_string(),
        fit_psnr: fitted.psnr.last().copied().unwrap_or(f64::NAN),
        filtered: execute(top_proposals(&ranked, k, 0.0, Some(&filter))?)?,
        unfiltered: execute(top_proposals(&ranked, k, 0.0, None)?)?,
    })
}

impl GraspEvalReport {
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Grasps on {} test objects, each fitted from view {} (latent only, {} epochs); top {} of a {}³ grid; each grasp executed in {} perturbed trials, a success when at least {:.0} % hold.\n",
            self.objects.len(),
            c.input_view,
            c.fit.epochs,
            c.proposal.top_k,
            c.proposal.resolution,
            c.trials,
            100.0 * c.success_score
        );
        let _ = writeln!(
            s,
            "| proposals | top-1 success | top-5 success | top-1 physics score |\n|---|---|---|---|"
        );
        for (name, r) in [
            ("collision-filtered", &self.filtered),
            ("unfiltered (ablation)", &self.unfiltered),
        ] {
            let _ = writeln!(
                s,
                "| {name} | {:.1} % | {:.1} % | {:.3} |",
                100.0 * r.top1,
                100.0 * r.top5,
                r.top1_score
            );
        }
        let _ = writeln!(
            s,
            "\nFilter: T_open = {}, T_closed = {} (density sums over {} points).",
            c.filter.t_open, c.filter.t_closed, c.filter.points
        );
        s
    }
}

/// Labels at least this good calibrate the filter.
const GOOD_LABEL: f32 = 0.8;

/// Choose the thresholds on training objects: with each object's training latent, the open
/// and closed sums of its good labelled grasps (score ≥ 0.8, which physics showed hold and
/// candidate sampling showed collision-free). `t_open` keeps `keep` of them by the open sum and
/// `t_closed` keeps `keep` of them by the closed sum.
pub fn calibrate_filter(
    model: &Model,
    dataset: &Path,
    gripper: &Gripper,
    max_objects: usize,
    keep: f32,
    progress: &dyn Fn(usize, usize),
) -> Result<FilterCalibration> {
    let base = FilterConfig::default();
    let clouds = GripperClouds::sample(gripper, base.points, base.seed)?;
    let decoder = CpuDecoder::new(&model.params);
    let ids: Vec<&String> = model.latents.ids.iter().take(max_objects).collect();
    let (mut open, mut closed) = (Vec::new(), Vec::new());
    for (n, id) in ids.iter().enumerate() {
        progress(n, ids.len());
        let o = TrainObject::load(dataset, id, true)?;
        let latent = model.latents.get(id).expect("listed");
        let field = decoder.bind(&[latent]);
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
        let good: Vec<Grasp> = o
            .grasps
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
            "grasps.json",
            format!("no training object has a label scoring ≥ {GOOD_LABEL}"),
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
            "on {} training objects with their training latents: T_open keeps {:.0} % of the labelled grasps scoring ≥ {GOOD_LABEL} by their open-gripper sum, T_closed keeps {:.0} % by their closed-gripper sum",
            ids.len(),
            100.0 * keep,
            100.0 * keep
        ),
        objects: ids.len(),
        grasps: open.len(),
        open_quantiles: qs.iter().map(|&q| (q, quantile(&open, q))).collect(),
        closed_quantiles: qs.iter().map(|&q| (q, quantile(&closed, q))).collect(),
    })
}
