//! `nerfgrasp view SCENE` (feature `viewer`): a fitted scene in a window, through the Bevy
//! plugins' GPU pass, composited with a table. `--frames N --screenshot FILE` renders N frames,
//! saves the last one and exits, for checks without a person at the window.

use std::path::PathBuf;

use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured, save_to_disk};
use bevy_nerfgrasp::coords::{object_transform, volume_from_core};
use bevy_nerfgrasp::viewer::{NerfgraspViewerPlugin, window_plugins};
use bevy_nerfgrasp::{Latent, ModelPaths, NerfgraspPlugin, NeuralObject, ObjectVolume};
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
    #[arg(long, default_value_t = 512)]
    size: u32,
    /// Exit after this many frames.
    #[arg(long)]
    frames: Option<u32>,
    /// Save the last frame (with --frames) to this PNG.
    #[arg(long, requires = "frames")]
    screenshot: Option<PathBuf>,
}

pub fn run(args: ViewArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    bevy_nerfgrasp::gpu::adapter().map_err(|e| Error::invalid("view", e))?;
    let mut app = App::new();
    app.add_plugins((
        window_plugins("nerfgrasp", args.size),
        NerfgraspPlugin {
            paths: ModelPaths {
                model: args.model.clone(),
                ..ModelPaths::default()
            },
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
    if let Some(frames) = args.frames {
        let screenshot = args.screenshot.clone();
        app.add_systems(
            Update,
            move |mut commands: Commands,
                  mut frame: Local<u32>,
                  mut exit: MessageWriter<AppExit>| {
                *frame += 1;
                if *frame != frames {
                    return;
                }
                match &screenshot {
                    // Exit once the screenshot is on disk.
                    Some(path) => {
                        commands
                            .spawn(Screenshot::primary_window())
                            .observe(save_to_disk(path.clone()))
                            .observe(
                                |_: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| {
                                    exit.write(AppExit::Success);
                                },
                            );
                    }
                    None => {
                        exit.write(AppExit::Success);
                    }
                }
            },
        );
    }
    match app.run() {
        AppExit::Success => Ok(()),
        AppExit::Error(code) => Err(Error::invalid("view", format!("exited with {code}"))),
    }
}
