//! The radiance decoder's backward pass on the CPU: the volume-rendering integral, both heads
//! and the backbone, down to the latents and (optionally) every decoder weight. Blocks hold
//! whole rays so each block is integrated and differentiated while it is still in cache.

use glam::Vec3;
use rayon::prelude::*;

use super::block::{BlockShape, Scratch, backbone, forward, load_positions};
use super::dense::{dense, outer, outer_narrow, row_sums, transpose_block};
use super::simd::Simd;
use super::{CpuDecoder, SimdTask, dispatch, math};
use crate::field::FieldQuery;
use crate::field::params::{DecoderParams, FieldConfig};

/// Rays of a training step with their samples placed (in each sample's object frame) and their
/// targets: `samples_per_ray` samples per ray, or with `starts` ray r's samples are
/// `starts[r]..starts[r + 1]` (at most `samples_per_ray`: a sparse batch, its samples in empty
/// space or behind a surface left out); one target and one background colour per ray.
#[derive(Clone, Copy, Debug)]
pub struct TrainRays<'a> {
    /// Samples per ray of a dense batch, and the most of a sparse one.
    pub samples_per_ray: usize,
    /// With a sparse batch, where each ray's samples start (`None`: dense).
    pub starts: Option<&'a [usize]>,
    /// Volume (object) index of each sample, which picks its latent.
    pub volume: &'a [u32],
    /// Each sample's position in its object frame, metres.
    pub position: &'a [Vec3],
    /// Each sample's unit view direction in its object frame.
    pub direction: &'a [Vec3],
    /// Each sample's depth along its ray, metres.
    pub t: &'a [f32],
    /// Each sample's stratum width along its ray, metres.
    pub delta: &'a [f32],
    /// Target colour of each ray, RGB in [0, 1].
    pub target: &'a [[f32; 3]],
    /// Background colour of each ray, RGB in [0, 1].
    pub background: &'a [[f32; 3]],
}

impl TrainRays<'_> {
    /// The number of rays.
    pub fn num_rays(&self) -> usize {
        self.target.len()
    }

    /// The sample range of ray `r`.
    pub fn ray(&self, r: usize) -> std::ops::Range<usize> {
        crate::raymarch::sample_range(self.starts, self.samples_per_ray, r)
    }
}

/// Which gradients to compute.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wanted {
    /// Whether to compute the latents' gradients.
    pub latents: bool,
    /// Whether to compute the decoder parameters' gradients.
    pub decoder: bool,
}

/// Gradients of a loss, and the loss's parts.
#[derive(Clone, Debug, PartialEq)]
pub struct Gradients {
    /// Same shapes as the decoder parameters (`None` when not wanted).
    pub decoder: Option<DecoderParams>,
    /// `num_latents × latent_dim`, row-major.
    pub latents: Vec<f32>,
    /// Σ over rays and channels of squared colour error (for PSNR).
    pub squared_error: f64,
    /// The loss value as weighted.
    pub loss: f64,
}

impl DecoderParams {
    /// All-zero parameters of a config (a gradient accumulator).
    pub fn zeros(config: FieldConfig) -> DecoderParams {
        let z = |(inputs, outputs): (usize, usize)| crate::field::DenseParams {
            inputs,
            outputs,
            weight: vec![0.0; inputs * outputs],
            bias: vec![0.0; outputs],
        };
        let [b0, b1, d, c0, c1, g0, g1, g2] = DecoderParams::expected_shapes(&config).map(z);
        DecoderParams {
            config,
            backbone: [b0, b1],
            density: d,
            color: [c0, c1],
            grasp: [g0, g1, g2],
        }
    }

    /// `self += other`, element by element.
    pub fn add_assign(&mut self, other: &DecoderParams) {
        for (a, b) in self.layers_mut().into_iter().zip(other.layers()) {
            for (x, y) in a.weight.iter_mut().zip(&b.1.weight) {
                *x += y;
            }
            for (x, y) in a.bias.iter_mut().zip(&b.1.bias) {
                *x += y;
            }
        }
    }
}

impl Gradients {
    /// Zero gradients for `num_latents` latents, the decoder's only when wanted.
    pub fn zeros(config: &FieldConfig, num_latents: usize, wanted: Wanted) -> Self {
        Gradients {
            decoder: wanted.decoder.then(|| DecoderParams::zeros(*config)),
            latents: vec![0.0; num_latents * config.latent_dim],
            squared_error: 0.0,
            loss: 0.0,
        }
    }

