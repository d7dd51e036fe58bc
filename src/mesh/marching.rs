//! Marching cubes over a sampled scalar field, with the case table derived here rather than
//! copied: on every cell face the crossings are joined so that each inside corner run is cut
//! off on its own (the rule depends only on the face's four corners, so neighbouring cells
//! agree and the surface has no cracks); the face segments chain into loops around the cell,
//! and each loop becomes a triangle fan. The result is closed and consistently wound wherever
//! the surface stays inside the grid.

use std::collections::{BTreeMap, HashMap};
use std::sync::OnceLock;

use glam::Vec3;
use rayon::prelude::*;

use super::TriMesh;

/// Offset of cell corner `i`: bit 0 is x, bit 1 is y, bit 2 is z.
fn corner_offset(i: usize) -> [usize; 3] {
    [i & 1, (i >> 1) & 1, (i >> 2) & 1]
}

/// The 12 cell edges as (lower corner, upper corner, axis).
fn edges() -> [(usize, usize, usize); 12] {
    let mut out = [(0, 0, 0); 12];
    let mut k = 0;
    for axis in 0..3 {
        for c in 0..8 {
            if c & (1 << axis) == 0 {
                out[k] = (c, c | (1 << axis), axis);
                k += 1;
            }
        }
    }
    out
}

fn edge_index(a: usize, b: usize) -> usize {
    let (lo, hi) = (a.min(b), a.max(b));
    edges()
        .iter()
        .position(|&(x, y, _)| x == lo && y == hi)
        .expect("corners share an edge")
}

/// The four corners of each face in counter-clockwise order seen from outside the cell.
fn faces() -> Vec<[usize; 4]> {
    let mut out = Vec::new();
    for axis in 0..3 {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2 {
            let at = |u: usize, v: usize| (side << axis) | (u << b) | (v << c);
            let ccw = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
            out.push(if side == 1 {
                ccw
            } else {
                [ccw[0], ccw[3], ccw[2], ccw[1]]
            });
        }
    }
    out
}

/// Triangles (as edge triples) for one corner configuration (`mask` bit i = corner i inside).
fn triangulate_case(mask: usize) -> Vec<[u8; 3]> {
    let inside = |c: usize| mask & (1 << c) != 0;
    // Directed segments exit → entry on each face, keyed by their start edge.
    // Ordered, so the table (and every mesh) is the same in every process.
    let mut next: BTreeMap<usize, usize> = BTreeMap::new();
    for face in faces() {
        // Crossings in counter-clockwise order: (edge, is_exit).
        let crossings: Vec<(usize, bool)> = (0..4)
            .filter(|&k| inside(face[k]) != inside(face[(k + 1) % 4]))
            .map(|k| (edge_index(face[k], face[(k + 1) % 4]), inside(face[k])))
            .collect();
        let m = crossings.len();
        for (i, &(edge, is_exit)) in crossings.iter().enumerate() {
            if !is_exit {
                continue;
            }
            // An inside run goes from an entry to the next exit counter-clockwise; the segment
            // closing it runs from this exit back to that entry, the previous crossing.
            let entry = crossings[(i + m - 1) % m].0;
            next.insert(edge, entry);
        }
    }
    let mut triangles = Vec::new();
    let mut seen = [false; 12];
    for &start in next.keys() {
        if seen[start] {
            continue;
        }
        let mut ring = vec![start];
        seen[start] = true;
        let mut e = next[&start];
        while e != start {
            seen[e] = true;
            ring.push(e);
            e = next[&e];
        }
        // The ring circles the inside corners counter-clockwise seen from outside the cell;
        // reversing it makes triangle normals point from inside to outside.
        for k in 1..ring.len() - 1 {
            triangles.push([ring[0] as u8, ring[k + 1] as u8, ring[k] as u8]);
        }
    }
    triangles.sort();
    triangles
}

fn table() -> &'static [Vec<[u8; 3]>] {
    static TABLE: OnceLock<Vec<Vec<[u8; 3]>>> = OnceLock::new();
    TABLE.get_or_init(|| (0..256).map(triangulate_case).collect())
}

/// A regular grid of samples: `dims` points per axis from `origin`, `spacing` apart.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// Position of sample `[0, 0, 0]`.
    pub origin: Vec3,
    /// Distance between neighbouring samples.
    pub spacing: f32,
    /// Samples along x, y and z.
    pub dims: [usize; 3],
}

impl Grid {
    /// A grid covering `[min, max]` with about `resolution` cells along the longest axis.
    pub fn covering(min: Vec3, max: Vec3, resolution: usize) -> Grid {
        let size = max - min;
        let spacing = size.max_element() / resolution.max(1) as f32;
        let dims = size.to_array().map(|s| (s / spacing).ceil() as usize + 1);
        Grid {
            origin: min,
            spacing,
            dims,
        }
    }

