//! The occupancy-grid flags shared by the commands that skip empty space.

use clap::Args;

use super::bounds;

/// The occupancy grid of a sparse render or fit.
#[derive(Args, Debug)]
pub struct OccupancyArgs {
    /// Cells along the longest side of an object's box.
    #[arg(long, default_value_t = nerfgrasp::render::OccupancyConfig::default().resolution,
          value_parser = bounds::count(1, nerfgrasp::render::occupancy_grid::MAX_RESOLUTION))]
    occupancy_resolution: usize,
    /// Density (1/m) at or above which a cell is occupied.
    #[arg(long, default_value_t = nerfgrasp::render::OccupancyConfig::default().threshold,
          value_parser = bounds::non_negative)]
    occupancy_threshold: f32,
}

impl OccupancyArgs {
    pub fn config(&self) -> nerfgrasp::render::OccupancyConfig {
        nerfgrasp::render::OccupancyConfig {
            resolution: self.occupancy_resolution,
            threshold: self.occupancy_threshold,
        }
    }
}