    /// `self += other`: gradients, squared error and loss.
    pub fn add_assign(&mut self, other: &Gradients) {
        if let (Some(a), Some(b)) = (&mut self.decoder, &other.decoder) {
            a.add_assign(b);
        }
        for (x, y) in self.latents.iter_mut().zip(&other.latents) {
            *x += y;
        }
        self.squared_error += other.squared_error;
        self.loss += other.loss;
    }
}

/// Backward working memory of one block.
pub(crate) struct BackScratch {
    pub d_density: Vec<f32>,
    pub d_color: Vec<f32>,
    pub d_color_hidden: Vec<f32>,
    pub d_hidden2: Vec<f32>,
    pub d_hidden1: Vec<f32>,
    pub transposed: Vec<f32>,
    pub run_sum: Vec<f32>,
}

impl BackScratch {
    pub fn new(c: &FieldConfig, width: usize) -> Self {
        let widest = c.hidden.max(c.color_hidden).max(c.grasp_hidden);
        BackScratch {
            d_density: vec![0.0; width],
            d_color: vec![0.0; 3 * width],
            d_color_hidden: vec![0.0; c.color_hidden * width],
            d_hidden2: vec![0.0; c.hidden * width],
            d_hidden1: vec![0.0; c.hidden * width],
            transposed: vec![0.0; width * widest],
            run_sum: vec![0.0; c.hidden],
        }
    }
}

/// Per-ray buffers of the integral's backward pass.
#[derive(Default)]
pub(crate) struct RayBuffers {
    weights: Vec<f32>,
    before: Vec<f32>,
}

/// One ray's volume integral and its derivatives: returns (Σ channel squared error, loss), and
/// writes ∂L/∂σⱼ and ∂L/∂cⱼ, for `L = scale · ‖C − target‖²`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn ray_backward(
    sigma: &[f32],
    color: [&[f32]; 3],
    delta: &[f32],
    background: [f32; 3],
    target: [f32; 3],
    scale: f32,
    d_sigma: &mut [f32],
    d_color: [&mut [f32]; 3],
    buffers: &mut RayBuffers,
) -> (f64, f64) {
    let RayBuffers { weights, before } = buffers;
    weights.clear();
    before.clear();
    // Forward: weights wⱼ = Tⱼ αⱼ and the transmittance Tⱼ before each sample.
    let mut transmittance = 1.0f32;
    let mut rgb = [0.0f32; 3];
    for j in 0..sigma.len() {
        let alpha = 1.0 - math::exp(-sigma[j] * delta[j]);
        let w = transmittance * alpha;
        before.push(transmittance);
        weights.push(w);
        for k in 0..3 {
            rgb[k] += w * color[k][j];
        }
        transmittance -= w;
    }
    let err: [f32; 3] = std::array::from_fn(|k| rgb[k] + transmittance * background[k] - target[k]);
    let squared: f32 = err.iter().map(|e| e * e).sum();
    let g: [f32; 3] = err.map(|e| 2.0 * scale * e);
    // Backward: ∂C/∂τⱼ = Tⱼ₊₁ cⱼ − (Σ_{i>j} wᵢ cᵢ + T_S · background), with τ = σδ.
    let mut suffix: [f32; 3] = std::array::from_fn(|k| transmittance * background[k]);
    let [d0, d1, d2] = d_color;
    for j in (0..sigma.len()).rev() {
        let w = weights[j];
        let after = before[j] - w;
        let c = [color[0][j], color[1][j], color[2][j]];
        let d_tau: f32 = (0..3).map(|k| g[k] * (after * c[k] - suffix[k])).sum();
        d_sigma[j] = d_tau * delta[j];
        d0[j] = g[0] * w;
        d1[j] = g[1] * w;
        d2[j] = g[2] * w;
        for k in 0..3 {
            suffix[k] += w * c[k];
        }
    }
    (squared as f64, (scale * squared) as f64)
}

