//! Grasp execution in bevy_rapier3d. A pick and place runs in a rapier context of the plugin's
//! own (or the host's, [`PhysicsWorld`]), one grasp-trial time step (1/240 s) per frame, with
//! the trials' solver iterations, contact stiffness, friction and densities, so that a run here and the
//! core's batch run (`nerfgrasp::grasp::pick_place`) move alike. The state machine is the
//! core's `PickPlaceController`; this module only observes the ECS for it and applies its
//! commands.
//!
//! Objects join the physics world when a pick and place first needs them: they become dynamic
//! bodies with their simulation mesh's convex pieces as colliders. Between runs they are fixed
//! where physics left them (resting bodies would rewrite their transforms every frame, and
//! every neural camera would render again), and the next run wakes them.

mod context;
mod hand;
mod pick_place;
mod workload;

use bevy::prelude::*;
use bevy_rapier3d::prelude::PhysicsSet;

pub use context::{GraspContext, GraspPhysics, PhysicsWorld, TrialPhysics};
pub use hand::{GripperCollider, GripperLink};
pub use pick_place::{BinWall, ObjectBody, ObjectCollider, PhysicsTable, PickPlaceRun};
pub(crate) use pick_place::{PickPlaceQueue, PreparedRun};
pub use workload::spawn_workload;

/// No pick and place waiting or under way.
pub(crate) fn is_idle(world: &World) -> bool {
    world
        .get_resource::<PickPlaceQueue>()
        .is_none_or(PickPlaceQueue::is_idle)
}

/// A pick and place under way: its work is the frames themselves.
pub fn is_running(world: &World) -> bool {
    world
        .get_resource::<PickPlaceQueue>()
        .is_some_and(PickPlaceQueue::is_running)
}

/// The systems that run pick and places: before bevy_rapier syncs the world and steps it.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub struct PickPlaceSystems;

/// The pick-and-place systems and the rapier context they run in ([`PhysicsWorld`]); adds
/// bevy_rapier3d only to an app that has none. [`crate::NerfgraspPlugin`] adds it.
#[derive(Default)]
pub struct NerfgraspPhysicsPlugin {
    /// The rapier context pick and places run in.
    pub world: PhysicsWorld,
}

impl Plugin for NerfgraspPhysicsPlugin {
    fn build(&self, app: &mut App) {
        context::build(app, self.world);
        app.init_resource::<PickPlaceQueue>()
            .configure_sets(PostUpdate, PickPlaceSystems.before(PhysicsSet::SyncBackend))
            .add_systems(
                PostUpdate,
                (pick_place::start_runs, pick_place::drive_runs)
                    .chain()
                    .in_set(PickPlaceSystems),
            );
    }
}
