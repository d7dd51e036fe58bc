//! The loaders under test, by kind: the library's own readers, given the path of the input
//! file. Only whether one returns `Ok` or `Err` counts, not what it returns or says.

use std::path::Path;

use nerfgrasp::camera::{Camera, Transforms};
use nerfgrasp::data::{dataset, import};
use nerfgrasp::field::weights;
use nerfgrasp::grasp::annotate::GraspFile;
use nerfgrasp::grasp::gripper::Gripper;
use nerfgrasp::mesh::{obj, stl};
use nerfgrasp::scene::Scene;
use nerfgrasp::train::model::Model;
use nerfgrasp::{io, urdf};

use super::seeds::small_config;

/// A loader under test, called with the path of the input file.
pub type Probe = fn(&Path) -> Result<(), String>;
/// A kind's loaders, by name.
pub type Probes = &'static [(&'static str, Probe)];

/// A loader's result as a probe's: the value dropped, the error as text.
fn done<T, E: std::fmt::Display>(result: Result<T, E>) -> Result<(), String> {
    result.map(drop).map_err(|e| e.to_string())
}

/// The case folder, for loaders that take a folder rather than a file.
fn folder(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

pub const SCENE: Probes = &[("Scene::load", |p| done(Scene::load(p)))];
pub const CAMERA: Probes = &[("Camera::load", |p| done(Camera::load(p)))];
pub const TRANSFORMS: Probes = &[("Transforms::load", |p| done(Transforms::load(p)))];
pub const GRASPS: Probes = &[
    ("GraspFile::load", |p| done(GraspFile::load(p))),
    ("GraspFile::load_grasps", |p| {
        done(GraspFile::load_grasps(p))
    }),
];
pub const OBJECT: Probes = &[
    ("load_json::<ObjectRecord>", |p| {
        done(io::load_json::<dataset::ObjectRecord>(p))
    }),
    ("load_object_dir", |p| {
        done(dataset::load_object_dir(folder(p)))
    }),
];
pub const PNG: Probes = &[
    ("io::image_dimensions", |p| done(io::image_dimensions(p))),
    ("io::open_image", |p| done(io::open_image(p))),
];
/// Alone, and against the seed's own sizes (which refuse a file made for others).
pub const WEIGHTS: Probes = &[
    ("weights::load(None)", |p| done(weights::load(p, None))),
    ("weights::load(Some(config))", |p| {
        done(weights::load(p, Some(&small_config())))
    }),
];
pub const MODEL: Probes = &[("Model::load", |p| done(Model::load(folder(p), None)))];
/// The one URDF reader, and the two that build on it.
pub const URDF: Probes = &[
    ("urdf::read", |p| done(urdf::read(p))),
    ("Gripper::load", |p| done(Gripper::load(p))),
    ("import::load_urdf", |p| done(import::load_urdf(p))),
];
pub const OBJ: Probes = &[("obj::load", |p| done(obj::load(p)))];
pub const MTL: Probes = &[("obj::load_mtl", |p| done(obj::load_mtl(p)))];
pub const STL: Probes = &[("stl::load", |p| done(stl::load(p)))];
pub const SCRIPT: Probes = &[("Script::parse + check + check_outputs", script_check)];

/// What `nerfgrasp scene run` does before running anything: read, parse, check the script, and
/// check where its outputs would go.
fn script_check(p: &Path) -> Result<(), String> {
    let bytes = nerfgrasp::io::read(p).map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&bytes);
    let script = bevy_nerfgrasp_app::script::Script::parse(p, &text).map_err(|e| e.to_string())?;
    bevy_nerfgrasp_app::script::check(p, &text, &script).map_err(|e| e.to_string())?;
    let out = folder(p).join("out");
    let recording = out.join("recording.rrd");
    done(bevy_nerfgrasp_app::script::check_outputs(
        p,
        &text,
        &script,
        &out,
        Some(&recording),
    ))
}
