//! The decoders on the CPU, for rendering and for training: encoding, both backbone layers and
//! the heads fused over blocks of samples that stay in cache, vectorised for AVX-512, AVX2 or
//! plain Rust (picked at run time), with a hand-written backward pass. Work that does not
//! change along a ray is hoisted out: the latent's share of layer 1 is computed once per object
//! and the direction encoding's share of the colour layer once per ray and object.
//!
//! The burn module in [`super::decoder`] is the reference; tests hold the two equal, and the
//! gradients equal to burn's autodiff and to finite differences.

pub mod backward;
pub(crate) mod block;
pub(crate) mod dense;
pub mod grasp;
pub(crate) mod math;
pub(crate) mod simd;

#[cfg(test)]
mod tests;

use std::sync::atomic::{AtomicU8, Ordering};

use super::params::{DecoderParams, FieldConfig};
use super::{FieldQuery, RadianceField};
use crate::error::{Error, Result};
use crate::scene::Scene;
use block::{BlockShape, Scratch};
use simd::Simd;

/// Which instruction set the kernel runs with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// x86-64 AVX-512F.
    Avx512,
    /// x86-64 AVX2 with FMA.
    Avx2,
    /// Plain Rust, any CPU.
    Portable,
}

/// The widest instruction set kernels may use in this process ([`Isa::limit`]): an [`Isa::rank`],
/// `u8::MAX` for no limit.
static CEILING: AtomicU8 = AtomicU8::new(u8::MAX);

impl Isa {
    /// The instruction set a new kernel runs with: the best this CPU supports, at most the one
    /// [`Isa::limit`] allows.
    pub fn detect() -> Isa {
        let best = Isa::best();
        match CEILING.load(Ordering::Relaxed) {
            ceiling if ceiling < best.rank() => Isa::from_rank(ceiling),
            _ => best,
        }
    }

    /// The best one this CPU supports.
    pub fn best() -> Isa {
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
        self.rank() <= Isa::best().rank()
    }

    /// Kernels made from now on in this process use at most `self`, as on a CPU that lacks
    /// the wider sets (what `--isa` sets, so that one machine can measure another kind's kernel).
    /// Errors when this CPU cannot run `self`.
    pub fn limit(self) -> Result<()> {
        if !self.is_supported() {
            return Err(Error::invalid(
                "isa",
                format!(
                    "this CPU cannot run the {self:?} kernel (its best is {:?})",
                    Isa::best()
                ),
            ));
        }
        CEILING.store(self.rank(), Ordering::Relaxed);
        Ok(())
    }

    /// Narrowest first: Portable 0, Avx2 1, Avx512 2.
    pub fn rank(self) -> u8 {
        match self {
            Isa::Portable => 0,
            Isa::Avx2 => 1,
            Isa::Avx512 => 2,
        }
    }

    fn from_rank(rank: u8) -> Isa {
        match rank {
            0 => Isa::Portable,
            1 => Isa::Avx2,
            _ => Isa::Avx512,
        }
    }
}

/// Work that runs with one instruction set; [`dispatch`] compiles it once per set.
pub(crate) trait SimdTask {
    type Output;
    fn run<S: Simd>(self) -> Self::Output;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn run_avx512<T: SimdTask>(task: T) -> T::Output {
    task.run::<simd::Avx512>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<T: SimdTask>(task: T) -> T::Output {
    task.run::<simd::Avx2>()
}

/// Run `task` with the instruction set `isa`.
pub(crate) fn dispatch<T: SimdTask>(isa: Isa, task: T) -> T::Output {
    match isa {
        // SAFETY: an `Isa` other than `Portable` is only ever held where the CPU supports it.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { run_avx512(task) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { run_avx2(task) },
        _ => task.run::<simd::Portable>(),
    }
}

/// Row-major `rows × cols` matrix transposed.
fn transposed(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = m[r * cols + c];
        }
    }
    t
}

