//! Occupancy grids against direct density queries, and sparse renders (skipping, termination)
//! against the dense render of the same frame.

use glam::{Quat, Vec3};

use super::*;
use crate::camera::{Camera, Intrinsics};
use crate::field::cpu::CpuDecoder;
use crate::field::{DecoderParams, FieldConfig};
use crate::metrics::{RgbImage, psnr};
use crate::pose::Pose;
use crate::render::{RayColor, RenderOptions, Skipping, march_rays, render_rays_skipping};
use crate::rng::Rng;
use crate::train::model::Model;

/// A typical dataset shoe's box (shoe_0000).
fn shoe_box() -> Volume {
    Volume::cuboid(Vec3::new(0.122, 0.043, 0.059)).unwrap()
}

fn shipped() -> Model {
    Model::shipped(None).unwrap()
}

/// A random training latent of the shipped model, nudged so that it is none of them.
fn random_latent(model: &Model, rng: &mut Rng) -> Vec<f32> {
    let id = &model.latents.ids[rng.below(model.latents.ids.len())];
    let z = model.latents.get(id).unwrap();
    z.iter().map(|&x| x + 0.05 * rng.normal()).collect()
}

/// A camera on a sphere of radius 0.5–0.8 m around a point near the origin.
fn random_camera(rng: &mut Rng, size: u32) -> Camera {
    let direction = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
    let target = Vec3::new(
        rng.uniform(-0.02, 0.02),
        rng.uniform(-0.02, 0.02),
        rng.uniform(-0.02, 0.02),
    );
    let up = if direction.z.abs() > 0.95 {
        Vec3::X
    } else {
        Vec3::Z
    };
    Camera::look_at(
        Intrinsics::from_fov_x(size, size, 0.6911).unwrap(),
        target + direction * rng.uniform(0.5, 0.8),
        target,
        up,
    )
    .unwrap()
}

fn image(colors: &[RayColor], size: u32) -> RgbImage {
    RgbImage::new(size, size, colors.iter().map(|c| c.rgb).collect())
}

#[test]
fn no_cell_is_empty_whose_centre_or_corners_hold_density() {
    let model = shipped();
    let decoder = CpuDecoder::new(&model.params);
    let mut rng = Rng::new(5);
    let latent = random_latent(&model, &mut rng);
    let field = decoder.bind(&[&latent]);
    let volume = shoe_box();
    for threshold in [0.1, 1.0, 50.0] {
        let config = OccupancyConfig {
            resolution: 24,
            threshold,
        };
        let grid = OccupancyGrid::build(&field, 0, &volume, &config);
        assert_eq!(grid.dims()[0], 24);
        let fraction = grid.occupied_fraction();
        assert!(
            fraction > 0.01 && fraction < 0.9,
            "threshold {threshold}: {fraction} of the cells occupied"
        );
        // Every empty cell, checked by querying its corners and centre directly.
        let mut points = Vec::new();
        for cell in (0..grid.cells()).filter(|&c| !grid.is_cell_occupied(c)) {
            let (min, size) = grid.cell_bounds(cell);
            points.push(min + 0.5 * size);
            for b in 0..8 {
                let corner =
                    Vec3::new((b & 1) as f32, ((b >> 1) & 1) as f32, ((b >> 2) & 1) as f32);
                points.push(min + corner * size);
            }
        }
        let sigma = density(&field, 0, &points);
        let worst = sigma.iter().copied().fold(0.0f32, f32::max);
        assert!(
            worst < threshold,
            "an empty cell has density {worst} ≥ {threshold}"
        );
    }
}

#[test]
fn points_map_to_the_cell_that_contains_them() {
    let volume = Volume::cuboid(Vec3::new(0.2, 0.1, 0.05)).unwrap();
    let grid = OccupancyGrid::full(&volume, 8);
    assert_eq!(grid.dims(), [8, 4, 2]);
    let mut rng = Rng::new(1);
    for _ in 0..1000 {
        let p = Vec3::new(
            rng.uniform(-0.2, 0.2),
            rng.uniform(-0.1, 0.1),
            rng.uniform(-0.05, 0.05),
        );
        let (min, size) = grid.cell_bounds(grid.cell_of(p));
        assert!(p.cmpge(min - 1e-6).all() && p.cmple(min + size + 1e-6).all());
        assert!(grid.is_occupied(p));
    }
    // The faces belong to the outer cells; far outside is empty.
    assert!(grid.is_occupied(Vec3::new(0.2, 0.1, 0.05)));
    assert!(grid.is_occupied(Vec3::new(-0.2, -0.1, -0.05)));
    assert!(!grid.is_occupied(Vec3::new(0.3, 0.0, 0.0)));
}

#[test]
fn settings_are_checked_where_they_enter() {
    assert!(OccupancyConfig::default().validate().is_ok());
    for (resolution, threshold) in [
        (0, 1.0),
        (MAX_RESOLUTION + 1, 1.0),
        (8, -1.0),
        (8, f32::NAN),
    ] {
        let config = OccupancyConfig {
            resolution,
            threshold,
        };
        assert!(config.validate().is_err(), "{config:?}");
    }
    // Built anyway, a threshold that is not a density hides nothing.
    let field = crate::field::solid::SolidField::flat(&[(shoe_box(), [0.5; 3])], 0.0);
    let bad = OccupancyConfig {
        resolution: 4,
        threshold: f32::NAN,
    };
    assert_eq!(
        OccupancyGrid::build(&field, 0, &shoe_box(), &bad).occupied_fraction(),
        1.0
    );
}

