//! A pick and place as entities: a run waits its turn, brings the objects, the table, the bin's
//! walls and the gripper into the physics world, then each frame shows the core's controller
//! what the last step did and applies its next command. When the controller is done the result
//! is a `GraspExecuted` message and the gripper goes; the objects stay where physics left them.

use bevy::prelude::*;
use bevy_rapier3d::prelude::{
    Collider, ColliderMassProperties, Friction, ImpulseJoint, MassProperties, RapierConfiguration,
    RapierContextSimulation, ReadRapierContext, RigidBody, Sleeping, TimestepMode,
};
use nerfgrasp::Error;
use nerfgrasp::grasp::pick_place::{
    Observation, PickPlaceConfig, PickPlaceController, PickPlaceOutcome, Place,
};
use nerfgrasp::grasp::trial::GraspObject;
use nerfgrasp::pose::Pose;
use rapier3d::geometry::{Shape, SharedShape};

use super::context::{GraspContext, GraspPhysics, PhysicsWorld, TrialPhysics, link};
use super::hand::{GripperLink, SpawnedHand};
use crate::coords::{
    body_pose, body_transform, core_object_frame, from_core_point, object_pose, object_transform,
};
use crate::model::NerfgraspModel;
use crate::{ExecuteGrasp, GraspExecuted, NerfgraspError, NeuralObject, Placed, TrajectorySample};

/// The fixed table: a half-space below `Transform.translation.y`.
#[derive(Component, Clone, Copy, Debug)]
pub struct PhysicsTable;

/// A wall of the bin on the table (a fixed box of these half extents, in its own frame).
#[derive(Component, Clone, Copy, Debug)]
pub struct BinWall {
    /// Half the wall's size along its axes, metres.
    pub half_extents: Vec3,
}

/// An object in the physics world: a dynamic body whose collider (a child entity) is `shape`.
#[derive(Component, Clone)]
pub struct ObjectBody {
    /// The convex pieces of its simulation mesh, in the core's (Z-up) object frame, as the
    /// grasp trials hold them.
    pub shape: SharedShape,
    /// The child entity holding the collider.
    pub collider: Entity,
}

/// The collider entity of an [`ObjectBody`].
#[derive(Component, Clone, Copy, Debug)]
pub struct ObjectCollider;

/// A pick and place whose trials are done, waiting to run in the physics world.
pub(crate) struct PreparedRun {
    pub request: ExecuteGrasp,
    /// The unperturbed trial's verdict and the perturbed trials' score.
    pub held: bool,
    pub score: Option<f32>,
    /// Collider shapes (core object frame) for the objects that have no body yet.
    pub new_bodies: Vec<(Entity, SharedShape)>,
}

/// Pick and places whose trials are done, waiting their turn, and the one under way.
#[derive(Resource, Default)]
pub(crate) struct PickPlaceQueue {
    waiting: std::collections::VecDeque<PreparedRun>,
    /// The run entity under way.
    running: Option<Entity>,
}

impl PickPlaceQueue {
    pub fn push(&mut self, run: PreparedRun) {
        self.waiting.push_back(run);
    }

    pub fn is_running(&self) -> bool {
        self.running.is_some()
    }

    pub fn is_idle(&self) -> bool {
        self.waiting.is_empty() && self.running.is_none()
    }
}

/// A pick and place under way.
#[derive(Component)]
pub struct PickPlaceRun {
    request: ExecuteGrasp,
    object_collider: Entity,
    held: bool,
    score: Option<f32>,
    controller: PickPlaceController,
    hand: SpawnedHand,
    /// Its first frame only brings the bodies into rapier.
    started: bool,
}

