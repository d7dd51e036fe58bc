//! The annotation job: physics-scored grasp labels for every object of a dataset, written as
//! `objects/<id>/grasps.json` for the default 8 cm gripper and `grasps_<gripper>.json` for any
//! other, so that one dataset holds labels for several grippers (as the paper's does). Objects
//! can be split over machines with shards (`crate::shard`: `--shard auto/n` on a cluster);
//! within an object, scored candidates are checkpointed so a killed job resumes where it stopped.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::candidates::{CandidateConfig, sample_candidates};
use super::gripper::Gripper;
use super::trial::{GraspObject, TrialConfig, score};
use crate::data::dataset::{DatasetManifest, load_object_dir, object_dir};
use crate::error::{Error, Result};
use crate::mesh::bvh::Bvh;
use crate::physics::collider::{ConvexParts, Decomposition};
use crate::rng::Rng;

/// Everything that determines an object's labels; stored in its files so that a resumed or
/// repeated job with other settings is noticed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnnotateSettings {
    /// The gripper's name (its URDF robot name).
    pub gripper: String,
    /// Perturbed physics trials per candidate.
    pub trials: usize,
    /// The job's seed: candidates and trial perturbations.
    pub seed: u64,
    /// How candidates are drawn.
    pub candidates: CandidateConfig,
    /// How a trial runs and judges.
    pub trial: TrialConfig,
    /// The physics the trials ran in ([`crate::physics::PHYSICS_VERSION`]; files without it
    /// were made with the first).
    #[serde(default = "first_physics")]
    pub physics: u32,
}

fn first_physics() -> u32 {
    1
}

impl AnnotateSettings {
    /// Whether labels made so were simulated in this build's physics.
    pub fn current_physics(&self) -> bool {
        self.physics == crate::physics::PHYSICS_VERSION
    }
}

/// `objects/<id>/grasps.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraspFile {
    /// The object's id.
    pub object: String,
    /// The settings that made the labels.
    pub settings: AnnotateSettings,
    /// The labelled grasps in the object frame, each with its score.
    pub grasps: Vec<Grasp>,
}

impl GraspFile {
    /// Load a labels file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        crate::io::load_json(path)
    }

    /// Grasps from a JSON array of grasps, or from any JSON object holding one as `grasps`
    /// (a `grasps.json`, or what `nerfgrasp grasp` writes).
    pub fn load_grasps(path: impl AsRef<Path>) -> Result<Vec<Grasp>> {
        let path = path.as_ref();
        let text = String::from_utf8_lossy(&crate::io::read(path)?).into_owned();
        if text.trim_start().starts_with('[') {
            crate::io::parse_json(path, &text)
        } else {
            Ok(crate::io::parse_json::<GraspList>(path, &text)?.grasps)
        }
    }

    /// Scores in ten bins `[0, 0.1), …, [0.9, 1.0]`.
    pub fn histogram(grasps: &[Grasp]) -> [usize; 10] {
        let mut bins = [0; 10];
        for g in grasps {
            bins[((g.score * 10.0) as usize).min(9)] += 1;
        }
        bins
    }
}

/// The gripper whose labels are an object's `grasps.json`, the file every reader of labels
/// (pre-training, evaluation, sensitivity) takes.
pub const DEFAULT_LABELS_GRIPPER: &str = "parallel_jaw_8cm";

/// The name of an object's labels file for the gripper `name` (its URDF robot name): characters
/// other than ASCII letters, digits, `-` and `_` become `_`, so that no name leaves the folder.
pub fn labels_file_name(name: &str) -> String {
    if name == DEFAULT_LABELS_GRIPPER {
        return "grasps.json".into();
    }
    format!("grasps_{}.json", crate::io::safe_file_stem(name))
}

/// The `grasps` field of a JSON object; its other fields are not this reader's business.
#[derive(Deserialize)]
struct GraspList {
    grasps: Vec<Grasp>,
}

pub use crate::shard::Shard;

/// Which of a dataset's objects a job labels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Objects {
    /// Every object of the dataset.
    #[default]
    All,
    /// The training split's objects.
    Train,
    /// The test split's objects.
    Test,
}

/// The `grasps annotate` job.
#[derive(Clone, Debug)]
pub struct AnnotateJob {
    /// The gripper's URDF file.
    pub gripper: PathBuf,
    /// Perturbed physics trials per candidate.
    pub trials: usize,
    /// The job's seed: candidates and trial perturbations.
    pub seed: u64,
    /// How candidates are drawn.
    pub candidates: CandidateConfig,
    /// How a trial runs and judges.
    pub trial: TrialConfig,
    /// Which part of the dataset's objects this machine labels.
    pub shard: Shard,
    /// The split to label; an object's labels do not depend on which objects a job labels.
    pub objects: Objects,
}

/// A physics object for an object of a dataset: its decomposition collider (cached in its folder).
pub fn dataset_grasp_object(
    dataset: &Path,
    id: &str,
) -> Result<(crate::mesh::TriMesh, GraspObject)> {
    object_dir_grasp_object(&object_dir(dataset, id))
}

