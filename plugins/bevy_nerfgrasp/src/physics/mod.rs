//! Grasp execution in bevy_rapier3d. A pick and place runs in the app's own physics world,
//! stepped by Bevy's schedule: one grasp-trial time step (1/240 s) per frame, with the trials'
//! solver iterations, contact stiffness, friction and densities, so that a run here and the
//! core's batch run (`nerfgrasp::grasp::pick_place`) move alike. The state machine is the
//! core's `PickPlaceController`; this module only observes the ECS for it and applies its
//! commands.
//!
//! Objects join the physics world when a pick and place first needs them: they become dynamic
//! bodies with their simulation mesh's convex pieces as colliders. Between runs they are fixed
//! where physics left them (resting bodies would rewrite their transforms every frame, and
//! every neural camera would render again), and the next run wakes them.

pub mod bench;
mod hand;
mod pick_place;

use bevy::prelude::*;
use bevy_rapier3d::prelude::{
    NoUserData, PhysicsSet, RapierConfiguration, RapierContextInitialization, RapierPhysicsPlugin,
    TimestepMode,
};
use nerfgrasp::grasp::pick_place::PickPlaceConfig;
use rapier3d::dynamics::{IntegrationParameters, SpringCoefficients};

pub use hand::{GripperCollider, GripperLink};
pub(crate) use pick_place::PreparedRun;
pub use pick_place::{BinWall, ObjectBody, ObjectCollider, PhysicsTable, PickPlaceRun};

/// The systems that run pick and places: before bevy_rapier syncs the world and steps it.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub struct PickPlaceSystems;

/// bevy_rapier3d configured as the grasp trials' physics, and the pick-and-place systems.
/// [`crate::NerfgraspPlugin`] adds it.
pub struct NerfgraspPhysicsPlugin;

impl Plugin for NerfgraspPhysicsPlugin {
    fn build(&self, app: &mut App) {
        let physics = PickPlaceConfig::default().trial.physics();
        let integration_parameters = IntegrationParameters {
            dt: physics.dt,
            num_solver_iterations: physics.solver_iterations,
            contact_softness: physics.contact.map_or(
                IntegrationParameters::default().contact_softness,
                |(hz, z)| SpringCoefficients::new(hz, z),
            ),
            ..default()
        };
        app.insert_resource(TimestepMode::Fixed {
            dt: physics.dt,
            substeps: 1,
        })
        .add_plugins(
            RapierPhysicsPlugin::<NoUserData>::default().with_custom_initialization(
                RapierContextInitialization::InitializeDefaultRapierContext {
                    integration_parameters,
                    rapier_configuration: RapierConfiguration {
                        // The trials switch gravity on after closing; a pick and place has it
                        // throughout, as the objects rest on the table.
                        gravity: Vec3::NEG_Y * 9.81,
                        ..RapierConfiguration::new(1.0)
                    },
                },
            ),
        )
        .configure_sets(PostUpdate, PickPlaceSystems.before(PhysicsSet::SyncBackend))
        .add_systems(
            PostUpdate,
            (pick_place::start_runs, pick_place::drive_runs)
                .chain()
                .in_set(PickPlaceSystems),
        );
    }
}
