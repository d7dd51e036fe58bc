//! Benchmark workloads (described in docs/benchmarks-method.md); the CLI prints each as one JSON line.

mod grasp;
mod machine;
mod pretrain;
mod sparse;

pub use grasp::{GraspBench, grasp};
pub use machine::Machine;
pub use pretrain::{PretrainBench, SparseTraining, pretrain};
pub use sparse::{SparseBench, SparseRow, sparse};

use std::time::Instant;

use burn::prelude::*;
use glam::Vec3;
use serde::Serialize;

use crate::camera::{Camera, Intrinsics, Rays};
use crate::error::Result;
use crate::field::cpu::CpuDecoder;
use crate::field::decoder::Decoders;
use crate::field::{DecoderParams, FieldConfig};
use crate::pose::Pose;
use crate::raymarch::Placement;
use crate::raytrace::{PlacedVolume, ray_volume_intersect};
use crate::render::tensor::SampledRays;
use crate::render::{RenderOptions, render_rays};
use crate::rng::Rng;
use crate::scene::Volume;
use crate::train::{LatentCodes, LatentFit};

/// Figures of `bench groundtruth`.
#[derive(Clone, Debug, Serialize)]
pub struct GroundTruthBench {
    /// The workload's name, `groundtruth`.
    pub workload: &'static str,
    /// Image width and height, pixels.
    pub image: u32,
    /// Samples per pixel.
    pub spp: u32,
    /// Triangles of the shoe's mesh.
    pub triangles: usize,
    /// Seconds to build the shoe's mesh (signed distance field + marching cubes).
    pub mesh_s: f64,
    /// Views rendered per second, all 40 timed after a warm-up.
    pub images_per_s: f64,
    /// Rayon threads the run used.
    pub threads: usize,
}

/// Ground-truth rendering of a typical generated shoe (dataset shoe 0, seed 0) from 40 views
/// on the 1 m sphere.
pub fn groundtruth(size: u32, spp: u32) -> Result<GroundTruthBench> {
    use crate::data::dataset::{centre_and_box, shoe_params};
    use crate::data::groundtruth::{GtScene, Instance, Lighting};
    use crate::data::shoes::{SHOE_CELL, Shoe};
    use crate::data::views::ViewConfig;

    let start = Instant::now();
    let mut mesh = Shoe::new(shoe_params(0, 0)).mesh(SHOE_CELL);
    let mesh_s = start.elapsed().as_secs_f64();
    centre_and_box(&mut mesh)?;
    let triangles = mesh.triangles.len();
    let scene = GtScene {
        instances: vec![Instance::new(std::sync::Arc::new(mesh), Pose::IDENTITY)],
        ground: None,
        lighting: Lighting::default(),
    };
    let views = ViewConfig {
        views: 40,
        width: size,
        height: size,
        spp,
        ..ViewConfig::default()
    };
    views.validate()?;
    let cameras = views.cameras(Vec3::ZERO, 1)?;
    scene.render(&cameras[0], spp);
    let start = Instant::now();
    for camera in &cameras {
        std::hint::black_box(scene.render(camera, spp));
    }
    Ok(GroundTruthBench {
        workload: "groundtruth",
        image: size,
        spp,
        triangles,
        mesh_s,
        images_per_s: cameras.len() as f64 / start.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
    })
}

/// Figures of `bench kernel`: the CPU decoder kernel's throughput, forward and backward.
#[derive(Clone, Debug, Serialize)]
pub struct KernelBench {
    /// The workload's name, `kernel`.
    pub workload: &'static str,
    /// Rays of the view that meet the box.
    pub rays: usize,
    /// Decoder samples along those rays (64 per ray).
    pub samples: usize,
    /// Samples per second through the forward pass (median of 5).
    pub forward_samples_per_s: f64,
    /// Samples per second through the backward pass for the latent's gradient alone.
    pub latent_backward_samples_per_s: f64,
    /// Samples per second through the backward pass for the latent's and the decoder's gradients.
    pub full_backward_samples_per_s: f64,
    /// Floating-point operations of one sample's forward pass as the kernel does it (the
    /// latent's share of the first layer is computed once per object, not per sample).
    pub forward_flops_per_sample: f64,
    /// The forward pass's arithmetic rate, and the machine's sgemm rate beside it (burn's CPU
    /// backend, 2048³, on as many threads): the share of the machine's peak the kernel reaches.
    pub forward_gflops: f64,
    /// GFLOP/s of a 2048³ sgemm on burn's CPU backend (see [`sgemm_gflops`]).
    pub sgemm_gflops: f64,
    /// `forward_gflops / sgemm_gflops`.
    pub forward_share_of_sgemm: f64,
    /// The instruction set the kernel dispatched to.
    pub kernel: String,
    /// Rayon threads the run used.
    pub threads: usize,
}

/// Multiply-adds of a dense layer, ×2.
fn dense_flops(d: &crate::field::params::DenseParams) -> f64 {
    2.0 * (d.inputs * d.outputs) as f64
}

