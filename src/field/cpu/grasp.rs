//! The grasp decoder Φ on the CPU: the shared backbone, then FC → FC → 7 = (score logit, a, b̂),
//! forward for grasp proposals and backward for the paper's grasp losses
//! `L_gscore = λ·relu(S − Ŝ)² + relu(Ŝ − S)²` and `L_grot = Ŝ·MSE(R, R̂)` (the mean squared
//! error over the nine entries), both averaged over labels.

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::backward::{BackScratch, Gradients, Wanted, backbone_backward, backbone_block};
use super::block::{BlockShape, Scratch, fill_columns};
use super::dense::{dense, dense_narrow, outer, outer_narrow, row_sums, transpose_block};
use super::simd::Simd;
use super::{CpuDecoder, SimdTask, dispatch, math};
use crate::field::decoder::grasp_rotation;

/// Grasp labels at object-frame positions, with the index of their object's latent.
#[derive(Clone, Copy, Debug)]
pub struct GraspLabels<'a> {
    /// Index of each label's object, which picks its latent.
    pub volume: &'a [u32],
    /// Each label's grasp position in its object frame, metres.
    pub position: &'a [Vec3],
    /// Each label's score: the fraction of physics trials that held, 0 to 1.
    pub score: &'a [f32],
    /// Each label's grasp rotation in its object frame.
    pub rotation: &'a [Mat3],
}

/// Weights of the grasp loss: `lambda` on over-prediction of the score, `rotation` on
/// `L_grot` (1 is the paper's loss).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspWeights {
    /// Weight of over-prediction in the score loss (the paper's λ ≪ 1; under-prediction weighs 1).
    pub lambda: f32,
    /// Weight of the rotation loss (the paper: 1).
    pub rotation: f32,
}

/// The parts of the grasp loss (means over labels, unweighted by `GraspWeights::rotation`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GraspLoss {
    /// The score loss, over-prediction weighted by `lambda`.
    pub score: f64,
    /// The rotation loss: mean squared error of the rotation matrices' entries, weighted by the
    /// label's score.
    pub rotation: f64,
}

/// Grasp-head working memory of one block.
struct GraspScratch {
    r1: Vec<f32>,
    r2: Vec<f32>,
    out: Vec<f32>,
    d_out: Vec<f32>,
    d_r2: Vec<f32>,
    d_r1: Vec<f32>,
}

impl GraspScratch {
    fn new(g: usize, w: usize) -> Self {
        GraspScratch {
            r1: vec![0.0; g * w],
            r2: vec![0.0; g * w],
            out: vec![0.0; 7 * w],
            d_out: vec![0.0; 7 * w],
            d_r2: vec![0.0; g * w],
            d_r1: vec![0.0; g * w],
        }
    }
}

/// The grasp head on a block whose backbone has run.
#[inline(always)]
fn head_forward<S: Simd>(d: &CpuDecoder, s: &Scratch, g: &mut GraspScratch) {
    let (h, gh, w) = (d.config.hidden, d.config.grasp_hidden, s.width);
    fill_columns(&mut g.r1, w, &d.bg[0], 0..w);
    dense::<S>(&s.hidden2, &d.wg[0], &mut g.r1, h, gh, w, true);
    fill_columns(&mut g.r2, w, &d.bg[1], 0..w);
    dense::<S>(&g.r1, &d.wg[1], &mut g.r2, gh, gh, w, true);
    fill_columns(&mut g.out, w, &d.bg[2], 0..w);
    dense_narrow(&g.r2, &d.wg[2], &mut g.out, gh, 7, w);
}

fn column(out: &[f32], w: usize, i: usize) -> [f32; 7] {
    std::array::from_fn(|k| out[k * w + i])
}

/// Vector–Jacobian product of `R = [b, a×b, a]` (from `grasp_rotation`) with respect to the raw
/// outputs `a` and `b̂`, given `∂L/∂R`. Zero where `b̂ ∥ a` (the fallback there is constant).
pub(crate) fn rotation_vjp(a_raw: Vec3, b_hat: Vec3, d_r: Mat3) -> (Vec3, Vec3) {
    let na = a_raw.length();
    if na < 1e-6 {
        return (Vec3::ZERO, Vec3::ZERO);
    }
    let a = a_raw / na;
    let c = a.cross(b_hat);
    if c.length() < 1e-6 {
        return (Vec3::ZERO, Vec3::ZERO);
    }
    let b_raw = c.cross(a);
    let nb = b_raw.length();
    let b = b_raw / nb;
    let (gb_direct, gy, ga_direct) = (d_r.x_axis, d_r.y_axis, d_r.z_axis);
    // y = a × b: ∂/∂a = b × gy, ∂/∂b = gy × a.
    let mut ga = ga_direct + b.cross(gy);
    let gb = gb_direct + gy.cross(a);
    // b = b_raw / |b_raw|.
    let g_braw = (gb - b * b.dot(gb)) / nb;
    // b_raw = c × a.
    let gc = a.cross(g_braw);
    ga += g_braw.cross(c);
    // c = a × b̂.
    ga += b_hat.cross(gc);
    let g_bhat = gc.cross(a);
    // a = a_raw / |a_raw|.
    let g_araw = (ga - a * a.dot(ga)) / na;
    (g_araw, g_bhat)
}

