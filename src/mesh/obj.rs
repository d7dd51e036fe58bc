//! Wavefront OBJ with MTL materials: `v` (optionally with `r g b` vertex colour), `vt`, `f`
//! (polygons, fan-triangulated; `v`, `v/vt`, `v//vn`, `v/vt/vn`, negative indices), `usemtl`,
//! `mtllib`; in MTL, `newmtl`, `Kd` and `map_Kd`. Errors name the file, line, column and
//! field. Every number must be finite, coordinates within [`MAX_COORDINATE`] and colours in
//! [0, 1]; files, vertex and face counts and textures are capped before they are allocated.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Vec2, Vec3};

use super::{Material, Texture, TriMesh};
use crate::error::{Error, Result};

/// Largest mesh or material file read whole, bytes: room for a binary STL of
/// [`MAX_TRIANGLES`] triangles (50 bytes each).
pub const MAX_MESH_FILE_BYTES: u64 = 512 << 20;

/// Most vertices (and, in an OBJ, texture coordinates) one mesh file may define, so that a
/// file cannot make an unbounded allocation.
pub const MAX_VERTICES: usize = 10_000_000;

/// Most triangles one mesh file may define (OBJ polygons count once per fan triangle).
pub const MAX_TRIANGLES: usize = 10_000_000;

/// Largest coordinate magnitude accepted in a mesh file: a kilometre in millimetres, and small
/// enough that areas and volumes stay finite in `f32`.
pub const MAX_COORDINATE: f32 = 1.0e6;

/// Most texture pixels one OBJ model may load in all (each texture is also held to
/// [`MAX_IMAGE_PIXELS`](crate::camera::MAX_IMAGE_PIXELS)): four 4096² textures, 12 bytes a
/// pixel once decoded.
pub const MAX_MODEL_TEXTURE_PIXELS: u64 = 1 << 26;

fn parse_error(path: &Path, line: usize, column: usize, message: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line,
        column,
        field: String::new(),
        message: message.into(),
    }
}

/// 1-based column of `token`, a slice of `line`.
pub(super) fn column(line: &str, token: &str) -> usize {
    let offset = (token.as_ptr() as usize).saturating_sub(line.as_ptr() as usize);
    line.get(..offset).map_or(0, |s| s.chars().count()) + 1
}

/// The numbers of a statement such as `v 1 2 3`, each finite; `names` name the components in
/// the error's field (`v.y`).
fn numbers(
    path: &Path,
    line: usize,
    raw: &str,
    keyword: &str,
    names: &[&str],
    tokens: &[&str],
) -> Result<Vec<f32>> {
    tokens
        .iter()
        .enumerate()
        .map(|(k, t)| {
            t.parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| Error::Parse {
                    path: path.to_path_buf(),
                    line,
                    column: column(raw, t),
                    field: component(keyword, names, k),
                    message: format!("{t:?} is not a finite number"),
                })
        })
        .collect()
}

fn component(keyword: &str, names: &[&str], k: usize) -> String {
    match names.get(k) {
        Some(name) => format!("{keyword}.{name}"),
        None => format!("{keyword}[{k}]"),
    }
}

/// Refuse a number outside `range` at its token.
fn in_range(
    path: &Path,
    line: usize,
    raw: &str,
    (keyword, names): (&str, &[&str]),
    (tokens, values): (&[&str], &[f32]),
    range: std::ops::RangeInclusive<f32>,
) -> Result<()> {
    match values.iter().position(|v| !range.contains(v)) {
        None => Ok(()),
        Some(k) => Err(Error::Parse {
            path: path.to_path_buf(),
            line,
            column: tokens.get(k).map_or(0, |t| column(raw, t)),
            field: component(keyword, names, k),
            message: format!(
                "{} is outside {}..={}",
                values[k],
                range.start(),
                range.end()
            ),
        }),
    }
}

const VERTEX: &[&str] = &["x", "y", "z", "r", "g", "b"];
const TEXCOORD: &[&str] = &["u", "v", "w"];
const RGB: &[&str] = &["r", "g", "b"];

