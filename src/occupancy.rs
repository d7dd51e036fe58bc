//! What the fitted latents say about space: the density at world points summed over every
//! object of a scene (the collision query the grasp filter and the robot use), the same density
//! on a regular grid, voxel occupancy by a threshold, and a marching-cubes surface.

use glam::Vec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::field::{FieldQuery, RadianceField};
use crate::mesh::TriMesh;
use crate::mesh::marching::{Grid, marching_cubes};
use crate::raytrace::PlacedVolume;

/// Density σ (1/m) at each world point, summed over every volume that contains it; 0 outside
/// all volumes. Volumes bound their objects, so nothing outside them counts.
pub fn scene_density(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    points: &[Vec3],
) -> Vec<f32> {
    const CHUNK: usize = 4096;
    let mut density = vec![0.0f32; points.len()];
    density
        .par_chunks_mut(CHUNK)
        .zip(points.par_chunks(CHUNK))
        .for_each(|(out, points)| {
            let (mut index, mut volume, mut position) = (Vec::new(), Vec::new(), Vec::new());
            for (i, &p) in points.iter().enumerate() {
                for (v, placed) in volumes.iter().enumerate() {
                    let local = placed.world_to_object.transform_point(p);
                    if placed.volume.contains(local) {
                        index.push(i);
                        volume.push(v as u32);
                        position.push(local);
                    }
                }
            }
            let mut sigma = vec![0.0; index.len()];
            field.density(
                &FieldQuery {
                    volume: &volume,
                    position: &position,
                    direction: &[],
                },
                &mut sigma,
            );
            for (&i, s) in index.iter().zip(sigma) {
                out[i] += s;
            }
        });
    density
}

/// Where summed scene densities at world points come from: the field itself, or a grid
/// sampled from it once and interpolated (many queries in a small region, as the grasp
/// filter makes).
pub trait DensitySource: Sync {
    /// The scene's summed density (1/m) at each world point.
    fn density_at(&self, points: &[Vec3]) -> Vec<f32>;
}

/// Exact densities: the field queried at every point.
pub struct SceneDensity<'a> {
    /// The objects' placed volumes; outside them the density is 0.
    pub volumes: &'a [PlacedVolume],
    /// The field bound to those objects.
    pub field: &'a dyn RadianceField,
}

impl DensitySource for SceneDensity<'_> {
    fn density_at(&self, points: &[Vec3]) -> Vec<f32> {
        scene_density(self.volumes, self.field, points)
    }
}

impl DensitySource for DensityGrid {
    fn density_at(&self, points: &[Vec3]) -> Vec<f32> {
        points.par_iter().map(|&p| self.interpolate(p)).collect()
    }
}

/// Whether each world point lies in matter: summed density above `threshold`.
pub fn collides(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    points: &[Vec3],
    threshold: f32,
) -> Vec<bool> {
    scene_density(volumes, field, points)
        .into_iter()
        .map(|d| d > threshold)
        .collect()
}

/// World-frame bounds of a placed volume.
pub fn world_bounds(placed: &PlacedVolume) -> (Vec3, Vec3) {
    let to_world = placed.world_to_object.inverse();
    let h = placed.volume.bounding_half_extents();
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for corner in 0..8 {
        let c = Vec3::new(
            if corner & 1 == 0 { -h.x } else { h.x },
            if corner & 2 == 0 { -h.y } else { h.y },
            if corner & 4 == 0 { -h.z } else { h.z },
        );
        let w = to_world.transform_point(c);
        lo = lo.min(w);
        hi = hi.max(w);
    }
    (lo, hi)
}

/// Default density (1/m) that counts as matter for voxels and meshes: a centimetre of it is
/// 39 % opaque, so the level set sits where a rendered surface becomes visible.
pub const SURFACE_DENSITY: f32 = 50.0;

/// Most cells along a density grid's longest side (exports, scripts, the collision filter):
/// a 512³ grid is 135 M field queries and about 2 GB of points and densities.
pub const MAX_GRID_RESOLUTION: usize = 512;

/// Scene density sampled on a world-aligned grid over all volumes.
#[derive(Clone, Debug)]
pub struct DensityGrid {
    /// Where the samples sit, world frame, metres.
    pub grid: Grid,
    /// One value per grid point, x fastest.
    pub density: Vec<f32>,
}

