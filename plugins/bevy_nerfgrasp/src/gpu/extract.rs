//! What the render world needs of the main world, packed by the core each frame: the model
//! (by reference: its weights are uploaded only when it changes), the objects and every GPU
//! camera's view.

use std::sync::Arc;

use bevy::prelude::*;
use bevy::render::Extract;
use nerfgrasp::field::params::FieldConfig;
use nerfgrasp::render::packed::{PackedDecoder, PackedObject, PackedScene, PackedView};
use nerfgrasp::train::model::Model;

use super::{GpuNeuralCamera, NeuralTargets};
use crate::render::CameraShadows;
use crate::snapshot::{ObjectQuery, core_camera, snapshot};
use crate::{NerfgraspModel, NeuralCamera};

/// One GPU camera's part of a frame.
#[derive(Clone, Debug)]
pub(crate) struct ExtractedCamera {
    /// The camera's main-world entity (the composite finds its view by it).
    pub main: Entity,
    pub view: PackedView,
    pub targets: NeuralTargets,
    /// Near plane of the camera's Bevy projection, for depth compositing.
    pub near: f32,
}

/// This frame's neural scene, in the render world.
#[derive(Resource, Default)]
pub(crate) struct ExtractedNeural {
    pub model: Option<Arc<Model>>,
    /// The packed weights, rebuilt only when `model` is another model.
    pub decoder: Option<Arc<PackedDecoder>>,
    pub objects: Vec<PackedObject>,
    pub layer1: Vec<f32>,
    pub cameras: Vec<ExtractedCamera>,
}

impl ExtractedNeural {
    pub fn config(&self) -> Option<FieldConfig> {
        self.decoder.as_ref().map(|d| d.config)
    }
}

type GpuCameraQuery<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static NeuralCamera,
        &'static GlobalTransform,
        &'static NeuralTargets,
        Option<&'static Projection>,
    ),
    With<GpuNeuralCamera>,
>;

pub(crate) fn extract_neural(
    model: Extract<Res<NerfgraspModel>>,
    objects: Extract<ObjectQuery>,
    cameras: Extract<GpuCameraQuery>,
    mut out: ResMut<ExtractedNeural>,
) {
    out.cameras.clear();
    let Ok(loaded) = model.get() else {
        return;
    };
    if !out
        .model
        .as_ref()
        .is_some_and(|m| Arc::ptr_eq(m, &loaded.model))
    {
        out.model = Some(loaded.model.clone());
        out.decoder = Some(Arc::new(PackedDecoder::new(&loaded.model.params)));
    }
    let Ok((_, scene)) = snapshot(&objects, loaded) else {
        return;
    };
    for (entity, camera, global, targets, projection) in &cameras {
        let Ok(core) = core_camera(camera, global) else {
            continue;
        };
        let shadows = camera.shadows.map(CameraShadows::to_core);
        let Ok(packed) = PackedScene::new(
            &scene,
            &loaded.model.params,
            &core,
            camera.samples_per_ray,
            shadows.as_ref(),
        ) else {
            continue;
        };
        if out.cameras.is_empty() {
            out.objects = packed.objects;
            out.layer1 = packed.layer1;
        }
        let near = match projection {
            Some(Projection::Perspective(p)) => p.near,
            _ => PerspectiveProjection::default().near,
        };
        out.cameras.push(ExtractedCamera {
            main: entity,
            view: packed.view,
            targets: targets.clone(),
            near,
        });
    }
}
