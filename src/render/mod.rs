//! Compositional volume rendering on the CPU: ray tracing against every object's volume,
//! raymarching, one field query for all samples in each object's frame, and integration.
//! Rays go in chunks, in parallel, so memory stays bounded for any image size.

pub mod image;
pub mod integrate;
pub mod occupancy_grid;
pub mod packed;
pub mod rounds;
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
pub use integrate::{RayAccumulator, RayColor, integrate};
pub use occupancy_grid::{OccupancyConfig, OccupancyGrid};
use rounds::Rounds;

/// Most samples per ray (the paper's J+1; 64 by default): fitting and training hold every
/// sample of a batch of rays at once, with its gradients.
pub const MAX_SAMPLES_PER_RAY: usize = 1024;

/// Transmittance below which a sparse render stops a ray: each channel of a pixel moves by at
/// most this, a tenth of one 8-bit step.
pub const DEFAULT_TERMINATION: f32 = 1e-3;

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Samples per ray that hits anything (the paper's J+1).
    pub samples_per_ray: usize,
    /// Rays per parallel work item; bounds memory (about 1 MB of samples per item at the
    /// defaults). 256, not fewer: a sparse render queries the field in rounds, and rounds over
    /// 64 rays were too small batches for the kernel (`bench render`: the sparse frame 0.54× the
    /// dense one at 64 rays, 0.47× at 256, 0.46× at 1024).
    pub chunk_rays: usize,
    /// Shadows between objects and on a table (none: each object as its field shows it).
    pub shadows: Option<shadow::Shadows>,
    /// Solid boxes beside the objects (a bin's walls), drawn only with `shadows`, in their light.
    pub scenery: Vec<scenery::SolidBox>,
    /// A ray stops once its transmittance falls below this (0: never). What it leaves out
    /// changes each channel of a pixel by at most this much.
    pub termination: f32,
    /// Skip samples in the empty cells of an occupancy grid built from the field for each call
    /// that decodes more samples than the grid costs (`None`: every sample). To render many
    /// frames of the same latents, build the grids once and call [`render_rays_skipping`].
    pub occupancy: Option<OccupancyConfig>,
}

impl RenderOptions {
    /// Every sample of every ray: the reference the sparse render is tested against.
    pub fn dense() -> Self {
        RenderOptions {
            termination: 0.0,
            occupancy: None,
            ..RenderOptions::default()
        }
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            samples_per_ray: 64,
            chunk_rays: 256,
            shadows: None,
            scenery: Vec::new(),
            termination: DEFAULT_TERMINATION,
            occupancy: Some(OccupancyConfig::default()),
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
    /// The samples of those rays, row-major (row = kept ray).
    pub samples: RaySamples,
    /// Each sample's position in its volume's object frame, metres.
    pub positions: Vec<Vec3>,
    /// Each sample's unit view direction in its volume's object frame.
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

/// What a render may leave out: samples in the empty cells of one occupancy grid per volume,
/// and the rest of a ray once its transmittance falls below `termination` (0: never).
#[derive(Clone, Copy, Debug, Default)]
pub struct Skipping<'a> {
    /// One occupancy grid per volume, in the volumes' order (`None`: none skipped).
    pub grids: Option<&'a [OccupancyGrid]>,
    /// Transmittance below which the rest of a ray is left out (0: never).
    pub termination: f32,
}

impl Skipping<'_> {
    /// Every sample of every ray: the dense render.
    pub const NONE: Skipping<'static> = Skipping {
        grids: None,
        termination: 0.0,
    };

    fn is_dense(&self) -> bool {
        self.grids.is_none() && self.termination <= 0.0
    }
}

/// Samples each live ray sends to the field per round of a terminating render: enough that an
/// opaque surface ends most rays in one round, few enough that little is decoded past it.
const ROUND_SAMPLES: usize = 16;

/// Render a batch of rays sequentially: trace, prune, march, query, integrate.
pub fn render_rays_serial(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    rays: &Rays,
    background: [f32; 3],
    samples_per_ray: usize,
) -> Vec<RayColor> {
    march_rays(
        volumes,
        field,
        rays,
        background,
        samples_per_ray,
        Skipping::NONE,
    )
}

