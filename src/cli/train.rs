//! `nerfgrasp pretrain`: the auto-decoder on a dataset's training objects.

use std::path::PathBuf;

use clap::Args;
use nerfgrasp::Result;
use nerfgrasp::train::pretrain::{PretrainConfig, PretrainJob};

use super::occupancy::OccupancyArgs;
use super::{bounds, progress};

#[derive(Args, Debug)]
pub struct PretrainArgs {
    /// The dataset to pre-train on (`nerfgrasp dataset shoes`).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Model folder to write (decoders, latents, checkpoint, log).
    #[arg(long)]
    out: PathBuf,
    /// Training steps in all (with `--resume`, where the run ends).
    #[arg(long, default_value_t = PretrainConfig::default().steps)]
    steps: usize,
    /// Rays per step.
    #[arg(long, default_value_t = PretrainConfig::default().rays_per_step)]
    rays: usize,
    /// Views the rays of a step are drawn from.
    #[arg(long, default_value_t = PretrainConfig::default().images_per_step)]
    images: usize,
    /// Grasp labels per step.
    #[arg(long, default_value_t = PretrainConfig::default().grasps_per_step)]
    grasps: usize,
    /// Samples per ray (J+1).
    #[arg(
        long,
        default_value_t = PretrainConfig::default().samples_per_ray,
        value_parser = bounds::count(1, nerfgrasp::render::MAX_SAMPLES_PER_RAY)
    )]
    samples: usize,
    /// RMSprop learning rate of the decoders.
    #[arg(long, default_value_t = PretrainConfig::default().lr_decoder)]
    lr_decoder: f32,
    /// RMSprop learning rate of the latents.
    #[arg(long, default_value_t = PretrainConfig::default().lr_latent)]
    lr_latent: f32,
    /// Weight of the grasp rotation loss (the paper: 1).
    #[arg(long, default_value_t = PretrainConfig::default().rotation_weight)]
    rotation_weight: f32,
    /// Steps between checkpoints (what `--resume` goes on from).
    #[arg(long, default_value_t = PretrainConfig::default().checkpoint_every)]
    checkpoint_every: usize,
    /// Seed of the initial weights and of every batch (a resumed run draws the same batches).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Train without grasp labels (radiance decoder only).
    #[arg(long)]
    no_grasps: bool,
    /// Views of each training object held out of training and scored for the validation PSNR
    /// (the last ones; 0: train on every view, no validation).
    #[arg(long, default_value_t = PretrainConfig::default().validation_views)]
    validation_views: usize,
    /// Steps between validation PSNRs (logged beside the training loss).
    #[arg(long, default_value_t = PretrainConfig::default().validate_every)]
    validate_every: usize,
    /// What training images are composited over: `random` (a colour per ray) teaches opaque
    /// surfaces and silhouettes; `white` is how runs were made before. A `--resume` may switch it.
    #[arg(long, value_enum, default_value_t = PretrainConfig::default().background)]
    background: nerfgrasp::train::pretrain::Background,
    /// Train on every sample, empty space too (by default samples in empty cells of each
    /// object's occupancy grid are left out). A `--resume` may switch it.
    #[arg(long)]
    no_occupancy: bool,
    #[command(flatten)]
    occupancy: OccupancyArgs,
    /// Steps between rebuilding the occupancy grids from the latents and decoders.
    #[arg(long, default_value_t = PretrainConfig::default().occupancy_every,
          value_parser = bounds::count(1, 1_000_000))]
    occupancy_every: usize,
    /// Transmittance below which the rest of a ray is left out of training (0: never). A
    /// `--resume` may switch it.
    #[arg(long, default_value_t = PretrainConfig::default().termination,
          value_parser = bounds::fraction)]
    termination: f32,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    resume: bool,
}

pub fn pretrain(args: PretrainArgs) -> Result<()> {
    let config = PretrainConfig {
        steps: args.steps,
        rays_per_step: args.rays,
        images_per_step: args.images,
        grasps_per_step: args.grasps,
        samples_per_ray: args.samples,
        lr_decoder: args.lr_decoder,
        lr_latent: args.lr_latent,
        rotation_weight: args.rotation_weight,
        checkpoint_every: args.checkpoint_every,
        seed: args.seed,
        grasps: !args.no_grasps,
        validation_views: args.validation_views,
        validate_every: args.validate_every,
        background: args.background,
        occupancy: (!args.no_occupancy).then(|| args.occupancy.config()),
        occupancy_every: args.occupancy_every,
        termination: args.termination,
        ..PretrainConfig::default()
    };
    let command = super::command_line();
    let job = PretrainJob {
        dataset: args.dataset,
        out: args.out.clone(),
        config,
        command,
    };
    let bar = progress::bar("pretrain", args.steps as u64, "steps");
    let validation = std::cell::Cell::new(None);
    let model = job.run(args.resume, &|r| {
        if r.val_psnr.is_some() {
            validation.set(r.val_psnr);
        }
        bar.set_position(r.step as u64);
        let val = validation
            .get()
            .map_or(String::new(), |v| format!(", validation {v:.2} dB"));
        bar.set_message(format!("loss {:.4} psnr {:.2} dB{val}", r.loss, r.psnr));
        true
    })?;
    bar.finish_and_clear();
    if let Some(model) = model {
        println!(
            "wrote {} ({} training objects, {} decoder parameters)",
            args.out.display(),
            model.latents.ids.len(),
            model.params.num_params()
        );
    }
    Ok(())
}
