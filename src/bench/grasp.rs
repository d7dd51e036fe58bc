//! `bench grasp`: grasp proposal on a res³ grid and the collision filter, for one object.

use std::time::Instant;

use serde::Serialize;

use crate::data::dataset::{centre_and_box, shoe_params};
use crate::data::shoes::{SHOE_CELL, Shoe};
use crate::error::Result;
use crate::field::cpu::CpuDecoder;
use crate::grasp::filter::{FilterConfig, GraspFilter, GripperClouds};
use crate::grasp::gripper::{Gripper, project_gripper_path};
use crate::grasp::propose::{ProposalConfig, ProposalObject, grid_points, propose};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::train::model::Model;

/// Figures of `bench grasp` (best of `repeats` runs each).
#[derive(Clone, Debug, Serialize)]
pub struct GraspBench {
    /// The workload's name, `grasp`.
    pub workload: &'static str,
    /// The model's folder.
    pub model: String,
    /// Grid points per axis of the proposal grid.
    pub resolution: usize,
    /// Proposals asked for (K).
    pub top_k: usize,
    /// Points per gripper cloud of the collision filter.
    pub cloud_points: usize,
    /// Grid points inside the volume, each a candidate.
    pub candidates: usize,
    /// Grid prediction and ranking only.
    pub unfiltered_seconds: f64,
    /// Prediction, ranking and filtering down the ranking until the top K pass.
    pub filtered_seconds: f64,
    /// Proposals the filter kept (at most `top_k`).
    pub kept: usize,
    /// Rayon threads the run used.
    pub threads: usize,
}

/// Propose grasps on shoe 10 000 of seed 7 (never trained on) through the model's mean
/// training latent, filtered with `filter_config`.
pub fn grasp(
    model: &Model,
    label: String,
    filter_config: &FilterConfig,
    resolution: usize,
    repeats: usize,
) -> Result<GraspBench> {
    let mut mesh = Shoe::new(shoe_params(7, 10_000)).mesh(SHOE_CELL);
    let (volume, _) = centre_and_box(&mut mesh)?;
    let gripper = Gripper::load(project_gripper_path(8))?;
    let config = ProposalConfig {
        resolution,
        ..ProposalConfig::default()
    };
    let latent = model.latents.mean();
    let decoder = CpuDecoder::new(&model.params);
    let objects = [ProposalObject {
        pose: Pose::IDENTITY,
        volume,
        latent: &latent,
    }];
    let clouds = GripperClouds::sample(&gripper, filter_config)?;
    let volumes = [PlacedVolume::new(Pose::IDENTITY, volume)];
    let field = decoder.bind(&[latent.as_slice()]);
    let density = filter_config.density_source(&volumes, &field)?;
    let filter = GraspFilter {
        clouds: &clouds,
        config: filter_config,
        density: density.as_ref(),
    };
    let width = gripper.max_opening();
    let best_of = |with_filter: bool| -> Result<(f64, usize)> {
        let mut best = (f64::INFINITY, 0);
        for _ in 0..repeats.max(1) {
            let clock = Instant::now();
            let kept = propose(
                &decoder,
                &objects,
                &config,
                width,
                with_filter.then_some(&filter),
            )?;
            best = (best.0.min(clock.elapsed().as_secs_f64()), kept.len());
        }
        Ok(best)
    };
    let (unfiltered_seconds, _) = best_of(false)?;
    let (filtered_seconds, kept) = best_of(true)?;
    Ok(GraspBench {
        workload: "grasp",
        model: label,
        resolution,
        top_k: config.top_k,
        cloud_points: filter_config.points,
        candidates: grid_points(&volume, resolution).len(),
        unfiltered_seconds,
        filtered_seconds,
        kept,
        threads: rayon::current_num_threads(),
    })
}
