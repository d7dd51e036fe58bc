//! # nerfgrasp
//!
//! One-shot neural object fields for robotics, after "One-Shot Neural Fields for 3D Object
//! Understanding" (Blukis et al.). Each object in a scene is a tuple (pose, bounding volume,
//! latent code); a small decoder shared by a whole category turns the latent into a radiance
//! field (for rendering, reconstruction and collision queries) and a grasp field.
//!
//! The crate has no Bevy dependency; the Bevy plugins under `plugins/` build on it, and the
//! `nerfgrasp` command line (`src/cli`, its own package) on both.
//!
//! Conventions: metres and radians; world frame Z-up; cameras in the NeRF-synthetic (OpenGL)
//! convention; decoder inputs in the object frame, whose origin is the volume's centre.
//!
//! Rooms, in the order data flows through them:
//! - [`scene`] and [`pose`]: objects, volumes, poses, latents;
//! - [`camera`]: intrinsics, rays, `transforms.json`;
//! - [`raytrace`]: ray vs volume, the hit matrix H and depth matrices Dmin, Dmax;
//! - [`raymarch`]: J+1 samples per ray shared among hit volumes;
//! - [`field`]: positional encoding, decoders Ψ and Φ, weights file, CPU kernel;
//! - [`render`]: volume integration on the CPU; [`render::tensor`] with autodiff on burn;
//! - [`occupancy`] and [`export`]: density queries, voxels, meshes, point clouds, files;
//! - [`grasp`]: grippers, physics trials, labels, proposals and the collision filter;
//! - [`train`] and [`eval`]: pre-training, one-shot fitting and the paper's evaluations;
//! - [`data::truth`]: true shapes for photographs, drops and grasp execution in scene scripts;
//! - [`mod@bench`]: the benchmark workloads;
//! - [`job`] and [`shard`]: one job per output folder, and a job's objects split over machines.

#![warn(missing_docs)]

pub mod bench;
pub mod camera;
pub mod data;
pub mod error;
pub mod eval;
pub mod export;
pub mod field;
pub mod grasp;
pub mod io;
pub mod job;
pub mod mesh;
pub mod metrics;
pub mod occupancy;
pub mod physics;
pub mod pose;
pub mod prerequisite;
pub mod raymarch;
pub mod raytrace;
pub mod render;
pub mod rng;
pub mod scene;
pub mod shard;
pub mod tensorfile;
pub mod train;
pub mod urdf;

pub use error::{Error, Result};

/// The main job's scene script (`scenes/pick_and_place.ron`), built in so that
/// `cargo run --release` runs it from any folder and the published crate carries it.
pub const MAIN_JOB_SCRIPT: &str = include_str!("../scenes/pick_and_place.ron");
