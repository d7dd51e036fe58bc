//! The main job on the embedded default: what `cargo run --release` does with no arguments.
//! Unseen shoes on a table, one image, latents fitted through the shipped model, novel views,
//! depth, grasps filtered across the scene, and the best grasp executed in physics.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use nerfgrasp::Result;
use nerfgrasp::grasp::filter::FilterConfig;
use nerfgrasp::grasp::gripper::Gripper;
use nerfgrasp::pick::{PickConfig, run_pick};
use nerfgrasp::train::fit::FitConfig;
use nerfgrasp::train::model::SHIPPED_MODEL;

use super::grasps::GripperArgs;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Folder for the outputs (a rerun reuses its generated data).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    #[arg(long, default_value = SHIPPED_MODEL)]
    model: PathBuf,
    #[arg(long, default_value_t = PickConfig::default().shoes)]
    shoes: usize,
    #[arg(long, default_value_t = PickConfig::default().image_size)]
    size: u32,
    #[arg(long, default_value_t = PickConfig::default().views)]
    views: usize,
    #[arg(long, default_value_t = FitConfig::default().epochs)]
    epochs: usize,
    #[arg(long, default_value_t = PickConfig::default().trials)]
    trials: usize,
    #[command(flatten)]
    gripper: GripperArgs,
}

impl Default for DemoArgs {
    fn default() -> Self {
        let defaults = PickConfig::default();
        DemoArgs {
            out: "out".into(),
            model: SHIPPED_MODEL.into(),
            shoes: defaults.shoes,
            size: defaults.image_size,
            views: defaults.views,
            epochs: defaults.fit.epochs,
            trials: defaults.trials,
            gripper: GripperArgs { gripper: None },
        }
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    let defaults = PickConfig::default();
    let config = PickConfig {
        shoes: args.shoes,
        image_size: args.size,
        views: args.views,
        fit: FitConfig {
            epochs: args.epochs,
            ..defaults.fit
        },
        trials: args.trials,
        ..defaults
    };
    let gripper = Gripper::load(args.gripper.path())?;
    let filter = FilterConfig::for_model(&args.model)?;
    let clock = Instant::now();
    let report = run_pick(
        &args.model,
        &gripper,
        &filter,
        &config,
        &args.out,
        &|stage| eprintln!("[{:6.1} s] {stage}", clock.elapsed().as_secs_f64()),
    )?;
    println!("{}", report.markdown());
    println!(
        "wrote {} ({:.1} s in all)",
        args.out.display(),
        clock.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// `cargo run --release` (no arguments) runs exactly what `nerfgrasp demo` runs.
    #[test]
    fn the_default_main_job_is_the_demo_with_its_defaults() {
        let cli = crate::cli::Cli::parse_from(["nerfgrasp", "demo"]);
        let parsed = format!("{cli:?}");
        let default = format!("{:?}", DemoArgs::default());
        assert!(parsed.contains(&default), "{parsed} vs {default}");
    }
}
