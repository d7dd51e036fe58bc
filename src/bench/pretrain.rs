//! `bench pretrain`: pre-training steps per second, every sample against the default (samples
//! in empty cells of the occupancy grids left out), each resumed from the same checkpoint of a
//! trained run (a fresh decoder's fog fills every cell, so skipping starts to pay only once
//! the field has empty space).

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::render::OccupancyConfig;
use crate::train::pretrain::{
    PretrainConfig, PretrainJob, StepReport, StepStages, checkpoint_config,
};

/// Figures of `bench pretrain`.
#[derive(Clone, Debug, Serialize)]
pub struct PretrainBench {
    /// The checkpoint resumed.
    pub checkpoint: String,
    /// The step it holds.
    pub from_step: usize,
    /// Steps timed each way.
    pub steps: usize,
    /// Rays per step of the run.
    pub rays_per_step: usize,
    /// Samples per ray of the run.
    pub samples_per_ray: usize,
    /// Median seconds a step, every sample trained on.
    pub dense_step_s: f64,
    /// Median seconds a step with the default occupancy grids.
    pub sparse_step_s: f64,
    /// Seconds of building the grids of every training object, once.
    pub grid_build_s: f64,
    /// The median share of a step's samples the grids keep.
    pub kept_samples: f64,
    /// The median share of a step's samples whose density the termination pass decodes.
    pub density_decoded: f64,
    /// What the sparse run left out.
    pub sparse: SparseTraining,
    /// Steps per second of the sparse run over the dense run's, the rebuilds included
    /// (`dense / (sparse + build / occupancy_every)`).
    pub speedup: f64,
    /// Each round's median dense step over its median sparse step, the rebuilds left out.
    pub round_speedups: Vec<f64>,
    /// Where a dense step's time goes: each stage's median over the timed steps.
    pub dense_stages: StepStages,
    /// The same for a sparse step.
    pub sparse_stages: StepStages,
    /// Mean training loss over the timed steps, every sample trained on.
    pub dense_loss: f64,
    /// The same with the grids.
    pub sparse_loss: f64,
}

/// Seconds of each step of `steps` more from `checkpoint` (copied into a scratch folder), and
/// the steps' reports.
fn timed_run(
    dataset: &Path,
    checkpoint: &Path,
    config: PretrainConfig,
    scratch: &Path,
) -> Result<(Vec<f64>, Vec<StepReport>)> {
    let _ = std::fs::remove_dir_all(scratch);
    std::fs::create_dir_all(scratch).map_err(|e| Error::io(scratch, e))?;
    let to = scratch.join("checkpoint.safetensors");
    std::fs::copy(checkpoint, &to).map_err(|e| Error::io(&to, e))?;
    let job = PretrainJob {
        dataset: dataset.to_path_buf(),
        out: scratch.to_path_buf(),
        config,
        command: "bench pretrain".into(),
    };
    let times = RefCell::new((Instant::now(), Vec::new(), Vec::new()));
    job.run(true, &|report| {
        let mut t = times.borrow_mut();
        let now = Instant::now();
        let took = now.duration_since(t.0).as_secs_f64();
        t.0 = now;
        t.1.push(took);
        t.2.push(report.clone());
        true
    })?;
    let _ = std::fs::remove_dir_all(scratch);
    let (_, seconds, reports) = times.into_inner();
    Ok((seconds, reports))
}

/// A run's reports without the first step (it warms the view cache and builds the grids) and
/// the last (it also validates), as the step times leave them out.
fn body_reports(reports: &[StepReport]) -> impl Iterator<Item = &StepReport> {
    let end = reports.len().saturating_sub(1);
    reports.get(1..end).unwrap_or(&[]).iter()
}

/// Each stage's median over the steps.
fn median_stages(stages: &[StepStages]) -> StepStages {
    let of = |f: fn(&StepStages) -> f64| median(stages.iter().map(f).collect());
    StepStages {
        sample: of(|s| s.sample),
        skip: of(|s| s.skip),
        gradients: of(|s| s.gradients),
        update: of(|s| s.update),
    }
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied().unwrap_or(0.0)
}

