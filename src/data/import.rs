//! Importing real meshes as a category: OBJ files (with MTL colours and textures) and URDF
//! models (their visual geometry at the zero joint configuration: meshes in OBJ or STL, boxes,
//! spheres, cylinders, with the URDF's colours). Every model is centred and boxed like the
//! procedural shoes, in the orientation it was given.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use glam::{EulerRot, Quat, Vec3};

use super::dataset::{
    DatasetManifest, DatasetSource, GENERATOR_VERSION, MeshSource, object_dir, split, write_object,
    write_or_check_manifest,
};
use super::views::{ViewConfig, transforms_path};
use crate::error::{Error, Result};
use crate::mesh::primitives::{cylinder, uv_sphere};
use crate::mesh::{Material, TriMesh, cuboid, obj, stl};
use crate::pose::Pose;
use crate::rng::Rng;

/// Model files under `input` (recursively): `.obj` and `.urdf`, sorted.
pub fn find_models(input: &Path) -> Result<Vec<PathBuf>> {
    if !input.is_dir() {
        return Err(Error::io(
            input,
            std::io::Error::new(std::io::ErrorKind::NotFound, "not a folder"),
        ));
    }
    let mut found = Vec::new();
    let mut stack = vec![input.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        for entry in entries {
            let path = entry.map_err(|e| Error::io(&dir, e))?.path();
            if path.is_dir() {
                stack.push(path);
            } else if matches!(extension(&path).as_str(), "obj" | "urdf") {
                found.push(path);
            }
        }
    }
    // A URDF usually references OBJs next to it: import the URDF, not its parts.
    let referenced: BTreeSet<PathBuf> = found
        .iter()
        .filter(|p| extension(p) == "urdf")
        .filter_map(|p| urdf_mesh_files(p).ok())
        .flatten()
        .collect();
    found.retain(|p| !referenced.contains(p));
    found.sort();
    if found.is_empty() {
        return Err(Error::invalid(
            "--input",
            format!("no .obj or .urdf files under {}", input.display()),
        ));
    }
    Ok(found)
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Load one model as a single mesh.
pub fn load_model(path: &Path) -> Result<TriMesh> {
    match extension(path).as_str() {
        "obj" => obj::load(path),
        "stl" => stl::load(path),
        "urdf" => load_urdf(path),
        other => Err(Error::invalid(
            "--input",
            format!(
                "{}: unsupported model format {other:?} (OBJ, STL or URDF)",
                path.display()
            ),
        )),
    }
}

fn urdf_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        column: 0,
        field: String::new(),
        message: format!("not a readable URDF: {e}"),
    }
}

/// URDF `origin`: translation and fixed-axis roll, pitch, yaw.
fn urdf_pose(origin: &urdf_rs::Pose) -> Result<Pose> {
    let [x, y, z] = origin.xyz.0.map(|v| v as f32);
    let [r, p, yaw] = origin.rpy.0.map(|v| v as f32);
    Pose::new(
        Quat::from_euler(EulerRot::ZYX, yaw, p, r),
        Vec3::new(x, y, z),
    )
}

/// Resolve a URDF mesh reference (`package://pkg/path`, `file://path`, or relative).
fn resolve_mesh(urdf: &Path, filename: &str) -> Option<PathBuf> {
    let dir = urdf.parent().unwrap_or(Path::new(""));
    let mut candidates = Vec::new();
    if let Some(rest) = filename.strip_prefix("package://") {
        let after_package = rest.split_once('/').map_or(rest, |(_, r)| r);
        for base in dir.ancestors().take(4) {
            candidates.push(base.join(after_package));
            candidates.push(base.join(rest));
        }
    } else if let Some(rest) = filename.strip_prefix("file://") {
        candidates.push(PathBuf::from(rest));
    } else {
        candidates.push(dir.join(filename));
    }
    candidates.into_iter().find(|c| c.is_file())
}

fn urdf_mesh_files(path: &Path) -> Result<Vec<PathBuf>> {
    let robot = urdf_rs::read_file(path).map_err(|e| urdf_error(path, e))?;
    Ok(robot
        .links
        .iter()
        .flat_map(|l| &l.visual)
        .filter_map(|v| match &v.geometry {
            urdf_rs::Geometry::Mesh { filename, .. } => resolve_mesh(path, filename),
            _ => None,
        })
        .collect())
}

/// World pose of every link at the zero joint configuration.
fn link_poses(robot: &urdf_rs::Robot) -> Result<HashMap<String, Pose>> {
    let parent_of: HashMap<&str, &urdf_rs::Joint> = robot
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();
    let mut poses = HashMap::new();
    for link in &robot.links {
        let mut chain = Vec::new();
        let mut name = link.name.as_str();
        while let Some(joint) = parent_of.get(name) {
            chain.push(*joint);
            name = joint.parent.link.as_str();
            if chain.len() > robot.joints.len() {
                return Err(Error::invalid(
                    "joint",
                    format!("the joints above link {:?} form a cycle", link.name),
                ));
            }
        }
        let mut pose = Pose::IDENTITY;
        for joint in chain.iter().rev() {
            pose = pose.compose(
                &urdf_pose(&joint.origin)
                    .map_err(|e| e.within(&format!("joint {:?}.origin", joint.name)))?,
            );
        }
        poses.insert(link.name.clone(), pose);
    }
    Ok(poses)
}

