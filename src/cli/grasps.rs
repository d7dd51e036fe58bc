//! `nerfgrasp grasps ...`: physics-scored grasp labels, verification, pictures.

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, Subcommand};
use nerfgrasp::data::dataset::DatasetManifest;
use nerfgrasp::eval::grasps::CalibrationLatents;
use nerfgrasp::grasp::annotate::{
    AnnotateJob, GraspFile, Objects, Shard, labels_file_name, object_dir_grasp_object,
};
use nerfgrasp::grasp::candidates::CandidateConfig;
use nerfgrasp::grasp::gripper::{Gripper, project_gripper_path};
use nerfgrasp::grasp::picture::{grasp_camera, render_state, strip};
use nerfgrasp::grasp::trial::{TrialConfig, run_trial, verify};
use nerfgrasp::train::grasp_head::{GraspHeadConfig, GraspHeadJob};
use nerfgrasp::{Error, Result};

use super::{bounds, progress};

#[derive(Subcommand, Debug)]
pub enum GraspsCommand {
    /// Label every object of a dataset with physics-scored grasps (`grasps.json`).
    Annotate(AnnotateArgs),
    /// Score given grasps on a ground-truth object.
    Verify(VerifyArgs),
    /// Picture of one grasp: the gripper closed on the object, and after lifting and shaking.
    Show(ShowArgs),
    /// Choose the collision filter's thresholds for a model on its training objects
    /// (writes `<model>/filter.json`, which `grasp` and `eval grasps` then use).
    CalibrateFilter(CalibrateArgs),
    /// How a fixed set of labelled grasps scores as each trial setting (force, friction, shake,
    /// perturbation) is halved and doubled.
    Sensitivity(SensitivityArgs),
    /// Train the grasp head Φ of a pre-trained model on the dataset's labels (the backbone,
    /// radiance heads and latents stay as they are) and write the model to `--out`.
    Train(TrainArgs),
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The pre-trained model.
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// The dataset it was trained on, labelled (`grasps annotate`).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Model folder to write (may be `--model` itself).
    #[arg(long)]
    out: PathBuf,
    /// Training steps.
    #[arg(long, default_value_t = GraspHeadConfig::default().steps, value_parser = bounds::count(1, 10_000_000))]
    steps: usize,
    /// Grasp labels per step.
    #[arg(long, default_value_t = GraspHeadConfig::default().grasps_per_step, value_parser = bounds::count(1, 1 << 20))]
    grasps: usize,
    /// RMSprop learning rate of Φ.
    #[arg(long, default_value_t = GraspHeadConfig::default().lr)]
    lr: f32,
    /// Weight of over-prediction in the score loss (the paper's λ).
    #[arg(long, default_value_t = GraspHeadConfig::default().lambda)]
    lambda: f32,
    /// Weight of the rotation loss.
    #[arg(long, default_value_t = GraspHeadConfig::default().rotation_weight)]
    rotation_weight: f32,
    /// Continue from the model's own Φ instead of fresh weights.
    #[arg(long)]
    keep_head: bool,
    /// Labelled training objects held out and scored.
    #[arg(long, default_value_t = GraspHeadConfig::default().validation_objects, value_parser = bounds::count(0, 100_000))]
    validation_objects: usize,
    /// Use only the first this-many labelled training objects.
    #[arg(long, value_parser = bounds::count(1, 10_000_000))]
    max_objects: Option<usize>,
    /// Steps between scorings of the held-out objects.
    #[arg(long, default_value_t = GraspHeadConfig::default().validate_every, value_parser = bounds::count(1, 10_000_000))]
    validate_every: usize,
    /// Seed of Φ's initial weights, the held-out split and the batches.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct SensitivityArgs {
    /// A labelled dataset (`grasps annotate` has run).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Objects whose labels are scored (the first ones of the dataset).
    #[arg(long, default_value_t = 4, value_parser = bounds::count(1, 1000))]
    objects: usize,
    /// Labelled grasps per object (the first ones of its `grasps.json`).
    #[arg(long, default_value_t = 16, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_CANDIDATES))]
    grasps: usize,
    /// Perturbed trials per grasp and setting.
    #[arg(long, default_value_t = 20, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Fraction of trials that must hold for a grasp to count as a success.
    #[arg(long, default_value_t = 0.5)]
    success: f32,
    /// Seed of the perturbations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Markdown table to write (also printed).
    #[arg(long, default_value = "sensitivity.md")]
    out: PathBuf,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// The model folder to calibrate (writes its `filter.json`).
    #[arg(long)]
    model: PathBuf,
    /// The dataset the model was trained on (its objects' grasp labels).
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Training objects to use.
    #[arg(long, default_value_t = 64)]
    objects: usize,
    /// Fraction of the good labelled grasps each threshold keeps.
    #[arg(long, default_value_t = 0.9)]
    keep: f32,
    /// How far (metres) the open gripper must clear the fitted surface (the filter's
    /// `clearance`, stored with the thresholds).
    #[arg(long, default_value_t = 0.0)]
    clearance: f32,
    /// Measure the sums on latents fitted from each object's view 0 (the default fit), as the
    /// filter meets shapes at test time, instead of the training latents.
    #[arg(long)]
    fitted: bool,
    /// Keep the `--fitted` fits here and reuse them.
    #[arg(long, requires = "fitted")]
    fits: Option<PathBuf>,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct GripperArgs {
    /// Gripper URDF (default: the project's 8 cm parallel-jaw gripper).
    #[arg(long)]
    pub gripper: Option<PathBuf>,
}

impl GripperArgs {
    /// The gripper: the URDF given, or the shipped 8 cm one (compiled in).
    pub fn load(&self) -> nerfgrasp::Result<Gripper> {
        match &self.gripper {
            Some(path) => Gripper::load(path),
            None => Gripper::shipped(8),
        }
    }