/// Start the next queued run when none is under way.
#[allow(clippy::too_many_arguments)]
pub(crate) fn start_runs(
    mut commands: Commands,
    mut queue: ResMut<PickPlaceQueue>,
    model: Res<NerfgraspModel>,
    objects: Query<(Entity, &GlobalTransform, Option<&ObjectBody>), With<NeuralObject>>,
    tables: Query<(), With<PhysicsTable>>,
    walls: Query<Entity, With<BinWall>>,
    contexts: Query<(Entity, &RapierConfiguration, &RapierContextSimulation), With<GraspContext>>,
    (physics, timestep): (Res<GraspPhysics>, Option<Res<TimestepMode>>),
    mut executed: MessageWriter<GraspExecuted>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    if queue.is_running() {
        return;
    }
    let Some(run) = queue.waiting.pop_front() else {
        return;
    };
    let Some(target) = run.request.place else {
        return;
    };
    let started = (|| -> nerfgrasp::Result<Option<PickPlaceRun>> {
        let loaded = model.get()?;
        let gripper = loaded.gripper.as_ref();
        let Ok((context, configuration, simulation)) = contexts.single() else {
            return Err(Error::invalid(
                "physics",
                "the plugin has no rapier context to run in",
            ));
        };
        if physics.world == PhysicsWorld::Host {
            let timestep = timestep.as_deref().copied().unwrap_or_default();
            if let Some(problem) =
                TrialPhysics::new().mismatch(&timestep, configuration, simulation)
            {
                return Err(Error::invalid("PhysicsWorld::Host", problem));
            }
        }
        let config = PickPlaceConfig::default();
        let friction = config.trial.friction;
        let (place, table) = target.to_core();
        // Every object in the physics world, with its shape and core pose.
        let mut bodies: Vec<(Entity, SharedShape, Pose)> = Vec::new();
        for (entity, global, body) in &objects {
            let shape = match (body, run.new_bodies.iter().find(|(e, _)| *e == entity)) {
                (Some(body), _) => body.shape.clone(),
                (None, Some((_, shape))) => shape.clone(),
                (None, None) => continue,
            };
            bodies.push((entity, shape, object_pose(global)?));
        }
        let Some((_, shape0, object_pose0)) =
            bodies.iter().find(|(e, ..)| *e == run.request.object)
        else {
            return Err(Error::invalid(
                format!("{}", run.request.object),
                "has no body to pick",
            ));
        };
        let controller = PickPlaceController::new(
            gripper,
            &run.request.grasp,
            &place,
            (shape0.as_ref(), *object_pose0),
            table,
            &config,
        )?;
        let posed: Vec<(&dyn Shape, Pose)> = bodies
            .iter()
            .map(|(_, shape, pose)| (shape.as_ref(), *pose))
            .collect();
        if controller.blocked(gripper, &posed) {
            let outcome = controller.blocked_outcome(Vec::new());
            executed.write(executed_message(
                &run.request,
                run.held,
                run.score,
                &outcome,
            ));
            return Ok(None);
        }

        if tables.is_empty() {
            spawn_table(&mut commands, context, table, friction);
        }
        put_up_bin(&mut commands, context, &walls, &place, table, friction);
        let object_collider = bring_into_physics(&mut commands, context, &objects, &run, &config)?;
        let hand = SpawnedHand::spawn(
            &mut commands,
            context,
            gripper,
            &controller.palm_start(),
            &config.trial,
        );
        Ok(Some(PickPlaceRun {
            request: run.request.clone(),
            object_collider,
            held: run.held,
            score: run.score,
            controller,
            hand,
            started: false,
        }))
    })();
    match started {
        Ok(Some(pick_place)) => {
            queue.running = Some(
                commands
                    .spawn((Name::new("pick and place"), pick_place))
                    .id(),
            );
        }
        Ok(None) => {}
        Err(error) => {
            errors.write(NerfgraspError {
                request: "execute grasp",
                error,
            });
        }
    }
}

/// The fixed table: a half-space whose top is the core's `z = height`.
fn spawn_table(commands: &mut Commands, context: Entity, height: f32, friction: f32) {
    commands.spawn((
        PhysicsTable,
        link(context),
        Name::new("table"),
        Collider::halfspace(Vec3::Y).expect("non-zero normal"),
        Transform::from_translation(from_core_point(Vec3::Z * height)),
        Friction::coefficient(friction),
    ));
}

/// The bin's walls for this run (none for a spot), replacing any earlier bin's.
fn put_up_bin(
    commands: &mut Commands,
    context: Entity,
    walls: &Query<Entity, With<BinWall>>,
    place: &Place,
    table: f32,
    friction: f32,
) {
    for wall in walls {
        commands.entity(wall).despawn();
    }
    if let Place::Bin(bin) = place {
        for (pose, half) in bin.walls(table) {
            commands.spawn((
                BinWall { half_extents: half },
                link(context),
                Name::new("bin wall"),
                Collider::cuboid(half.x, half.y, half.z),
                body_transform(&pose),
                Friction::coefficient(friction),
            ));
        }
    }
}

/// Wake the objects already in the physics world and bring the run's new ones in; returns the
/// picked object's collider entity.
fn bring_into_physics(
    commands: &mut Commands,
    context: Entity,
    objects: &Query<(Entity, &GlobalTransform, Option<&ObjectBody>), With<NeuralObject>>,
    run: &PreparedRun,
    config: &PickPlaceConfig,
) -> nerfgrasp::Result<Entity> {
    let mut picked = None;
    for (entity, _, body) in objects {
        if let Some(body) = body {
            commands.entity(entity).insert(RigidBody::Dynamic);
            if entity == run.request.object {
                picked = Some(body.collider);
            }
        }
    }
    for (entity, shape) in &run.new_bodies {
        let collider = commands
            .spawn((
                ObjectCollider,
                link(context),
                Collider::from(shape.clone()),
                Transform::from_rotation(core_object_frame()),
                // The core's mass properties, number for number, so that a run here and the
                // core's own of the same scene step alike.
                ColliderMassProperties::MassProperties(MassProperties::from_rapier(
                    GraspObject::new(shape.clone()).mass_properties(config.trial.object_density),
                )),
                Friction::coefficient(config.trial.friction),
                ChildOf(*entity),
            ))
            .id();
        commands.entity(*entity).insert((
            RigidBody::Dynamic,
            link(context),
            Sleeping::disabled(),
            ObjectBody {
                shape: shape.clone(),
                collider,
            },
        ));
        if *entity == run.request.object {
            picked = Some(collider);
        }
    }
    picked.ok_or_else(|| Error::invalid(format!("{}", run.request.object), "has no collider"))
}