    /// The number of samples.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// Whether the grid has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index of sample `(x, y, z)` in x-fastest order.
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.dims[1] + y) * self.dims[0] + x
    }

    /// Position of sample `(x, y, z)`.
    pub fn point(&self, x: usize, y: usize, z: usize) -> Vec3 {
        self.origin + Vec3::new(x as f32, y as f32, z as f32) * self.spacing
    }

    /// Evaluate `f` at every grid point (x fastest), in parallel over z slices.
    pub fn sample(&self, f: impl Fn(Vec3) -> f32 + Sync) -> Vec<f32> {
        let [nx, ny, nz] = self.dims;
        let mut values = vec![0.0; self.len()];
        values
            .par_chunks_mut(nx * ny)
            .enumerate()
            .for_each(|(z, slice)| {
                for y in 0..ny {
                    for x in 0..nx {
                        slice[y * nx + x] = f(self.point(x, y, z));
                    }
                }
            });
        debug_assert_eq!(values.len(), nx * ny * nz);
        values
    }
}

/// The surface `value = iso` of samples on `grid`, wound so that normals point towards larger
/// values ("inside" is `value < iso`, as for a signed distance).
pub fn marching_cubes(grid: &Grid, values: &[f32], iso: f32) -> TriMesh {
    assert_eq!(values.len(), grid.len());
    let [nx, ny, nz] = grid.dims;
    let table = table();
    let edges = edges();
    let mut vertex_of: HashMap<(usize, usize), u32> = HashMap::new();
    let mut mesh = TriMesh::default();
    for z in 0..nz.saturating_sub(1) {
        for y in 0..ny.saturating_sub(1) {
            for x in 0..nx.saturating_sub(1) {
                let corner_index = |c: usize| {
                    let [dx, dy, dz] = corner_offset(c);
                    grid.index(x + dx, y + dy, z + dz)
                };
                let mask = (0..8).fold(0, |m, c| {
                    m | (usize::from(values[corner_index(c)] < iso) << c)
                });
                for tri in &table[mask] {
                    let ids = tri.map(|e| {
                        let (a, b, axis) = edges[e as usize];
                        let (ia, ib) = (corner_index(a), corner_index(b));
                        *vertex_of.entry((ia, axis)).or_insert_with(|| {
                            let (va, vb) = (values[ia], values[ib]);
                            let t = ((iso - va) / (vb - va)).clamp(1e-4, 1.0 - 1e-4);
                            let [ax, ay, az] = corner_offset(a);
                            let [bx, by, bz] = corner_offset(b);
                            let pa = grid.point(x + ax, y + ay, z + az);
                            let pb = grid.point(x + bx, y + by, z + bz);
                            mesh.positions.push(pa + (pb - pa) * t);
                            (mesh.positions.len() - 1) as u32
                        })
                    });
                    mesh.triangles.push(ids);
                }
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_forms_closed_rings() {
        let t = table();
        assert!(t[0].is_empty() && t[255].is_empty());
        // One corner inside: one triangle; two adjacent corners: a quad.
        assert_eq!(t[1].len(), 1);
        assert_eq!(t[0b11].len(), 2);
        for (mask, tris) in t.iter().enumerate() {
            // Each crossing edge is used by the triangles of its ring; no edge without a crossing.
            let crossing: Vec<usize> = edges()
                .iter()
                .enumerate()
                .filter(|(_, (a, b, _))| (mask >> a & 1) != (mask >> b & 1))
                .map(|(i, _)| i)
                .collect();
            let used: std::collections::BTreeSet<usize> =
                tris.iter().flatten().map(|&e| e as usize).collect();
            assert_eq!(
                used.into_iter().collect::<Vec<_>>(),
                crossing,
                "case {mask}"
            );
        }
    }

    fn sphere_mesh(resolution: usize) -> TriMesh {
        let grid = Grid::covering(Vec3::splat(-0.5), Vec3::splat(0.5), resolution);
        let values = grid.sample(|p| p.length() - 0.37);
        marching_cubes(&grid, &values, 0.0)
    }

    #[test]
    fn a_sphere_comes_out_closed_outward_and_the_right_size() {
        let m = sphere_mesh(40);
        assert!(m.is_watertight(), "marching cubes left a crack");
        let v = m.volume();
        let exact = 4.0 / 3.0 * std::f32::consts::PI * 0.37f32.powi(3);
        assert!(v > 0.0, "inward winding");
        assert!((v - exact).abs() / exact < 0.02, "volume {v} vs {exact}");
        for p in &m.positions {
            assert!((p.length() - 0.37).abs() < 0.01);
        }
    }

    #[test]
    fn awkward_fields_stay_closed() {
        // Two touching spheres and a saddle-rich field exercise ambiguous faces.
        let grid = Grid::covering(Vec3::splat(-1.0), Vec3::splat(1.0), 33);
        let blobs = grid.sample(|p| {
            let a = (p - Vec3::new(0.3, 0.0, 0.0)).length() - 0.3;
            let b = (p + Vec3::new(0.3, 0.0, 0.0)).length() - 0.3;
            a.min(b)
        });
        assert!(marching_cubes(&grid, &blobs, 0.0).is_watertight());
        let saddles = grid.sample(|p| {
            (6.0 * p.x).sin() * (6.0 * p.y).cos()
                + (6.0 * p.z).sin() * 0.5
                + p.length_squared() * 4.0
                - 1.2
        });
        let m = marching_cubes(&grid, &saddles, 0.0);
        assert!(m.triangles.len() > 1000);
        assert!(m.is_watertight());
    }
}