/// Floating-point operations of one radiance query through Ψ (backbone, density head, colour
/// head), with the latent's share of the first layer folded out as the kernel folds it.
pub fn forward_flops_per_sample(params: &DecoderParams) -> f64 {
    let latent = 2.0 * (params.config.latent_dim * params.backbone[0].outputs) as f64;
    params.backbone.iter().map(dense_flops).sum::<f64>() - latent
        + dense_flops(&params.density)
        + params.color.iter().map(dense_flops).sum::<f64>()
}

/// The machine's single-precision matrix-multiply rate, GFLOP/s: 2048 × 2048 × 2048 through
/// burn's CPU backend on its threads, the median of five after a warm-up.
pub fn sgemm_gflops() -> f64 {
    // Large enough (0.1–0.2 s a product here) that thread wake-ups and frequency steps are noise.
    let n: usize = 2048;
    let device = Device::flex();
    let mut rng = Rng::new(1);
    let mut matrix = || {
        let values: Vec<f32> = (0..n * n).map(|_| rng.next_f32() - 0.5).collect();
        Tensor::<2>::from_data(TensorData::new(values, [n, n]), &device)
    };
    let (a, b) = (matrix(), matrix());
    let once = || {
        let t = Instant::now();
        let c = a.clone().matmul(b.clone());
        std::hint::black_box(c.into_data());
        t.elapsed().as_secs_f64()
    };
    once();
    let seconds = median((0..5).map(|_| once()).collect());
    2.0 * (n * n * n) as f64 / seconds / 1e9
}

/// Forward and backward passes over the rays of the render workload's view.
pub fn kernel() -> Result<KernelBench> {
    use crate::field::cpu::backward::Wanted;
    use crate::render::tensor::SampledRays;
    let config = FieldConfig::default();
    let params = DecoderParams::init(config, 0)?;
    let mut rng = Rng::new(0);
    let latent: Vec<f32> = (0..config.latent_dim)
        .map(|_| rng.normal() * 0.01)
        .collect();
    let volumes = [PlacedVolume::new(
        Pose::IDENTITY,
        Volume::cuboid(Vec3::new(0.15, 0.06, 0.06))?,
    )];
    let camera = Camera::look_at(
        Intrinsics::from_fov_x(128, 128, 0.6911)?,
        Vec3::new(0.35, -0.35, 0.25),
        Vec3::ZERO,
        Vec3::Z,
    )?;
    let sampled = SampledRays::new(
        &camera.rays(),
        &volumes,
        64,
        &mut Placement::Midpoint,
        &config,
    );
    let n = sampled.num_rays();
    let targets = vec![[0.5; 3]; n];
    let backgrounds = vec![[1.0; 3]; n];
    let rays = sampled.train_rays(&targets, &backgrounds);
    let kernel = CpuDecoder::new(&params);
    let field = kernel.bind(&[&latent]);
    let time = |f: &dyn Fn()| {
        f();
        median(
            (0..5)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect(),
        )
    };
    let query = crate::field::FieldQuery {
        volume: &sampled.volume,
        position: &sampled.position,
        direction: &sampled.direction,
    };
    let forward = time(&|| {
        use rayon::prelude::*;
        let mut sigma = vec![0.0; query.len()];
        let mut rgb = vec![[0.0; 3]; query.len()];
        sigma
            .par_chunks_mut(4096)
            .zip(rgb.par_chunks_mut(4096))
            .enumerate()
            .for_each(|(c, (s, r))| {
                let range = c * 4096..c * 4096 + s.len();
                let q = crate::field::FieldQuery {
                    volume: &query.volume[range.clone()],
                    position: &query.position[range.clone()],
                    direction: &query.direction[range],
                };
                crate::field::RadianceField::query(&field, &q, s, r);
            });
    });
    let scale = 1.0 / (3 * n) as f32;
    let latent_only = time(&|| {
        std::hint::black_box(kernel.radiance_gradients(
            &rays,
            &latent,
            scale,
            Wanted {
                latents: true,
                decoder: false,
            },
        ));
    });
    let full = time(&|| {
        std::hint::black_box(kernel.radiance_gradients(
            &rays,
            &latent,
            scale,
            Wanted {
                latents: true,
                decoder: true,
            },
        ));
    });
    let samples = sampled.num_samples() as f64;
    let flops = forward_flops_per_sample(&params);
    let forward_gflops = samples / forward * flops / 1e9;
    let sgemm = sgemm_gflops();
    Ok(KernelBench {
        workload: "kernel",
        rays: n,
        samples: sampled.num_samples(),
        forward_flops_per_sample: flops,
        forward_gflops,
        sgemm_gflops: sgemm,
        forward_share_of_sgemm: forward_gflops / sgemm,
        forward_samples_per_s: samples / forward,
        latent_backward_samples_per_s: samples / latent_only,
        full_backward_samples_per_s: samples / full,
        kernel: format!("{:?}", kernel.isa()),
        threads: rayon::current_num_threads(),
    })
}

