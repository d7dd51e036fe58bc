//! The decoders as a burn module, for training and fitting with autodiff (and on GPU backends).
//! Ψ: [PE(p) ‖ z] → FC → FC (shared backbone) → density (softplus) and [h ‖ PE(ω)] → FC → RGB
//! (sigmoid). Φ: backbone → FC → FC → 7 = (score logit, a, b̂).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::{DType, activation};
use glam::{Mat3, Vec3};

use super::params::{DecoderParams, DenseParams, FieldConfig};

/// Ψ and Φ with their shared backbone.
#[derive(Module, Debug)]
pub struct Decoders {
    backbone0: Linear,
    backbone1: Linear,
    density: Linear,
    color0: Linear,
    color1: Linear,
    grasp0: Linear,
    grasp1: Linear,
    grasp2: Linear,
}

/// Density and colour at a batch of samples.
pub struct Radiance {
    /// `[N, 1]`, σ ≥ 0.
    pub sigma: Tensor<2>,
    /// `[N, 3]`, in (0, 1).
    pub rgb: Tensor<2>,
}

/// Grasp predictions at a batch of points.
pub struct GraspPrediction {
    /// `[N, 1]`, in (0, 1).
    pub score: Tensor<2>,
    /// `[N, 3, 3]`, columns (b, a×b, a); always a rotation.
    pub rotation: Tensor<3>,
}

fn linear(p: &DenseParams, device: &Device, dtype: DType) -> Linear {
    Linear {
        weight: Param::from_tensor(Tensor::from_data(
            TensorData::new(p.weight.clone(), [p.inputs, p.outputs]),
            (device, dtype),
        )),
        bias: Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(p.bias.clone(), [p.outputs]),
            (device, dtype),
        ))),
    }
}

fn dense_params(l: &Linear) -> DenseParams {
    let [inputs, outputs] = l.weight.val().dims();
    let read = |t: Tensor<1>| -> Vec<f32> {
        t.cast(DType::F32)
            .into_data()
            .try_into_vec::<f32>()
            .expect("f32 after cast")
    };
    DenseParams {
        inputs,
        outputs,
        weight: read(l.weight.val().reshape([inputs * outputs])),
        bias: l
            .bias
            .as_ref()
            .map_or_else(|| vec![0.0; outputs], |b| read(b.val())),
    }
}

impl Decoders {
    /// Build from plain parameters on `device`, in f32.
    pub fn new(params: &DecoderParams, device: &Device) -> Self {
        Self::with_dtype(params, device, DType::F32)
    }

    /// Build in a given float precision (f64 for finite-difference checks).
    pub fn with_dtype(params: &DecoderParams, device: &Device, dtype: DType) -> Self {
        let l = |p| linear(p, device, dtype);
        Decoders {
            backbone0: l(&params.backbone[0]),
            backbone1: l(&params.backbone[1]),
            density: l(&params.density),
            color0: l(&params.color[0]),
            color1: l(&params.color[1]),
            grasp0: l(&params.grasp[0]),
            grasp1: l(&params.grasp[1]),
            grasp2: l(&params.grasp[2]),
        }
    }

    /// Back to plain parameters (after training).
    pub fn to_params(&self, config: FieldConfig) -> DecoderParams {
        DecoderParams {
            config,
            backbone: [dense_params(&self.backbone0), dense_params(&self.backbone1)],
            density: dense_params(&self.density),
            color: [dense_params(&self.color0), dense_params(&self.color1)],
            grasp: [
                dense_params(&self.grasp0),
                dense_params(&self.grasp1),
                dense_params(&self.grasp2),
            ],
        }
    }

    /// Gradients of every parameter from a backward pass, laid out like [`DecoderParams`]
    /// (zero where a parameter took no part).
    pub fn param_grads(
        &self,
        grads: &burn::tensor::Gradients,
        config: FieldConfig,
    ) -> DecoderParams {
        let grad = |l: &Linear| -> DenseParams {
            let [inputs, outputs] = l.weight.val().dims();
            let read = |t: Option<Tensor<1>>, n: usize| -> Vec<f32> {
                t.map_or_else(
                    || vec![0.0; n],
                    |t| {
                        t.cast(DType::F32)
                            .into_data()
                            .try_into_vec::<f32>()
                            .expect("f32 after cast")
                    },
                )
            };
            DenseParams {
                inputs,
                outputs,
                weight: read(
                    l.weight
                        .val()
                        .grad(grads)
                        .map(|g| g.reshape([inputs * outputs])),
                    inputs * outputs,
                ),
                bias: read(l.bias.as_ref().and_then(|b| b.val().grad(grads)), outputs),
            }
        };
        DecoderParams {
            config,
            backbone: [grad(&self.backbone0), grad(&self.backbone1)],
            density: grad(&self.density),
            color: [grad(&self.color0), grad(&self.color1)],
            grasp: [grad(&self.grasp0), grad(&self.grasp1), grad(&self.grasp2)],
        }
    }

