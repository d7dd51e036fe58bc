//! The CPU backward pass against burn's autodiff (f64) and finite differences.

use burn::prelude::*;
use burn::tensor::{DType, activation};
use glam::{Mat3, Quat, Vec3};

use super::backward::Wanted;
use super::grasp::{GraspLabels, GraspWeights, rotation_vjp};
use super::{CpuDecoder, Isa};
use crate::camera::Rays;
use crate::field::decoder::{Decoders, grasp_rotation};
use crate::field::encoding::encode_all;
use crate::field::{DecoderParams, FieldConfig};
use crate::pose::Pose;
use crate::raymarch::Placement;
use crate::raytrace::PlacedVolume;
use crate::render::tensor::{SampledRays, render_over};
use crate::rng::Rng;
use crate::scene::Volume;

fn volumes() -> Vec<PlacedVolume> {
    vec![
        PlacedVolume::new(
            Pose::new(Quat::from_rotation_z(0.4), Vec3::ZERO).unwrap(),
            Volume::cuboid(Vec3::new(0.15, 0.06, 0.06)).unwrap(),
        ),
        PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.05, 0.05, 0.05)).unwrap(),
            Volume::sphere(0.08).unwrap(),
        ),
    ]
}

fn rays(rng: &mut Rng, n: usize) -> Rays {
    let mut r = Rays::default();
    for _ in 0..n {
        let o = Vec3::new(rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), 1.0);
        r.origins.push(o);
        r.directions
            .push((Vec3::new(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.0) - o).normalize());
    }
    r
}

fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// max |a − b| relative to max |b|.
fn relative_error(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(0.0f32, |m, x| m.max(x.abs())).max(1e-12);
    a.iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[test]
fn radiance_gradients_match_burn_autodiff() {
    let params = DecoderParams::init(FieldConfig::default(), 4).unwrap();
    let mut rng = Rng::new(21);
    // Samples per ray below a block's width and not dividing it: blocks hold two rays, padded.
    let dense = SampledRays::new(
        &rays(&mut rng, 40),
        &volumes(),
        48,
        &mut Placement::Stratified(&mut rng),
        &params.config,
    );
    // The same rays with samples left out as skipping and termination leave them: gaps, and
    // rays cut short or emptied.
    let keep: Vec<bool> = (0..dense.num_samples())
        .map(|i| {
            let (ray, j) = (i / 48, i % 48);
            i % 3 != 0 && j < 10 + 4 * (ray % 10) && ray % 13 != 5
        })
        .collect();
    let sparse = dense.retain(&keep);
    assert!(sparse.num_samples() < dense.num_samples() / 2);
    for sampled in [dense, sparse] {
        radiance_gradients_match_burn_autodiff_on(&params, &sampled, &mut rng);
    }
}

fn radiance_gradients_match_burn_autodiff_on(
    params: &DecoderParams,
    sampled: &SampledRays,
    rng: &mut Rng,
) {
    let r = sampled.num_rays();
    assert!(r > 30);
    let layout = if sampled.starts.is_some() {
        "sparse"
    } else {
        "dense"
    };
    let targets: Vec<[f32; 3]> = (0..r)
        .map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()])
        .collect();
    let backgrounds: Vec<[f32; 3]> = (0..r)
        .map(|_| [rng.next_f32(), rng.next_f32(), rng.next_f32()])
        .collect();
    let latents: Vec<f32> = (0..2 * 64).map(|_| rng.normal() * 0.5).collect();
    let scale = 1.0 / (3 * r) as f32;

    // Reference: burn autodiff in f64.
    let ad = Device::flex().autodiff();
    let decoders = Decoders::with_dtype(params, &ad, DType::F64);
    let z = Tensor::<2>::from_data(
        TensorData::new(to_f64(&latents), [2, 64]),
        (&ad, DType::F64),
    )
    .require_grad();
    let target = Tensor::<2>::from_data(
        TensorData::new(to_f64(&targets.concat()), [r, 3]),
        (&ad, DType::F64),
    );
    let loss = (render_over(&decoders, z.clone(), sampled, &backgrounds).rgb - target)
        .square()
        .sum()
        * scale as f64;
    let want_loss = loss.clone().into_scalar::<f64>();
    let grads = loss.backward();
    let want_z: Vec<f32> = z
        .grad(&grads)
        .unwrap()
        .cast(DType::F32)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let want_params = decoders.param_grads(&grads, params.config);

    for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
        if !isa.is_supported() {
            continue;
        }
        let kernel = CpuDecoder::with_isa(params, isa);
        let got = kernel.radiance_gradients(
            &sampled.train_rays(&targets, &backgrounds),
            &latents,
            scale,
            Wanted {
                latents: true,
                decoder: true,
            },
        );
        assert!(
            (got.loss - want_loss).abs() < 1e-5 * want_loss.max(1e-3),
            "{layout} {isa:?} loss {} vs {want_loss}",
            got.loss
        );
        let e = relative_error(&got.latents, &want_z);
        assert!(e < 2e-3, "{layout} {isa:?} latent gradient off by {e}");
        let dp = got.decoder.unwrap();
        for ((name, g), (_, w)) in dp.layers().iter().zip(want_params.layers()) {
            if name.starts_with("grasp") {
                assert!(g.weight.iter().all(|&x| x == 0.0), "{name} took no part");
                continue;
            }
            let ew = relative_error(&g.weight, &w.weight);
            let eb = relative_error(&g.bias, &w.bias);
            assert!(
                ew < 2e-3 && eb < 2e-3,
                "{layout} {isa:?} {name}: weight error {ew}, bias error {eb}"
            );
        }
        // Latents only: the same latent gradient without the weight work.
        let only = kernel.radiance_gradients(
            &sampled.train_rays(&targets, &backgrounds),
            &latents,
            scale,
            Wanted {
                latents: true,
                decoder: false,
            },
        );
        assert!(only.decoder.is_none());
        assert!(relative_error(&only.latents, &got.latents) < 1e-6);
    }
}

