//! Fitting a latent to an image the decoder rendered from a known latent.

use glam::{Quat, Vec3};

use super::*;
use crate::camera::Intrinsics;
use crate::field::FieldConfig;
use crate::pose::Pose;
use crate::render::occupancy_grid::density_at;
use crate::render::{RenderOptions, render_rays};
use crate::scene::Volume;
use crate::train::model::LatentTable;

fn model() -> Model {
    let mut rng = Rng::new(2);
    Model {
        params: DecoderParams::init(FieldConfig::default(), 11).unwrap(),
        latents: LatentTable {
            ids: vec!["a".into(), "b".into()],
            dim: 64,
            codes: (0..128).map(|_| rng.normal() * 0.3).collect(),
        },
    }
}

/// The view of an object rendered by the decoder, as an 8-bit image.
fn rendered(model: &Model, object: &PlacedVolume, latent: &[f32], camera: &Camera) -> TargetImage {
    let kernel = CpuDecoder::new(&model.params);
    let field = kernel.bind(&[latent]);
    let colors = render_rays(
        std::slice::from_ref(object),
        &field,
        &camera.rays(),
        WHITE,
        &RenderOptions::default(),
        &|_| {},
    );
    TargetImage {
        width: camera.intrinsics.width,
        height: camera.intrinsics.height,
        rgba: colors
            .iter()
            .map(|c| {
                let [r, g, b] = c.rgb.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
                [r, g, b, 255]
            })
            .collect(),
    }
}

fn psnr_against(
    model: &Model,
    object: &PlacedVolume,
    latent: &[f32],
    camera: &Camera,
    target: &TargetImage,
) -> f64 {
    let image = rendered(model, object, latent, camera);
    let mse: f64 = image
        .rgba
        .iter()
        .zip(&target.rgba)
        .flat_map(|(a, b)| (0..3).map(move |k| ((a[k] as f64 - b[k] as f64) / 255.0).powi(2)))
        .sum::<f64>()
        / (3 * image.rgba.len()) as f64;
    psnr_of_mse(mse)
}

#[test]
fn a_latent_fit_recovers_a_known_latents_image() {
    let model = model();
    let object = PlacedVolume::new(
        Pose::new(Quat::from_rotation_z(0.5), Vec3::ZERO).unwrap(),
        Volume::cuboid(Vec3::new(0.12, 0.08, 0.06)).unwrap(),
    );
    let camera = Camera::look_at(
        Intrinsics::from_fov_x(40, 40, 0.6911).unwrap(),
        Vec3::new(0.45, -0.35, 0.3),
        Vec3::ZERO,
        Vec3::Z,
    )
    .unwrap();
    let mut rng = Rng::new(7);
    let truth: Vec<f32> = (0..64).map(|_| rng.normal() * 0.8).collect();
    let image = rendered(&model, &object, &truth, &camera);
    let start = initial_latents(&model, 1, FitMode::Latent, 0);
    let before = psnr_against(&model, &object, &start[0], &camera, &image);
    let config = FitConfig {
        epochs: 80,
        batch_rays: 256,
        samples_per_ray: 32,
        lr_latent: 2e-2,
        ..FitConfig::default()
    };
    let fitted = fit(
        &model,
        std::slice::from_ref(&object),
        &start,
        &[FitView {
            camera,
            image: image.clone(),
            mask: None,
        }],
        &config,
        &|_, _| true,
    )
    .unwrap();
    let after = psnr_against(&model, &object, &fitted.latents[0], &camera, &image);
    assert!(after >= 30.0, "PSNR {before:.1} → {after:.1} dB");
    assert!(fitted.psnr.last().unwrap() > fitted.psnr.first().unwrap());
    assert_eq!(
        fitted.params, model.params,
        "latent mode leaves the decoders alone"
    );

    // The truth lies far outside the two training codes' region; a bounded fit stays on it.
    let region = crate::train::region::LatentRegion::of(&model.latents);
    assert!(region.distance(&fitted.latents[0]) > 2.0 * region.radius());
    let bounded = fit(
        &model,
        std::slice::from_ref(&object),
        &start,
        &[FitView {
            camera,
            image: image.clone(),
            mask: None,
        }],
        &FitConfig {
            epochs: 5,
            latent_bound: Some(crate::train::region::LatentBound { scale: 1.0 }),
            ..config
        },
        &|_, _| true,
    )
    .unwrap();
    assert!(region.distance(&bounded.latents[0]) <= region.radius() * 1.0001);

    // Tuning the decoder changes it; the latent then stays where it started.
    let tuned = fit(
        &model,
        std::slice::from_ref(&object),
        &start,
        &[FitView {
            camera,
            image,
            mask: None,
        }],
        &FitConfig {
            mode: FitMode::Decoder,
            epochs: 2,
            ..config
        },
        &|_, _| true,
    )
    .unwrap();
    assert_ne!(tuned.params, model.params);
    assert_eq!(tuned.latents, start);
}

