//! Colliders for meshes: convex parts that enclose the mesh. Two decompositions:
//! - [`Decomposition::Carved`] (the default): parts carved by an octree to within a tolerance of
//!   the surface ([`super::carve`]), so concavities such as a shoe's collar stay open;
//! - [`Decomposition::Vhacd`]: V-HACD's hulls of voxels, which enclose their piece of the mesh
//!   (any vertex left outside is added to the nearest hull), at the price of up to a voxel of
//!   padding and of concavities under V-HACD's threshold filled in.
//!
//! Voxel hulls rather than V-HACD's "exact" hulls: exact hulls carry every mesh vertex, and
//! parry's `ConvexPolyhedron` merges faces less than about 1.5° apart, which on dense curved
//! hulls drops corner vertices (hulls shrank by over a centimetre) and corrupts mass properties.
//! Points on a voxel lattice keep faces far apart.

use std::path::Path;

use glam::Vec3;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::carve::{Surface, hull_samples};
use crate::error::{Error, Result};
use crate::mesh::TriMesh;

/// Hulls are rounded by this radius, metres: rounded shapes collide through their support
/// function alone, which keeps piles of compounds from jittering.
pub const ROUNDING: f32 = 0.001;

/// How a mesh is cut into convex parts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decomposition {
    /// Octree-carved parts within `tolerance` metres of the surface (hull rounding excluded).
    Carved {
        /// How far a part may stand proud of the surface, metres (rounding excluded).
        tolerance: f32,
    },
    /// V-HACD voxel hulls at this voxel resolution.
    Vhacd {
        /// V-HACD's voxelisation resolution (parry's `VHACDParameters::resolution`).
        resolution: u32,
    },
}

impl Default for Decomposition {
    /// Parts within 1 mm of the mesh, 2 mm with the hulls' rounding: the collider of dataset
    /// objects and grasp trials.
    fn default() -> Self {
        Decomposition::Carved { tolerance: 0.001 }
    }
}

impl Decomposition {
    /// V-HACD at 64³: the first falling scenes' and grasp labels' collider.
    pub const VHACD_64: Decomposition = Decomposition::Vhacd { resolution: 64 };

    /// The cache file of this decomposition in an object's folder: `collision.json` for the
    /// default, so that objects decomposed both ways keep both.
    pub fn cache_file(&self) -> String {
        match *self {
            d if d == Decomposition::default() => "collision.json".into(),
            Decomposition::Carved { tolerance } => {
                format!("collision_carved_{:.0}um.json", tolerance * 1e6)
            }
            Decomposition::Vhacd { resolution } => format!("collision_vhacd_{resolution}.json"),
        }
    }
}

/// The decomposition code's version: a cached `collision.json` of another version is made again.
pub const DECOMPOSITION_VERSION: u32 = 2;

/// A mesh's convex pieces, as stored in an object's `collision.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvexParts {
    /// Hash of the mesh they were computed from (see [`TriMesh::content_hash`]).
    pub mesh_hash: String,
    /// How the mesh was cut.
    pub decomposition: Decomposition,
    /// [`DECOMPOSITION_VERSION`] when they were made.
    #[serde(default)]
    pub version: u32,
    /// Each part's points (the mesh's frame, metres); its convex hull is the part.
    pub hulls: Vec<Vec<[f32; 3]>>,
}

impl ConvexParts {
    /// Decompose a closed mesh.
    pub fn decompose(mesh: &TriMesh, decomposition: Decomposition) -> Result<Self> {
        if mesh.is_empty() {
            return Err(Error::invalid("mesh", "has no triangles to decompose"));
        }
        let hulls = match decomposition {
            Decomposition::Carved { tolerance } => super::carve::carve(mesh, tolerance)?,
            Decomposition::Vhacd { resolution } => vhacd(mesh, resolution)?,
        };
        Ok(ConvexParts {
            mesh_hash: format!("{:016x}", mesh.content_hash()),
            decomposition,
            version: DECOMPOSITION_VERSION,
            hulls,
        })
    }
}

/// V-HACD's voxel hulls, grown to take in any vertex they missed.
fn vhacd(mesh: &TriMesh, resolution: u32) -> Result<Vec<Vec<[f32; 3]>>> {
    let params = VHACDParameters {
        resolution,
        ..Default::default()
    };
    let decomposition = VHACD::decompose(&params, &mesh.positions, &mesh.triangles, true);
    let hulls: Vec<Vec<[f32; 3]>> = decomposition
        .compute_convex_hulls(1)
        .into_iter()
        .map(|(points, _)| points.iter().map(|p| p.to_array()).collect::<Vec<_>>())
        .filter(|points| points.len() >= 4)
        .collect();
    if hulls.is_empty() {
        return Err(Error::invalid(
            "mesh",
            "convex decomposition produced no hulls",
        ));
    }
    enclose_all_vertices(hulls, &mesh.positions)
}

