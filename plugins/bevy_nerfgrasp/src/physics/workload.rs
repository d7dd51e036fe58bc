//! The core's pick-and-place benchmark workload ([`PlaceWorkload`]: shoes on a table and a
//! grasp on the first) as neural objects with simulation meshes, for the ECS half of
//! `bench place`, the examples and the host-app tests.

use std::sync::Arc;

use bevy::prelude::*;
use nerfgrasp::bench::PlaceWorkload;
use nerfgrasp::grasp::pick_place::Place;

use crate::coords::{from_core_point, object_frame_to_core, object_transform};
use crate::{ExecuteGrasp, NeuralObject, PlaceTarget, SimulationMesh};

/// Spawn the workload's shoes as neural objects with their simulation meshes, and return the
/// request that picks the first and puts it down on the workload's spot.
pub fn spawn_workload(app: &mut App, workload: &PlaceWorkload) -> Result<ExecuteGrasp, String> {
    let mut mesh = workload.shoe.mesh.as_ref().clone();
    mesh.transform(
        &object_frame_to_core().map_err(|e| e.to_string())?.inverse(),
        Vec3::ONE,
    );
    let mesh = Arc::new(mesh);
    let shoes: Vec<Entity> = workload
        .poses
        .iter()
        .enumerate()
        .map(|(k, pose)| {
            app.world_mut()
                .spawn((
                    NeuralObject {
                        name: format!("shoe_{k}"),
                    },
                    object_transform(pose),
                    SimulationMesh(mesh.clone()),
                ))
                .id()
        })
        .collect();
    let Place::Spot([x, y]) = workload.place else {
        return Err("the workload places on a spot".into());
    };
    Ok(ExecuteGrasp {
        object: shoes[0],
        grasp: workload.grasp,
        trials: 0,
        place: Some(PlaceTarget {
            at: from_core_point(Vec3::new(x, y, 0.0)),
            bin: None,
        }),
    })
}
