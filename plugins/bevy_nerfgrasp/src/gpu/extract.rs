//! What the render world needs of the main world, packed by the core each frame: the model
//! (by reference: its weights are uploaded only when it changes), the objects with their
//! occupancy grids (built again only for an object whose latent or volume changed) and every
//! GPU camera's view.

use std::sync::Arc;

use bevy::prelude::*;
use bevy::render::Extract;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::field::params::FieldConfig;
use nerfgrasp::render::packed::{PackedDecoder, PackedGrid, PackedObject, PackedScene, PackedView};
use nerfgrasp::render::{OccupancyConfig, OccupancyGrid};
use nerfgrasp::scene::{NeuralObject, Scene, Volume};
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

/// The objects' occupancy grids as last built and packed, each with what it was built from, in
/// the scene's order. Building one takes (n+1)³ + n³ density queries (about 69,000 at the
/// default 32 cells); a grid whose object is unchanged costs a comparison a frame and is neither
/// rebuilt, packed again nor copied.
#[derive(Default)]
struct GridCache {
    keys: Vec<GridKey>,
    grids: Vec<PackedGrid>,
}

/// What a grid is built from: the object's latent and volume, and the grid's settings.
#[derive(Clone, Debug, PartialEq)]
struct GridKey {
    latent: Vec<f32>,
    volume: Volume,
    config: OccupancyConfig,
}

impl GridKey {
    fn matches(&self, object: &NeuralObject, config: &OccupancyConfig) -> bool {
        self.latent == object.latent && self.volume == object.volume && self.config == *config
    }
}

impl GridCache {
    /// One packed grid per object of `scene`, in its order, reusing those whose latent, volume
    /// and settings match.
    fn update(
        &mut self,
        model: &Model,
        scene: &Scene,
        config: OccupancyConfig,
    ) -> nerfgrasp::Result<&[PackedGrid]> {
        let mut old_keys = std::mem::take(&mut self.keys);
        let mut old_grids = std::mem::take(&mut self.grids);
        let mut decoder = None;
        for (i, object) in scene.objects.iter().enumerate() {
            if let Some(j) = old_keys.iter().position(|k| k.matches(object, &config)) {
                self.keys.push(old_keys.swap_remove(j));
                self.grids.push(old_grids.swap_remove(j));
                continue;
            }
            let decoder = decoder.get_or_insert_with(|| CpuDecoder::new(&model.params));
            let field = decoder.for_scene(scene)?;
            let grid = OccupancyGrid::build(&field, i as u32, &object.volume, &config);
            self.keys.push(GridKey {
                latent: object.latent.clone(),
                volume: object.volume,
                config,
            });
            self.grids.push(PackedGrid::from(&grid));
        }
        Ok(&self.grids)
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
    let out = &mut *out;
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
        .and_then(|p| p.with_skipping(grids, skipping.termination)) else {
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

#[cfg(test)]
mod tests {
    use nerfgrasp::pose::Pose;

    use super::*;

    fn scene(model: &Model, ids: [&str; 2]) -> Scene {
        let objects = ids
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let latent = model.latents.get(id).unwrap().to_vec();
                let volume = Volume::cuboid(Vec3::new(0.16, 0.07, 0.07)).unwrap();
                let pose = Pose::from_translation(Vec3::new(0.4 * i as f32, 0.0, 0.0)).unwrap();
                NeuralObject::new(*id, pose, volume, latent).unwrap()
            })
            .collect();
        Scene::new([1.0; 3], objects).unwrap()
    }

    /// A still scene reuses its packed grids as they are (the same words, not a copy); a changed
    /// latent rebuilds that object's grid alone, and it is the grid the field gives.
    #[test]
    fn grids_are_built_once_per_latent() {
        let model = Model::shipped(None).unwrap();
        let config = OccupancyConfig::default();
        let ids: Vec<String> = model.latents.ids[..3].to_vec();
        let mut cache = GridCache::default();
        let first = scene(&model, [&ids[0], &ids[1]]);
        let words =
            |grids: &[PackedGrid]| grids.iter().map(|g| g.words.as_ptr()).collect::<Vec<_>>();
        let built = words(cache.update(&model, &first, config).unwrap());
        let again = words(cache.update(&model, &first, config).unwrap());
        assert_eq!(built, again);

        let second = scene(&model, [&ids[0], &ids[2]]);
        let kept = words(cache.update(&model, &second, config).unwrap())[0];
        assert_eq!(kept, built[0]);
        let grids = cache.grids.clone();
        let field = CpuDecoder::new(&model.params);
        let expected = OccupancyGrid::build(
            &field.for_scene(&second).unwrap(),
            1,
            &second.objects[1].volume,
            &config,
        );
        assert_eq!(grids[1], PackedGrid::from(&expected));
        assert_ne!(
            grids[1],
            PackedGrid::from(&OccupancyGrid::build(
                &field.for_scene(&first).unwrap(),
                1,
                &first.objects[1].volume,
                &config,
            ))
        );
    }
}
