//! Triangle meshes with colour: what the ground-truth renderer draws, physics collides with and
//! the exporters write. Colour comes from a material (flat or textured) times an optional
//! per-vertex colour.

pub mod bvh;
pub mod marching;
pub mod obj;
pub mod primitives;
pub mod stl;

use std::collections::HashMap;
use std::sync::Arc;

use glam::{Vec2, Vec3};

use crate::pose::Pose;
use crate::rng::Rng;

/// An RGB texture, sampled bilinearly with wrap-around (OBJ convention: v = 0 at the bottom).
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Linear RGB in [0, 1], row-major from the top row.
    pub pixels: Vec<[f32; 3]>,
}

impl Texture {
    /// The colour at texture coordinates `uv`, bilinear and wrapping.
    pub fn sample(&self, uv: Vec2) -> [f32; 3] {
        let (w, h) = (self.width as f32, self.height as f32);
        let x = uv.x.rem_euclid(1.0) * w - 0.5;
        let y = (1.0 - uv.y.rem_euclid(1.0)) * h - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let at = |xi: f32, yi: f32| {
            let xi = (xi as i64).rem_euclid(self.width as i64) as usize;
            let yi = (yi as i64).rem_euclid(self.height as i64) as usize;
            self.pixels[yi * self.width as usize + xi]
        };
        let (a, b, c, d) = (
            at(x0, y0),
            at(x0 + 1.0, y0),
            at(x0, y0 + 1.0),
            at(x0 + 1.0, y0 + 1.0),
        );
        std::array::from_fn(|k| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            top + (bottom - top) * fy
        })
    }
}

/// A surface material: a base colour, optionally multiplied by a texture.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// The material's name (`default`, or the MTL's).
    pub name: String,
    /// Base colour, linear RGB in [0, 1].
    pub color: [f32; 3],
    /// Texture multiplying the base colour (`None`: none).
    pub texture: Option<Arc<Texture>>,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: "default".into(),
            color: [0.8, 0.8, 0.8],
            texture: None,
        }
    }
}

/// An indexed triangle mesh. Triangles wind counter-clockwise seen from outside.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions (metres where the mesh is an object's).
    pub positions: Vec<Vec3>,
    /// Vertex indices of each triangle, counter-clockwise from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex colour multiplying the material colour (linear RGB in [0, 1]).
    pub colors: Option<Vec<[f32; 3]>>,
    /// Per-triangle index into `materials`; empty means material 0 everywhere.
    pub material: Vec<u32>,
    /// The materials `material` indexes (a missing one is the default material).
    pub materials: Vec<Material>,
    /// Per-triangle corner texture coordinates, where a material has a texture.
    pub uvs: Option<Vec<[Vec2; 3]>>,
}

impl TriMesh {
    /// A mesh with one default material and no colours.
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Self {
        TriMesh {
            positions,
            triangles,
            ..Default::default()
        }
    }