/// Load an OBJ file with its MTL materials and textures (paths relative to the OBJ). Each MTL
/// and texture file is read once, and the model's textures are bounded together.
pub fn load(path: impl AsRef<Path>) -> Result<TriMesh> {
    let path = path.as_ref();
    let bytes = crate::io::read_limited(path, MAX_MESH_FILE_BYTES)?;
    let text = String::from_utf8_lossy(&bytes);
    let folder = path.parent().unwrap_or(Path::new("")).to_path_buf();
    let mut textures = Textures::default();
    let mut libraries: HashMap<PathBuf, Vec<Material>> = HashMap::new();
    parse(path, &text, |name| {
        let file = folder.join(name);
        let key = std::fs::canonicalize(&file).unwrap_or_else(|_| file.clone());
        if let Some(materials) = libraries.get(&key) {
            return Ok(materials.clone());
        }
        let materials = read_mtl(&file, &mut textures)?;
        libraries.insert(key, materials.clone());
        Ok(materials)
    })
}

/// Parse OBJ text; `mtllib` lines are resolved through `load_materials`, once per name.
pub fn parse(
    path: &Path,
    text: &str,
    load_materials: impl FnMut(&str) -> Result<Vec<Material>>,
) -> Result<TriMesh> {
    let mut load_materials = load_materials;
    parse_within(path, text, Caps::FILE, Some(&mut load_materials))
}

/// Parse OBJ text for its geometry alone: `mtllib` and `usemtl` are skipped, so nothing but
/// the text is read (a mesh handed over as bytes, whose colours come from elsewhere).
pub fn parse_geometry(path: &Path, text: &str) -> Result<TriMesh> {
    parse_within(path, text, Caps::FILE, None)
}

/// Reads an `mtllib` by name; `None` where materials are not read at all.
type LoadMaterials<'a> = dyn FnMut(&str) -> Result<Vec<Material>> + 'a;

/// How much one OBJ may define (smaller in tests).
#[derive(Clone, Copy)]
struct Caps {
    vertices: usize,
    triangles: usize,
}

impl Caps {
    const FILE: Caps = Caps {
        vertices: MAX_VERTICES,
        triangles: MAX_TRIANGLES,
    };
}

