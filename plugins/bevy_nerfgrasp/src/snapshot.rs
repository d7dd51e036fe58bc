//! The neural objects and cameras as the core sees them: a snapshot of the entities, taken
//! when a task starts and converted to the core's frame. Every sub-plugin's tasks start from
//! one; it depends only on the components, `coords` and `model`, which are leaves too.

use bevy::prelude::*;
use nerfgrasp::camera::Camera;
use nerfgrasp::scene::{NeuralObject as CoreObject, Scene};

use crate::coords::{camera_pose, object_pose, object_volume};
use crate::model::Loaded;
use crate::render::NeuralCamera;
use crate::{Latent, NeuralObject, ObjectVolume};

/// The neural objects with what a snapshot reads of them.
pub type ObjectQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static NeuralObject,
        &'static GlobalTransform,
        &'static ObjectVolume,
        &'static Latent,
    ),
>;

/// An object's latent, or the mean training latent while it has none.
pub(crate) fn latent_or_mean(latent: &Latent, loaded: &Loaded) -> Vec<f32> {
    if latent.0.is_empty() {
        loaded.mean_latent.as_ref().clone()
    } else {
        latent.0.clone()
    }
}

/// The objects as a core scene (white background), in query order, with their entities.
pub fn snapshot(objects: &ObjectQuery, loaded: &Loaded) -> nerfgrasp::Result<(Vec<Entity>, Scene)> {
    let mut entities = Vec::new();
    let mut core = Vec::new();
    for (entity, object, global, volume, latent) in objects {
        let latent = latent_or_mean(latent, loaded);
        let field = object_field(object);
        let pose = object_pose(global).map_err(|e| e.within(&field))?;
        core.push(
            CoreObject::new(object.name.clone(), pose, object_volume(&volume.0), latent)
                .map_err(|e| e.within(&field))?,
        );
        entities.push(entity);
    }
    let scene = Scene::new([1.0; 3], core)?;
    scene.check_latent_dim(loaded.model.config().latent_dim)?;
    Ok((entities, scene))
}

/// How an object is named in errors: by its name, as the scene scripts name it.
pub(crate) fn object_field(object: &NeuralObject) -> String {
    format!("object[{}]", object.name)
}

/// An entity a request named that is not what the request needs, as an error.
pub(crate) fn not_a(kind: &str, entity: Entity) -> nerfgrasp::Error {
    nerfgrasp::Error::invalid(format!("{entity}"), format!("is not a {kind}"))
}

/// A `NeuralCamera` entity as a core camera.
pub(crate) fn core_camera(
    camera: &NeuralCamera,
    global: &GlobalTransform,
) -> nerfgrasp::Result<Camera> {
    Ok(Camera {
        intrinsics: camera.intrinsics,
        camera_to_world: camera_pose(global)?,
    })
}
