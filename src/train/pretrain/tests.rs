//! Pre-training on a tiny generated dataset.

use super::*;
use crate::camera::Transforms;
use crate::data::dataset::{ShoesJob, object_dir};
use crate::data::views::ViewConfig;
use crate::grasp::Grasp;
use crate::grasp::annotate::{AnnotateSettings, GraspFile};
use crate::grasp::grasp_frame;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-pretrain-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Three shoes (two for training) with 6 small views each and a few hand-made grasp labels.
fn tiny_dataset(dir: &Path) {
    let job = ShoesJob {
        objects: 3,
        test: 1,
        seed: 9,
        views: ViewConfig {
            views: 6,
            width: 24,
            height: 24,
            spp: 1,
            radius: 0.6,
            ..ViewConfig::default()
        },
        cell: 0.008,
    };
    assert!(job.run(dir, &|_, _| true).unwrap());
    for id in DatasetManifest::load(dir).unwrap().objects() {
        let grasps = (0..6)
            .map(|i| Grasp {
                position: Vec3::new(0.02 * i as f32, 0.0, 0.01),
                rotation: grasp_frame(Vec3::Y, -Vec3::Z),
                width: 0.03,
                score: (i % 2) as f32,
            })
            .collect();
        let settings = AnnotateSettings {
            gripper: "test".into(),
            trials: 1,
            seed: 0,
            candidates: Default::default(),
            trial: Default::default(),
            physics: crate::physics::PHYSICS_VERSION,
        };
        crate::io::save_json(
            object_dir(dir, &id).join("grasps.json"),
            &GraspFile {
                object: id.clone(),
                settings,
                grasps,
            },
        )
        .unwrap();
    }
}

fn config(steps: usize) -> PretrainConfig {
    PretrainConfig {
        steps,
        rays_per_step: 256,
        images_per_step: 4,
        grasps_per_step: 16,
        samples_per_ray: 24,
        lr_decoder: 2e-3,
        lr_latent: 2e-3,
        checkpoint_every: 10,
        log_every: 1,
        validation_views: 2,
        validation_objects: 2,
        validation_rays: 64,
        validate_every: 20,
        // Grids rebuilt every 5 steps, so that a resume lands between two rebuilds.
        occupancy_every: 5,
        ..PretrainConfig::default()
    }
}

