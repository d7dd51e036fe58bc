//! `nerfgrasp eval`: the paper's evaluation protocols on a dataset's test split.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use nerfgrasp::Result;
use nerfgrasp::eval::ceiling::{CeilingConfig, evaluate_ceiling};
use nerfgrasp::eval::clear::{ClearConfig, evaluate_clearing};
use nerfgrasp::eval::grasps::{EVAL_MIN_SEPARATION, GraspEvalConfig, evaluate_grasps};
use nerfgrasp::eval::pick::{PickEvalConfig, evaluate_picks};
use nerfgrasp::eval::sheet::{SheetConfig, contact_sheet};
use nerfgrasp::eval::views::{ViewEvalConfig, evaluate_views};
use nerfgrasp::grasp::filter::FilterConfig;
use nerfgrasp::train::fit::FitConfig;
use nerfgrasp::train::model::Model;

use super::bounds;
use super::grasp::RehearsalArgs;
use super::grasps::GripperArgs;

#[derive(Subcommand, Debug)]
pub enum EvalCommand {
    /// Novel views from one image (the paper's Table 1), few-view fits and falling scenes.
    Views(ViewsArgs),
    /// Grasps from one image: top-1 / top-5 success in physics, filtered and unfiltered.
    Grasps(GraspsArgs),
    /// Grasps in clutter from one image: the falling scenes fitted jointly, the top 1 and
    /// top 5 over all shoes executed with every other shoe present.
    Pick(PickArgs),
    /// Every grasp an `eval grasps` report executed, executed again in this build's trials:
    /// the report's figures under this build's physics, the planning as it was.
    Rescore(RescoreArgs),
    /// Clearing the falling scenes' tables into a bin: pick, place, photograph, refit from the
    /// latents before, until the table is empty or two picks in a row fail.
    Clear(ClearArgs),
    /// The hand's ceiling on the falling scenes: candidates on each true shoe executed in
    /// clutter, so that a shoe no grasp could pick from where it lies is told from a bad fit.
    Ceiling(CeilingArgs),
    /// A contact sheet PNG: every test object's truth beside its one-view fit, from a few
    /// novel views (one row per object, truth then fit for each view).
    Sheet(SheetArgs),
}