    /// The gripper's URDF as a file, for jobs that hand it to their workers by path.
    pub fn path(&self) -> PathBuf {
        self.gripper
            .clone()
            .unwrap_or_else(|| project_gripper_path(8))
    }
}

#[derive(Args, Debug)]
pub struct AnnotateArgs {
    /// The dataset to label (`nerfgrasp dataset shoes`); labels go into its object folders.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Perturbed trials per grasp (the paper's N).
    #[arg(long, default_value_t = 50, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Candidates per object.
    #[arg(
        long,
        default_value_t = 200,
        value_parser = bounds::count(1, nerfgrasp::grasp::MAX_CANDIDATES)
    )]
    candidates: usize,
    /// Label only objects i, i+n, i+2n, … (split a dataset over machines). `auto/n` takes i
    /// from the scheduler (Kubernetes' JOB_COMPLETION_INDEX, Slurm's SLURM_ARRAY_TASK_ID);
    /// `auto` takes n from SLURM_ARRAY_TASK_COUNT too.
    #[arg(long, default_value = "0/1")]
    shard: Shard,
    /// Label only this split's objects (their labels are the same as in a run over all).
    #[arg(long, value_enum, default_value_t = Objects::All)]
    split: Objects,
    /// Seed of the candidates and the perturbed trials (the same seed gives the same labels).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// Object folder (`<dataset>/objects/<id>`).
    #[arg(long)]
    object: PathBuf,
    /// Grasps in the object's frame: a `grasps.json` or a JSON array of grasps.
    #[arg(long)]
    grasps: PathBuf,
    /// Perturbed trials per grasp.
    #[arg(long, default_value_t = 50, value_parser = bounds::count(1, nerfgrasp::grasp::MAX_TRIALS))]
    trials: usize,
    /// Seed of the perturbed trials.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the scored grasps here (JSON array); otherwise they are printed.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    gripper: GripperArgs,
}

#[derive(Args, Debug)]
pub struct ShowArgs {
    /// Object folder (`<dataset>/objects/<id>`).
    #[arg(long)]
    object: PathBuf,
    /// Grasps in the object's frame: a `grasps.json` or a JSON array of grasps.
    #[arg(long)]
    grasps: PathBuf,
    /// Which grasp (default: the best scored).
    #[arg(long)]
    index: Option<usize>,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Width and height of each of the two pictures, pixels.
    #[arg(long, default_value_t = 256, value_parser = bounds::image_side)]
    size: u32,
    #[command(flatten)]
    gripper: GripperArgs,
}

pub fn run(command: GraspsCommand) -> Result<()> {
    match command {
        GraspsCommand::Annotate(args) => annotate(args),
        GraspsCommand::Verify(args) => verify_command(args),
        GraspsCommand::Show(args) => show(args),
        GraspsCommand::CalibrateFilter(args) => calibrate(args),
        GraspsCommand::Sensitivity(args) => sensitivity(args),
        GraspsCommand::Train(args) => train(args),
    }
}

