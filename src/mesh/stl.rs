//! STL meshes, binary or ASCII; corners with identical coordinates are merged so that closed
//! STL models come out watertight. Coordinates must be finite and within
//! [`MAX_COORDINATE`]; a binary header's triangle count is checked against the file's size and
//! [`MAX_TRIANGLES`] before anything is allocated.

use std::collections::HashMap;
use std::path::Path;

use glam::Vec3;

use super::TriMesh;
use super::obj::{MAX_COORDINATE, MAX_MESH_FILE_BYTES, MAX_TRIANGLES, column};
use crate::error::{Error, Result};

/// Bytes before a binary STL's first triangle: an 80-byte header and a 32-bit count.
const BINARY_HEADER: usize = 84;
/// Bytes per binary triangle: normal, three corners, attribute count.
const BINARY_TRIANGLE: usize = 50;

fn bad(path: &Path, line: usize, column: usize, field: &str, message: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line,
        column,
        field: field.to_string(),
        message: message.into(),
    }
}

/// `mesh` as ASCII STL text (facet normals left 0, as readers recompute them), solid `name`.
pub fn to_ascii(mesh: &TriMesh, name: &str) -> String {
    let mut text = format!("solid {name}\n");
    for t in &mesh.triangles {
        text.push_str("  facet normal 0 0 0\n    outer loop\n");
        for &i in t {
            let p = mesh.positions[i as usize];
            text.push_str(&format!("      vertex {} {} {}\n", p.x, p.y, p.z));
        }
        text.push_str("    endloop\n  endfacet\n");
    }
    text.push_str(&format!("endsolid {name}\n"));
    text
}

/// Load an STL file.
pub fn load(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let bytes = crate::io::read_limited(path, MAX_MESH_FILE_BYTES)?;
    parse(path, &bytes)
}

