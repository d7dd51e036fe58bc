//! The ground-truth renderer against closed-form scenes.

use std::sync::Arc;

use glam::Vec3;

use super::*;
use crate::camera::Intrinsics;
use crate::mesh::cuboid;
use crate::mesh::marching::{Grid, marching_cubes};

fn sphere(radius: f32) -> TriMesh {
    let grid = Grid::covering(Vec3::splat(-1.2 * radius), Vec3::splat(1.2 * radius), 96);
    let values = grid.sample(|p| p.length() - radius);
    let mut m = marching_cubes(&grid, &values, 0.0);
    m.materials = vec![crate::mesh::Material {
        name: "s".into(),
        color: [0.8, 0.4, 0.2],
        texture: None,
    }];
    m
}

#[test]
fn a_sphere_has_the_projected_area_and_centre_depth() {
    let r = 0.1;
    let distance = 1.0;
    let scene = GtScene {
        instances: vec![Instance::new(Arc::new(sphere(r)), Pose::IDENTITY)],
        ground: None,
        lighting: Lighting::default(),
    };
    let k = Intrinsics::from_fov_x(128, 128, 0.6911).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.0, -distance, 0.0), Vec3::ZERO, Vec3::Z).unwrap();
    let image = scene.render(&camera, 4);
    let coverage: f32 = image.rgba.iter().map(|p| p[3]).sum();
    let radius_px = k.fx * r / (distance * distance - r * r).sqrt();
    let expected = std::f32::consts::PI * radius_px * radius_px;
    assert!(
        (coverage - expected).abs() / expected < 0.02,
        "mask area {coverage} vs {expected}"
    );
    // Centre pixels (the image centre is between pixels 63 and 64).
    let centre = image.depth[64 * 128 + 64];
    assert!(
        (centre - (distance - r)).abs() < 1e-3,
        "centre depth {centre}"
    );
    assert_eq!(image.instance[64 * 128 + 64], 1);
    assert_eq!(image.instance[0], 0);
    assert_eq!(image.depth[0], 0.0);
    // Partial coverage appears only on the silhouette.
    let partial = image
        .rgba
        .iter()
        .filter(|p| p[3] > 0.0 && p[3] < 1.0)
        .count();
    assert!(partial > 0 && (partial as f32) < 4.0 * 2.0 * std::f32::consts::PI * radius_px);
}

#[test]
fn a_floating_box_shadows_the_plane_below() {
    let ground = Ground {
        height: 0.0,
        color: [0.5, 0.5, 0.5],
    };
    let lighting = Lighting {
        to_light: Vec3::Z,
        ambient: 0.3,
    };
    let mut box_mesh = cuboid(Vec3::splat(0.05));
    box_mesh.materials = vec![crate::mesh::Material::default()];
    let scene = GtScene {
        instances: vec![Instance::new(
            Arc::new(box_mesh),
            Pose::from_translation(Vec3::new(0.0, 0.0, 0.2)).unwrap(),
        )],
        ground: Some(ground),
        lighting,
    };
    // Looking at the ground obliquely from the side, so the shadow and the lit ground are both visible.
    let k = Intrinsics::from_fov_x(96, 96, 0.9).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.0, -0.8, 0.6), Vec3::ZERO, Vec3::Z).unwrap();
    let image = scene.render(&camera, 1);
    let mut shadowed = 0;
    let mut lit = 0;
    for y in 0..96u32 {
        for x in 0..96u32 {
            let i = (y * 96 + x) as usize;
            if image.instance[i] != 0 || image.depth[i] == 0.0 {
                continue;
            }
            // Ground point under this pixel.
            let (o, d) = camera.pixel_ray(x, y);
            let p = o + d * image.depth[i];
            assert!(p.z.abs() < 1e-4, "ground point at height {}", p.z);
            let under_box = p.x.abs() < 0.049 && p.y.abs() < 0.049;
            let away = p.x.abs() > 0.051 || p.y.abs() > 0.051;
            let c = image.rgba[i][0];
            if under_box {
                assert!((c - 0.5 * 0.3).abs() < 1e-5, "shadowed ground {c}");
                shadowed += 1;
            } else if away {
                assert!((c - 0.5).abs() < 1e-5, "lit ground {c} at {p}");
                lit += 1;
            }
            assert_eq!(image.rgba[i][3], 1.0);
        }
    }
    assert!(
        shadowed > 50 && lit > 1000,
        "shadowed {shadowed}, lit {lit}"
    );
}

#[test]
fn sample_offsets_are_spread_inside_the_pixel() {
    let s = sample_offsets(4);
    assert_eq!(s.len(), 4);
    assert!(
        s.iter()
            .all(|&(x, y)| (0.0..1.0).contains(&x) && (0.0..1.0).contains(&y))
    );
    let quadrants: std::collections::BTreeSet<(bool, bool)> =
        s.iter().map(|&(x, y)| (x < 0.5, y < 0.5)).collect();
    assert_eq!(quadrants.len(), 4);
}
