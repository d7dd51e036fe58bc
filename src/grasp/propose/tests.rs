//! Proposals from a decoder and the collision filter on an analytic field.

use glam::Quat;

use super::*;
use crate::field::solid::SolidField;
use crate::field::{DecoderParams, FieldConfig};
use crate::grasp::filter::{FilterConfig, GripperClouds};
use crate::grasp::grasp_frame;
use crate::grasp::gripper::{Gripper, project_gripper_path};
use crate::occupancy::{DensityGrid, SceneDensity};
use crate::raytrace::PlacedVolume;

fn decoder() -> CpuDecoder {
    CpuDecoder::new(&DecoderParams::init(FieldConfig::default(), 3).unwrap())
}

fn latent(seed: u64) -> Vec<f32> {
    let mut rng = crate::rng::Rng::new(seed);
    (0..64).map(|_| rng.normal() * 0.5).collect()
}

/// Closing along x, approaching from above (−z), tool centre at `at`.
fn top_grasp(at: Vec3) -> Grasp {
    Grasp {
        position: at,
        rotation: grasp_frame(Vec3::X, -Vec3::Z),
        width: 0.08,
        score: 1.0,
    }
}

#[test]
fn proposals_are_ranked_top_k_and_deterministic() {
    let d = decoder();
    let z = latent(1);
    let objects = [ProposalObject {
        pose: Pose::IDENTITY,
        volume: Volume::cuboid(Vec3::new(0.12, 0.05, 0.06)).unwrap(),
        latent: &z,
    }];
    let all = grid_proposals(&d, &objects, 8, 0.08).unwrap();
    assert_eq!(all.len(), 512);
    assert!(all.windows(2).all(|w| w[0].grasp.score >= w[1].grasp.score));
    let config = ProposalConfig {
        resolution: 8,
        top_k: 5,
        ..ProposalConfig::default()
    };
    let top = propose(&d, &objects, &config, 0.08, None).unwrap();
    assert_eq!(top, all[..5].to_vec());
    assert_eq!(propose(&d, &objects, &config, 0.08, None).unwrap(), top);
    // Spread out: the best still leads, every pair is at least 5 cm apart, and each kept
    // grasp is the best of those far enough from the ones before it.
    let spread = top_proposals(&all, 5, 0.05, None).unwrap();
    assert_eq!(spread.len(), 5);
    assert_eq!(spread[0], all[0]);
    for (i, a) in spread.iter().enumerate() {
        for b in &spread[..i] {
            assert!(a.grasp.position.distance(b.grasp.position) >= 0.05);
        }
        let next = all
            .iter()
            .find(|p| {
                spread[..i]
                    .iter()
                    .all(|b| p.grasp.position.distance(b.grasp.position) >= 0.05)
            })
            .unwrap();
        assert_eq!(a, next);
    }
    assert!(top_proposals(&all, 5, -1.0, None).is_err());
    // A top K past the candidates (a request's `top_k` is a user's number) is all of them;
    // it once asked for a vector of that capacity and panicked.
    assert_eq!(
        top_proposals(&all, usize::MAX, 0.0, None).unwrap().len(),
        all.len()
    );
    for p in &top {
        let r = p.grasp.rotation;
        assert!(
            (r.transpose() * r - glam::Mat3::IDENTITY).abs_diff_eq(glam::Mat3::ZERO, 1e-4)
                && (r.determinant() - 1.0).abs() < 1e-4
        );
    }
}

#[test]
fn moving_an_object_moves_its_grasps() {
    let d = decoder();
    let z = latent(2);
    let volume = Volume::cuboid(Vec3::new(0.1, 0.05, 0.05)).unwrap();
    let here = [ProposalObject {
        pose: Pose::IDENTITY,
        volume,
        latent: &z,
    }];
    let moved_pose = Pose::new(
        Quat::from_rotation_z(1.1) * Quat::from_rotation_x(0.3),
        Vec3::new(0.4, -0.2, 0.1),
    )
    .unwrap();
    let there = [ProposalObject {
        pose: moved_pose,
        ..here[0]
    }];
    let config = ProposalConfig {
        resolution: 10,
        top_k: 5,
        ..ProposalConfig::default()
    };
    let (a, b) = (
        propose(&d, &here, &config, 0.08, None).unwrap(),
        propose(&d, &there, &config, 0.08, None).unwrap(),
    );
    for (a, b) in a.iter().zip(&b) {
        let expected = a.grasp.transformed(&moved_pose);
        assert!(expected.position.distance(b.grasp.position) < 1e-5);
        assert!(expected.rotation.abs_diff_eq(b.grasp.rotation, 1e-5));
        assert_eq!(a.grasp.score, b.grasp.score);
    }
}

