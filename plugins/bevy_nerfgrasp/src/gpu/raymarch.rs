//! The raymarching compute pass: buffers, the pipelines of the shader's stages, bind groups,
//! and the pass itself, a system in the `RenderGraph` schedule that runs before the cameras'
//! own graphs (so a composite in `Core3d` sees this frame's render).

use std::sync::Arc;

use bevy::core_pipeline::schedule::camera_driver;
use bevy::platform::collections::HashMap;
use bevy::prelude::*;
use bevy::render::render_asset::RenderAssets;
use bevy::render::render_resource::binding_types::{
    storage_buffer, storage_buffer_read_only, texture_storage_2d, uniform_buffer,
};
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderGraph, RenderQueue};
use bevy::render::texture::GpuImage;
use bevy::shader::{ShaderCacheError, ShaderDefVal};
use nerfgrasp::field::params::FieldConfig;
use nerfgrasp::render::packed::{PackedDecoder, PackedObject, PackedView};

use super::FIELD_SHADER;
use super::extract::ExtractedNeural;

/// The shader's `Object`.
#[derive(ShaderType, Clone, Copy, Default)]
struct GpuObject {
    row0: Vec4,
    row1: Vec4,
    row2: Vec4,
    shape: Vec4,
    grid: UVec4,
}

impl From<&PackedObject> for GpuObject {
    fn from(o: &PackedObject) -> Self {
        let [row0, row1, row2] = o.world_to_object;
        GpuObject {
            row0,
            row1,
            row2,
            shape: o.shape,
            grid: UVec4::from_array(o.grid),
        }
    }
}

/// The shader's `View`.
#[derive(ShaderType, Clone, Copy)]
struct GpuView {
    camera0: Vec4,
    camera1: Vec4,
    camera2: Vec4,
    intrinsics: Vec4,
    size: UVec4,
    background: Vec4,
    light: Vec4,
    ground: Vec4,
    flags: UVec4,
    march: Vec4,
}

impl From<&PackedView> for GpuView {
    fn from(v: &PackedView) -> Self {
        let [camera0, camera1, camera2] = v.camera;
        GpuView {
            camera0,
            camera1,
            camera2,
            intrinsics: v.intrinsics,
            size: UVec4::from_array(v.size),
            background: v.background,
            light: v.light,
            ground: v.ground,
            flags: UVec4::from_array(v.flags),
            march: v.march,
        }
    }
}

/// The shader's stages, in the order they run; the last three only for views with shadows.
const STAGES: [&str; 6] = [
    "march_rays",
    "decode_samples",
    "integrate",
    "march_shadows",
    "decode_shadow_samples",
    "shade",
];

/// The bind group layout, and the stages' pipelines for the current decoder's sizes.
#[derive(Resource)]
pub(crate) struct RaymarchPipeline {
    layout: BindGroupLayoutDescriptor,
    pipelines: Option<(FieldConfig, [CachedComputePipelineId; 6])>,
    /// A stage failed to compile and the error was logged (once per decoder config).
    failed: bool,
}

pub(crate) fn init_pipeline(mut commands: Commands) {
    let layout = BindGroupLayoutDescriptor::new(
        "nerfgrasp_raymarch",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::COMPUTE,
            (
                storage_buffer_read_only::<Vec<f32>>(false),
                storage_buffer_read_only::<Vec<GpuObject>>(false),
                storage_buffer_read_only::<Vec<f32>>(false),
                uniform_buffer::<GpuView>(false),
                texture_storage_2d(TextureFormat::Rgba32Float, StorageTextureAccess::WriteOnly),
                texture_storage_2d(TextureFormat::R32Float, StorageTextureAccess::WriteOnly),
                storage_buffer::<Vec<Vec4>>(false),
                storage_buffer::<Vec<Vec4>>(false),
                storage_buffer::<Vec<Vec4>>(false),
                storage_buffer_read_only::<Vec<u32>>(false),
                storage_buffer::<Vec<Vec4>>(false),
            ),
        ),
    );
    commands.insert_resource(RaymarchPipeline {
        layout,
        pipelines: None,
        failed: false,
    });
}

/// GPU-side buffers. The weights are written only when the decoder changes.
#[derive(Resource, Default)]
pub(crate) struct RaymarchBuffers {
    decoder: Option<Arc<PackedDecoder>>,
    weights: StorageBuffer<Vec<f32>>,
    objects: StorageBuffer<Vec<GpuObject>>,
    layer1: StorageBuffer<Vec<f32>>,
    occupancy: StorageBuffer<Vec<u32>>,
    /// Per camera, the stages' scratch: samples, their decoded radiance (16 bytes each, shadow
    /// rays' samples after the primary ones), the pixels between the stages, and each ray's
    /// march between the rounds.
    scratch: Vec<[Option<Buffer>; 4]>,
    /// One bind group, image size (pixels, samples per ray) and whether shadows are cast, per
    /// camera marched this frame.
    passes: Vec<(BindGroup, UVec3, bool)>,
    /// What each camera's targets were last marched from.
    marched: HashMap<Entity, Marched>,
}

