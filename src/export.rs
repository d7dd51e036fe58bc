//! 3D outputs in files other tools read: voxel grids as NumPy `.npy` (with a JSON sidecar
//! giving the grid's placement), point clouds and meshes as binary PLY. Every file is written
//! atomically.

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::camera::Camera;
use crate::error::Result;
use crate::mesh::TriMesh;
use crate::occupancy::DensityGrid;
use crate::render::RenderedImage;

/// Where a voxel grid sits: voxel `[x, y, z]` is centred at `origin + spacing·[x, y, z]` (world
/// frame, metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VoxelGridInfo {
    /// Centre of voxel `[0, 0, 0]`, world frame, metres.
    pub origin: [f32; 3],
    /// Distance between neighbouring voxel centres, metres.
    pub spacing: f32,
    /// `[nx, ny, nz]`; the `.npy` array has this shape (Fortran order, so `a[x, y, z]`).
    pub shape: [usize; 3],
    /// Density (1/m) above which a voxel is occupied.
    pub threshold: f32,
}

/// A `.npy` file (format 1.0) of unsigned bytes with `shape`, x fastest (Fortran order).
pub fn npy_u8(shape: [usize; 3], data: &[u8]) -> Vec<u8> {
    assert_eq!(data.len(), shape.iter().product::<usize>());
    let mut header = format!(
        "{{'descr': '|u1', 'fortran_order': True, 'shape': ({}, {}, {}), }}",
        shape[0], shape[1], shape[2]
    );
    // Magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat(total.next_multiple_of(64) - total));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Voxel occupancy of `grid` at `threshold` to `path` (`.npy`) and `path` with `.json`, both
/// or neither: an array without its placement cannot be read.
pub fn save_voxels(
    path: impl AsRef<Path>,
    grid: &DensityGrid,
    threshold: f32,
) -> Result<VoxelGridInfo> {
    let path = path.as_ref();
    let info = VoxelGridInfo {
        origin: grid.grid.origin.to_array(),
        spacing: grid.grid.spacing,
        shape: grid.grid.dims,
        threshold,
    };
    let mut outputs = crate::io::OutputSet::new();
    outputs.write_bytes(path, &npy_u8(grid.grid.dims, &grid.occupancy(threshold)))?;
    outputs.write_json(path.with_extension("json"), &info)?;
    outputs.commit()?;
    Ok(info)
}

fn ply_header(vertices: usize, faces: Option<usize>, colors: bool) -> String {
    let mut h = format!(
        "ply\nformat binary_little_endian 1.0\ncomment nerfgrasp\nelement vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n"
    );
    if colors {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if let Some(f) = faces {
        h.push_str(&format!(
            "element face {f}\nproperty list uchar uint vertex_indices\n"
        ));
    }
    h.push_str("end_header\n");
    h
}

fn push_vertex(out: &mut Vec<u8>, p: Vec3, color: Option<[f32; 3]>) {
    for v in p.to_array() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    if let Some(c) = color {
        out.extend(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
    }
}

/// A coloured point cloud as binary PLY.
pub fn save_ply_points(path: impl AsRef<Path>, points: &[(Vec3, [f32; 3])]) -> Result<()> {
    let mut out = ply_header(points.len(), None, true).into_bytes();
    for &(p, c) in points {
        push_vertex(&mut out, p, Some(c));
    }
    crate::io::write_bytes_atomic(path, &out)
}

/// A triangle mesh (with its vertex colours, if any) as binary PLY.
pub fn save_ply_mesh(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let colors = mesh.colors.as_ref();
    let mut out = ply_header(
        mesh.positions.len(),
        Some(mesh.triangles.len()),
        colors.is_some(),
    )
    .into_bytes();
    for (i, &p) in mesh.positions.iter().enumerate() {
        push_vertex(&mut out, p, colors.map(|c| c[i]));
    }
    for t in &mesh.triangles {
        out.push(3);
        for v in t {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    crate::io::write_bytes_atomic(path, &out)
}

/// Refuse a mesh file name that is neither `.obj` nor `.ply` (before any work is done).
pub fn check_mesh_path(path: &Path) -> Result<()> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("obj" | "ply") => Ok(()),
        _ => Err(crate::Error::invalid(
            "out",
            format!("{}: a mesh is written as .obj or .ply", path.display()),
        )),
    }
}

/// A mesh as `.obj` or binary `.ply`, by the file's extension.
pub fn save_mesh(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let path = path.as_ref();
    check_mesh_path(path)?;
    if path.extension().is_some_and(|e| e == "ply") {
        save_ply_mesh(path, mesh)
    } else {
        crate::mesh::obj::save(path, mesh)
    }
}

/// Surface points seen by `camera`: each pixel's expected depth along its ray, where the ray's
/// opacity reaches `min_opacity`, coloured by the render. (World frame.)
pub fn points_from_depth(
    camera: &Camera,
    image: &RenderedImage,
    min_opacity: f32,
) -> Vec<(Vec3, [f32; 3])> {
    let rays = camera.rays();
    (0..image.depth.len())
        .filter(|&i| image.opacity[i] >= min_opacity && image.depth[i] > 0.0)
        .map(|i| {
            (
                rays.origins[i] + rays.directions[i] * image.depth[i],
                image.rgb[i],
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_describes_the_array() {
        let bytes = npy_u8([2, 3, 4], &[1; 24]);
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + len]).unwrap();
        assert!(
            header.contains("'shape': (2, 3, 4)")
                && header.contains("'fortran_order': True")
                && header.ends_with('\n')
        );
        assert_eq!(bytes.len(), 10 + len + 24);
    }

    #[test]
    fn ply_mesh_has_the_declared_sizes() {
        let mesh = crate::mesh::cuboid(Vec3::splat(0.1));
        let dir = std::env::temp_dir().join(format!("nerfgrasp-ply-{}", std::process::id()));
        let path = dir.join("box.ply");
        save_ply_mesh(&path, &mesh).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        let header = std::str::from_utf8(&bytes[..end]).unwrap();
        assert!(header.contains(&format!("element vertex {}", mesh.positions.len())));
        assert_eq!(
            bytes.len() - end,
            mesh.positions.len() * 12 + mesh.triangles.len() * 13
        );
        let _ = std::fs::remove_dir_all(dir);
    }
}