/// Parse STL bytes, binary or ASCII; errors name `path`.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<TriMesh> {
    let corners = match binary_count(bytes) {
        Some(count) if fits_exactly(bytes, count) => binary(path, bytes, count)?,
        _ if is_ascii(bytes) => ascii(path, bytes)?,
        Some(count) => return Err(wrong_size(path, bytes, count)),
        None => {
            return Err(bad(
                path,
                0,
                0,
                "",
                format!(
                    "neither ASCII STL (no leading \"solid\") nor binary STL ({} bytes is shorter than its {BINARY_HEADER}-byte header)",
                    bytes.len()
                ),
            ));
        }
    };
    if corners.is_empty() {
        return Err(bad(path, 0, 0, "", "no triangles"));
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

/// The triangle count a binary header declares; `None` when the file is shorter than one.
fn binary_count(bytes: &[u8]) -> Option<u64> {
    let word: [u8; 4] = bytes.get(80..BINARY_HEADER)?.try_into().ok()?;
    Some(u64::from(u32::from_le_bytes(word)))
}

fn binary_size(count: u64) -> u64 {
    BINARY_HEADER as u64 + BINARY_TRIANGLE as u64 * count
}

fn fits_exactly(bytes: &[u8], count: u64) -> bool {
    bytes.len() as u64 == binary_size(count)
}

fn is_ascii(bytes: &[u8]) -> bool {
    std::str::from_utf8(bytes).is_ok_and(|t| t.trim_start().starts_with("solid"))
}

/// A binary header whose count does not match the file: refused, not allocated for.
fn wrong_size(path: &Path, bytes: &[u8], count: u64) -> Error {
    let holds = bytes.len().saturating_sub(BINARY_HEADER) / BINARY_TRIANGLE;
    bad(
        path,
        0,
        0,
        "triangle count",
        format!(
            "the binary header claims {count} triangles ({} bytes), but the file has {} bytes ({holds} triangles); nor is it ASCII STL (no leading \"solid\")",
            binary_size(count),
            bytes.len()
        ),
    )
}

fn binary(path: &Path, bytes: &[u8], count: u64) -> Result<Vec<Vec3>> {
    if count > MAX_TRIANGLES as u64 {
        return Err(bad(
            path,
            0,
            0,
            "triangle count",
            format!("{count} triangles; a mesh file may hold at most {MAX_TRIANGLES}"),
        ));
    }
    let body = bytes.get(BINARY_HEADER..).unwrap_or(&[]);
    let mut out = Vec::with_capacity(3 * body.len() / BINARY_TRIANGLE);
    for (t, triangle) in body.chunks_exact(BINARY_TRIANGLE).enumerate() {
        for k in 0..3 {
            // Corners follow the 12-byte normal, 12 bytes each: all within the 50-byte chunk.
            let o = 12 + 12 * k;
            let f = |at: usize| {
                f32::from_le_bytes([
                    triangle[at],
                    triangle[at + 1],
                    triangle[at + 2],
                    triangle[at + 3],
                ])
            };
            let p = Vec3::new(f(o), f(o + 4), f(o + 8));
            check_corner(p).map_err(|message| {
                bad(path, 0, 0, &format!("triangle[{t}].vertex[{k}]"), message)
            })?;
            out.push(p);
        }
    }
    Ok(out)
}

fn check_corner(p: Vec3) -> std::result::Result<(), String> {
    if !p.is_finite() {
        Err(format!("coordinates must be finite, got {p}"))
    } else if p.abs().max_element() > MAX_COORDINATE {
        Err(format!(
            "coordinates must lie within ±{MAX_COORDINATE}, got {p}"
        ))
    } else {
        Ok(())
    }
}

fn ascii(path: &Path, bytes: &[u8]) -> Result<Vec<Vec3>> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| bad(path, 0, 0, "", format!("not UTF-8 text: {e}")))?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut tokens = line.split_whitespace();
        if tokens.next() != Some("vertex") {
            continue;
        }
        if out.len() >= 3 * MAX_TRIANGLES {
            return Err(bad(
                path,
                n + 1,
                1,
                "",
                format!(
                    "more than {MAX_TRIANGLES} triangles; a mesh file may hold at most {MAX_TRIANGLES}"
                ),
            ));
        }
        let rest: Vec<&str> = tokens.collect();
        let mut v = [0.0f32; 3];
        if rest.len() != 3 {
            return Err(bad(
                path,
                n + 1,
                1,
                "vertex",
                format!("needs 3 numbers, got {}", rest.len()),
            ));
        }
        for (k, token) in rest.iter().enumerate() {
            let column = column(line, token);
            let field = format!("vertex.{}", ["x", "y", "z"][k]);
            v[k] = token
                .parse::<f32>()
                .ok()
                .filter(|c| c.is_finite())
                .ok_or_else(|| {
                    bad(
                        path,
                        n + 1,
                        column,
                        &field,
                        format!("{token:?} is not a finite number"),
                    )
                })?;
            if v[k].abs() > MAX_COORDINATE {
                return Err(bad(
                    path,
                    n + 1,
                    column,
                    &field,
                    format!("{token} is outside ±{MAX_COORDINATE}"),
                ));
            }
        }
        out.push(Vec3::from_array(v));
    }
    if out.len() % 3 != 0 {
        return Err(bad(
            path,
            0,
            0,
            "",
            format!("{} vertices do not make whole triangles", out.len()),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-stl-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn binary_stl(count: u32, triangles: &[[Vec3; 3]]) -> Vec<u8> {
        let mut bytes = vec![0u8; 80];
        bytes.extend(count.to_le_bytes());
        for tri in triangles {
            bytes.extend([0u8; 12]);
            for p in tri {
                for c in p.to_array() {
                    bytes.extend(c.to_le_bytes());
                }
            }
            bytes.extend([0u8; 2]);
        }
        bytes
    }

    const TRIANGLE: [Vec3; 3] = [Vec3::ZERO, Vec3::X, Vec3::Y];

    #[test]
    fn binary_and_ascii_load() {
        let dir = temp("ok");
        std::fs::write(dir.join("b.stl"), binary_stl(1, &[TRIANGLE])).unwrap();
        let mesh = load(dir.join("b.stl")).unwrap();
        assert_eq!((mesh.positions.len(), mesh.triangles.len()), (3, 1));
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n\
                     vertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        std::fs::write(dir.join("a.stl"), ascii).unwrap();
        assert_eq!(load(dir.join("a.stl")).unwrap().positions, TRIANGLE);
        // What `to_ascii` writes reads back as the mesh it was.
        let cube = crate::mesh::cuboid(Vec3::new(0.1, 0.02, 0.03));
        std::fs::write(dir.join("cube.stl"), to_ascii(&cube, "cube")).unwrap();
        let back = load(dir.join("cube.stl")).unwrap();
        assert_eq!(back.triangles.len(), cube.triangles.len());
        assert_eq!(back.bounds(), cube.bounds());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_count_claiming_more_than_the_file_holds_is_refused_unallocated() {
        let dir = temp("claims");
        std::fs::write(dir.join("c.stl"), binary_stl(u32::MAX, &[TRIANGLE])).unwrap();
        let err = load(dir.join("c.stl")).unwrap_err().to_string();
        assert!(
            err.contains("c.stl") && err.contains("claims 4294967295 triangles"),
            "{err}"
        );
        std::fs::write(dir.join("short.stl"), [1u8; 20]).unwrap();
        let err = load(dir.join("short.stl")).unwrap_err().to_string();
        assert!(err.contains("shorter than"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_coordinates_name_the_triangle_or_line_and_column() {
        let dir = temp("nan");
        let nan = [Vec3::ZERO, Vec3::new(0.0, f32::NAN, 0.0), Vec3::Y];
        std::fs::write(dir.join("n.stl"), binary_stl(2, &[TRIANGLE, nan])).unwrap();
        let err = load(dir.join("n.stl")).unwrap_err().to_string();
        assert!(
            err.contains("triangle[1].vertex[1]: coordinates must be finite"),
            "{err}"
        );
        let far = [Vec3::ZERO, Vec3::X, Vec3::splat(1e9)];
        std::fs::write(dir.join("f.stl"), binary_stl(1, &[far])).unwrap();
        let err = load(dir.join("f.stl")).unwrap_err().to_string();
        assert!(err.contains("triangle[0].vertex[2]"), "{err}");
        for (text, expected) in [
            ("solid s\n  vertex 0 nan 0\n", "a.stl:2:12: vertex.y:"),
            ("solid s\n  vertex 0 0 x\n", "a.stl:2:14: vertex.z:"),
            (
                "solid s\n  vertex 0 0\n",
                "a.stl:2:1: vertex: needs 3 numbers",
            ),
            (
                "solid s\n  vertex 0 0 0 0\n",
                "a.stl:2:1: vertex: needs 3 numbers",
            ),
        ] {
            std::fs::write(dir.join("a.stl"), text).unwrap();
            let err = load(dir.join("a.stl")).unwrap_err().to_string();
            assert!(err.contains(expected), "{err} (expected {expected})");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
