//! Requests become tasks on the `AsyncComputeTaskPool`; finished tasks become components and
//! messages. Every task works on a snapshot of the entities taken when it started, converted
//! to the core's frame, and calls the core: nothing here re-implements it.

use std::collections::VecDeque;

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};
use nerfgrasp::camera::Camera;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::grasp::planner::propose_on;
use nerfgrasp::grasp::propose::ProposalConfig;
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::render::{RenderOptions, RenderedImage, render_image};
use nerfgrasp::scene::{NeuralObject as CoreObject, Scene};
use nerfgrasp::train::fit::{FitConfig, FitMode, FitView, fit};

use crate::coords::{camera_pose, from_core_point, from_core_rotation, object_pose, object_volume};
use crate::model::{Loaded, NerfgraspModel};
use crate::render::{CameraShadows, NeuralCamera, NeuralFrame, Scenery};
use crate::{
    FitLatents, GraspExecuted, GraspProposals, GraspsProposed, Latent, LatentsFitted,
    NerfgraspError, NeuralObject, ObjectVolume, ProposeGrasps, ProposedGrasp,
};

/// What a finished task hands back.
pub(crate) enum Done {
    Fitted(LatentsFitted, Vec<Vec<f32>>),
    Proposed(Vec<(Entity, ProposedGrasp)>, Vec<Entity>),
    Executed(GraspExecuted),
    /// Trials done; the pick and place is to run in the physics world.
    Place(Box<crate::physics::PreparedRun>),
    Rendered(Entity, RenderedImage),
    RenderFailed(Entity, NerfgraspError),
    Failed(NerfgraspError),
}

/// Tasks in flight.
#[derive(Resource, Default)]
pub struct InFlight {
    tasks: Vec<Task<Done>>,
    /// Cameras with a render in flight.
    pub(crate) rendering: Vec<Entity>,
    /// Cameras whose view changed since their render in flight began: rendered again next.
    pub(crate) stale: Vec<Entity>,
    /// Pick and places waiting to run in the physics world, and how many are running.
    pub(crate) placing: VecDeque<crate::physics::PreparedRun>,
    pub(crate) running: usize,
}

impl InFlight {
    /// No task, no camera waiting to be rendered again, and no pick and place waiting or
    /// running.
    pub fn is_idle(&self) -> bool {
        self.tasks.is_empty()
            && self.stale.is_empty()
            && self.placing.is_empty()
            && self.running == 0
    }

    pub(crate) fn spawn(&mut self, work: impl FnOnce() -> Done + Send + 'static) {
        self.tasks
            .push(AsyncComputeTaskPool::get().spawn(async move { work() }));
    }
}

pub(crate) type ObjectQuery<'w, 's> = Query<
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
fn latent_or_mean(latent: &Latent, loaded: &Loaded) -> Vec<f32> {
    if latent.0.is_empty() {
        loaded.mean_latent.as_ref().clone()
    } else {
        latent.0.clone()
    }
}

/// The objects as a core scene (white background), in query order.
pub(crate) fn snapshot(
    objects: &ObjectQuery,
    loaded: &Loaded,
) -> Result<(Vec<Entity>, Scene), String> {
    let mut entities = Vec::new();
    let mut core = Vec::new();
    for (entity, object, global, volume, latent) in objects {
        let latent = latent_or_mean(latent, loaded);
        let pose = object_pose(global).map_err(|e| e.to_string())?;
        core.push(
            CoreObject::new(object.name.clone(), pose, object_volume(&volume.0), latent)
                .map_err(|e| format!("{}: {e}", object.name))?,
        );
        entities.push(entity);
    }
    let scene = Scene::new([1.0; 3], core).map_err(|e| e.to_string())?;
    scene
        .check_latent_dim(loaded.model.config().latent_dim)
        .map_err(|e| e.to_string())?;
    Ok((entities, scene))
}

