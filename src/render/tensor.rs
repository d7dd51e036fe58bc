//! Differentiable rendering on burn tensors, for pre-training and one-shot fitting.
//!
//! Ray tracing and raymarching run on the CPU exactly as in [`super::render_rays`]: poses and
//! volumes are given, so no gradient flows into sample depths. The decoder and the integral
//! run in tensors, so gradients reach the latents and, when they are trained, the decoders.

use std::ops::Range;

use burn::prelude::*;
use burn::tensor::{IndexingUpdateOp, Int};
use glam::Vec3;

use super::place_samples;
use super::rounds::{self, MarchedRays, MarchedSamples, gather};

use crate::camera::Rays;
use crate::field::FieldConfig;
use crate::field::cpu::backward::TrainRays;
use crate::field::decoder::Decoders;
use crate::field::encoding::{encode_all, encoded_len};
use crate::raymarch::{Placement, sample_range};
use crate::raytrace::PlacedVolume;

/// The samples of the rays that hit something, encoded and ready for the decoder.
#[derive(Clone, Debug, Default)]
pub struct SampledRays {
    /// Indices (into the input rays) of the rays that hit a volume, in order.
    pub rays: Vec<usize>,
    /// Samples per ray (S), the most once some were left out ([`SampledRays::retain`]).
    pub samples_per_ray: usize,
    /// Where each ray's samples start once some were left out, with the end last; `None`
    /// while every ray has S.
    pub starts: Option<Vec<usize>>,
    /// Each sample's place `r·S + j` among its ray's S marched samples once some were left
    /// out: the renderer integrates over that full layout, where a left-out sample adds nothing.
    pub slots: Option<Vec<usize>>,
    /// `[R·S, P]` positional encodings in each sample's object frame.
    pub encoded_position: Vec<f32>,
    /// `[R·S, Dd]` direction encodings in each sample's object frame.
    pub encoded_direction: Vec<f32>,
    /// `[R·S]` volume (object) index per sample.
    pub volume: Vec<u32>,
    /// `[R·S]` depths and stratum widths.
    pub t: Vec<f32>,
    /// See `t`.
    pub delta: Vec<f32>,
    /// `[R·S]` positions and view directions in each sample's object frame.
    pub position: Vec<Vec3>,
    /// See `position`.
    pub direction: Vec<Vec3>,
    position_features: usize,
    direction_features: usize,
}

impl SampledRays {
    /// The number of rays that hit a volume (R).
    pub fn num_rays(&self) -> usize {
        self.rays.len()
    }

    /// The sample range of ray `r`.
    pub fn ray(&self, r: usize) -> Range<usize> {
        sample_range(self.starts.as_deref(), self.samples_per_ray, r)
    }

    /// Trace, prune and march `rays`, then encode every sample.
    pub fn new(
        rays: &Rays,
        volumes: &[PlacedVolume],
        samples_per_ray: usize,
        placement: &mut Placement,
        config: &FieldConfig,
    ) -> Self {
        let placed = place_samples(rays, volumes, samples_per_ray, placement);
        let (kept, samples, positions, directions) = (
            placed.rays,
            placed.samples,
            placed.positions,
            placed.directions,
        );
        SampledRays {
            rays: kept,
            samples_per_ray,
            starts: None,
            slots: None,
            encoded_position: encode_all(&positions, config.position_frequencies),
            encoded_direction: encode_all(&directions, config.direction_frequencies),
            volume: samples.volume,
            t: samples.t,
            delta: samples.delta,
            position: positions,
            direction: directions,
            position_features: encoded_len(config.position_frequencies),
            direction_features: encoded_len(config.direction_frequencies),
        }
    }

    /// The number of samples (R·S until some were left out).
    pub fn num_samples(&self) -> usize {
        self.volume.len()
    }

    /// The rays with only the samples `keep` marks (one flag per sample), every ray kept (one
    /// left with no sample shows its background).
    pub fn retain(&self, keep: &[bool]) -> SampledRays {
        let rays = (0..self.num_rays()).map(|r| self.ray(r));
        let (kept, starts) = rounds::kept_samples(rays, keep);
        let rows = |values: &[f32], width: usize| -> Vec<f32> {
            kept.iter()
                .flat_map(|&i| &values[i * width..(i + 1) * width])
                .copied()
                .collect()
        };
        let slots = match &self.slots {
            Some(slots) => gather(slots, &kept),
            None => kept.clone(),
        };
        SampledRays {
            rays: self.rays.clone(),
            samples_per_ray: self.samples_per_ray,
            starts: Some(starts),
            slots: Some(slots),
            encoded_position: rows(&self.encoded_position, self.position_features),
            encoded_direction: rows(&self.encoded_direction, self.direction_features),
            volume: gather(&self.volume, &kept),
            t: gather(&self.t, &kept),
            delta: gather(&self.delta, &kept),
            position: gather(&self.position, &kept),
            direction: gather(&self.direction, &kept),
            position_features: self.position_features,
            direction_features: self.direction_features,
        }
    }

