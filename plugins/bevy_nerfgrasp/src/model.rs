//! The decoders, the gripper and the filter settings, loaded once when the plugin is built.
//! A missing or broken file becomes an error message and a resource saying so; the app runs on
//! and every request that needs the model answers with that error.

use std::path::PathBuf;
use std::sync::Arc;

use bevy::prelude::*;
use nerfgrasp::grasp::filter::{FilterConfig, GripperClouds};
use nerfgrasp::grasp::gripper::{Gripper, GripperSpec};
use nerfgrasp::train::model::Model;

/// What the requests run with.
#[derive(Clone)]
pub struct Loaded {
    pub model: Arc<Model>,
    pub gripper: Arc<Gripper>,
    pub clouds: Arc<GripperClouds>,
    pub filter: FilterConfig,
    /// The mean training latent: what an object without a latent of its own shows.
    pub mean_latent: Arc<Vec<f32>>,
}

/// The loaded model, or why there is none.
#[derive(Resource, Clone)]
pub struct NerfgraspModel(pub Result<Loaded, String>);

impl NerfgraspModel {
    pub fn load(paths: &ModelPaths) -> Self {
        let load = || -> nerfgrasp::Result<Loaded> {
            let model = Model::load(&paths.model, None)?;
            let gripper = Gripper::load_with(&paths.gripper, paths.gripper_spec.clone())?;
            let filter = FilterConfig::for_model(&paths.model)?;
            let clouds = GripperClouds::sample(&gripper, &filter)?;
            Ok(Loaded {
                mean_latent: Arc::new(model.latents.mean()),
                model: Arc::new(model),
                gripper: Arc::new(gripper),
                clouds: Arc::new(clouds),
                filter,
            })
        };
        NerfgraspModel(load().map_err(|e| e.to_string()))
    }

    /// The loaded model, or the error to report for `request`.
    pub fn get(&self) -> Result<&Loaded, String> {
        self.0.as_ref().map_err(Clone::clone)
    }
}

/// Where the plugin finds its files, and which parts of the gripper's URDF make the hand.
#[derive(Clone, Debug)]
pub struct ModelPaths {
    pub model: PathBuf,
    /// Any parallel-jaw URDF: primitives or meshes (`package://`, `file://` or relative paths).
    pub gripper: PathBuf,
    /// Its palm link, finger joints and tool-centre link, by name.
    pub gripper_spec: GripperSpec,
}

impl Default for ModelPaths {
    /// The shipped shoe model and the project's 8 cm parallel-jaw gripper.
    fn default() -> Self {
        ModelPaths {
            model: nerfgrasp::train::model::SHIPPED_MODEL.into(),
            gripper: nerfgrasp::grasp::gripper::project_gripper_path(8),
            gripper_spec: GripperSpec::default(),
        }
    }
}
