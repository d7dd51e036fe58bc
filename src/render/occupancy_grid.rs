//! Occupancy grids that let the renderer skip empty space, as nerfacc's do: per object, cells
//! over its volume's bounding box, a cell occupied when the density head finds σ at or above a
//! threshold at any of its eight corners or at its centre. A sample in an empty cell is left
//! out, which is taking its σ·δ as 0.
//!
//! The grid is built once per latent (rendering) or refreshed every few steps (fitting): one
//! density-only query of (n+1)³ corners and n³ centres.

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::field::{FieldQuery, RadianceField};
use crate::raytrace::PlacedVolume;
use crate::scene::Volume;

/// Most cells along a grid's longest side: 256³ cells are 16 M flags and 33 M density queries.
pub const MAX_RESOLUTION: usize = 256;

/// How an occupancy grid is made.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OccupancyConfig {
    /// Cells along the longest side of the volume's box; the other sides in proportion.
    pub resolution: usize,
    /// Density σ (1/m) at or above which a corner or centre makes its cell occupied. At the
    /// default 0.01, all the empty space a ray crosses in a 30 cm box adds up to an optical
    /// depth under 0.003: a pixel moves by under 0.3 %. The shipped model's empty cells are far
    /// below it (σ ≥ 1 leaves out 1 % more cells), and a fresh decoder's faint fog (σ ≈ 0.7
    /// everywhere) is kept whole.
    pub threshold: f32,
}

impl Default for OccupancyConfig {
    fn default() -> Self {
        OccupancyConfig {
            resolution: 32,
            threshold: 0.01,
        }
    }
}

impl OccupancyConfig {
    /// Density queries a grid of a cube takes (an upper bound for other boxes).
    pub fn density_queries(&self) -> usize {
        let n = self.resolution.clamp(1, MAX_RESOLUTION);
        (n + 1).pow(3) + n.pow(3)
    }

    /// Checked where a value enters (flags, files).
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_RESOLUTION).contains(&self.resolution) {
            return Err(Error::invalid(
                "occupancy.resolution",
                format!(
                    "must be 1 to {MAX_RESOLUTION} cells, got {}",
                    self.resolution
                ),
            ));
        }
        if !(self.threshold.is_finite() && self.threshold >= 0.0) {
            return Err(Error::invalid(
                "occupancy.threshold",
                format!("must be a finite density ≥ 0 (1/m), got {}", self.threshold),
            ));
        }
        Ok(())
    }
}

