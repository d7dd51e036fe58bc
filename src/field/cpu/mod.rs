//! The radiance decoder's inference path on the CPU: encoding, both backbone layers and both
//! heads fused over blocks of samples that stay in cache, vectorised for AVX-512, AVX2 or
//! plain Rust (picked at run time). Work that does not change along a ray is hoisted out:
//! the latent's share of layer 1 is computed once per object and the direction encoding's
//! share of the colour layer once per ray and object.
//!
//! The burn module in [`super::decoder`] is the reference; tests hold the two equal.

pub(crate) mod dense;
pub(crate) mod math;
pub(crate) mod simd;

use glam::Vec3;

use super::encoding::{encode, encoded_len, sin_index};
use super::params::{DecoderParams, FieldConfig};
use super::{FieldQuery, RadianceField};
use crate::error::Result;
use crate::scene::Scene;
use dense::{BLOCK_MULTIPLE, dense, dense_narrow};
use simd::Simd;

/// Samples per block: activations of one block (≈190 KB) stay in the L2 cache.
const BLOCK: usize = 4 * BLOCK_MULTIPLE;
const _: () = assert!(BLOCK.is_multiple_of(BLOCK_MULTIPLE));

/// Which instruction set the kernel runs with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Portable,
}

impl Isa {
    /// The best one this CPU supports.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU can run `self`.
    pub fn is_supported(self) -> bool {
        match self {
            Isa::Portable => true,
            Isa::Avx2 => matches!(Isa::detect(), Isa::Avx2 | Isa::Avx512),
            Isa::Avx512 => Isa::detect() == Isa::Avx512,
        }
    }
}

/// The radiance decoder's weights, split and laid out for the kernel.
#[derive(Clone, Debug)]
pub struct CpuDecoder {
    config: FieldConfig,
    isa: Isa,
    /// Layer 1, position rows (P × H) and latent rows (D × H), and its bias.
    w1_position: Vec<f32>,
    w1_latent: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: Vec<f32>,
    w_density: Vec<f32>,
    b_density: f32,
    /// Colour layer 1, hidden rows (H × C) and direction-encoding rows (Dd × C), and its bias.
    wc1_hidden: Vec<f32>,
    wc1_direction: Vec<f32>,
    bc1: Vec<f32>,
    wc2: Vec<f32>,
    bc2: [f32; 3],
}

impl CpuDecoder {
    /// Pack `params` for the best instruction set of this CPU.
    pub fn new(params: &DecoderParams) -> Self {
        Self::with_isa(params, Isa::detect())
    }

    /// Pack `params` for a given instruction set (tests compare them). Falls back to
    /// `Portable` if the CPU lacks `isa`.
    pub fn with_isa(params: &DecoderParams, isa: Isa) -> Self {
        let c = params.config;
        let p = c.position_features();
        let h = c.hidden;
        let [l1, l2] = &params.backbone;
        let [c1, c2] = &params.color;
        CpuDecoder {
            config: c,
            isa: if isa.is_supported() {
                isa
            } else {
                Isa::Portable
            },
            w1_position: l1.weight_rows(0..p).to_vec(),
            w1_latent: l1.weight_rows(p..p + c.latent_dim).to_vec(),
            b1: l1.bias.clone(),
            w2: l2.weight.clone(),
            b2: l2.bias.clone(),
            w_density: params.density.weight.clone(),
            b_density: params.density.bias[0],
            wc1_hidden: c1.weight_rows(0..h).to_vec(),
            wc1_direction: c1.weight_rows(h..h + c.direction_features()).to_vec(),
            bc1: c1.bias.clone(),
            wc2: c2.weight.clone(),
            bc2: [c2.bias[0], c2.bias[1], c2.bias[2]],
        }
    }

