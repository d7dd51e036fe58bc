//! `nerfgrasp scene run FILE`: a scripted scene-editing session, run headless through the Bevy
//! plugins and recorded for rerun, with every output and a summary written to `--out`.

use std::path::{Path, PathBuf};

use bevy_nerfgrasp_app::script::{Overrides, Summary, run_text};
use bevy_nerfgrasp_rerun::RerunRecordingPlugin;
use clap::{Args, Subcommand};
use nerfgrasp::Result;

use super::{bounds, progress};

#[derive(Subcommand, Debug)]
pub enum SceneCommand {
    /// Run a scene script (RON; see the README's "Scene scripts").
    Run(RunArgs),
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// The script, e.g. scenes/scene_editing.ron.
    script: PathBuf,
    /// Folder for the outputs; the script's file names are relative to it.
    #[arg(long, default_value = "out/scene")]
    out: PathBuf,
    #[command(flatten)]
    session: SessionArgs,
}

/// What every scripted session takes besides its script.
#[derive(Args, Debug, Default)]
pub struct SessionArgs {
    /// Pre-trained model folder, instead of the script's (or the shipped one).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Gripper URDF, instead of the script's (or the project's 8 cm parallel-jaw gripper);
    /// `assets/grippers/parallel_jaw_<6|8|14>cm.urdf` name the built-in hands.
    #[arg(long)]
    gripper: Option<PathBuf>,
    /// Shrink the script for a quick run: every camera's image size...
    #[arg(long, value_parser = bounds::image_side)]
    image_size: Option<u32>,
    /// ...the fitting epochs...
    #[arg(long)]
    epochs: Option<usize>,
    /// ...the perturbed trials of executed grasps...
    #[arg(long, value_parser = bounds::count(0, nerfgrasp::grasp::MAX_TRIALS))]
    trials: Option<usize>,
    /// ...and the grid resolution of grasp proposals and exports.
    #[arg(long, value_parser = bounds::count(2, nerfgrasp::grasp::MAX_PROPOSAL_GRID))]
    grid: Option<usize>,
    /// Where the rerun recording goes (default: recording.rrd in the output folder).
    #[arg(long)]
    rrd: Option<PathBuf>,
}

pub fn run(command: SceneCommand) -> Result<()> {
    let SceneCommand::Run(args) = command;
    let bytes = nerfgrasp::io::read(&args.script)?;
    run_session(
        &args.script,
        &String::from_utf8_lossy(&bytes),
        &args.out,
        &args.session,
    )?;
    Ok(())
}

/// Run a script's text with a progress bar and a recording; print what each command did.
pub fn run_session(script: &Path, text: &str, out: &Path, args: &SessionArgs) -> Result<Summary> {
    let overrides = Overrides {
        model: args.model.clone(),
        gripper: args.gripper.clone(),
        image_size: args.image_size,
        epochs: args.epochs,
        trials: args.trials,
        grasp_grid: args.grid,
    };
    let rrd = args
        .rrd
        .clone()
        .unwrap_or_else(|| out.join("recording.rrd"));
    let recorder = RerunRecordingPlugin::to_file(&rrd);
    let bar = progress::bar("scene", 0, "commands");
    let summary = run_text(
        script,
        text,
        &overrides,
        out,
        Some(rrd.as_path()),
        |app| {
            app.add_plugins(recorder);
        },
        &|k, n, name| {
            bar.set_length(n as u64);
            bar.set_position(k as u64);
            bar.set_message(name.to_string());
        },
    )?;
    bar.finish_and_clear();
    for step in &summary.steps {
        println!(
            "{:>3} {:<14} {:>7.2} s  {}",
            step.index, step.command, step.seconds, step.detail
        );
    }
    println!(
        "{} commands in {:.1} s; outputs, summary.json and summary.md in {}; recording in {}",
        summary.steps.len(),
        summary.seconds,
        out.display(),
        rrd.display()
    );
    Ok(summary)
}