impl ConvexParts {
    /// The compound shape of all hulls (in the mesh's frame).
    pub fn shape(&self) -> Result<SharedShape> {
        self.grown_shape(0.0)
    }

    /// The compound shape with every hull grown by `margin` metres more than the rounding.
    pub fn grown_shape(&self, margin: f32) -> Result<SharedShape> {
        let parts: Vec<(rapier3d::math::Pose, SharedShape)> = self
            .hulls
            .iter()
            .filter_map(|h| {
                let points: Vec<Vec3> = h.iter().map(|&p| Vec3::from_array(p)).collect();
                SharedShape::round_convex_hull(&points, ROUNDING + margin)
                    .map(|s| (rapier3d::math::Pose::IDENTITY, s))
            })
            .collect();
        if parts.is_empty() {
            return Err(Error::invalid(
                "hulls",
                "no hull is a proper 3D convex polyhedron",
            ));
        }
        Ok(SharedShape::compound(parts))
    }

    /// Load the decomposition's cache file ([`Decomposition::cache_file`]) from `dir` if it was
    /// made from this mesh with this decomposition, otherwise decompose and save it there (a
    /// file of another format is a stale cache).
    pub fn cached(dir: &Path, mesh: &TriMesh, decomposition: Decomposition) -> Result<Self> {
        let path = dir.join(decomposition.cache_file());
        let hash = format!("{:016x}", mesh.content_hash());
        if path.exists()
            && let Ok(parts) = crate::io::load_json::<ConvexParts>(&path)
            && parts.mesh_hash == hash
            && parts.decomposition == decomposition
            && parts.version == DECOMPOSITION_VERSION
        {
            return Ok(parts);
        }
        let parts = Self::decompose(mesh, decomposition)?;
        crate::io::save_json(&path, &parts)?;
        Ok(parts)
    }
}

/// How far a collider stands proud of the mesh it was made from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProudDistance {
    /// Largest and mean distance to the mesh, metres, of the sampled hull-surface points that
    /// lie outside it (the hulls' rounding included).
    pub max: f32,
    /// Mean distance, metres (see `max`).
    pub mean: f32,
    /// Points sampled, and how many of them lie outside the mesh.
    pub samples: usize,
    /// Of the samples, those outside the mesh (see `samples`).
    pub outside: usize,
}

impl ConvexParts {
    /// Sample every hull's surface (vertices, edge midpoints, face centres) and measure how far
    /// the points outside the closed `mesh` are from it: what a gripper meets before the true
    /// surface. Points inside the mesh (or inside another hull's share of it) do not stand proud.
    pub fn proud_distance(&self, mesh: &TriMesh) -> Result<ProudDistance> {
        let surface = Surface::new(mesh)?;
        let mut samples = 0usize;
        let mut distances = Vec::new();
        for hull in &self.hulls {
            let points: Vec<Vec3> = hull.iter().map(|&p| Vec3::from_array(p)).collect();
            let sampled = hull_samples(&points);
            samples += sampled.len();
            distances.extend(
                sampled
                    .iter()
                    .filter_map(|&p| surface.outside_distance(p))
                    .map(|d| d + ROUNDING),
            );
        }
        let outside = distances.len();
        Ok(ProudDistance {
            max: distances.iter().copied().fold(0.0, f32::max),
            mean: distances.iter().sum::<f32>() / outside.max(1) as f32,
            samples,
            outside,
        })
    }
}

/// V-HACD's hulls can miss thin parts of a mesh; give every vertex that lies outside all of
/// them to the nearest hull, so the compound encloses the whole mesh.
fn enclose_all_vertices(
    mut hulls: Vec<Vec<[f32; 3]>>,
    vertices: &[Vec3],
) -> Result<Vec<Vec<[f32; 3]>>> {
    let pose = rapier3d::math::Pose::IDENTITY;
    let shapes: Vec<SharedShape> = hulls
        .iter()
        .map(|h| {
            let points: Vec<Vec3> = h.iter().map(|&p| Vec3::from_array(p)).collect();
            SharedShape::convex_hull(&points)
                .ok_or_else(|| Error::invalid("hulls", "a hull is degenerate"))
        })
        .collect::<Result<_>>()?;
    let mut extra: Vec<Vec<Vec3>> = vec![Vec::new(); hulls.len()];
    for &v in vertices {
        let distances: Vec<f32> = shapes
            .iter()
            .map(|s| s.distance_to_point(&pose, v, true))
            .collect();
        let (nearest, &d) = distances
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one hull");
        if d > HULL_TOLERANCE {
            extra[nearest].push(v);
        }
    }
    for (hull, points) in hulls.iter_mut().zip(extra) {
        if !points.is_empty() {
            let mut all: Vec<Vec3> = hull.iter().map(|&p| Vec3::from_array(p)).collect();
            all.extend(points);
            *hull = all.iter().map(|p| p.to_array()).collect();
        }
    }
    Ok(hulls)
}

