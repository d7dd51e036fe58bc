//! `bench gpu`: the `bench render` workload (docs/benchmarks-method.md) through the render-graph pass: one
//! shoe-sized box at the origin seen from (0.35, −0.35, 0.25), the default-sized decoder, 64
//! samples per ray. The pass as users run it (empty space skipped, rays stopped once opaque:
//! `GpuSkipping`'s defaults) beside the dense pass, and the one's image against the other's.

use std::time::Instant;

use bevy::prelude::*;
use bevy::render::render_resource::PollType;
use bevy::render::renderer::RenderDevice;
use nerfgrasp::metrics::{RgbImage, psnr};
use nerfgrasp::pose::Pose;
use nerfgrasp::rng::Rng;
use nerfgrasp::scene::Volume;
use serde::Serialize;

use bevy_nerfgrasp::coords::{camera_transform, object_transform, volume_from_core};
use bevy_nerfgrasp::gpu::{
    GpuNeuralCamera, GpuSkipping, MarchedFrames, NerfgraspGpuPlugin, adapter,
    headless_render_plugins,
};
use bevy_nerfgrasp::{
    Latent, NerfgraspAssets, NerfgraspPlugin, NeuralCamera, NeuralObject, ObjectVolume,
};

/// Figures of `bench gpu`.
#[derive(Clone, Debug, Serialize)]
pub struct GpuBench {
    /// The workload's name, `render`.
    pub workload: &'static str,
    /// The GPU adapter the pass ran on: name and backend.
    pub adapter: String,
    /// Image width and height, pixels.
    pub image: u32,
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// Median of 5 frames after a warm-up, the camera moving: `App::update` until the GPU is
    /// idle. The default pass: empty space skipped, rays stopped once opaque.
    pub frame_s: f64,
    /// The same, every sample of every ray decoded (`GpuSkipping::DENSE`).
    pub dense_frame_s: f64,
    /// `frame_s / dense_frame_s`.
    pub sparse_vs_dense: f64,
    /// PSNR of the default pass's frame against the dense pass's, dB.
    pub psnr_vs_dense_db: f64,
    /// The same with nothing moving: the pass marches nothing again.
    pub still_frame_s: f64,
    /// The same frame with the camera untagged (Bevy's own work and the wait).
    pub idle_frame_s: f64,
    /// What the raymarching pass adds: `frame_s − idle_frame_s`.
    pub pass_s: f64,
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Time the pass at `size`² with the decoders of `assets` (their sizes are what count).
pub fn gpu(size: u32, assets: NerfgraspAssets) -> Result<GpuBench, String> {
    let adapter = adapter()?;
    let mut app = App::new();
    app.add_plugins((
        headless_render_plugins(),
        NerfgraspPlugin {
            assets,
            ..default()
        },
        NerfgraspGpuPlugin,
    ));
    app.finish();
    app.cleanup();
    bevy_nerfgrasp::wait_for_model(&mut app).map_err(|e| e.to_string())?;
    let latent_dim = {
        let model = app.world().resource::<bevy_nerfgrasp::NerfgraspModel>();
        model
            .get()
            .map_err(|e| e.to_string())?
            .model
            .config()
            .latent_dim
    };
    let mut rng = Rng::new(0);
    let latent = (0..latent_dim).map(|_| rng.normal() * 0.01).collect();
    let volume = Volume::cuboid(Vec3::new(0.15, 0.06, 0.06)).map_err(|e| e.to_string())?;
    app.world_mut().spawn((
        NeuralObject { name: "box".into() },
        object_transform(&Pose::IDENTITY),
        ObjectVolume(volume_from_core(&volume)),
        Latent(latent),
    ));
    let eye = Pose::look_at(Vec3::new(0.35, -0.35, 0.25), Vec3::ZERO, Vec3::Z)
        .map_err(|e| e.to_string())?;
    let mut camera = NeuralCamera::square(size).map_err(|e| e.to_string())?;
    camera.samples_per_ray = 64;
    let entity = app
        .world_mut()
        .spawn((camera, GpuNeuralCamera, camera_transform(&eye)))
        .id();
    // The camera moves by a millimetre and back between frames, so that every timed frame is
    // marched (a still scene is not marched again).
    let poses = {
        let at = camera_transform(&eye);
        [at, at.with_translation(at.translation + Vec3::X * 1e-3)]
    };
    let frame = |app: &mut App, k: usize, moving: bool| -> Result<f64, String> {
        if moving && let Some(mut at) = app.world_mut().get_mut::<Transform>(entity) {
            *at = poses[k % 2];
        }
        let start = Instant::now();
        app.update();
        app.world()
            .resource::<RenderDevice>()
            .poll(PollType::wait_indefinitely())
            .map_err(|e| e.to_string())?;
        Ok(start.elapsed().as_secs_f64())
    };
    let time = |app: &mut App, moving: bool| -> Result<f64, String> {
        for k in 0..2 {
            frame(app, k, moving)?;
        }
        Ok(median(
            (2..7)
                .map(|k| frame(app, k, moving))
                .collect::<Result<_, _>>()?,
        ))
    };
    let marched = |app: &App| {
        app.get_sub_app(bevy::render::RenderApp)
            .map_or(0, |render| render.world().resource::<MarchedFrames>().0)
    };
    let before = marched(&app);
    let frame_s = time(&mut app, true)?;
    if marched(&app) < before + 5 {
        return Err("the GPU pass did not march every moving frame".into());
    }
    // Check that it rendered something; then the dense pass, a still frame, and one without the
    // pass. Both images come from the same camera pose (the last timed frame's).
    let rgb = |app: &App| -> Result<RgbImage, String> {
        let image = bevy_nerfgrasp::gpu::read_frame(app, entity)?;
        if !image.opacity.iter().any(|&a| a > 0.5) {
            return Err("the GPU pass rendered nothing".into());
        }
        Ok(RgbImage::new(image.width, image.height, image.rgb))
    };
    let sparse = rgb(&app)?;
    *app.world_mut().resource_mut::<GpuSkipping>() = GpuSkipping::DENSE;
    let dense_frame_s = time(&mut app, true)?;
    let dense = rgb(&app)?;
    *app.world_mut().resource_mut::<GpuSkipping>() = GpuSkipping::default();
    let psnr_vs_dense_db = psnr(&sparse, &dense).map_err(|e| e.to_string())?;
    let still_frame_s = time(&mut app, false)?;
    app.world_mut()
        .entity_mut(entity)
        .remove::<GpuNeuralCamera>();
    let idle_frame_s = time(&mut app, false)?;
    Ok(GpuBench {
        workload: "render",
        adapter,
        image: size,
        samples_per_ray: camera.samples_per_ray,
        frame_s,
        dense_frame_s,
        sparse_vs_dense: frame_s / dense_frame_s.max(1e-12),
        psnr_vs_dense_db,
        still_frame_s,
        idle_frame_s,
        pass_s: frame_s - idle_frame_s,
    })
}
