//! Which rapier context the plugin's pick and places run in, and the stepping of its own.
//!
//! A host app steps its bevy_rapier world at its own rate with its own settings; the grasp
//! trials need theirs (1/240 s steps, their solver iterations and contact softness, gravity
//! along −Y), or a pick and place here and the core's trial of the same grasp part ways. So by
//! default ([`PhysicsWorld::Own`]) the plugin keeps a second rapier context that bevy_rapier
//! syncs but never steps: it lacks the clock bevy_rapier's step looks for and is marked
//! inactive, so bevy_rapier's step and writeback pass it by; from the first pick and place on,
//! the plugin steps it one trial step per frame (between runs its objects are fixed bodies,
//! which cost next to nothing, and a run's end settles as in any world stepped every frame),
//! after bevy_rapier's own step, and then runs bevy_rapier's writeback on it.
//! (Merely inactive is not enough: bevy_rapier then still moves its colliders to their
//! bodies before the step, and a pick and place no longer steps as the core's does: measured,
//! one step longer.) The host's context, its bodies and its timestep are untouched. [`PhysicsWorld::Host`] puts the plugin's bodies in the host's
//! default context instead, where the gripper meets the host's bodies; a run then first checks
//! that the host steps as the trials do, and says what differs if it does not.
//!
//! The plugin's stepping sits in `PostUpdate`, bevy_rapier's default schedule; a host that
//! runs bevy_rapier in another schedule should use [`PhysicsWorld::Host`].

use bevy::prelude::*;
use bevy_rapier3d::plugin::systems::writeback_rigid_bodies;
use bevy_rapier3d::prelude::{
    DefaultRapierContext, NoUserData, PhysicsSet, RapierConfiguration, RapierContextEntityLink,
    RapierContextInitialization, RapierContextSimulation, RapierPhysicsPlugin,
    SimulationToRenderTime, TimestepMode, WriteRapierContext,
};
use nerfgrasp::grasp::pick_place::PickPlaceConfig;
use rapier3d::dynamics::{IntegrationParameters, SpringCoefficients};

use super::{ObjectBody, PickPlaceRun};
use crate::NerfgraspError;

/// Where the plugin's pick and places are simulated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Reflect)]
pub enum PhysicsWorld {
    /// A rapier context of the plugin's own, stepped at the grasp trials' rate only while a
    /// pick and place runs: the host's bodies neither meet the gripper nor feel the plugin.
    #[default]
    Own,
    /// The host's default rapier context: the gripper meets the host's bodies. The host must
    /// step it as the trials do ([`TrialPhysics`]); a run refuses with a [`NerfgraspError`]
    /// naming the difference where it does not.
    Host,
}

/// Marks the rapier context the plugin's bodies join: its own, or the host's default one.
#[derive(Component, Clone, Copy, Debug, Default, Reflect)]
#[reflect(Component)]
pub struct GraspContext;

/// The choice the app was built with.
#[derive(Resource, Clone, Copy, Debug, Reflect)]
#[reflect(Resource)]
pub struct GraspPhysics {
    /// The rapier context pick and places run in.
    pub world: PhysicsWorld,
}

/// What a pick and place needs of the rapier context it runs in: the grasp trials' step,
/// solver iterations and contact softness, and gravity along Bevy's −Y.
#[derive(Clone, Copy, Debug)]
pub struct TrialPhysics {
    /// The trials' time step, solver iterations and contact softness.
    pub integration: IntegrationParameters,
    /// Gravity along Bevy's −Y, m/s².
    pub gravity: Vec3,
}

impl TrialPhysics {
    /// The pick and place's physics (240 Hz, with continuous collision detection) with gravity on.
    pub fn new() -> Self {
        // The pick and place's physics (240 Hz, with CCD: it carries objects past others).
        let physics = PickPlaceConfig::default().trial.physics();
        TrialPhysics {
            integration: physics.integration_parameters(),
            // The trials switch gravity on after closing; a pick and place has it throughout,
            // as the objects rest on the table.
            gravity: Vec3::NEG_Y * 9.81,
        }
    }

