//! The grasp-head stage on a hand-made model and labels.

use super::*;
use crate::field::FieldConfig;
use crate::grasp::annotate::AnnotateSettings;
use crate::grasp::grasp_frame;
use crate::train::model::LatentTable;

fn temp(tag: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("nerfgrasp-grasp-head-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A model of six objects (fresh decoders, random latents) and labels for five of them whose
/// score is a function of position: grasps at x > 0 hold, at x < 0 they do not.
fn setup(dir: &Path) -> Model {
    let config = FieldConfig::default();
    let mut rng = Rng::new(3);
    let ids: Vec<String> = (0..6).map(|i| format!("obj_{i}")).collect();
    let model = Model {
        params: DecoderParams::init(config, 1).unwrap(),
        latents: LatentTable {
            ids: ids.clone(),
            dim: config.latent_dim,
            codes: (0..6 * config.latent_dim)
                .map(|_| rng.normal() * 0.3)
                .collect(),
        },
    };
    model
        .save(dir.join("model"), &ModelRecord::untrained(1, "test"))
        .unwrap();
    crate::io::write_bytes_atomic(dir.join("model/filter.json"), b"{}").unwrap();
    for id in &ids[..5] {
        let grasps = (0..40)
            .map(|_| {
                let x = rng.uniform(-0.1, 0.1);
                Grasp {
                    position: Vec3::new(x, rng.uniform(-0.05, 0.05), 0.02),
                    rotation: grasp_frame(Vec3::Y, -Vec3::Z),
                    width: 0.03,
                    score: if x > 0.0 { 1.0 } else { 0.0 },
                }
            })
            .collect();
        let file = GraspFile {
            object: id.clone(),
            settings: AnnotateSettings {
                gripper: "test".into(),
                trials: 1,
                seed: 0,
                candidates: Default::default(),
                trial: Default::default(),
                physics: crate::physics::PHYSICS_VERSION,
            },
            grasps,
        };
        let folder = dir.join("data/objects").join(id);
        std::fs::create_dir_all(&folder).unwrap();
        crate::io::save_json(folder.join("grasps.json"), &file).unwrap();
    }
    model
}

fn job(dir: &Path, config: GraspHeadConfig) -> GraspHeadJob {
    GraspHeadJob {
        model: dir.join("model"),
        dataset: dir.join("data"),
        labels: "grasps.json".into(),
        out: dir.join("out"),
        config,
        command: "nerfgrasp grasps train".into(),
    }
}

#[test]
fn training_the_head_learns_the_labels_and_leaves_the_rest_of_the_model_alone() {
    let dir = temp("learns");
    let before = setup(&dir);
    let config = GraspHeadConfig {
        steps: 300,
        grasps_per_step: 128,
        validation_objects: 1,
        validate_every: 100,
        ..GraspHeadConfig::default()
    };
    let last = job(&dir, config).run(&|_| {}).unwrap();
    let after = Model::load(dir.join("out"), None).unwrap();
    // Only Φ's own layers changed.
    assert_eq!(after.latents, before.latents);
    let (a, b) = (after.params.layers(), before.params.layers());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        if name.starts_with("grasp") {
            assert_ne!(x, y, "{name} was not trained");
        } else {
            assert_eq!(x, y, "{name} changed");
        }
    }
    // The held-out object's labels follow the same rule, so its ranking comes out right.
    let v = last.validation.clone().unwrap();
    assert_eq!(v.oracle_top1, 1.0);
    assert!((v.random - 0.5).abs() < 0.3, "{v:?}");
    assert_eq!(v.top1_label_score, 1.0, "{v:?}");
    assert!(v.top5_label_score >= 0.8, "{v:?}");
    let log = read_log(dir.join("out/grasp_head_log.jsonl")).unwrap();
    let first = log.iter().find_map(|s| s.validation.clone()).unwrap();
    assert!(
        v.score_loss < first.score_loss,
        "{} then {}",
        first.score_loss,
        v.score_loss
    );
    let record: HeadRecord = crate::io::load_json(dir.join("out/grasp_head.json")).unwrap();
    assert_eq!(record.train_objects, 4);
    assert_eq!(record.validation_objects, vec!["obj_0".to_string()]);
    assert!(dir.join("out/filter.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_rotation_weight_of_zero_leaves_the_rotation_untrained_and_no_labels_is_an_error() {
    let dir = temp("weights");
    setup(&dir);
    let run = |rotation_weight| {
        let config = GraspHeadConfig {
            steps: 100,
            grasps_per_step: 64,
            validation_objects: 1,
            validate_every: 100,
            rotation_weight,
            ..GraspHeadConfig::default()
        };
        job(&dir, config).run(&|_| {}).unwrap().validation.unwrap()
    };
    let (with, without) = (run(1.0), run(0.0));
    assert!(
        with.rotation_loss < without.rotation_loss,
        "{} vs {}",
        with.rotation_loss,
        without.rotation_loss
    );
    let mut missing = job(&dir, GraspHeadConfig::default());
    missing.labels = "grasps_parallel_jaw_6cm.json".into();
    let err = missing.run(&|_| {}).unwrap_err().to_string();
    assert!(err.contains("grasps_parallel_jaw_6cm.json"), "{err}");
    let bad = GraspHeadConfig {
        lr: f32::NAN,
        ..GraspHeadConfig::default()
    };
    assert!(job(&dir, bad).run(&|_| {}).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
