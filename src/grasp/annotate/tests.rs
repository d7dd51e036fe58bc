//! The annotation job on a tiny generated dataset.

use std::sync::atomic::{AtomicUsize, Ordering};

use super::*;
use crate::data::dataset::ShoesJob;
use crate::data::views::ViewConfig;
use crate::grasp::gripper::project_gripper_path;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-annotate-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn tiny_dataset(dir: &Path) {
    let job = ShoesJob {
        objects: 2,
        test: 1,
        seed: 3,
        views: ViewConfig {
            views: 1,
            width: 8,
            height: 8,
            spp: 1,
            ..ViewConfig::default()
        },
        cell: 0.008,
    };
    assert!(job.run(dir, &|_, _| true).unwrap());
}

fn job(shard: Shard) -> AnnotateJob {
    AnnotateJob {
        objects: Objects::All,
        gripper: project_gripper_path(8),
        trials: 3,
        seed: 1,
        candidates: CandidateConfig {
            count: 10,
            ..CandidateConfig::default()
        },
        trial: TrialConfig::default(),
        shard,
    }
}

#[test]
fn labels_every_object_and_resumes_after_a_kill() {
    let whole = temp("whole");
    tiny_dataset(&whole);
    assert!(
        job(Shard { index: 0, count: 1 })
            .run(&whole, &|_, _, _| true)
            .unwrap()
    );
    let manifest = DatasetManifest::load(&whole).unwrap();
    for id in manifest.objects() {
        let file = GraspFile::load(object_dir(&whole, &id).join("grasps.json")).unwrap();
        // Coarse test meshes leave fewer clear antipodal pairs than asked for; never more.
        assert!(
            !file.grasps.is_empty() && file.grasps.len() <= 10,
            "{} grasps",
            file.grasps.len()
        );
        assert!(file.grasps.iter().all(|g| (0.0..=1.0).contains(&g.score)));
        assert!(!object_dir(&whole, &id).join("grasps.partial.json").exists());
    }

    // Killed after the first batch, then resumed: the same labels.
    let resumed = temp("resumed");
    tiny_dataset(&resumed);
    let calls = AtomicUsize::new(0);
    let done = job(Shard { index: 0, count: 1 })
        .run(&resumed, &|_, _, _| {
            calls.fetch_add(1, Ordering::SeqCst);
            false
        })
        .unwrap();
    assert!(!done);
    assert_eq!(calls.into_inner(), 1, "stopped after the first batch");
    let first = &manifest.objects()[0];
    assert!(
        object_dir(&resumed, first)
            .join("grasps.partial.json")
            .exists()
    );
    assert!(
        job(Shard { index: 0, count: 1 })
            .run(&resumed, &|_, _, _| true)
            .unwrap()
    );
    for id in manifest.objects() {
        let a = GraspFile::load(object_dir(&whole, &id).join("grasps.json")).unwrap();
        let b = GraspFile::load(object_dir(&resumed, &id).join("grasps.json")).unwrap();
        assert_eq!(a, b, "{id}");
    }
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&resumed).unwrap();
}

#[test]
fn shards_split_the_objects() {
    let dir = temp("shards");
    tiny_dataset(&dir);
    assert!(
        job(Shard { index: 1, count: 2 })
            .run(&dir, &|_, _, _| true)
            .unwrap()
    );
    let ids = DatasetManifest::load(&dir).unwrap().objects();
    assert!(!object_dir(&dir, &ids[0]).join("grasps.json").exists());
    assert!(object_dir(&dir, &ids[1]).join("grasps.json").exists());
    assert_eq!("1/2".parse::<Shard>(), Ok(Shard { index: 1, count: 2 }));
    assert!("2/2".parse::<Shard>().is_err() && "x".parse::<Shard>().is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn each_gripper_has_its_own_labels_file() {
    let dir = temp("grippers");
    tiny_dataset(&dir);
    let whole = Shard { index: 0, count: 1 };
    assert!(job(whole).run(&dir, &|_, _, _| true).unwrap());
    let six = AnnotateJob {
        gripper: project_gripper_path(6),
        ..job(whole)
    };
    assert!(six.run(&dir, &|_, _, _| true).unwrap());
    for id in DatasetManifest::load(&dir).unwrap().objects() {
        let eight = GraspFile::load(object_dir(&dir, &id).join("grasps.json")).unwrap();
        let six =
            GraspFile::load(object_dir(&dir, &id).join("grasps_parallel_jaw_6cm.json")).unwrap();
        assert_eq!(eight.settings.gripper, "parallel_jaw_8cm");
        assert_eq!(six.settings.gripper, "parallel_jaw_6cm");
        assert_ne!(six.grasps, eight.grasps);
    }
    assert_eq!(labels_file_name("a/../b c"), "grasps_a____b_c.json");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Labels simulated in an older physics (a file without `physics`, as every label before
/// version 2) are made again by the same job; labels with other settings are still refused.
#[test]
fn labels_of_older_physics_are_made_again() {
    let dir = temp("physics");
    tiny_dataset(&dir);
    let whole = Shard { index: 0, count: 1 };
    assert!(job(whole).run(&dir, &|_, _, _| true).unwrap());
    let id = &DatasetManifest::load(&dir).unwrap().objects()[0];
    let path = object_dir(&dir, id).join("grasps.json");
    let fresh = GraspFile::load(&path).unwrap();
    assert!(fresh.settings.current_physics());
    // As a label of the first physics was written: no `physics` field, other scores.
    let mut old: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    old["settings"].as_object_mut().unwrap().remove("physics");
    old["grasps"][0]["score"] = serde_json::json!(0.123);
    std::fs::write(&path, old.to_string()).unwrap();
    let stale = GraspFile::load(&path).unwrap();
    assert_eq!(stale.settings.physics, 1);
    assert!(!stale.settings.current_physics());
    assert!(job(whole).run(&dir, &|_, _, _| true).unwrap());
    assert_eq!(
        GraspFile::load(&path).unwrap(),
        fresh,
        "made again, as before"
    );
    // Other settings are not silently replaced.
    let other = AnnotateJob {
        trials: 4,
        ..job(whole)
    };
    let e = other.run(&dir, &|_, _, _| true).unwrap_err().to_string();
    assert!(e.contains("other settings"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Shards chosen through a scheduler's variables (here a Kubernetes Indexed Job's, as the
/// manifest in `docs/cluster/` runs them) label every object once, into the same files a single
/// machine writes.
#[test]
fn scheduler_shards_merge_to_the_single_machine_result() {
    let whole = temp("merge-whole");
    tiny_dataset(&whole);
    assert!(job(Shard::WHOLE).run(&whole, &|_, _, _| true).unwrap());
    let sharded = temp("merge-shards");
    tiny_dataset(&sharded);
    for index in 0..3 {
        let env = |name: &str| (name == crate::shard::KUBERNETES_INDEX).then(|| index.to_string());
        let shard = Shard::parse_with("auto/3", env).unwrap();
        assert!(job(shard).run(&sharded, &|_, _, _| true).unwrap());
    }
    for id in DatasetManifest::load(&whole).unwrap().objects() {
        let file = |dir: &Path| GraspFile::load(object_dir(dir, &id).join("grasps.json")).unwrap();
        assert_eq!(file(&whole), file(&sharded), "{id}");
    }
    std::fs::remove_dir_all(&whole).unwrap();
    std::fs::remove_dir_all(&sharded).unwrap();
}