    /// The same samples for the CPU training kernel, with a target and background per ray.
    pub fn train_rays<'a>(
        &'a self,
        target: &'a [[f32; 3]],
        background: &'a [[f32; 3]],
    ) -> TrainRays<'a> {
        TrainRays {
            samples_per_ray: self.samples_per_ray,
            starts: self.starts.as_deref(),
            volume: &self.volume,
            position: &self.position,
            direction: &self.direction,
            t: &self.t,
            delta: &self.delta,
            target,
            background,
        }
    }
}

impl MarchedRays for SampledRays {
    fn sample_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        (0..self.num_rays()).map(|r| self.ray(r))
    }

    fn samples(&self) -> MarchedSamples<'_> {
        MarchedSamples {
            volume: &self.volume,
            position: &self.position,
            delta: &self.delta,
        }
    }
}

/// Per-ray results as tensors.
pub struct RenderedRays {
    /// `[R, 3]` colour over the background.
    pub rgb: Tensor<2>,
    /// `[R, 1]` expected depth given termination.
    pub depth: Tensor<2>,
    /// `[R, 1]` opacity.
    pub opacity: Tensor<2>,
}

/// Render sampled rays through the decoders with one latent per volume (`latents`: `[M, D]`).
/// Constants are made on the latents' device and in their precision.
pub fn render(
    decoders: &Decoders,
    latents: Tensor<2>,
    sampled: &SampledRays,
    background: [f32; 3],
) -> RenderedRays {
    render_over(
        decoders,
        latents,
        sampled,
        &vec![background; sampled.num_rays()],
    )
}

/// [`render`] with a background colour per sampled ray.
pub fn render_over(
    decoders: &Decoders,
    latents: Tensor<2>,
    sampled: &SampledRays,
    backgrounds: &[[f32; 3]],
) -> RenderedRays {
    let device = latents.device();
    let dtype = latents.dtype();
    let (r, s) = (sampled.num_rays(), sampled.samples_per_ray);
    let k = sampled.num_samples();
    let float = |values: &[f32], shape: Vec<usize>| -> TensorData {
        TensorData::new(values.to_vec(), shape)
    };
    let encoded_position = Tensor::<2>::from_data(
        float(
            &sampled.encoded_position,
            vec![k, sampled.position_features],
        ),
        (&device, dtype),
    );
    let encoded_direction = Tensor::<2>::from_data(
        float(
            &sampled.encoded_direction,
            vec![k, sampled.direction_features],
        ),
        (&device, dtype),
    );
    let index = Tensor::<1, Int>::from_data(
        TensorData::new(sampled.volume.iter().map(|&v| v as i32).collect(), [k]),
        &device,
    );
    let delta = Tensor::<1>::from_data(float(&sampled.delta, vec![k]), (&device, dtype));

    let hidden = decoders.backbone(encoded_position, latents.select(0, index));
    let radiance = decoders.radiance(hidden, encoded_direction);

    // τ = σδ of the decoded samples, in the full [R, S] layout: a left-out sample's τ is 0.
    let tau = radiance.sigma.reshape([k]) * delta;
    let (tau, sample_rgb, t) = match &sampled.slots {
        None => (
            tau.reshape([r, s]),
            radiance.rgb.reshape([r, s, 3]),
            std::borrow::Cow::Borrowed(sampled.t.as_slice()),
        ),
        Some(slots) => {
            let n = r * s;
            let at = Tensor::<1, Int>::from_data(
                TensorData::new(slots.iter().map(|&i| i as i32).collect(), [k]),
                &device,
            );
            let mut t = vec![0.0; n];
            for (&slot, &depth) in slots.iter().zip(&sampled.t) {
                t[slot] = depth;
            }
            let add = IndexingUpdateOp::Add;
            (
                Tensor::<1>::zeros([n], (&device, dtype))
                    .select_assign(0, at.clone(), tau, add)
                    .reshape([r, s]),
                Tensor::<2>::zeros([n, 3], (&device, dtype))
                    .select_assign(0, at, radiance.rgb, add)
                    .reshape([r, s, 3]),
                std::borrow::Cow::Owned(t),
            )
        }
    };
    let t = Tensor::<2>::from_data(float(&t, vec![r, s]), (&device, dtype));

    // αⱼ = 1 − e^{−τⱼ}, Tⱼ = e^{−Σᵢ<ⱼ τᵢ}, wⱼ = Tⱼ αⱼ.
    let transmittance = (tau.clone() - tau.clone().cumsum(1)).exp();
    let alpha = -(-tau).exp() + 1.0;
    let weights = transmittance * alpha;
    let opacity = weights.clone().sum_dim(1);
    let color = (weights.clone().unsqueeze_dim::<3>(2) * sample_rgb)
        .sum_dim(1)
        .reshape([r, 3]);
    let background = Tensor::<2>::from_data(
        TensorData::new(
            backgrounds.iter().flatten().copied().collect::<Vec<f32>>(),
            [r, 3],
        ),
        (&device, dtype),
    );
    let rgb = color + (-opacity.clone() + 1.0) * background;
    let depth = (weights * t).sum_dim(1) / opacity.clone().clamp_min(1e-10);
    RenderedRays {
        rgb,
        depth,
        opacity,
    }
}

#[cfg(test)]
mod tests;
