//! One block of samples through the radiance decoder, feature-major (one row per feature,
//! samples along the row). The forward pass keeps every intermediate the backward pass needs.

use glam::Vec3;

use super::CpuDecoder;
use super::dense::{BLOCK_MULTIPLE, dense, dense_narrow};
use super::math;
use super::simd::Simd;
use crate::field::FieldQuery;
use crate::field::encoding::{encode, sin_index};
use crate::field::params::FieldConfig;

/// Samples per block when rendering: the activations of a block (≈190 KB) stay in L2.
pub(crate) const RENDER_BLOCK: usize = 4 * BLOCK_MULTIPLE;

/// How wide blocks are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct BlockShape {
    /// Samples per block (a multiple of [`BLOCK_MULTIPLE`]).
    pub width: usize,
    /// Whole rays per block (training keeps rays whole so each block can be integrated).
    pub rays: usize,
}

impl BlockShape {
    pub fn render() -> Self {
        BlockShape {
            width: RENDER_BLOCK,
            rays: 0,
        }
    }

    /// Blocks for rays of at most `samples_per_ray` samples and varying length (some left
    /// out): twice as wide, so that packing whole rays wastes less of each block.
    pub fn for_ragged_rays(samples_per_ray: usize) -> Self {
        let full = Self::for_rays(samples_per_ray);
        BlockShape {
            width: 2 * full.width,
            rays: 2 * full.rays,
        }
    }

    /// Blocks of whole rays, about [`RENDER_BLOCK`] samples each.
    pub fn for_rays(samples_per_ray: usize) -> Self {
        let rays = (RENDER_BLOCK / samples_per_ray.max(1)).max(1);
        BlockShape {
            width: (rays * samples_per_ray).div_ceil(BLOCK_MULTIPLE) * BLOCK_MULTIPLE,
            rays,
        }
    }
}

/// Working memory of one block, feature-major (`features × width`).
pub(crate) struct Scratch {
    pub width: usize,
    pub position: Vec<f32>,
    pub encoded: Vec<f32>,
    pub hidden1: Vec<f32>,
    pub hidden2: Vec<f32>,
    /// Density before and after softplus.
    pub density_pre: Vec<f32>,
    pub density: Vec<f32>,
    /// Direction encodings per sample (kept only for training).
    pub direction_encoded: Vec<f32>,
    pub color_hidden: Vec<f32>,
    pub color: Vec<f32>,
    direction_scratch: Vec<f32>,
}

impl Scratch {
    pub fn new(c: &FieldConfig, width: usize) -> Self {
        Scratch {
            width,
            position: vec![0.0; 3 * width],
            encoded: vec![0.0; c.position_features() * width],
            hidden1: vec![0.0; c.hidden * width],
            hidden2: vec![0.0; c.hidden * width],
            density_pre: vec![0.0; width],
            density: vec![0.0; width],
            direction_encoded: vec![0.0; c.direction_features() * width],
            color_hidden: vec![0.0; c.color_hidden * width],
            color: vec![0.0; 3 * width],
            direction_scratch: vec![0.0; c.direction_features()],
        }
    }
}

thread_local! {
    /// One render block's working memory per thread, kept between queries: a sparse render
    /// queries the field many times per chunk of rays, and fresh zeroed pages for every query
    /// cost more than the decoding.
    static CACHED: std::cell::RefCell<Option<(FieldConfig, Scratch)>> =
        const { std::cell::RefCell::new(None) };
}

impl Scratch {
    /// Run `f` with this thread's cached scratch for `config` and `width` (a fresh one when the
    /// cache holds another shape or is in use further up the stack).
    pub fn with_cached<R>(
        config: &FieldConfig,
        width: usize,
        f: impl FnOnce(&mut Scratch) -> R,
    ) -> R {
        CACHED.with(|cell| match cell.try_borrow_mut() {
            Ok(mut slot) => {
                if !matches!(&*slot, Some((c, s)) if c == config && s.width == width) {
                    *slot = None;
                }
                let (_, scratch) =
                    slot.get_or_insert_with(|| (*config, Scratch::new(config, width)));
                f(scratch)
            }
            Err(_) => f(&mut Scratch::new(config, width)),
        })
    }
}

/// `bias + x · w` for a row-major `x.len() × bias.len()` matrix `w`.
pub(crate) fn affine(bias: &[f32], x: &[f32], w: &[f32]) -> Vec<f32> {
    let n = bias.len();
    let mut out = bias.to_vec();
    for (k, &xk) in x.iter().enumerate() {
        for (o, &wk) in out.iter_mut().zip(&w[k * n..(k + 1) * n]) {
            *o += xk * wk;
        }
    }
    out
}

/// Fill columns `cols` of a feature-major block of width `width` with `values` (one per row).
#[inline(always)]
pub(crate) fn fill_columns(
    block: &mut [f32],
    width: usize,
    values: &[f32],
    cols: std::ops::Range<usize>,
) {
    for (n, &v) in values.iter().enumerate() {
        block[n * width + cols.start..n * width + cols.end].fill(v);
    }
}

/// Zero columns `from..width` of every row of a feature-major block.
#[inline(always)]
pub(crate) fn zero_columns(block: &mut [f32], width: usize, from: usize) {
    if from < width {
        for row in block.chunks_exact_mut(width) {
            row[from..].fill(0.0);
        }
    }
}

/// Maximal runs `[start, end)` of consecutive samples in `0..n` for which `same(first, i)` holds.
pub(crate) fn runs(
    n: usize,
    mut same: impl FnMut(usize, usize) -> bool,
) -> impl Iterator<Item = (usize, usize)> {
    let mut start = 0;
    std::iter::from_fn(move || {
        if start >= n {
            return None;
        }
        let mut end = start + 1;
        while end < n && same(start, end) {
            end += 1;
        }
        let run = (start, end);
        start = end;
        Some(run)
    })
}

