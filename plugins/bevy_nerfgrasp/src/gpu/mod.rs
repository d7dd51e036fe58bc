//! The GPU path: a compute pass in Bevy's render graph raymarches every neural object for each
//! camera tagged [`GpuNeuralCamera`], writing colour, opacity and depth into that camera's
//! [`NeuralTargets`] images; where the camera is also a Bevy `Camera3d`, a fullscreen pass
//! composites the render into its 3D scene by depth. The shader's algorithm is the core's
//! [`nerfgrasp::render::packed::reference`], held equal to the CPU renderer there.
//!
//! - `extract`: the decoder, objects and cameras, packed, into the render world.
//! - `raymarch`: buffers (the decoder's weights uploaded only when the model changes), the
//!   compute pipelines of the shader's stages and their pass before the cameras' graphs.
//! - `composite`: the depth-tested fullscreen pass in `Core3d`.
//! - `readback`: a frame's images back on the CPU, for headless apps and tests.
//!
//! The pass leaves out what [`GpuSkipping`] allows (by default what the CPU path leaves out):
//! samples in the empty cells of each object's occupancy grid, and the rest of a ray once it is
//! opaque.
//!
//! At most [`MAX_OBJECTS`] objects are traced; with more, GPU cameras keep their last frame and a
//! `NerfgraspError` says why.
//!
//! Where no adapter exists Bevy's renderer cannot start; [`adapter`] says so beforehand, and
//! the CPU path ([`crate::NeuralCamera`] with [`crate::NeuralFrame`]) serves instead.

mod composite;
mod extract;
mod raymarch;
mod readback;

use bevy::asset::{RenderAssetUsages, uuid_handle};
use bevy::image::Image;
use bevy::prelude::*;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat, TextureUsages};
use bevy::render::sync_world::SyncToRenderWorld;
use bevy::render::{ExtractSchedule, Render, RenderApp, RenderStartup, RenderSystems};
use bevy::shader::Shader;

use crate::NeuralCamera;
use nerfgrasp::render::packed::MAX_OBJECTS;
use nerfgrasp::render::{DEFAULT_TERMINATION, OccupancyConfig};
pub use raymarch::MarchedFrames;
pub use readback::{read_frame, read_image};

const FIELD_SHADER: Handle<Shader> = uuid_handle!("6f0a4a7e-2d4b-4a51-9a34-0c1f3f0e5b11");
const COMPOSITE_SHADER: Handle<Shader> = uuid_handle!("b7d3e2a1-5c6f-4e8d-8f1a-2b3c4d5e6f70");

/// Render this entity's `NeuralCamera` on the GPU every frame (instead of on the CPU when the scene
/// changes). Its images appear as [`NeuralTargets`]; on a `Camera3d` they are also composited
/// into the camera's view, which must then have the `NeuralCamera`'s size and field of view
/// (see [`NeuralCamera::projection`]).
#[derive(Component, Clone, Copy, Debug, Default)]
#[require(SyncToRenderWorld)]
pub struct GpuNeuralCamera;

/// The images a GPU camera renders into: colour over white with opacity in alpha
/// (`Rgba32Float`), and expected depth along each pixel's ray in metres (`R32Float`).
#[derive(Component, Clone, Debug)]
pub struct NeuralTargets {
    /// Colour over white, opacity in alpha (`Rgba32Float`).
    pub color: Handle<Image>,
    /// Expected depth along each pixel's ray, metres (`R32Float`).
    pub depth: Handle<Image>,
}

impl NeuralTargets {
    fn new(images: &mut Assets<Image>, width: u32, height: u32) -> Self {
        let mut image = |format| {
            let mut image = Image::new_uninit(
                Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                TextureDimension::D2,
                format,
                RenderAssetUsages::RENDER_WORLD,
            );
            image.texture_descriptor.usage = TextureUsages::STORAGE_BINDING
                | TextureUsages::TEXTURE_BINDING
                | TextureUsages::COPY_SRC
                | TextureUsages::COPY_DST;
            images.add(image)
        };
        NeuralTargets {
            color: image(TextureFormat::Rgba32Float),
            depth: image(TextureFormat::R32Float),
        }
    }
}