fn parse_within(
    path: &Path,
    text: &str,
    caps: Caps,
    mut load_materials: Option<&mut LoadMaterials>,
) -> Result<TriMesh> {
    let mut positions = Vec::new();
    let mut colors: Vec<Option<[f32; 3]>> = Vec::new();
    let mut texcoords: Vec<Vec2> = Vec::new();
    let mut triangles = Vec::new();
    let mut corner_uvs: Vec<[Vec2; 3]> = Vec::new();
    let mut any_uv = false;
    let mut material_of_face = Vec::new();
    let mut library: HashMap<String, Material> = HashMap::new();
    let mut libraries_loaded: HashSet<String> = HashSet::new();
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
        let too_many = |what: &str, cap: usize| {
            parse_error(
                path,
                line,
                1,
                format!("more than {cap} {what}; a mesh file may hold at most {cap}"),
            )
        };
        match keyword {
            "v" => {
                if positions.len() >= caps.vertices {
                    return Err(too_many("vertices", caps.vertices));
                }
                let v = numbers(path, line, raw, "v", VERTEX, &rest)?;
                let limit = -MAX_COORDINATE..=MAX_COORDINATE;
                let xyz = v.len().min(3);
                in_range(
                    path,
                    line,
                    raw,
                    ("v", VERTEX),
                    (&rest[..xyz], &v[..xyz]),
                    limit,
                )?;
                match v.len() {
                    3 | 4 => colors.push(None),
                    6 | 7 => {
                        in_range(
                            path,
                            line,
                            raw,
                            ("v", &VERTEX[3..]),
                            (&rest[3..6], &v[3..6]),
                            0.0..=1.0,
                        )?;
                        colors.push(Some([v[3], v[4], v[5]]));
                    }
                    k => {
                        return Err(parse_error(
                            path,
                            line,
                            1,
                            format!(
                                "vertex needs 3 coordinates (optionally + r g b), got {k} numbers"
                            ),
                        ));
                    }
                }
                positions.push(Vec3::new(v[0], v[1], v[2]));
            }
            "vt" => {
                if texcoords.len() >= caps.vertices {
                    return Err(too_many("texture coordinates", caps.vertices));
                }
                let v = numbers(path, line, raw, "vt", TEXCOORD, &rest)?;
                let Some(&u) = v.first() else {
                    return Err(parse_error(
                        path,
                        line,
                        1,
                        "vt needs at least one coordinate",
                    ));
                };
                texcoords.push(Vec2::new(u, v.get(1).copied().unwrap_or(0.0)));
            }
            "f" => {
                if rest.len() < 3 {
                    return Err(parse_error(
                        path,
                        line,
                        1,
                        format!("a face needs at least 3 corners, got {}", rest.len()),
                    ));
                }
                if triangles.len() + (rest.len() - 2) > caps.triangles {
                    return Err(too_many("triangles", caps.triangles));
                }
                let corners = rest
                    .iter()
                    .map(|c| face_corner(path, (line, raw), c, positions.len(), texcoords.len()))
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
                    corner_uvs.push(tri.map(|c| {
                        c.1.and_then(|i| texcoords.get(i).copied())
                            .unwrap_or(Vec2::ZERO)
                    }));
                    material_of_face.push(material);
                }
            }
            "mtllib" | "usemtl" if load_materials.is_none() => {}
            "mtllib" => {
                let name = rest.join(" ");
                if let Some(load_materials) = load_materials.as_mut()
                    && libraries_loaded.insert(name.clone())
                {
                    // The library is named where this file refers to it, its own error after.
                    let materials = load_materials(&name).map_err(|e| {
                        let at = rest.first().map_or(1, |t| column(raw, t));
                        parse_error(path, line, at, format!("mtllib {name:?}: {e}"))
                    })?;
                    for m in materials {
                        library.insert(m.name.clone(), m);
                    }
                }
            }
            "usemtl" => {
                let name = rest.join(" ");
                let material = library.get(&name).cloned().ok_or_else(|| {
                    parse_error(
                        path,
                        line,
                        1,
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
                    1,
                    format!("unknown OBJ statement {other:?}"),
                ));
            }
        }
    }
    if triangles.is_empty() {
        return Err(parse_error(path, 0, 0, "no faces: the file holds no mesh"));
    }
    let has_colors = colors.iter().any(Option::is_some);
    if has_colors {
        // Vertex colours carry the appearance: an unnamed material must not darken them.
        if let Some(m) = material_index
            .get("")
            .and_then(|&m| materials.get_mut(m as usize))
        {
            m.color = [1.0; 3];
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

/// One `v/vt/vn` corner of the line `raw`: (vertex index, texture coordinate index), 0-based
/// and checked. The corner's column is counted only for an error: counted for every corner, a
/// face of n corners on one line took O(n²).
fn face_corner(
    path: &Path,
    (line, raw): (usize, &str),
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
                column(raw, token),
                format!("face corner {token:?}: {what} index {s:?} is not an integer"),
            )
        })?;
        let resolved = if i < 0 { count as i64 + i } else { i - 1 };
        if resolved < 0 || resolved >= count as i64 {
            return Err(parse_error(
                path,
                line,
                column(raw, token),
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
    // `v` < `vertices` ≤ MAX_VERTICES, so it fits a u32.
    Ok((v as u32, vt))
}

/// Textures one model has loaded: each file once, and their pixels counted against
/// [`MAX_MODEL_TEXTURE_PIXELS`].
#[derive(Default)]
struct Textures {
    loaded: HashMap<PathBuf, Arc<Texture>>,
    pixels: u64,
}

/// Load an MTL file: `newmtl`, `Kd`, `map_Kd` (texture relative to the MTL).
pub fn load_mtl(path: &Path) -> Result<Vec<Material>> {
    read_mtl(path, &mut Textures::default())
}

fn read_mtl(path: &Path, textures: &mut Textures) -> Result<Vec<Material>> {
    let bytes = crate::io::read_limited(path, MAX_MESH_FILE_BYTES)?;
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
                    1,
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
                let v = numbers(path, line, raw, "Kd", RGB, &rest)?;
                let &[r, g, b] = v.as_slice() else {
                    return Err(parse_error(
                        path,
                        line,
                        1,
                        format!("Kd needs 3 numbers, got {}", v.len()),
                    ));
                };
                in_range(path, line, raw, ("Kd", RGB), (&rest[..], &v[..]), 0.0..=1.0)?;
                out[i].color = [r, g, b];
            }
            "map_Kd" => {
                let i = current(&mut out)?;
                // Options such as `-s 1 1 1` come first; the file name is last.
                let name = rest
                    .last()
                    .ok_or_else(|| parse_error(path, line, 1, "map_Kd without a file name"))?;
                let texture_path = folder.join(name);
                // The texture's own error names its file.
                let texture = load_texture(&texture_path, textures).map_err(|e| {
                    parse_error(path, line, column(raw, name), format!("map_Kd: {e}"))
                })?;
                out[i].texture = Some(texture);
            }
            _ => {}
        }
    }
    Ok(out)
}