    /// The shared backbone: `[N, P]` encoded positions and `[N, D]` latents to `[N, H]`.
    pub fn backbone(&self, encoded_position: Tensor<2>, latent: Tensor<2>) -> Tensor<2> {
        let x = Tensor::cat(vec![encoded_position, latent], 1);
        let h = activation::relu(self.backbone0.forward(x));
        activation::relu(self.backbone1.forward(h))
    }

    /// Ψ's heads on backbone features and `[N, Dd]` encoded directions.
    pub fn radiance(&self, hidden: Tensor<2>, encoded_direction: Tensor<2>) -> Radiance {
        let sigma = activation::softplus(self.density.forward(hidden.clone()), 1.0);
        let c = Tensor::cat(vec![hidden, encoded_direction], 1);
        let c = activation::relu(self.color0.forward(c));
        Radiance {
            sigma,
            rgb: activation::sigmoid(self.color1.forward(c)),
        }
    }

    /// Φ's head on backbone features.
    pub fn grasp(&self, hidden: Tensor<2>) -> GraspPrediction {
        let g = activation::relu(self.grasp0.forward(hidden));
        let g = activation::relu(self.grasp1.forward(g));
        let out = self.grasp2.forward(g);
        GraspPrediction {
            score: activation::sigmoid(out.clone().slice_dim(1, 0..1)),
            rotation: rotation_from_vectors(out.clone().slice_dim(1, 1..4), out.slice_dim(1, 4..7)),
        }
    }
}

/// Below this length a vector counts as zero when building a grasp rotation.
const DEGENERATE: f32 = 1e-6;

fn normalize(v: Tensor<2>) -> Tensor<2> {
    let norm = v
        .clone()
        .square()
        .sum_dim(1)
        .sqrt()
        .clamp_min(DEGENERATE as f64);
    v / norm
}

/// The paper's rotation from the approach vector `a` and the raw left vector `b̂` (`[N, 3]`
/// each): `R = [b, a×b, a]` with `b = (a×b̂)×a`, all normalised. Where `b̂ ∥ a` (or `a = 0`),
/// a fixed perpendicular stands in, so the result is always in SO(3).
pub fn rotation_from_vectors(a: Tensor<2>, b_hat: Tensor<2>) -> Tensor<3> {
    let n = a.dims()[0];
    let device = a.device();
    let dtype = a.dtype();
    let axis = |v: [f32; 3]| {
        Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, 3]), (&device, dtype)).expand([n, 3])
    };
    let length = |v: &Tensor<2>| v.clone().square().sum_dim(1).sqrt();
    // A zero approach vector becomes +z.
    let a = {
        let tiny = length(&a).lower_elem(DEGENERATE).expand([n, 3]);
        normalize(a.mask_where(tiny, axis([0.0, 0.0, 1.0])))
    };
    // b̂ parallel to a: use x, or y when a is close to x.
    let fallback = {
        let ax = a
            .clone()
            .slice_dim(1, 0..1)
            .abs()
            .greater_elem(0.9)
            .expand([n, 3]);
        axis([1.0, 0.0, 0.0]).mask_where(ax, axis([0.0, 1.0, 0.0]))
    };
    let side = a.clone().cross(b_hat, 1);
    let parallel = length(&side).lower_elem(DEGENERATE).expand([n, 3]);
    let side = side.mask_where(parallel, a.clone().cross(fallback, 1));
    let b = normalize(side.cross(a.clone(), 1));
    let y = a.clone().cross(b.clone(), 1);
    // Columns (b, a×b, a): stack along the last axis.
    Tensor::stack::<3>(vec![b, y, a], 2)
}

/// The same rotation for one grasp, in plain Rust (the CPU path and tests).
pub fn grasp_rotation(a: Vec3, b_hat: Vec3) -> Mat3 {
    let a = if a.length() < DEGENERATE {
        Vec3::Z
    } else {
        a.normalize()
    };
    let mut side = a.cross(b_hat);
    if side.length() < DEGENERATE {
        let fallback = if a.x.abs() > 0.9 { Vec3::Y } else { Vec3::X };
        side = a.cross(fallback);
    }
    let b = side.cross(a).normalize();
    Mat3::from_cols(b, a.cross(b), a)
}

#[cfg(test)]
mod tests;