/// How far a mesh vertex may lie outside the hulls before it is added to one, metres.
pub const HULL_TOLERANCE: f32 = 0.0005;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::shoes::{Shoe, ShoeParams};
    use crate::rng::Rng;

    /// A hull that is a 10 cm cube around an 8 cm cube mesh stands 1 cm proud (plus the
    /// rounding) at its faces and √3 cm at its corners.
    #[test]
    fn the_proud_distance_measures_how_far_hulls_stand_off_the_mesh() {
        let mesh = crate::mesh::cuboid(Vec3::splat(0.04));
        let hull: Vec<[f32; 3]> = crate::mesh::cuboid(Vec3::splat(0.05))
            .positions
            .iter()
            .map(|p| p.to_array())
            .collect();
        let parts = ConvexParts {
            mesh_hash: String::new(),
            decomposition: Decomposition::default(),
            version: DECOMPOSITION_VERSION,
            hulls: vec![hull],
        };
        let d = parts.proud_distance(&mesh).unwrap();
        assert!(
            (d.max - (0.01 * 3f32.sqrt() + ROUNDING)).abs() < 1e-4,
            "{d:?}"
        );
        assert_eq!(
            d.outside, d.samples,
            "every sample is outside the smaller cube"
        );
        // The same hull around a larger mesh stands proud nowhere.
        let inside = parts
            .proud_distance(&crate::mesh::cuboid(Vec3::splat(0.06)))
            .unwrap();
        assert_eq!((inside.outside, inside.max), (0, 0.0));
    }

    #[test]
    fn shoe_hulls_enclose_the_mesh_with_sane_volume() {
        let mesh = Shoe::new(ShoeParams::sample(&mut Rng::stream(3, 0))).mesh(0.005);
        let parts = ConvexParts::decompose(&mesh, Decomposition::Vhacd { resolution: 32 }).unwrap();
        assert!(parts.hulls.len() > 1);
        let shape = parts.shape().unwrap();
        let volume = shape.mass_properties(1.0).mass();
        let mesh_volume = mesh.volume();
        assert!(
            volume > 0.95 * mesh_volume && volume < 2.0 * mesh_volume,
            "hull volume {volume} vs mesh {mesh_volume}"
        );
        // Every mesh vertex lies inside (or on) the compound, within the hull tolerance.
        let pose = rapier3d::math::Pose::IDENTITY;
        let distances: Vec<f32> = mesh
            .positions
            .iter()
            .map(|p| shape.distance_to_point(&pose, *p, true))
            .collect();
        let outside = distances
            .iter()
            .filter(|d| **d > 2.0 * HULL_TOLERANCE)
            .count();
        assert_eq!(outside, 0, "{outside} vertices outside the hulls");
        // The padding is at most about a voxel (32 voxels across the shoe's length here).
        let (lo, hi) = mesh.bounds().unwrap();
        let aabb = shape.compute_local_aabb();
        let voxel = (hi - lo).max_element() / 32.0;
        assert!(
            (aabb.mins - lo).abs().max_element() < 1.5 * voxel
                && (aabb.maxs - hi).abs().max_element() < 1.5 * voxel
        );
    }

    /// Each part's hull, unrounded.
    fn hull_shapes(parts: &ConvexParts) -> Vec<SharedShape> {
        parts
            .hulls
            .iter()
            .filter_map(|h| {
                let points: Vec<Vec3> = h.iter().map(|&q| Vec3::from_array(q)).collect();
                SharedShape::convex_hull(&points)
            })
            .collect()
    }

    /// The distance from `p` to the nearest of `hulls` (0 inside one), hull by hull.
    fn distance_to_hulls(hulls: &[SharedShape], p: Vec3) -> f32 {
        hulls
            .iter()
            .map(|h| h.distance_to_point(&rapier3d::math::Pose::IDENTITY, p, true))
            .fold(f32::INFINITY, f32::min)
    }

    /// Points densely over every hull's faces (a barycentric grid of 15 per face).
    fn dense_hull_points(parts: &ConvexParts) -> Vec<Vec3> {
        let mut out = Vec::new();
        for hull in &parts.hulls {
            let points: Vec<Vec3> = hull.iter().map(|&p| Vec3::from_array(p)).collect();
            let Some((v, faces)) = crate::physics::carve::hull(&points) else {
                continue;
            };
            for f in faces {
                let [a, b, c] = f.map(|i| v[i as usize]);
                for i in 0..=4 {
                    for j in 0..=4 - i {
                        let (u, w) = (i as f32 / 4.0, j as f32 / 4.0);
                        out.push(a + (b - a) * u + (c - a) * w);
                    }
                }
            }
        }
        out
    }

    /// Every point of a shoe's carved collider lies within the stated distance of the mesh
    /// (the tolerance, plus the rounding, plus the smallest cells' share), and the parts cover
    /// the solid: at most one mesh vertex in a thousand lies outside every part's polyhedron,
    /// and none by more than a millimetre (parry merges nearly coplanar hull faces).
    #[test]
    fn carved_shoe_parts_lie_within_the_tolerance_of_the_mesh() {
        let mesh = Shoe::new(ShoeParams::sample(&mut Rng::stream(3, 0))).mesh(0.005);
        let tolerance = 0.001;
        let parts = ConvexParts::decompose(&mesh, Decomposition::Carved { tolerance }).unwrap();
        let surface = Surface::new(&mesh).unwrap();
        let points = dense_hull_points(&parts);
        let worst = points.iter().map(|&p| surface.proud(p)).fold(0.0, f32::max);
        let measured = parts.proud_distance(&mesh).unwrap();
        println!(
            "{} parts; densely sampled worst {:.2} mm; proud_distance {:.2} mm max, {:.2} mm mean",
            parts.hulls.len(),
            1e3 * worst,
            1e3 * measured.max,
            1e3 * measured.mean
        );
        assert!(worst <= 2.0 * tolerance, "{worst} m proud");
        assert!(measured.max <= 2.0 * tolerance + ROUNDING, "{measured:?}");
        let hulls = hull_shapes(&parts);
        let outside: Vec<f32> = mesh
            .positions
            .iter()
            .map(|p| distance_to_hulls(&hulls, *p))
            .filter(|d| *d > 2e-4)
            .collect();
        println!(
            "{} of {} vertices more than 0.2 mm outside the parts, up to {:.2} mm",
            outside.len(),
            mesh.positions.len(),
            1e3 * outside.iter().copied().fold(0.0, f32::max)
        );
        assert!(
            outside.len() * 1000 <= mesh.positions.len() && outside.iter().all(|d| *d <= 0.001),
            "{} vertices outside the parts, up to {} m",
            outside.len(),
            outside.iter().copied().fold(0.0, f32::max)
        );
        let volume = parts.shape().unwrap().mass_properties(1.0).mass();
        assert!(volume > mesh.volume() && volume < 1.1 * mesh.volume());
    }

    /// A block with a deep slot, 2 cm wide: the carved parts leave the slot open, where V-HACD
    /// (concavity under its threshold) may fill it.
    #[test]
    fn carving_keeps_a_slot_open() {
        use crate::mesh::marching::{Grid, marching_cubes};
        let sdf = |p: Vec3| {
            let boxed = |p: Vec3, half: Vec3| {
                let q = p.abs() - half;
                q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
            };
            let block = boxed(p, Vec3::new(0.06, 0.04, 0.04));
            let slot = boxed(p - Vec3::new(0.0, 0.0, 0.03), Vec3::new(0.01, 0.05, 0.05));
            block.max(-slot)
        };
        let grid = Grid::covering(Vec3::splat(-0.07), Vec3::splat(0.07), 56);
        let mesh = marching_cubes(&grid, &grid.sample(sdf), 0.0);
        let parts =
            ConvexParts::decompose(&mesh, Decomposition::Carved { tolerance: 0.001 }).unwrap();
        let hulls = hull_shapes(&parts);
        // The slot runs from z = −0.02 up through the top at z = 0.04.
        for z in [-0.01, 0.0, 0.02, 0.035] {
            let d = distance_to_hulls(&hulls, Vec3::new(0.0, 0.0, z));
            assert!(d > 0.005, "slot filled at z = {z}: {d} m from the parts");
        }
        assert!(parts.hulls.len() >= 3, "{} parts", parts.hulls.len());
    }
}
