//! Compositional volume rendering on the CPU: ray tracing against every object's volume,
//! raymarching, one field query for all samples in each object's frame, and integration.
//! Rays go in chunks, in parallel, so memory stays bounded for any image size.

pub mod image;
pub mod integrate;
pub mod packed;
pub mod scenery;
pub mod shadow;
pub mod tensor;

use glam::Vec3;
use rayon::prelude::*;

use crate::camera::{Camera, Rays};
use crate::field::{FieldQuery, RadianceField};
use crate::raymarch::{Placement, RaySamples, raymarch};
use crate::raytrace::{PlacedVolume, ray_volume_intersect};
use crate::scene::Scene;
pub use image::RenderedImage;
pub use integrate::{RayColor, integrate};

/// Most samples per ray (the paper's J+1; 64 by default): fitting and training hold every
/// sample of a batch of rays at once, with its gradients.
pub const MAX_SAMPLES_PER_RAY: usize = 1024;

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Samples per ray that hits anything (the paper's J+1).
    pub samples_per_ray: usize,
    /// Rays per parallel work item; bounds memory (a few MB per item at the defaults).
    pub chunk_rays: usize,
    /// Shadows between objects and on a table (none: each object as its field shows it).
    pub shadows: Option<shadow::Shadows>,
    /// Solid boxes beside the objects (a bin's walls), drawn only with `shadows`, in their light.
    pub scenery: Vec<scenery::SolidBox>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            samples_per_ray: 64,
            chunk_rays: 64,
            shadows: None,
            scenery: Vec::new(),
        }
    }
}

/// Sample positions and view directions in the frame of each sample's own volume.
pub fn sample_frames(
    rays: &Rays,
    samples: &RaySamples,
    volumes: &[PlacedVolume],
) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut positions = Vec::with_capacity(samples.t.len());
    let mut directions = Vec::with_capacity(samples.t.len());
    for r in 0..samples.num_rays() {
        let (o, d) = (rays.origins[r], rays.directions[r]);
        for i in samples.ray(r) {
            let to_object = &volumes[samples.volume[i] as usize].world_to_object;
            positions.push(to_object.transform_point(o + samples.t[i] * d));
            directions.push(to_object.transform_vector(d));
        }
    }
    (positions, directions)
}

/// Samples of the rays that hit something, placed in their volumes' frames.
#[derive(Clone, Debug, Default)]
pub struct PlacedSamples {
    /// Indices of the input rays that hit a volume, in order.
    pub rays: Vec<usize>,
    pub samples: RaySamples,
    pub positions: Vec<Vec3>,
    pub directions: Vec<Vec3>,
}

/// Trace, prune and march `rays` against `volumes`, then move every sample into its volume's
/// frame: everything between camera rays and a field query.
pub fn place_samples(
    rays: &Rays,
    volumes: &[PlacedVolume],
    samples_per_ray: usize,
    placement: &mut Placement,
) -> PlacedSamples {
    let hits = ray_volume_intersect(rays, volumes);
    let kept = hits.hit_rays();
    let samples = raymarch(&hits.select_rays(&kept), samples_per_ray, placement);
    let (positions, directions) = sample_frames(&rays.select(&kept), &samples, volumes);
    PlacedSamples {
        rays: kept,
        samples,
        positions,
        directions,
    }
}

/// Render a batch of rays sequentially: trace, prune, march, query, integrate.
pub fn render_rays_serial(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    rays: &Rays,
    background: [f32; 3],
    samples_per_ray: usize,
) -> Vec<RayColor> {
    let mut out = vec![RayColor::background(background); rays.len()];
    if volumes.is_empty() || samples_per_ray == 0 {
        return out;
    }
    let placed = place_samples(rays, volumes, samples_per_ray, &mut Placement::Midpoint);
    if placed.rays.is_empty() {
        return out;
    }
    let (kept, samples) = (&placed.rays, &placed.samples);
    let query = FieldQuery {
        volume: &samples.volume,
        position: &placed.positions,
        direction: &placed.directions,
    };
    let mut sigma = vec![0.0; query.len()];
    let mut rgb = vec![[0.0; 3]; query.len()];
    field.query(&query, &mut sigma, &mut rgb);
    for (k, &ray) in kept.iter().enumerate() {
        let r = samples.ray(k);
        out[ray] = integrate(
            &samples.t[r.clone()],
            &samples.delta[r.clone()],
            &sigma[r.clone()],
            &rgb[r],
            background,
        );
    }
    out
}

/// Render many rays in parallel chunks; `on_chunk` is called with the number of rays finished
/// (for progress bars).
pub fn render_rays(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    rays: &Rays,
    background: [f32; 3],
    options: &RenderOptions,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> Vec<RayColor> {
    let chunk = options.chunk_rays.max(1);
    let mut out = vec![RayColor::default(); rays.len()];
    out.par_chunks_mut(chunk).enumerate().for_each(|(c, slot)| {
        let range = c * chunk..c * chunk + slot.len();
        let part = Rays {
            origins: rays.origins[range.clone()].to_vec(),
            directions: rays.directions[range].to_vec(),
        };
        slot.copy_from_slice(&render_rays_serial(
            volumes,
            field,
            &part,
            background,
            options.samples_per_ray,
        ));
        if let Some(shadows) = &options.shadows {
            let casters = shadow::ShadowCasters {
                volumes,
                field,
                scenery: &options.scenery,
                samples_per_ray: options.samples_per_ray,
            };
            shadow::shade(slot, &part, background, shadows, &casters);
        }
        on_chunk(slot.len());
    });
    out
}

/// Render a camera's full image of a scene through `field`.
pub fn render_image(
    scene: &Scene,
    field: &dyn RadianceField,
    camera: &Camera,
    options: &RenderOptions,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> RenderedImage {
    let volumes = PlacedVolume::of_scene(scene);
    let rays = camera.rays();
    let colors = render_rays(&volumes, field, &rays, scene.background, options, on_chunk);
    RenderedImage::from_rays(camera.intrinsics.width, camera.intrinsics.height, &colors)
}

#[cfg(test)]
mod tests;
