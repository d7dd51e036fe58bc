//! STL meshes, binary or ASCII; corners with identical coordinates are merged so that closed
//! STL models come out watertight.

use std::collections::HashMap;
use std::path::Path;

use glam::Vec3;

use super::TriMesh;
use crate::error::{Error, Result};

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        column: 0,
        field: String::new(),
        message: message.into(),
    }
}

/// Load an STL file.
pub fn load(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let bytes = crate::io::read(path)?;
    let corners = if is_binary(&bytes) {
        binary(path, &bytes)?
    } else {
        ascii(path, &bytes)?
    };
    if corners.is_empty() {
        return Err(bad(path, "no triangles"));
    }
    let mut index: HashMap<[u32; 3], u32> = HashMap::new();
    let mut positions = Vec::new();
    let triangles = corners
        .chunks_exact(3)
        .map(|tri| {
            std::array::from_fn(|k| {
                let p = tri[k];
                *index
                    .entry(p.to_array().map(f32::to_bits))
                    .or_insert_with(|| {
                        positions.push(p);
                        (positions.len() - 1) as u32
                    })
            })
        })
        .collect();
    Ok(TriMesh::new(positions, triangles))
}

fn is_binary(bytes: &[u8]) -> bool {
    if bytes.len() < 84 {
        return false;
    }
    let count = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
    bytes.len() == 84 + count * 50
}

fn binary(path: &Path, bytes: &[u8]) -> Result<Vec<Vec3>> {
    let count = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
    let f = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let mut out = Vec::with_capacity(3 * count);
    for t in 0..count {
        let base = 84 + 50 * t + 12;
        for k in 0..3 {
            let o = base + 12 * k;
            let p = Vec3::new(f(o), f(o + 4), f(o + 8));
            if !p.is_finite() {
                return Err(bad(path, format!("triangle {t} has a non-finite vertex")));
            }
            out.push(p);
        }
    }
    Ok(out)
}

fn ascii(path: &Path, bytes: &[u8]) -> Result<Vec<Vec3>> {
    let text = std::str::from_utf8(bytes).map_err(|_| {
        bad(
            path,
            "neither binary STL (size does not match its triangle count) nor ASCII STL",
        )
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err(bad(
            path,
            "neither binary STL (size does not match its triangle count) nor ASCII STL",
        ));
    }
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut tokens = line.split_whitespace();
        if tokens.next() == Some("vertex") {
            let v: Vec<f32> = tokens.filter_map(|t| t.parse().ok()).collect();
            if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                return Err(Error::Parse {
                    path: path.to_path_buf(),
                    line: n + 1,
                    column: 0,
                    field: String::new(),
                    message: "vertex needs 3 finite numbers".into(),
                });
            }
            out.push(Vec3::new(v[0], v[1], v[2]));
        }
    }
    if out.len() % 3 != 0 {
        return Err(bad(
            path,
            format!("{} vertices do not make whole triangles", out.len()),
        ));
    }
    Ok(out)
}