/// Backward through the backbone: from ∂L/∂h2 (in `b.d_hidden2`, pre-mask) down to the
/// latents and layer-1/2 weights.
#[inline(always)]
pub(crate) fn backbone_backward<S: Simd>(
    d: &CpuDecoder,
    s: &Scratch,
    b: &mut BackScratch,
    volume: &[u32],
    latents: &[f32],
    grads: &mut Gradients,
) {
    let c = &d.config;
    let (w, h, p, dim) = (s.width, c.hidden, c.position_features(), c.latent_dim);
    // dg2 = dh2 ⊙ [h2 > 0]
    for (g, &a) in b.d_hidden2.iter_mut().zip(&s.hidden2) {
        if a <= 0.0 {
            *g = 0.0;
        }
    }
    b.d_hidden1.fill(0.0);
    dense::<S>(&b.d_hidden2, &d.w2_t, &mut b.d_hidden1, h, h, w, false);
    for (g, &a) in b.d_hidden1.iter_mut().zip(&s.hidden1) {
        if a <= 0.0 {
            *g = 0.0;
        }
    }
    if let Some(dp) = &mut grads.decoder {
        transpose_block(&b.d_hidden2, h, w, &mut b.transposed);
        outer::<S>(
            &s.hidden1,
            &b.transposed,
            &mut dp.backbone[1].weight,
            h,
            h,
            w,
        );
        row_sums(&b.d_hidden2, h, w, &mut dp.backbone[1].bias);
        transpose_block(&b.d_hidden1, h, w, &mut b.transposed);
        outer::<S>(
            &s.encoded,
            &b.transposed,
            &mut dp.backbone[0].weight[..p * h],
            p,
            h,
            w,
        );
        row_sums(&b.d_hidden1, h, w, &mut dp.backbone[0].bias);
    }
    // Latent rows: per run of one volume, Σ dg1 once, then W1z · Σ (and z ⊗ Σ for the weights).
    for (a, e) in super::block::runs(volume.len(), |x, y| volume[x] == volume[y]) {
        let v = volume[a] as usize;
        for (n, sum) in b.run_sum.iter_mut().enumerate() {
            *sum = super::dense::sum(&b.d_hidden1[n * w + a..n * w + e]);
        }
        let dz = &mut grads.latents[v * dim..(v + 1) * dim];
        for (k, out) in dz.iter_mut().enumerate() {
            let row = &d.w1_latent[k * h..(k + 1) * h];
            *out += super::dense::dot(row, &b.run_sum);
        }
        if let Some(dp) = &mut grads.decoder {
            let z = &latents[v * dim..(v + 1) * dim];
            let rows = &mut dp.backbone[0].weight[p * h..(p + dim) * h];
            for (k, &zk) in z.iter().enumerate() {
                for (o, &g) in rows[k * h..(k + 1) * h].iter_mut().zip(&b.run_sum) {
                    *o += zk * g;
                }
            }
        }
    }
}

/// The radiance training step over whole blocks of rays.
struct RadianceTask<'a> {
    decoder: &'a CpuDecoder,
    rays: &'a TrainRays<'a>,
    ray_range: std::ops::Range<usize>,
    latents: &'a [f32],
    latent_bias: &'a [Vec<f32>],
    scale: f32,
    wanted: Wanted,
}

