//! Learning: pre-training the decoders and a latent table on a category (the auto-decoder),
//! and one-shot fitting of latents (and optionally the decoders) to images by inverse volume
//! rendering. The CPU training kernel does the work; [`autodiff`] is the burn reference path.

pub mod autodiff;
pub mod data;
pub mod fit;
pub mod grasp_head;
pub mod model;
pub mod optim;
pub mod pretrain;
pub mod region;

pub use autodiff::{LatentCodes, LatentFit, compiled_devices, device, rmsprop};