/// Figures of `bench physics`.
#[derive(Clone, Debug, Serialize)]
pub struct PhysicsBench {
    /// The workload's name, `physics`.
    pub workload: &'static str,
    /// Triangles of the shoe's mesh.
    pub triangles: usize,
    /// Parts of the shoe's two colliders: carved (the default) and V-HACD (the first labels').
    pub parts: usize,
    /// Parts of the V-HACD collider (resolution 64).
    pub parts_vhacd: usize,
    /// Trials per score.
    pub trials: usize,
    /// Seconds for one 50-trial score (median of 3), all cores, default trial and collider.
    pub score_s: f64,
    /// Milliseconds per trial on one core: `score_s` times the threads over `trials`.
    pub trial_ms: f64,
    /// The timed score: the share of trials that held the shoe, 0 to 1.
    pub score: f32,
    /// Rayon threads the run used.
    pub threads: usize,
    /// The annotation's mix: 16 antipodal candidates (holding and failing) scored with
    /// `trials` trials each, in the same run, four ways: the reference trial on V-HACD hulls (how
    /// the first labels were made), the default trial on those hulls, the default trial on the
    /// carved collider (how labels are made now), and that never stopped early.
    pub candidates: usize,
    /// Seconds for the mix: reference trial on V-HACD hulls.
    pub reference_vhacd_s: f64,
    /// Seconds for the mix: default trial on V-HACD hulls.
    pub default_vhacd_s: f64,
    /// Seconds for the mix: default trial on the carved collider.
    pub default_s: f64,
    /// Seconds for the mix: default trial on the carved collider, never stopped early.
    pub default_full_s: f64,
    /// Now over before (`default_s / reference_vhacd_s`), the trial settings alone on one
    /// collider, and stopped early over run in full.
    pub speedup_ratio: f64,
    /// `default_vhacd_s / reference_vhacd_s`.
    pub trial_settings_ratio: f64,
    /// `default_s / default_full_s`.
    pub early_stop_ratio: f64,
    /// Mean physics steps per trial in each of the four runs.
    pub steps_reference_vhacd: f64,
    /// Mean physics steps per trial: default trial on V-HACD hulls.
    pub steps_default_vhacd: f64,
    /// Mean physics steps per trial: default trial on the carved collider.
    pub steps_default: f64,
    /// Mean physics steps per trial: default trial on the carved collider, never stopped early.
    pub steps_default_full: f64,
    /// The trial settings' effect on one collider (V-HACD): mean and largest absolute difference
    /// of the candidates' scores, and the candidates whose verdict (score ≥ 0.5) is the same.
    pub settings_score_difference_mean: f64,
    /// Largest absolute score difference, reference against default trial on V-HACD hulls.
    pub settings_score_difference_max: f64,
    /// Candidates whose verdict is the same under both trial settings.
    pub settings_verdicts_agree: usize,
    /// The collider's effect under the default trial (carved against V-HACD), the same way.
    pub collider_score_difference_mean: f64,
    /// Candidates whose verdict is the same on both colliders.
    pub collider_verdicts_agree: usize,
}

/// Mean and largest absolute difference of two score lists, and how many verdicts agree.
fn score_agreement(a: &[f64], b: &[f64]) -> (f64, f64, usize) {
    let differences: Vec<f64> = a.iter().zip(b).map(|(x, y)| (x - y).abs()).collect();
    (
        differences.iter().sum::<f64>() / differences.len().max(1) as f64,
        differences.iter().copied().fold(0.0, f64::max),
        a.iter()
            .zip(b)
            .filter(|(x, y)| (**x >= 0.5) == (**y >= 0.5))
            .count(),
    )
}

