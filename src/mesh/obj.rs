//! Wavefront OBJ with MTL materials: `v` (optionally with `r g b` vertex colour), `vt`, `f`
//! (polygons, fan-triangulated; `v`, `v/vt`, `v//vn`, `v/vt/vn`, negative indices), `usemtl`,
//! `mtllib`; in MTL, `newmtl`, `Kd` and `map_Kd`. Errors name the file and line.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Vec2, Vec3};

use super::{Material, Texture, TriMesh};
use crate::error::{Error, Result};

fn parse_error(path: &Path, line: usize, message: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line,
        column: 0,
        field: String::new(),
        message: message.into(),
    }
}

fn numbers(path: &Path, line: usize, tokens: &[&str], what: &str) -> Result<Vec<f32>> {
    tokens
        .iter()
        .map(|t| {
            t.parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    parse_error(path, line, format!("{what}: {t:?} is not a finite number"))
                })
        })
        .collect()
}

/// Load an OBJ file with its MTL materials and textures (paths relative to the OBJ).
pub fn load(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let bytes = crate::io::read(path)?;
    let text = String::from_utf8_lossy(&bytes);
    let folder = path.parent().unwrap_or(Path::new("")).to_path_buf();
    parse(path, &text, |name| load_mtl(&folder.join(name)))
}

/// Parse OBJ text; `mtllib` lines are resolved through `load_materials`.
pub fn parse(
    path: &Path,
    text: &str,
    mut load_materials: impl FnMut(&str) -> Result<Vec<Material>>,
) -> Result<TriMesh> {
    let mut positions = Vec::new();
    let mut colors: Vec<Option<[f32; 3]>> = Vec::new();
    let mut texcoords: Vec<Vec2> = Vec::new();
    let mut triangles = Vec::new();
    let mut corner_uvs: Vec<[Vec2; 3]> = Vec::new();
    let mut any_uv = false;
    let mut material_of_face = Vec::new();
    let mut library: HashMap<String, Material> = HashMap::new();
    let mut materials: Vec<Material> = Vec::new();
    let mut material_index: HashMap<String, u32> = HashMap::new();
    let mut current: Option<u32> = None;

    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut tokens = content.split_whitespace();
        let Some(keyword) = tokens.next() else {
            continue;
        };
        let rest: Vec<&str> = tokens.collect();
        match keyword {
            "v" => {
                let v = numbers(path, line, &rest, "vertex")?;
                match v.len() {
                    3 | 4 => colors.push(None),
                    6 | 7 => colors.push(Some([v[3], v[4], v[5]])),
                    k => {
                        return Err(parse_error(
                            path,
                            line,
                            format!(
                                "vertex needs 3 coordinates (optionally + r g b), got {k} numbers"
                            ),
                        ));
                    }
                }
                positions.push(Vec3::new(v[0], v[1], v[2]));
            }
            "vt" => {
                let v = numbers(path, line, &rest, "texture coordinate")?;
                if v.is_empty() {
                    return Err(parse_error(path, line, "vt needs at least one coordinate"));
                }
                texcoords.push(Vec2::new(v[0], v.get(1).copied().unwrap_or(0.0)));
            }
            "f" => {
                if rest.len() < 3 {
                    return Err(parse_error(
                        path,
                        line,
                        format!("a face needs at least 3 corners, got {}", rest.len()),
                    ));
                }
                let corners = rest
                    .iter()
                    .map(|c| face_corner(path, line, c, positions.len(), texcoords.len()))
                    .collect::<Result<Vec<_>>>()?;
                let material = match current {
                    Some(m) => m,
                    None => *material_index.entry(String::new()).or_insert_with(|| {
                        materials.push(Material::default());
                        (materials.len() - 1) as u32
                    }),
                };
                for k in 1..corners.len() - 1 {
                    let tri = [corners[0], corners[k], corners[k + 1]];
                    triangles.push(tri.map(|c| c.0));
                    any_uv |= tri.iter().any(|c| c.1.is_some());
                    corner_uvs.push(tri.map(|c| c.1.map_or(Vec2::ZERO, |i| texcoords[i])));
                    material_of_face.push(material);
                }
            }
            "mtllib" => {
                let name = rest.join(" ");
                for m in load_materials(&name)? {
                    library.insert(m.name.clone(), m);
                }
            }
            "usemtl" => {
                let name = rest.join(" ");
                let material = library.get(&name).cloned().ok_or_else(|| {
                    parse_error(
                        path,
                        line,
                        format!("usemtl {name:?}: no such material in the loaded mtllib files"),
                    )
                })?;
                current = Some(*material_index.entry(name).or_insert_with(|| {
                    materials.push(material);
                    (materials.len() - 1) as u32
                }));
            }
            "vn" | "o" | "g" | "s" | "l" | "p" => {}
            other => {
                return Err(parse_error(
                    path,
                    line,
                    format!("unknown OBJ statement {other:?}"),
                ));
            }
        }
    }
    if triangles.is_empty() {
        return Err(parse_error(path, 0, "no faces: the file holds no mesh"));
    }
    let has_colors = colors.iter().any(Option::is_some);
    if has_colors {
        // Vertex colours carry the appearance: an unnamed material must not darken them.
        if let Some(&m) = material_index.get("") {
            materials[m as usize].color = [1.0; 3];
        }
    }
    Ok(TriMesh {
        positions,
        triangles,
        colors: has_colors.then(|| colors.into_iter().map(|c| c.unwrap_or([1.0; 3])).collect()),
        material: material_of_face,
        materials,
        uvs: any_uv.then_some(corner_uvs),
    })
}