/// The decoders' weights, split and laid out for the kernel. Matrices are stored inputs ×
/// outputs (`…`), plus their transposes for the backward pass (`…_t`).
#[derive(Clone, Debug)]
pub struct CpuDecoder {
    pub(crate) config: FieldConfig,
    pub(crate) isa: Isa,
    /// Layer 1, position rows (P × H) and latent rows (D × H), and its bias.
    pub(crate) w1_position: Vec<f32>,
    pub(crate) w1_latent: Vec<f32>,
    pub(crate) b1: Vec<f32>,
    pub(crate) w2: Vec<f32>,
    pub(crate) w2_t: Vec<f32>,
    pub(crate) b2: Vec<f32>,
    pub(crate) w_density: Vec<f32>,
    pub(crate) b_density: f32,
    /// Colour layer 1, hidden rows (H × C) and direction-encoding rows (Dd × C), and its bias.
    pub(crate) wc1_hidden: Vec<f32>,
    pub(crate) wc1_hidden_t: Vec<f32>,
    pub(crate) wc1_direction: Vec<f32>,
    pub(crate) bc1: Vec<f32>,
    pub(crate) wc2: Vec<f32>,
    pub(crate) wc2_t: Vec<f32>,
    pub(crate) bc2: [f32; 3],
    /// Grasp head: H × G, G × G, G × 7, with transposes.
    pub(crate) wg: [Vec<f32>; 3],
    pub(crate) wg_t: [Vec<f32>; 3],
    pub(crate) bg: [Vec<f32>; 3],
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
        let t = |l: &super::DenseParams| transposed(&l.weight, l.inputs, l.outputs);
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
            w2_t: t(l2),
            b2: l2.bias.clone(),
            w_density: params.density.weight.clone(),
            b_density: params.density.bias[0],
            wc1_hidden: c1.weight_rows(0..h).to_vec(),
            wc1_hidden_t: transposed(c1.weight_rows(0..h), h, c.color_hidden),
            wc1_direction: c1.weight_rows(h..h + c.direction_features()).to_vec(),
            bc1: c1.bias.clone(),
            wc2: c2.weight.clone(),
            wc2_t: t(c2),
            bc2: [c2.bias[0], c2.bias[1], c2.bias[2]],
            wg: params.grasp.clone().map(|l| l.weight),
            wg_t: [
                t(&params.grasp[0]),
                t(&params.grasp[1]),
                t(&params.grasp[2]),
            ],
            bg: params.grasp.clone().map(|l| l.bias),
        }
    }

    /// The field configuration of the weights.
    pub fn config(&self) -> &FieldConfig {
        &self.config
    }

    /// The instruction set the kernel runs with.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Layer 1's pre-activation share that depends only on the latent: `b1 + z · W1_latent`.
    pub(crate) fn latent_bias(&self, latent: &[f32]) -> Vec<f32> {
        block::affine(&self.b1, latent, &self.w1_latent)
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

/// The decoder bound to the latents of one scene's objects.
pub struct CpuRadianceField<'a> {
    pub(crate) decoder: &'a CpuDecoder,
    pub(crate) latent_bias: Vec<Vec<f32>>,
}

/// Rendering queries block by block.
struct QueryTask<'q, 'f> {
    field: &'f CpuRadianceField<'f>,
    query: &'q FieldQuery<'q>,
    sigma: &'q mut [f32],
    /// `None`: density only.
    rgb: Option<&'q mut [[f32; 3]]>,
    /// [`BlockShape::render`]'s working memory.
    scratch: &'q mut Scratch,
}

impl SimdTask for QueryTask<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Simd>(self) {
        let d = self.field.decoder;
        let shape = BlockShape::render();
        let scratch = self.scratch;
        let q = self.query;
        let mut rgb = self.rgb;
        for start in (0..q.len()).step_by(shape.width) {
            let n = shape.width.min(q.len() - start);
            let Some(rgb) = rgb.as_deref_mut() else {
                block::forward_density::<S>(d, &self.field.latent_bias, q, start, n, scratch);
                self.sigma[start..start + n].copy_from_slice(&scratch.density[..n]);
                continue;
            };
            block::forward::<S>(d, &self.field.latent_bias, q, start, n, scratch, false);
            self.sigma[start..start + n].copy_from_slice(&scratch.density[..n]);
            let w = shape.width;
            for (i, out) in rgb[start..start + n].iter_mut().enumerate() {
                *out = [
                    scratch.color[i],
                    scratch.color[w + i],
                    scratch.color[2 * w + i],
                ];
            }
        }
    }
}

impl CpuRadianceField<'_> {
    /// Run the kernel over `query`; without `rgb`, only the density head.
    fn run(&self, query: &FieldQuery, sigma: &mut [f32], rgb: Option<&mut [[f32; 3]]>) {
        assert!(sigma.len() >= query.len());
        assert!(rgb.as_ref().is_none_or(|rgb| rgb.len() >= query.len()));
        let width = BlockShape::render().width;
        Scratch::with_cached(&self.decoder.config, width, |scratch| {
            dispatch(
                self.decoder.isa,
                QueryTask {
                    field: self,
                    query,
                    sigma,
                    rgb,
                    scratch,
                },
            )
        });
    }
}

impl RadianceField for CpuRadianceField<'_> {
    fn query(&self, query: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        self.run(query, sigma, Some(rgb));
    }

    fn density(&self, query: &FieldQuery, sigma: &mut [f32]) {
        self.run(query, sigma, None);
    }
}
