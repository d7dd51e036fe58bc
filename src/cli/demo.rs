//! The main job on the embedded default: what `cargo run --release` does with no arguments.
//! For now it renders the embedded three-box scene through the full pipeline (ray tracing,
//! raymarching, volume integration) with the solid-volume field, and writes the inputs next to
//! the outputs so that `nerfgrasp render` can reproduce them.

use std::path::PathBuf;

use clap::Args;
use nerfgrasp::Result;
use nerfgrasp::camera::Camera;
use nerfgrasp::field::solid::{DEFAULT_LIGHT, SolidField};
use nerfgrasp::render::RenderOptions;
use nerfgrasp::scene::Scene;

use super::render::{VOLUMES_DENSITY, render_to_files};

const SCENE: &str = include_str!("../../scenes/three_boxes.json");
const CAMERA: &str = include_str!("../../scenes/three_boxes.camera.json");

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Folder for the outputs.
    #[arg(long, default_value = "out")]
    out: PathBuf,
}

impl Default for DemoArgs {
    fn default() -> Self {
        DemoArgs { out: "out".into() }
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    let scene = Scene::from_json("scenes/three_boxes.json (embedded)", SCENE)?;
    let camera: Camera =
        nerfgrasp::io::parse_json("scenes/three_boxes.camera.json (embedded)", CAMERA)?;
    scene.save(args.out.join("scene.json"))?;
    camera.save(args.out.join("camera.json"))?;
    let field = SolidField::shaded(&scene, VOLUMES_DENSITY, DEFAULT_LIGHT);
    render_to_files(
        &scene,
        &field,
        &camera,
        &RenderOptions::default(),
        &args.out.join("three_boxes.png"),
        Some(&args.out.join("three_boxes_depth.png")),
    )
}