#[derive(Args, Debug)]
pub struct RescoreArgs {
    /// The `grasps.json` an `eval grasps` wrote.
    #[arg(long)]
    report: PathBuf,
    /// The dataset whose test objects it executed on.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for the rescored `grasps.md` and `grasps.json`.
    #[arg(long, default_value = "eval/rescore")]
    out: PathBuf,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct SheetArgs {
    /// The model folder whose fits are shown.
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose test objects are shown.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Keep the fits here and reuse them: the `--out` of an `eval grasps` run with the same
    /// input view, epochs and seed shares its fits.
    #[arg(long)]
    fits: Option<PathBuf>,
    /// The view each test object is fitted from.
    #[arg(long, default_value_t = 0)]
    input_view: usize,
    /// The novel views shown, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = SheetConfig::default().views)]
    views: Vec<usize>,
    /// Epochs of each one-shot fit.
    #[arg(long, default_value_t = FitConfig::default().epochs)]
    epochs: usize,
    /// Show only the first N test objects.
    #[arg(long)]
    max_objects: Option<usize>,
    /// Seed of the fits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Args, Debug)]
pub struct GraspsArgs {
    /// The model folder (decoders, latents, filter thresholds).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose test objects are evaluated.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `grasps.md`, `grasps.json` and per-object results (a rerun skips finished ones).
    #[arg(long, default_value = "eval/grasps")]
    out: PathBuf,
    /// The view each test object is fitted from.
    #[arg(long, default_value_t = 0)]
    input_view: usize,
    /// Keep each fit's latents within this multiple of the farthest training code's distance
    /// from the codes' mean (in their spread per dimension); 0: unbounded, as the paper fits.
    #[arg(long, default_value_t = default_latent_bound(), value_parser = bounds::non_negative)]
    latent_bound: f32,
    /// Epochs of each one-shot fit.
    #[arg(long, default_value_t = FitConfig::default().epochs)]
    epochs: usize,
    /// Cells of the proposal grid along the object's longest side.
    #[arg(long, default_value_t = 32, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_PROPOSAL_GRID))]
    resolution: usize,
    /// Perturbed physics trials per executed grasp.
    #[arg(long, default_value_t = 50, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Skip proposals closer than this (metres, tool centres) to a better one, so that the top
    /// five are five different grasps.
    #[arg(long, default_value_t = EVAL_MIN_SEPARATION)]
    min_separation: f32,
    /// Also the diagnostic rows: label ceiling, training objects with their pre-trained latents
    /// and fitted from one view, test objects fitted from 4 views.
    #[arg(long)]
    diagnose: bool,
    #[command(flatten)]
    rehearsal: RehearsalArgs,
    /// Evaluate only the first N test objects.
    #[arg(long)]
    max_objects: Option<usize>,
    /// Seed of the fits and of the perturbed trials.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct PickArgs {
    /// The model folder (decoders, latents, filter thresholds).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose falling scenes are evaluated (`nerfgrasp dataset falling`).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `pick.md`, `pick.json`, per-scene results and fits (a rerun skips finished
    /// ones).
    #[arg(long, default_value = "eval/pick")]
    out: PathBuf,
    /// Epochs of each scene's joint fit.
    #[arg(long, default_value_t = FitConfig::default().epochs, value_parser = bounds::count(1, nerfgrasp::train::fit::MAX_EPOCHS))]
    epochs: usize,
    /// Input views of each scene's fit: its frames 0 to N − 1 (1: the paper's one view; a scene
    /// with fewer frames is refused).
    #[arg(long, default_value_t = 1, value_parser = bounds::count(1, 1024))]
    views: usize,
    /// Perturbed clutter trials per executed grasp.
    #[arg(long, default_value_t = 50, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Skip proposals closer than this (metres, tool centres) to a better one on the same shoe.
    #[arg(long, default_value_t = EVAL_MIN_SEPARATION, value_parser = bounds::non_negative)]
    min_separation: f32,
    #[command(flatten)]
    rehearsal: RehearsalArgs,
    /// Evaluate only the first N falling scenes.
    #[arg(long, value_parser = bounds::count(1, 100_000))]
    max_scenes: Option<usize>,
    /// Seed of the fits and the perturbed trials.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct CeilingArgs {
    /// The dataset whose falling scenes are evaluated (`nerfgrasp dataset falling`).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `ceiling.md`, `ceiling.json` and per-scene results (a rerun skips finished
    /// ones).
    #[arg(long, default_value = "eval/ceiling")]
    out: PathBuf,
    /// Candidates drawn on each true shoe, clear of it and of the table.
    #[arg(long, default_value_t = CeilingConfig::default().candidates.count, value_parser = bounds::count(1, nerfgrasp::eval::ceiling::MAX_CANDIDATES))]
    candidates: usize,
    /// Perturbed clutter trials per candidate.
    #[arg(long, default_value_t = CeilingConfig::default().trials, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Evaluate only the first N falling scenes.
    #[arg(long, value_parser = bounds::count(1, 100_000))]
    max_scenes: Option<usize>,
    /// Seed of the candidates and the trials.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct ClearArgs {
    /// The model folder (decoders, latents, filter thresholds).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose falling scenes are cleared (`nerfgrasp dataset falling`).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `clear.md`, `clear.json`, per-scene results and fits (a rerun skips finished
    /// ones; the first fits are `eval pick`'s, so one folder can serve both).
    #[arg(long, default_value = "eval/clear")]
    out: PathBuf,
    /// Epochs of each scene's first joint fit.
    #[arg(long, default_value_t = FitConfig::default().epochs, value_parser = bounds::count(1, nerfgrasp::train::fit::MAX_EPOCHS))]
    epochs: usize,
    /// Keep each fit's latents within this multiple of the farthest training code's distance
    /// from the codes' mean (in their spread per dimension); 0: unbounded, as the paper fits.
    #[arg(long, default_value_t = default_latent_bound(), value_parser = bounds::non_negative)]
    latent_bound: f32,
    /// Epochs of each refit after a pick, warm-started from the latents before it.
    #[arg(long, default_value_t = 10, value_parser = bounds::count(1, nerfgrasp::train::fit::MAX_EPOCHS))]
    refit_epochs: usize,
    /// The refits' latent learning rate (a fifth of the first fit's).
    #[arg(long, default_value_t = nerfgrasp::eval::clear::REFIT_LR, value_parser = bounds::positive)]
    refit_lr: f32,
    /// Rank the surface candidates by a rehearsal on the fitted shapes too (slower; it
    /// refuses grasps that fail there, so a pick may find none).
    #[arg(long)]
    rehearse: bool,
    #[command(flatten)]
    rehearsal: RehearsalArgs,
    /// How far (metres) the open gripper must stay clear of the fitted shapes (default: the
    /// model's `filter.json`): a margin for fits that are millimetres off, whose pads would
    /// brush and drag the true shoe on the way in.
    #[arg(long, value_parser = bounds::non_negative)]
    clearance: Option<f32>,
    /// How far back along each grasp's approach (metres) the filter judges the open gripper
    /// too (default: the whole approach the pick and place comes in by; 0: the grasp pose
    /// alone).
    #[arg(long, value_parser = bounds::non_negative)]
    approach_check: Option<f32>,
    /// The closed fingers' density sum a grasp needs (default: the model's `filter.json`).
    #[arg(long, value_parser = bounds::non_negative)]
    t_closed: Option<f32>,
    /// Photographs each fit sees: view 0 and cameras turned evenly about the table from it.
    #[arg(long, default_value_t = 1, value_parser = bounds::count(1, nerfgrasp::eval::clear::MAX_VIEWS))]
    views: usize,
    /// When a plan finds no grasp, photograph the shoes left from a camera that frames them
    /// and fit them again (as a first fit, from their latents) before the clearing ends.
    #[arg(long)]
    look_closer: bool,
    /// When a plan finds no grasp, plan once more with the filter's closed-fingers threshold
    /// at this fraction (0 to 1) before the clearing ends.
    #[arg(long, value_parser = bounds::positive)]
    relax_closed: Option<f32>,
    /// Clear only the first N falling scenes.
    #[arg(long, value_parser = bounds::count(1, 100_000))]
    max_scenes: Option<usize>,
    /// Seed of the fits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct ViewsArgs {
    /// The model folder (decoders, latents, filter thresholds).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose test objects are evaluated.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Folder for `views.md`, `views.json` and per-object results (a rerun skips finished ones).
    #[arg(long, default_value = "eval/views")]
    out: PathBuf,
    /// Candidate input views screened per test object (the best is kept, as the paper does).
    #[arg(long, default_value_t = ViewEvalConfig::default().candidates)]
    candidates: usize,
    /// Held-out views each final fit is scored on.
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
    /// Views of each falling scene the joint fit is scored on.
    #[arg(long, default_value_t = ViewEvalConfig::default().falling_views)]
    falling_views: usize,
    /// Evaluate only the first N test objects.
    #[arg(long)]
    max_objects: Option<usize>,
    /// Evaluate only the first N falling scenes (0: none).
    #[arg(long)]
    max_scenes: Option<usize>,
    /// Seed of the fits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(command: EvalCommand) -> Result<()> {
    match command {
        EvalCommand::Views(args) => views(args),
        EvalCommand::Grasps(args) => grasps(args),
        EvalCommand::Pick(args) => pick(args),
        EvalCommand::Rescore(args) => rescore(args),
        EvalCommand::Clear(args) => clear(args),
        EvalCommand::Ceiling(args) => ceiling(args),
        EvalCommand::Sheet(args) => sheet(args),
    }
}

fn sheet(args: SheetArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let config = SheetConfig {
        input_view: args.input_view,
        views: args.views,
        fit: FitConfig {
            epochs: args.epochs,
            seed: args.seed,
            ..FitConfig::default()
        },
        max_objects: args.max_objects,
    };
    let sheet = contact_sheet(&model, &args.dataset, &config, args.fits.as_deref(), &|m| {
        eprintln!("{m}")
    })?;
    sheet.save(&args.out)?;
    println!(
        "wrote {} ({}×{}: per row one test object, per view its truth then its fit from view {})",
        args.out.display(),
        sheet.width,
        sheet.height,
        config.input_view
    );
    Ok(())
}

fn grasps(args: GraspsArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let gripper = args.gripper.load()?;
    let mut config = GraspEvalConfig::new(FilterConfig::for_model(&args.model)?);
    config.input_view = args.input_view;
    config.fit.epochs = args.epochs;
    config.fit.seed = args.seed;
    config.fit.latent_bound = latent_bound(args.latent_bound);
    config.proposal.resolution = args.resolution;
    config.proposal.min_separation = args.min_separation;
    config.diagnose = args.diagnose;
    config.rehearsal = args.rehearsal.config();
    config.trials = args.trials;
    config.seed = args.seed;
    config.max_objects = args.max_objects;
    let report = with_step_bar("eval grasps", |progress| {
        evaluate_grasps(
            &model,
            &args.dataset,
            &gripper,
            &config,
            Some(&args.out),
            progress,
        )
    })?;
    write_report(&args.out, "grasps", &report.markdown(), &report)
}

fn rescore(args: RescoreArgs) -> Result<()> {
    let report: nerfgrasp::eval::grasps::GraspEvalReport = nerfgrasp::io::load_json(&args.report)?;
    let gripper = args.gripper.load()?;
    let rescored = with_step_bar("eval rescore", |progress| {
        nerfgrasp::eval::grasps::rescore(&report, &args.dataset, &gripper, progress)
    })?;
    write_report(&args.out, "grasps", &rescored.markdown(), &rescored)
}

fn pick(args: PickArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let gripper = args.gripper.load()?;
    let mut config = PickEvalConfig::new(FilterConfig::for_model(&args.model)?);
    config.fit.epochs = args.epochs;
    config.fit.seed = args.seed;
    config.views = args.views;
    config.proposal.min_separation = args.min_separation;
    config.methods = PickEvalConfig::rankings(args.rehearsal.config());
    config.trials = args.trials;
    config.seed = args.seed;
    config.max_scenes = args.max_scenes;
    let report = with_step_bar("eval pick", |progress| {
        evaluate_picks(
            &model,
            &args.dataset,
            &gripper,
            &config,
            Some(&args.out),
            progress,
        )
    })?;
    write_report(&args.out, "pick", &report.markdown(), &report)
}

fn ceiling(args: CeilingArgs) -> Result<()> {
    let gripper = args.gripper.load()?;
    let mut config = CeilingConfig {
        trials: args.trials,
        seed: args.seed,
        max_scenes: args.max_scenes,
        ..CeilingConfig::default()
    };
    config.candidates.count = args.candidates;
    let report = with_step_bar("eval ceiling", |progress| {
        evaluate_ceiling(&args.dataset, &gripper, &config, Some(&args.out), progress)
    })?;
    write_report(&args.out, "ceiling", &report.markdown(), &report)
}

fn clear(args: ClearArgs) -> Result<()> {
    use nerfgrasp::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES};
    let model = Model::load(&args.model, None)?;
    let gripper = args.gripper.load()?;
    let mut filter = FilterConfig::for_model(&args.model)?;
    if let Some(clearance) = args.clearance {
        filter.clearance = clearance;
    }
    let mut config = ClearConfig::new(filter);
    if let Some(approach) = args.approach_check {
        config.filter.approach = approach;
    }
    if let Some(t_closed) = args.t_closed {
        config.filter.t_closed = t_closed;
    }
    config.fit.epochs = args.epochs;
    config.fit.seed = args.seed;
    config.fit.latent_bound = latent_bound(args.latent_bound);
    config.refit_epochs = args.refit_epochs;
    config.refit_lr = Some(args.refit_lr);
    config.views = args.views;
    config.look_closer = args.look_closer;
    config.relax_closed = args.relax_closed;
    if args.rehearse {
        config.method = ProposalMethod::Rehearsed {
            candidates: SURFACE_CANDIDATES,
            rehearsal: args.rehearsal.config(),
        };
    }
    config.max_scenes = args.max_scenes;
    let report = with_step_bar("eval clear", |progress| {
        evaluate_clearing(
            &model,
            &args.dataset,
            &gripper,
            &config,
            Some(&args.out),
            progress,
        )
    })?;
    write_report(&args.out, "clear", &report.markdown(), &report)
}

/// The `--latent-bound` default: the fits' own.
fn default_latent_bound() -> f32 {
    FitConfig::default().latent_bound.map_or(0.0, |b| b.scale)
}

/// `--latent-bound` as a fit's setting (0: none).
fn latent_bound(scale: f32) -> Option<nerfgrasp::train::region::LatentBound> {
    (scale > 0.0).then_some(nerfgrasp::train::region::LatentBound { scale })
}

/// Run `job` with a bar over the items of its current stage (objects, scenes), restarted at
/// each new stage; a line per step on stderr when the bar is hidden.
fn with_step_bar<T>(
    what: &str,
    job: impl FnOnce(&dyn Fn(&nerfgrasp::eval::Step)) -> Result<T>,
) -> Result<T> {
    let bar = super::progress::bar(what, 0, "items");
    let result = job(&|step| {
        let prefix = format!("{what} {}", step.stage);
        if bar.prefix() != prefix {
            bar.set_prefix(prefix);
            bar.reset();
        }
        bar.set_length(step.total as u64);
        bar.set_position(step.index as u64);
        bar.set_message(if step.note.is_empty() {
            step.item.to_string()
        } else {
            format!("{} ({})", step.item, step.note)
        });
        if bar.is_hidden() {
            eprintln!("{what}: {step}");
        }
    });
    bar.finish_and_clear();
    result
}

/// `<out>/<name>.md` and `<out>/<name>.json`, both or neither (so the two never describe
/// different runs), and the table on stdout.
fn write_report(
    out: &Path,
    name: &str,
    markdown: &str,
    report: &impl serde::Serialize,
) -> Result<()> {
    let md = out.join(format!("{name}.md"));
    let mut outputs = nerfgrasp::io::OutputSet::new();
    outputs.write_bytes(&md, markdown.as_bytes())?;
    outputs.write_json(out.join(format!("{name}.json")), report)?;
    outputs.commit()?;
    println!("{markdown}");
    println!("wrote {}", md.display());
    Ok(())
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
    let report = with_step_bar("eval views", |progress| {
        evaluate_views(&model, &args.dataset, &config, Some(&args.out), progress)
    })?;
    write_report(&args.out, "views", &report.markdown(), &report)
}