fn train(args: TrainArgs) -> Result<()> {
    let gripper = args.gripper.load()?;
    let job = GraspHeadJob {
        model: args.model,
        dataset: args.dataset,
        labels: labels_file_name(&gripper.name),
        out: args.out.clone(),
        config: GraspHeadConfig {
            steps: args.steps,
            grasps_per_step: args.grasps,
            lr: args.lr,
            lambda: args.lambda,
            rotation_weight: args.rotation_weight,
            reinit: !args.keep_head,
            validation_objects: args.validation_objects,
            max_objects: args.max_objects,
            validate_every: args.validate_every,
            seed: args.seed,
        },
        command: super::command_line(),
    };
    let bar = progress::bar("grasp head", args.steps as u64, "steps");
    let last = job.run(&|s| {
        bar.set_position(s.step as u64);
        if let Some(v) = &s.validation {
            bar.set_message(format!(
                "held-out top-1 label score {:.3} (oracle {:.3}, random {:.3})",
                v.top1_label_score, v.oracle_top1, v.random
            ));
        }
    })?;
    bar.finish_and_clear();
    match &last.validation {
        Some(v) => println!(
            "wrote {}: held-out objects' score loss {:.4}, rotation loss {:.4}; the labelled candidate Φ ranks first scores {:.3} (top 5: {:.3}; best label {:.3}, mean label {:.3})",
            args.out.display(),
            v.score_loss,
            v.rotation_loss,
            v.top1_label_score,
            v.top5_label_score,
            v.oracle_top1,
            v.random
        ),
        None => println!("wrote {} (no objects held out)", args.out.display()),
    }
    Ok(())
}

fn sensitivity(args: SensitivityArgs) -> Result<()> {
    if !(args.success > 0.0 && args.success <= 1.0) {
        return Err(Error::invalid(
            "--success",
            format!("{} is not a fraction in (0, 1]", args.success),
        ));
    }
    let gripper = args.gripper.load()?;
    let manifest = DatasetManifest::load(&args.dataset)?;
    let mut objects = Vec::new();
    for id in manifest.objects().iter().take(args.objects) {
        let dir = args.dataset.join("objects").join(id);
        let (_, object) = object_dir_grasp_object(&dir)?;
        let mut grasps = GraspFile::load(dir.join("grasps.json"))?.grasps;
        grasps.truncate(args.grasps);
        objects.push((object, grasps));
    }
    let total = (nerfgrasp::grasp::sensitivity::variations(&TrialConfig::default()).len()) as u64;
    let bar = progress::bar("sensitivity", total, "settings");
    let rows = nerfgrasp::grasp::sensitivity::sensitivity(
        &gripper,
        &objects,
        args.trials,
        args.seed,
        args.success,
        &TrialConfig::default(),
        &|_| bar.inc(1),
    )?;
    bar.finish_and_clear();
    let table = nerfgrasp::grasp::sensitivity::markdown(&rows);
    nerfgrasp::io::write_bytes_atomic(&args.out, table.as_bytes())?;
    print!("{table}");
    Ok(())
}