impl DensityGrid {
    /// About `resolution` cells along the longest side of the volumes' joint bounds, plus one
    /// empty cell of margin all round so surfaces close.
    pub fn sample(
        volumes: &[PlacedVolume],
        field: &dyn RadianceField,
        resolution: usize,
    ) -> Result<Self> {
        if volumes.is_empty() {
            return Err(Error::invalid("objects", "the scene has no objects"));
        }
        if !(2..=MAX_GRID_RESOLUTION).contains(&resolution) {
            return Err(Error::invalid(
                "resolution",
                format!("{resolution} is not in 2..={MAX_GRID_RESOLUTION}"),
            ));
        }
        let (mut lo, mut hi) = world_bounds(&volumes[0]);
        for v in &volumes[1..] {
            let (a, b) = world_bounds(v);
            lo = lo.min(a);
            hi = hi.max(b);
        }
        let cell = (hi - lo).max_element() / resolution as f32;
        let grid = Grid::covering(lo - cell, hi + cell, resolution + 2);
        let [nx, ny, nz] = grid.dims;
        let points: Vec<Vec3> = (0..nz)
            .flat_map(|z| (0..ny).flat_map(move |y| (0..nx).map(move |x| (x, y, z))))
            .map(|(x, y, z)| grid.point(x, y, z))
            .collect();
        let density = scene_density(volumes, field, &points);
        Ok(DensityGrid { grid, density })
    }

    /// Trilinear interpolation of the grid's density; 0 outside the grid (which has an empty
    /// margin round the volumes).
    pub fn interpolate(&self, p: Vec3) -> f32 {
        let g = &self.grid;
        let u = (p - g.origin) / g.spacing;
        let [nx, ny, nz] = g.dims;
        let cell = u.floor();
        if cell.min_element() < 0.0
            || cell.x as usize + 1 >= nx
            || cell.y as usize + 1 >= ny
            || cell.z as usize + 1 >= nz
        {
            return 0.0;
        }
        let (x, y, z) = (cell.x as usize, cell.y as usize, cell.z as usize);
        let f = u - cell;
        let at = |dx: usize, dy: usize, dz: usize| self.density[g.index(x + dx, y + dy, z + dz)];
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let along_x = |dy, dz| lerp(at(0, dy, dz), at(1, dy, dz), f.x);
        lerp(
            lerp(along_x(0, 0), along_x(1, 0), f.y),
            lerp(along_x(0, 1), along_x(1, 1), f.y),
            f.z,
        )
    }

    /// Voxel occupancy: 1 where density exceeds `threshold`, x fastest.
    pub fn occupancy(&self, threshold: f32) -> Vec<u8> {
        self.density
            .iter()
            .map(|&d| u8::from(d > threshold))
            .collect()
    }