/// What the GPU pass leaves out (a main-world resource; the plugin inserts the defaults, which
/// are the CPU path's, `RenderOptions::default()`): samples in the empty cells of an occupancy
/// grid per object, built from the field whenever an object's latent or volume changes, and
/// the rest of a ray once its transmittance falls below `termination`. Either changes a pixel
/// by little: the grid's threshold bounds the density left out, and termination a channel by
/// `termination`.
#[derive(Resource, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Resource)]
pub struct GpuSkipping {
    /// Cells along the longest side of each object's grid (0: no grid, every sample decoded).
    pub resolution: u32,
    /// Density σ (1/m) at or above which a cell corner or centre makes the cell occupied.
    pub threshold: f32,
    /// Transmittance in [0, 1) below which a ray stops (0: never).
    pub termination: f32,
}

impl Default for GpuSkipping {
    fn default() -> Self {
        let occupancy = OccupancyConfig::default();
        GpuSkipping {
            resolution: occupancy.resolution as u32,
            threshold: occupancy.threshold,
            termination: DEFAULT_TERMINATION,
        }
    }
}

impl GpuSkipping {
    /// Every sample of every ray: the dense pass.
    pub const DENSE: GpuSkipping = GpuSkipping {
        resolution: 0,
        threshold: 0.0,
        termination: 0.0,
    };

    /// The grid's settings, if there is a grid.
    fn occupancy(&self) -> Option<OccupancyConfig> {
        (self.resolution > 0).then_some(OccupancyConfig {
            resolution: self.resolution as usize,
            threshold: self.threshold,
        })
    }

    /// Checked when the resource changes: a bad value is an error message, not a silent
    /// camera.
    fn validate(&self) -> nerfgrasp::Result<()> {
        if let Some(config) = self.occupancy() {
            config.validate()?;
        }
        if !(0.0..1.0).contains(&self.termination) {
            return Err(nerfgrasp::Error::invalid(
                "GpuSkipping.termination",
                format!(
                    "must be a transmittance in [0, 1), got {}",
                    self.termination
                ),
            ));
        }
        Ok(())
    }
}

/// Adds the GPU path. Needs Bevy's renderer (`RenderPlugin`, as in `DefaultPlugins`) and the
/// [`crate::NerfgraspPlugin`]; without a render app (no adapter, or `WgpuSettings { backends:
/// None }`) it adds nothing and GPU cameras stay unrendered.
#[derive(Default)]
pub struct NerfgraspGpuPlugin;

impl Plugin for NerfgraspGpuPlugin {
    fn build(&self, app: &mut App) {
        let Some(mut shaders) = app.world_mut().get_resource_mut::<Assets<Shader>>() else {
            return;
        };
        let field = include_str!("neural_field.wgsl");
        let composite = include_str!("neural_composite.wgsl");
        // UUID handles never fail to insert.
        // Bounds-checked: its indices come from user data (object counts, sample counts).
        let mut field_shader = Shader::from_wgsl(field, "nerfgrasp/neural_field.wgsl");
        field_shader.validate_shader = bevy::shader::ValidateShader::Enabled;
        let _ = shaders.insert(&FIELD_SHADER, field_shader);
        let _ = shaders.insert(
            &COMPOSITE_SHADER,
            Shader::from_wgsl(composite, "nerfgrasp/neural_composite.wgsl"),
        );
        app.register_type::<GpuSkipping>()
            .init_resource::<GpuSkipping>()
            .add_systems(
                PostUpdate,
                (attach_targets, refuse_too_many_objects, refuse_bad_skipping),
            );
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else {
            return;
        };
        render_app
            .init_resource::<extract::ExtractedNeural>()
            .init_resource::<MarchedFrames>()
            .add_systems(
                RenderStartup,
                (raymarch::init_pipeline, composite::init_pipeline),
            )
            .add_systems(ExtractSchedule, extract::extract_neural)
            .add_systems(
                Render,
                (
                    raymarch::prepare.in_set(RenderSystems::PrepareResources),
                    composite::prepare.in_set(RenderSystems::PrepareBindGroups),
                ),
            );
        raymarch::add_pass(render_app);
        composite::add_pass(render_app);
    }
}

