//! Neural fields: the positional encoding, the radiance decoder Ψ and the grasp decoder Φ that
//! share their first two layers, their parameters and weights file, and the interface the
//! renderer queries.
//!
//! The parameters live once, as plain arrays ([`DecoderParams`]). The burn module
//! ([`decoder::Decoders`]) is built from them for training and fitting with autodiff; the CPU
//! inference kernel ([`cpu::CpuDecoder`]) packs them for rendering. Tests hold the two equal.

pub mod cpu;
pub mod decoder;
pub mod encoding;
pub mod params;
pub mod solid;
pub mod weights;

pub use params::{DecoderParams, DenseParams, FieldConfig};

use glam::Vec3;

/// The samples a field is asked about: for each sample the volume (object) it belongs to and
/// its position and unit view direction in that object's frame. Consecutive samples of one ray
/// in one volume share their direction, which the CPU kernel exploits.
#[derive(Clone, Copy, Debug)]
pub struct FieldQuery<'a> {
    /// Volume (object) index of each sample, which picks its latent.
    pub volume: &'a [u32],
    /// Each sample's position in its object frame, metres.
    pub position: &'a [Vec3],
    /// Each sample's unit view direction in its object frame.
    pub direction: &'a [Vec3],
}

impl FieldQuery<'_> {
    /// The number of samples.
    pub fn len(&self) -> usize {
        self.volume.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.volume.is_empty()
    }
}

/// A radiance field bound to the objects of one scene: density σ ≥ 0 and colour in [0, 1]³
/// at each queried sample.
pub trait RadianceField: Sync {
    /// Density σ (1/m) and colour (RGB in [0, 1]) of every queried sample, into `sigma` and `rgb`
    /// (as long as the query).
    fn query(&self, query: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]);

    /// Density only (collision queries, voxels, meshes); fields with a separate colour head
    /// skip it. `query.direction` is ignored and may be empty.
    fn density(&self, query: &FieldQuery, sigma: &mut [f32]) {
        let mut rgb = vec![[0.0; 3]; query.len()];
        self.query(query, sigma, &mut rgb);
    }
}