fn calibrate(args: CalibrateArgs) -> Result<()> {
    if !(args.keep > 0.0 && args.keep <= 1.0) {
        return Err(Error::invalid(
            "--keep",
            format!("{} is not a fraction in (0, 1]", args.keep),
        ));
    }
    let model = nerfgrasp::train::model::Model::load(&args.model, None)?;
    let gripper = args.gripper.load()?;
    let bar = progress::bar(
        "calibrate",
        args.objects.min(model.latents.ids.len()) as u64,
        "objects",
    );
    let calibration = nerfgrasp::eval::grasps::calibrate_filter(
        &model,
        &args.dataset,
        &gripper,
        args.objects,
        args.keep,
        args.clearance,
        &if args.fitted {
            CalibrationLatents::Fitted {
                fit: nerfgrasp::train::fit::FitConfig::default(),
                out: args.fits.clone(),
            }
        } else {
            CalibrationLatents::Trained
        },
        &|done, _| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    let path = args.model.join("filter.json");
    nerfgrasp::io::save_json(&path, &calibration)?;
    println!(
        "wrote {}: T_open = {:.1}, T_closed = {:.1} ({} good grasps on {} objects)",
        path.display(),
        calibration.config.t_open,
        calibration.config.t_closed,
        calibration.grasps,
        calibration.objects
    );
    Ok(())
}

fn annotate(args: AnnotateArgs) -> Result<()> {
    let job = AnnotateJob {
        gripper: args.gripper.path(),
        trials: args.trials,
        seed: args.seed,
        candidates: CandidateConfig {
            count: args.candidates,
            ..CandidateConfig::default()
        },
        trial: TrialConfig::default(),
        shard: args.shard,
        objects: args.split,
    };
    let manifest = DatasetManifest::load(&args.dataset)?;
    let selected = job.selected(&manifest);
    let mine = selected.len();
    let bar = progress::bar("grasps", (mine * args.candidates) as u64, "candidates");
    let last = std::sync::Mutex::new((usize::MAX, 0usize));
    job.run(&args.dataset, &|object, done, total| {
        let mut last = last.lock().expect("progress lock");
        if last.0 != object {
            *last = (object, 0);
        }
        // Objects with fewer clear candidates than asked still count in full when they finish.
        let step = if done == total {
            args.candidates.saturating_sub(last.1)
        } else {
            done - last.1
        };
        bar.inc(step as u64);
        last.1 = if done == total { args.candidates } else { done };
        true
    })?;
    bar.finish_and_clear();
    let gripper = Gripper::load(&job.gripper)?;
    let mut all = Vec::new();
    for (_, id) in &selected {
        let dir = args.dataset.join("objects").join(id);
        all.extend(GraspFile::load(dir.join(labels_file_name(&gripper.name)))?.grasps);
    }
    let histogram = GraspFile::histogram(&all);
    println!(
        "labelled {} grasps on {} objects; score histogram (0.0–1.0 in tenths): {histogram:?}",
        all.len(),
        mine
    );
    Ok(())
}

fn verify_command(args: VerifyArgs) -> Result<()> {
    let gripper = args.gripper.load()?;
    let (_, object) = object_dir_grasp_object(&args.object)?;
    let grasps = GraspFile::load_grasps(&args.grasps)?;
    let scores = verify(
        &gripper,
        &object,
        &grasps,
        args.trials,
        args.seed,
        &TrialConfig::default(),
    )?;
    let scored: Vec<_> = grasps
        .iter()
        .zip(&scores)
        .map(|(g, &score)| nerfgrasp::grasp::Grasp { score, ..*g })
        .collect();
    match &args.out {
        Some(path) => {
            nerfgrasp::io::save_json(path, &scored)?;
            println!(
                "wrote {} ({} grasps, mean score {:.3})",
                path.display(),
                scored.len(),
                scores.iter().sum::<f32>() / scores.len().max(1) as f32
            );
        }
        None => println!(
            "{}",
            serde_json::to_string_pretty(&scored).expect("grasps serialise")
        ),
    }
    Ok(())
}

fn show(args: ShowArgs) -> Result<()> {
    let gripper = args.gripper.load()?;
    let (mesh, object) = object_dir_grasp_object(&args.object)?;
    let grasps = GraspFile::load_grasps(&args.grasps)?;
    let index = match args.index {
        Some(i) => i,
        None => (0..grasps.len())
            .max_by(|&a, &b| grasps[a].score.total_cmp(&grasps[b].score))
            .unwrap_or(0),
    };
    let grasp = grasps.get(index).ok_or_else(|| {
        Error::invalid(
            "--index",
            format!(
                "grasp {index} requested but {} holds {}",
                args.grasps.display(),
                grasps.len()
            ),
        )
    })?;
    let outcome = run_trial(&gripper, &object, &grasp.pose()?, &TrialConfig::default());
    let (Some(closed), Some(end)) = (outcome.closed, outcome.end) else {
        return Err(Error::invalid(
            "grasp",
            format!("grasp {index}: the open gripper collides with the object"),
        ));
    };
    let mesh = Arc::new(mesh);
    let camera = grasp_camera(&gripper, &closed, args.size, 0.45)?;
    let a = render_state(&gripper, mesh.clone(), &closed, &camera, 4)?;
    let camera = grasp_camera(&gripper, &end, args.size, 0.45)?;
    let b = render_state(&gripper, mesh, &end, &camera, 4)?;
    let (width, height, pixels) = strip(&[a, b]);
    nerfgrasp::render::image::save_rgb8(&args.out, width, height, pixels)?;
    println!(
        "wrote {} (grasp {index}, labelled score {:.2}; this unperturbed trial {})",
        args.out.display(),
        grasp.score,
        if outcome.held { "held" } else { "dropped" }
    );
    Ok(())
}