/// One 50-trial score of a candidate grasp on a generated shoe (dataset shoe 0, seed 0), and
/// the annotation's mix of trials before and after.
pub fn physics(trials: usize) -> Result<PhysicsBench> {
    use crate::data::dataset::{centre_and_box, shoe_params};
    use crate::data::shoes::{SHOE_CELL, Shoe};
    use crate::grasp::candidates::{CandidateConfig, sample_candidates};
    use crate::grasp::gripper::{Gripper, project_gripper_path};
    use crate::grasp::trial::{GraspObject, TrialConfig, perturb, run_trial, score};
    use crate::mesh::bvh::Bvh;
    use crate::physics::collider::{ConvexParts, Decomposition};
    use rayon::prelude::*;

    let mut mesh = Shoe::new(shoe_params(0, 0)).mesh(SHOE_CELL);
    centre_and_box(&mut mesh)?;
    let parts = ConvexParts::decompose(&mesh, Decomposition::default())?;
    let parts_vhacd = ConvexParts::decompose(&mesh, Decomposition::Vhacd { resolution: 64 })?;
    let object = GraspObject::new(parts.shape()?);
    let vhacd = GraspObject::new(parts_vhacd.shape()?);
    let gripper = Gripper::load(project_gripper_path(8))?;
    const CANDIDATES: usize = 16;
    let config = CandidateConfig {
        count: CANDIDATES,
        ..CandidateConfig::default()
    };
    let candidates = sample_candidates(
        &gripper,
        &mesh,
        &Bvh::new(&mesh),
        object.shape.as_ref(),
        &config,
        &mut Rng::new(0),
    );
    if candidates.is_empty() {
        return Err(crate::Error::invalid(
            "shoe",
            "no clear antipodal candidate",
        ));
    }
    let trial = TrialConfig::default();
    // Every candidate's perturbed trials as annotation runs them: seconds, mean steps per
    // trial, and each candidate's score.
    let mix = |config: &TrialConfig, object: &GraspObject| -> Result<(f64, f64, Vec<f64>)> {
        let start = Instant::now();
        let outcomes: Vec<(usize, usize, bool)> = candidates
            .par_iter()
            .enumerate()
            .flat_map_iter(|(k, g)| (0..trials).map(move |t| (k, g, t)))
            .map(|(k, g, t)| {
                let mut rng = Rng::stream(k as u64, t as u64);
                let tcp = perturb(
                    &g.pose()?,
                    config.perturb_translation,
                    config.perturb_rotation,
                    &mut rng,
                );
                let outcome = run_trial(&gripper, object, &tcp, config);
                Ok((k, outcome.steps, outcome.held))
            })
            .collect::<Result<_>>()?;
        let seconds = start.elapsed().as_secs_f64();
        let steps = outcomes.iter().map(|o| o.1).sum::<usize>() as f64;
        let mut scores = vec![0.0; candidates.len()];
        for &(k, _, held) in &outcomes {
            scores[k] += f64::from(u8::from(held)) / trials.max(1) as f64;
        }
        Ok((seconds, steps / outcomes.len().max(1) as f64, scores))
    };
    let (reference_vhacd_s, steps_reference_vhacd, reference) =
        mix(&TrialConfig::reference(), &vhacd)?;
    let (default_vhacd_s, steps_default_vhacd, default_on_vhacd) = mix(&trial, &vhacd)?;
    let full = TrialConfig {
        early_stop: false,
        ..trial
    };
    let (default_full_s, steps_default_full, _) = mix(&full, &object)?;
    let (default_s, steps_default, default) = mix(&trial, &object)?;
    // The headline: one 50-trial score of the candidate that holds best (a grasp that fails
    // at once would time nothing but the set-up).
    let best = (0..candidates.len())
        .max_by(|&a, &b| default[a].total_cmp(&default[b]))
        .unwrap_or(0);
    let mut times = Vec::new();
    let mut s = 0.0;
    for _ in 0..3 {
        let start = Instant::now();
        s = score(&gripper, &object, &candidates[best], trials, 1, &trial)?;
        times.push(start.elapsed().as_secs_f64());
    }
    let score_s = median(times);
    let settings = score_agreement(&reference, &default_on_vhacd);
    let collider = score_agreement(&default_on_vhacd, &default);
    Ok(PhysicsBench {
        workload: "physics",
        triangles: mesh.triangles.len(),
        parts: parts.hulls.len(),
        parts_vhacd: parts_vhacd.hulls.len(),
        trials,
        score_s,
        trial_ms: 1e3 * score_s * rayon::current_num_threads() as f64 / trials as f64,
        score: s,
        threads: rayon::current_num_threads(),
        candidates: candidates.len(),
        reference_vhacd_s,
        default_vhacd_s,
        default_s,
        default_full_s,
        speedup_ratio: default_s / reference_vhacd_s.max(1e-9),
        trial_settings_ratio: default_vhacd_s / reference_vhacd_s.max(1e-9),
        early_stop_ratio: default_s / default_full_s.max(1e-9),
        steps_reference_vhacd,
        steps_default_vhacd,
        steps_default,
        steps_default_full,
        settings_score_difference_mean: settings.0,
        settings_score_difference_max: settings.1,
        settings_verdicts_agree: settings.2,
        collider_score_difference_mean: collider.0,
        collider_verdicts_agree: collider.2,
    })
}

/// Figures of `bench collider` for one shoe and one decomposition.
#[derive(Clone, Debug, Serialize)]
pub struct ColliderBench {
    /// The workload's name, `collider`.
    pub workload: &'static str,
    /// Dataset shoe index (seed 0).
    pub shoe: usize,
    /// How the mesh was split into convex parts.
    pub decomposition: crate::physics::collider::Decomposition,
    /// Triangles of the shoe's mesh.
    pub triangles: usize,
    /// Convex parts of the collider.
    pub parts: usize,
    /// Seconds to decompose.
    pub seconds: f64,
    /// How far the parts stand proud of the mesh, millimetres (rounding included).
    pub proud_max_mm: f32,
    /// Mean of the same distance, millimetres.
    pub proud_mean_mm: f32,
    /// The parts' volume over the mesh's.
    pub volume_ratio: f32,
    /// Rayon threads the run used.
    pub threads: usize,
}

