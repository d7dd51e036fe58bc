//! The burn decoders against the CPU kernel, and the grasp rotation's guarantees.

use burn::prelude::*;
use glam::{Mat3, Vec3};

use super::*;
use crate::field::cpu::{CpuDecoder, Isa};
use crate::field::encoding::encode_all;
use crate::field::{FieldQuery, RadianceField};
use crate::rng::Rng;

fn random_unit(rng: &mut Rng) -> Vec3 {
    Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize()
}

/// Random queries in runs that share volume and direction, like real rays.
fn random_query(rng: &mut Rng, n: usize, volumes: u32) -> (Vec<u32>, Vec<Vec3>, Vec<Vec3>) {
    let (mut v, mut p, mut d) = (Vec::new(), Vec::new(), Vec::new());
    while v.len() < n {
        let run = 1 + rng.below(40);
        let (vol, dir) = (rng.below(volumes as usize) as u32, random_unit(rng));
        for _ in 0..run.min(n - v.len()) {
            v.push(vol);
            p.push(Vec3::new(
                rng.uniform(-0.4, 0.4),
                rng.uniform(-0.4, 0.4),
                rng.uniform(-0.4, 0.4),
            ));
            d.push(dir);
        }
    }
    (v, p, d)
}

fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn cpu_kernel_matches_the_burn_decoder_on_every_instruction_set() {
    let config = FieldConfig::default();
    let params = DecoderParams::init(config, 3).unwrap();
    let mut rng = Rng::new(8);
    let latents: Vec<Vec<f32>> = (0..3)
        .map(|_| (0..64).map(|_| rng.normal() * 0.5).collect())
        .collect();
    // 300 is not a multiple of the kernel's block, so the padded tail is exercised too.
    let (volume, position, direction) = random_query(&mut rng, 300, 3);

    let device = Device::flex();
    let decoders = Decoders::new(&params, &device);
    let pe_p = Tensor::<2>::from_data(
        TensorData::new(encode_all(&position, 6), [300, 39]),
        &device,
    );
    let pe_d = Tensor::<2>::from_data(
        TensorData::new(encode_all(&direction, 4), [300, 27]),
        &device,
    );
    let z: Vec<f32> = volume
        .iter()
        .flat_map(|&v| latents[v as usize].clone())
        .collect();
    let z = Tensor::<2>::from_data(TensorData::new(z, [300, 64]), &device);
    let reference = decoders.radiance(decoders.backbone(pe_p, z), pe_d);
    let want_sigma = to_vec(reference.sigma);
    let want_rgb = to_vec(reference.rgb);
    assert!(
        want_sigma.iter().any(|&s| s > 0.1),
        "test needs non-trivial densities"
    );

    let latent_refs: Vec<&[f32]> = latents.iter().map(Vec::as_slice).collect();
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
        if !isa.is_supported() {
            println!("skipping {isa:?}: this CPU lacks it");
            continue;
        }
        let kernel = CpuDecoder::with_isa(&params, isa);
        assert_eq!(kernel.isa(), isa);
        let field = kernel.bind(&latent_refs);
        let mut sigma = vec![0.0; 300];
        let mut rgb = vec![[0.0; 3]; 300];
        field.query(
            &FieldQuery {
                volume: &volume,
                position: &position,
                direction: &direction,
            },
            &mut sigma,
            &mut rgb,
        );
        for i in 0..300 {
            assert!(
                (sigma[i] - want_sigma[i]).abs() <= 1e-4 * (1.0 + want_sigma[i]),
                "{isa:?} sigma[{i}] {} vs {}",
                sigma[i],
                want_sigma[i]
            );
            for k in 0..3 {
                assert!(
                    (rgb[i][k] - want_rgb[3 * i + k]).abs() < 1e-5,
                    "{isa:?} rgb[{i}][{k}]"
                );
            }
        }
    }
}

#[test]
fn params_survive_the_burn_module() {
    let params = DecoderParams::init(FieldConfig::default(), 5).unwrap();
    let back = Decoders::new(&params, &Device::flex()).to_params(params.config);
    assert_eq!(back, params);
}

fn assert_rotation(r: Mat3) {
    let err = (r.transpose() * r - Mat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(
        err < 1e-5 && (r.determinant() - 1.0).abs() < 1e-5,
        "not a rotation: {r:?}"
    );
}

#[test]
fn grasp_rotations_are_always_in_so3() {
    let mut rng = Rng::new(2);
    let mut cases: Vec<(Vec3, Vec3)> = (0..200)
        .map(|_| {
            (
                Vec3::new(rng.normal(), rng.normal(), rng.normal()),
                Vec3::new(rng.normal(), rng.normal(), rng.normal()),
            )
        })
        .collect();
    // Degenerate: b̂ parallel to a, b̂ zero, a zero, a along x with b̂ along x.
    cases.extend([
        (Vec3::new(0.0, 0.0, 2.0), Vec3::new(0.0, 0.0, 5.0)),
        (Vec3::new(1.0, 2.0, 3.0), Vec3::ZERO),
        (Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0)),
        (Vec3::X, Vec3::X * -3.0),
    ]);
    let device = Device::flex();
    let n = cases.len();
    let a: Vec<f32> = cases.iter().flat_map(|c| c.0.to_array()).collect();
    let b: Vec<f32> = cases.iter().flat_map(|c| c.1.to_array()).collect();
    let rot = rotation_from_vectors(
        Tensor::from_data(TensorData::new(a, [n, 3]), &device),
        Tensor::from_data(TensorData::new(b, [n, 3]), &device),
    );
    assert_eq!(rot.dims(), [n, 3, 3]);
    let values = rot.into_data().try_into_vec::<f32>().unwrap();
    for (i, &(a, b_hat)) in cases.iter().enumerate() {
        let m = &values[9 * i..9 * i + 9];
        // Row-major [i][j] = component i of column j.
        let tensor_r = Mat3::from_cols(
            Vec3::new(m[0], m[3], m[6]),
            Vec3::new(m[1], m[4], m[7]),
            Vec3::new(m[2], m[5], m[8]),
        );
        let cpu_r = grasp_rotation(a, b_hat);
        assert_rotation(tensor_r);
        assert_rotation(cpu_r);
        assert!(
            (tensor_r - cpu_r)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-5),
            "case {i}"
        );
        if a.length() > 1e-3 {
            // The third column is the approach direction; the first lies in the (a, b̂) plane.
            assert!((cpu_r.z_axis - a.normalize()).length() < 1e-5);
            if a.cross(b_hat).length() > 1e-3 {
                assert!(cpu_r.x_axis.dot(a.cross(b_hat)).abs() < 1e-5);
                assert!(cpu_r.x_axis.dot(b_hat) > 0.0);
            }
        }
    }
}

#[test]
fn grasp_head_outputs_scores_and_rotations() {
    let params = DecoderParams::init(FieldConfig::default(), 9).unwrap();
    let device = Device::flex();
    let decoders = Decoders::new(&params, &device);
    let hidden = Tensor::<2>::random(
        [10, 128],
        burn::tensor::Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let g = decoders.grasp(hidden);
    assert_eq!(g.score.dims(), [10, 1]);
    assert_eq!(g.rotation.dims(), [10, 3, 3]);
    assert!(to_vec(g.score).iter().all(|s| (0.0..=1.0).contains(s)));
}