/// Decode a texture: its header checked against the image caps and the model's remaining
/// texture budget before any pixel is decoded.
fn load_texture(path: &Path, textures: &mut Textures) -> Result<Arc<Texture>> {
    let key = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    if let Some(texture) = textures.loaded.get(&key) {
        return Ok(texture.clone());
    }
    let (width, height) = crate::io::image_dimensions(path)?;
    let pixels = u64::from(width) * u64::from(height);
    if textures.pixels + pixels > MAX_MODEL_TEXTURE_PIXELS {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: format!(
                "the model's textures would pass the limit of {MAX_MODEL_TEXTURE_PIXELS} pixels in all"
            ),
        });
    }
    let image = crate::io::open_image(path)?.to_rgb8();
    let texture = Arc::new(Texture {
        width: image.width(),
        height: image.height(),
        pixels: image
            .pixels()
            .map(|p| p.0.map(|c| c as f32 / 255.0))
            .collect(),
    });
    textures.pixels += pixels;
    textures.loaded.insert(key, texture.clone());
    Ok(texture)
}

/// Write a mesh as OBJ (vertex colours as `v x y z r g b`), with an MTL and texture PNGs
/// beside it when it has named or textured materials. All files are written together or none
/// is, so an OBJ never names a missing or stale MTL.
pub fn save(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<()> {
    let path = path.as_ref();
    let mut outputs = crate::io::OutputSet::new();
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("mesh")
        .to_string();
    let needs_mtl = mesh
        .materials
        .iter()
        .any(|m| m.texture.is_some() || m.name != Material::default().name);
    let names = material_names(&mesh.materials);
    let mut obj = String::new();
    let mut mtl = String::new();
    if needs_mtl {
        let _ = writeln!(obj, "mtllib {stem}.mtl");
        for (m, name) in mesh.materials.iter().zip(&names) {
            let _ = writeln!(
                mtl,
                "newmtl {name}\nKd {} {} {}",
                m.color[0], m.color[1], m.color[2]
            );
            if let Some(texture) = &m.texture {
                let file = format!("{stem}_{name}.png");
                let texture_path = path.with_file_name(&file);
                outputs.write_bytes(&texture_path, &texture_png(&texture_path, texture)?)?;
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
            let _ = writeln!(obj, "usemtl {}", names[m as usize]);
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
        outputs.write_bytes(path.with_file_name(format!("{stem}.mtl")), mtl.as_bytes())?;
    }
    outputs.write_bytes(path, obj.as_bytes())?;
    outputs.commit()
}

/// The MTL names of `materials`, made unique (a repeat gets `_<index>`): two materials of one
/// name, as appended meshes bring, would otherwise share an MTL entry and a texture file.
fn material_names(materials: &[Material]) -> Vec<String> {
    let mut taken = HashSet::new();
    materials
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let name = material_name(i, m);
            let mut unique = name.clone();
            let mut k = i;
            while !taken.insert(unique.clone()) {
                unique = format!("{name}_{k}");
                k += 1;
            }
            unique
        })
        .collect()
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

/// A texture as the bytes of an RGB PNG for `path` (which names it in errors).
fn texture_png(path: &Path, texture: &Texture) -> Result<Vec<u8>> {
    let bytes: Vec<u8> = texture
        .pixels
        .iter()
        .flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
        .collect();
    let image =
        image::RgbImage::from_raw(texture.width, texture.height, bytes).ok_or_else(|| {
            Error::Image {
                path: path.to_path_buf(),
                message: format!(
                    "texture holds {} pixels, not {}×{}",
                    texture.pixels.len(),
                    texture.width,
                    texture.height
                ),
            }
        })?;
    let mut png = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(png.into_inner())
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

    /// Appended meshes bring materials of one name; each keeps its own entry and texture file
    /// (one file named twice would be refused by the output set).
    #[test]
    fn materials_of_one_name_keep_their_own_textures() {
        let dir = temp("same-name");
        let mut mesh = cuboid(Vec3::splat(0.1));
        let textured = |v: f32| Material {
            name: "skin".into(),
            color: [1.0; 3],
            texture: Some(Arc::new(Texture {
                width: 1,
                height: 1,
                pixels: vec![[v; 3]],
            })),
        };
        mesh.materials = vec![textured(0.0), textured(1.0)];
        mesh.material = (0..12).map(|t| (t % 2) as u32).collect();
        mesh.uvs = Some(vec![[Vec2::ZERO; 3]; 12]);
        save(dir.join("box.obj"), &mesh).unwrap();
        let back = load(dir.join("box.obj")).unwrap();
        assert_eq!(back.material, mesh.material);
        let pixels: Vec<_> = back
            .materials
            .iter()
            .map(|m| m.texture.as_ref().unwrap().pixels[0])
            .collect();
        assert_eq!(pixels, [[0.0; 3], [1.0; 3]]);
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
            err.contains("m.obj:1:8: mtllib \"m.mtl\"")
                && err.contains("m.mtl:3:")
                && err.contains("skin.png"),
            "{err}"
        );
        // A library that is not there is named at the line that asks for it.
        std::fs::write(dir.join("m.obj"), "mtllib gone.mtl\nv 0 0 0\n").unwrap();
        let err = load(dir.join("m.obj")).unwrap_err().to_string();
        assert!(
            err.contains("m.obj:1:8: mtllib \"gone.mtl\"") && err.contains("gone.mtl:"),
            "{err}"
        );
        std::fs::write(dir.join("m.obj"), "mtllib\nv 0 0 0\n").unwrap();
        let err = load(dir.join("m.obj")).unwrap_err().to_string();
        assert!(err.contains("m.obj:1:1: mtllib \"\""), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_numbers_name_line_column_and_field() {
        let no_mtl = |_: &str| Ok(vec![]);
        let err = |text: &str| {
            parse(Path::new("n.obj"), text, no_mtl)
                .unwrap_err()
                .to_string()
        };
        let e = err("v 0 nan 0\n");
        assert!(e.starts_with("n.obj:1:5: v.y: \"nan\""), "{e}");
        let e = err("v 0 0 0\nv inf 0 0\n");
        assert!(e.starts_with("n.obj:2:3: v.x:"), "{e}");
        let e = err("v 0 0 1e7\n");
        assert!(
            e.starts_with("n.obj:1:7: v.z:") && e.contains("outside"),
            "{e}"
        );
        let e = err("v 0 0 0 0.5 -1 0\n");
        assert!(
            e.starts_with("n.obj:1:13: v.g:") && e.contains("outside 0..=1"),
            "{e}"
        );
        let e = err("vt 0 NaN\n");
        assert!(e.starts_with("n.obj:1:6: vt.v:"), "{e}");
        let e = err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n");
        assert!(
            e.starts_with("n.obj:4:7:") && e.contains("not an integer"),
            "{e}"
        );
        let e = err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n");
        assert!(
            e.starts_with("n.obj:4:7:") && e.contains("out of range"),
            "{e}"
        );

        let dir = temp("kd");
        std::fs::write(dir.join("m.mtl"), "newmtl a\nKd 1 NaN 1\n").unwrap();
        let e = load_mtl(&dir.join("m.mtl")).unwrap_err().to_string();
        assert!(e.contains("m.mtl:2:6: Kd.g:"), "{e}");
        std::fs::write(dir.join("m.mtl"), "newmtl a\nKd 1 2 1\n").unwrap();
        let e = load_mtl(&dir.join("m.mtl")).unwrap_err().to_string();
        assert!(
            e.contains("m.mtl:2:6: Kd.g:") && e.contains("outside"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn counts_are_capped_before_they_grow() {
        let caps = Caps {
            vertices: 3,
            triangles: 1,
        };
        let mut no_mtl = |_: &str| -> Result<Vec<Material>> { Ok(vec![]) };
        let quad = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\n";
        let err = parse_within(Path::new("big.obj"), quad, caps, Some(&mut no_mtl))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("big.obj:4:") && err.contains("at most 3"),
            "{err}"
        );
        let two = "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nf 1 3 2\n";
        let err = parse_within(Path::new("big.obj"), two, caps, Some(&mut no_mtl))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("big.obj:5:") && err.contains("triangles"),
            "{err}"
        );
        let one = "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n";
        assert!(parse_within(Path::new("ok.obj"), one, caps, Some(&mut no_mtl)).is_ok());
    }

    #[test]
    fn a_texture_claiming_a_huge_size_is_refused_unallocated() {
        let dir = temp("huge-texture");
        std::fs::write(
            dir.join("huge.png"),
            crate::io::tests::png_claiming(100_000, 100_000),
        )
        .unwrap();
        std::fs::write(
            dir.join("m.mtl"),
            "newmtl skin\nKd 1 1 1\nmap_Kd huge.png\n",
        )
        .unwrap();
        let err = load_mtl(&dir.join("m.mtl")).unwrap_err().to_string();
        assert!(
            err.contains("m.mtl:3:8:") && err.contains("huge.png") && err.contains("limit"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
