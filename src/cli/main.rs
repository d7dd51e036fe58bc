//! The `nerfgrasp` command line. With no arguments it runs the main job on the embedded default.
//! Each subcommand lives in its own module; this one parses and dispatches.

mod bench;
mod bounds;
mod dataset;
mod demo;
mod eval;
mod export;
mod fit;
mod grasp;
mod grasps;
mod lpips_weights;
mod occupancy;
mod progress;
mod render;
mod scene;
mod train;
#[cfg(feature = "viewer")]
mod view;
mod weights;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use nerfgrasp::Result;
use nerfgrasp::field::cpu::Isa;

/// One-shot neural object fields: render, reconstruct and grasp objects from one image.
#[derive(Parser, Debug)]
#[command(name = "nerfgrasp", version, about)]
struct Cli {
    /// The widest instruction set the decoder kernel may use (default: the CPU's best); a
    /// narrower one measures another machine kind's kernel on this one.
    #[arg(long, global = true, value_enum)]
    isa: Option<IsaChoice>,
    #[command(subcommand)]
    command: Option<Command>,
}

/// `--isa`'s values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum IsaChoice {
    Avx512,
    Avx2,
    Portable,
}

impl From<IsaChoice> for Isa {
    fn from(choice: IsaChoice) -> Isa {
        match choice {
            IsaChoice::Avx512 => Isa::Avx512,
            IsaChoice::Avx2 => Isa::Avx2,
            IsaChoice::Portable => Isa::Portable,
        }
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render a scene from a camera to PNG (colour, optionally depth).
    Render(render::RenderArgs),
    /// Write freshly initialised decoder weights (a starting point for training).
    InitWeights(weights::InitWeightsArgs),
    /// Generate datasets (procedural shoes, imported meshes, falling scenes).
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Physics-scored grasps: annotate a dataset, verify grasps, show one.
    #[command(subcommand)]
    Grasps(grasps::GraspsCommand),
    /// Pre-train the decoders and a latent per training object on a dataset.
    Pretrain(train::PretrainArgs),
    /// Fit latents for unseen objects from one image (or a few) through a pre-trained model.
    Fit(fit::FitArgs),
    /// Grasp proposals for a fitted scene from the grasp decoder, collision-filtered.
    Grasp(grasp::GraspArgs),
    /// 3D outputs of a fitted scene: depth, points, voxels, meshes.
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// Evaluation with the paper's protocols (tables in markdown and JSON).
    #[command(subcommand)]
    Eval(eval::EvalCommand),
    /// Benchmarks; each prints one JSON line.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Scripted scene-editing sessions, run headless through the Bevy plugins.
    #[command(subcommand)]
    Scene(scene::SceneCommand),
    /// The main job on the embedded default (what `cargo run --release` runs).
    Demo(demo::DemoArgs),
    /// A fitted scene in a window, through the GPU pass (feature `viewer`).
    #[cfg(feature = "viewer")]
    View(view::ViewArgs),
}

fn run(cli: Cli) -> Result<()> {
    if let Some(isa) = cli.isa {
        Isa::from(isa).limit()?;
    }
    match cli.command {
        Some(Command::Render(args)) => render::run(args),
        Some(Command::InitWeights(args)) => weights::run(args),
        Some(Command::Dataset(command)) => dataset::run(command),
        Some(Command::Grasps(command)) => grasps::run(command),
        Some(Command::Pretrain(args)) => train::pretrain(args),
        Some(Command::Fit(args)) => fit::run(args),
        Some(Command::Grasp(args)) => grasp::run(args),
        Some(Command::Export(command)) => export::run(command),
        Some(Command::Eval(command)) => eval::run(command),
        Some(Command::Bench(command)) => bench::run(command),
        Some(Command::Scene(command)) => scene::run(command),
        Some(Command::Demo(args)) => demo::run(args),
        #[cfg(feature = "viewer")]
        Some(Command::View(args)) => view::run(args),
        None => demo::run(demo::DemoArgs::default()),
    }
}

/// This process's command line, quoted where an argument has spaces (what a model records of
/// how it was made).
fn command_line() -> String {
    std::env::args()
        .map(|a| if a.contains(' ') { format!("{a:?}") } else { a })
        .collect::<Vec<_>>()
        .join(" ")
}

/// burn allocates a fresh buffer per tensor op; mimalloc reuses freed ones instead of returning
/// them to the OS, which removes most page-fault time from training and fitting.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Rust ignores SIGPIPE, so `println!` into a closed pipe (`nerfgrasp … | head`) panics; a
/// command-line tool should end quietly there, as other Unix tools do.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    let args = Cli::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every flag and positional argument of every subcommand says what it is in `--help`
    /// (clap's own `--help` and `--version` aside).
    #[test]
    fn every_argument_has_help() {
        fn missing(command: &clap::Command, path: &str, out: &mut Vec<String>) {
            let path = format!("{path} {}", command.get_name());
            for arg in command.get_arguments() {
                let id = arg.get_id().as_str();
                if id != "help" && id != "version" && arg.get_help().is_none() {
                    out.push(format!("{path} --{id}"));
                }
            }
            for sub in command.get_subcommands() {
                if sub.get_about().is_none() && sub.get_name() != "help" {
                    out.push(format!("{path} {} (no about)", sub.get_name()));
                }
                missing(sub, &path, out);
            }
        }
        let mut out = Vec::new();
        missing(&super::Cli::command(), "", &mut out);
        assert!(out.is_empty(), "arguments without help: {out:#?}");
    }
}