/// A 5 cm box at the origin, optionally a neighbour where the open left finger goes, in a
/// field of density 50/m inside every volume.
fn filter_scene(neighbour: bool) -> (Vec<PlacedVolume>, SolidField) {
    let small = Volume::cuboid(Vec3::splat(0.025)).unwrap();
    let mut volumes = vec![(Pose::IDENTITY, small)];
    if neighbour {
        volumes.push((
            Pose::from_translation(Vec3::new(0.06, 0.0, 0.0)).unwrap(),
            Volume::cuboid(Vec3::new(0.02, 0.05, 0.05)).unwrap(),
        ));
    }
    let placed = volumes
        .iter()
        .map(|&(p, v)| PlacedVolume::new(p, v))
        .collect();
    let field = SolidField::flat(
        &volumes
            .iter()
            .map(|&(_, v)| (v, [0.5; 3]))
            .collect::<Vec<_>>(),
        50.0,
    );
    (placed, field)
}

#[test]
fn the_filter_keeps_a_clear_grasp_and_rejects_collisions_and_the_ground() {
    let gripper = Gripper::load(project_gripper_path(8)).unwrap();
    let clouds = GripperClouds::sample(&gripper, &FilterConfig::default()).unwrap();
    assert_eq!((clouds.open.len(), clouds.closed.len()), (1000, 1000));
    let config = FilterConfig {
        t_open: 20.0,
        t_closed: 20.0,
        ..FilterConfig::default()
    };
    let grasp = top_grasp(Vec3::ZERO);

    let (volumes, field) = filter_scene(false);
    let filter = GraspFilter {
        clouds: &clouds,
        config: &config,
        density: &SceneDensity {
            volumes: &volumes,
            field: &field,
        },
    };
    let clear = filter
        .judge(&[grasp, top_grasp(Vec3::new(0.0, 0.0, 0.3))])
        .unwrap();
    assert!(clear[0].keep, "{:?}", clear[0]);
    assert!(clear[0].open_density.unwrap() < 20.0 && clear[0].closed_density.unwrap() > 20.0);
    // Far above the box the closed fingers hold nothing.
    assert!(
        !clear[1].keep && clear[1].closed_density == Some(0.0) && clear[1].open_density.is_none(),
        "{:?}",
        clear[1]
    );

    let (volumes, field) = filter_scene(true);
    let crowded = GraspFilter {
        clouds: &clouds,
        config: &config,
        density: &SceneDensity {
            volumes: &volumes,
            field: &field,
        },
    };
    let verdict = crowded.judge(&[grasp]).unwrap()[0];
    assert!(
        !verdict.keep && verdict.open_density.is_some_and(|d| d > 20.0),
        "{verdict:?}"
    );

    let (volumes, field) = filter_scene(false);
    let grounded = FilterConfig {
        ground: Some(0.0),
        ..config.clone()
    };
    let on_ground = GraspFilter {
        clouds: &clouds,
        config: &grounded,
        density: &SceneDensity {
            volumes: &volumes,
            field: &field,
        },
    };
    let verdict = on_ground.judge(&[grasp]).unwrap()[0];
    assert!(!verdict.keep && verdict.below_ground, "{verdict:?}");
}