/// A `NeuralCamera` entity as a core camera.
pub(crate) fn core_camera(
    camera: &NeuralCamera,
    global: &GlobalTransform,
) -> Result<Camera, String> {
    Ok(Camera {
        intrinsics: camera.intrinsics,
        camera_to_world: camera_pose(global).map_err(|e| e.to_string())?,
    })
}

pub(crate) fn fail(request: &'static str, message: String) -> Done {
    Done::Failed(NerfgraspError { request, message })
}

pub(crate) fn start_fits(
    mut requests: MessageReader<FitLatents>,
    objects: ObjectQuery,
    cameras: Query<(&NeuralCamera, &GlobalTransform)>,
    model: Res<NerfgraspModel>,
    mut in_flight: ResMut<InFlight>,
) {
    for request in requests.read() {
        let request = request.clone();
        let prepared = (|| {
            let loaded = model.get()?.clone();
            let mut volumes = Vec::new();
            let mut start = Vec::new();
            for &entity in &request.objects {
                let (_, object, global, volume, latent) = objects
                    .get(entity)
                    .map_err(|_| format!("{entity} is not a neural object"))?;
                let pose = object_pose(global).map_err(|e| format!("{}: {e}", object.name))?;
                volumes.push(PlacedVolume::new(pose, object_volume(&volume.0)));
                start.push(latent_or_mean(latent, &loaded));
            }
            let mut views = Vec::new();
            for image in &request.images {
                let (camera, global) = cameras
                    .get(image.camera)
                    .map_err(|_| format!("{} is not a neural camera", image.camera))?;
                views.push(FitView {
                    camera: core_camera(camera, global)?,
                    image: image.image.clone(),
                    mask: image.mask.clone(),
                });
            }
            Ok::<_, String>((loaded, volumes, start, views))
        })();
        in_flight.spawn(move || {
            let (loaded, volumes, start, views) = match prepared {
                Ok(p) => p,
                Err(message) => return fail("fit latents", message),
            };
            let config = FitConfig {
                mode: FitMode::Latent,
                epochs: request.epochs,
                ..FitConfig::default()
            };
            match fit(&loaded.model, &volumes, &start, &views, &config, &|_, _| {
                true
            }) {
                Ok(outcome) => Done::Fitted(
                    LatentsFitted {
                        objects: request.objects,
                        psnr: outcome.psnr.last().copied().unwrap_or(f64::NAN),
                    },
                    outcome.latents,
                ),
                Err(e) => fail("fit latents", e.to_string()),
            }
        });
    }
}

/// A core world-frame grasp as Bevy sees it.
pub(crate) fn proposed(
    core: Grasp,
    filter: Option<nerfgrasp::grasp::filter::FilterVerdict>,
) -> ProposedGrasp {
    ProposedGrasp {
        transform: Transform {
            translation: from_core_point(core.position),
            rotation: from_core_rotation(glam::Quat::from_mat3(&core.rotation)),
            scale: Vec3::ONE,
        },
        score: core.score,
        core,
        filter,
    }
}