/// Observe the last step, and apply the controller's command for the next one; finish a run
/// the controller is done with.
#[allow(clippy::too_many_arguments)]
pub(crate) fn drive_runs(
    mut commands: Commands,
    mut runs: Query<(Entity, &mut PickPlaceRun)>,
    mut links: Query<&mut Transform, With<GripperLink>>,
    objects: Query<(Entity, &GlobalTransform), With<ObjectBody>>,
    colliders: Query<(&Collider, &GlobalTransform)>,
    mut joints: Query<&mut ImpulseJoint>,
    context: ReadRapierContext<With<GraspContext>>,
    mut executed: MessageWriter<GraspExecuted>,
    mut errors: MessageWriter<NerfgraspError>,
    mut queue: ResMut<PickPlaceQueue>,
) {
    let Ok(context) = context.single() else {
        return;
    };
    for (entity, mut run) in &mut runs {
        if !run.started {
            run.started = true;
            continue;
        }
        let seen = (|| -> nerfgrasp::Result<(Observation, [f32; 2])> {
            let gone = |what: &str| Error::invalid(what, "is gone from the physics world");
            let palm = links
                .get(run.hand.palm)
                .map_err(|_| gone("the gripper's palm"))?;
            let q = run
                .hand
                .q(&links, &joints)
                .ok_or_else(|| gone("the gripper's fingers"))?;
            let (_, object) = objects
                .get(run.request.object)
                .map_err(|_| gone(&format!("{}", run.request.object)))?;
            let seen = Observation {
                palm: body_pose(palm.rotation, palm.translation)?,
                q,
                touching: run.hand.touching(&context, run.object_collider),
                object: object_pose(object)?,
            };
            Ok((seen, q))
        })();
        let (seen, q) = match seen {
            Ok(s) => s,
            Err(error) => {
                errors.write(NerfgraspError {
                    request: "execute grasp",
                    error,
                });
                end_run(&mut commands, entity, &run, &objects, &mut queue);
                continue;
            }
        };
        match run.controller.next(&seen) {
            Some(command) => {
                if let Ok(mut palm) = links.get_mut(run.hand.palm) {
                    *palm = body_transform(&command.palm);
                }
                run.hand.drive(q, command.speed, &mut joints);
            }
            None => {
                let gap = run.hand.gap(&colliders, run.object_collider).unwrap_or(0.0);
                let outcome = run.controller.clone().finish(&seen, gap, Vec::new());
                executed.write(executed_message(
                    &run.request,
                    run.held,
                    run.score,
                    &outcome,
                ));
                end_run(&mut commands, entity, &run, &objects, &mut queue);
            }
        }
    }
}

/// The gripper and the run go. The objects hold still where physics left them until the next
/// run wakes them: resting bodies would still rewrite their transforms every frame, and every
/// neural camera would render again and again.
fn end_run(
    commands: &mut Commands,
    entity: Entity,
    run: &PickPlaceRun,
    objects: &Query<(Entity, &GlobalTransform), With<ObjectBody>>,
    queue: &mut PickPlaceQueue,
) {
    run.hand.despawn(commands);
    commands.entity(entity).despawn();
    for (object, _) in objects {
        commands.entity(object).insert(RigidBody::Fixed);
    }
    queue.running = None;
}

fn executed_message(
    request: &ExecuteGrasp,
    held: bool,
    score: Option<f32>,
    outcome: &PickPlaceOutcome,
) -> GraspExecuted {
    GraspExecuted {
        object: request.object,
        held,
        score,
        placed: Some(placed(outcome)),
    }
}

/// The core's outcome in Bevy's frame.
fn placed(outcome: &PickPlaceOutcome) -> Placed {
    Placed {
        held: outcome.held,
        placed: outcome.placed,
        distance: outcome.distance,
        diagnosis: outcome.diagnosis,
        trajectory: outcome
            .trajectory
            .iter()
            .map(|s| TrajectorySample {
                time: s.time,
                phase: s.phase,
                tcp: body_transform(&s.tcp),
                object: object_transform(&s.object),
            })
            .collect(),
    }
}