/// One `v/vt/vn` corner: (vertex index, texture coordinate index), 0-based and checked.
fn face_corner(
    path: &Path,
    line: usize,
    token: &str,
    vertices: usize,
    texcoords: usize,
) -> Result<(u32, Option<usize>)> {
    let mut parts = token.split('/');
    let resolve = |s: &str, count: usize, what: &str| -> Result<usize> {
        let i: i64 = s.parse().map_err(|_| {
            parse_error(
                path,
                line,
                format!("face corner {token:?}: {what} index {s:?} is not an integer"),
            )
        })?;
        let resolved = if i < 0 { count as i64 + i } else { i - 1 };
        if resolved < 0 || resolved >= count as i64 {
            return Err(parse_error(
                path,
                line,
                format!("face corner {token:?}: {what} index {i} is out of range (1..={count})"),
            ));
        }
        Ok(resolved as usize)
    };
    let v = resolve(parts.next().unwrap_or(""), vertices, "vertex")?;
    let vt = match parts.next() {
        Some(s) if !s.is_empty() => Some(resolve(s, texcoords, "texture")?),
        _ => None,
    };
    Ok((v as u32, vt))
}

/// Load an MTL file: `newmtl`, `Kd`, `map_Kd` (texture relative to the MTL).
pub fn load_mtl(path: &Path) -> Result<Vec<Material>> {
    let bytes = crate::io::read(path)?;
    let text = String::from_utf8_lossy(&bytes);
    let folder = path.parent().unwrap_or(Path::new("")).to_path_buf();
    let mut out: Vec<Material> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let mut tokens = content.split_whitespace();
        let Some(keyword) = tokens.next() else {
            continue;
        };
        let rest: Vec<&str> = tokens.collect();
        let current = |out: &mut Vec<Material>| -> Result<usize> {
            if out.is_empty() {
                Err(parse_error(
                    path,
                    line,
                    format!("{keyword} before any newmtl"),
                ))
            } else {
                Ok(out.len() - 1)
            }
        };
        match keyword {
            "newmtl" => out.push(Material {
                name: rest.join(" "),
                color: [1.0; 3],
                texture: None,
            }),
            "Kd" => {
                let i = current(&mut out)?;
                let v = numbers(path, line, &rest, "Kd")?;
                if v.len() != 3 {
                    return Err(parse_error(
                        path,
                        line,
                        format!("Kd needs 3 numbers, got {}", v.len()),
                    ));
                }
                out[i].color = [v[0], v[1], v[2]];
            }
            "map_Kd" => {
                let i = current(&mut out)?;
                // Options such as `-s 1 1 1` come first; the file name is last.
                let name = rest
                    .last()
                    .ok_or_else(|| parse_error(path, line, "map_Kd without a file name"))?;
                let texture_path = folder.join(name);
                let texture = load_texture(&texture_path).map_err(|e| {
                    parse_error(
                        path,
                        line,
                        format!("map_Kd {}: {e}", texture_path.display()),
                    )
                })?;
                out[i].texture = Some(Arc::new(texture));
            }
            _ => {}
        }
    }
    Ok(out)
}

fn load_texture(path: &Path) -> std::result::Result<Texture, String> {
    let image = image::open(path).map_err(|e| e.to_string())?.to_rgb8();
    Ok(Texture {
        width: image.width(),
        height: image.height(),
        pixels: image
            .pixels()
            .map(|p| p.0.map(|c| c as f32 / 255.0))
            .collect(),
    })
}