    /// One trial step a frame.
    pub fn timestep(&self) -> TimestepMode {
        TimestepMode::Fixed {
            dt: self.integration.dt,
            substeps: 1,
        }
    }

    /// bevy_rapier's initialization of a default context that steps this way: what a host
    /// passes to `RapierPhysicsPlugin::with_custom_initialization` (with [`Self::timestep`]
    /// as its `TimestepMode`) to run pick and places in its own world.
    pub fn initialization(&self) -> RapierContextInitialization {
        RapierContextInitialization::InitializeDefaultRapierContext {
            integration_parameters: self.integration,
            rapier_configuration: self.configuration(true),
        }
    }

    /// The configuration of a context stepped this way.
    fn configuration(&self, active: bool) -> RapierConfiguration {
        RapierConfiguration {
            gravity: self.gravity,
            physics_pipeline_active: active,
            ..RapierConfiguration::new(1.0)
        }
    }

    /// What a host's context does differently from what a pick and place needs, or `None`.
    pub fn mismatch(
        &self,
        timestep: &TimestepMode,
        configuration: &RapierConfiguration,
        simulation: &RapierContextSimulation,
    ) -> Option<String> {
        let mut differences = Vec::new();
        if *timestep != self.timestep() {
            differences.push(format!("the timestep is {timestep:?}"));
        }
        if !configuration.physics_pipeline_active {
            differences.push("its pipeline is inactive".to_string());
        }
        if (configuration.gravity - self.gravity).length() > 1e-4 {
            differences.push(format!("gravity is {}", configuration.gravity));
        }
        let (have, need) = (&simulation.integration_parameters, &self.integration);
        if have.num_solver_iterations != need.num_solver_iterations {
            differences.push(format!(
                "it has {} solver iterations",
                have.num_solver_iterations
            ));
        }
        if have.normalized_contact_recycle_distance != need.normalized_contact_recycle_distance {
            differences.push(format!(
                "it recycles contacts up to {} (the grasps need every contact recomputed each \
                 step: normalized_contact_recycle_distance 0)",
                have.normalized_contact_recycle_distance
            ));
        }
        let softness = |s: &SpringCoefficients<f32>| (s.natural_frequency, s.damping_ratio);
        if softness(&have.contact_softness) != softness(&need.contact_softness) {
            differences.push(format!(
                "its contact softness is {:?} (Hz, damping ratio)",
                softness(&have.contact_softness)
            ));
        }
        (!differences.is_empty()).then(|| {
            let (hz, ratio) = softness(&need.contact_softness);
            format!(
                "the host's rapier context does not step as a pick and place needs: {}; it needs \
                 TimestepMode::Fixed {{ dt: {}, substeps: 1 }}, gravity {}, {} solver \
                 iterations and contact softness ({hz} Hz, {ratio}); set them, or use \
                 PhysicsWorld::Own",
                differences.join(", "),
                need.dt,
                self.gravity,
                need.num_solver_iterations,
            )
        })
    }
}

impl Default for TrialPhysics {
    fn default() -> Self {
        Self::new()
    }
}

