//! Importing real meshes as a category: OBJ files (with MTL colours and textures) and URDF
//! models (their visual geometry at the zero joint configuration: meshes in OBJ or STL, boxes,
//! spheres, cylinders, with the URDF's colours). Every model is centred and boxed like the
//! procedural shoes, in the orientation it was given. URDFs are read through [`urdf::read`],
//! which bounds them and checks every number and the joint graph first.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};

use glam::Vec3;

use super::dataset::{
    DatasetManifest, DatasetSource, GENERATOR_VERSION, MeshSource, object_dir, split, write_object,
    write_or_check_manifest,
};
use super::views::{ViewConfig, transforms_path};
use crate::error::{Error, Result};
use crate::mesh::obj::{MAX_COORDINATE, MAX_TRIANGLES, MAX_VERTICES};
use crate::mesh::{Material, TriMesh};
use crate::pose::Pose;
use crate::rng::Rng;
use crate::urdf;

/// Model files under `input` (recursively): `.obj` and `.urdf`, sorted. Symbolic links are
/// followed, but each folder is walked once (a link back up is no loop), folders reached
/// without a link first, so a model keeps its real path. Only regular files are taken:
/// opening a FIFO named `*.obj` would block the job.
pub fn find_models(input: &Path) -> Result<Vec<PathBuf>> {
    if !input.is_dir() {
        return Err(Error::io(
            input,
            std::io::Error::new(std::io::ErrorKind::NotFound, "not a folder"),
        ));
    }
    let mut found = Vec::new();
    let mut walked: HashSet<PathBuf> = HashSet::new();
    let mut stack = vec![input.to_path_buf()];
    let mut linked = Vec::new();
    while let Some(dir) = stack.pop().or_else(|| linked.pop()) {
        let canonical = std::fs::canonicalize(&dir).map_err(|e| Error::io(&dir, e))?;
        if !walked.insert(canonical) {
            continue;
        }
        let mut entries = std::fs::read_dir(&dir)
            .map_err(|e| Error::io(&dir, e))?
            .collect::<std::io::Result<Vec<_>>>()
            .map_err(|e| Error::io(&dir, e))?;
        entries.sort_by_key(|e| e.file_name());
        for entry in entries {
            let path = entry.path();
            let Some((kind, through_link)) = entry_kind(&entry, &path)? else {
                continue;
            };
            if kind.is_dir() {
                if through_link {
                    linked.push(path);
                } else {
                    stack.push(path);
                }
            } else if kind.is_file() && matches!(extension(&path).as_str(), "obj" | "urdf") {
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

/// What a folder entry is, following a symbolic link, and whether it was one; `None` for a
/// link that leads nowhere (dangling, or a loop of links), which is skipped rather than
/// failing the walk.
fn entry_kind(entry: &std::fs::DirEntry, path: &Path) -> Result<Option<(std::fs::FileType, bool)>> {
    let own = entry.file_type().map_err(|e| Error::io(path, e))?;
    if !own.is_symlink() {
        return Ok(Some((own, false)));
    }
    Ok(std::fs::metadata(path).ok().map(|m| (m.file_type(), true)))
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
        "urdf" => load_urdf(path),
        "obj" | "stl" => crate::mesh::load_file(path),
        other => Err(Error::invalid(
            "--input",
            format!(
                "{}: unsupported model format {other:?} (OBJ, STL or URDF)",
                path.display()
            ),
        )),
    }
}

fn urdf_mesh_files(path: &Path) -> Result<Vec<PathBuf>> {
    let robot = urdf::read(path)?;
    Ok(robot
        .links
        .iter()
        .flat_map(|l| &l.visual)
        .filter_map(|v| match &v.geometry {
            urdf_rs::Geometry::Mesh { filename, .. } => urdf::resolve_mesh(path, filename),
            _ => None,
        })
        .collect())
}

/// World pose of every link at the zero joint configuration, parents before children (the
/// joint graph is checked to be one tree first, so nothing here can loop).
fn link_poses(robot: &urdf_rs::Robot) -> Result<HashMap<String, Pose>> {
    let mut poses: HashMap<String, Pose> = robot
        .links
        .iter()
        .map(|l| (l.name.clone(), Pose::IDENTITY))
        .collect();
    for joint in urdf::joint_order(robot)? {
        let parent = poses
            .get(&joint.parent.link)
            .copied()
            .unwrap_or(Pose::IDENTITY);
        let local = urdf::pose(&joint.origin)
            .map_err(|e| e.within(&format!("joint[{}].origin", joint.name)))?;
        poses.insert(joint.child.link.clone(), parent.compose(&local));
    }
    Ok(poses)
}

/// URDF colours by material name.
fn named_colors(robot: &urdf_rs::Robot) -> HashMap<&str, [f32; 3]> {
    robot
        .materials
        .iter()
        .filter_map(|m| m.color.as_ref().map(|c| (m.name.as_str(), rgb(c))))
        .collect()
}

fn rgb(color: &urdf_rs::Color) -> [f32; 3] {
    let [r, g, b, _] = color.rgba.0;
    [r as f32, g as f32, b as f32]
}

/// Segments around a sphere's or cylinder's axis in imported visuals (they are rendered).
const VISUAL_SEGMENTS: usize = 32;

/// All visual geometry of a URDF in the base frame, as one mesh, within the caps of one mesh
/// file.
pub fn load_urdf(path: &Path) -> Result<TriMesh> {
    let robot = urdf::read(path)?;
    let named = named_colors(&robot);
    let poses = link_poses(&robot).map_err(|e| e.in_file(path))?;
    let mut out = TriMesh::default();
    for link in &robot.links {
        for (i, visual) in link.visual.iter().enumerate() {
            let field = format!("link[{}].visual[{i}]", link.name);
            let mut part = urdf::geometry_mesh(
                &field,
                &visual.geometry,
                VISUAL_SEGMENTS,
                &urdf::BesideUrdf(path),
            )
            .map_err(|e| e.in_file(path))?;
            let color = visual.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(rgb)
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
            let origin = urdf::pose(&visual.origin)
                .map_err(|e| e.within(&format!("{field}.origin")).in_file(path))?;
            let link_pose = poses.get(&link.name).copied().unwrap_or(Pose::IDENTITY);
            part.transform(&link_pose.compose(&origin), Vec3::ONE);
            check_placed(&out, &part).map_err(|e| e.within(&field).in_file(path))?;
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

/// A placed part must stay within the coordinate cap (scales and chains of joints multiply),
/// and the whole model within the vertex and triangle caps of one mesh file.
fn check_placed(out: &TriMesh, part: &TriMesh) -> Result<()> {
    if let Some(p) = part
        .positions
        .iter()
        .find(|p| !p.is_finite() || p.abs().max_element() > MAX_COORDINATE)
    {
        return Err(Error::invalid(
            "",
            format!("placed geometry reaches {p}, beyond ±{MAX_COORDINATE}"),
        ));
    }
    if out.positions.len() + part.positions.len() > MAX_VERTICES
        || out.triangles.len() + part.triangles.len() > MAX_TRIANGLES
    {
        return Err(Error::invalid(
            "",
            format!("the model would exceed {MAX_VERTICES} vertices or {MAX_TRIANGLES} triangles"),
        ));
    }
    Ok(())
}

/// Settings of `dataset meshes`.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshesJob {
    /// The folder searched (recursively) for OBJ and URDF models.
    pub input: PathBuf,
    /// Of the models, how many go to the test split.
    pub test: usize,
    /// The job's seed: views and split.
    pub seed: u64,
    /// How every model's views are rendered.
    pub views: ViewConfig,
}

/// Object ids from file stems, made unique: a clash after sanitising (`a b` and `a_b`), or with
/// a suffix another file already has (`a_2`), gets the next free suffix.
fn model_ids(files: &[PathBuf]) -> Vec<String> {
    let mut taken: HashSet<String> = HashSet::new();
    let mut next_suffix: HashMap<String, usize> = HashMap::new();
    files
        .iter()
        .map(|f| {
            let stem = crate::io::safe_file_stem(
                f.file_stem().and_then(|s| s.to_str()).unwrap_or("model"),
            );
            let n = next_suffix.entry(stem.clone()).or_insert(1);
            let mut id = stem.clone();
            while !taken.insert(id.clone()) {
                *n += 1;
                id = format!("{stem}_{n}");
            }
            id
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
        let _lock = crate::job::JobLock::acquire(dataset, "dataset meshes")?;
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
