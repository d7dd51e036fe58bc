//! A GPU camera's images back on the CPU, synchronously: copy both textures into mappable
//! buffers, wait for the device, unpad the rows. For headless apps and tests that step the app
//! by hand with the renderer in the same thread (see [`super::headless_render_plugins`]); the
//! copy is queued after the frame `App::update` just rendered, so it reads that frame.

use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy::render::render_asset::RenderAssets;
use bevy::render::render_resource::{
    Buffer, BufferDescriptor, BufferUsages, CommandEncoderDescriptor, Extent3d, MapMode, PollType,
    TexelCopyBufferInfo, TexelCopyBufferLayout,
};
use bevy::render::renderer::{RenderDevice, RenderQueue};
use bevy::render::texture::GpuImage;
use nerfgrasp::render::RenderedImage;

use super::NeuralTargets;

/// The latest GPU render of `camera` (an entity with [`super::GpuNeuralCamera`]), as the CPU
/// path's image type: colour over white, depth along the ray, opacity.
pub fn read_frame(app: &App, camera: Entity) -> Result<RenderedImage, String> {
    let targets = app
        .world()
        .get::<NeuralTargets>(camera)
        .ok_or("the camera has no NeuralTargets yet (is it a GpuNeuralCamera?)")?;
    let (width, height, rgba) = read_image(app, &targets.color)?;
    let (_, _, depth) = read_image(app, &targets.depth)?;
    let floats = |bytes: Vec<u8>| -> Vec<f32> {
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    let (rgba, depth) = (floats(rgba), floats(depth));
    let count = (width * height) as usize;
    Ok(RenderedImage {
        width,
        height,
        rgb: (0..count)
            .map(|i| [rgba[4 * i], rgba[4 * i + 1], rgba[4 * i + 2]])
            .collect(),
        depth,
        opacity: (0..count).map(|i| rgba[4 * i + 3]).collect(),
    })
}

/// Any image's texels as the GPU holds them (width, height, row-major bytes without padding),
/// e.g. a `Camera3d`'s render target.
pub fn read_image(app: &App, image: &Handle<Image>) -> Result<(u32, u32, Vec<u8>), String> {
    let world = app.world();
    let device = world
        .get_resource::<RenderDevice>()
        .ok_or("no renderer: Bevy's RenderPlugin did not start")?;
    let queue = world
        .get_resource::<RenderQueue>()
        .ok_or("no renderer: Bevy's RenderPlugin did not start")?;
    let render_world = app
        .get_sub_app(RenderApp)
        .ok_or("no render app in this thread (disable PipelinedRenderingPlugin)")?
        .world();
    let gpu_image = render_world
        .resource::<RenderAssets<GpuImage>>()
        .get(image)
        .ok_or("the image is not on the GPU yet: run a frame")?;
    let bytes = read_texture(device, queue, gpu_image)?;
    Ok((gpu_image.texture.width(), gpu_image.texture.height(), bytes))
}

/// A texture's bytes, row-major without padding.
fn read_texture(
    device: &RenderDevice,
    queue: &RenderQueue,
    image: &GpuImage,
) -> Result<Vec<u8>, String> {
    let (width, height) = (image.texture.width(), image.texture.height());
    let pixel_bytes = image
        .texture
        .format()
        .block_copy_size(None)
        .ok_or("a texture format without a fixed texel size")?;
    let row = RenderDevice::align_copy_bytes_per_row((width * pixel_bytes) as usize) as u32;
    let buffer: Buffer = device.create_buffer(&BufferDescriptor {
        label: Some("nerfgrasp_readback"),
        size: u64::from(row * height),
        usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&CommandEncoderDescriptor {
        label: Some("nerfgrasp_readback"),
    });
    encoder.copy_texture_to_buffer(
        image.texture.as_image_copy(),
        TexelCopyBufferInfo {
            buffer: &buffer,
            layout: TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: None,
            },
        },
        Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([encoder.finish()]);
    let slice = buffer.slice(..);
    let (sender, receiver) = std::sync::mpsc::channel();
    slice.map_async(MapMode::Read, move |result| {
        let _ = sender.send(result);
    });
    device
        .poll(PollType::wait_indefinitely())
        .map_err(|e| format!("waiting for the GPU: {e}"))?;
    receiver
        .recv()
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("mapping the readback buffer: {e}"))?;
    let data = slice.get_mapped_range();
    let mut out = Vec::with_capacity((width * height * pixel_bytes) as usize);
    for y in 0..height as usize {
        let start = y * row as usize;
        out.extend_from_slice(&data[start..start + (width * pixel_bytes) as usize]);
    }
    drop(data);
    buffer.unmap();
    Ok(out)
}