struct GraspTask<'a> {
    decoder: &'a CpuDecoder,
    labels: &'a GraspLabels<'a>,
    range: std::ops::Range<usize>,
    latents: &'a [f32],
    latent_bias: &'a [Vec<f32>],
    weights: GraspWeights,
    scale: f32,
    wanted: Wanted,
}

impl SimdTask for GraspTask<'_> {
    type Output = (Gradients, GraspLoss);
    #[inline(always)]
    fn run<S: Simd>(self) -> (Gradients, GraspLoss) {
        let d = self.decoder;
        let c = &d.config;
        let (h, gh) = (c.hidden, c.grasp_hidden);
        let w = BlockShape::render().width;
        let mut s = Scratch::new(c, w);
        let mut b = BackScratch::new(c, w);
        let mut g = GraspScratch::new(gh, w);
        let mut grads = Gradients::zeros(c, self.latents.len() / c.latent_dim, self.wanted);
        let mut loss = GraspLoss::default();
        let l = self.labels;
        let mut start = self.range.start;
        while start < self.range.end {
            let n = w.min(self.range.end - start);
            backbone_block::<S>(d, self.latent_bias, l.volume, l.position, start, n, &mut s);
            head_forward::<S>(d, &s, &mut g);
            // Per-label losses and ∂L/∂outputs.
            g.d_out.fill(0.0);
            for i in 0..n {
                let o = column(&g.out, w, i);
                let (target_s, target_r) = (l.score[start + i], l.rotation[start + i]);
                let score = math::sigmoid(o[0]);
                let over = (score - target_s).max(0.0);
                let under = (target_s - score).max(0.0);
                let lambda = self.weights.lambda;
                loss.score += (lambda * over * over + under * under) as f64;
                let d_score = 2.0 * lambda * over - 2.0 * under;
                g.d_out[i] = self.scale * d_score * score * (1.0 - score);
                let (a_raw, b_hat) = (Vec3::new(o[1], o[2], o[3]), Vec3::new(o[4], o[5], o[6]));
                let r = grasp_rotation(a_raw, b_hat);
                // The paper's "mean squared error between the rotations": a mean over the nine
                // entries, weighted by the label's score.
                let diff = r - target_r;
                let mse: f32 = diff.to_cols_array().iter().map(|x| x * x).sum::<f32>() / 9.0;
                loss.rotation += (target_s * mse) as f64;
                let weight = self.weights.rotation * target_s * self.scale;
                let (ga, gb) = rotation_vjp(a_raw, b_hat, diff * (2.0 * weight / 9.0));
                for k in 0..3 {
                    g.d_out[(1 + k) * w + i] = ga[k];
                    g.d_out[(4 + k) * w + i] = gb[k];
                }
            }
            // Back through the head.
            g.d_r2.fill(0.0);
            dense::<S>(&g.d_out, &d.wg_t[2], &mut g.d_r2, 7, gh, w, false);
            for (x, &a) in g.d_r2.iter_mut().zip(&g.r2) {
                if a <= 0.0 {
                    *x = 0.0;
                }
            }
            g.d_r1.fill(0.0);
            dense::<S>(&g.d_r2, &d.wg_t[1], &mut g.d_r1, gh, gh, w, false);
            for (x, &a) in g.d_r1.iter_mut().zip(&g.r1) {
                if a <= 0.0 {
                    *x = 0.0;
                }
            }
            b.d_hidden2.fill(0.0);
            dense::<S>(&g.d_r1, &d.wg_t[0], &mut b.d_hidden2, gh, h, w, false);
            if let Some(dp) = &mut grads.decoder {
                outer_narrow(&g.r2, &g.d_out, &mut dp.grasp[2].weight, gh, 7, w);
                row_sums(&g.d_out, 7, w, &mut dp.grasp[2].bias);
                transpose_block(&g.d_r2, gh, w, &mut b.transposed);
                outer::<S>(&g.r1, &b.transposed, &mut dp.grasp[1].weight, gh, gh, w);
                row_sums(&g.d_r2, gh, w, &mut dp.grasp[1].bias);
                transpose_block(&g.d_r1, gh, w, &mut b.transposed);
                outer::<S>(&s.hidden2, &b.transposed, &mut dp.grasp[0].weight, h, gh, w);
                row_sums(&g.d_r1, gh, w, &mut dp.grasp[0].bias);
            }
            backbone_backward::<S>(
                d,
                &s,
                &mut b,
                &l.volume[start..start + n],
                self.latents,
                &mut grads,
            );
            start += n;
        }
        grads.loss =
            self.scale as f64 * (loss.score + f64::from(self.weights.rotation) * loss.rotation);
        (grads, loss)
    }
}