    /// Whether the mesh has no triangles.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// Axis-aligned bounds `(min, max)`; `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.positions.first()?;
        Some(
            self.positions
                .iter()
                .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p))),
        )
    }

    /// Move every vertex by `offset`.
    pub fn translate(&mut self, offset: Vec3) {
        for p in &mut self.positions {
            *p += offset;
        }
    }

    /// Apply a rigid pose (and optional uniform scale first) to every vertex.
    pub fn transform(&mut self, pose: &Pose, scale: Vec3) {
        for p in &mut self.positions {
            *p = pose.transform_point(*p * scale);
        }
        if scale.x * scale.y * scale.z < 0.0 {
            for t in &mut self.triangles {
                t.swap(1, 2);
            }
        }
    }

    /// Corner positions of triangle `t`.
    pub fn corners(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// Unnormalised face normal (twice the area, pointing outwards for CCW winding).
    pub fn face_normal(&self, t: usize) -> Vec3 {
        let [a, b, c] = self.corners(t);
        (b - a).cross(c - a)
    }

    /// Total area of the triangles (m² where positions are in metres).
    pub fn surface_area(&self) -> f32 {
        (0..self.triangles.len())
            .map(|t| 0.5 * self.face_normal(t).length())
            .sum()
    }

    /// Reverse every triangle's winding (and so its normal).
    pub fn flip_winding(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
        if let Some(uvs) = &mut self.uvs {
            for c in uvs {
                c.swap(1, 2);
            }
        }
    }

    /// Enclosed volume by the divergence theorem; positive for a closed, outward-wound mesh.
    pub fn volume(&self) -> f32 {
        (0..self.triangles.len())
            .map(|t| {
                let [a, b, c] = self.corners(t);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Whether every edge is shared by exactly two triangles that traverse it in opposite
    /// directions: a closed, consistently oriented surface.
    pub fn is_watertight(&self) -> bool {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        !self.triangles.is_empty()
            && directed
                .iter()
                .all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)) == Some(&1))
    }

    /// Surface colour at barycentric `(u, v)` of triangle `t` (weights 1−u−v, u, v).
    pub fn color_at(&self, t: usize, u: f32, v: f32) -> [f32; 3] {
        let w = 1.0 - u - v;
        let material = self
            .materials
            .get(self.material.get(t).copied().unwrap_or(0) as usize)
            .cloned()
            .unwrap_or_default();
        let mut color = material.color;
        if let (Some(texture), Some(uvs)) = (&material.texture, &self.uvs) {
            let [a, b, c] = uvs[t];
            let texel = texture.sample(a * w + b * u + c * v);
            color = std::array::from_fn(|k| color[k] * texel[k]);
        }
        if let Some(colors) = &self.colors {
            let [i, j, k] = self.triangles[t].map(|i| colors[i as usize]);
            color = std::array::from_fn(|c| color[c] * (i[c] * w + j[c] * u + k[c] * v));
        }
        color
    }

    /// A 64-bit content hash of geometry and colour (for determinism checks and manifests).
    pub fn content_hash(&self) -> u64 {
        let mut h = Fnv::default();
        for p in &self.positions {
            p.to_array()
                .iter()
                .for_each(|v| h.write(&v.to_bits().to_le_bytes()));
        }
        for t in &self.triangles {
            t.iter().for_each(|v| h.write(&v.to_le_bytes()));
        }
        if let Some(colors) = &self.colors {
            for c in colors {
                c.iter().for_each(|v| h.write(&v.to_bits().to_le_bytes()));
            }
        }
        for m in &self.materials {
            m.color
                .iter()
                .for_each(|v| h.write(&v.to_bits().to_le_bytes()));
        }
        h.0
    }

    /// Area-weighted vertex normals (unit length; zero for unused vertices).
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut normals = vec![Vec3::ZERO; self.positions.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let n = self.face_normal(t);
            for &i in tri {
                normals[i as usize] += n;
            }
        }
        normals.iter().map(|n| n.normalize_or_zero()).collect()
    }

    /// `n` points uniformly distributed over the surface (area-weighted), with unit normals.
    pub fn sample_surface(&self, n: usize, rng: &mut Rng) -> Vec<(Vec3, Vec3)> {
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0f64;
        for t in 0..self.triangles.len() {
            total += 0.5 * self.face_normal(t).length() as f64;
            cumulative.push(total);
        }
        if total == 0.0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let target = rng.next_f32() as f64 * total;
                let t = cumulative
                    .partition_point(|&c| c < target)
                    .min(self.triangles.len() - 1);
                let [a, b, c] = self.corners(t);
                let (mut u, mut v) = (rng.next_f32(), rng.next_f32());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                (
                    a + (b - a) * u + (c - a) * v,
                    self.face_normal(t).normalize_or_zero(),
                )
            })
            .collect()
    }

    /// Append another mesh (materials are appended and re-indexed).
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.positions.len() as u32;
        let material_base = self.materials.len().max(1) as u32;
        if self.materials.is_empty() {
            self.materials.push(Material::default());
        }
        let own_triangles = self.triangles.len();
        if self.material.is_empty() {
            self.material = vec![0; own_triangles];
        }
        let own_colors = self.colors.take();
        self.colors = match (own_colors, &other.colors) {
            (None, None) => None,
            (a, b) => {
                let mut c = a.unwrap_or_else(|| vec![[1.0; 3]; self.positions.len()]);
                c.extend(
                    b.clone()
                        .unwrap_or_else(|| vec![[1.0; 3]; other.positions.len()]),
                );
                Some(c)
            }
        };
        let own_uvs = self.uvs.take();
        self.uvs = match (own_uvs, &other.uvs) {
            (None, None) => None,
            (a, b) => {
                let mut u = a.unwrap_or_else(|| vec![[Vec2::ZERO; 3]; own_triangles]);
                u.extend(
                    b.clone()
                        .unwrap_or_else(|| vec![[Vec2::ZERO; 3]; other.triangles.len()]),
                );
                Some(u)
            }
        };
        self.positions.extend_from_slice(&other.positions);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
        let other_materials = if other.materials.is_empty() {
            vec![Material::default()]
        } else {
            other.materials.clone()
        };
        self.materials.extend(other_materials);
        self.material.extend(
            (0..other.triangles.len())
                .map(|t| material_base + other.material.get(t).copied().unwrap_or(0)),
        );
    }
}