/// Which cells of one object's box hold density, in the object's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    /// The box's lower corner and the size of a cell.
    min: Vec3,
    cell: Vec3,
    dims: [usize; 3],
    /// x fastest, then y, then z.
    occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// Cells per axis for a box of half extents `half`: `resolution` along the longest side.
    fn dims_for(half: Vec3, resolution: usize) -> [usize; 3] {
        let longest = half.max_element();
        half.to_array()
            .map(|h| ((resolution as f32 * h / longest).ceil() as usize).clamp(1, resolution))
    }

    /// Every cell occupied: a render through it is the dense render.
    pub fn full(volume: &Volume, resolution: usize) -> Self {
        let half = volume.bounding_half_extents();
        let dims = Self::dims_for(half, resolution.clamp(1, MAX_RESOLUTION));
        OccupancyGrid {
            min: -half,
            cell: 2.0 * half / Vec3::from_array(dims.map(|d| d as f32)),
            dims,
            occupied: vec![true; dims.iter().product()],
        }
    }

    /// The grid of volume `index` of a field: density at every cell corner and centre. The
    /// resolution is clamped to 1..=[`MAX_RESOLUTION`]; a threshold that is not a density ≥ 0
    /// leaves every cell occupied (check settings with [`OccupancyConfig::validate`]).
    pub fn build(
        field: &dyn RadianceField,
        index: u32,
        volume: &Volume,
        config: &OccupancyConfig,
    ) -> Self {
        let mut grid = Self::full(volume, config.resolution);
        let [nx, ny, nz] = grid.dims;
        let corner = |i: usize, j: usize, k: usize| {
            grid.min + grid.cell * Vec3::new(i as f32, j as f32, k as f32)
        };
        let corners: Vec<Vec3> = (0..=nz)
            .flat_map(|k| (0..=ny).flat_map(move |j| (0..=nx).map(move |i| (i, j, k))))
            .map(|(i, j, k)| corner(i, j, k))
            .collect();
        let centres: Vec<Vec3> = (0..nz)
            .flat_map(|k| (0..ny).flat_map(move |j| (0..nx).map(move |i| (i, j, k))))
            .map(|(i, j, k)| corner(i, j, k) + 0.5 * grid.cell)
            .collect();
        let dense = |points: &[Vec3]| -> Vec<bool> {
            let sigma = density(field, index, points);
            // NaN counts as occupied: skipping must never hide what it cannot judge.
            sigma
                .iter()
                .map(|&s| s >= config.threshold || s.is_nan() || config.threshold.is_nan())
                .collect()
        };
        let at_corner = dense(&corners);
        let at_centre = dense(&centres);
        let c = |i: usize, j: usize, k: usize| at_corner[(k * (ny + 1) + j) * (nx + 1) + i];
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let cell = (k * ny + j) * nx + i;
                    grid.occupied[cell] = at_centre[cell]
                        || (0..8).any(|b| c(i + (b & 1), j + ((b >> 1) & 1), k + (b >> 2)));
                }
            }
        }
        grid
    }

    /// One grid per volume of a scene.
    pub fn build_all(
        field: &dyn RadianceField,
        volumes: &[PlacedVolume],
        config: &OccupancyConfig,
    ) -> Vec<Self> {
        volumes
            .iter()
            .enumerate()
            .map(|(v, placed)| Self::build(field, v as u32, &placed.volume, config))
            .collect()
    }

    /// Which samples lie in occupied cells of `grids` (one per volume, indexed as `volume`).
    pub fn occupied_samples(grids: &[Self], volume: &[u32], position: &[Vec3]) -> Vec<bool> {
        // In parallel: a training step asks about 131,072 samples.
        volume
            .par_iter()
            .zip(position)
            .with_min_len(4096)
            .map(|(&v, &p)| grids[v as usize].is_occupied(p))
            .collect()
    }

    /// Cells along x, y and z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The cell holding an object-frame point; points on or just past the box's faces go to the
    /// nearest cell (samples lie inside their volume up to rounding).
    pub fn cell_of(&self, p: Vec3) -> usize {
        let q = ((p - self.min) / self.cell).to_array();
        let index = |a: usize| (q[a].max(0.0) as usize).min(self.dims[a] - 1);
        (index(2) * self.dims[1] + index(1)) * self.dims[0] + index(0)
    }

    /// Whether the cell of `p` holds density. A point far outside the box is empty (no sample
    /// of the volume lies there).
    pub fn is_occupied(&self, p: Vec3) -> bool {
        let slack = 1e-3 * self.cell;
        let max = self.min + self.cell * Vec3::from_array(self.dims.map(|d| d as f32));
        if p.cmplt(self.min - slack).any() || p.cmpgt(max + slack).any() {
            return false;
        }
        self.occupied[self.cell_of(p)]
    }

    /// Lower corner and size of cell `index`.
    pub fn cell_bounds(&self, index: usize) -> (Vec3, Vec3) {
        let [nx, ny, _] = self.dims;
        let (i, j, k) = (index % nx, (index / nx) % ny, index / (nx * ny));
        (
            self.min + self.cell * Vec3::new(i as f32, j as f32, k as f32),
            self.cell,
        )
    }

    /// The number of cells.
    pub fn cells(&self) -> usize {
        self.occupied.len()
    }

    /// Whether cell `index` (x fastest) holds density.
    pub fn is_cell_occupied(&self, index: usize) -> bool {
        self.occupied[index]
    }

    /// Share of cells occupied, in [0, 1].
    pub fn occupied_fraction(&self) -> f64 {
        self.occupied.iter().filter(|&&o| o).count() as f64 / self.cells().max(1) as f64
    }
}

/// Density of volume `index` at object-frame points, in parallel chunks.
fn density(field: &dyn RadianceField, index: u32, points: &[Vec3]) -> Vec<f32> {
    density_at(field, &vec![index; points.len()], points)
}

/// Density at object-frame points of the given volumes (one per point), in parallel chunks.
pub fn density_at(field: &dyn RadianceField, volume: &[u32], points: &[Vec3]) -> Vec<f32> {
    let chunk = density_chunk(points.len(), rayon::current_num_threads());
    let mut sigma = vec![0.0; points.len()];
    sigma
        .par_chunks_mut(chunk)
        .zip(points.par_chunks(chunk).zip(volume.par_chunks(chunk)))
        .for_each(|(out, (points, volume))| {
            field.density(
                &FieldQuery {
                    volume,
                    position: points,
                    direction: &[],
                },
                out,
            );
        });
    sigma
}

/// Points per work item of [`density_at`]: at most 4,096, and small enough that every thread
/// has several items (a termination round's last few thousand samples would otherwise run on
/// one core), in whole blocks of 128.
fn density_chunk(points: usize, threads: usize) -> usize {
    const BLOCK: usize = 128;
    points
        .div_ceil(4 * threads.max(1))
        .next_multiple_of(BLOCK)
        .clamp(BLOCK, 4096)
}

#[cfg(test)]
mod tests;
