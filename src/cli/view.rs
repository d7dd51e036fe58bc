//! `nerfgrasp view SCENE` (feature `viewer`): a fitted scene in a window, through the Bevy
//! plugins' GPU pass, composited with a table. `--frames N --screenshot FILE` renders N frames,
//! saves the last one and exits, for checks without a person at the window.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy_nerfgrasp::coords::{object_transform, volume_from_core};
use bevy_nerfgrasp::{Latent, NerfgraspAssets, NerfgraspPlugin, NeuralObject, ObjectVolume};
use bevy_nerfgrasp_app::viewer::{NerfgraspViewerPlugin, PipelinesReady, display, window_plugins};
use clap::Args;
use nerfgrasp::scene::Scene;
use nerfgrasp::{Error, Result};

#[derive(Args, Debug)]
pub struct ViewArgs {
    /// A scene JSON, e.g. the main job's out/fitted_scene.json.
    scene: PathBuf,
    /// Pre-trained model folder.
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// Window width and height, pixels.
    #[arg(long, default_value_t = 512, value_parser = super::bounds::image_side)]
    size: u32,
    /// Exit after this many frames, counted once every pipeline they need has compiled.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    frames: Option<u32>,
    /// Save the last frame (with --frames) to this PNG.
    #[arg(long, requires = "frames")]
    screenshot: Option<PathBuf>,
}

pub fn run(args: ViewArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    bevy_nerfgrasp::gpu::adapter().map_err(|e| Error::invalid("view", e))?;
    display().map_err(|e| Error::invalid("view", e))?;
    // A window with nothing in it would be no way to say that the model is missing: it is
    // read once here, then loaded by the plugin through the asset server.
    nerfgrasp::train::model::Model::load(&args.model, None)?;
    let mut app = App::new();
    bevy_nerfgrasp::assets::register_file_source(&mut app);
    app.add_plugins((
        window_plugins("nerfgrasp", args.size),
        NerfgraspPlugin {
            assets: NerfgraspAssets::default().with_model_folder(&args.model.clone()),
            ..default()
        },
        NerfgraspViewerPlugin {
            size: args.size,
            target: Vec3::new(0.0, 0.05, 0.0),
            distance: 1.2,
        },
    ));
    for object in &scene.objects {
        app.world_mut().spawn((
            NeuralObject {
                name: object.name.clone(),
            },
            object_transform(&object.pose),
            ObjectVolume(volume_from_core(&object.volume)),
            Latent(object.latent.clone()),
        ));
    }
    let saved = Arc::new(Mutex::new(None));
    if let Some(frames) = args.frames {
        let (screenshot, saved) = (args.screenshot.clone(), saved.clone());
        app.add_systems(
            Update,
            move |mut commands: Commands,
                  ready: Res<PipelinesReady>,
                  mut frame: Local<u32>,
                  mut exit: MessageWriter<AppExit>| {
                // Frames count once everything they show can be drawn.
                if !ready.get() {
                    return;
                }
                *frame += 1;
                if *frame != frames {
                    return;
                }
                let Some(path) = screenshot.clone() else {
                    exit.write(AppExit::Success);
                    return;
                };
                // Exit once the screenshot is on disk (or failed to get there).
                let saved = saved.clone();
                commands.spawn(Screenshot::primary_window()).observe(
                    move |captured: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| {
                        *saved.lock().unwrap() = Some(save_screenshot(&path, &captured.image));
                        exit.write(AppExit::Success);
                    },
                );
            },
        );
    }
    match app.run() {
        AppExit::Success => saved.lock().unwrap().take().unwrap_or(Ok(())),
        AppExit::Error(code) => Err(Error::invalid("view", format!("exited with {code}"))),
    }
}

/// The window's pixels as an RGB PNG, written atomically (Bevy's `save_to_disk` only logs a
/// failure, and writes in place).
fn save_screenshot(path: &Path, image: &Image) -> Result<()> {
    let rgb = image
        .clone()
        .try_into_dynamic()
        .map_err(|e| Error::invalid("view", format!("screenshot: {e}")))?
        .to_rgb8();
    let (width, height) = rgb.dimensions();
    nerfgrasp::render::image::save_rgb8(path, width, height, rgb.into_raw())
}
