//! Bevy plugins for nerfgrasp: neural objects as entities, and fitting, rendering, grasp
//! proposal and grasp execution as messages answered from the `AsyncComputeTaskPool`.
//!
//! ```no_run
//! # fn main() -> nerfgrasp::Result<()> {
//! use bevy::prelude::*;
//! use bevy_nerfgrasp::{NerfgraspPlugin, NeuralCamera, NeuralObject, ProposeGrasps};
//!
//! let mut app = App::new();
//! app.add_plugins((MinimalPlugins, TransformPlugin, NerfgraspPlugin::default()));
//! // One line per object: `NeuralObject` requires a Transform, an ObjectVolume and a Latent.
//! app.world_mut().spawn((NeuralObject { name: "shoe".into() }, Transform::from_xyz(0.0, 0.06, 0.0)));
//! app.world_mut().spawn((NeuralCamera::square(128)?, Transform::from_xyz(0.0, 0.3, 0.8)));
//! app.world_mut().write_message(ProposeGrasps::default());
//! app.update();
//! # Ok(())
//! # }
//! ```
//!
//! The README's example is this one.
//!
//! Everything runs headless (`MinimalPlugins` and `TransformPlugin`); the core does the work.
//! The GPU path ([`gpu`], default feature `gpu`) adds a render-graph raymarching pass and needs
//! Bevy's renderer.

mod components;
pub mod coords;
mod execute;
#[cfg(feature = "gpu")]
pub mod gpu;
mod messages;
mod model;
pub mod physics;
mod render;
pub mod script;
#[cfg(feature = "viewer")]
pub mod viewer;
mod work;

use bevy::prelude::*;
use bevy::transform::TransformSystems;

pub use components::{
    GraspProposals, Latent, NeuralObject, ObjectVolume, ProposedGrasp, SimulationMesh,
};
pub use messages::{
    BinWalls, CameraImage, ExecuteGrasp, FitLatents, GraspExecuted, GraspsProposed, LatentsFitted,
    NerfgraspError, PlaceTarget, Placed, ProposeGrasps, TrajectorySample,
};
pub use model::{Loaded, ModelPaths, NerfgraspModel};
pub use physics::PhysicsWorld;
pub use render::{CameraShadows, NeuralCamera, NeuralFrame};
pub use work::InFlight;

/// The plugin's systems, in `PostUpdate` after transform propagation, so that requests see
/// this frame's poses: requests start work, then finished work lands.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum NerfgraspSystems {
    /// Read requests and start tasks.
    Start,
    /// Collect finished tasks into components and messages.
    Finish,
}

/// Loads the model and gripper, and answers the requests.
///
/// In an app that already has bevy_rapier, add it after `RapierPhysicsPlugin`: it then adds no
/// second one, and by default ([`PhysicsWorld::Own`]) simulates its pick and places in a rapier
/// context of its own, leaving the host's world and timestep as they were.
#[derive(Default)]
pub struct NerfgraspPlugin {
    pub paths: ModelPaths,
    /// Which rapier context pick and places run in.
    pub physics: PhysicsWorld,
}

impl Plugin for NerfgraspPlugin {
    fn build(&self, app: &mut App) {
        let model = NerfgraspModel::load(&self.paths);
        if !app.is_plugin_added::<physics::NerfgraspPhysicsPlugin>() {
            app.add_plugins(physics::NerfgraspPhysicsPlugin {
                world: self.physics,
            });
        }
        app.insert_resource(model)
            .init_resource::<InFlight>()
            .add_message::<FitLatents>()
            .add_message::<LatentsFitted>()
            .add_message::<ProposeGrasps>()
            .add_message::<GraspsProposed>()
            .add_message::<ExecuteGrasp>()
            .add_message::<GraspExecuted>()
            .add_message::<NerfgraspError>()
            .configure_sets(
                PostUpdate,
                (NerfgraspSystems::Start, NerfgraspSystems::Finish)
                    .chain()
                    .after(TransformSystems::Propagate),
            )
            .add_systems(Startup, report_load_error)
            .add_systems(
                PostUpdate,
                (
                    (
                        work::start_fits,
                        work::start_proposals,
                        execute::start_executions,
                        work::start_renders,
                    )
                        .chain()
                        .in_set(NerfgraspSystems::Start),
                    work::finish_work.in_set(NerfgraspSystems::Finish),
                ),
            );
    }
}

/// Run every schedule the app has so far on the calling thread. For headless simulation on a
/// few cores: stepping physics frame by frame, the multi-threaded executor's thread wake-ups
/// cost more than the systems themselves. Fits, proposals and renders still run on the task
/// pools.
pub fn single_threaded_schedules(app: &mut App) {
    let mut schedules = app.world_mut().resource_mut::<Schedules>();
    for (_, schedule) in schedules.iter_mut() {
        schedule.set_executor(bevy::ecs::schedule::SingleThreadedExecutor::new());
    }
}

/// A model that failed to load is reported once, as a message; the app runs on.
fn report_load_error(model: Res<NerfgraspModel>, mut errors: MessageWriter<NerfgraspError>) {
    if let Err(message) = &model.0 {
        errors.write(NerfgraspError {
            request: "load model",
            message: message.clone(),
        });
    }
}