pub(crate) fn start_proposals(
    mut requests: MessageReader<ProposeGrasps>,
    objects: ObjectQuery,
    model: Res<NerfgraspModel>,
    mut in_flight: ResMut<InFlight>,
) {
    for request in requests.read() {
        let request = request.clone();
        let prepared = model
            .get()
            .and_then(|loaded| Ok((loaded.clone(), snapshot(&objects, loaded)?)));
        in_flight.spawn(move || {
            let (loaded, (entities, scene)) = match prepared {
                Ok(p) => p,
                Err(message) => return fail("propose grasps", message),
            };
            let filter = nerfgrasp::grasp::filter::FilterConfig {
                // Bevy's Y is the core's Z.
                ground: request.ground.or(loaded.filter.ground),
                ..loaded.filter.clone()
            };
            let decoder = CpuDecoder::new(&loaded.model.params);
            let config = ProposalConfig {
                top_k: request.top_k,
                resolution: request.resolution,
                min_separation: request.min_separation,
            };
            let filter_with = request.filter.then_some((loaded.clouds.as_ref(), &filter));
            let on: Vec<usize> = if request.objects.is_empty() {
                (0..entities.len()).collect()
            } else {
                let index = |e: &Entity| {
                    entities
                        .iter()
                        .position(|x| x == e)
                        .ok_or_else(|| format!("{e} is not a neural object"))
                };
                match request.objects.iter().map(index).collect() {
                    Ok(on) => on,
                    Err(message) => return fail("propose grasps", message),
                }
            };
            match propose_on(
                &decoder,
                &scene,
                &on,
                &loaded.gripper,
                &config,
                &request.method,
                filter_with,
            ) {
                Ok(proposals) => Done::Proposed(
                    proposals
                        .iter()
                        .map(|p| (entities[p.object], proposed(p.grasp, p.filter)))
                        .collect(),
                    entities,
                ),
                Err(e) => fail("propose grasps", e.to_string()),
            }
        });
    }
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
pub(crate) fn start_renders(
    cameras: Query<CpuCamera, CpuRendered>,
    objects: ObjectQuery,
    changed: Query<(), ChangedObject>,
    mut scenery: Scenery,
    model: Res<NerfgraspModel>,
    mut in_flight: ResMut<InFlight>,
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
                Ok::<_, String>((snapshot(&objects, loaded)?.1, scenery.boxes()?))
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
        in_flight.spawn(move || {
            let failed = |message: String| {
                Done::RenderFailed(
                    entity,
                    NerfgraspError {
                        request: "render",
                        message,
                    },
                )
            };
            let (core, scene, scenery) = match prepared {
                Ok(p) => p,
                Err(message) => return failed(message),
            };
            let decoder = CpuDecoder::new(&params.params);
            let field = match decoder.for_scene(&scene) {
                Ok(f) => f,
                Err(e) => return failed(e.to_string()),
            };
            let options = RenderOptions {
                samples_per_ray: samples,
                shadows,
                scenery,
                ..RenderOptions::default()
            };
            Done::Rendered(
                entity,
                render_image(&scene, &field, &core, &options, &|_| {}),
            )
        });
    }
}

/// Collect finished tasks: write their components and messages.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish_work(
    mut commands: Commands,
    mut in_flight: ResMut<InFlight>,
    mut latents: Query<&mut Latent>,
    mut fitted: MessageWriter<LatentsFitted>,
    mut proposed_out: MessageWriter<GraspsProposed>,
    mut executed: MessageWriter<GraspExecuted>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    let mut finished = Vec::new();
    in_flight.tasks.retain_mut(|task| match check_ready(task) {
        Some(done) => {
            finished.push(done);
            false
        }
        None => true,
    });
    for done in finished {
        match done {
            Done::Fitted(message, codes) => {
                for (&entity, code) in message.objects.iter().zip(codes) {
                    if let Ok(mut latent) = latents.get_mut(entity) {
                        latent.0 = code;
                    }
                }
                fitted.write(message);
            }
            Done::Proposed(best, entities) => {
                for &entity in &entities {
                    let mine = best
                        .iter()
                        .filter(|(e, _)| *e == entity)
                        .map(|(_, g)| *g)
                        .collect();
                    if let Ok(mut e) = commands.get_entity(entity) {
                        e.insert(GraspProposals(mine));
                    }
                }
                proposed_out.write(GraspsProposed { best });
            }
            Done::Executed(message) => {
                executed.write(message);
            }
            Done::Place(run) => {
                in_flight.placing.push_back(*run);
            }
            Done::Rendered(camera, image) => {
                in_flight.rendering.retain(|&c| c != camera);
                if let Ok(mut e) = commands.get_entity(camera) {
                    e.insert(NeuralFrame(image));
                }
            }
            Done::RenderFailed(camera, error) => {
                in_flight.rendering.retain(|&c| c != camera);
                errors.write(error);
            }
            Done::Failed(error) => {
                errors.write(error);
            }
        }
    }
}