/// [`render_rays_serial`] leaving out what `skipping` allows. The field is queried in rounds:
/// each live ray sends its next `ROUND_SAMPLES` (16) samples that lie in occupied cells, and a ray
/// ends when its samples run out or its transmittance falls below the termination threshold.
/// With nothing to skip it is one round of every sample, the dense render bit for bit.
pub fn march_rays(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    rays: &Rays,
    background: [f32; 3],
    samples_per_ray: usize,
    skipping: Skipping,
) -> Vec<RayColor> {
    let mut out = vec![RayColor::background(background); rays.len()];
    if volumes.is_empty() || samples_per_ray == 0 {
        return out;
    }
    let placed = place_samples(rays, volumes, samples_per_ray, &mut Placement::Midpoint);
    if placed.rays.is_empty() {
        return out;
    }
    let samples = &placed.samples;
    let mut accumulators = vec![RayAccumulator::default(); placed.rays.len()];
    if skipping.is_dense() {
        let query = FieldQuery {
            volume: &samples.volume,
            position: &placed.positions,
            direction: &placed.directions,
        };
        let mut sigma = vec![0.0; query.len()];
        let mut rgb = vec![[0.0; 3]; query.len()];
        field.query(&query, &mut sigma, &mut rgb);
        for (k, ray) in accumulators.iter_mut().enumerate() {
            for i in samples.ray(k) {
                ray.add(samples.t[i], samples.delta[i], sigma[i], rgb[i]);
            }
        }
    } else {
        march_sparse(field, &placed, &skipping, &mut accumulators);
    }
    for (&ray, accumulator) in placed.rays.iter().zip(&accumulators) {
        out[ray] = accumulator.finish(background);
    }
    out
}

/// The rounds of a sparse render (see [`march_rays`]).
fn march_sparse(
    field: &dyn RadianceField,
    placed: &PlacedSamples,
    skipping: &Skipping,
    accumulators: &mut [RayAccumulator],
) {
    let samples = &placed.samples;
    let occupied = |i: usize| {
        skipping
            .grids
            .is_none_or(|g| g[samples.volume[i] as usize].is_occupied(placed.positions[i]))
    };
    let mut rounds = Rounds::new((0..placed.rays.len()).map(|k| samples.ray(k)));
    let (mut volume, mut position, mut direction) = (Vec::new(), Vec::new(), Vec::new());
    let (mut sigma, mut rgb) = (Vec::new(), Vec::new());
    // Without termination one round takes everything.
    let round = if skipping.termination > 0.0 {
        ROUND_SAMPLES
    } else {
        samples.samples_per_ray
    };
    while !rounds.is_done() {
        let index = rounds.gather(round, occupied);
        if index.is_empty() {
            break;
        }
        volume.clear();
        position.clear();
        direction.clear();
        volume.extend(index.iter().map(|&i| samples.volume[i]));
        position.extend(index.iter().map(|&i| placed.positions[i]));
        direction.extend(index.iter().map(|&i| placed.directions[i]));
        sigma.resize(index.len(), 0.0);
        rgb.resize(index.len(), [0.0; 3]);
        field.query(
            &FieldQuery {
                volume: &volume,
                position: &position,
                direction: &direction,
            },
            &mut sigma,
            &mut rgb,
        );
        rounds.settle(|k, share, _| {
            let ray = &mut accumulators[k];
            for (j, i) in share {
                ray.add(samples.t[i], samples.delta[i], sigma[j], rgb[j]);
                if ray.transmittance() < skipping.termination {
                    return false;
                }
            }
            true
        });
    }
}

/// Render many rays in parallel chunks; `on_chunk` is called with the number of rays finished
/// (for progress bars). With `options.occupancy`, the grids are built first, for this call,
/// where the rays are many enough to repay them.
pub fn render_rays(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    rays: &Rays,
    background: [f32; 3],
    options: &RenderOptions,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> Vec<RayColor> {
    let dense_samples = rays.len() * options.samples_per_ray;
    let grids = options
        .occupancy
        .filter(|config| dense_samples > volumes.len() * config.density_queries())
        .map(|config| OccupancyGrid::build_all(field, volumes, &config));
    render_rays_skipping(
        volumes,
        field,
        grids.as_deref(),
        rays,
        background,
        options,
        on_chunk,
    )
}

/// [`render_rays`] through occupancy grids built beforehand (one per volume; `None`: dense),
/// ignoring `options.occupancy`.
pub fn render_rays_skipping(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    grids: Option<&[OccupancyGrid]>,
    rays: &Rays,
    background: [f32; 3],
    options: &RenderOptions,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> Vec<RayColor> {
    let skipping = Skipping {
        grids,
        termination: options.termination,
    };
    let chunk = options.chunk_rays.max(1);
    let mut out = vec![RayColor::default(); rays.len()];
    out.par_chunks_mut(chunk).enumerate().for_each(|(c, slot)| {
        let range = c * chunk..c * chunk + slot.len();
        let part = Rays {
            origins: rays.origins[range.clone()].to_vec(),
            directions: rays.directions[range].to_vec(),
        };
        slot.copy_from_slice(&march_rays(
            volumes,
            field,
            &part,
            background,
            options.samples_per_ray,
            skipping,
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
