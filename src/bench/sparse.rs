//! `bench render`'s sparse rows: the shipped model's shoe rendered densely, with empty-space
//! skipping, with early termination and with both, each against the dense frame.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::Vec3;
use serde::Serialize;

use super::median;
use crate::camera::{Camera, Intrinsics};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::field::{FieldQuery, RadianceField};
use crate::metrics::{RgbImage, psnr};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::render::{
    OccupancyConfig, OccupancyGrid, RayColor, RenderOptions, render_rays_skipping,
};
use crate::scene::Volume;
use crate::train::model::Model;

/// One way of rendering the frame.
#[derive(Clone, Debug, Serialize)]
pub struct SparseRow {
    /// Seconds per frame (median of 9).
    pub frame_s: f64,
    /// This frame's time over the dense frame's, in the same run.
    pub ratio: f64,
    /// Samples sent to the decoder over the dense frame's.
    pub decoded: f64,
    /// PSNR against the dense frame (infinite when equal).
    pub psnr_db: f64,
}

/// Figures of the sparse rows.
#[derive(Clone, Debug, Serialize)]
pub struct SparseBench {
    /// The model's folder.
    pub model: String,
    /// The training latent rendered, and its box.
    pub object: String,
    /// Image width and height, pixels.
    pub image: u32,
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// The occupancy grid's settings.
    pub occupancy: OccupancyConfig,
    /// Transmittance below which a ray stops in the terminating rows.
    pub termination: f32,
    /// Seconds to build the grid (once per latent), and the share of its cells occupied.
    pub grid_s: f64,
    /// Share of the grid's cells occupied, 0 to 1.
    pub occupied: f64,
    /// Share of the frame's rays that see the shoe (dense opacity ≥ 0.5).
    pub shoe_rays: f64,
    /// Of those, the share whose dense opacity reaches 1 − `termination`: only such a ray can
    /// stop early, so a field with soft surfaces leaves termination little to save.
    pub opaque_rays: f64,
    /// Seconds per dense frame (median of 9).
    pub dense_frame_s: f64,
    /// With empty-space skipping through the occupancy grid.
    pub skipping: SparseRow,
    /// With early termination.
    pub terminating: SparseRow,
    /// With both.
    pub sparse: SparseRow,
}

/// A field that counts the samples it decodes.
struct Counted<'a> {
    field: &'a dyn RadianceField,
    samples: AtomicUsize,
}

impl RadianceField for Counted<'_> {
    fn query(&self, query: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        self.samples.fetch_add(query.len(), Ordering::Relaxed);
        self.field.query(query, sigma, rgb);
    }
}

/// Shoe 0's latent and box (`datasets/shoes/objects/shoe_0000`), seen from the render
/// workload's camera.
pub fn sparse(
    model: &Model,
    label: String,
    size: u32,
    occupancy: OccupancyConfig,
    termination: f32,
) -> Result<SparseBench> {
    occupancy.validate()?;
    const OBJECT: &str = "shoe_0000";
    let latent = model.latents.get(OBJECT).ok_or_else(|| {
        Error::invalid(
            "model",
            format!("{label} has no latent for {OBJECT}, the sparse rows' object"),
        )
    })?;
    let volumes = [PlacedVolume::new(
        Pose::IDENTITY,
        Volume::cuboid(Vec3::new(0.122, 0.043, 0.059))?,
    )];
    let camera = Camera::look_at(
        Intrinsics::from_fov_x(size, size, 0.6911)?,
        Vec3::new(0.35, -0.35, 0.25),
        Vec3::ZERO,
        Vec3::Z,
    )?;
    let rays = camera.rays();
    let decoder = CpuDecoder::new(&model.params);
    let bound = decoder.bind(&[latent]);
    let start = Instant::now();
    let grids = OccupancyGrid::build_all(&bound, &volumes, &occupancy);
    let grid_s = start.elapsed().as_secs_f64();
    let field = Counted {
        field: &bound,
        samples: AtomicUsize::new(0),
    };
    let dense_options = RenderOptions::dense();
    let options = RenderOptions {
        termination,
        ..RenderOptions::dense()
    };
    let image =
        |colors: &[RayColor]| RgbImage::new(size, size, colors.iter().map(|c| c.rgb).collect());
    let ways: [(Option<&[OccupancyGrid]>, &RenderOptions); 4] = [
        (None, &dense_options),
        (Some(&grids), &dense_options),
        (None, &options),
        (Some(&grids), &options),
    ];
    let render = |(grids, options): (Option<&[OccupancyGrid]>, &RenderOptions)| {
        render_rays_skipping(&volumes, &field, grids, &rays, [1.0; 3], options, &|_| {})
    };
    // Each way's frame and the samples it decodes (after a warm-up), then FRAMES rounds that
    // time the four ways in turn, so that a machine's drift falls on all of them alike.
    const FRAMES: usize = 9;
    let mut frames = Vec::new();
    for way in ways {
        render(way);
        field.samples.store(0, Ordering::Relaxed);
        frames.push((image(&render(way)), field.samples.load(Ordering::Relaxed)));
    }
    let mut seconds = vec![Vec::new(); ways.len()];
    for _ in 0..FRAMES {
        for (w, &way) in ways.iter().enumerate() {
            let start = Instant::now();
            std::hint::black_box(render(way));
            seconds[w].push(start.elapsed().as_secs_f64());
        }
    }
    let seconds: Vec<f64> = seconds.into_iter().map(median).collect();
    let dense = render(ways[0]);
    let shoe = dense.iter().filter(|c| c.opacity >= 0.5).count();
    let opaque = dense
        .iter()
        .filter(|c| c.opacity >= 0.5 && 1.0 - c.opacity < termination)
        .count();
    let row = |w: usize| -> Result<SparseRow> {
        Ok(SparseRow {
            frame_s: seconds[w],
            ratio: seconds[w] / seconds[0].max(1e-12),
            decoded: frames[w].1 as f64 / frames[0].1.max(1) as f64,
            psnr_db: psnr(&frames[w].0, &frames[0].0)?,
        })
    };
    Ok(SparseBench {
        model: label,
        object: OBJECT.to_string(),
        image: size,
        samples_per_ray: options.samples_per_ray,
        occupancy,
        termination: options.termination,
        grid_s,
        occupied: grids[0].occupied_fraction(),
        shoe_rays: shoe as f64 / dense.len().max(1) as f64,
        opaque_rays: opaque as f64 / shoe.max(1) as f64,
        dense_frame_s: seconds[0],
        skipping: row(1)?,
        terminating: row(2)?,
        sparse: row(3)?,
    })
}
