//! Executing grasps: the grasp-physics trials on an object's simulation mesh and, when a
//! target is given, a pick and place on the table among every object that has one. The objects
//! then take the poses physics left them in.

use std::sync::Arc;

use bevy::prelude::*;
use nerfgrasp::grasp::pick_place::{PickPlaceConfig, pick_and_place};
use nerfgrasp::grasp::trial::{GraspObject, TrialConfig, run_trial, verify};
use nerfgrasp::physics::collider::{ConvexParts, DEFAULT_RESOLUTION};
use nerfgrasp::pose::Pose;

use crate::coords::{
    from_core_point, from_core_rotation, object_frame_to_core, object_pose, object_transform,
};
use crate::model::{Loaded, NerfgraspModel};
use crate::work::{Done, InFlight, fail};
use crate::{ExecuteGrasp, GraspExecuted, NeuralObject, Placed, SimulationMesh, TrajectorySample};

/// An object's simulation mesh (its Y-up frame) as the core's collider (its Z-up frame).
fn grasp_object(mesh: &nerfgrasp::mesh::TriMesh) -> nerfgrasp::Result<GraspObject> {
    let mut mesh = mesh.clone();
    mesh.transform(&object_frame_to_core()?, Vec3::ONE);
    let parts = ConvexParts::decompose(&mesh, DEFAULT_RESOLUTION)?;
    Ok(GraspObject {
        shape: parts.shape()?,
    })
}

/// Everything an execution needs, taken from the world when it starts.
struct Execution {
    loaded: Loaded,
    /// The grasped object first; for a pick and place, then every other object with a
    /// simulation mesh.
    table: Vec<(Entity, Arc<nerfgrasp::mesh::TriMesh>, Pose)>,
}

pub(crate) fn start_executions(
    mut requests: MessageReader<ExecuteGrasp>,
    objects: Query<(Entity, &GlobalTransform, Option<&SimulationMesh>), With<NeuralObject>>,
    model: Res<NerfgraspModel>,
    mut in_flight: ResMut<InFlight>,
) {
    for request in requests.read() {
        let request = request.clone();
        let prepared = (|| {
            let loaded = model.get()?.clone();
            let (_, global, mesh) = objects
                .get(request.object)
                .map_err(|_| format!("{} is not a neural object", request.object))?;
            let mesh = mesh.ok_or_else(|| {
                format!(
                    "{} has no SimulationMesh to execute a grasp on",
                    request.object
                )
            })?;
            let pose = object_pose(global).map_err(|e| e.to_string())?;
            let mut table = vec![(request.object, mesh.0.clone(), pose)];
            if request.place.is_some() {
                for (entity, global, mesh) in &objects {
                    if let (Some(mesh), true) = (mesh, entity != request.object) {
                        let pose = object_pose(global).map_err(|e| e.to_string())?;
                        table.push((entity, mesh.0.clone(), pose));
                    }
                }
            }
            Ok::<_, String>(Execution { loaded, table })
        })();
        in_flight.spawn(move || {
            let execution = match prepared {
                Ok(p) => p,
                Err(message) => return fail("execute grasp", message),
            };
            match execute(&request, &execution) {
                Ok((done, moved)) => Done::Executed(done, moved),
                Err(e) => fail("execute grasp", e.to_string()),
            }
        });
    }
}

/// The trials (and the pick and place, when asked for); returns the result and where the
/// objects ended up.
fn execute(
    request: &ExecuteGrasp,
    run: &Execution,
) -> nerfgrasp::Result<(GraspExecuted, Vec<(Entity, Transform)>)> {
    let gripper = run.loaded.gripper.as_ref();
    let (_, mesh, pose) = &run.table[0];
    let object = grasp_object(mesh)?;
    // The trials hold the object at the origin of its own (core, Z-up) frame.
    let grasp = request.grasp.transformed(&pose.inverse());
    let trial = TrialConfig::default();
    let held = run_trial(gripper, &object, &grasp.pose()?, &trial).held;
    let score = if request.trials > 0 {
        Some(verify(gripper, &object, &[grasp], request.trials, 0, &trial)?[0])
    } else {
        None
    };
    let mut moved = Vec::new();
    let placed = match request.place {
        None => None,
        Some(target) => {
            // The grasped object's collider is the trials' one; the others are decomposed here.
            let mut on_table = vec![(object.clone(), *pose)];
            for (_, mesh, pose) in &run.table[1..] {
                on_table.push((grasp_object(mesh)?, *pose));
            }
            let (place, table) = target.to_core();
            let out = pick_and_place(
                gripper,
                &on_table,
                0,
                &request.grasp,
                &place,
                table,
                &PickPlaceConfig::default(),
            )?;
            for ((entity, _, _), pose) in run.table.iter().zip(&out.final_poses) {
                moved.push((*entity, object_transform(pose)));
            }
            Some(Placed {
                held: out.held,
                placed: out.placed,
                distance: out.distance,
                trajectory: out
                    .trajectory
                    .iter()
                    .map(|s| TrajectorySample {
                        time: s.time,
                        phase: s.phase,
                        tcp: Transform {
                            translation: from_core_point(s.tcp.translation()),
                            rotation: from_core_rotation(s.tcp.rotation()),
                            scale: Vec3::ONE,
                        },
                        object: object_transform(&s.object),
                    })
                    .collect(),
            })
        }
    };
    Ok((
        GraspExecuted {
            object: request.object,
            held,
            score,
            placed,
        },
        moved,
    ))
}
