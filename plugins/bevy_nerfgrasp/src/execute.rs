//! Executing grasps: the grasp-physics trials on an object's simulation mesh, on the
//! `AsyncComputeTaskPool`; when a target is given, then a pick and place in the app's physics
//! world ([`crate::physics`]) among every object that has a simulation mesh.

use std::sync::Arc;

use bevy::prelude::*;
use nerfgrasp::grasp::trial::{GraspObject, TrialConfig, run_trial, verify};
use nerfgrasp::physics::collider::{ConvexParts, Decomposition};
use nerfgrasp::pose::Pose;
use rapier3d::geometry::SharedShape;

use crate::coords::{object_frame_to_core, object_pose};
use crate::model::{Loaded, NerfgraspModel, held_requests};
use crate::physics::{ObjectBody, PickPlaceQueue, PreparedRun};
use crate::snapshot::not_a;
use crate::tasks::{TaskList, none_in};
use crate::{
    ExecuteGrasp, GraspExecuted, NerfgraspError, NerfgraspSystems, NeuralObject, SimulationMesh,
};

/// What an execution's task hands back.
enum Executed {
    /// Trials only: the answer.
    Done(GraspExecuted),
    /// Trials done; the pick and place is to run in the physics world.
    Place(Box<PreparedRun>),
    Failed(NerfgraspError),
}

fn failed(error: nerfgrasp::Error) -> Executed {
    Executed::Failed(NerfgraspError {
        request: "execute grasp",
        error,
    })
}

/// Executes grasps on request: the trials here, a pick and place then handed to
/// [`crate::physics`]. [`crate::NerfgraspPlugin`] adds it.
pub struct ExecutionPlugin;

impl Plugin for ExecutionPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TaskList<Executed>>()
            .add_message::<ExecuteGrasp>()
            .add_message::<GraspExecuted>()
            .add_systems(
                PostUpdate,
                (
                    start_executions.in_set(NerfgraspSystems::Start),
                    finish_executions.in_set(NerfgraspSystems::Finish),
                ),
            );
    }
}

/// No execution's trials in flight.
pub(crate) fn is_idle(world: &World) -> bool {
    none_in::<Executed>(world)
}

/// Finished trials: the answer, or the pick and place queued for the physics world.
fn finish_executions(
    mut tasks: ResMut<TaskList<Executed>>,
    mut queue: ResMut<PickPlaceQueue>,
    mut executed: MessageWriter<GraspExecuted>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    for done in tasks.finished() {
        match done {
            Executed::Done(message) => {
                executed.write(message);
            }
            Executed::Place(run) => queue.push(*run),
            Executed::Failed(error) => {
                errors.write(error);
            }
        }
    }
}

/// An object's simulation mesh (its Y-up frame) as the core's collider (its Z-up frame).
///
/// Still V-HACD's hulls, not the core's default carved parts: with the carved parts of a cube,
/// a pick and place through bevy_rapier no longer steps as the core's does (124 against 128
/// trajectory samples) and a missed second pick leaves the cube's entity near its neighbour's
/// place (`tests/headless.rs`); until that is understood the plugin keeps the collider it was
/// tested with.
fn grasp_shape(mesh: &nerfgrasp::mesh::TriMesh) -> nerfgrasp::Result<SharedShape> {
    let mut mesh = mesh.clone();
    mesh.transform(&object_frame_to_core()?, Vec3::ONE);
    ConvexParts::decompose(&mesh, Decomposition::Vhacd { resolution: 64 })?.shape()
}

/// The grasped object's collider: already in the physics world, or to be made from its mesh.
enum PickedShape {
    Made(SharedShape),
    FromMesh(Arc<nerfgrasp::mesh::TriMesh>),
}

impl PickedShape {
    fn shape(&self) -> nerfgrasp::Result<SharedShape> {
        match self {
            PickedShape::Made(shape) => Ok(shape.clone()),
            PickedShape::FromMesh(mesh) => grasp_shape(mesh),
        }
    }
}

/// Everything an execution needs, taken from the world when it starts.
struct Execution {
    loaded: Loaded,
    picked: PickedShape,
    pose: Pose,
    /// For a pick and place: the other objects with a simulation mesh and no body yet.
    new_bodies: Vec<(Entity, Arc<nerfgrasp::mesh::TriMesh>)>,
}

/// Every neural object, with its simulation mesh and its body where it has them.
type ExecutableObjects<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static GlobalTransform,
        Option<&'static SimulationMesh>,
        Option<&'static ObjectBody>,
    ),
    With<NeuralObject>,
>;

fn start_executions(
    mut requests: MessageReader<ExecuteGrasp>,
    mut held: Local<Vec<ExecuteGrasp>>,
    objects: ExecutableObjects,
    model: Res<NerfgraspModel>,
    mut tasks: ResMut<TaskList<Executed>>,
) {
    for request in held_requests(&mut requests, &mut held, &model) {
        let prepared = (|| {
            let loaded = model.get()?.clone();
            let (_, global, mesh, body) = objects
                .get(request.object)
                .map_err(|_| not_a("neural object", request.object))?;
            let picked = match (body, mesh) {
                (Some(body), _) => PickedShape::Made(body.shape.clone()),
                (None, Some(mesh)) => PickedShape::FromMesh(mesh.0.clone()),
                (None, None) => {
                    return Err(nerfgrasp::Error::invalid(
                        format!("{}", request.object),
                        "has no SimulationMesh to execute a grasp on",
                    ));
                }
            };
            let pose = object_pose(global)?;
            let new_bodies = match request.place {
                None => Vec::new(),
                Some(_) => objects
                    .iter()
                    .filter(|(entity, ..)| *entity != request.object)
                    .filter_map(|(entity, _, mesh, body)| match (mesh, body) {
                        (Some(mesh), None) => Some((entity, mesh.0.clone())),
                        _ => None,
                    })
                    .collect(),
            };
            Ok::<_, nerfgrasp::Error>(Execution {
                loaded,
                picked,
                pose,
                new_bodies,
            })
        })();
        tasks.spawn(move || {
            let execution = match prepared {
                Ok(p) => p,
                Err(error) => return failed(error),
            };
            execute(request, execution).unwrap_or_else(failed)
        });
    }
}

/// The trials; for a pick and place, then the colliders it needs, to run in the physics world.
fn execute(request: ExecuteGrasp, run: Execution) -> nerfgrasp::Result<Executed> {
    let gripper = run.loaded.gripper.as_ref();
    let object = GraspObject::new(run.picked.shape()?);
    // The trials hold the object at the origin of its own (core, Z-up) frame.
    let grasp = request.grasp.transformed(&run.pose.inverse());
    let trial = TrialConfig::default();
    let held = run_trial(gripper, &object, &grasp.pose()?, &trial).held;
    let score = if request.trials > 0 {
        Some(verify(gripper, &object, &[grasp], request.trials, 0, &trial)?[0])
    } else {
        None
    };
    if request.place.is_none() {
        return Ok(Executed::Done(GraspExecuted {
            object: request.object,
            held,
            score,
            placed: None,
        }));
    }
    let mut new_bodies = Vec::with_capacity(run.new_bodies.len() + 1);
    if let PickedShape::FromMesh(_) = run.picked {
        new_bodies.push((request.object, object.shape));
    }
    for (entity, mesh) in &run.new_bodies {
        new_bodies.push((*entity, grasp_shape(mesh)?));
    }
    Ok(Executed::Place(Box::new(PreparedRun {
        request,
        held,
        score,
        new_bodies,
    })))
}