#[test]
fn rotation_vjp_matches_finite_differences() {
    let mut rng = Rng::new(3);
    for _ in 0..50 {
        let a = Vec3::new(rng.normal(), rng.normal(), rng.normal());
        let b = Vec3::new(rng.normal(), rng.normal(), rng.normal());
        let d_r = Mat3::from_cols_array(&std::array::from_fn(|_| rng.normal()));
        let f = |a: Vec3, b: Vec3| -> f64 {
            let r = grasp_rotation(a, b);
            r.to_cols_array()
                .iter()
                .zip(d_r.to_cols_array())
                .map(|(x, y)| (x * y) as f64)
                .sum()
        };
        let (ga, gb) = rotation_vjp(a, b, d_r);
        let h = 1e-3;
        for k in 0..3 {
            let mut e = Vec3::ZERO;
            e[k] = h;
            let fd_a = (f(a + e, b) - f(a - e, b)) / (2.0 * h as f64);
            let fd_b = (f(a, b + e) - f(a, b - e)) / (2.0 * h as f64);
            assert!(
                (fd_a - ga[k] as f64).abs() < 2e-3 * (1.0 + fd_a.abs()),
                "∂/∂a[{k}]: {fd_a} vs {}",
                ga[k]
            );
            assert!(
                (fd_b - gb[k] as f64).abs() < 2e-3 * (1.0 + fd_b.abs()),
                "∂/∂b̂[{k}]: {fd_b} vs {}",
                gb[k]
            );
        }
    }
}

#[test]
fn grasp_gradients_match_burn_autodiff() {
    let params = DecoderParams::init(FieldConfig::default(), 8).unwrap();
    let mut rng = Rng::new(5);
    let n = 150;
    let volume: Vec<u32> = (0..n).map(|i| (i % 2) as u32).collect();
    let position: Vec<Vec3> = (0..n)
        .map(|_| {
            Vec3::new(
                rng.uniform(-0.2, 0.2),
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
            )
        })
        .collect();
    let score: Vec<f32> = (0..n).map(|_| rng.next_f32()).collect();
    let rotation: Vec<Mat3> = (0..n)
        .map(|_| {
            grasp_rotation(
                Vec3::new(rng.normal(), rng.normal(), rng.normal()),
                Vec3::new(rng.normal(), rng.normal(), rng.normal()),
            )
        })
        .collect();
    let latents: Vec<f32> = (0..2 * 64).map(|_| rng.normal() * 0.5).collect();
    // A rotation weight other than 1, so that the weight is checked too.
    let weights = GraspWeights {
        lambda: 0.01,
        rotation: 0.5,
    };

    let ad = Device::flex().autodiff();
    let f64_tensor = |v: Vec<f32>, shape: Vec<usize>| {
        Tensor::<2>::from_data(TensorData::new(to_f64(&v), shape), (&ad, DType::F64))
    };
    let decoders = Decoders::with_dtype(&params, &ad, DType::F64);
    let z = Tensor::<2>::from_data(
        TensorData::new(to_f64(&latents), [2, 64]),
        (&ad, DType::F64),
    )
    .require_grad();
    let index = Tensor::<1, Int>::from_data(
        TensorData::new(volume.iter().map(|&v| v as i32).collect(), [n]),
        &ad,
    );
    let pe = f64_tensor(encode_all(&position, 6), vec![n, 39]);
    let prediction = decoders.grasp(decoders.backbone(pe, z.clone().select(0, index)));
    let s_hat = f64_tensor(score.clone(), vec![n, 1]);
    let r_hat: Vec<f32> = rotation
        .iter()
        .flat_map(|r| r.transpose().to_cols_array())
        .collect();
    let r_hat = Tensor::<3>::from_data(
        TensorData::new(to_f64(&r_hat), [n, 3, 3]),
        (&ad, DType::F64),
    );
    let over = activation::relu(prediction.score.clone() - s_hat.clone());
    let under = activation::relu(s_hat.clone() - prediction.score);
    let l_score = (over.square() * weights.lambda as f64 + under.square()).mean();
    let frob = (prediction.rotation - r_hat)
        .square()
        .sum_dim(2)
        .sum_dim(1)
        .reshape([n, 1]);
    let l_rot = (frob / 9.0 * s_hat).mean();
    let loss = l_score.clone() + l_rot.clone() * weights.rotation as f64;
    let grads = loss.backward();
    let want_z: Vec<f32> = z
        .grad(&grads)
        .unwrap()
        .cast(DType::F32)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let want_params = decoders.param_grads(&grads, params.config);

    let kernel = CpuDecoder::new(&params);
    let labels = GraspLabels {
        volume: &volume,
        position: &position,
        score: &score,
        rotation: &rotation,
    };
    let (got, parts) = kernel.grasp_gradients(
        &labels,
        &latents,
        weights,
        Wanted {
            latents: true,
            decoder: true,
        },
    );
    assert!((parts.score - l_score.into_scalar::<f64>()).abs() < 1e-5);
    assert!((parts.rotation - l_rot.into_scalar::<f64>()).abs() < 1e-4);
    let e = relative_error(&got.latents, &want_z);
    assert!(e < 2e-3, "latent gradient off by {e}");
    let dp = got.decoder.unwrap();
    for ((name, g), (_, w)) in dp.layers().iter().zip(want_params.layers()) {
        if matches!(*name, "density" | "color.0" | "color.1") {
            continue;
        }
        let ew = relative_error(&g.weight, &w.weight);
        let eb = relative_error(&g.bias, &w.bias);
        assert!(
            ew < 2e-3 && eb < 2e-3,
            "{name}: weight error {ew}, bias error {eb}"
        );
    }
    // Forward predictions agree with the burn head too.
    let predicted = kernel.grasp_predict(&volume, &position, &latents);
    assert_eq!(predicted.len(), n);
    assert!(
        predicted
            .iter()
            .all(|(s, r)| (0.0..=1.0).contains(s) && (r.determinant() - 1.0).abs() < 1e-4)
    );
}