    pub fn config(&self) -> &FieldConfig {
        &self.config
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Layer 1's pre-activation share that depends only on the latent: `b1 + z · W1_latent`.
    fn latent_bias(&self, latent: &[f32]) -> Vec<f32> {
        affine(&self.b1, latent, &self.w1_latent)
    }

    /// Colour layer 1's share that depends only on the view direction.
    fn direction_bias(&self, direction: Vec3, scratch: &mut [f32]) -> Vec<f32> {
        encode(direction, self.config.direction_frequencies, scratch);
        affine(&self.bc1, scratch, &self.wc1_direction)
    }

    /// Bind to one latent per volume (volume index = position in `latents`).
    pub fn bind<'a>(&'a self, latents: &[&[f32]]) -> CpuRadianceField<'a> {
        CpuRadianceField {
            decoder: self,
            latent_bias: latents.iter().map(|z| self.latent_bias(z)).collect(),
        }
    }

    /// Bind to the latents of a scene's objects, checking their length.
    pub fn for_scene<'a>(&'a self, scene: &Scene) -> Result<CpuRadianceField<'a>> {
        scene.check_latent_dim(self.config.latent_dim)?;
        let latents: Vec<&[f32]> = scene.objects.iter().map(|o| o.latent.as_slice()).collect();
        Ok(self.bind(&latents))
    }
}

/// `bias + x · w` for a row-major `x.len() × bias.len()` matrix `w`.
fn affine(bias: &[f32], x: &[f32], w: &[f32]) -> Vec<f32> {
    let n = bias.len();
    let mut out = bias.to_vec();
    for (k, &xk) in x.iter().enumerate() {
        for (o, &wk) in out.iter_mut().zip(&w[k * n..(k + 1) * n]) {
            *o += xk * wk;
        }
    }
    out
}

/// The decoder bound to the latents of one scene's objects.
pub struct CpuRadianceField<'a> {
    decoder: &'a CpuDecoder,
    latent_bias: Vec<Vec<f32>>,
}

/// Per-block working memory, feature-major (`features × BLOCK`).
struct Scratch {
    position: Vec<f32>,
    encoded: Vec<f32>,
    hidden1: Vec<f32>,
    hidden2: Vec<f32>,
    color_hidden: Vec<f32>,
    heads: Vec<f32>,
    direction_encoding: Vec<f32>,
}

impl Scratch {
    fn new(c: &FieldConfig) -> Self {
        Scratch {
            position: vec![0.0; 3 * BLOCK],
            encoded: vec![0.0; c.position_features() * BLOCK],
            hidden1: vec![0.0; c.hidden * BLOCK],
            hidden2: vec![0.0; c.hidden * BLOCK],
            color_hidden: vec![0.0; c.color_hidden * BLOCK],
            heads: vec![0.0; 4 * BLOCK],
            direction_encoding: vec![0.0; encoded_len(c.direction_frequencies)],
        }
    }
}

/// Fill columns `cols` of a feature-major block with `values` (one per feature row).
#[inline(always)]
fn fill_columns(block: &mut [f32], values: &[f32], cols: std::ops::Range<usize>) {
    for (n, &v) in values.iter().enumerate() {
        block[n * BLOCK + cols.start..n * BLOCK + cols.end].fill(v);
    }
}

