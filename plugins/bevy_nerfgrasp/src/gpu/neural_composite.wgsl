// Composite a camera's neural render into Bevy's 3D scene by depth: a fullscreen triangle
// after the opaque pass whose fragments carry the neural objects' premultiplied colour and
// their expected depth, depth-tested against what the scene drew (reverse Z: nearer is
// greater).

#import bevy_core_pipeline::fullscreen_vertex_shader::FullscreenVertexOutput

struct Composite {
    // fx, fy, cx, cy of the neural camera (its image has the view's size).
    intrinsics: vec4<f32>,
    // The render's background (rgb) and the view's near plane (w).
    background: vec4<f32>,
}

@group(0) @binding(0) var color_in: texture_2d<f32>;
@group(0) @binding(1) var depth_in: texture_2d<f32>;
@group(0) @binding(2) var<uniform> composite: Composite;

struct Fragment {
    @location(0) color: vec4<f32>,
    @builtin(frag_depth) depth: f32,
}

// The field's colours are the training photographs' sRGB values; the view target is linear.
fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(high, low, c <= vec3<f32>(0.04045));
}

@fragment
fn fragment(in: FullscreenVertexOutput) -> Fragment {
    let size = textureDimensions(color_in);
    let pixel = min(vec2<u32>(in.uv * vec2<f32>(size)), size - 1u);
    let c = textureLoad(color_in, pixel, 0);
    let t = textureLoad(depth_in, pixel, 0).x;
    if c.a <= 0.0 || t <= 0.0 {
        discard;
    }
    // Colour without the background it was composited over.
    let own = clamp(c.rgb - (1.0 - c.a) * composite.background.rgb, vec3<f32>(0.0), vec3<f32>(1.0));
    let k = composite.intrinsics;
    let local = vec3<f32>((f32(pixel.x) + 0.5 - k.z) / k.x, -(f32(pixel.y) + 0.5 - k.w) / k.y, -1.0);
    // Distance along the optical axis of the point `t` along this pixel's unit ray.
    let z = t / length(local);
    var out: Fragment;
    out.color = vec4<f32>(srgb_to_linear(own / max(c.a, 1e-6)) * c.a, c.a);
    out.depth = composite.background.w / z;
    return out;
}
