//! Centred-object datasets on disk (layout in docs/formats.md):
//! `dataset.json`, then per object `objects/<id>/{object.json, mesh.obj, transforms.json,
//! images/, depth/}`. Jobs resume: a finished object (its `transforms.json` exists) is
//! skipped, a half-finished one continues from its first missing view.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::groundtruth::{GtScene, Instance, Lighting};
use super::shoes::{SHOE_CELL, Shoe, ShoeParams};
use super::views::{OnView, ViewConfig, render_views, transforms_path};
use crate::error::{Error, Result};
use crate::mesh::{TriMesh, obj};
use crate::pose::Pose;
use crate::rng::Rng;
use crate::scene::Volume;

/// Bumped when generated content changes for the same config.
pub const GENERATOR_VERSION: u32 = 1;

/// Boxes are the mesh bounds grown by this factor, so the field has empty space at the edges.
pub const BOX_MARGIN: f32 = 1.05;

/// Where an object's mesh came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeshSource {
    Procedural { params: ShoeParams },
    Imported { path: String },
}

/// `objects/<id>/object.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectRecord {
    pub id: String,
    /// The bounding volume in the object frame (origin at its centre).
    pub volume: Volume,
    pub mesh: String,
    /// Content hash of `mesh.obj`'s geometry and colour.
    pub mesh_hash: String,
    pub triangles: usize,
    pub source: MeshSource,
    /// Translation that moved the source mesh's box centre to the origin.
    pub centring_offset: [f32; 3],
    pub views: ViewConfig,
    pub view_seed: u64,
}

/// The train/test split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub train: Vec<String>,
    pub test: Vec<String>,
}

/// What generated a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum DatasetSource {
    Shoes { objects: usize, cell: f32 },
    Meshes { input: String, files: Vec<String> },
}

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetManifest {
    pub generator: String,
    pub version: u32,
    pub seed: u64,
    pub source: DatasetSource,
    pub views: ViewConfig,
    pub split: Split,
}

impl DatasetManifest {
    pub fn load(dataset: &Path) -> Result<Self> {
        crate::io::load_json(dataset.join("dataset.json"))
    }

    /// Every object id, train first.
    pub fn objects(&self) -> Vec<String> {
        self.split
            .train
            .iter()
            .chain(&self.split.test)
            .cloned()
            .collect()
    }
}

/// Folder of object `id`.
pub fn object_dir(dataset: &Path, id: &str) -> PathBuf {
    dataset.join("objects").join(id)
}

/// Load an object's record and mesh.
pub fn load_object(dataset: &Path, id: &str) -> Result<(ObjectRecord, TriMesh)> {
    load_object_dir(&object_dir(dataset, id))
}

/// Load the record and mesh of an object folder (`objects/<id>`).
pub fn load_object_dir(dir: &Path) -> Result<(ObjectRecord, TriMesh)> {
    let record: ObjectRecord = crate::io::load_json(dir.join("object.json"))?;
    let mesh = obj::load(dir.join(&record.mesh))?;
    Ok((record, mesh))
}

/// Centre a mesh on its bounding box and give the box with [`BOX_MARGIN`].
pub fn centre_and_box(mesh: &mut TriMesh) -> Result<(Volume, Vec3)> {
    let (lo, hi) = mesh
        .bounds()
        .ok_or_else(|| Error::invalid("mesh", "has no vertices"))?;
    let offset = -(lo + hi) / 2.0;
    mesh.translate(offset);
    let half = ((hi - lo) / 2.0 * BOX_MARGIN).max(Vec3::splat(1e-4));
    Ok((Volume::cuboid(half)?, offset))
}

/// A seeded split: `test` ids drawn from `ids`, the rest train; both sorted.
pub fn split(ids: &[String], test: usize, seed: u64) -> Split {
    let mut rng = Rng::new(seed ^ 0x5EED_5B17);
    let picked = rng.sample_indices(ids.len(), test.min(ids.len()));
    let mut test_ids: Vec<String> = picked.iter().map(|&i| ids[i].clone()).collect();
    let mut train: Vec<String> = ids
        .iter()
        .filter(|id| !test_ids.contains(id))
        .cloned()
        .collect();
    test_ids.sort();
    train.sort();
    Split {
        train,
        test: test_ids,
    }
}

/// The default number of test objects: the paper's 16 of 224, at least 5 (the falling scenes
/// drop up to five of them) when there are that many objects.
pub fn default_test_count(objects: usize) -> usize {
    let paper = (objects as f32 * 16.0 / 224.0).round() as usize;
    paper
        .max(objects.min(5))
        .min(objects.saturating_sub(1).max(1))
}

/// Write `dataset.json`, or check that an existing one (a resumed job) matches.
pub(crate) fn write_or_check_manifest(dataset: &Path, manifest: &DatasetManifest) -> Result<()> {
    let path = dataset.join("dataset.json");
    if path.exists() {
        let existing: DatasetManifest = crate::io::load_json(&path)?;
        if existing != *manifest {
            return Err(Error::invalid(
                "dataset.json",
                format!(
                    "{} already holds a dataset made with other settings; choose another --out or delete it",
                    dataset.display()
                ),
            ));
        }
        return Ok(());
    }
    crate::io::save_json(&path, manifest)
}

