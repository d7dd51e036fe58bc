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
        // Each phase, the damped fall and the undamped rest, has its own time limit.
        assert!(scene.settle_time > 0.0 && scene.settle_time <= 2.0 * job.drop.max_time + 0.01);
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
        // At rest as the trials judge it: watched under their physics with no hand near,
        // no shoe moves as far as a knocked neighbour or rises as far as a lifted one.
        let objects: Vec<_> = shapes
            .iter()
            .zip(&scene.objects)
            .map(|(shape, o)| (crate::grasp::trial::GraspObject::new(shape.clone()), o.pose))
            .collect();
        let config = crate::grasp::clutter::ClutterConfig::default();
        assert_eq!(
            crate::eval::pick::restless(&objects, 0.0, &config).unwrap(),
            0,
            "scene {k} is not at rest under the trials' physics"
        );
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

#[test]
fn a_dropped_pole_comes_to_rest_lying_down_and_only_then_is_still() {
    let job = FallingJob::default();
    let pole = SharedShape::cuboid(0.01, 0.01, 0.2);
    // Standing on its end, tilted 10°: not still, it falls over.
    let tilt = Quat::from_rotation_y(10f32.to_radians());
    let standing = Pose::new(tilt, tilt * Vec3::new(0.0, 0.0, 0.2) + Vec3::Z * 0.002).unwrap();
    assert!(!still(
        std::slice::from_ref(&pole),
        &[standing],
        &job.drop,
        &job.rest_physics
    ));
    let settled = simulate_drop(
        std::slice::from_ref(&pole),
        &[standing],
        &job.drop,
        &job.physics,
        &job.rest_physics,
    );
    assert!(settled.at_rest);
    let lying = settled.poses[0];
    assert!(lying.translation().z < 0.02, "{lying:?} is not lying down");
    assert!(still(
        std::slice::from_ref(&pole),
        &[lying],
        &job.drop,
        &job.rest_physics
    ));
    // With no time to fall, it is not at rest.
    let hurried = DropConfig {
        max_time: 0.1,
        ..job.drop
    };
    let cut = simulate_drop(
        &[pole],
        &[standing],
        &hurried,
        &job.physics,
        &job.rest_physics,
    );
    assert!(!cut.at_rest);
}
