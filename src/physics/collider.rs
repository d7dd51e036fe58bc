//! Colliders for meshes: a convex decomposition (V-HACD) into hulls of voxels, which enclose
//! their piece of the mesh (any vertex left outside is added to the nearest hull), so resting
//! objects never sink below their visible surface; the price is up to a voxel of padding.
//!
//! Voxel hulls rather than V-HACD's "exact" hulls: exact hulls carry every mesh vertex, and
//! parry's `ConvexPolyhedron` merges faces less than about 1.5° apart, which on dense curved
//! hulls drops corner vertices (hulls shrank by over a centimetre) and corrupts mass properties.
//! Points on a voxel lattice keep faces far apart.

use std::path::Path;

use glam::Vec3;
use rapier3d::parry::shape::TriMeshFlags;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh::TriMesh;

/// Hulls are rounded by this radius, metres: rounded shapes collide through their support
/// function alone, which keeps piles of compounds from jittering.
pub const ROUNDING: f32 = 0.001;

/// V-HACD voxel resolution used for dataset objects: about 5 mm voxels on a 30 cm shoe.
pub const DEFAULT_RESOLUTION: u32 = 64;

/// A mesh's convex pieces, as stored in an object's `collision.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvexParts {
    /// Hash of the mesh they were computed from (see [`TriMesh::content_hash`]).
    pub mesh_hash: String,
    pub resolution: u32,
    pub hulls: Vec<Vec<[f32; 3]>>,
}

impl ConvexParts {
    /// Decompose a closed mesh.
    pub fn decompose(mesh: &TriMesh, resolution: u32) -> Result<Self> {
        if mesh.is_empty() {
            return Err(Error::invalid("mesh", "has no triangles to decompose"));
        }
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
        let hulls = enclose_all_vertices(hulls, &mesh.positions)?;
        Ok(ConvexParts {
            mesh_hash: format!("{:016x}", mesh.content_hash()),
            resolution,
            hulls,
        })
    }

    /// The compound shape of all hulls (in the mesh's frame).
    pub fn shape(&self) -> Result<SharedShape> {
        let parts: Vec<(rapier3d::math::Pose, SharedShape)> = self
            .hulls
            .iter()
            .filter_map(|h| {
                let points: Vec<Vec3> = h.iter().map(|&p| Vec3::from_array(p)).collect();
                SharedShape::round_convex_hull(&points, ROUNDING)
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

    /// Load `collision.json` from `dir` if it was made from this mesh at this resolution,
    /// otherwise decompose and save it there.
    pub fn cached(dir: &Path, mesh: &TriMesh, resolution: u32) -> Result<Self> {
        let path = dir.join("collision.json");
        let hash = format!("{:016x}", mesh.content_hash());
        if path.exists() {
            let parts: ConvexParts = crate::io::load_json(&path)?;
            if parts.mesh_hash == hash && parts.resolution == resolution {
                return Ok(parts);
            }
        }
        let parts = Self::decompose(mesh, resolution)?;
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
    pub mean: f32,
    /// Points sampled, and how many of them lie outside the mesh.
    pub samples: usize,
    pub outside: usize,
}

impl ConvexParts {
    /// Sample every hull's surface (vertices, edge midpoints, face centres) and measure how far
    /// the points outside the closed `mesh` are from it: what a gripper meets before the true
    /// surface. Points inside the mesh (or inside another hull's share of it) do not stand proud.
    pub fn proud_distance(&self, mesh: &TriMesh) -> Result<ProudDistance> {
        let surface = SharedShape::trimesh_with_flags(
            mesh.positions.clone(),
            mesh.triangles.clone(),
            TriMeshFlags::MERGE_DUPLICATE_VERTICES,
        )
        .map_err(|e| Error::invalid("mesh", format!("not a usable triangle mesh: {e}")))?;
        let pose = rapier3d::math::Pose::IDENTITY;
        let bvh = crate::mesh::bvh::Bvh::new(mesh);
        let mut samples = 0usize;
        let mut distances = Vec::new();
        for hull in &self.hulls {
            let points: Vec<Vec3> = hull.iter().map(|&p| Vec3::from_array(p)).collect();
            let (vertices, faces) = rapier3d::parry::transformation::convex_hull(&points);
            let mut sampled: Vec<Vec3> = vertices.clone();
            for f in &faces {
                let [a, b, c] = f.map(|i| vertices[i as usize]);
                sampled.extend([
                    (a + b) / 2.0,
                    (b + c) / 2.0,
                    (c + a) / 2.0,
                    (a + b + c) / 3.0,
                ]);
            }
            samples += sampled.len();
            distances.extend(
                sampled
                    .iter()
                    .filter(|&&p| !inside(&bvh, p))
                    .map(|&p| surface.distance_to_point(&pose, p, false) + ROUNDING),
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

/// Whether `p` is inside the closed mesh: rays in three skew directions, each counting its
/// crossings, vote (a ray grazing an edge can miscount once).
fn inside(bvh: &crate::mesh::bvh::Bvh, p: Vec3) -> bool {
    const DIRECTIONS: [Vec3; 3] = [
        Vec3::new(0.5773, 0.5774, 0.5776),
        Vec3::new(-0.6401, 0.3127, 0.7017),
        Vec3::new(0.2113, -0.8846, 0.4158),
    ];
    let odd = DIRECTIONS
        .iter()
        .filter(|&&dir| {
            let (mut origin, mut crossings) = (p, 0usize);
            // A closed mesh is crossed a bounded number of times; the cap only guards a bad one.
            while crossings < 4096 {
                let Some(hit) = bvh.intersect(origin, dir, f32::INFINITY) else {
                    break;
                };
                crossings += 1;
                origin += dir * (hit.t + 1e-5);
            }
            crossings % 2 == 1
        })
        .count();
    odd >= 2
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
            resolution: 0,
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
        let parts = ConvexParts::decompose(&mesh, 32).unwrap();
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
}
