//! `nerfgrasp eval`: the paper's evaluation protocols on a dataset's test split.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use nerfgrasp::Result;
use nerfgrasp::eval::views::{ViewEvalConfig, evaluate_views};
use nerfgrasp::train::fit::FitConfig;
use nerfgrasp::train::model::Model;

#[derive(Subcommand, Debug)]
pub enum EvalCommand {
    /// Novel views from one image (the paper's Table 1), few-view fits and falling scenes.
    Views(ViewsArgs),
}

#[derive(Args, Debug)]
pub struct ViewsArgs {
    #[arg(long)]
    model: PathBuf,
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `views.md`, `views.json` and per-object results (a rerun skips finished ones).
    #[arg(long, default_value = "eval/views")]
    out: PathBuf,
    #[arg(long, default_value_t = ViewEvalConfig::default().candidates)]
    candidates: usize,
    #[arg(long, default_value_t = ViewEvalConfig::default().held_out)]
    held_out: usize,
    /// Epochs of each screening fit of a candidate input view.
    #[arg(long, default_value_t = ViewEvalConfig::default().screen_epochs)]
    screen_epochs: usize,
    /// Held-out views a screening fit is scored on.
    #[arg(long, default_value_t = ViewEvalConfig::default().screen_views)]
    screen_views: usize,
    /// Epochs of the final fits.
    #[arg(long, default_value_t = FitConfig::default().epochs)]
    epochs: usize,
    /// Input view counts of the few-view rows (comma separated).
    #[arg(long, value_delimiter = ',', default_values_t = ViewEvalConfig::default().few_view)]
    few_view: Vec<usize>,
    #[arg(long, default_value_t = ViewEvalConfig::default().falling_views)]
    falling_views: usize,
    /// Evaluate only the first N test objects.
    #[arg(long)]
    max_objects: Option<usize>,
    /// Evaluate only the first N falling scenes (0: none).
    #[arg(long)]
    max_scenes: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(command: EvalCommand) -> Result<()> {
    match command {
        EvalCommand::Views(args) => views(args),
    }
}

fn views(args: ViewsArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let config = ViewEvalConfig {
        candidates: args.candidates,
        held_out: args.held_out,
        screen_epochs: args.screen_epochs,
        screen_views: args.screen_views,
        fit: FitConfig {
            epochs: args.epochs,
            seed: args.seed,
            ..FitConfig::default()
        },
        few_view: args.few_view,
        falling_views: args.falling_views,
        max_objects: args.max_objects,
        max_scenes: args.max_scenes,
    };
    let report = evaluate_views(&model, &args.dataset, &config, Some(&args.out), &|m| {
        eprintln!("{m}")
    })?;
    let markdown = report.markdown();
    nerfgrasp::io::write_bytes_atomic(args.out.join("views.md"), markdown.as_bytes())?;
    nerfgrasp::io::save_json(args.out.join("views.json"), &report)?;
    println!("{markdown}");
    println!("wrote {}", args.out.join("views.md").display());
    Ok(())
}