/// The same for an object folder (`objects/<id>`).
pub fn object_dir_grasp_object(dir: &Path) -> Result<(crate::mesh::TriMesh, GraspObject)> {
    let (mesh, parts) = object_dir_parts(dir)?;
    Ok((mesh, GraspObject::new(parts.shape()?)))
}

/// An object folder's mesh and the convex parts its physics collider is made of (cached in the
/// folder), for callers that also measure the collider against the mesh.
pub fn object_dir_parts(dir: &Path) -> Result<(crate::mesh::TriMesh, ConvexParts)> {
    let (_, mesh) = load_object_dir(dir)?;
    let parts = ConvexParts::cached(dir, &mesh, Decomposition::default())?;
    Ok((mesh, parts))
}

/// Candidates scored in one parallel batch between checkpoints.
const BATCH: usize = 8;

#[derive(Serialize, Deserialize)]
struct Partial {
    settings: AnnotateSettings,
    scored: Vec<Grasp>,
}

impl AnnotateJob {
    /// What this job's labels are made with, for `gripper` (the one loaded from `self.gripper`).
    pub fn settings(&self, gripper: &Gripper) -> AnnotateSettings {
        AnnotateSettings {
            gripper: gripper.name.clone(),
            trials: self.trials,
            seed: self.seed,
            candidates: self.candidates,
            trial: self.trial,
            physics: crate::physics::PHYSICS_VERSION,
        }
    }

    /// The objects this job labels, with their index in the dataset: its split's, every
    /// `shard.count`-th of the dataset's from `shard.index`.
    pub fn selected(&self, manifest: &DatasetManifest) -> Vec<(usize, String)> {
        manifest
            .objects()
            .into_iter()
            .enumerate()
            .filter(|(i, id)| {
                let in_split = match self.objects {
                    Objects::All => true,
                    Objects::Train => manifest.split.train.contains(id),
                    Objects::Test => manifest.split.test.contains(id),
                };
                in_split && self.shard.contains(*i)
            })
            .collect()
    }

    /// Label this shard's objects; `on_grasp(object_index, scored_so_far, total)` is called after
    /// every batch and may return `false` to stop (the job resumes later). Returns whether the
    /// shard is complete.
    pub fn run(
        &self,
        dataset: &Path,
        on_grasp: &(dyn Fn(usize, usize, usize) -> bool + Sync),
    ) -> Result<bool> {
        if self.trials == 0 {
            return Err(Error::invalid("--trials", "must be at least 1"));
        }
        let gripper = Gripper::load(&self.gripper)?;
        let settings = self.settings(&gripper);
        let file_name = labels_file_name(&gripper.name);
        let manifest = DatasetManifest::load(dataset)?;
        let _lock = self.shard.lock(dataset, "grasps annotate")?;
        for (i, id) in self.selected(&manifest) {
            let id = &id;
            let dir = object_dir(dataset, id);
            let final_path = dir.join(&file_name);
            if final_path.exists() {
                let existing = GraspFile::load(&final_path)?;
                if existing.settings == settings {
                    continue;
                }
                // Labels of older physics and otherwise the same settings are made again (the
                // old file stays until the new one is complete).
                let older_physics = AnnotateSettings {
                    physics: settings.physics,
                    ..existing.settings.clone()
                } == settings;
                if !older_physics {
                    return Err(Error::invalid(
                        &file_name,
                        format!(
                            "{} was labelled with other settings; delete it to relabel",
                            final_path.display()
                        ),
                    ));
                }
            }
            let (mesh, object) = dataset_grasp_object(dataset, id)?;
            let bvh = Bvh::new(&mesh);
            let mut rng = Rng::stream(self.seed ^ 0x6A5F, i as u64);
            let candidates = sample_candidates(
                &gripper,
                &mesh,
                &bvh,
                object.shape.as_ref(),
                &self.candidates,
                &mut rng,
            );
            let partial_path = dir.join(file_name.replace(".json", ".partial.json"));
            let mut scored: Vec<Grasp> = match crate::io::load_json::<Partial>(&partial_path) {
                Ok(p) if p.settings == settings && p.scored.len() <= candidates.len() => p.scored,
                _ => Vec::new(),
            };
            while scored.len() < candidates.len() {
                let start = scored.len();
                let end = (start + BATCH).min(candidates.len());
                let batch: Vec<Grasp> = (start..end)
                    .into_par_iter()
                    .map(|k| {
                        let seed = Rng::stream(self.seed, ((i as u64) << 32) | k as u64).next_u64();
                        let s = score(
                            &gripper,
                            &object,
                            &candidates[k],
                            self.trials,
                            seed,
                            &self.trial,
                        )?;
                        Ok(Grasp {
                            score: s,
                            ..candidates[k]
                        })
                    })
                    .collect::<Result<_>>()?;
                scored.extend(batch);
                crate::io::save_json(
                    &partial_path,
                    &Partial {
                        settings: settings.clone(),
                        scored: scored.clone(),
                    },
                )?;
                if !on_grasp(i, scored.len(), candidates.len()) {
                    return Ok(false);
                }
            }
            crate::io::save_json(
                &final_path,
                &GraspFile {
                    object: id.clone(),
                    settings: settings.clone(),
                    grasps: scored,
                },
            )?;
            let _ = std::fs::remove_file(&partial_path);
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests;
