//! What the render world needs of the main world, packed by the core each frame: the model
//! (by reference: its weights are uploaded only when it changes), the objects with their
//! occupancy grids (built again only for an object whose latent or volume changed) and every
//! GPU camera's view.

use std::sync::Arc;

use bevy::prelude::*;
use bevy::render::Extract;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::field::params::FieldConfig;
use nerfgrasp::render::packed::{PackedDecoder, PackedObject, PackedScene, PackedView};
use nerfgrasp::render::{OccupancyConfig, OccupancyGrid};
use nerfgrasp::scene::{Scene, Volume};
use nerfgrasp::train::model::Model;

use super::{GpuNeuralCamera, GpuSkipping, NeuralTargets};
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
    pub occupancy: Vec<u32>,
    pub cameras: Vec<ExtractedCamera>,
    grids: GridCache,
}

/// The objects' occupancy grids as last built, each with what it was built from. Building one
/// takes (n+1)³ + n³ density queries (about 69,000 at the default 32 cells).
#[derive(Default)]
struct GridCache {
    built: Vec<(GridKey, OccupancyGrid)>,
}

/// What a grid is built from: the object's latent and volume, and the grid's settings.
type GridKey = (Vec<f32>, Volume, OccupancyConfig);

impl GridCache {
    /// One grid per object of `scene`, reusing those whose latent, volume and settings match.
    fn update(
        &mut self,
        model: &Model,
        scene: &Scene,
        config: OccupancyConfig,
    ) -> nerfgrasp::Result<Vec<OccupancyGrid>> {
        let keys: Vec<_> = scene
            .objects
            .iter()
            .map(|o| (o.latent.clone(), o.volume, config))
            .collect();
        let cached = |key: &GridKey| self.built.iter().find(|(k, _)| k == key).map(|(_, g)| g);
        let mut decoder = None;
        let mut grids = Vec::with_capacity(keys.len());
        for (i, key) in keys.iter().enumerate() {
            if let Some(grid) = cached(key) {
                grids.push(grid.clone());
                continue;
            }
            let decoder = decoder.get_or_insert_with(|| CpuDecoder::new(&model.params));
            let field = decoder.for_scene(scene)?;
            grids.push(OccupancyGrid::build(&field, i as u32, &key.1, &config));
        }
        self.built = keys.into_iter().zip(grids.iter().cloned()).collect();
        Ok(grids)
    }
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
    skipping: Extract<Option<Res<GpuSkipping>>>,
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
        // Grids are the old model's density.
        out.grids = GridCache::default();
    }
    let Ok((_, scene)) = snapshot(&objects, loaded) else {
        return;
    };
    let skipping = skipping.as_deref().copied().unwrap_or_default();
    let grids = match skipping.occupancy() {
        Some(config) if !cameras.is_empty() => {
            match out.grids.update(&loaded.model, &scene, config) {
                Ok(grids) => Some(grids),
                Err(_) => return,
            }
        }
        _ => None,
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
        )
        .and_then(|p| p.with_skipping(grids.as_deref(), skipping.termination)) else {
            continue;
        };
        if out.cameras.is_empty() {
            out.objects = packed.objects;
            out.layer1 = packed.layer1;
            out.occupancy = packed.occupancy;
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
