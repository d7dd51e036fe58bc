//! Composite a GPU camera's neural render into its Bevy 3D view: a fullscreen triangle in
//! `Core3d` after the opaque pass, premultiplied-alpha blended, each fragment at the neural
//! objects' expected depth and tested against the scene's depth buffer.

use bevy::core_pipeline::core_3d::{
    CORE_3D_DEPTH_FORMAT, main_opaque_pass_3d, main_transparent_pass_3d,
};
use bevy::core_pipeline::{Core3d, Core3dSystems, FullscreenShader};
use bevy::prelude::*;
use bevy::render::render_asset::RenderAssets;
use bevy::render::render_resource::binding_types::{texture_2d, uniform_buffer};
use bevy::render::render_resource::*;
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::sync_world::MainEntity;
use bevy::render::texture::GpuImage;
use bevy::render::view::{ExtractedView, Msaa, ViewDepthTexture, ViewTarget};

use super::COMPOSITE_SHADER;
use super::extract::ExtractedNeural;

/// The composite shader's uniform.
#[derive(ShaderType, Clone, Copy)]
struct GpuComposite {
    intrinsics: Vec4,
    background: Vec4,
}

#[derive(Resource)]
pub(crate) struct CompositePipeline {
    layout: BindGroupLayoutDescriptor,
    vertex: VertexState,
}

/// What the pipeline varies with: the view's colour format and sample count.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) struct CompositeKey {
    format: TextureFormat,
    samples: u32,
}

impl SpecializedRenderPipeline for CompositePipeline {
    type Key = CompositeKey;

    fn specialize(&self, key: Self::Key) -> RenderPipelineDescriptor {
        RenderPipelineDescriptor {
            label: Some("nerfgrasp_composite".into()),
            layout: vec![self.layout.clone()],
            vertex: self.vertex.clone(),
            depth_stencil: Some(DepthStencilState {
                format: CORE_3D_DEPTH_FORMAT,
                depth_write_enabled: Some(false),
                depth_compare: Some(CompareFunction::GreaterEqual),
                stencil: StencilState::default(),
                bias: DepthBiasState::default(),
            }),
            multisample: MultisampleState {
                count: key.samples,
                mask: !0,
                alpha_to_coverage_enabled: false,
            },
            fragment: Some(FragmentState {
                shader: COMPOSITE_SHADER,
                entry_point: Some("fragment".into()),
                targets: vec![Some(ColorTargetState {
                    format: key.format,
                    blend: Some(BlendState::PREMULTIPLIED_ALPHA_BLENDING),
                    write_mask: ColorWrites::ALL,
                })],
                ..default()
            }),
            ..default()
        }
    }
}

pub(crate) fn init_pipeline(mut commands: Commands, fullscreen: Res<FullscreenShader>) {
    let unfilterable = TextureSampleType::Float { filterable: false };
    let layout = BindGroupLayoutDescriptor::new(
        "nerfgrasp_composite",
        &BindGroupLayoutEntries::sequential(
            ShaderStages::FRAGMENT,
            (
                texture_2d(unfilterable),
                texture_2d(unfilterable),
                uniform_buffer::<GpuComposite>(false),
            ),
        ),
    );
    commands.insert_resource(CompositePipeline {
        layout,
        vertex: fullscreen.to_vertex_state(),
    });
    commands.init_resource::<SpecializedRenderPipelines<CompositePipeline>>();
}

/// A view's composite, ready to draw.
#[derive(Component)]
pub(crate) struct CompositeView {
    pipeline: CachedRenderPipelineId,
    bind_group: BindGroup,
}

/// For every Bevy view that is a GPU camera: specialise the pipeline and bind its images.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare(
    mut commands: Commands,
    views: Query<(Entity, &MainEntity, &ExtractedView, &Msaa)>,
    neural: Res<ExtractedNeural>,
    pipeline: Option<Res<CompositePipeline>>,
    pipelines: Option<ResMut<SpecializedRenderPipelines<CompositePipeline>>>,
    pipeline_cache: Res<PipelineCache>,
    images: Res<RenderAssets<GpuImage>>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
) {
    let (Some(pipeline), Some(mut pipelines)) = (pipeline, pipelines) else {
        return;
    };
    for (entity, main, view, msaa) in &views {
        let Some(camera) = neural.cameras.iter().find(|c| c.main == main.id()) else {
            commands.entity(entity).remove::<CompositeView>();
            continue;
        };
        let (Some(color), Some(depth)) = (
            images.get(&camera.targets.color),
            images.get(&camera.targets.depth),
        ) else {
            continue;
        };
        let key = CompositeKey {
            format: view.target_format,
            samples: msaa.samples(),
        };
        let id = pipelines.specialize(&pipeline_cache, &pipeline, key);
        let mut uniform = UniformBuffer::from(GpuComposite {
            intrinsics: camera.view.intrinsics,
            background: camera.view.background.truncate().extend(camera.near),
        });
        uniform.write_buffer(&device, &queue);
        let bind_group = device.create_bind_group(
            "nerfgrasp_composite",
            &pipeline_cache.get_bind_group_layout(&pipeline.layout),
            &BindGroupEntries::sequential((&color.texture_view, &depth.texture_view, &uniform)),
        );
        commands.entity(entity).insert(CompositeView {
            pipeline: id,
            bind_group,
        });
    }
}

fn composite_pass(
    view: ViewQuery<(&ViewTarget, &ViewDepthTexture, &CompositeView)>,
    pipeline_cache: Res<PipelineCache>,
    mut ctx: RenderContext,
) {
    let (target, depth, composite) = view.into_inner();
    let Some(pipeline) = pipeline_cache.get_render_pipeline(composite.pipeline) else {
        return;
    };
    let mut pass = ctx.begin_tracked_render_pass(RenderPassDescriptor {
        label: Some("nerfgrasp_composite"),
        color_attachments: &[Some(target.get_color_attachment())],
        depth_stencil_attachment: Some(depth.get_attachment(StoreOp::Store)),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    pass.set_render_pipeline(pipeline);
    pass.set_bind_group(0, &composite.bind_group, &[]);
    pass.draw(0..3, 0..1);
}

pub(crate) fn add_pass(render_app: &mut SubApp) {
    render_app.add_systems(
        Core3d,
        composite_pass
            .after(main_opaque_pass_3d)
            .before(main_transparent_pass_3d)
            .in_set(Core3dSystems::MainPass),
    );
}