/// Decompose dataset shoes 0..`shoes` (seed 0) carved and with V-HACD, and measure each.
pub fn collider(shoes: usize) -> Result<Vec<ColliderBench>> {
    use crate::data::dataset::{centre_and_box, shoe_params};
    use crate::data::shoes::{SHOE_CELL, Shoe};
    use crate::physics::collider::{ConvexParts, Decomposition};
    let mut lines = Vec::new();
    for shoe in 0..shoes {
        let mut mesh = Shoe::new(shoe_params(0, shoe)).mesh(SHOE_CELL);
        centre_and_box(&mut mesh)?;
        for decomposition in [
            Decomposition::default(),
            Decomposition::Vhacd { resolution: 64 },
        ] {
            let start = Instant::now();
            let parts = ConvexParts::decompose(&mesh, decomposition)?;
            let seconds = start.elapsed().as_secs_f64();
            let proud = parts.proud_distance(&mesh)?;
            lines.push(ColliderBench {
                workload: "collider",
                shoe,
                decomposition,
                triangles: mesh.triangles.len(),
                parts: parts.hulls.len(),
                seconds,
                proud_max_mm: 1e3 * proud.max,
                proud_mean_mm: 1e3 * proud.mean,
                volume_ratio: parts.shape()?.mass_properties(1.0).mass() / mesh.volume(),
                threads: rayon::current_num_threads(),
            });
        }
    }
    Ok(lines)
}

/// Figures of `bench place`.
#[derive(Clone, Debug, Serialize)]
pub struct PlaceBench {
    /// The workload's name, `place`.
    pub workload: &'static str,
    /// Simulated seconds of the pick and place (approach to settle).
    pub simulated_s: f64,
    /// Wall seconds for it (median of 3), one core: rapier steps serially.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// Physics steps simulated (`simulated_s` over the trial time step).
    pub steps: usize,
    /// Whether the gripper still held the shoe at the end of the carry.
    pub carried: bool,
    /// Whether the shoe came to rest at the place.
    pub placed: bool,
}

/// The `bench place` scene: a generated shoe standing on the table beside another, to be
/// carried 30 cm with the most top-down of 16 antipodal candidates.
pub struct PlaceWorkload {
    /// The project's 8 cm parallel-jaw gripper.
    pub gripper: crate::grasp::gripper::Gripper,
    /// The generated shoe (dataset shoe 0, seed 0), mesh and collider.
    pub shoe: crate::data::truth::TrueObject,
    /// Where the two shoes stand (world, on the table `z = 0`); the first is picked.
    pub poses: [crate::pose::Pose; 2],
    /// World frame.
    pub grasp: crate::grasp::Grasp,
    /// Where to set the shoe down: the spot (0.3, 0) on the table, 30 cm from where it stands.
    pub place: crate::grasp::pick_place::Place,
}

impl PlaceWorkload {
    /// Build the scene: both shoes standing on the table, and the grasp on the first.
    pub fn new() -> Result<Self> {
        use crate::data::truth::TrueObject;
        use crate::grasp::candidates::{CandidateConfig, sample_candidates};
        use crate::grasp::gripper::{Gripper, project_gripper_path};
        use crate::grasp::pick_place::Place;
        use crate::mesh::bvh::Bvh;
        use crate::pose::Pose;
        use glam::Vec3;

        let shoe = TrueObject::generated_shoe(0, 0)?;
        let lift = -shoe.mesh.bounds().map_or(0.0, |(lo, _)| lo.z);
        let standing = |x: f32, y: f32| Pose::from_translation(Vec3::new(x, y, lift));
        let poses = [standing(0.0, 0.0)?, standing(0.0, 0.2)?];
        let gripper = Gripper::load(project_gripper_path(8))?;
        let candidates = sample_candidates(
            &gripper,
            &shoe.mesh,
            &Bvh::new(&shoe.mesh),
            shoe.shape.as_ref(),
            &CandidateConfig {
                count: 16,
                ..CandidateConfig::default()
            },
            &mut Rng::new(0),
        );
        let grasp = candidates
            .iter()
            .min_by(|a, b| a.approach().z.total_cmp(&b.approach().z))
            .ok_or_else(|| crate::Error::invalid("shoe", "no clear antipodal candidate"))?
            .transformed(&poses[0]);
        Ok(PlaceWorkload {
            gripper,
            shoe,
            poses,
            grasp,
            place: Place::Spot([0.3, 0.0]),
        })
    }
}