/// bevy_rapier where the app has none, and the chosen context with its systems.
pub(super) fn build(app: &mut App, world: PhysicsWorld) {
    let trial = TrialPhysics::new();
    // Any `RapierPhysicsPlugin<Hooks>` inserts this resource; a second plugin would panic.
    let host_has_rapier = app
        .world()
        .contains_resource::<RapierContextInitialization>();
    if !host_has_rapier {
        let initialization = match world {
            PhysicsWorld::Own => RapierContextInitialization::NoAutomaticRapierContext,
            PhysicsWorld::Host => {
                app.insert_resource(trial.timestep());
                trial.initialization()
            }
        };
        app.add_plugins(
            RapierPhysicsPlugin::<NoUserData>::default().with_custom_initialization(initialization),
        );
    }
    app.insert_resource(GraspPhysics { world })
        .register_type::<GraspContext>()
        .register_type::<GraspPhysics>();
    match world {
        PhysicsWorld::Own => {
            let mut simulation = RapierContextSimulation::default();
            simulation.integration_parameters = trial.integration;
            app.world_mut()
                .spawn((
                    Name::new("nerfgrasp rapier context"),
                    GraspContext,
                    simulation,
                    trial.configuration(false),
                ))
                // Required by the simulation, and what bevy_rapier's step looks for.
                .remove::<SimulationToRenderTime>();
            // bevy_rapier orders its sets against its own writeback system, so the copy that
            // writes the plugin's bodies back runs in a schedule of its own.
            app.add_schedule(Schedule::new(OwnContextWriteback))
                .add_systems(OwnContextWriteback, writeback_rigid_bodies)
                .add_systems(
                    PostUpdate,
                    (step_own_context, run_own_writeback)
                        .chain()
                        // Nothing to step until a pick and place brings bodies in.
                        .run_if(
                            any_with_component::<PickPlaceRun>
                                .or_else(any_with_component::<ObjectBody>),
                        )
                        .after(PhysicsSet::Writeback)
                        .before(bevy::transform::TransformSystems::Propagate),
                );
        }
        PhysicsWorld::Host => {
            app.add_systems(PostStartup, mark_host_context);
        }
    }
}

/// The link that puts an entity in the plugin's context.
pub(crate) fn link(context: Entity) -> RapierContextEntityLink {
    RapierContextEntityLink(context)
}

/// One trial step of the plugin's own context.
fn step_own_context(
    mut context: WriteRapierContext<With<GraspContext>>,
    configuration: Query<&RapierConfiguration, With<GraspContext>>,
    time: Res<Time>,
) {
    let (Ok(mut context), Ok(configuration)) = (context.single_mut(), configuration.single())
    else {
        return;
    };
    context.step_simulation(
        configuration.gravity,
        TrialPhysics::new().timestep(),
        None,
        &(),
        &time,
        // Only an interpolated timestep reads it.
        &mut SimulationToRenderTime::default(),
        None,
    );
}

/// The schedule that writes the plugin's own context back: bevy_rapier's writeback, which
/// writes every active context's bodies; the host's get the values they already have (it
/// writes only what changed), so nothing of the host's moves or is marked changed.
#[derive(bevy::ecs::schedule::ScheduleLabel, Clone, Debug, PartialEq, Eq, Hash)]
struct OwnContextWriteback;

/// bevy_rapier's writeback for the plugin's context, which for that moment is active and has
/// the clock the writeback reads; otherwise it has neither, so bevy_rapier's own step and
/// writeback pass it by untouched.
fn run_own_writeback(world: &mut World) {
    let mut contexts = world.query_filtered::<Entity, With<GraspContext>>();
    let Ok(context) = contexts.single(world) else {
        return;
    };
    set_own_active(world, context, true);
    world.run_schedule(OwnContextWriteback);
    set_own_active(world, context, false);
}

fn set_own_active(world: &mut World, context: Entity, active: bool) {
    let mut entity = world.entity_mut(context);
    if let Some(mut configuration) = entity.get_mut::<RapierConfiguration>() {
        configuration.physics_pipeline_active = active;
    }
    if active {
        entity.insert(SimulationToRenderTime::default());
    } else {
        entity.remove::<SimulationToRenderTime>();
    }
}

/// [`PhysicsWorld::Host`]: the host's default context becomes the plugin's.
fn mark_host_context(
    mut commands: Commands,
    default: Query<Entity, With<DefaultRapierContext>>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    match default.single() {
        Ok(context) => {
            commands.entity(context).insert(GraspContext);
        }
        Err(_) => {
            errors.write(NerfgraspError::invalid(
                "physics",
                "PhysicsWorld::Host",
                "needs one DefaultRapierContext, and the app has none or several",
            ));
        }
    }
}
