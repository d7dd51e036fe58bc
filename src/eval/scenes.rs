//! The falling scenes as one resumable job: `eval views`, `pick`, `clear` and `ceiling` walk
//! them scene by scene, each scene's result cached so that a rerun skips what is done.

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{Step, cached};
use crate::data::falling::FallingScene;
use crate::error::{Error, Result};
use crate::grasp::gripper::Gripper;
use crate::job::JobLock;

/// The ids of `dataset`'s falling scenes (folders of `scenes/` with a `transforms.json`),
/// sorted, the first `max`.
pub(super) fn scene_ids(dataset: &Path, max: Option<usize>) -> std::io::Result<Vec<String>> {
    let mut ids: Vec<String> = std::fs::read_dir(dataset.join("scenes"))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("transforms.json").exists())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    ids.sort();
    if let Some(n) = max {
        ids.truncate(n);
    }
    Ok(ids)
}

/// [`scene_ids`], where a dataset without falling scenes is an error that says how to make them.
fn falling_scenes(dataset: &Path, max: Option<usize>) -> Result<Vec<String>> {
    let scenes = dataset.join("scenes");
    let ids = scene_ids(dataset, max).map_err(|e| Error::io(&scenes, e))?;
    if ids.is_empty() {
        return Err(Error::invalid(
            "scenes",
            format!(
                "{} has no falling scenes (make them with `nerfgrasp dataset falling`)",
                scenes.display()
            ),
        ));
    }
    Ok(ids)
}

/// `run` on each falling scene (the first `max`), its result cached under `<out>/<kind>/`
/// by `key`, with progress reported per scene.
pub(super) fn each_scene<K, T>(
    dataset: &Path,
    max: Option<usize>,
    out: Option<&Path>,
    kind: &str,
    key: &K,
    progress: &dyn Fn(&Step),
    run: impl Fn(&FallingScene) -> Result<T>,
) -> Result<Vec<T>>
where
    K: Serialize + DeserializeOwned + PartialEq + Clone,
    T: Serialize + DeserializeOwned,
{
    let ids = falling_scenes(dataset, max)?;
    let mut results = Vec::with_capacity(ids.len());
    for (n, id) in ids.iter().enumerate() {
        progress(&Step {
            stage: "falling scenes",
            index: n,
            total: ids.len(),
            item: id,
            note: "",
        });
        let scene = FallingScene::load(dataset, id)?;
        results.push(cached(out, kind, id, key, || run(&scene))?);
    }
    Ok(results)
}

/// Where and how a physics job over the falling scenes runs: the `job` named in `out`'s lock,
/// the folder `kind` of `out` its scenes are cached in, and the first `max` scenes.
pub(super) struct PhysicsJob<'a> {
    /// The job's name, as a second job on the same `out` is told who holds it.
    pub job: &'a str,
    /// The dataset with the falling scenes.
    pub dataset: &'a Path,
    /// Only the first this many scenes.
    pub max: Option<usize>,
    /// Where finished scenes are kept (none: nothing is kept).
    pub out: Option<&'a Path>,
    /// The folder of `out` the scenes' results go in.
    pub kind: &'a str,
}

impl PhysicsJob<'_> {
    /// [`each_scene`] for results that come out of physics with `gripper`: `out` is locked
    /// against a second job, and each scene's result is keyed by `key`, the gripper and the
    /// physics version, so that a rerun with another hand or another physics recomputes it.
    pub(super) fn run<K, T>(
        &self,
        key: K,
        gripper: &Gripper,
        progress: &dyn Fn(&Step),
        run: impl Fn(&FallingScene) -> Result<T>,
    ) -> Result<Vec<T>>
    where
        K: Serialize + DeserializeOwned + PartialEq + Clone,
        T: Serialize + DeserializeOwned,
    {
        let _lock = self
            .out
            .map(|o| JobLock::acquire(o, self.job))
            .transpose()?;
        let key = (
            key,
            gripper.fingerprint(),
            crate::physics::PHYSICS_VERSION,
            crate::grasp::planner::PLANNER_VERSION,
        );
        each_scene(
            self.dataset,
            self.max,
            self.out,
            self.kind,
            &key,
            progress,
            run,
        )
    }
}
