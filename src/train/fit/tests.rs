//! Fitting a latent to an image the decoder rendered from a known latent.

use glam::{Quat, Vec3};

use super::*;
use crate::camera::Intrinsics;
use crate::field::FieldConfig;
use crate::pose::Pose;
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