/// GPU cameras that have no images yet.
type NewGpuCameras = (With<GpuNeuralCamera>, Without<NeuralTargets>);

/// Give every new GPU camera its images, at its intrinsics' size.
fn attach_targets(
    mut commands: Commands,
    cameras: Query<(Entity, &NeuralCamera), NewGpuCameras>,
    mut images: ResMut<Assets<Image>>,
) {
    for (entity, camera) in &cameras {
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        commands
            .entity(entity)
            .insert(NeuralTargets::new(&mut images, w, h));
    }
}

impl NeuralCamera {
    /// Bevy's perspective projection with this camera's field of view and aspect, for a
    /// `Camera3d` that composites its GPU render (the principal point must be centred).
    pub fn projection(&self) -> Projection {
        let k = &self.intrinsics;
        Projection::Perspective(PerspectiveProjection {
            fov: 2.0 * (0.5 * k.height as f32 / k.fy).atan(),
            aspect_ratio: k.width as f32 / k.height as f32,
            ..default()
        })
    }
}

/// The pass traces at most [`MAX_OBJECTS`] objects per pixel; past that GPU cameras keep their
/// last frame, and this says why (once each time the count goes over).
fn refuse_too_many_objects(
    objects: Query<(), With<crate::NeuralObject>>,
    cameras: Query<(), With<GpuNeuralCamera>>,
    mut over: Local<bool>,
    mut errors: MessageWriter<crate::NerfgraspError>,
) {
    let count = objects.iter().count();
    let now_over = count > MAX_OBJECTS && !cameras.is_empty();
    if now_over && !*over {
        errors.write(crate::NerfgraspError::invalid(
            "gpu render",
            "objects",
            format!("the GPU pass traces at most {MAX_OBJECTS} objects, the scene has {count}"),
        ));
    }
    *over = now_over;
}

/// A [`GpuSkipping`] the pass cannot use leaves GPU cameras unrendered: say why when it is set.
fn refuse_bad_skipping(
    skipping: Res<GpuSkipping>,
    mut errors: MessageWriter<crate::NerfgraspError>,
) {
    if skipping.is_changed()
        && let Err(error) = skipping.validate()
    {
        errors.write(crate::NerfgraspError {
            request: "gpu render",
            error,
        });
    }
}

/// The adapter Bevy's renderer would start on (name and backend), or why there is none.
/// Bevy panics when asked to render without one, so ask this first.
pub fn adapter() -> Result<String, String> {
    // The backends Bevy would try (`WGPU_BACKEND` where set, else all).
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter =
        bevy::tasks::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map_err(|e| format!("no GPU adapter (Vulkan, Metal, DX12 or GL): {e}"))?;
    let info = adapter.get_info();
    Ok(format!("{} ({:?})", info.name, info.backend))
}

/// `DefaultPlugins` for a windowless app that renders: no primary window, never exiting on
/// its own, pipelines compiled at once (so the first frames render), and the render world
/// stepped in the same thread as `App::update` (so a frame is done when `update` returns).
/// With the `winit` feature, winit is left out too: it wants a display and the main thread.
pub fn headless_render_plugins() -> bevy::app::PluginGroupBuilder {
    use bevy::render::RenderPlugin;
    use bevy::window::{ExitCondition, WindowPlugin};
    let plugins = DefaultPlugins.build();
    #[cfg(feature = "winit")]
    let plugins = plugins.disable::<bevy::winit::WinitPlugin>();
    plugins
        .set(WindowPlugin {
            primary_window: None,
            exit_condition: ExitCondition::DontExit,
            ..default()
        })
        .set(RenderPlugin {
            synchronous_pipeline_compilation: true,
            ..default()
        })
        .set(bevy::log::LogPlugin {
            // Shader and pipeline errors are Bevy's and wgpu's warnings and errors.
            level: bevy::log::Level::WARN,
            ..default()
        })
        .disable::<bevy::render::pipelined_rendering::PipelinedRenderingPlugin>()
}
