//! `nerfgrasp bench ...`: one JSON line per workload on stdout.

use std::path::PathBuf;
use std::process::Command;

use clap::{Args, Subcommand};
use nerfgrasp::{Error, Result, bench};

use super::bounds;
use super::occupancy::OccupancyArgs;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Render and latent-fit step of the reference workload (`docs/benchmarks-method.md`),
    /// optionally beside a peer.
    Render(RenderBenchArgs),
    /// Ground-truth ray tracing of a generated shoe (images per second).
    Groundtruth(GroundTruthBenchArgs),
    /// The annotation's mix of trials on 16 candidates of a generated shoe, four ways (reference
    /// and default trial settings, V-HACD and carved colliders, stopped early and in full), and
    /// one 50-trial score of the candidate that holds best.
    Physics(PhysicsBenchArgs),
    /// Colliders of generated shoes, carved and V-HACD: parts, seconds and how far they stand
    /// proud of the mesh.
    Collider(ColliderBenchArgs),
    /// A pick and place on the table: simulated seconds per wall second, in the core's own
    /// rapier world and (`ecs`) in a headless Bevy app through bevy_rapier3d.
    Place,
    /// The `render` workload's frame through the Bevy plugin's GPU pass (needs an adapter).
    Gpu(GpuBenchArgs),
    /// The CPU decoder kernel: forward, latent backward and full backward throughput.
    Kernel,
    /// One-shot latent fit of one 128² image of an unseen shoe (seconds and PSNR).
    Fit(FitBenchArgs),
    /// Pre-training steps per second from a trained run's checkpoint, every sample against
    /// the default occupancy grids (needs the dataset the run trained on).
    Pretrain(PretrainBenchArgs),
    /// Grasp proposal on a res³ grid plus the collision filter, for one unseen shoe.
    Grasp(GraspBenchArgs),
}

#[derive(Args, Debug)]
pub struct ColliderBenchArgs {
    /// Generated shoes to decompose (dataset shoes 0, 1, ... of seed 0).
    #[arg(long, default_value_t = 4, value_parser = bounds::count(1, 256))]
    shoes: usize,
}

#[derive(Args, Debug)]
pub struct GraspBenchArgs {
    /// Model folder (default: the shipped model, with its calibrated filter).
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// Cells of the proposal grid along the object's longest side.
    #[arg(long, default_value_t = 32, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_PROPOSAL_GRID))]
    resolution: usize,
    /// Runs of each workload; the best is reported.
    #[arg(long, default_value_t = 3, value_parser = bounds::count(1, 1000))]
    repeats: usize,
}

#[derive(Args, Debug)]
pub struct PretrainBenchArgs {
    /// The dataset the checkpoint's run trained on.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// A pre-training checkpoint (default: the shipped model's run).
    #[arg(
        long,
        default_value = "assets/models/runs/shoes_psi/checkpoint.safetensors"
    )]
    checkpoint: PathBuf,
    /// Steps timed each way.
    #[arg(long, default_value_t = 30, value_parser = bounds::count(4, 100_000))]
    steps: usize,
    #[command(flatten)]
    occupancy: OccupancyArgs,
    /// Steps between rebuilding the grids (the rebuilds' share of a step is reckoned with it).
    #[arg(long, default_value_t = nerfgrasp::train::pretrain::PretrainConfig::default().occupancy_every,
          value_parser = bounds::count(1, 1_000_000))]
    occupancy_every: usize,
    /// Transmittance below which the sparse run leaves out the rest of a ray (0: never).
    #[arg(long, default_value_t = nerfgrasp::train::pretrain::PretrainConfig::default().termination,
          value_parser = bounds::fraction)]
    termination: f32,
}

