//! The tensor renderer against the CPU renderer, and its latent gradients against finite
//! differences.

use burn::prelude::*;
use burn::tensor::DType;
use glam::{Quat, Vec3};

use super::*;
use crate::camera::{Camera, Intrinsics};
use crate::field::DecoderParams;
use crate::field::cpu::CpuDecoder;
use crate::pose::Pose;
use crate::render::render_rays_serial;
use crate::rng::Rng;
use crate::scene::Volume;

fn three_objects() -> Vec<PlacedVolume> {
    vec![
        PlacedVolume::new(
            Pose::new(Quat::from_rotation_z(0.4), Vec3::ZERO).unwrap(),
            Volume::cuboid(Vec3::new(0.15, 0.06, 0.06)).unwrap(),
        ),
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.05, 0.05, 0.05)).unwrap(),
            Volume::sphere(0.08).unwrap(),
        ),
        PlacedVolume::new(
            Pose::new(Quat::from_rotation_x(1.0), Vec3::new(-0.1, 0.0, 0.1)).unwrap(),
            Volume::cuboid(Vec3::splat(0.05)).unwrap(),
        ),
    ]
}

fn latents(rng: &mut Rng, m: usize, d: usize) -> Vec<f32> {
    (0..m * d).map(|_| rng.normal() * 0.5).collect()
}

#[test]
fn tensor_renderer_matches_the_cpu_renderer() {
    let params = DecoderParams::init(FieldConfig::default(), 1).unwrap();
    let volumes = three_objects();
    let mut rng = Rng::new(6);
    let z = latents(&mut rng, 3, 64);
    let k = Intrinsics::from_fov_x(24, 20, 0.8).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.4, -0.3, 0.25), Vec3::ZERO, Vec3::Z).unwrap();
    let rays = camera.rays();
    let bg = [0.3, 0.6, 0.9];

    let kernel = CpuDecoder::new(&params);
    let field = kernel.bind(&z.chunks(64).collect::<Vec<_>>());
    let cpu = render_rays_serial(&volumes, &field, &rays, bg, 32);

    let device = Device::flex();
    let decoders = Decoders::new(&params, &device);
    let sampled = SampledRays::new(
        &rays,
        &volumes,
        32,
        &mut Placement::Midpoint,
        &params.config,
    );
    assert!(sampled.num_rays() > 100 && sampled.num_rays() < rays.len());
    let out = render(
        &decoders,
        Tensor::from_data(TensorData::new(z, [3, 64]), &device),
        &sampled,
        bg,
    );
    let rgb = out.rgb.into_data().try_into_vec::<f32>().unwrap();
    let opacity = out.opacity.into_data().try_into_vec::<f32>().unwrap();
    let depth = out.depth.into_data().try_into_vec::<f32>().unwrap();
    for (i, &ray) in sampled.rays.iter().enumerate() {
        for c in 0..3 {
            assert!(
                (rgb[3 * i + c] - cpu[ray].rgb[c]).abs() < 2e-5,
                "ray {ray} channel {c}"
            );
        }
        assert!((opacity[i] - cpu[ray].opacity).abs() < 2e-5);
        assert!((depth[i] - cpu[ray].depth).abs() < 1e-4);
    }
}

/// Loss of a few pixels, f64 throughout, as a function of the latents.
fn pixel_loss(
    decoders: &Decoders,
    z: Tensor<2>,
    sampled: &SampledRays,
    target: &[f64],
) -> Tensor<1> {
    let device = z.device();
    let n = sampled.num_rays();
    let target = Tensor::<2>::from_data(
        TensorData::new(target.to_vec(), [n, 3]),
        (&device, DType::F64),
    );
    (render(decoders, z, sampled, [1.0, 1.0, 1.0]).rgb - target)
        .square()
        .sum()
}

#[test]
fn latent_gradient_matches_finite_differences() {
    let params = DecoderParams::init(FieldConfig::default(), 2).unwrap();
    let volumes = three_objects();
    let mut rng = Rng::new(12);
    let z0: Vec<f64> = latents(&mut rng, 3, 64)
        .into_iter()
        .map(f64::from)
        .collect();
    // Pixels whose rays cross one, two and three volumes.
    let rays = Rays {
        origins: vec![
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.05, 0.05, 1.0),
            Vec3::new(-0.1, 0.0, 1.0),
        ],
        directions: vec![
            Vec3::new(0.1, 0.0, -1.0).normalize(),
            -Vec3::Z,
            Vec3::new(0.02, 0.0, -1.0).normalize(),
        ],
    };
    let sampled = SampledRays::new(
        &rays,
        &volumes,
        64,
        &mut Placement::Midpoint,
        &params.config,
    );
    assert_eq!(sampled.num_rays(), 3);
    let objects_crossed: Vec<usize> = (0..3)
        .map(|r| {
            let mut v: Vec<u32> = sampled.volume[r * 64..(r + 1) * 64].to_vec();
            v.sort();
            v.dedup();
            v.len()
        })
        .collect();
    assert!(
        objects_crossed.iter().any(|&c| c >= 2),
        "{objects_crossed:?}"
    );
    // Also with samples left out (gaps, and ray tails cut as termination cuts them): the
    // gradient of what is rendered stays exact.
    let keep: Vec<bool> = (0..sampled.num_samples())
        .map(|i| i % 4 != 1 && i % 64 < 48)
        .collect();
    for sampled in [sampled.clone(), sampled.retain(&keep)] {
        let target = [0.2, 0.5, 0.7, 0.9, 0.1, 0.4, 0.3, 0.3, 0.8];

        let ad = Device::flex().autodiff();
        let decoders = Decoders::with_dtype(&params, &Device::flex(), DType::F64);
        let z = Tensor::<2>::from_data(TensorData::new(z0.clone(), [3, 64]), (&ad, DType::F64))
            .require_grad();
        let loss = pixel_loss(&decoders, z.clone(), &sampled, &target);
        let grad: Vec<f64> = z
            .grad(&loss.backward())
            .unwrap()
            .into_data()
            .try_into_vec::<f64>()
            .unwrap();

        let plain = Device::flex();
        let eval = |values: Vec<f64>| -> f64 {
            let z = Tensor::<2>::from_data(TensorData::new(values, [3, 64]), (&plain, DType::F64));
            pixel_loss(&decoders, z, &sampled, &target).into_scalar::<f64>()
        };
        let h = 1e-5;
        let mut max_err = 0.0f64;
        let scale = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        assert!(scale > 1e-4, "gradient too small to test: {scale}");
        for i in (0..z0.len()).step_by(5) {
            let mut plus = z0.clone();
            plus[i] += h;
            let mut minus = z0.clone();
            minus[i] -= h;
            let fd = (eval(plus) - eval(minus)) / (2.0 * h);
            max_err = max_err.max((fd - grad[i]).abs());
        }
        assert!(
            max_err < 1e-4 * scale,
            "max |fd - autodiff| = {max_err:e} (gradient scale {scale:e})"
        );
    }
}