/// What a camera's targets hold a render of. A frame that would march the same again is not
/// marched: the targets still hold its image (a still scene costs no GPU time).
#[derive(Clone, PartialEq)]
struct Marched {
    view: PackedView,
    objects: Vec<PackedObject>,
    layer1: Vec<f32>,
    occupancy: Vec<u32>,
    targets: [TextureViewId; 2],
}

/// How many camera frames the pass has raymarched (render world): still scenes add none.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MarchedFrames(pub u64);

/// A scratch buffer of `bytes`, or the one already there when it is that size.
fn scratch_buffer(device: &RenderDevice, slot: &mut Option<Buffer>, bytes: u64) -> Buffer {
    if let Some(buffer) = slot.as_ref().filter(|b| b.size() == bytes) {
        return buffer.clone();
    }
    let buffer = device.create_buffer(&BufferDescriptor {
        label: Some("nerfgrasp_raymarch_scratch"),
        size: bytes,
        usage: BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    *slot = Some(buffer.clone());
    buffer
}

/// Queue the pipeline for the decoder's sizes, upload what changed, bind every camera.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare(
    mut commands: Commands,
    neural: Res<ExtractedNeural>,
    mut pipeline: ResMut<RaymarchPipeline>,
    pipeline_cache: Res<PipelineCache>,
    buffers: Option<ResMut<RaymarchBuffers>>,
    mut marched_frames: ResMut<MarchedFrames>,
    images: Res<RenderAssets<GpuImage>>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let Some(mut buffers) = buffers else {
        commands.init_resource::<RaymarchBuffers>();
        return;
    };
    buffers.passes.clear();
    let (Some(decoder), Some(config)) = (neural.decoder.clone(), neural.config()) else {
        return;
    };
    if pipeline.pipelines.is_none_or(|(c, _)| c != config) {
        let shader_defs: Vec<ShaderDefVal> = decoder
            .shader_constants()
            .into_iter()
            .map(|(name, value)| ShaderDefVal::UInt(name.into(), value))
            .collect();
        let ids = STAGES.map(|stage| {
            pipeline_cache.queue_compute_pipeline(ComputePipelineDescriptor {
                label: Some(format!("nerfgrasp_{stage}").into()),
                layout: vec![pipeline.layout.clone()],
                shader: FIELD_SHADER,
                shader_defs: shader_defs.clone(),
                entry_point: Some(stage.into()),
                ..default()
            })
        });
        pipeline.pipelines = Some((config, ids));
        pipeline.failed = false;
    }
    report_failed_stages(&mut pipeline, &pipeline_cache);
    if !buffers
        .decoder
        .as_ref()
        .is_some_and(|d| Arc::ptr_eq(d, &decoder))
    {
        buffers.weights.set(decoder.weights.clone());
        buffers.weights.write_buffer(&device, &queue);
        buffers.decoder = Some(decoder);
        buffers.marched.clear();
    }
    buffers
        .marched
        .retain(|main, _| neural.cameras.iter().any(|c| c.main == *main));
    if neural.cameras.is_empty() {
        return;
    }
    // Until every stage has compiled, the pass draws nothing: mark nothing as drawn.
    let stages_ready = pipeline.pipelines.is_some_and(|(_, ids)| {
        ids.iter()
            .all(|&id| pipeline_cache.get_compute_pipeline(id).is_some())
    });
    // Storage bindings may not be empty: pad with one unused entry.
    let mut objects: Vec<GpuObject> = neural.objects.iter().map(GpuObject::from).collect();
    objects.push(GpuObject::default());
    let mut layer1 = neural.layer1.clone();
    layer1.push(0.0);
    buffers.objects.set(objects);
    buffers.objects.write_buffer(&device, &queue);
    buffers.layer1.set(layer1);
    buffers.layer1.write_buffer(&device, &queue);
    let mut occupancy = neural.occupancy.clone();
    occupancy.push(0);
    buffers.occupancy.set(occupancy);
    buffers.occupancy.write_buffer(&device, &queue);
    let layout = pipeline_cache.get_bind_group_layout(&pipeline.layout);
    let mut passes = Vec::new();
    let mut scratch = std::mem::take(&mut buffers.scratch);
    scratch.resize_with(neural.cameras.len(), || [None, None, None, None]);
    for (camera, slots) in neural.cameras.iter().zip(scratch.iter_mut()) {
        let (Some(color), Some(depth)) = (
            images.get(&camera.targets.color),
            images.get(&camera.targets.depth),
        ) else {
            continue;
        };
        let marched = Marched {
            view: camera.view,
            objects: neural.objects.clone(),
            layer1: neural.layer1.clone(),
            occupancy: neural.occupancy.clone(),
            targets: [color.texture_view.id(), depth.texture_view.id()],
        };
        if buffers.marched.get(&camera.main) == Some(&marched) {
            continue;
        }
        if stages_ready {
            buffers.marched.insert(camera.main, marched);
            marched_frames.0 += 1;
        }
        let mut view = UniformBuffer::from(GpuView::from(&camera.view));
        view.write_buffer(&device, &queue);
        let [w, h, _, spr] = camera.view.size;
        let shadows = camera.view.background.w != 0.0;
        let rays_per_pixel = if shadows { 3 } else { 1 };
        let pixels = u64::from(w) * u64::from(h);
        let bytes = pixels * u64::from(spr.max(1)) * rays_per_pixel * 16;
        let [samples_slot, radiance_slot, pixels_slot, marches_slot] = slots;
        let samples = scratch_buffer(&device, samples_slot, bytes);
        let radiance = scratch_buffer(&device, radiance_slot, bytes);
        let pixel_buffer = scratch_buffer(&device, pixels_slot, pixels * 2 * 16);
        let marches = scratch_buffer(&device, marches_slot, pixels * 2 * 16);
        let bind_group = device.create_bind_group(
            "nerfgrasp_raymarch",
            &layout,
            &BindGroupEntries::sequential((
                buffers.weights.binding().expect("written above"),
                buffers.objects.binding().expect("written above"),
                buffers.layer1.binding().expect("written above"),
                &view,
                &color.texture_view,
                &depth.texture_view,
                samples.as_entire_buffer_binding(),
                radiance.as_entire_buffer_binding(),
                pixel_buffer.as_entire_buffer_binding(),
                buffers.occupancy.binding().expect("written above"),
                marches.as_entire_buffer_binding(),
            )),
        );
        passes.push((bind_group, UVec3::new(w, h, spr), shadows));
    }
    buffers.scratch = scratch;
    buffers.passes = passes;
}

/// A stage that does not compile leaves GPU cameras unrendered: say why, once.
fn report_failed_stages(pipeline: &mut RaymarchPipeline, cache: &PipelineCache) {
    let Some((_, ids)) = pipeline.pipelines else {
        return;
    };
    for (stage, id) in STAGES.iter().zip(ids) {
        match cache.get_compute_pipeline_state(id) {
            CachedPipelineState::Err(ShaderCacheError::ShaderNotLoaded(_)) => {}
            CachedPipelineState::Err(e) if !pipeline.failed => {
                error!("nerfgrasp GPU pass: stage {stage} does not compile: {e}");
                pipeline.failed = true;
            }
            _ => {}
        }
    }
}

/// Run the stages for every GPU camera: per-pixel stages in 8 × 8 workgroups, the decode
/// stages in workgroups of 64 invocations of [`SAMPLES`] samples each (rows of at most 65,535
/// groups); the primary rays' decode and integral once per [`ROUND`] samples of a ray.
fn raymarch_pass(
    mut ctx: RenderContext,
    pipeline: Option<Res<RaymarchPipeline>>,
    buffers: Option<Res<RaymarchBuffers>>,
    pipeline_cache: Res<PipelineCache>,
) {
    let (Some(pipeline), Some(buffers)) = (pipeline, buffers) else {
        return;
    };
    let Some(stages) = pipeline.pipelines.and_then(|(_, ids)| {
        ids.iter()
            .map(|&id| pipeline_cache.get_compute_pipeline(id))
            .collect::<Option<Vec<_>>>()
    }) else {
        return;
    };
    if buffers.passes.is_empty() {
        return;
    }
    let mut pass = ctx
        .command_encoder()
        .begin_compute_pass(&ComputePassDescriptor {
            label: Some("nerfgrasp_raymarch"),
            ..default()
        });
    for (bind_group, size, shadows) in &buffers.passes {
        let pixels = (size.truncate() + UVec2::splat(7)) / 8;
        let rows = |samples: u32| {
            let groups = samples.div_ceil(64 * SAMPLES);
            (
                groups.min(MAX_GROUPS_PER_ROW),
                groups.div_ceil(MAX_GROUPS_PER_ROW),
            )
        };
        let round = rows(size.x * size.y * ROUND);
        let rounds = size.z.div_ceil(ROUND);
        let per_pixel = (pixels.x, pixels.y);
        let mut order = vec![(0, per_pixel)];
        for _ in 0..rounds {
            order.extend([(1, round), (2, per_pixel)]);
        }
        if *shadows {
            order.extend([
                (3, per_pixel),
                (4, rows(2 * size.x * size.y * size.z)),
                (5, per_pixel),
            ]);
        }
        pass.set_bind_group(0, bind_group, &[]);
        for (stage, (x, y)) in order {
            pass.set_pipeline(stages[stage]);
            pass.dispatch_workgroups(x, y, 1);
        }
    }
}

/// Samples one invocation of a decode stage decodes together (the shader's `SAMPLES`): each
/// weight read serves eight samples.
const SAMPLES: u32 = 8;

/// Samples a ray decodes per round (the shader's `ROUND`): as the CPU renderer's rounds, enough
/// that an opaque surface ends most rays in one, few enough that little is decoded past it.
const ROUND: u32 = 16;

/// Vulkan's guaranteed workgroup count per dispatch dimension.
const MAX_GROUPS_PER_ROW: u32 = 65_535;

pub(crate) fn add_pass(render_app: &mut SubApp) {
    render_app.add_systems(RenderGraph, raymarch_pass.before(camera_driver));
}
