//! The model the requests run with, once its assets have loaded. Requests that arrive while
//! it loads wait ([`held_requests`]); a failed load is one `NerfgraspError` with the core's
//! error, and every request that needs the model is answered with it. The app runs on.

use std::sync::Arc;

use bevy::asset::{AssetLoadError, LoadState};
use bevy::prelude::*;
use nerfgrasp::Error;
use nerfgrasp::grasp::filter::{FilterConfig, GripperClouds};
use nerfgrasp::grasp::gripper::{Gripper, GripperSpec};
use nerfgrasp::train::model::Model;

use crate::NerfgraspError;
use crate::assets::{GripperAsset, ModelAsset, NerfgraspAssets};

/// What the requests run with.
#[derive(Clone)]
pub struct Loaded {
    /// The decoders and latent table.
    pub model: Arc<Model>,
    /// The gripper the grasps are for.
    pub gripper: Arc<Gripper>,
    /// The gripper's clouds for the collision filter.
    pub clouds: Arc<GripperClouds>,
    /// The collision filter's settings (the model folder's calibrated thresholds).
    pub filter: FilterConfig,
    /// The mean training latent: what an object without a latent of its own shows.
    pub mean_latent: Arc<Vec<f32>>,
}

/// The model: still loading, loaded, or why there is none. Not reflected: it holds the loaded
/// decoders themselves (their assets are [`ModelHandles`]).
#[derive(Resource, Clone)]
pub enum NerfgraspModel {
    /// The assets are still loading.
    Loading,
    /// Loaded: requests run with this.
    Ready(Loaded),
    /// The assets failed to load, with why.
    Failed(Error),
}

impl NerfgraspModel {
    /// The loaded model, or the error to answer a request with.
    pub fn get(&self) -> Result<&Loaded, Error> {
        match self {
            NerfgraspModel::Ready(loaded) => Ok(loaded),
            NerfgraspModel::Failed(error) => Err(error.clone()),
            NerfgraspModel::Loading => Err(Error::invalid("model", "still loading")),
        }
    }

    /// Whether the assets are still loading.
    pub fn is_loading(&self) -> bool {
        matches!(self, NerfgraspModel::Loading)
    }
}

/// The model's and the gripper's handles, kept so that both stay loaded.
#[derive(Resource, Reflect)]
#[reflect(Resource)]
pub struct ModelHandles {
    /// The model folder's asset.
    pub model: Handle<ModelAsset>,
    /// The gripper's asset.
    pub gripper: Handle<GripperAsset>,
}

impl ModelHandles {
    /// Ask the asset server for both.
    pub(crate) fn load(server: &AssetServer, assets: &NerfgraspAssets) -> Self {
        let spec = assets.gripper_spec.clone();
        ModelHandles {
            model: server.load(assets.model.clone()),
            gripper: server
                .load_builder()
                .with_settings(move |s: &mut GripperSpec| *s = spec.clone())
                .load(assets.gripper.clone()),
        }
    }
}

/// Once both assets have loaded (or one has failed), the model is ready (or failed, said once
/// as a message).
pub(crate) fn settle_model(
    mut state: ResMut<NerfgraspModel>,
    handles: Res<ModelHandles>,
    server: Res<AssetServer>,
    models: Res<Assets<ModelAsset>>,
    grippers: Res<Assets<GripperAsset>>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    if !state.is_loading() {
        return;
    }
    let failure = [
        ("load model", handles.model.clone().untyped()),
        ("load gripper", handles.gripper.clone().untyped()),
    ]
    .into_iter()
    .find_map(|(request, handle)| match server.load_state(&handle) {
        LoadState::Failed(error) => Some((request, typed(&error, handle.path()))),
        _ => None,
    });
    if let Some((request, error)) = failure {
        errors.write(NerfgraspError {
            request,
            error: error.clone(),
        });
        *state = NerfgraspModel::Failed(error);
        return;
    }
    let (Some(model), Some(gripper)) = (models.get(&handles.model), grippers.get(&handles.gripper))
    else {
        return;
    };
    let ready = GripperClouds::sample(&gripper.0, &model.filter).map(|clouds| Loaded {
        mean_latent: Arc::new(model.model.latents.mean()),
        model: model.model.clone(),
        gripper: gripper.0.clone(),
        clouds: Arc::new(clouds),
        filter: model.filter.clone(),
    });
    *state = match ready {
        Ok(loaded) => NerfgraspModel::Ready(loaded),
        Err(error) => {
            errors.write(NerfgraspError {
                request: "load gripper",
                error: error.clone(),
            });
            NerfgraspModel::Failed(error)
        }
    };
}

/// A failed load as the core's error: the loader's own where it gave one, else what the asset
/// server says, naming the asset.
fn typed(error: &AssetLoadError, path: Option<&bevy::asset::AssetPath<'static>>) -> Error {
    if let AssetLoadError::AssetLoaderError(loader) = error
        && let Some(core) = loader.error().downcast_ref::<Error>()
    {
        return core.clone();
    }
    let file = path.map_or_else(|| "asset".to_string(), ToString::to_string);
    Error::invalid("", error.to_string()).in_file(file)
}

/// This frame's requests of type `M`, with those that arrived while the model was loading
/// (messages last two frames; a load may take longer); none while it still loads.
pub(crate) fn held_requests<M: Message + Clone>(
    reader: &mut MessageReader<M>,
    held: &mut Vec<M>,
    model: &NerfgraspModel,
) -> Vec<M> {
    held.extend(reader.read().cloned());
    if model.is_loading() {
        Vec::new()
    } else {
        std::mem::take(held)
    }
}

/// How long [`wait_for_model`] gives a load: the shipped model loads in milliseconds.
pub const LOAD_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// Update `app` until its model has loaded or failed (at most `LOAD_TIMEOUT`, a minute): for apps
/// that need the model before their first request, such as a script session checking its
/// script against it. Requests need no wait: they are held until the model is in.
pub fn wait_for_model(app: &mut App) -> Result<(), Error> {
    let start = std::time::Instant::now();
    loop {
        match app.world().resource::<NerfgraspModel>() {
            NerfgraspModel::Ready(_) => return Ok(()),
            NerfgraspModel::Failed(error) => return Err(error.clone()),
            NerfgraspModel::Loading if start.elapsed() > LOAD_TIMEOUT => {
                return Err(Error::invalid(
                    "model",
                    format!("not loaded after {} s", LOAD_TIMEOUT.as_secs()),
                ));
            }
            NerfgraspModel::Loading => {}
        }
        app.update();
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
}