/// Maximal runs `[start, end)` of consecutive samples in `0..n` for which `same(first, i)` holds.
fn runs(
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

impl CpuRadianceField<'_> {
    /// All blocks of a query with one instruction set; inlined into each dispatch target.
    #[inline(always)]
    fn query_blocks<S: Simd>(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        let mut scratch = Scratch::new(&self.decoder.config);
        for start in (0..q.len()).step_by(BLOCK) {
            let n = BLOCK.min(q.len() - start);
            self.block::<S>(q, start, n, &mut scratch, sigma, rgb);
        }
    }

    #[inline(always)]
    fn block<S: Simd>(
        &self,
        q: &FieldQuery,
        start: usize,
        n: usize,
        s: &mut Scratch,
        sigma: &mut [f32],
        rgb: &mut [[f32; 3]],
    ) {
        let d = self.decoder;
        let c = &d.config;
        let (p_dim, h_dim, c_dim) = (c.position_features(), c.hidden, c.color_hidden);
        let volume = &q.volume[start..start + n];
        let direction = &q.direction[start..start + n];

        // Positions, feature-major; the padding past `n` is zero.
        for axis in 0..3 {
            let row = &mut s.position[axis * BLOCK..(axis + 1) * BLOCK];
            for (i, x) in row.iter_mut().enumerate() {
                *x = if i < n {
                    q.position[start + i][axis]
                } else {
                    0.0
                };
            }
        }
        encode_block(&s.position, c.position_frequencies, &mut s.encoded);

        // Layer 1: the latent's share as the starting value, then the encoded position.
        for (a, b) in runs(n, |a, b| volume[a] == volume[b]) {
            fill_columns(&mut s.hidden1, &self.latent_bias[volume[a] as usize], a..b);
        }
        dense::<S>(
            &s.encoded,
            &d.w1_position,
            &mut s.hidden1,
            p_dim,
            h_dim,
            BLOCK,
            true,
        );
        fill_columns(&mut s.hidden2, &d.b2, 0..BLOCK);
        dense::<S>(&s.hidden1, &d.w2, &mut s.hidden2, h_dim, h_dim, BLOCK, true);

        // Density head.
        let (density, color) = s.heads.split_at_mut(BLOCK);
        density.fill(d.b_density);
        dense_narrow(&s.hidden2, &d.w_density, density, h_dim, 1, BLOCK);
        for v in density.iter_mut() {
            *v = math::softplus(*v);
        }

        // Colour head: the direction's share as the starting value, once per (volume, direction).
        for (a, b) in runs(n, |a, b| {
            volume[a] == volume[b] && direction[a] == direction[b]
        }) {
            let bias = d.direction_bias(direction[a], &mut s.direction_encoding);
            fill_columns(&mut s.color_hidden, &bias, a..b);
        }
        dense::<S>(
            &s.hidden2,
            &d.wc1_hidden,
            &mut s.color_hidden,
            h_dim,
            c_dim,
            BLOCK,
            true,
        );
        fill_columns(color, &d.bc2, 0..BLOCK);
        dense_narrow(&s.color_hidden, &d.wc2, color, c_dim, 3, BLOCK);
        for v in color.iter_mut() {
            *v = math::sigmoid(*v);
        }

        sigma[start..start + n].copy_from_slice(&density[..n]);
        for (i, out) in rgb[start..start + n].iter_mut().enumerate() {
            *out = [color[i], color[BLOCK + i], color[2 * BLOCK + i]];
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn query_avx512(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        self.query_blocks::<simd::Avx512>(q, sigma, rgb)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn query_avx2(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        self.query_blocks::<simd::Avx2>(q, sigma, rgb)
    }
}

/// Positional encoding of a feature-major block of positions (3 × BLOCK) into
/// `encoded` ((3 + 6L) × BLOCK), same layout as [`encode`].
#[inline(always)]
fn encode_block(position: &[f32], frequencies: usize, encoded: &mut [f32]) {
    encoded[..3 * BLOCK].copy_from_slice(&position[..3 * BLOCK]);
    for axis in 0..3 {
        let x = &position[axis * BLOCK..(axis + 1) * BLOCK];
        for l in 0..frequencies {
            let scale = (1u32 << l) as f32;
            let sin_row = sin_index(frequencies, axis, l);
            let cos_row = sin_row + 3 * frequencies;
            let (head, tail) = encoded.split_at_mut(cos_row * BLOCK);
            let sin = &mut head[sin_row * BLOCK..(sin_row + 1) * BLOCK];
            let cos = &mut tail[..BLOCK];
            for i in 0..BLOCK {
                let (sv, cv) = math::sin_cos_pi(x[i] * scale);
                sin[i] = sv;
                cos[i] = cv;
            }
        }
    }
}

impl RadianceField for CpuRadianceField<'_> {
    fn query(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        assert!(sigma.len() >= q.len() && rgb.len() >= q.len());
        match self.decoder.isa {
            // SAFETY: `isa` is only ever set to an instruction set the CPU supports.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { self.query_avx512(q, sigma, rgb) },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.query_avx2(q, sigma, rgb) },
            _ => self.query_blocks::<simd::Portable>(q, sigma, rgb),
        }
    }
}