struct PredictTask<'a> {
    decoder: &'a CpuDecoder,
    volume: &'a [u32],
    position: &'a [Vec3],
    latent_bias: &'a [Vec<f32>],
    range: std::ops::Range<usize>,
}

impl SimdTask for PredictTask<'_> {
    type Output = Vec<(f32, Mat3)>;
    #[inline(always)]
    fn run<S: Simd>(self) -> Vec<(f32, Mat3)> {
        let d = self.decoder;
        let w = BlockShape::render().width;
        let mut s = Scratch::new(&d.config, w);
        let mut g = GraspScratch::new(d.config.grasp_hidden, w);
        let mut out = Vec::with_capacity(self.range.len());
        let mut start = self.range.start;
        while start < self.range.end {
            let n = w.min(self.range.end - start);
            backbone_block::<S>(
                d,
                self.latent_bias,
                self.volume,
                self.position,
                start,
                n,
                &mut s,
            );
            head_forward::<S>(d, &s, &mut g);
            for i in 0..n {
                let o = column(&g.out, w, i);
                out.push((
                    math::sigmoid(o[0]),
                    grasp_rotation(Vec3::new(o[1], o[2], o[3]), Vec3::new(o[4], o[5], o[6])),
                ));
            }
            start += n;
        }
        out
    }
}

/// Labels per parallel work item.
const CHUNK: usize = 128;

impl CpuDecoder {
    /// The grasp losses over `labels` (means, weighted by `weights`) and their gradients.
    pub fn grasp_gradients(
        &self,
        labels: &GraspLabels,
        latents: &[f32],
        weights: GraspWeights,
        wanted: Wanted,
    ) -> (Gradients, GraspLoss) {
        let dim = self.config.latent_dim;
        let latent_bias: Vec<Vec<f32>> = latents
            .chunks_exact(dim)
            .map(|z| self.latent_bias(z))
            .collect();
        let n = labels.volume.len();
        let scale = 1.0 / n.max(1) as f32;
        let parts: Vec<(Gradients, GraspLoss)> = (0..n)
            .step_by(CHUNK)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|start| {
                dispatch(
                    self.isa,
                    GraspTask {
                        decoder: self,
                        labels,
                        range: start..(start + CHUNK).min(n),
                        latents,
                        latent_bias: &latent_bias,
                        weights,
                        scale,
                        wanted,
                    },
                )
            })
            .collect();
        let mut total = Gradients::zeros(&self.config, latents.len() / dim, wanted);
        let mut loss = GraspLoss::default();
        for (g, l) in &parts {
            total.add_assign(g);
            loss.score += l.score;
            loss.rotation += l.rotation;
        }
        loss.score /= n.max(1) as f64;
        loss.rotation /= n.max(1) as f64;
        (total, loss)
    }

    /// Predicted (score, rotation) at object-frame points, each with its volume's latent.
    pub fn grasp_predict(
        &self,
        volume: &[u32],
        position: &[Vec3],
        latents: &[f32],
    ) -> Vec<(f32, Mat3)> {
        let dim = self.config.latent_dim;
        let latent_bias: Vec<Vec<f32>> = latents
            .chunks_exact(dim)
            .map(|z| self.latent_bias(z))
            .collect();
        let n = volume.len();
        (0..n)
            .step_by(CHUNK)
            .collect::<Vec<_>>()
            .into_par_iter()
            .flat_map_iter(|start| {
                dispatch(
                    self.isa,
                    PredictTask {
                        decoder: self,
                        volume,
                        position,
                        latent_bias: &latent_bias,
                        range: start..(start + CHUNK).min(n),
                    },
                )
            })
            .collect()
    }
}