#[test]
fn mismatched_inputs_are_clear_errors() {
    let model = model();
    let object = PlacedVolume::new(Pose::IDENTITY, Volume::sphere(0.1).unwrap());
    let camera = Camera::look_at(
        Intrinsics::from_fov_x(16, 16, 0.8).unwrap(),
        Vec3::new(0.5, 0.0, 0.0),
        Vec3::ZERO,
        Vec3::Z,
    )
    .unwrap();
    let small = TargetImage {
        width: 8,
        height: 8,
        rgba: vec![[255; 4]; 64],
    };
    let start = initial_latents(&model, 1, FitMode::Latent, 0);
    let config = FitConfig::default();
    let err = fit(
        &model,
        std::slice::from_ref(&object),
        &start,
        &[FitView {
            camera,
            image: small,
            mask: None,
        }],
        &config,
        &|_, _| true,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("8×8") && err.contains("16×16"), "{err}");
    let image = TargetImage {
        width: 16,
        height: 16,
        rgba: vec![[255; 4]; 256],
    };
    let err = fit(
        &model,
        std::slice::from_ref(&object),
        &start,
        &[FitView {
            camera,
            image: image.clone(),
            mask: Some(vec![0; 10]),
        }],
        &config,
        &|_, _| true,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("mask"), "{err}");
    let err = fit(
        &model,
        std::slice::from_ref(&object),
        &[vec![0.0; 3]],
        &[FitView {
            camera,
            image,
            mask: None,
        }],
        &config,
        &|_, _| true,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("64"), "{err}");
}

/// The fit's sparse batches (occupancy grid and termination, the selection held fixed) give the
/// latent gradient that finite differences of their loss give.
#[test]
fn sparse_batch_gradients_match_finite_differences() {
    let model = model();
    let kernel = CpuDecoder::new(&model.params);
    let object = PlacedVolume::new(
        Pose::new(Quat::from_rotation_z(0.3), Vec3::new(0.01, 0.0, 0.0)).unwrap(),
        Volume::cuboid(Vec3::new(0.12, 0.05, 0.06)).unwrap(),
    );
    let camera = Camera::look_at(
        Intrinsics::from_fov_x(24, 24, 0.7).unwrap(),
        Vec3::new(0.35, -0.3, 0.25),
        Vec3::ZERO,
        Vec3::Z,
    )
    .unwrap();
    let mut rng = Rng::new(4);
    let rays = camera.rays();
    let targets: Vec<[f32; 3]> = (0..rays.len())
        .map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()])
        .collect();
    let mut batch = RayBatch::new(32);
    batch.push(
        &rays,
        &targets,
        &vec![WHITE; rays.len()],
        std::slice::from_ref(&object),
        &[0],
        &mut Placement::Stratified(&mut rng),
    );
    let latent: Vec<f32> = model.latents.codes[..64].to_vec();
    // A grid at the median density, so that about half the samples are left out, and a
    // termination that cuts some rays.
    let field = kernel.bind(&[&latent]);
    let sigma = density_at(&field, &batch.volume, &batch.position);
    let mut sorted = sigma.clone();
    sorted.sort_by(f32::total_cmp);
    let config = FitConfig {
        occupancy: Some(OccupancyConfig {
            resolution: 16,
            threshold: sorted[sorted.len() / 2],
        }),
        termination: 0.5,
        ..FitConfig::default()
    };
    let grids = OccupancyGrid::build_all(
        &field,
        std::slice::from_ref(&object),
        &config.occupancy.unwrap(),
    );
    let sparse = sparse_batch(&batch, Some(&grids), &kernel, &latent, &config);
    let kept = sparse.volume.len();
    assert!(
        kept > batch.volume.len() / 10 && kept < batch.volume.len() * 9 / 10,
        "{kept} of {} samples kept",
        batch.volume.len()
    );
    let lengths: Vec<usize> = (0..sparse.num_rays())
        .map(|r| sparse.ray(r).len())
        .collect();
    assert!(lengths.contains(&0) && lengths.iter().any(|&l| l > 8));
    let wanted = Wanted {
        latents: true,
        decoder: false,
    };
    let scale = 1.0 / (3 * sparse.num_rays()) as f32;
    let loss = |z: &[f32]| {
        kernel
            .radiance_gradients(&sparse.train_rays(), z, scale, wanted)
            .loss
    };
    let analytic = kernel.radiance_gradients(&sparse.train_rays(), &latent, scale, wanted);
    let h = 1e-2;
    let mut checked = 0;
    for k in (0..64).step_by(5) {
        let (mut up, mut down) = (latent.clone(), latent.clone());
        up[k] += h;
        down[k] -= h;
        let numeric = (loss(&up) - loss(&down)) / (2.0 * h as f64);
        let got = analytic.latents[k] as f64;
        assert!(
            (numeric - got).abs() <= 0.02 * numeric.abs().max(got.abs()) + 1e-6,
            "latent {k}: analytic {got}, finite differences {numeric}"
        );
        checked += usize::from(got.abs() > 1e-5);
    }
    assert!(checked > 5, "too few non-zero gradients to check");
}