#[test]
fn nothing_skipped_is_the_dense_render_bit_for_bit() {
    let config = FieldConfig::default();
    let params = DecoderParams::init(config, 3).unwrap();
    let decoder = CpuDecoder::new(&params);
    let mut rng = Rng::new(2);
    let latent: Vec<f32> = (0..config.latent_dim).map(|_| rng.normal() * 0.1).collect();
    let field = decoder.bind(&[&latent]);
    let volumes = [PlacedVolume::new(Pose::IDENTITY, shoe_box())];
    let rays = random_camera(&mut rng, 24).rays();
    let dense = march_rays(&volumes, &field, &rays, [1.0; 3], 64, Skipping::NONE);
    let full = [OccupancyGrid::full(&shoe_box(), 16)];
    let rounds = march_rays(
        &volumes,
        &field,
        &rays,
        [1.0; 3],
        64,
        Skipping {
            grids: Some(&full),
            termination: 0.0,
        },
    );
    assert_eq!(dense, rounds);
}

#[test]
fn termination_changes_a_pixel_by_less_than_its_threshold() {
    let model = shipped();
    let decoder = CpuDecoder::new(&model.params);
    let mut rng = Rng::new(8);
    let latent = random_latent(&model, &mut rng);
    let field = decoder.bind(&[&latent]);
    let volumes = [PlacedVolume::new(Pose::IDENTITY, shoe_box())];
    let rays = random_camera(&mut rng, 32).rays();
    let dense = march_rays(&volumes, &field, &rays, [1.0; 3], 64, Skipping::NONE);
    for termination in [1e-4, 1e-2, 0.1] {
        let cut = march_rays(
            &volumes,
            &field,
            &rays,
            [1.0; 3],
            64,
            Skipping {
                grids: None,
                termination,
            },
        );
        let worst = dense
            .iter()
            .zip(&cut)
            .flat_map(|(a, b)| (0..3).map(move |k| (a.rgb[k] - b.rgb[k]).abs()))
            .fold(0.0f32, f32::max);
        assert!(
            worst <= termination + 1e-5,
            "termination {termination}: a channel moved by {worst}"
        );
        if termination >= 1e-2 {
            assert!(dense != cut, "termination {termination} stopped no ray");
        }
    }
}

/// The shipped model, random latents and poses: skipping and termination at their defaults
/// render within 40 dB of the dense frame.
#[test]
fn sparse_renders_of_the_shipped_model_match_the_dense_render() {
    let model = shipped();
    let decoder = CpuDecoder::new(&model.params);
    let mut rng = Rng::new(11);
    let size = 48;
    let options = RenderOptions::default();
    for _ in 0..4 {
        let latents: Vec<Vec<f32>> = (0..2).map(|_| random_latent(&model, &mut rng)).collect();
        let field = decoder.bind(&latents.iter().map(Vec::as_slice).collect::<Vec<_>>());
        let rotation = Quat::from_euler(
            glam::EulerRot::ZYX,
            rng.uniform(-3.0, 3.0),
            rng.uniform(-0.5, 0.5),
            rng.uniform(-0.5, 0.5),
        );
        // Two shoes side by side, one turned, so rays cross both boxes.
        let volumes = [
            PlacedVolume::new(Pose::IDENTITY, shoe_box()),
            PlacedVolume::new(
                Pose::new(rotation, Vec3::new(0.05, 0.1, 0.0)).unwrap(),
                shoe_box(),
            ),
        ];
        let grids = OccupancyGrid::build_all(&field, &volumes, &OccupancyConfig::default());
        let rays = random_camera(&mut rng, size).rays();
        let dense = render_rays_skipping(
            &volumes,
            &field,
            None,
            &rays,
            [1.0; 3],
            &RenderOptions::dense(),
            &|_| {},
        );
        let sparse = render_rays_skipping(
            &volumes,
            &field,
            Some(&grids),
            &rays,
            [1.0; 3],
            &options,
            &|_| {},
        );
        let p = psnr(&image(&sparse, size), &image(&dense, size)).unwrap();
        assert!(p >= 40.0, "sparse render {p:.1} dB from the dense one");
        // Rays that miss the shoe inside its box are skipped (a shoe fills about half its box).
        assert!(grids.iter().all(|g| g.occupied_fraction() < 0.95));
    }
}

#[test]
fn density_work_items_are_whole_blocks_and_several_a_thread() {
    for (points, threads) in [
        (0, 2),
        (1, 2),
        (700, 2),
        (3_000, 2),
        (16_000, 2),
        (1 << 20, 16),
    ] {
        let chunk = density_chunk(points, threads);
        assert!(
            chunk.is_multiple_of(128) && (128..=4096).contains(&chunk),
            "{chunk}"
        );
        if points >= 4 * threads * 128 && points <= 4 * threads * 4096 {
            assert!(
                points.div_ceil(chunk) >= 4 * threads - 1,
                "{points} {chunk}"
            );
        }
    }
    // A termination round's few thousand samples go to both cores, not one.
    assert!(3_000usize.div_ceil(density_chunk(3_000, 2)) >= 2);
}