/// All visual geometry of a URDF in the base frame, as one mesh.
pub fn load_urdf(path: &Path) -> Result<TriMesh> {
    let robot = urdf_rs::read_file(path).map_err(|e| urdf_error(path, e))?;
    let named: HashMap<&str, [f32; 3]> = robot
        .materials
        .iter()
        .filter_map(|m| {
            m.color.as_ref().map(|c| {
                (
                    m.name.as_str(),
                    [c.rgba.0[0] as f32, c.rgba.0[1] as f32, c.rgba.0[2] as f32],
                )
            })
        })
        .collect();
    let poses = link_poses(&robot).map_err(|e| e.in_file(path))?;
    let mut out = TriMesh::default();
    for link in &robot.links {
        for (i, visual) in link.visual.iter().enumerate() {
            let field = format!("link {:?} visual {i}", link.name);
            let mut part = match &visual.geometry {
                urdf_rs::Geometry::Box { size } => {
                    cuboid(Vec3::from_array(size.0.map(|v| v as f32)) / 2.0)
                }
                urdf_rs::Geometry::Sphere { radius } => uv_sphere(*radius as f32, 16),
                urdf_rs::Geometry::Cylinder { radius, length }
                | urdf_rs::Geometry::Capsule { radius, length } => {
                    cylinder(*radius as f32, *length as f32, 32)
                }
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let file = resolve_mesh(path, filename).ok_or_else(|| {
                        Error::invalid(
                            field.clone(),
                            format!("mesh {filename:?} not found next to the URDF"),
                        )
                        .in_file(path)
                    })?;
                    let mut mesh = load_model(&file)?;
                    let s = scale
                        .as_ref()
                        .map_or(Vec3::ONE, |s| Vec3::from_array(s.0.map(|v| v as f32)));
                    mesh.transform(&Pose::IDENTITY, s);
                    mesh
                }
            };
            let color = visual.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(|c| [c.rgba.0[0] as f32, c.rgba.0[1] as f32, c.rgba.0[2] as f32])
                    .or_else(|| named.get(m.name.as_str()).copied())
            });
            if let Some(color) = color
                && part.materials.iter().all(|m| m.texture.is_none())
            {
                part.materials = vec![Material {
                    name: format!("{}_{i}", link.name),
                    color,
                    texture: None,
                }];
                part.material = vec![0; part.triangles.len()];
            }
            let origin = urdf_pose(&visual.origin)
                .map_err(|e| e.within(&format!("{field}.origin")).in_file(path))?;
            part.transform(&poses[&link.name].compose(&origin), Vec3::ONE);
            out.append(&part);
        }
    }
    if out.is_empty() {
        return Err(Error::invalid(
            "visual",
            format!("{}: the URDF has no visual geometry", path.display()),
        ));
    }
    Ok(out)
}

/// Settings of `dataset meshes`.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshesJob {
    pub input: PathBuf,
    pub test: usize,
    pub seed: u64,
    pub views: ViewConfig,
}

/// Object ids from file stems, made unique.
fn model_ids(files: &[PathBuf]) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    files
        .iter()
        .map(|f| {
            let stem: String = f
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("model")
                .chars()
                .map(|c| {
                    if c.is_alphanumeric() || c == '-' || c == '_' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            let n = seen.entry(stem.clone()).or_default();
            *n += 1;
            if *n == 1 { stem } else { format!("{stem}_{n}") }
        })
        .collect()
}

impl MeshesJob {
    /// Import every model (resuming like the shoe job); returns whether all are complete.
    pub fn run(
        &self,
        dataset: &Path,
        on_view: &(dyn Fn(usize, usize) -> bool + Sync),
    ) -> Result<bool> {
        self.views.validate()?;
        let files = find_models(&self.input)?;
        let ids = model_ids(&files);
        let relative: Vec<String> = files
            .iter()
            .map(|f| {
                f.strip_prefix(&self.input)
                    .unwrap_or(f)
                    .display()
                    .to_string()
            })
            .collect();
        let manifest = DatasetManifest {
            generator: "nerfgrasp dataset meshes".into(),
            version: GENERATOR_VERSION,
            seed: self.seed,
            source: DatasetSource::Meshes {
                input: self.input.display().to_string(),
                files: relative.clone(),
            },
            views: self.views.clone(),
            split: split(&ids, self.test.min(ids.len().saturating_sub(1)), self.seed),
        };
        write_or_check_manifest(dataset, &manifest)?;
        for (i, (file, id)) in files.iter().zip(&ids).enumerate() {
            if transforms_path(&object_dir(dataset, id)).exists() {
                continue;
            }
            let mesh = load_model(file)?;
            let view_seed = Rng::stream(self.seed ^ 0x1A9E, i as u64).next_u64();
            let source = MeshSource::Imported {
                path: relative[i].clone(),
            };
            if !write_object(dataset, id, mesh, source, &self.views, view_seed, &|v| {
                on_view(i, v)
            })? {
                return Ok(false);
            }
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests;
