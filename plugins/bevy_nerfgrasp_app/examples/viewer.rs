//! The plugin's windowed viewer (feature `viewer`): a neural shoe drawn by the GPU pass and
//! composited by depth into a lit 3D scene with the table; drag to orbit, scroll to zoom. Needs
//! an X11 display and a Vulkan adapter (Mesa's lavapipe will do).
//!
//! `cargo run --release -p bevy_nerfgrasp --features viewer --example viewer`

use bevy::prelude::*;
use bevy_nerfgrasp::{NerfgraspPlugin, NeuralObject};
use bevy_nerfgrasp_app::viewer::{NerfgraspViewerPlugin, display, window_plugins};

fn main() -> AppExit {
    // Bevy's renderer panics without a display or an adapter: ask first.
    if let Err(e) = display().and_then(|_| bevy_nerfgrasp::gpu::adapter()) {
        eprintln!("{e}");
        return AppExit::error();
    }
    let mut app = App::new();
    app.add_plugins((
        window_plugins("nerfgrasp viewer", 512),
        NerfgraspPlugin::default(),
        NerfgraspViewerPlugin {
            size: 512,
            target: Vec3::new(0.0, 0.05, 0.0),
            distance: 1.0,
        },
    ));
    // With no `Latent` of its own, the object is the model's mean shoe.
    app.world_mut().spawn((
        NeuralObject {
            name: "shoe".into(),
        },
        Transform::from_xyz(0.0, 0.06, 0.0),
    ));
    app.run()
}
