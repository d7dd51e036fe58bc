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

#![warn(missing_docs)]

pub mod assets;
mod components;
pub mod coords;
mod cpu_render;
mod execute;
mod fitting;
#[cfg(feature = "gpu")]
pub mod gpu;
mod messages;
mod model;
pub mod physics;
mod proposing;
mod reflect_core;
mod render;
mod sets;
pub mod snapshot;
mod tasks;

use bevy::prelude::*;
use bevy::transform::TransformSystems;

pub use assets::{GripperAsset, ModelAsset, NerfgraspAssets};
pub use components::{
    GraspProposals, GraspVerdict, Latent, NeuralObject, ObjectVolume, ProposedGrasp, SimulationMesh,
};
pub use cpu_render::CpuRenderPlugin;
pub use execute::ExecutionPlugin;
pub use fitting::FittingPlugin;
pub use messages::{
    BinWalls, CameraImage, ExecuteGrasp, FitLatents, GraspExecuted, GraspsProposed, LatentsFitted,
    NerfgraspError, PlaceTarget, Placed, ProposeGrasps, TrajectorySample,
};
pub use model::{Loaded, ModelHandles, NerfgraspModel, wait_for_model};
pub use physics::PhysicsWorld;
pub use proposing::ProposingPlugin;
pub use render::{CameraShadows, NeuralCamera, NeuralFrame};
pub use sets::NerfgraspSystems;

/// Loads the model and gripper as assets ([`NerfgraspAssets`]), and answers the requests through its sub-plugins: fitting
/// ([`FittingPlugin`]), proposing ([`ProposingPlugin`]), executing ([`ExecutionPlugin`]), CPU
/// rendering ([`CpuRenderPlugin`]) and pick-and-place physics
/// ([`physics::NerfgraspPhysicsPlugin`]), each owning its systems and its tasks.
///
/// In an app that already has bevy_rapier, add it after `RapierPhysicsPlugin`: it then adds no
/// second one, and by default ([`PhysicsWorld::Own`]) simulates its pick and places in a rapier
/// context of its own, leaving the host's world and timestep as they were. Likewise it adds
/// `AssetPlugin` only to an app that has none: add it after `DefaultPlugins`.
#[derive(Default)]
pub struct NerfgraspPlugin {
    /// Which model and gripper to load.
    pub assets: NerfgraspAssets,
    /// Which rapier context pick and places run in.
    pub physics: PhysicsWorld,
}

impl Plugin for NerfgraspPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<AssetPlugin>() {
            assets::register_file_source(app);
            app.add_plugins(AssetPlugin::default());
        }
        app.init_asset::<ModelAsset>()
            .init_asset::<GripperAsset>()
            .init_asset_loader::<assets::ModelLoader>()
            .init_asset_loader::<assets::GripperLoader>();
        assets::embed_shipped(app);
        let handles = ModelHandles::load(app.world().resource::<AssetServer>(), &self.assets);
        app.insert_resource(handles)
            .insert_resource(NerfgraspModel::Loading)
            .add_message::<NerfgraspError>()
            .register_type::<ModelHandles>()
            .register_type::<NeuralObject>()
            .register_type::<ObjectVolume>()
            .register_type::<Latent>()
            .register_type::<NeuralCamera>()
            .register_type::<CameraShadows>()
            .register_type::<GraspProposals>()
            .register_type::<GraspVerdict>()
            .register_type::<FitLatents>()
            .register_type::<LatentsFitted>()
            .register_type::<ProposeGrasps>()
            .register_type::<GraspsProposed>()
            .register_type::<ExecuteGrasp>()
            .register_type::<GraspExecuted>()
            .register_type::<NerfgraspError>()
            .configure_sets(
                PostUpdate,
                (
                    NerfgraspSystems::Load,
                    NerfgraspSystems::Start,
                    NerfgraspSystems::Finish,
                )
                    .chain()
                    .after(TransformSystems::Propagate),
            )
            .add_systems(
                PostUpdate,
                model::settle_model.in_set(NerfgraspSystems::Load),
            )
            .add_plugins((
                FittingPlugin,
                ProposingPlugin,
                ExecutionPlugin,
                CpuRenderPlugin,
            ));
        if !app.is_plugin_added::<physics::NerfgraspPhysicsPlugin>() {
            app.add_plugins(physics::NerfgraspPhysicsPlugin {
                world: self.physics,
            });
        }
    }
}

/// Nothing in flight: the model loaded (or failed), no fit, proposal, grasp execution or CPU render running, no camera
/// waiting to be rendered again, and no pick and place waiting or under way. Asked of each
/// sub-plugin's own state.
pub fn is_idle(world: &World) -> bool {
    !world
        .get_resource::<NerfgraspModel>()
        .is_some_and(NerfgraspModel::is_loading)
        && fitting::is_idle(world)
        && proposing::is_idle(world)
        && execute::is_idle(world)
        && cpu_render::is_idle(world)
        && physics::is_idle(world)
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