#[test]
fn the_gridded_filter_agrees_with_exact_queries() {
    let gripper = Gripper::load(project_gripper_path(8)).unwrap();
    let clouds = GripperClouds::sample(&gripper, &FilterConfig::default()).unwrap();
    let config = FilterConfig {
        t_open: 20.0,
        t_closed: 20.0,
        ..FilterConfig::default()
    };
    let grasps = [top_grasp(Vec3::ZERO), top_grasp(Vec3::new(0.0, 0.0, 0.3))];
    for neighbour in [false, true] {
        let (volumes, field) = filter_scene(neighbour);
        let exact = SceneDensity {
            volumes: &volumes,
            field: &field,
        };
        let grid = DensityGrid::sample(&volumes, &field, 128).unwrap();
        let judge = |density: &dyn crate::occupancy::DensitySource| {
            GraspFilter {
                clouds: &clouds,
                config: &config,
                density,
            }
            .judge(&grasps)
            .unwrap()
        };
        for (a, b) in judge(&exact).iter().zip(judge(&grid)) {
            assert_eq!(a.keep, b.keep, "{a:?} vs {b:?}");
            // A step field (the worst case) blurs over one cell at its edges; sums stay close.
            let near = |x: Option<f32>, y: Option<f32>| match (x, y) {
                (Some(x), Some(y)) => (x - y).abs() <= 0.2 * x.max(y) + 5.0,
                (x, y) => x == y,
            };
            assert!(near(a.closed_density, b.closed_density), "{a:?} vs {b:?}");
            assert!(near(a.open_density, b.open_density), "{a:?} vs {b:?}");
        }
    }
}

/// With a clearance the open cloud lies that far out from the gripper (outward, whatever the
/// winding of the gripper's meshes), and the closed cloud is as it was.
#[test]
fn clearance_holds_the_open_cloud_off_the_gripper() {
    let gripper = Gripper::load(project_gripper_path(8)).unwrap();
    let clearance = 0.004;
    let tight = GripperClouds::sample(&gripper, &FilterConfig::default()).unwrap();
    let clear = GripperClouds::sample(
        &gripper,
        &FilterConfig {
            clearance,
            ..FilterConfig::default()
        },
    )
    .unwrap();
    assert_eq!(tight.closed, clear.closed);
    let palm = gripper.palm_pose(&Pose::IDENTITY);
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let parts = gripper.placed_shapes(&palm, open);
    let mut far_enough = 0;
    for (a, b) in tight.open.iter().zip(&clear.open) {
        assert!((a.distance(*b) - clearance).abs() < 1e-5);
        let nearest = parts
            .iter()
            .map(|(pose, s)| s.distance_to_point(&crate::physics::to_rapier(pose), *b, true))
            .fold(f32::INFINITY, f32::min);
        far_enough += usize::from(nearest > clearance - 1e-4);
    }
    // Pushed along inward normals they would lie inside their own part. Only points on a face
    // that runs into a neighbouring part (the fingers meet the palm) come nearer.
    // (88 % on the project gripper; pushed inwards it would be none.)
    assert!(far_enough * 4 >= tight.open.len() * 3, "{far_enough}");
}

/// A small box on the axis just behind the open hand's back at the grasp: the grasp pose is
/// clear, the way in is not. Judged at the grasp alone it is kept; with the approach judged,
/// refused, with the sum that refused it.
#[test]
fn the_filter_judges_the_way_in_when_asked() {
    let gripper = Gripper::load(project_gripper_path(8)).unwrap();
    let clouds = GripperClouds::sample(&gripper, &FilterConfig::default()).unwrap();
    let back = clouds.open.iter().map(|p| -p.z).fold(f32::MIN, f32::max);
    let (mut volumes, _) = filter_scene(false);
    let cube = Volume::cuboid(Vec3::splat(0.01)).unwrap();
    let above = Pose::from_translation(Vec3::Z * (back + 0.015)).unwrap();
    volumes.push(PlacedVolume::new(above, cube));
    let field = SolidField::flat(
        &[
            (Volume::cuboid(Vec3::splat(0.025)).unwrap(), [0.5; 3]),
            (cube, [0.5; 3]),
        ],
        50.0,
    );
    let judge = |approach: f32| {
        let config = FilterConfig {
            t_open: 20.0,
            t_closed: 20.0,
            approach,
            ..FilterConfig::default()
        };
        GraspFilter {
            clouds: &clouds,
            config: &config,
            density: &SceneDensity {
                volumes: &volumes,
                field: &field,
            },
        }
        .judge(&[top_grasp(Vec3::ZERO)])
        .unwrap()[0]
    };
    let alone = judge(0.0);
    assert!(alone.keep && alone.approach_density.is_none(), "{alone:?}");
    let swept = judge(0.08);
    assert!(
        !swept.keep && swept.approach_density.is_some_and(|d| d > 20.0),
        "{swept:?}"
    );
    assert!(
        FilterConfig {
            approach: 0.6,
            ..FilterConfig::default()
        }
        .validate()
        .is_err()
    );
}