#[test]
fn validation_views_are_held_out_and_scored_and_a_finished_run_is_not_rewritten() {
    let dir = temp("validate");
    tiny_dataset(&dir);
    let job = PretrainJob {
        dataset: dir.clone(),
        out: dir.join("model"),
        config: config(40),
        command: "test".into(),
    };
    job.run(false, &|_| true).unwrap().expect("finished");
    let log = read_log(dir.join("model/train_log.jsonl")).unwrap();
    let validated: Vec<usize> = log
        .iter()
        .filter(|r| r.val_psnr.is_some())
        .map(|r| r.step)
        .collect();
    assert_eq!(validated, [20, 40]);
    let val = |step: usize| log[step - 1].val_psnr.unwrap();
    assert!(
        val(20).is_finite() && val(40) > 5.0,
        "{} {}",
        val(20),
        val(40)
    );

    // The validation views are the last two of each object's six, and training never draws them.
    let ids = DatasetManifest::load(&dir).unwrap().split.train;
    let objects: Vec<TrainObject> = ids
        .iter()
        .map(|id| TrainObject::load(&dir, id, true).unwrap())
        .collect();
    let c = config(40);
    assert_eq!(training_views(&objects[0], &c), 4);
    let set = ValidationSet::new(&objects, &c);
    assert_eq!(set.views.len(), 2 * 2);
    assert!(
        set.views
            .iter()
            .all(|&(o, v, _)| v >= training_views(&objects[o], &c))
    );

    // Resuming a finished run is refused and leaves its model.json as it was.
    let record = std::fs::read(dir.join("model/model.json")).unwrap();
    let err = job.run(true, &|_| true).unwrap_err().to_string();
    assert!(err.contains("already finished"), "{err}");
    assert_eq!(std::fs::read(dir.join("model/model.json")).unwrap(), record);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn pretraining_lowers_the_loss_and_raises_psnr() {
    let dir = temp("learn");
    tiny_dataset(&dir);
    let job = PretrainJob {
        dataset: dir.clone(),
        out: dir.join("model"),
        config: config(60),
        command: "test".into(),
    };
    let model = job.run(false, &|_| true).unwrap().expect("finished");
    let log = read_log(dir.join("model/train_log.jsonl")).unwrap();
    assert_eq!(log.len(), 60);
    let mean =
        |r: &[StepReport], f: fn(&StepReport) -> f64| r.iter().map(f).sum::<f64>() / r.len() as f64;
    let (early, late) = (&log[..10], &log[50..]);
    assert!(
        mean(late, |r| r.rgb) < 0.7 * mean(early, |r| r.rgb),
        "rgb loss {} → {}",
        mean(early, |r| r.rgb),
        mean(late, |r| r.rgb)
    );
    assert!(mean(late, |r| r.psnr) > mean(early, |r| r.psnr) + 1.0);
    assert!(
        log.iter()
            .all(|r| r.grasp_score > 0.0 || r.grasp_rotation > 0.0)
    );
    // The saved model loads back and holds one latent per training object.
    let back = Model::load(dir.join("model"), Some(&FieldConfig::default())).unwrap();
    assert_eq!(back, model);
    assert_eq!(
        back.latents.ids,
        DatasetManifest::load(&dir).unwrap().split.train
    );
    // Running again into the same folder without --resume is refused.
    let err = job.run(false, &|_| true).unwrap_err().to_string();
    assert!(err.contains("--resume"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_killed_run_resumes_to_the_same_result() {
    let dir = temp("resume");
    tiny_dataset(&dir);
    let whole = PretrainJob {
        dataset: dir.clone(),
        out: dir.join("whole"),
        config: config(25),
        command: "test".into(),
    };
    let a = whole.run(false, &|_| true).unwrap().unwrap();
    let killed = PretrainJob {
        out: dir.join("killed"),
        ..PretrainJob {
            dataset: dir.clone(),
            out: PathBuf::new(),
            config: config(25),
            command: "test".into(),
        }
    };
    // Stop at step 13: a checkpoint is written there (and one at 10 before it).
    assert!(killed.run(false, &|r| r.step < 13).unwrap().is_none());
    let stored = TrainState::load(
        &dir.join("killed/checkpoint.safetensors"),
        &config(25),
        &DatasetManifest::load(&dir).unwrap().split.train,
    )
    .unwrap();
    assert_eq!(stored.step, 13, "the last checkpoint is intact");
    // It keeps what the grids in use were built from: the state at step 10.
    assert_eq!(stored.grid_source.as_ref().map(|g| g.step), Some(10));
    let b = killed.run(true, &|_| true).unwrap().unwrap();
    assert_eq!(a, b, "resumed run differs from the uninterrupted one");
    let (la, lb) = (
        read_log(dir.join("whole/train_log.jsonl")).unwrap(),
        read_log(dir.join("killed/train_log.jsonl")).unwrap(),
    );
    assert_eq!(la.len(), lb.len());
    for (x, y) in la.iter().zip(&lb) {
        assert_eq!((x.step, x.loss), (y.step, y.loss));
    }
    // Other settings cannot resume this run.
    let other = PretrainJob {
        config: PretrainConfig {
            lr_decoder: 1e-2,
            ..config(25)
        },
        ..killed
    };
    assert!(
        other
            .run(true, &|_| true)
            .unwrap_err()
            .to_string()
            .contains("other settings")
    );
    // The step count may differ: a 12-step run extended to 25 retraces the 25-step run, and
    // a run cannot be resumed to fewer steps than its checkpoint holds.
    let job = |steps| PretrainJob {
        dataset: dir.clone(),
        out: dir.join("short"),
        config: config(steps),
        command: "test".into(),
    };
    job(12).run(false, &|_| true).unwrap().unwrap();
    assert_eq!(job(25).run(true, &|_| true).unwrap().unwrap(), a);
    let err = job(5).run(true, &|_| true).unwrap_err().to_string();
    assert!(err.contains("past the 5"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Samples in empty cells get no gradient: with grids that no density fills, every sample is
/// left out and the decoders end where they started; with the default grids they train.
#[test]
fn samples_in_empty_cells_are_left_out_of_training() {
    let dir = temp("occupancy");
    tiny_dataset(&dir);
    let run = |occupancy, out: &str| {
        PretrainJob {
            dataset: dir.clone(),
            out: dir.join(out),
            config: PretrainConfig {
                grasps: false,
                occupancy,
                ..config(6)
            },
            command: "test".into(),
        }
        .run(false, &|_| true)
        .unwrap()
        .unwrap()
    };
    let start = DecoderParams::init(config(6).field, config(6).seed).unwrap();
    let empty = run(
        Some(OccupancyConfig {
            resolution: 4,
            threshold: 1e9,
        }),
        "empty",
    );
    assert_eq!(empty.params, start, "the decoders moved without samples");
    let trained = run(PretrainConfig::default().occupancy, "default");
    assert_ne!(trained.params, start);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Termination leaves out the samples behind where a ray's transmittance falls below it: at
/// 0.999 (a ray ends almost at once) fewer samples are trained on than without, and the
/// decoders still train.
#[test]
fn samples_behind_a_terminated_ray_are_left_out_of_training() {
    let dir = temp("termination");
    tiny_dataset(&dir);
    let kept = |termination: f32, out: &str| {
        let reports = std::cell::RefCell::new(Vec::new());
        let model = PretrainJob {
            dataset: dir.clone(),
            out: dir.join(out),
            config: PretrainConfig {
                grasps: false,
                occupancy: None,
                termination,
                ..config(4)
            },
            command: "test".into(),
        }
        .run(false, &|r| {
            reports.borrow_mut().push(r.kept);
            true
        })
        .unwrap()
        .unwrap();
        (reports.into_inner(), model)
    };
    let (all, _) = kept(0.0, "dense");
    assert!(all.iter().all(|&k| k == 1.0), "{all:?}");
    let (some, model) = kept(0.999, "terminated");
    assert!(some.iter().all(|&k| k < 0.9), "{some:?}");
    let start = DecoderParams::init(config(4).field, config(4).seed).unwrap();
    assert_ne!(model.params, start);
    let bad = PretrainConfig {
        termination: 1.0,
        ..config(4)
    };
    assert!(bad.validate().is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_broken_training_image_fails_the_run_before_its_first_step() {
    let dir = temp("broken");
    tiny_dataset(&dir);
    let ids = DatasetManifest::load(&dir).unwrap().split.train;
    let object = TrainObject::load(&dir, &ids[1], false).unwrap();
    let image = Transforms::image_path(&object.dir, &object.frames[2].file_path);
    std::fs::write(&image, b"not a png").unwrap();
    let job = PretrainJob {
        dataset: dir.clone(),
        out: dir.join("model"),
        config: config(40),
        command: "test".into(),
    };
    let steps = std::cell::Cell::new(0);
    let err = job
        .run(false, &|_| {
            steps.set(steps.get() + 1);
            true
        })
        .unwrap_err()
        .to_string();
    assert!(err.contains(&image.display().to_string()), "{err}");
    assert_eq!(steps.get(), 0);
    assert!(!dir.join("model/checkpoint.safetensors").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_step_reports_where_its_time_went() {
    let dir = temp("stages");
    tiny_dataset(&dir);
    let job = PretrainJob {
        dataset: dir.clone(),
        out: dir.join("model"),
        config: PretrainConfig {
            termination: 1e-3,
            ..config(6)
        },
        command: "test".into(),
    };
    let stages = std::cell::RefCell::new(Vec::new());
    job.run(false, &|r| {
        stages.borrow_mut().push(r.stages);
        true
    })
    .unwrap()
    .expect("finished");
    let stages = stages.into_inner();
    assert_eq!(stages.len(), 6);
    for s in &stages {
        assert!(s.sample > 0.0 && s.skip > 0.0 && s.gradients > 0.0, "{s:?}");
        assert!((s.total() - (s.sample + s.skip + s.gradients + s.update)).abs() < 1e-12);
    }
    // The log leaves them out.
    let log = std::fs::read_to_string(dir.join("model/train_log.jsonl")).unwrap();
    assert!(!log.contains("stages"), "{log}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_step_of_too_many_samples_is_refused() {
    let c = PretrainConfig {
        rays_per_step: 1 << 20,
        samples_per_ray: 64,
        ..PretrainConfig::default()
    };
    let err = c.validate().unwrap_err().to_string();
    assert!(err.contains("samples a step"), "{err}");
    let c = PretrainConfig {
        images_per_step: 4096,
        rays_per_step: 2048,
        ..PretrainConfig::default()
    };
    assert!(c.validate().is_err());
    assert!(PretrainConfig::default().validate().is_ok());
}