/// The [`PlaceWorkload`] in the core's own rapier world.
pub fn place(w: &PlaceWorkload) -> Result<PlaceBench> {
    use crate::grasp::pick_place::{PickPlaceConfig, pick_and_place};
    use crate::grasp::trial::GraspObject;

    let objects = w
        .poses
        .map(|pose| (GraspObject::new(w.shoe.shape.clone()), pose));
    let config = PickPlaceConfig::default();
    let mut times = Vec::new();
    let mut out = None;
    for _ in 0..3 {
        let start = Instant::now();
        out = Some(pick_and_place(
            &w.gripper, &objects, 0, &w.grasp, &w.place, 0.0, &config,
        )?);
        times.push(start.elapsed().as_secs_f64());
    }
    let out = out.expect("ran three times");
    let wall_s = median(times);
    let simulated_s = out.trajectory.last().map_or(0.0, |s| s.time as f64);
    Ok(PlaceBench {
        workload: "place",
        simulated_s,
        wall_s,
        realtime_factor: simulated_s / wall_s,
        steps: (simulated_s / config.trial.dt as f64).round() as usize,
        carried: out.held,
        placed: out.placed,
    })
}

/// Figures of `bench render`; field names match `reference_torch.py`.
#[derive(Clone, Debug, Serialize)]
pub struct RenderBench {
    /// The workload's name, `render`.
    pub workload: &'static str,
    /// Image width and height, pixels.
    pub image: u32,
    /// Samples per ray (dense rendering).
    pub samples_per_ray: usize,
    /// Rays that meet the box.
    pub hit_rays: usize,
    /// Median of 5 frames after a warm-up.
    pub render_frame_s: f64,
    /// Decoder samples per second in the frame: `hit_rays` × `samples_per_ray` over
    /// `render_frame_s`.
    pub render_samples_per_s: f64,
    /// One latent-only RMSprop step (burn autodiff) on 4096 random pixels.
    pub fit_step_s_4096_rays: f64,
    /// Rays of the 4096 that met the box and so entered the step.
    pub fit_rays_in_step: usize,
    /// The same step as `fit` runs it: the CPU kernel's hand-written backward, dense.
    pub fit_step_kernel_s_4096_rays: f64,
    /// Parameters of the radiance decoder Ψ.
    pub decoder_params: usize,
    /// The instruction set the CPU kernel dispatched to.
    pub kernel: String,
    /// Rayon threads the run used.
    pub threads: usize,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// The reference workload: a 0.15 × 0.06 × 0.06 half-extent box at the origin, seen from
/// (0.35, −0.35, 0.25) with fovx 0.6911, through a freshly initialised default decoder.
pub fn render(size: u32) -> Result<RenderBench> {
    let config = FieldConfig::default();
    let params = DecoderParams::init(config, 0)?;
    let mut rng = Rng::new(0);
    let latent: Vec<f32> = (0..config.latent_dim)
        .map(|_| rng.normal() * 0.01)
        .collect();
    let volumes = [PlacedVolume::new(
        Pose::IDENTITY,
        Volume::cuboid(Vec3::new(0.15, 0.06, 0.06))?,
    )];
    let intrinsics = Intrinsics::from_fov_x(size, size, 0.6911)?;
    let camera = Camera::look_at(
        intrinsics,
        Vec3::new(0.35, -0.35, 0.25),
        Vec3::ZERO,
        Vec3::Z,
    )?;
    let rays = camera.rays();
    let options = RenderOptions::dense();
    let background = [1.0; 3];

    let kernel = CpuDecoder::new(&params);
    let field = kernel.bind(&[&latent]);
    let hit_rays = ray_volume_intersect(&rays, &volumes).hit_rays().len();
    let frame = || {
        let start = Instant::now();
        let colors = render_rays(&volumes, &field, &rays, background, &options, &|_| {});
        std::hint::black_box(colors);
        start.elapsed().as_secs_f64()
    };
    frame();
    let render_frame_s = median((0..5).map(|_| frame()).collect());

    // Latent-only fitting step: decoders frozen on the plain device, latent on autodiff.
    let device = Device::flex();
    let decoders = Decoders::new(&params, &device);
    let latents = LatentCodes::new(
        latent.clone(),
        1,
        config.latent_dim,
        &device.clone().autodiff(),
    );
    let mut fit = LatentFit::new(decoders, latents, 1e-2, background);
    let pixels = rng.sample_indices(rays.len(), 4096);
    let batch = Rays {
        origins: pixels.iter().map(|&i| rays.origins[i]).collect(),
        directions: pixels.iter().map(|&i| rays.directions[i]).collect(),
    };
    let target: Vec<f32> = (0..3 * rays.len()).map(|_| rng.next_f32()).collect();
    // One step's rays, marched with stratified samples, and their target colours.
    let draw = |rng: &mut Rng| {
        let sampled = SampledRays::new(
            &batch,
            &volumes,
            options.samples_per_ray,
            &mut Placement::Stratified(rng),
            &config,
        );
        let colors: Vec<[f32; 3]> = sampled
            .rays
            .iter()
            .map(|&r| {
                let p = pixels[r];
                [target[3 * p], target[3 * p + 1], target[3 * p + 2]]
            })
            .collect();
        (sampled, colors)
    };
    let mut fit_rays_in_step = 0;
    let mut step = || {
        let start = Instant::now();
        let (sampled, colors) = draw(&mut rng);
        fit.step(&sampled, &colors.concat());
        fit_rays_in_step = sampled.num_rays();
        start.elapsed().as_secs_f64()
    };
    step();
    let fit_step_s_4096_rays = median((0..5).map(|_| step()).collect());

    // The path `fit` runs: marching as above, then the kernel's backward and RMSprop.
    let mut z = latent.clone();
    let mut optimiser = crate::train::optim::RmsProp::new(z.len(), 1e-2);
    let backgrounds = vec![background; pixels.len()];
    let mut kernel_step = || {
        let start = Instant::now();
        let (sampled, colors) = draw(&mut rng);
        let grads = kernel.radiance_gradients(
            &sampled.train_rays(&colors, &backgrounds[..colors.len()]),
            &z,
            1.0 / (3 * colors.len().max(1)) as f32,
            crate::field::cpu::backward::Wanted {
                latents: true,
                decoder: false,
            },
        );
        optimiser.step(&mut z, &grads.latents);
        start.elapsed().as_secs_f64()
    };
    kernel_step();
    let fit_step_kernel_s_4096_rays = median((0..5).map(|_| kernel_step()).collect());

    Ok(RenderBench {
        workload: "render",
        image: size,
        samples_per_ray: options.samples_per_ray,
        hit_rays,
        render_frame_s,
        render_samples_per_s: (hit_rays * options.samples_per_ray) as f64 / render_frame_s,
        fit_step_s_4096_rays,
        fit_rays_in_step,
        fit_step_kernel_s_4096_rays,
        decoder_params: params.radiance_params(),
        kernel: format!("{:?}", kernel.isa()),
        threads: rayon::current_num_threads(),
    })
}

/// One fit of `bench fit`.
#[derive(Clone, Debug, Serialize)]
pub struct FitRun {
    /// Epochs of the fit.
    pub epochs: usize,
    /// The occupancy grid's settings (`None`: no grid, every sample queried).
    pub occupancy: Option<crate::render::OccupancyConfig>,
    /// Transmittance below which a ray's later samples were left out (0: none).
    pub termination: f32,
    /// Wall seconds of the fit.
    pub seconds: f64,
    /// PSNR over the fitted pixels during the first and the last epoch (stratified samples).
    pub psnr_first_epoch: f64,
    /// PSNR over the fitted pixels during the last epoch, dB.
    pub psnr_last_epoch: f64,
    /// PSNR of the whole image rendered after the fit (dense, deterministic samples, over white).
    pub psnr_image: f64,
    /// Seconds and PSNR over the fitted pixels at the end of each epoch.
    pub curve: Vec<(f64, f64)>,
}

/// Figures of `bench fit`: one-shot latent fitting of a ray-traced 128² view of a generated
/// shoe the model never saw, densely and sparsely in the same run.
#[derive(Clone, Debug, Serialize)]
pub struct FitBench {
    /// The workload's name, `fit`.
    pub workload: &'static str,
    /// `shipped`, a model folder, or `fresh init` (timing only; the PSNR then means little).
    pub model: String,
    /// Image width and height, pixels.
    pub image: u32,
    /// Pixels whose rays meet the object's box (what each epoch fits).
    pub rays: usize,
    /// The dense fit.
    pub dense: FitRun,
    /// The sparse fit.
    pub sparse: FitRun,
    /// Seconds until the sparse fit's epoch PSNR came within 0.3 dB of the dense fit's last
    /// epoch (`None`: never).
    pub sparse_to_dense_psnr_s: Option<f64>,
    /// `sparse_to_dense_psnr_s` over the dense fit's seconds (`None`: never): the median of
    /// the rounds' ratios, whose round `dense` and `sparse` are.
    pub sparse_to_dense_psnr_ratio: Option<f64>,
    /// Each round's ratio, in the order run.
    pub round_ratios: Vec<Option<f64>>,
    /// Rayon threads the run used.
    pub threads: usize,
}

/// Fit a latent (decoders frozen) to one view of shoe 10 000 of seed 7, far outside any
/// training set's indices: `epochs` densely, then `sparse` (its own epochs and sparsity), the pair
/// three times (`FIT_ROUNDS`).
pub fn fit(
    model: &crate::train::model::Model,
    label: String,
    size: u32,
    epochs: usize,
    sparse: crate::train::fit::FitConfig,
) -> Result<FitBench> {
    use crate::data::dataset::{centre_and_box, shoe_params};
    use crate::data::groundtruth::{GtScene, Instance, Lighting};
    use crate::data::shoes::{SHOE_CELL, Shoe};
    use crate::data::views::ViewConfig;
    use crate::train::data::TargetImage;
    use crate::train::fit::{FitConfig, FitMode, FitView, initial_latents};

    let mut mesh = Shoe::new(shoe_params(7, 10_000)).mesh(SHOE_CELL);
    let (volume, _) = centre_and_box(&mut mesh)?;
    let scene = GtScene {
        instances: vec![Instance::new(std::sync::Arc::new(mesh), Pose::IDENTITY)],
        ground: None,
        lighting: Lighting::default(),
    };
    let views = ViewConfig {
        views: 8,
        width: size,
        height: size,
        ..ViewConfig::default()
    };
    let camera = views.cameras(Vec3::ZERO, 7)?[3];
    let truth = scene.render(&camera, views.spp);
    let image = TargetImage {
        width: size,
        height: size,
        rgba: truth.rgba8(),
    };
    let objects = [PlacedVolume::new(Pose::IDENTITY, volume)];
    let view = FitView {
        camera,
        image,
        mask: None,
    };
    let rays = crate::train::data::pixels_hitting(&camera, &objects).len();
    let truth_rgb = crate::metrics::RgbImage::new(
        size,
        size,
        (0..view.image.rgba.len())
            .map(|i| view.image.over(i, [1.0; 3]))
            .collect(),
    );
    let run = |config: &FitConfig| -> Result<FitRun> {
        let start = initial_latents(model, 1, FitMode::Latent, config.seed);
        let curve = std::sync::Mutex::new(Vec::new());
        let clock = Instant::now();
        let outcome = crate::train::fit::fit(
            model,
            &objects,
            &start,
            std::slice::from_ref(&view),
            config,
            &|_, p| {
                if let Ok(mut curve) = curve.lock() {
                    curve.push((clock.elapsed().as_secs_f64(), p));
                }
                true
            },
        )?;
        let seconds = clock.elapsed().as_secs_f64();
        let kernel = crate::field::cpu::CpuDecoder::new(&outcome.params);
        let field = kernel.bind(&[outcome.latents[0].as_slice()]);
        let rendered =
            crate::eval::render_view(&objects, &field, &camera, config.samples_per_ray).image;
        Ok(FitRun {
            epochs: config.epochs,
            occupancy: config.occupancy,
            termination: config.termination,
            seconds,
            psnr_first_epoch: outcome.psnr.first().copied().unwrap_or(f64::NAN),
            psnr_last_epoch: outcome.psnr.last().copied().unwrap_or(f64::NAN),
            psnr_image: crate::metrics::psnr(&rendered, &truth_rgb)?,
            curve: curve.into_inner().unwrap_or_default(),
        })
    };
    let dense_config = FitConfig {
        epochs,
        mode: FitMode::Latent,
        ..FitConfig::dense()
    };
    let sparse_config = FitConfig {
        mode: FitMode::Latent,
        ..sparse
    };
    // Seconds until the sparse fit's epoch PSNR comes within 0.3 dB of the dense fit's last.
    let to_dense_psnr = |dense: &FitRun, sparse: &FitRun| {
        sparse
            .curve
            .iter()
            .find(|(_, p)| *p >= dense.psnr_last_epoch - 0.3)
            .map(|(s, _)| *s)
    };
    // The two fits in turn, FIT_ROUNDS times, so that the machine's drift falls on both alike:
    // the fits are deterministic, only their seconds vary.
    let mut rounds = Vec::new();
    for _ in 0..FIT_ROUNDS {
        let dense = run(&dense_config)?;
        let sparse = run(&sparse_config)?;
        let ratio = to_dense_psnr(&dense, &sparse).map(|s| s / dense.seconds.max(1e-12));
        rounds.push((ratio, dense, sparse));
    }
    let round_ratios: Vec<Option<f64>> = rounds.iter().map(|r| r.0).collect();
    // The round of the median ratio is reported whole.
    rounds.sort_by(|a, b| {
        let key = |r: &Option<f64>| r.unwrap_or(f64::INFINITY);
        key(&a.0).total_cmp(&key(&b.0))
    });
    let (sparse_to_dense_psnr_ratio, dense, sparse) = rounds.swap_remove(FIT_ROUNDS / 2);
    Ok(FitBench {
        workload: "fit",
        model: label,
        image: size,
        rays,
        sparse_to_dense_psnr_ratio,
        sparse_to_dense_psnr_s: to_dense_psnr(&dense, &sparse),
        round_ratios,
        dense,
        sparse,
        threads: rayon::current_num_threads(),
    })
}

/// Rounds of `bench fit`'s two fits (an odd number: the median round is reported).
const FIT_ROUNDS: usize = 3;

#[cfg(test)]
mod tests {
    use super::*;

    /// The default Ψ: 39 position features (the latent's 64 folded out) → 128 → 128, density
    /// 128 → 1, colour (128 + 27) → 64 → 3: 31,616 multiply-adds a sample.
    #[test]
    fn the_default_decoders_forward_costs_31616_multiply_adds_a_sample() {
        let params = DecoderParams::init(FieldConfig::default(), 0).unwrap();
        assert_eq!(forward_flops_per_sample(&params), 2.0 * 31_616.0);
    }
}
