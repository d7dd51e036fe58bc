//! Learning on burn tensors with autodiff: the reference path for training and fitting, and
//! the one that runs on GPU burn backends. The CPU training kernel (`field::cpu::backward`) is
//! checked against it.

use burn::module::{Module, Param};
use burn::optim::{GradientsParams, ModuleOptimizer, RmsPropConfig};
use burn::prelude::*;

use crate::error::{Error, Result};
use crate::field::decoder::Decoders;
use crate::render::tensor::{SampledRays, render};

/// The burn device for training and fitting, by name: `cpu` (burn's `flex` backend, always
/// built), and `wgpu`, `vulkan` or `cuda` when the crate is built with that feature.
pub fn device(name: &str) -> Result<Device> {
    match name {
        "cpu" | "flex" => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "wgpu")]
        "vulkan" => Ok(Device::vulkan(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(0)),
        other => Err(Error::invalid(
            "device",
            format!(
                "unknown or not compiled in: {other:?} (this build has: {})",
                compiled_devices().join(", ")
            ),
        )),
    }
}

/// Device names this build accepts.
pub fn compiled_devices() -> Vec<&'static str> {
    let mut names = vec!["cpu"];
    if cfg!(feature = "wgpu") {
        names.extend(["wgpu", "vulkan"]);
    }
    if cfg!(feature = "cuda") {
        names.push("cuda");
    }
    names
}

/// One latent code per object, `[M, D]`, as a trainable parameter.
#[derive(Module, Debug)]
pub struct LatentCodes {
    /// The codes, `[M, D]`.
    pub codes: Param<Tensor<2>>,
}

impl LatentCodes {
    /// Codes from row-major values on `device` (use an autodiff device to train them).
    pub fn new(values: Vec<f32>, count: usize, dim: usize, device: &Device) -> Self {
        LatentCodes {
            codes: Param::from_tensor(Tensor::from_data(
                TensorData::new(values, [count, dim]),
                device,
            )),
        }
    }

    /// The codes as row-major values.
    pub fn values(&self) -> Vec<f32> {
        self.codes
            .val()
            .into_data()
            .try_into_vec::<f32>()
            .expect("latent codes are f32")
    }
}

/// RMSprop as PyTorch defines it (no momentum, ε = 1e-8), the paper's optimiser.
pub fn rmsprop() -> ModuleOptimizer {
    RmsPropConfig::new()
        .with_momentum(0.0)
        .with_epsilon(1e-8)
        .init()
}

/// Fits latents to images with the decoders frozen (the paper's test-time optimisation).
pub struct LatentFit {
    decoders: Decoders,
    latents: LatentCodes,
    optimizer: ModuleOptimizer,
    learning_rate: f64,
    background: [f32; 3],
}

impl LatentFit {
    /// `decoders` should live on a plain device (they stay frozen); `latents` on its autodiff
    /// counterpart.
    pub fn new(
        decoders: Decoders,
        latents: LatentCodes,
        learning_rate: f64,
        background: [f32; 3],
    ) -> Self {
        LatentFit {
            decoders,
            latents,
            optimizer: rmsprop(),
            learning_rate,
            background,
        }
    }

    /// One RMSprop step on the MSE between rendered and target colours (`[R, 3]` row-major,
    /// one per sampled ray). Returns the loss before the step.
    pub fn step(&mut self, sampled: &SampledRays, target: &[f32]) -> f32 {
        let device = self.latents.codes.val().device();
        let target = Tensor::<2>::from_data(
            TensorData::new(target.to_vec(), [sampled.num_rays(), 3]),
            &device,
        );
        let rendered = render(
            &self.decoders,
            self.latents.codes.val(),
            sampled,
            self.background,
        );
        let loss = (rendered.rgb - target).square().mean();
        let value = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &self.latents);
        let latents = std::mem::replace(
            &mut self.latents,
            LatentCodes::new(vec![0.0], 1, 1, &device),
        );
        self.latents = self.optimizer.step(self.learning_rate, latents, grads);
        value
    }

    /// The latents as fitted so far.
    pub fn latents(&self) -> &LatentCodes {
        &self.latents
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_names() {
        assert!(device("cpu").is_ok());
        let err = device("tpu").unwrap_err().to_string();
        assert!(err.contains("tpu") && err.contains("cpu"), "{err}");
    }
}