impl SimdTask for RadianceTask<'_> {
    type Output = Gradients;
    #[inline(always)]
    fn run<S: Simd>(self) -> Gradients {
        let d = self.decoder;
        let c = &d.config;
        let spr = self.rays.samples_per_ray;
        // A sparse batch's rays vary in length: wider blocks, packed first-fit decreasing
        // (`pack_blocks`), waste little of each (in order, 90 % of a block was used).
        let shape = if self.rays.starts.is_some() {
            BlockShape::for_ragged_rays(spr)
        } else {
            BlockShape::for_rays(spr)
        };
        let w = shape.width;
        let mut s = Scratch::new(c, w);
        let mut b = BackScratch::new(c, w);
        let num_latents = self.latents.len() / c.latent_dim;
        let mut grads = Gradients::zeros(c, num_latents, self.wanted);
        let mut buffers = RayBuffers::default();
        let query = FieldQuery {
            volume: self.rays.volume,
            position: self.rays.position,
            direction: self.rays.direction,
        };
        let mut gathered = Gathered::default();
        // The consecutive blocks' sample ranges, reused from block to block.
        let mut in_place = Vec::new();
        for block in pack_blocks(self.rays, self.ray_range.clone(), w) {
            // A block of consecutive rays reads the batch in place; one packed from rays apart
            // reads their samples gathered side by side.
            let consecutive = block.windows(2).all(|p| p[1] == p[0] + 1);
            let (query, delta, ranges) = if consecutive {
                in_place.clear();
                in_place.extend(block.iter().map(|&r| self.rays.ray(r)));
                (query, self.rays.delta, &in_place[..])
            } else {
                gathered.fill(self.rays, &block);
                (gathered.query(), &gathered.delta[..], &gathered.ranges[..])
            };
            let start = ranges.first().map_or(0, |r| r.start);
            let n = ranges.last().map_or(0, |r| r.end) - start;
            forward::<S>(
                d,
                self.latent_bias,
                &query,
                start,
                n,
                &mut s,
                self.wanted.decoder,
            );
            // Integrate each ray and differentiate the integral.
            b.d_density.fill(0.0);
            b.d_color.fill(0.0);
            for (&r, samples) in block.iter().zip(ranges) {
                let cols = samples.start - start..samples.end - start;
                let (dc0, rest) = b.d_color.split_at_mut(w);
                let (dc1, dc2) = rest.split_at_mut(w);
                let (se, loss) = ray_backward(
                    &s.density[cols.clone()],
                    [
                        &s.color[cols.clone()],
                        &s.color[w + cols.start..w + cols.end],
                        &s.color[2 * w + cols.start..2 * w + cols.end],
                    ],
                    &delta[samples.clone()],
                    self.rays.background[r],
                    self.rays.target[r],
                    self.scale,
                    &mut b.d_density[cols.clone()],
                    [
                        &mut dc0[cols.clone()],
                        &mut dc1[cols.clone()],
                        &mut dc2[cols],
                    ],
                    &mut buffers,
                );
                grads.squared_error += se;
                grads.loss += loss;
            }
            // Through the heads' activations.
            for (g, &c) in b.d_color.iter_mut().zip(&s.color) {
                *g *= c * (1.0 - c);
            }
            for (g, &x) in b.d_density.iter_mut().zip(&s.density_pre) {
                *g *= math::sigmoid(x);
            }
            b.d_color_hidden.fill(0.0);
            dense::<S>(
                &b.d_color,
                &d.wc2_t,
                &mut b.d_color_hidden,
                3,
                c.color_hidden,
                w,
                false,
            );
            for (g, &a) in b.d_color_hidden.iter_mut().zip(&s.color_hidden) {
                if a <= 0.0 {
                    *g = 0.0;
                }
            }
            for (k, &ws) in d.w_density.iter().enumerate() {
                for (o, &ds) in b.d_hidden2[k * w..(k + 1) * w].iter_mut().zip(&b.d_density) {
                    *o = ws * ds;
                }
            }
            dense::<S>(
                &b.d_color_hidden,
                &d.wc1_hidden_t,
                &mut b.d_hidden2,
                c.color_hidden,
                c.hidden,
                w,
                false,
            );
            if let Some(dp) = &mut grads.decoder {
                let (h, ch) = (c.hidden, c.color_hidden);
                outer_narrow(
                    &s.color_hidden,
                    &b.d_color,
                    &mut dp.color[1].weight,
                    ch,
                    3,
                    w,
                );
                row_sums(&b.d_color, 3, w, &mut dp.color[1].bias);
                outer_narrow(&s.hidden2, &b.d_density, &mut dp.density.weight, h, 1, w);
                row_sums(&b.d_density, 1, w, &mut dp.density.bias);
                transpose_block(&b.d_color_hidden, ch, w, &mut b.transposed);
                let (hidden_rows, direction_rows) = dp.color[0].weight.split_at_mut(h * ch);
                outer::<S>(&s.hidden2, &b.transposed, hidden_rows, h, ch, w);
                outer::<S>(
                    &s.direction_encoded,
                    &b.transposed,
                    direction_rows,
                    c.direction_features(),
                    ch,
                    w,
                );
                row_sums(&b.d_color_hidden, ch, w, &mut dp.color[0].bias);
            }
            backbone_backward::<S>(
                d,
                &s,
                &mut b,
                &query.volume[start..start + n],
                self.latents,
                &mut grads,
            );
        }
        grads
    }
}