/// Render one object's views into its folder and write its record; skips a finished object.
/// Returns whether the object is complete.
pub(crate) fn write_object(
    dataset: &Path,
    id: &str,
    mut mesh: TriMesh,
    source: MeshSource,
    views: &ViewConfig,
    view_seed: u64,
    on_view: OnView,
) -> Result<bool> {
    let dir = object_dir(dataset, id);
    if transforms_path(&dir).exists() {
        return Ok(true);
    }
    let (volume, offset) = centre_and_box(&mut mesh)?;
    let record = ObjectRecord {
        id: id.to_string(),
        volume,
        mesh: "mesh.obj".into(),
        mesh_hash: format!("{:016x}", mesh.content_hash()),
        triangles: mesh.triangles.len(),
        source,
        centring_offset: offset.to_array(),
        views: views.clone(),
        view_seed,
    };
    obj::save(dir.join("mesh.obj"), &mesh)?;
    crate::io::save_json(dir.join("object.json"), &record)?;
    let scene = GtScene {
        instances: vec![Instance::new(Arc::new(mesh), Pose::IDENTITY)],
        ground: None,
        lighting: Lighting::default(),
    };
    let cameras = views.cameras(Vec3::ZERO, view_seed)?;
    render_views(&dir, &scene, &cameras, views.spp, false, on_view)
}

/// Settings of `dataset shoes`.
#[derive(Clone, Debug, PartialEq)]
pub struct ShoesJob {
    pub objects: usize,
    pub test: usize,
    pub seed: u64,
    pub views: ViewConfig,
    pub cell: f32,
}

impl Default for ShoesJob {
    /// The paper's sizes: 224 shoes (208 train, 16 test), 400 views each.
    fn default() -> Self {
        ShoesJob {
            objects: 224,
            test: 16,
            seed: 0,
            views: ViewConfig::default(),
            cell: SHOE_CELL,
        }
    }
}

/// Id of procedural shoe `i`.
pub fn shoe_id(i: usize) -> String {
    format!("shoe_{i:04}")
}

/// The parameters of procedural shoe `i` for a job seed.
pub fn shoe_params(seed: u64, i: usize) -> ShoeParams {
    ShoeParams::sample(&mut Rng::stream(seed, i as u64))
}

/// Most objects a generated dataset holds (its manifest lists every id).
pub const MAX_OBJECTS: usize = 100_000;

impl ShoesJob {
    pub fn validate(&self) -> Result<()> {
        if self.objects == 0 || self.objects > MAX_OBJECTS {
            return Err(Error::invalid(
                "--objects",
                format!("must lie in 1..={MAX_OBJECTS}, got {}", self.objects),
            ));
        }
        if self.test >= self.objects && self.objects > 1 {
            return Err(Error::invalid(
                "--test",
                format!(
                    "{} test objects leave none to train on ({} objects)",
                    self.test, self.objects
                ),
            ));
        }
        if !(self.cell > 0.0005 && self.cell < 0.02) {
            return Err(Error::invalid(
                "--cell",
                format!(
                    "mesh cell size must lie in (0.5 mm, 2 cm), got {} m",
                    self.cell
                ),
            ));
        }
        self.views.validate()
    }

    pub fn manifest(&self) -> DatasetManifest {
        let ids: Vec<String> = (0..self.objects).map(shoe_id).collect();
        DatasetManifest {
            generator: "nerfgrasp dataset shoes".into(),
            version: GENERATOR_VERSION,
            seed: self.seed,
            source: DatasetSource::Shoes {
                objects: self.objects,
                cell: self.cell,
            },
            views: self.views.clone(),
            split: split(&ids, self.test, self.seed),
        }
    }

    /// Generate (or continue) the dataset in `dataset`. `on_view(object, view)` is called after
    /// every view and may return `false` to stop early; returns whether the dataset is complete.
    pub fn run(
        &self,
        dataset: &Path,
        on_view: &(dyn Fn(usize, usize) -> bool + Sync),
    ) -> Result<bool> {
        self.validate()?;
        let _lock = crate::job::JobLock::acquire(dataset, "dataset shoes")?;
        write_or_check_manifest(dataset, &self.manifest())?;
        for i in 0..self.objects {
            let id = shoe_id(i);
            if transforms_path(&object_dir(dataset, &id)).exists() {
                for v in 0..self.views.views {
                    if !on_view(i, v) {
                        return Ok(false);
                    }
                }
                continue;
            }
            let params = shoe_params(self.seed, i);
            let mesh = Shoe::new(params.clone()).mesh(self.cell);
            let view_seed = Rng::stream(self.seed ^ 0x71E5, i as u64).next_u64();
            if !write_object(
                dataset,
                &id,
                mesh,
                MeshSource::Procedural { params },
                &self.views,
                view_seed,
                &|v| on_view(i, v),
            )? {
                return Ok(false);
            }
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests;
