//! Falling scenes: settled, non-penetrating, rendered with masks.

use super::*;
use crate::camera::Transforms;
use crate::data::dataset::ShoesJob;

fn temp(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-fall-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn dropped_shoes_rest_on_the_plane_without_interpenetrating() {
    let dir = temp("scenes");
    let shoes = ShoesJob {
        objects: 4,
        test: 3,
        seed: 2,
        views: ViewConfig {
            views: 1,
            width: 16,
            height: 16,
            spp: 1,
            ..ViewConfig::default()
        },
        cell: 0.006,
    };
    assert!(shoes.run(&dir, &|_, _| true).unwrap());
    let job = FallingJob {
        scenes: 2,
        views: ViewConfig {
            views: 3,
            width: 48,
            height: 48,
            spp: 1,
            ..FallingJob::default().views
        },
        ..FallingJob::default()
    };
    assert!(job.run(&dir, &|_, _| true).unwrap());
    for k in 0..2 {
        let scene = FallingScene::load(&dir, &scene_id(k)).unwrap();
        assert!((3..=5).contains(&scene.objects.len()));
        // Undamped, a pile may creep past the 1 mm rest tolerance until the time cap (8 of
        // the 32 shipped scenes do); the re-drop below bounds what a trial would see.
        assert!(scene.settle_time > 0.0 && scene.settle_time <= job.drop.max_time + 0.01);
        let meshes = placed_meshes(&dir, &scene).unwrap();
        let mut lowest = f32::INFINITY;
        for (mesh, o) in meshes.iter().zip(&scene.objects) {
            let (lo, _) = mesh.bounds().unwrap();
            // The trials' contacts let a carved shoe sink millimetres into the plane (5 mm
            // here; 2.3 mm median, 8 mm at most in the 32 shipped scenes): the trials' own
            // table holds them as deep, so the scenes rest as the trials find them.
            assert!(
                lo.z > -0.008,
                "{} sinks {} mm into the plane",
                o.object,
                -lo.z * 1000.0
            );
            lowest = lowest.min(lo.z);
        }
        // Something lies on the plane (the colliders round the meshes by a millimetre or two).
        assert!(
            lowest < 0.004,
            "nothing touches the plane: lowest mesh point {lowest} m"
        );
        // Colliders enclose the meshes, so non-penetrating colliders mean non-penetrating shoes.
        let shapes: Vec<SharedShape> = scene
            .objects
            .iter()
            .map(|o| {
                let (_, mesh) = load_object(&dir, &o.object).unwrap();
                ConvexParts::cached(
                    &object_dir(&dir, &o.object),
                    &mesh,
                    Decomposition::default(),
                )
                .unwrap()
                .shape()
                .unwrap()
            })
            .collect();
        // At rest without the fall's damping: dropped again from where they lie, undamped,
        // nothing moves a centimetre.
        let poses: Vec<Pose> = scene.objects.iter().map(|o| o.pose).collect();
        let undamped = DropConfig {
            damping: (0.0, 0.0),
            max_time: 2.0,
            ..job.drop
        };
        let rest = job.rest_physics;
        let (again, _) = simulate_drop(&shapes, &poses, &undamped, &rest, &rest);
        for (i, (a, b)) in poses.iter().zip(&again).enumerate() {
            let moved = (a.translation() - b.translation()).length();
            assert!(moved < 0.01, "scene {k} object {i} moved {moved} m at rest");
        }
        for i in 0..shapes.len() {
            for j in i + 1..shapes.len() {
                let contact = rapier3d::parry::query::contact(
                    &to_rapier(&scene.objects[i].pose),
                    shapes[i].as_ref(),
                    &to_rapier(&scene.objects[j].pose),
                    shapes[j].as_ref(),
                    0.0,
                )
                .unwrap();
                if let Some(c) = contact {
                    assert!(
                        c.dist > -0.002,
                        "objects {i} and {j} interpenetrate by {} mm",
                        -c.dist * 1000.0
                    );
                }
            }
        }
        // Views load through transforms.json and their masks name the objects.
        let sdir = scene_dir(&dir, &scene_id(k));
        let transforms = Transforms::load(sdir.join("transforms.json")).unwrap();
        assert_eq!(transforms.frames.len(), 3);
        let mut seen = std::collections::BTreeSet::new();
        for f in &transforms.frames {
            let mask = image::open(sdir.join(f.extra["mask_path"].as_str().unwrap()))
                .unwrap()
                .to_luma8();
            seen.extend(mask.pixels().map(|p| p.0[0]).filter(|&v| v > 0));
        }
        assert!(seen.iter().all(|&v| (v as usize) <= scene.objects.len()));
        assert!(!seen.is_empty());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
