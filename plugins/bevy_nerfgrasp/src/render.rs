//! Neural renders for cameras: an entity with `NeuralCamera` gets a `NeuralFrame` (colour,
//! depth and opacity of every neural object, over white), rendered again whenever the camera
//! or any object moves or changes. This is the CPU path: the core renderer, run on the
//! `AsyncComputeTaskPool`.

use bevy::prelude::*;
use nerfgrasp::camera::Intrinsics;
use nerfgrasp::render::RenderedImage;

/// A camera whose view of the neural objects is rendered. Its pose is its `Transform`
/// (looking down its −Z, as Bevy's cameras do).
#[derive(Component, Clone, Copy, Debug)]
#[require(Transform)]
pub struct NeuralCamera {
    pub intrinsics: Intrinsics,
    pub samples_per_ray: usize,
}

impl NeuralCamera {
    /// A square camera of `size` pixels and the datasets' horizontal field of view.
    pub fn square(size: u32) -> nerfgrasp::Result<Self> {
        Ok(NeuralCamera {
            intrinsics: Intrinsics::from_fov_x(size, size, 0.6911)?,
            samples_per_ray: 64,
        })
    }
}

/// The latest render of a `NeuralCamera`.
#[derive(Component, Clone, Debug)]
pub struct NeuralFrame(pub RenderedImage);