/// Every sample kept: the retained rays render as the full ones, bit for bit.
#[test]
fn keeping_every_sample_renders_the_full_rays_bit_for_bit() {
    let params = DecoderParams::init(FieldConfig::default(), 3).unwrap();
    let mut rng = Rng::new(8);
    let z = latents(&mut rng, 3, 64);
    let k = Intrinsics::from_fov_x(12, 10, 0.8).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.4, -0.3, 0.25), Vec3::ZERO, Vec3::Z).unwrap();
    let full = SampledRays::new(
        &camera.rays(),
        &three_objects(),
        24,
        &mut Placement::Midpoint,
        &params.config,
    );
    let retained = full.retain(&vec![true; full.num_samples()]);
    let device = Device::flex();
    let decoders = Decoders::new(&params, &device);
    let rgb = |sampled: &SampledRays| {
        let z = Tensor::from_data(TensorData::new(z.clone(), [3, 64]), &device);
        let out = render(&decoders, z, sampled, [0.5; 3]);
        (
            out.rgb.into_data().try_into_vec::<f32>().unwrap(),
            out.depth.into_data().try_into_vec::<f32>().unwrap(),
        )
    };
    assert_eq!(rgb(&retained), rgb(&full));
}

/// The shipped model's shoes with the samples an occupancy grid and early termination leave
/// out: the tensor renderer gives what the CPU's sparse render gives, decoding far fewer.
#[test]
fn tensor_renderer_skips_and_terminates_as_the_cpu_sparse_render() {
    use crate::render::{OccupancyConfig, OccupancyGrid, RenderOptions, render_rays_skipping};
    use crate::train::model::Model;

    let model = Model::shipped(None).unwrap();
    let d = model.params.config.latent_dim;
    let ids = &model.latents.ids;
    let z: Vec<f32> = [&ids[0], &ids[ids.len() / 2]]
        .iter()
        .flat_map(|id| model.latents.get(id).unwrap().to_vec())
        .collect();
    let shoe = Volume::cuboid(Vec3::new(0.122, 0.043, 0.059)).unwrap();
    let volumes = [
        PlacedVolume::new(Pose::IDENTITY, shoe),
        PlacedVolume::new(
            Pose::new(Quat::from_rotation_z(1.1), Vec3::new(0.05, 0.1, 0.0)).unwrap(),
            shoe,
        ),
    ];
    let k = Intrinsics::from_fov_x(32, 32, 0.6911).unwrap();
    let camera = Camera::look_at(k, Vec3::new(0.35, -0.35, 0.25), Vec3::ZERO, Vec3::Z).unwrap();
    let rays = camera.rays();
    let termination = 1e-3;

    let kernel = CpuDecoder::new(&model.params);
    let field = kernel.bind(&z.chunks(d).collect::<Vec<_>>());
    let grids = OccupancyGrid::build_all(&field, &volumes, &OccupancyConfig::default());
    let options = RenderOptions {
        termination,
        ..RenderOptions::dense()
    };
    let cpu = render_rays_skipping(
        &volumes,
        &field,
        Some(&grids),
        &rays,
        [1.0; 3],
        &options,
        &|_| {},
    );

    let full = SampledRays::new(
        &rays,
        &volumes,
        64,
        &mut Placement::Midpoint,
        &model.params.config,
    );
    let mut keep = full.occupied(&grids);
    full.terminate(&mut keep, &field, termination);
    let sparse = full.retain(&keep);
    assert!(
        sparse.num_samples() * 2 < full.num_samples(),
        "{} of {} samples kept",
        sparse.num_samples(),
        full.num_samples()
    );
    let device = Device::flex();
    let decoders = Decoders::new(&model.params, &device);
    let out = render(
        &decoders,
        Tensor::from_data(TensorData::new(z, [2, d]), &device),
        &sparse,
        [1.0; 3],
    );
    let rgb = out.rgb.into_data().try_into_vec::<f32>().unwrap();
    let opacity = out.opacity.into_data().try_into_vec::<f32>().unwrap();
    for (i, &ray) in sparse.rays.iter().enumerate() {
        for c in 0..3 {
            assert!(
                (rgb[3 * i + c] - cpu[ray].rgb[c]).abs() < 1e-4,
                "ray {ray} channel {c}: {} vs {}",
                rgb[3 * i + c],
                cpu[ray].rgb[c]
            );
        }
        assert!((opacity[i] - cpu[ray].opacity).abs() < 1e-4, "ray {ray}");
    }
}