/// 64-bit FNV-1a, for content hashes that must not change between builds.
pub(crate) struct Fnv(pub(crate) u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    pub(crate) fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// A box with the given half extents centred at the origin, outward-wound.
pub fn cuboid(half_extents: Vec3) -> TriMesh {
    let positions: Vec<Vec3> = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            ) * half_extents
        })
        .collect();
    let quads = [
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
    ];
    let triangles = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    TriMesh::new(positions, triangles)
}

/// Load a mesh file by its extension: OBJ or STL only, so that a file that other files name
/// (a URDF's meshes) can never be a URDF again and recurse. Callers attach the naming file and
/// field to the error.
pub fn load_file(path: &std::path::Path) -> crate::error::Result<TriMesh> {
    match mesh_format(path)? {
        MeshFormat::Obj => obj::load(path),
        MeshFormat::Stl => stl::load(path),
    }
}

/// Parse a mesh file's bytes by `path`'s extension, OBJ (geometry only: its MTL is not read)
/// or STL: a mesh handed over by something other than the file system (a Bevy asset reader).
pub fn parse_file(path: &std::path::Path, bytes: &[u8]) -> crate::error::Result<TriMesh> {
    match mesh_format(path)? {
        MeshFormat::Obj => obj::parse_geometry(path, &String::from_utf8_lossy(bytes)),
        MeshFormat::Stl => stl::parse(path, bytes),
    }
}

enum MeshFormat {
    Obj,
    Stl,
}

fn mesh_format(path: &std::path::Path) -> crate::error::Result<MeshFormat> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match extension.as_str() {
        "obj" => Ok(MeshFormat::Obj),
        "stl" => Ok(MeshFormat::Stl),
        other => Err(crate::error::Error::invalid(
            "",
            format!(
                "{}: unsupported mesh format {other:?} (OBJ or STL)",
                path.display()
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_is_closed_and_outward() {
        let m = cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert!(m.is_watertight());
        assert!((m.volume() - 0.048).abs() < 1e-6);
        assert!((m.surface_area() - 0.88).abs() < 1e-5);
        let mut open = m.clone();
        open.triangles.pop();
        assert!(!open.is_watertight());
        let mut flipped = m.clone();
        flipped.triangles[0].swap(1, 2);
        assert!(!flipped.is_watertight());
    }

    #[test]
    fn surface_samples_lie_on_the_surface() {
        let m = cuboid(Vec3::splat(0.5));
        let mut rng = Rng::new(1);
        let samples = m.sample_surface(500, &mut rng);
        assert_eq!(samples.len(), 500);
        for (p, n) in samples {
            assert!((p.abs().max_element() - 0.5).abs() < 1e-5);
            assert!((n.length() - 1.0).abs() < 1e-5);
            assert!(n.dot(p) > 0.0, "normals point outwards");
        }
    }

    #[test]
    fn colours_combine_material_texture_and_vertex() {
        let mut m = TriMesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::Y], vec![[0, 1, 2]]);
        m.materials = vec![Material {
            name: "m".into(),
            color: [0.5, 1.0, 1.0],
            texture: None,
        }];
        m.colors = Some(vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let c = m.color_at(0, 0.0, 0.0);
        assert_eq!(c, [0.5, 0.0, 0.0]);
        let c = m.color_at(0, 0.5, 0.5);
        assert_eq!(c, [0.0, 0.5, 0.5]);
        let mut a = cuboid(Vec3::ONE);
        let h = a.content_hash();
        a.append(&m);
        assert_ne!(a.content_hash(), h);
        assert_eq!(a.triangles.len(), 13);
        assert_eq!(a.material.len(), 13);
        assert_eq!(a.color_at(12, 0.0, 0.0), [0.5, 0.0, 0.0]);
    }
}