/// Positional encoding of a feature-major block of positions (3 × w) into `encoded`
/// ((3 + 6L) × w), same layout as [`encode`].
#[inline(always)]
pub(crate) fn encode_block(position: &[f32], frequencies: usize, encoded: &mut [f32], w: usize) {
    encoded[..3 * w].copy_from_slice(&position[..3 * w]);
    for axis in 0..3 {
        let x = &position[axis * w..(axis + 1) * w];
        for l in 0..frequencies {
            let scale = (1u32 << l) as f32;
            let sin_row = sin_index(frequencies, axis, l);
            let cos_row = sin_row + 3 * frequencies;
            let (head, tail) = encoded.split_at_mut(cos_row * w);
            let sin = &mut head[sin_row * w..(sin_row + 1) * w];
            let cos = &mut tail[..w];
            for i in 0..w {
                let (sv, cv) = math::sin_cos_pi(x[i] * scale);
                sin[i] = sv;
                cos[i] = cv;
            }
        }
    }
}

/// Load positions `start..start + n` of `positions` into a feature-major block, zero-padded.
#[inline(always)]
pub(crate) fn load_positions(
    positions: &[Vec3],
    start: usize,
    n: usize,
    out: &mut [f32],
    w: usize,
) {
    for axis in 0..3 {
        let row = &mut out[axis * w..(axis + 1) * w];
        for (i, x) in row.iter_mut().enumerate() {
            *x = if i < n {
                positions[start + i][axis]
            } else {
                0.0
            };
        }
    }
}

/// The backbone (both layers) on a block whose positions are loaded: layer 1 starts from each
/// sample's latent share (`latent_bias[volume]`).
#[inline(always)]
pub(crate) fn backbone<S: Simd>(
    d: &CpuDecoder,
    latent_bias: &[Vec<f32>],
    volume: &[u32],
    s: &mut Scratch,
) {
    let c = &d.config;
    let w = s.width;
    encode_block(&s.position, c.position_frequencies, &mut s.encoded, w);
    for (a, b) in runs(volume.len(), |a, b| volume[a] == volume[b]) {
        fill_columns(&mut s.hidden1, w, &latent_bias[volume[a] as usize], a..b);
    }
    // Padding past the samples starts from zero, not from a reused block's values.
    zero_columns(&mut s.hidden1, w, volume.len());
    dense::<S>(
        &s.encoded,
        &d.w1_position,
        &mut s.hidden1,
        c.position_features(),
        c.hidden,
        w,
        true,
    );
    fill_columns(&mut s.hidden2, w, &d.b2, 0..w);
    dense::<S>(
        &s.hidden1,
        &d.w2,
        &mut s.hidden2,
        c.hidden,
        c.hidden,
        w,
        true,
    );
}

/// The backbone and the density head only: `s.density` (and the backbone's activations).
#[inline(always)]
pub(crate) fn forward_density<S: Simd>(
    d: &CpuDecoder,
    latent_bias: &[Vec<f32>],
    q: &FieldQuery,
    start: usize,
    n: usize,
    s: &mut Scratch,
) {
    let w = s.width;
    load_positions(q.position, start, n, &mut s.position, w);
    backbone::<S>(d, latent_bias, &q.volume[start..start + n], s);
    s.density_pre.fill(d.b_density);
    dense_narrow(
        &s.hidden2,
        &d.w_density,
        &mut s.density_pre,
        d.config.hidden,
        1,
        w,
    );
    for (out, &x) in s.density.iter_mut().zip(&s.density_pre) {
        *out = math::softplus(x);
    }
}

/// Forward pass of samples `start..start + n` of `q` (n ≤ block width): density and colour,
/// and every intermediate. With `keep_directions`, per-sample direction encodings are stored.
#[inline(always)]
pub(crate) fn forward<S: Simd>(
    d: &CpuDecoder,
    latent_bias: &[Vec<f32>],
    q: &FieldQuery,
    start: usize,
    n: usize,
    s: &mut Scratch,
    keep_directions: bool,
) {
    let c = &d.config;
    let w = s.width;
    let volume = &q.volume[start..start + n];
    let direction = &q.direction[start..start + n];
    forward_density::<S>(d, latent_bias, q, start, n, s);

    // Colour head: the direction's share as the starting value, once per (volume, direction).
    for (a, b) in runs(n, |a, b| {
        volume[a] == volume[b] && direction[a] == direction[b]
    }) {
        encode(
            direction[a],
            c.direction_frequencies,
            &mut s.direction_scratch,
        );
        let bias = affine(&d.bc1, &s.direction_scratch, &d.wc1_direction);
        fill_columns(&mut s.color_hidden, w, &bias, a..b);
        if keep_directions {
            fill_columns(&mut s.direction_encoded, w, &s.direction_scratch, a..b);
        }
    }
    zero_columns(&mut s.color_hidden, w, n);
    if keep_directions && n < w {
        // Padding contributes nothing to gradients.
        for row in s.direction_encoded.chunks_exact_mut(w) {
            row[n..].fill(0.0);
        }
    }
    dense::<S>(
        &s.hidden2,
        &d.wc1_hidden,
        &mut s.color_hidden,
        c.hidden,
        c.color_hidden,
        w,
        true,
    );
    fill_columns(&mut s.color, w, &d.bc2, 0..w);
    dense_narrow(&s.color_hidden, &d.wc2, &mut s.color, c.color_hidden, 3, w);
    for v in s.color.iter_mut() {
        *v = math::sigmoid(*v);
    }
}