    /// The surface `σ = threshold` (world frame), normals pointing out of the matter.
    pub fn mesh(&self, threshold: f32) -> TriMesh {
        let negated: Vec<f32> = self.density.iter().map(|d| -d).collect();
        marching_cubes(&self.grid, &negated, -threshold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::scene::Volume;
    use glam::Quat;

    /// The stand-in decoder of the tests: density 50/m inside a known box (object frame),
    /// nothing elsewhere in the volume.
    struct AnalyticBox {
        half_extents: Vec3,
    }

    impl RadianceField for AnalyticBox {
        fn query(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
            for i in 0..q.len() {
                let inside = q.position[i].abs().cmple(self.half_extents).all();
                sigma[i] = if inside { 50.0 } else { 0.0 };
                rgb[i] = [0.5; 3];
            }
        }
    }

    fn scene() -> (Vec<PlacedVolume>, AnalyticBox, Pose) {
        let pose = Pose::new(Quat::from_rotation_z(0.4), Vec3::new(0.1, -0.05, 0.2)).unwrap();
        let volume = Volume::cuboid(Vec3::new(0.12, 0.08, 0.06)).unwrap();
        (
            vec![PlacedVolume::new(pose, volume)],
            AnalyticBox {
                half_extents: Vec3::new(0.08, 0.05, 0.04),
            },
            pose,
        )
    }

    #[test]
    fn collision_query_is_true_inside_the_box_and_false_outside() {
        let (volumes, field, pose) = scene();
        let local = [
            Vec3::ZERO,
            Vec3::new(0.07, 0.04, 0.03),
            Vec3::new(0.1, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.05),
            Vec3::new(0.5, 0.0, 0.0),
        ];
        let world: Vec<Vec3> = local.iter().map(|&p| pose.transform_point(p)).collect();
        assert_eq!(
            collides(&volumes, &field, &world, 1.0),
            [true, true, false, false, false]
        );
    }

    #[test]
    fn voxels_and_mesh_match_the_box() {
        let (_, field, _) = scene();
        // Axis-aligned here, so voxels can be compared cell by cell.
        let volumes = vec![PlacedVolume::new(
            Pose::from_translation(Vec3::new(0.1, -0.05, 0.2)).unwrap(),
            Volume::cuboid(Vec3::new(0.12, 0.08, 0.06)).unwrap(),
        )];
        let grid = DensityGrid::sample(&volumes, &field, 48).unwrap();
        let occupied = grid.occupancy(1.0);
        let g = grid.grid;
        let centre = Vec3::new(0.1, -0.05, 0.2);
        let h = field.half_extents;
        let mut wrong = 0;
        for z in 0..g.dims[2] {
            for y in 0..g.dims[1] {
                for x in 0..g.dims[0] {
                    let p = g.point(x, y, z) - centre;
                    let inside = p.abs().cmple(h).all();
                    // Within one voxel of the box surface either answer is right.
                    let d = (p.abs() - h).max_element().abs();
                    if d > g.spacing && inside != (occupied[g.index(x, y, z)] == 1) {
                        wrong += 1;
                    }
                }
            }
        }
        assert_eq!(wrong, 0);
        let mesh = grid.mesh(1.0);
        let (lo, hi) = mesh.bounds().unwrap();
        assert!(
            (lo - (centre - h)).abs().max_element() <= g.spacing,
            "{lo} vs {}",
            centre - h
        );
        assert!(
            (hi - (centre + h)).abs().max_element() <= g.spacing,
            "{hi} vs {}",
            centre + h
        );
        assert!(mesh.is_watertight());
    }

    #[test]
    fn density_sums_over_overlapping_objects() {
        let field = AnalyticBox {
            half_extents: Vec3::splat(0.05),
        };
        let v = Volume::cuboid(Vec3::splat(0.05)).unwrap();
        let volumes = [
            PlacedVolume::new(Pose::IDENTITY, v),
            PlacedVolume::new(
                Pose::from_translation(Vec3::new(0.04, 0.0, 0.0)).unwrap(),
                v,
            ),
        ];
        let d = scene_density(
            &volumes,
            &field,
            &[
                Vec3::new(0.02, 0.0, 0.0),
                Vec3::new(-0.03, 0.0, 0.0),
                Vec3::new(0.3, 0.0, 0.0),
            ],
        );
        assert_eq!(d, [100.0, 50.0, 0.0]);
    }

    /// Density linear in the object-frame position: trilinear interpolation reproduces it.
    struct Ramp;

    impl RadianceField for Ramp {
        fn query(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
            for i in 0..q.len() {
                let p = q.position[i];
                sigma[i] = 40.0 + 300.0 * p.x - 200.0 * p.y + 100.0 * p.z;
                rgb[i] = [0.5; 3];
            }
        }
    }

    /// A resolution past the cap is refused before a point is allocated.
    #[test]
    fn grids_past_the_cap_are_refused() {
        let volumes = [PlacedVolume::new(
            Pose::IDENTITY,
            Volume::cuboid(Vec3::new(0.1, 0.05, 0.05)).unwrap(),
        )];
        for resolution in [0, 1, MAX_GRID_RESOLUTION + 1, usize::MAX] {
            let e = DensityGrid::sample(&volumes, &Ramp, resolution).unwrap_err();
            assert!(e.to_string().contains("resolution"), "{e}");
        }
    }

    #[test]
    fn the_density_grid_interpolates_between_exact_samples() {
        let volumes = [PlacedVolume::new(
            Pose::IDENTITY,
            Volume::cuboid(Vec3::new(0.1, 0.05, 0.05)).unwrap(),
        )];
        let grid = DensityGrid::sample(&volumes, &Ramp, 32).unwrap();
        let mut rng = crate::rng::Rng::new(3);
        let points: Vec<Vec3> = (0..200)
            .map(|_| {
                // Well inside, away from the volume's edge where the grid meets empty space.
                Vec3::new(
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                )
            })
            .map(|u| u * Vec3::new(0.09, 0.04, 0.04))
            .collect();
        let exact = SceneDensity {
            volumes: &volumes,
            field: &Ramp,
        }
        .density_at(&points);
        for (a, b) in grid.density_at(&points).iter().zip(&exact) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        assert_eq!(grid.interpolate(Vec3::splat(1.0)), 0.0, "outside the grid");
    }
}