#[derive(Args, Debug)]
pub struct FitBenchArgs {
    /// Model folder (default: the shipped model); `--fresh` times freshly initialised decoders.
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// Time freshly initialised decoders instead of `--model`'s.
    #[arg(long)]
    fresh: bool,
    /// Width and height of the input view, pixels.
    #[arg(long, default_value_t = 128, value_parser = bounds::image_side)]
    size: u32,
    /// Epochs of the dense fit (the paper's 100 epochs of 1024 rays, every sample).
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::dense().epochs)]
    epochs: usize,
    /// Epochs of the sparse fit beside it.
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().epochs)]
    sparse_epochs: usize,
    /// The sparse fit's latent learning rate.
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().lr_latent,
          value_parser = bounds::positive)]
    sparse_lr: f32,
    /// The sparse fit's last-epoch learning rate as a fraction of `--sparse-lr`.
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().lr_final,
          value_parser = bounds::fraction)]
    sparse_lr_final: f32,
    /// Rays per step of the sparse fit.
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().batch_rays,
          value_parser = bounds::count(1, 1 << 20))]
    sparse_batch: usize,
    #[command(flatten)]
    occupancy: OccupancyArgs,
    /// Epochs between rebuilding the sparse fit's occupancy grid.
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().occupancy_every,
          value_parser = bounds::count(1, 1_000_000))]
    occupancy_every: usize,
    /// Transmittance below which the sparse fit leaves out the rest of a ray (0: never).
    #[arg(long, default_value_t = nerfgrasp::train::fit::FitConfig::default().termination,
          value_parser = bounds::fraction)]
    termination: f32,
}

#[derive(Args, Debug)]
pub struct GpuBenchArgs {
    /// Width and height of the frame, pixels.
    #[arg(long, default_value_t = 128, value_parser = bounds::image_side)]
    size: u32,
}

#[derive(Args, Debug)]
pub struct PhysicsBenchArgs {
    /// Perturbed trials of each workload grasp, per collider.
    #[arg(long, default_value_t = 50, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
}

#[derive(Args, Debug)]
pub struct GroundTruthBenchArgs {
    /// Width and height of the image, pixels.
    #[arg(long, default_value_t = 128, value_parser = bounds::image_side)]
    size: u32,
    /// Rays per pixel (antialiasing samples).
    #[arg(long, default_value_t = 4, value_parser = bounds::spp)]
    spp: u32,
}

#[derive(Args, Debug)]
pub struct RenderBenchArgs {
    /// Image width and height.
    #[arg(long, default_value_t = 128, value_parser = bounds::image_side)]
    size: u32,
    /// Model whose shoe the sparse rows render (default: the shipped model).
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    #[command(flatten)]
    occupancy: OccupancyArgs,
    /// Transmittance below which the sparse rows stop a ray.
    #[arg(long, default_value_t = nerfgrasp::render::DEFAULT_TERMINATION, value_parser = bounds::fraction)]
    termination: f32,
    /// Also run this peer script (e.g. ../shared/bench/reference_torch.py) in the same run and
    /// report its figures and the speed-ups beside ours.
    #[arg(long)]
    peer: Option<PathBuf>,
    /// Python interpreter for the peer.
    #[arg(long, default_value = "python3")]
    python: String,
}

/// Print one benchmark's figures as a JSON line, with the machine they ran on.
fn print_line(figures: &impl serde::Serialize) -> Result<()> {
    print_value(to_value(figures))
}

fn to_value(figures: &impl serde::Serialize) -> serde_json::Value {
    serde_json::to_value(figures).expect("bench figures serialise")
}

fn print_value(mut line: serde_json::Value) -> Result<()> {
    line["machine"] = to_value(&bench::Machine::detect());
    println!("{line}");
    Ok(())
}