/// What the sparse run of `bench pretrain` leaves out.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SparseTraining {
    /// The occupancy grids.
    pub occupancy: OccupancyConfig,
    /// Steps between their rebuilds.
    pub occupancy_every: usize,
    /// Transmittance below which the rest of a ray is left out (0: never).
    pub termination: f32,
}

/// Runs of each way in `bench pretrain` (in turn).
const PRETRAIN_ROUNDS: usize = 3;

/// Time `steps` (at least 4) pre-training steps each way from `checkpoint` on `dataset`, with
/// the run's own settings: every sample, then leaving out what `sparse` says, the pair
/// three times (`PRETRAIN_ROUNDS`).
pub fn pretrain(
    dataset: &Path,
    checkpoint: &Path,
    steps: usize,
    sparse: SparseTraining,
) -> Result<PretrainBench> {
    let SparseTraining {
        occupancy,
        occupancy_every,
        termination,
    } = sparse;
    if steps < 4 {
        return Err(Error::invalid(
            "--steps",
            format!("must be at least 4, got {steps}"),
        ));
    }
    let (stored, from_step) = checkpoint_config(checkpoint)?;
    let scratch = |tag: &str| -> PathBuf {
        std::env::temp_dir().join(format!(
            "nerfgrasp-bench-pretrain-{tag}-{}",
            std::process::id()
        ))
    };
    let config = |occupancy, termination| PretrainConfig {
        steps: from_step + steps,
        occupancy,
        occupancy_every,
        termination,
        ..stored.clone()
    };
    let dense_config = config(None, 0.0);
    let sparse_config = config(Some(occupancy), termination);
    sparse_config.validate()?;
    // The two runs in turn, PRETRAIN_ROUNDS times, so that the machine's drift falls on both
    // alike; a step's time is the median over every round's timed steps.
    // The first step warms the view cache (and builds the grids); the last also validates.
    let body = |s: &[f64]| s[1..s.len() - 1].to_vec();
    let (mut dense, mut sparse) = (Vec::new(), Vec::new());
    let (mut dense_reports, mut sparse_reports) = (Vec::new(), Vec::new());
    let mut round_speedups = Vec::new();
    let (mut dense_stages, mut sparse_stages) = (Vec::new(), Vec::new());
    for _ in 0..PRETRAIN_ROUNDS {
        let (d, reports) = timed_run(dataset, checkpoint, dense_config.clone(), &scratch("dense"))?;
        dense_reports = reports;
        let (s, reports) = timed_run(
            dataset,
            checkpoint,
            sparse_config.clone(),
            &scratch("sparse"),
        )?;
        sparse_reports = reports;
        dense_stages.extend(body_reports(&dense_reports).map(|r| r.stages));
        sparse_stages.extend(body_reports(&sparse_reports).map(|r| r.stages));
        round_speedups.push(median(body(&d)) / median(body(&s)).max(1e-12));
        dense.extend(body(&d));
        sparse.extend(body(&s));
    }
    let (dense_step_s, sparse_step_s) = (median(dense), median(sparse));
    let grid_build_s = sparse_reports.iter().map(|r| r.grid_seconds).sum::<f64>();
    let mean_loss =
        |r: &[StepReport]| r.iter().map(|r| r.loss).sum::<f64>() / r.len().max(1) as f64;
    Ok(PretrainBench {
        checkpoint: checkpoint.display().to_string(),
        from_step,
        steps,
        rays_per_step: stored.rays_per_step,
        samples_per_ray: stored.samples_per_ray,
        dense_step_s,
        sparse_step_s,
        grid_build_s,
        sparse: SparseTraining {
            occupancy,
            occupancy_every,
            termination,
        },
        speedup: dense_step_s / (sparse_step_s + grid_build_s / occupancy_every as f64).max(1e-12),
        round_speedups,
        dense_stages: median_stages(&dense_stages),
        sparse_stages: median_stages(&sparse_stages),
        kept_samples: median(sparse_reports.iter().map(|r| r.kept).collect()),
        density_decoded: median(sparse_reports.iter().map(|r| r.density_decoded).collect()),
        dense_loss: mean_loss(&dense_reports),
        sparse_loss: mean_loss(&sparse_reports),
    })
}