/// Write a mesh as OBJ (vertex colours as `v x y z r g b`), with an MTL and texture PNGs
/// beside it when it has named or textured materials. All files are written atomically.
pub fn save(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let path = path.as_ref();
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("mesh")
        .to_string();
    let needs_mtl = mesh
        .materials
        .iter()
        .any(|m| m.texture.is_some() || m.name != Material::default().name);
    let mut obj = String::new();
    let mut mtl = String::new();
    if needs_mtl {
        let _ = writeln!(obj, "mtllib {stem}.mtl");
        for (i, m) in mesh.materials.iter().enumerate() {
            let name = material_name(i, m);
            let _ = writeln!(
                mtl,
                "newmtl {name}\nKd {} {} {}",
                m.color[0], m.color[1], m.color[2]
            );
            if let Some(texture) = &m.texture {
                let file = format!("{stem}_{name}.png");
                save_texture(&path.with_file_name(&file), texture)?;
                let _ = writeln!(mtl, "map_Kd {file}");
            }
        }
    }
    for (i, p) in mesh.positions.iter().enumerate() {
        match &mesh.colors {
            Some(c) => {
                let c = c[i];
                let _ = writeln!(obj, "v {} {} {} {} {} {}", p.x, p.y, p.z, c[0], c[1], c[2]);
            }
            None => {
                let _ = writeln!(obj, "v {} {} {}", p.x, p.y, p.z);
            }
        }
    }
    if let Some(uvs) = &mesh.uvs {
        for corner in uvs.iter().flatten() {
            let _ = writeln!(obj, "vt {} {}", corner.x, corner.y);
        }
    }
    let mut last_material = None;
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let m = mesh.material.get(t).copied().unwrap_or(0);
        if needs_mtl && last_material != Some(m) {
            let name = material_name(m as usize, &mesh.materials[m as usize]);
            let _ = writeln!(obj, "usemtl {name}");
            last_material = Some(m);
        }
        if mesh.uvs.is_some() {
            let _ = writeln!(
                obj,
                "f {}/{} {}/{} {}/{}",
                tri[0] + 1,
                3 * t + 1,
                tri[1] + 1,
                3 * t + 2,
                tri[2] + 1,
                3 * t + 3
            );
        } else {
            let _ = writeln!(obj, "f {} {} {}", tri[0] + 1, tri[1] + 1, tri[2] + 1);
        }
    }
    if needs_mtl {
        crate::io::write_bytes_atomic(path.with_file_name(format!("{stem}.mtl")), mtl.as_bytes())?;
    }
    crate::io::write_atomic(path, |w| w.write_all(obj.as_bytes()))
}

fn material_name(i: usize, m: &Material) -> String {
    let clean: String = m
        .name
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if clean.is_empty() {
        format!("material{i}")
    } else {
        clean
    }
}

fn save_texture(path: &PathBuf, texture: &Texture) -> Result<()> {
    let bytes: Vec<u8> = texture
        .pixels
        .iter()
        .flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
        .collect();
    let image =
        image::RgbImage::from_raw(texture.width, texture.height, bytes).expect("texture size");
    let mut png = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: path.clone(),
            message: e.to_string(),
        })?;
    crate::io::write_bytes_atomic(path, png.get_ref())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::cuboid;

    fn temp(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-obj-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn round_trip_with_colours_materials_and_textures() {
        let dir = temp("roundtrip");
        let mut mesh = cuboid(Vec3::new(0.1, 0.2, 0.3));
        mesh.colors = Some((0..8).map(|i| [i as f32 / 8.0, 0.5, 1.0]).collect());
        mesh.materials = vec![
            Material {
                name: "red".into(),
                color: [1.0, 0.0, 0.0],
                texture: None,
            },
            Material {
                name: "checker".into(),
                color: [1.0, 1.0, 1.0],
                texture: Some(Arc::new(Texture {
                    width: 2,
                    height: 2,
                    pixels: vec![[0.0; 3], [1.0; 3], [1.0; 3], [0.0; 3]],
                })),
            },
        ];
        mesh.material = (0..12).map(|t| (t % 2) as u32).collect();
        mesh.uvs = Some(
            (0..12)
                .map(|t| [Vec2::ZERO, Vec2::new(t as f32 / 12.0, 0.0), Vec2::ONE])
                .collect(),
        );
        save(dir.join("box.obj"), &mesh).unwrap();
        let back = load(dir.join("box.obj")).unwrap();
        assert_eq!(back.positions, mesh.positions);
        assert_eq!(back.triangles, mesh.triangles);
        assert_eq!(back.colors, mesh.colors);
        assert_eq!(back.material, mesh.material);
        assert_eq!(back.uvs, mesh.uvs);
        assert_eq!(
            back.materials[1].texture.as_ref().unwrap().pixels,
            mesh.materials[1].texture.as_ref().unwrap().pixels
        );
        assert!(back.is_watertight());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn polygons_and_negative_indices() {
        let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n";
        let m = parse(Path::new("q.obj"), text, |_| Ok(vec![])).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn bad_files_name_file_and_line() {
        let no_mtl = |_: &str| Ok(vec![]);
        let err = parse(Path::new("bad.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 9\n", no_mtl)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("bad.obj:3:") && err.contains("out of range"),
            "{err}"
        );
        let err = parse(Path::new("bad.obj"), "v 0 0 zero\n", no_mtl)
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("bad.obj:1:"), "{err}");
        let err = parse(Path::new("bad.obj"), "v 0 0 0\n", no_mtl)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no faces"), "{err}");
        let err = parse(
            Path::new("bad.obj"),
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl nope\nf 1 2 3\n",
            no_mtl,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.starts_with("bad.obj:4:") && err.contains("nope"),
            "{err}"
        );

        let dir = temp("missing-texture");
        std::fs::write(
            dir.join("m.mtl"),
            "newmtl skin\nKd 1 1 1\nmap_Kd skin.png\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("m.obj"),
            "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl skin\nf 1 2 3\n",
        )
        .unwrap();
        let err = load(dir.join("m.obj")).unwrap_err().to_string();
        assert!(
            err.contains("m.mtl:3:") && err.contains("skin.png"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