pub fn run(command: BenchCommand) -> Result<()> {
    match command {
        BenchCommand::Render(args) => render(args),
        BenchCommand::Kernel => print_line(&bench::kernel()?),
        BenchCommand::Grasp(args) => {
            let model = nerfgrasp::train::model::Model::load(&args.model, None)?;
            let filter = nerfgrasp::grasp::filter::FilterConfig::for_model(&args.model)?;
            print_line(&bench::grasp(
                &model,
                args.model.display().to_string(),
                &filter,
                args.resolution,
                args.repeats,
            )?)
        }
        BenchCommand::Fit(args) => {
            let (model, label) = if args.fresh {
                (
                    nerfgrasp::train::model::Model::fresh(
                        nerfgrasp::field::FieldConfig::default(),
                        0,
                    )?,
                    "fresh init".to_string(),
                )
            } else {
                (
                    nerfgrasp::train::model::Model::load(&args.model, None)?,
                    args.model.display().to_string(),
                )
            };
            let sparse = nerfgrasp::train::fit::FitConfig {
                epochs: args.sparse_epochs,
                lr_latent: args.sparse_lr,
                lr_final: args.sparse_lr_final,
                batch_rays: args.sparse_batch,
                occupancy: Some(args.occupancy.config()),
                occupancy_every: args.occupancy_every,
                termination: args.termination,
                ..nerfgrasp::train::fit::FitConfig::default()
            };
            print_line(&bench::fit(&model, label, args.size, args.epochs, sparse)?)
        }
        BenchCommand::Physics(args) => print_line(&bench::physics(args.trials)?),
        BenchCommand::Pretrain(args) => print_line(&bench::pretrain(
            &args.dataset,
            &args.checkpoint,
            args.steps,
            nerfgrasp::bench::SparseTraining {
                occupancy: args.occupancy.config(),
                occupancy_every: args.occupancy_every,
                termination: args.termination,
            },
        )?),
        BenchCommand::Collider(args) => {
            for line in bench::collider(args.shoes)? {
                print_line(&line)?;
            }
            Ok(())
        }
        BenchCommand::Place => {
            let workload = bench::PlaceWorkload::new()?;
            let core = bench::place(&workload)?;
            let ecs = |single_threaded| {
                bevy_nerfgrasp_app::bench::physics::place(
                    &workload,
                    Default::default(),
                    single_threaded,
                )
                .map_err(|e| Error::invalid("bench place", e))
            };
            let mut line = to_value(&core);
            line["ecs"] = to_value(&ecs(true)?);
            line["ecs_multi_threaded"] = to_value(&ecs(false)?);
            print_value(line)
        }
        BenchCommand::Gpu(args) => print_line(
            &bevy_nerfgrasp_app::bench::gpu::gpu(args.size, Default::default())
                .map_err(|e| Error::invalid("bench gpu", e))?,
        ),
        BenchCommand::Groundtruth(args) => print_line(&bench::groundtruth(args.size, args.spp)?),
    }
}

fn render(args: RenderBenchArgs) -> Result<()> {
    let ours = bench::render(args.size)?;
    let mut line = to_value(&ours);
    let model = nerfgrasp::train::model::Model::load(&args.model, None)?;
    let occupancy = args.occupancy.config();
    line["sparse"] = to_value(&bench::sparse(
        &model,
        args.model.display().to_string(),
        args.size,
        occupancy,
        args.termination,
    )?);
    if let Some(script) = &args.peer {
        let peer = run_peer(&args.python, script, args.size)?;
        let ratio =
            |field: &str, mine: f64| peer.get(field).and_then(|v| v.as_f64()).map(|p| p / mine);
        line["peer"] = peer.clone();
        line["peer_environment"] = peer_isa_limit()
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::Value::from(v)))
            .collect::<serde_json::Map<_, _>>()
            .into();
        line["render_speedup_vs_peer"] = ratio("render_frame_s", ours.render_frame_s).into();
        line["fit_step_speedup_vs_peer"] =
            ratio("fit_step_s_4096_rays", ours.fit_step_s_4096_rays).into();
    }
    print_value(line)
}

/// Under `--isa`, the variables that hold PyTorch (ATen's kernels, oneDNN and MKL) to the same
/// instruction set as our kernel, so that the ratio is the one the narrower machine would see.
fn peer_isa_limit() -> Vec<(&'static str, &'static str)> {
    use nerfgrasp::field::cpu::Isa;
    match Isa::detect() {
        isa if isa == Isa::best() => Vec::new(),
        Isa::Avx2 => vec![
            ("ATEN_CPU_CAPABILITY", "avx2"),
            ("ONEDNN_MAX_CPU_ISA", "AVX2"),
            ("MKL_ENABLE_INSTRUCTIONS", "AVX2"),
        ],
        _ => vec![
            ("ATEN_CPU_CAPABILITY", "default"),
            ("ONEDNN_MAX_CPU_ISA", "SSE41"),
            ("MKL_ENABLE_INSTRUCTIONS", "SSE4_2"),
        ],
    }
}

/// Run the peer script and parse the last JSON line it prints.
fn run_peer(python: &str, script: &PathBuf, size: u32) -> Result<serde_json::Value> {
    let mut command = Command::new(python);
    command.arg(script).arg(size.to_string());
    for (name, value) in peer_isa_limit() {
        command.env(name, value);
    }
    let output = command.output().map_err(|e| Error::io(script, e))?;
    let fail =
        |message: String| Error::invalid("--peer", format!("{}: {message}", script.display()));
    if !output.status.success() {
        return Err(fail(format!(
            "exited with {}: {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'));
    serde_json::from_str(last.ok_or_else(|| fail("printed no JSON line".into()))?)
        .map_err(|e| fail(format!("printed invalid JSON: {e}")))
}