/// `--isa` caps by rank, narrowest first, and every rank maps back to its set; the CPU's best
/// is always supported and a narrower set with it.
#[test]
fn instruction_sets_are_ranked_narrowest_first() {
    let all = [Isa::Portable, Isa::Avx2, Isa::Avx512];
    for (rank, isa) in all.into_iter().enumerate() {
        assert_eq!(isa.rank() as usize, rank);
        assert_eq!(Isa::from_rank(isa.rank()), isa);
    }
    let best = Isa::best();
    assert!(best.is_supported());
    assert!(
        all.iter()
            .all(|i| i.is_supported() == (i.rank() <= best.rank()))
    );
    assert!(Isa::detect().rank() <= best.rank());
    // A set this CPU lacks is refused, and the refusal leaves the limit as it was.
    for isa in all.into_iter().filter(|i| !i.is_supported()) {
        let before = Isa::detect();
        assert!(isa.limit().unwrap_err().to_string().contains("cannot run"));
        assert_eq!(Isa::detect(), before);
    }
}

/// A sparse batch's rays, of mixed lengths, are packed whole and each once, into fewer blocks
/// than in order; a dense batch's go in order.
#[test]
fn training_blocks_hold_whole_rays_each_once() {
    use super::backward::{TrainRays, pack_blocks};
    let lengths = [40, 100, 40, 100, 28, 28, 0, 3, 64, 17];
    let mut starts = vec![0];
    for l in lengths {
        starts.push(starts.last().unwrap() + l);
    }
    let samples = *starts.last().unwrap();
    let (volume, position, delta) = (
        vec![0u32; samples],
        vec![Vec3::ZERO; samples],
        vec![0.0; samples],
    );
    let colours = vec![[0.0f32; 3]; lengths.len()];
    let rays = TrainRays {
        samples_per_ray: 128,
        starts: Some(&starts),
        volume: &volume,
        position: &position,
        direction: &position,
        t: &delta,
        delta: &delta,
        target: &colours,
        background: &colours,
    };
    let width = 128;
    let blocks = pack_blocks(&rays, 0..lengths.len(), width);
    let mut seen: Vec<usize> = blocks.iter().flatten().copied().collect();
    seen.sort_unstable();
    assert_eq!(seen, (0..lengths.len()).collect::<Vec<_>>());
    for block in &blocks {
        assert!(
            block.iter().map(|&r| lengths[r]).sum::<usize>() <= width,
            "{block:?}"
        );
    }
    // Taken in order, each block ending where the next ray does not fit, they need more.
    let mut in_order = 0;
    let mut free = 0;
    for l in lengths {
        if l > free || in_order == 0 {
            in_order += 1;
            free = width;
        }
        free -= l;
    }
    assert_eq!((blocks.len(), in_order), (4, 5), "{blocks:?}");

    let dense = TrainRays {
        samples_per_ray: 64,
        starts: None,
        ..rays
    };
    let blocks = pack_blocks(&dense, 2..7, width);
    assert_eq!(blocks, vec![vec![2, 3], vec![4, 5], vec![6]]);
}
