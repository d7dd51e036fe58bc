//! Proposing grasps: `ProposeGrasps` requests become proposals on the `AsyncComputeTaskPool`
//! (the core's `grasp::planner`), filtered across the scene, and finished ones land as each
//! object's `GraspProposals` and a `GraspsProposed`.

use bevy::prelude::*;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::grasp::planner::propose_on;
use nerfgrasp::grasp::propose::ProposalConfig;

use crate::coords::{from_core_point, from_core_rotation};
use crate::model::{NerfgraspModel, held_requests};
use crate::snapshot::{ObjectQuery, not_a, snapshot};
use crate::tasks::{TaskList, none_in};
use crate::{
    GraspProposals, GraspsProposed, NerfgraspError, NerfgraspSystems, ProposeGrasps, ProposedGrasp,
};

/// Finished proposals: the best over the scene, and every object of the snapshot (each gets
/// its share, possibly none).
type Proposed = Result<(Vec<(Entity, ProposedGrasp)>, Vec<Entity>), NerfgraspError>;

/// Proposes grasps on request. [`crate::NerfgraspPlugin`] adds it.
pub struct ProposingPlugin;

impl Plugin for ProposingPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TaskList<Proposed>>()
            .add_message::<ProposeGrasps>()
            .add_message::<GraspsProposed>()
            .add_systems(
                PostUpdate,
                (
                    start_proposals.in_set(NerfgraspSystems::Start),
                    finish_proposals.in_set(NerfgraspSystems::Finish),
                ),
            );
    }
}

/// No proposal in flight.
pub(crate) fn is_idle(world: &World) -> bool {
    none_in::<Proposed>(world)
}

fn failed(error: nerfgrasp::Error) -> Proposed {
    Err(NerfgraspError {
        request: "propose grasps",
        error,
    })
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
        filter: filter.map(Into::into),
    }
}

fn start_proposals(
    mut requests: MessageReader<ProposeGrasps>,
    mut held: Local<Vec<ProposeGrasps>>,
    objects: ObjectQuery,
    model: Res<NerfgraspModel>,
    mut tasks: ResMut<TaskList<Proposed>>,
) {
    for request in held_requests(&mut requests, &mut held, &model) {
        let prepared = model
            .get()
            .and_then(|loaded| Ok((loaded.clone(), snapshot(&objects, loaded)?)));
        tasks.spawn(move || {
            let (loaded, (entities, scene)) = match prepared {
                Ok(p) => p,
                Err(error) => return failed(error),
            };
            let filter = nerfgrasp::grasp::filter::FilterConfig {
                // Bevy's Y is the core's Z.
                ground: request.ground.or(loaded.filter.ground),
                approach: request.approach,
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
                        .ok_or_else(|| not_a("neural object", *e))
                };
                match request.objects.iter().map(index).collect() {
                    Ok(on) => on,
                    Err(error) => return failed(error),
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
                Ok(proposals) => Ok((
                    proposals
                        .iter()
                        .map(|p| (entities[p.object], proposed(p.grasp, p.filter)))
                        .collect(),
                    entities,
                )),
                Err(e) => failed(e),
            }
        });
    }
}

/// Finished proposals: each object's share as its `GraspProposals`, and the message.
fn finish_proposals(
    mut commands: Commands,
    mut tasks: ResMut<TaskList<Proposed>>,
    mut proposed_out: MessageWriter<GraspsProposed>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    for done in tasks.finished() {
        match done {
            Ok((best, entities)) => {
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
            Err(error) => {
                errors.write(error);
            }
        }
    }
}
