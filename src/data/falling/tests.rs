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
        assert!(
            scene.settle_time < job.drop.max_time,
            "scene {k} never came to rest"
        );
        let meshes = placed_meshes(&dir, &scene).unwrap();
        let mut lowest = f32::INFINITY;
        for (mesh, o) in meshes.iter().zip(&scene.objects) {
            let (lo, _) = mesh.bounds().unwrap();
            assert!(
                lo.z > -0.002,
                "{} sinks {} mm into the plane",
                o.object,
                -lo.z * 1000.0
            );
            lowest = lowest.min(lo.z);
        }
        // Something lies on the plane (the colliders pad the meshes by up to a voxel).
        assert!(
            lowest < 0.008,
            "nothing touches the plane: lowest mesh point {lowest} m"
        );
        // Colliders enclose the meshes, so non-penetrating colliders mean non-penetrating shoes.
        let shapes: Vec<SharedShape> = scene
            .objects
            .iter()
            .map(|o| {
                let (_, mesh) = load_object(&dir, &o.object).unwrap();
                ConvexParts::cached(&object_dir(&dir, &o.object), &mesh, Decomposition::VHACD_64)
                    .unwrap()
                    .shape()
                    .unwrap()
            })
            .collect();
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
