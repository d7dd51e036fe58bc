//! Rendering on the CPU: every `NeuralCamera` the GPU pass does not draw is rendered by the
//! core's renderer on the `AsyncComputeTaskPool` whenever it, an object or the scenery
//! changed, one render per camera in flight; the render lands as its `NeuralFrame`.

use bevy::prelude::*;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::render::{RenderOptions, RenderedImage, render_image};

use crate::model::NerfgraspModel;
use crate::render::{CameraShadows, NeuralCamera, NeuralFrame, Scenery};
use crate::snapshot::{ObjectQuery, core_camera, snapshot};
use crate::tasks::TaskList;
use crate::{Latent, NerfgraspError, NerfgraspSystems, NeuralObject, ObjectVolume};

/// A camera's finished render.
type Rendered = (Entity, Result<RenderedImage, NerfgraspError>);

/// Renders in flight, and the cameras that wait for them.
#[derive(Resource, Default)]
pub(crate) struct CpuRenders {
    tasks: TaskList<Rendered>,
    /// Cameras with a render in flight.
    rendering: Vec<Entity>,
    /// Cameras whose view changed since their render in flight began: rendered again next.
    stale: Vec<Entity>,
}

/// Renders neural cameras on the CPU. [`crate::NerfgraspPlugin`] adds it.
pub struct CpuRenderPlugin;

impl Plugin for CpuRenderPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<CpuRenders>().add_systems(
            PostUpdate,
            (
                start_renders.in_set(NerfgraspSystems::Start),
                finish_renders.in_set(NerfgraspSystems::Finish),
            ),
        );
    }
}

/// No render in flight and no camera waiting to be rendered again.
pub(crate) fn is_idle(world: &World) -> bool {
    world
        .get_resource::<CpuRenders>()
        .is_none_or(|r| r.tasks.is_empty() && r.stale.is_empty())
}

/// A neural object that moved or changed since the system last ran.
type ChangedObject = (
    With<NeuralObject>,
    Or<(
        Changed<GlobalTransform>,
        Changed<Latent>,
        Changed<ObjectVolume>,
    )>,
);

/// Cameras the CPU renders: those the GPU path does not.
#[cfg(feature = "gpu")]
type CpuRendered = Without<crate::gpu::GpuNeuralCamera>;
#[cfg(not(feature = "gpu"))]
type CpuRendered = ();

/// What a CPU render needs of a camera.
type CpuCamera<'a> = (
    Entity,
    &'a NeuralCamera,
    Ref<'a, GlobalTransform>,
    Option<&'a NeuralFrame>,
);

/// Renders every `NeuralCamera` on the CPU path when it, any object or the scenery changed (or
/// it has no frame yet), one render per camera in flight.
fn start_renders(
    cameras: Query<CpuCamera, CpuRendered>,
    objects: ObjectQuery,
    changed: Query<(), ChangedObject>,
    mut scenery: Scenery,
    model: Res<NerfgraspModel>,
    mut in_flight: ResMut<CpuRenders>,
) {
    let scenery_changed = scenery.changed();
    let Ok(loaded) = model.get() else {
        return;
    };
    let scene_changed = !changed.is_empty() || scenery_changed;
    // Cameras that are gone need no render.
    in_flight.stale.retain(|&e| cameras.contains(e));
    // What every camera rendered this frame sees: taken once, when the first needs it.
    let mut now = None;
    for (entity, camera, global, frame) in &cameras {
        let rendering = in_flight.rendering.contains(&entity);
        let changed = scene_changed || global.is_changed() || (frame.is_none() && !rendering);
        let was_stale = in_flight.stale.contains(&entity);
        if rendering {
            // Rendered again once the render in flight is in.
            if changed && !was_stale {
                in_flight.stale.push(entity);
            }
            continue;
        }
        if !(changed || was_stale) {
            continue;
        }
        in_flight.stale.retain(|&e| e != entity);
        let seen = now
            .get_or_insert_with(|| {
                Ok::<_, nerfgrasp::Error>((snapshot(&objects, loaded)?.1, scenery.boxes()?))
            })
            .clone();
        let prepared =
            core_camera(camera, &global).and_then(|c| seen.map(|(scene, boxes)| (c, scene, boxes)));
        let (params, samples, shadows) = (
            loaded.model.clone(),
            camera.samples_per_ray,
            camera.shadows.map(CameraShadows::to_core),
        );
        in_flight.rendering.push(entity);
        in_flight.tasks.spawn(move || {
            let failed = |error| {
                (
                    entity,
                    Err(NerfgraspError {
                        request: "render",
                        error,
                    }),
                )
            };
            let (core, scene, scenery) = match prepared {
                Ok(p) => p,
                Err(error) => return failed(error),
            };
            let decoder = CpuDecoder::new(&params.params);
            let field = match decoder.for_scene(&scene) {
                Ok(f) => f,
                Err(e) => return failed(e),
            };
            let options = RenderOptions {
                samples_per_ray: samples,
                shadows,
                scenery,
                ..RenderOptions::default()
            };
            (
                entity,
                Ok(render_image(&scene, &field, &core, &options, &|_| {})),
            )
        });
    }
}

/// Finished renders become their cameras' `NeuralFrame`.
fn finish_renders(
    mut commands: Commands,
    mut in_flight: ResMut<CpuRenders>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    for (camera, done) in in_flight.tasks.finished() {
        in_flight.rendering.retain(|&c| c != camera);
        match done {
            Ok(image) => {
                if let Ok(mut e) = commands.get_entity(camera) {
                    e.insert(NeuralFrame(image));
                }
            }
            Err(error) => {
                errors.write(error);
            }
        }
    }
}