/// The rays of `range` in blocks of at most `width` samples, each ray whole. A dense batch's
/// rays go in order, `width / samples_per_ray` a block; a sparse batch's, of mixed lengths,
/// first-fit decreasing, so that its blocks are nearly full.
pub(crate) fn pack_blocks(
    rays: &TrainRays,
    range: std::ops::Range<usize>,
    width: usize,
) -> Vec<Vec<usize>> {
    if rays.starts.is_none() {
        let per_block = (width / rays.samples_per_ray.max(1)).max(1);
        let order: Vec<usize> = range.collect();
        return order.chunks(per_block).map(<[usize]>::to_vec).collect();
    }
    let mut order: Vec<usize> = range.collect();
    // Longest first; a stable sort keeps equal lengths in batch order.
    order.sort_by_key(|&r| std::cmp::Reverse(rays.ray(r).len()));
    let mut blocks: Vec<(usize, Vec<usize>)> = Vec::new();
    for r in order {
        let len = rays.ray(r).len();
        match blocks.iter_mut().find(|(free, _)| *free >= len) {
            Some((free, block)) => {
                *free -= len;
                block.push(r);
            }
            None => blocks.push((width.saturating_sub(len), vec![r])),
        }
    }
    blocks.into_iter().map(|(_, block)| block).collect()
}

/// The samples of a block's rays copied side by side, for a block packed from rays apart.
#[derive(Default)]
struct Gathered {
    volume: Vec<u32>,
    position: Vec<Vec3>,
    direction: Vec<Vec3>,
    delta: Vec<f32>,
    /// Each ray's samples in the gathered arrays.
    ranges: Vec<std::ops::Range<usize>>,
}

impl Gathered {
    fn fill(&mut self, rays: &TrainRays, block: &[usize]) {
        self.volume.clear();
        self.position.clear();
        self.direction.clear();
        self.delta.clear();
        self.ranges.clear();
        for &r in block {
            let samples = rays.ray(r);
            let at = self.volume.len();
            self.volume.extend_from_slice(&rays.volume[samples.clone()]);
            self.position
                .extend_from_slice(&rays.position[samples.clone()]);
            self.direction
                .extend_from_slice(&rays.direction[samples.clone()]);
            self.delta.extend_from_slice(&rays.delta[samples]);
            self.ranges.push(at..self.volume.len());
        }
    }

    fn query(&self) -> FieldQuery<'_> {
        FieldQuery {
            volume: &self.volume,
            position: &self.position,
            direction: &self.direction,
        }
    }
}

/// Rays per parallel work item of a training step: few enough items that allocating and
/// summing their gradient accumulators stays cheap, enough to balance the cores.
const CHUNK_RAYS: usize = 128;

impl CpuDecoder {
    /// Loss `scale · Σ_rays ‖C − target‖²` of a batch of rays and its gradients with respect
    /// to the latents (`num × latent_dim`, one per volume index) and, if wanted, the decoder.
    /// Runs in parallel; the sum over work items is taken in a fixed order, so results are
    /// deterministic.
    pub fn radiance_gradients(
        &self,
        rays: &TrainRays,
        latents: &[f32],
        scale: f32,
        wanted: Wanted,
    ) -> Gradients {
        let dim = self.config.latent_dim;
        let latent_bias: Vec<Vec<f32>> = latents
            .chunks_exact(dim)
            .map(|z| self.latent_bias(z))
            .collect();
        let chunks: Vec<std::ops::Range<usize>> = (0..rays.num_rays())
            .step_by(CHUNK_RAYS)
            .map(|r| r..(r + CHUNK_RAYS).min(rays.num_rays()))
            .collect();
        let parts: Vec<Gradients> = chunks
            .into_par_iter()
            .map(|ray_range| {
                dispatch(
                    self.isa,
                    RadianceTask {
                        decoder: self,
                        rays,
                        ray_range,
                        latents,
                        latent_bias: &latent_bias,
                        scale,
                        wanted,
                    },
                )
            })
            .collect();
        let mut total = Gradients::zeros(&self.config, latents.len() / dim, wanted);
        for part in &parts {
            total.add_assign(part);
        }
        total
    }
}

/// The backbone only (no heads) on a block of object-frame positions; for the grasp head.
#[inline(always)]
pub(crate) fn backbone_block<S: Simd>(
    d: &CpuDecoder,
    latent_bias: &[Vec<f32>],
    volume: &[u32],
    positions: &[Vec3],
    start: usize,
    n: usize,
    s: &mut Scratch,
) {
    load_positions(positions, start, n, &mut s.position, s.width);
    backbone::<S>(d, latent_bias, &volume[start..start + n], s);
}
