// Compositional neural-field raymarching on the GPU in stages, as nerfacc splits it (three; six
// with shadows, see the shadow stages below):
// `march_rays` (per pixel: trace every object's volume, share the ray's samples among the
// volumes it hits, merge their evenly spaced samples in depth order, leave out those in empty
// cells of the object's occupancy grid), `decode_samples` (one invocation per eight samples: Ψ)
// and `integrate` (per pixel: the volume rendering integral). The last two run in rounds of
// ROUND samples a ray, so that a ray whose transmittance has fallen below the view's threshold
// decodes nothing more. The algorithm is `nerfgrasp::render::packed::reference` (whose tests
// hold it equal to the CPU renderer). Decoding once per invocation rather than in a per-pixel sample loop is also what
// Mesa lavapipe needs: there a sample loop whose body ran the decoder stopped after a few
// iterations.
//
// Sizes and weight offsets come in as shader defs (`PackedDecoder::shader_constants`), so
// every loop has a fixed bound and every array a fixed size.

const MAX_OBJECTS: u32 = 16u;
const LATENT_DIM: u32 = #{LATENT_DIM}u;
const POSITION_FREQUENCIES: u32 = #{POSITION_FREQUENCIES}u;
const DIRECTION_FREQUENCIES: u32 = #{DIRECTION_FREQUENCIES}u;
const POSITION_FEATURES: u32 = #{POSITION_FEATURES}u;
const DIRECTION_FEATURES: u32 = #{DIRECTION_FEATURES}u;
const HIDDEN: u32 = #{HIDDEN}u;
const COLOR_HIDDEN: u32 = #{COLOR_HIDDEN}u;
const W1_POSITION: u32 = #{W1_POSITION}u;
const W2: u32 = #{W2}u;
const B2: u32 = #{B2}u;
const W_DENSITY: u32 = #{W_DENSITY}u;
const B_DENSITY: u32 = #{B_DENSITY}u;
const WC1_HIDDEN: u32 = #{WC1_HIDDEN}u;
const WC1_DIRECTION: u32 = #{WC1_DIRECTION}u;
const BC1: u32 = #{BC1}u;
const WC2: u32 = #{WC2}u;
const BC2: u32 = #{BC2}u;

const PI: f32 = 3.14159265358979;
const FAR: f32 = 3.0e38;
// As `render::shadow`: the shadow ray starts this far off the surface; surfaces below this
// opacity get no shadow ray.
const SHADOW_BIAS: f32 = 1e-3;
const DEPTH_MIN_OPACITY: f32 = 0.5;
const SHAPE_BOX: f32 = 0.0;

struct Object {
    // World → object, the rows of a 3 × 4 matrix.
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
    // Box half extents (xyz) or sphere radius (x); kind in w.
    shape: vec4<f32>,
    // Occupancy grid: cells along x, y, z (0: none), then its first word in `occupancy`.
    grid: vec4<u32>,
}

struct View {
    // Camera → world rotation columns, camera centre in w.
    camera0: vec4<f32>,
    camera1: vec4<f32>,
    camera2: vec4<f32>,
    // fx, fy, cx, cy.
    intrinsics: vec4<f32>,
    // width, height, objects, samples per ray.
    size: vec4<u32>,
    // Background rgb; w = 1 where shadows are cast.
    background: vec4<f32>,
    // Unit vector toward the light; w = ambient share.
    light: vec4<f32>,
    // Table height, then its colour.
    ground: vec4<f32>,
    // x = 1 where the table is drawn.
    flags: vec4<u32>,
    // x: the transmittance below which a ray stops (0: never).
    march: vec4<f32>,
}

@group(0) @binding(0) var<storage, read> weights: array<f32>;
@group(0) @binding(1) var<storage, read> objects: array<Object>;
@group(0) @binding(2) var<storage, read> layer1: array<f32>;
@group(0) @binding(3) var<uniform> view: View;
// Colour over the background (rgb) and opacity (a); expected depth along the ray (r).
@group(0) @binding(4) var color_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(5) var depth_out: texture_storage_2d<r32float, write>;
// Per sample of every pixel: (t, δ, object, valid) from stage 1, (rgb, σ) from stage 2.
@group(0) @binding(6) var<storage, read_write> samples: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> radiance: array<vec4<f32>>;
// Per pixel, for the shadow stages: (rgb, opacity), then (depth, 0, 0, 0) after W·H entries.
@group(0) @binding(8) var<storage, read_write> pixels: array<vec4<f32>>;
// Every object's occupancy grid, a bit a cell (x fastest).
@group(0) @binding(9) var<storage, read> occupancy: array<u32>;
// Per pixel between the rounds: (rgb so far, transmittance), then (depth so far, the round's
// first sample, 1 while the ray marches, 0).
@group(0) @binding(10) var<storage, read_write> marches: array<vec4<f32>>;

// Samples a ray decodes per round (`gpu/raymarch.rs`'s ROUND, the CPU's ROUND_SAMPLES).
const ROUND: u32 = 16u;

fn transform_point(o: Object, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(o.row0.xyz, p) + o.row0.w, dot(o.row1.xyz, p) + o.row1.w, dot(o.row2.xyz, p) + o.row2.w);
}

fn transform_vector(o: Object, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(o.row0.xyz, v), dot(o.row1.xyz, v), dot(o.row2.xyz, v));
}

// One slab of the box: narrow the interval `t` to where the ray is within ±h on this axis.
// A ray parallel to the slab keeps `t` when inside it and misses otherwise.
fn slab(o: f32, d: f32, h: f32, t: vec2<f32>) -> vec2<f32> {
    if d == 0.0 {
        return select(t, vec2<f32>(0.0, 0.0), abs(o) > h);
    }
    let a = (-h - o) / d;
    let b = (h - o) / d;
    return vec2<f32>(max(t.x, min(a, b)), min(t.y, max(a, b)));
}

// Entry and exit depth (x, y); a miss has y <= x: the slab method, one slab per axis.
fn ray_box(o: vec3<f32>, d: vec3<f32>, h: vec3<f32>) -> vec2<f32> {
    var t = vec2<f32>(0.0, FAR);
    t = slab(o.x, d.x, h.x, t);
    t = slab(o.y, d.y, h.y, t);
    t = slab(o.z, d.z, h.z, t);
    return t;
}

fn ray_sphere(o: vec3<f32>, d: vec3<f32>, radius: f32) -> vec2<f32> {
    let a = dot(d, d);
    if a == 0.0 {
        return vec2<f32>(0.0, 0.0);
    }
    let b = dot(o, d);
    let c = dot(o, o) - radius * radius;
    let discriminant = b * b - a * c;
    if discriminant <= 0.0 {
        return vec2<f32>(0.0, 0.0);
    }
    let s = sqrt(discriminant);
    let q = -(b + select(-s, s, b >= 0.0));
    var r = vec2<f32>(0.0, 0.0);
    if q != 0.0 {
        r = vec2<f32>(q / a, c / q);
    }
    return vec2<f32>(max(min(r.x, r.y), 0.0), max(r.x, r.y));
}

fn intersect(object: Object, o: vec3<f32>, d: vec3<f32>) -> vec2<f32> {
    let lo = transform_point(object, o);
    let ld = transform_vector(object, d);
    if object.shape.w == SHAPE_BOX {
        return ray_box(lo, ld, object.shape.xyz);
    }
    return ray_sphere(lo, ld, object.shape.x);
}

// Whether the object's grid leaves out an object-frame point: its cell is empty
// (`PackedObject::skips`).
fn skips(object: Object, p: vec3<f32>) -> bool {
    let dims = object.grid.xyz;
    if dims.x == 0u {
        return false;
    }
    let half = object.shape.xyz;
    let cell = 2.0 * half / vec3<f32>(dims);
    let q = min(vec3<u32>(max((p + half) / cell, vec3<f32>(0.0))), dims - vec3<u32>(1u));
    let c = (q.z * dims.y + q.y) * dims.x + q.x;
    return (occupancy[object.grid.w + c / 32u] & (1u << (c % 32u))) == 0u;
}

fn contains(object: Object, p: vec3<f32>) -> bool {
    let lp = transform_point(object, p);
    if object.shape.w == SHAPE_BOX {
        return all(abs(lp) <= object.shape.xyz);
    }
    return dot(lp, lp) <= object.shape.x * object.shape.x;
}

// The current ray's intervals, sorted by entry depth, and the march's state in each.
var<private> iv_t0: array<f32, MAX_OBJECTS>;
var<private> iv_t1: array<f32, MAX_OBJECTS>;
var<private> iv_object: array<u32, MAX_OBJECTS>;
var<private> iv_count: array<u32, MAX_OBJECTS>;
var<private> iv_width: array<f32, MAX_OBJECTS>;
var<private> iv_next: array<u32, MAX_OBJECTS>;
var<private> iv_len: u32;

// Trace the ray and share its samples among the volumes it enters (`raymarch::share`).
fn trace(o: vec3<f32>, d: vec3<f32>, count: u32) {
    iv_len = 0u;
    for (var v = 0u; v < view.size.z; v++) {
        let t = intersect(objects[v], o, d);
        if t.y > t.x {
            // Insertion sort. The test of `i` is its own statement so that `iv_t0[i - 1]` is
            // never read at i = 0.
            var i = iv_len;
            loop {
                if i == 0u {
                    break;
                }
                if iv_t0[i - 1u] <= t.x {
                    break;
                }
                iv_t0[i] = iv_t0[i - 1u];
                iv_t1[i] = iv_t1[i - 1u];
                iv_object[i] = iv_object[i - 1u];
                i--;
            }
            iv_t0[i] = t.x;
            iv_t1[i] = t.y;
            iv_object[i] = v;
            iv_len++;
        }
    }
    for (var r = 0u; r < iv_len; r++) {
        var share = count / iv_len;
        if r < count % iv_len {
            share++;
        }
        iv_count[r] = share;
        iv_width[r] = (iv_t1[r] - iv_t0[r]) / f32(max(share, 1u));
        iv_next[r] = 0u;
    }
}

struct Sample {
    t: f32,
    delta: f32,
    object: u32,
}

// The nearest sample not yet visited; ties go to the earlier interval.
fn next_sample() -> Sample {
    var best = 0u;
    var best_t = FAR;
    var found = false;
    for (var r = 0u; r < iv_len; r++) {
        if iv_next[r] < iv_count[r] {
            let t = clamp(iv_t0[r] + (f32(iv_next[r]) + 0.5) * iv_width[r], iv_t0[r], iv_t1[r]);
            if !found || t < best_t {
                best = r;
                best_t = t;
                found = true;
            }
        }
    }
    iv_next[best]++;
    return Sample(best_t, iv_width[best], iv_object[best]);
}

// (sin πx, cos πx) with exact range reduction, as the CPU kernel's `sin_cos_pi`.
fn sin_cos_pi(x: f32) -> vec2<f32> {
    let n = round(x);
    let a = PI * (x - n);
    // Odd multiples flip both signs.
    return vec2<f32>(sin(a), cos(a)) * select(1.0, -1.0, (i32(n) & 1) != 0);
}

fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}

// Each invocation decodes SAMPLES (8) consecutive samples at once, their activations as two
// vec4 halves (samples 0–3 and 4–7): every weight read serves eight samples. Every
// invocation reads the same weight at the same time, which a GPU serves as one broadcast
// load; on lavapipe, whose SIMD lanes are invocations, a load costs far more than the
// arithmetic it feeds, so weights read once per sample (the pass before) bounded the decode.
// W[i·n + j] for input i, output j; layer widths are multiples of 8. Each layer's loop is
// written out rather than one function over a single activation array (as fast, but 434 s
// of lavapipe's compiler against 65 s) or over four same-sized arrays (22 % slower, ~100 s).
const SAMPLES: u32 = 8u;
const FEATURES: u32 = POSITION_FEATURES + DIRECTION_FEATURES;

// The decoder's working arrays, one set per invocation, halves at 2k and 2k + 1: the
// position encoding from 0, the direction encoding after it; the backbone's layers; the
// colour head's hidden layer.
var<private> features: array<vec4<f32>, 2u * FEATURES>;
var<private> h1: array<vec4<f32>, 2u * HIDDEN>;
var<private> hidden: array<vec4<f32>, 2u * HIDDEN>;
var<private> c1: array<vec4<f32>, 2u * COLOR_HIDDEN>;

// Encoding feature `f` of `v` (`f` < 3 + 6·frequencies): raw xyz, then sin and cos of
// 2^l π x per axis and frequency, as the CPU kernel's encoding.
fn feature(v: vec3<f32>, f: u32, frequencies: u32) -> f32 {
    if f < 3u {
        return v[f];
    }
    let k = (f - 3u) % (3u * frequencies);
    let sc = sin_cos_pi(v[k / frequencies] * f32(1u << (k % frequencies)));
    return select(sc.y, sc.x, f - 3u < 3u * frequencies);
}

// The encodings of eight points (or directions) into features `at..at + 3 + 6·frequencies`.
fn encode(v: array<vec3<f32>, 8>, frequencies: u32, at: u32) {
    for (var f = 0u; f < 3u + 6u * frequencies; f++) {
        for (var h = 0u; h < 2u; h++) {
            features[2u * (at + f) + h] = vec4<f32>(
                feature(v[4u * h], f, frequencies), feature(v[4u * h + 1u], f, frequencies),
                feature(v[4u * h + 2u], f, frequencies), feature(v[4u * h + 3u], f, frequencies));
        }
    }
}

// The backbone at eight object-frame points of objects `object`, into `hidden`: layer 1 from
// each object's latent share (`layer1`) plus the position rows, then layer 2, ReLU after both.
fn backbone(object: array<u32, 8>, p: array<vec3<f32>, 8>) {
    encode(p, POSITION_FREQUENCIES, 0u);
    for (var j = 0u; j < HIDDEN; j += 2u) {
        var a0 = latent_share(object, 0u, j);
        var b0 = latent_share(object, 4u, j);
        var a1 = latent_share(object, 0u, j + 1u);
        var b1 = latent_share(object, 4u, j + 1u);
        for (var i = 0u; i < POSITION_FEATURES; i++) {
            let x = features[2u * i];
            let y = features[2u * i + 1u];
            let r = W1_POSITION + i * HIDDEN + j;
            let w0 = weights[r];
            let w1 = weights[r + 1u];
            a0 += w0 * x;
            b0 += w0 * y;
            a1 += w1 * x;
            b1 += w1 * y;
        }
        h1[2u * j] = max(a0, vec4<f32>(0.0));
        h1[2u * j + 1u] = max(b0, vec4<f32>(0.0));
        h1[2u * j + 2u] = max(a1, vec4<f32>(0.0));
        h1[2u * j + 3u] = max(b1, vec4<f32>(0.0));
    }
    for (var j = 0u; j < HIDDEN; j += 2u) {
        var a0 = vec4<f32>(weights[B2 + j]);
        var b0 = a0;
        var a1 = vec4<f32>(weights[B2 + j + 1u]);
        var b1 = a1;
        for (var i = 0u; i < HIDDEN; i++) {
            let x = h1[2u * i];
            let y = h1[2u * i + 1u];
            let r = W2 + i * HIDDEN + j;
            let w0 = weights[r];
            let w1 = weights[r + 1u];
            a0 += w0 * x;
            b0 += w0 * y;
            a1 += w1 * x;
            b1 += w1 * y;
        }
        hidden[2u * j] = max(a0, vec4<f32>(0.0));
        hidden[2u * j + 1u] = max(b0, vec4<f32>(0.0));
        hidden[2u * j + 2u] = max(a1, vec4<f32>(0.0));
        hidden[2u * j + 3u] = max(b1, vec4<f32>(0.0));
    }
}

// Output `j` of layer 1's latent share for samples `start..start + 4`.
fn latent_share(object: array<u32, 8>, start: u32, j: u32) -> vec4<f32> {
    return vec4<f32>(
        layer1[object[start] * HIDDEN + j], layer1[object[start + 1u] * HIDDEN + j],
        layer1[object[start + 2u] * HIDDEN + j], layer1[object[start + 3u] * HIDDEN + j]);
}

fn softplus4(x: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(softplus(x.x), softplus(x.y), softplus(x.z), softplus(x.w));
}

fn sigmoid4(x: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(1.0) / (vec4<f32>(1.0) + exp(-x));
}

// σ of the eight samples from `hidden`, as two halves.
fn density_head() -> array<vec4<f32>, 2> {
    var a = vec4<f32>(weights[B_DENSITY]);
    var b = a;
    for (var j = 0u; j < HIDDEN; j++) {
        let w = weights[W_DENSITY + j];
        a += w * hidden[2u * j];
        b += w * hidden[2u * j + 1u];
    }
    return array<vec4<f32>, 2>(softplus4(a), softplus4(b));
}

// Ψ's colour at the features in `hidden`, seen along object-frame directions `d`: red, green
// and blue of samples 0–3, then of samples 4–7.
fn color_head(d: array<vec3<f32>, 8>) -> array<vec4<f32>, 6> {
    encode(d, DIRECTION_FREQUENCIES, POSITION_FEATURES);
    for (var j = 0u; j < COLOR_HIDDEN; j += 2u) {
        var a0 = vec4<f32>(weights[BC1 + j]);
        var b0 = a0;
        var a1 = vec4<f32>(weights[BC1 + j + 1u]);
        var b1 = a1;
        for (var i = 0u; i < HIDDEN; i++) {
            let x = hidden[2u * i];
            let y = hidden[2u * i + 1u];
            let r = WC1_HIDDEN + i * COLOR_HIDDEN + j;
            let w0 = weights[r];
            let w1 = weights[r + 1u];
            a0 += w0 * x;
            b0 += w0 * y;
            a1 += w1 * x;
            b1 += w1 * y;
        }
        for (var i = 0u; i < DIRECTION_FEATURES; i++) {
            let x = features[2u * (POSITION_FEATURES + i)];
            let y = features[2u * (POSITION_FEATURES + i) + 1u];
            let r = WC1_DIRECTION + i * COLOR_HIDDEN + j;
            let w0 = weights[r];
            let w1 = weights[r + 1u];
            a0 += w0 * x;
            b0 += w0 * y;
            a1 += w1 * x;
            b1 += w1 * y;
        }
        c1[2u * j] = max(a0, vec4<f32>(0.0));
        c1[2u * j + 1u] = max(b0, vec4<f32>(0.0));
        c1[2u * j + 2u] = max(a1, vec4<f32>(0.0));
        c1[2u * j + 3u] = max(b1, vec4<f32>(0.0));
    }
    var out: array<vec4<f32>, 6>;
    for (var c = 0u; c < 3u; c++) {
        var a = vec4<f32>(weights[BC2 + c]);
        var b = a;
        for (var i = 0u; i < COLOR_HIDDEN; i++) {
            let w = weights[WC2 + i * 3u + c];
            a += w * c1[2u * i];
            b += w * c1[2u * i + 1u];
        }
        out[c] = sigmoid4(a);
        out[3u + c] = sigmoid4(b);
    }
    return out;
}

fn lit(lambert: f32, transmittance: f32) -> f32 {
    let ambient = view.light.w;
    return ambient + (1.0 - ambient) * lambert * transmittance;
}

// The world ray through the centre of pixel `pixel` (origin, unit direction).
fn pixel_ray(pixel: vec2<u32>) -> array<vec3<f32>, 2> {
    let k = view.intrinsics;
    let local = vec3<f32>((f32(pixel.x) + 0.5 - k.z) / k.x, -(f32(pixel.y) + 0.5 - k.w) / k.y, -1.0);
    let o = vec3<f32>(view.camera0.w, view.camera1.w, view.camera2.w);
    let d = normalize(view.camera0.xyz * local.x + view.camera1.xyz * local.y + view.camera2.xyz * local.z);
    return array<vec3<f32>, 2>(o, d);
}

// Stage 1, per pixel: trace the ray and lay out its samples in depth order,
// `samples[pixel·S + j] = (t, δ, object, 1)`, the last 0 where the sample's cell is empty;
// (0, 0, 0, 0) where the ray hits nothing. The ray's march starts.
@compute @workgroup_size(8, 8, 1)
fn march_rays(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let ray = pixel_ray(id.xy);
    let count = view.size.w;
    let pixel = id.y * view.size.x + id.x;
    let base = pixel * count;
    trace(ray[0], ray[1], count);
    for (var j = 0u; j < count; j++) {
        var value = vec4<f32>(0.0);
        if iv_len > 0u {
            let s = next_sample();
            let o = objects[s.object];
            let kept = !skips(o, transform_point(o, ray[0] + s.t * ray[1]));
            value = vec4<f32>(s.t, s.delta, f32(s.object), select(0.0, 1.0, kept));
        }
        samples[base + j] = value;
    }
    marches[2u * pixel] = vec4<f32>(0.0, 0.0, 0.0, 1.0);
    marches[2u * pixel + 1u] = vec4<f32>(0.0, 0.0, select(0.0, 1.0, iv_len > 0u), 0.0);
}

// Stage 2, a round: one invocation per SAMPLES consecutive samples of a marching ray's next
// ROUND: Ψ at each, `radiance[i] = (rgb, σ)`.
@compute @workgroup_size(64, 1, 1)
fn decode_samples(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let invocation = id.x + id.y * groups.x * 64u;
    let pixel = invocation / (ROUND / SAMPLES);
    if pixel >= view.size.x * view.size.y || marches[2u * pixel + 1u].z == 0.0 {
        return;
    }
    let count = view.size.w;
    let start = u32(marches[2u * pixel + 1u].y) + (invocation % (ROUND / SAMPLES)) * SAMPLES;
    if start >= count {
        return;
    }
    let first = pixel * count + start;
    let total = first + min(SAMPLES, count - start);
    var object: array<u32, 8>;
    var p: array<vec3<f32>, 8>;
    var d: array<vec3<f32>, 8>;
    var decoded: array<bool, 8>;
    var any_decoded = false;
    for (var q = 0u; q < SAMPLES; q++) {
        let i = first + q;
        if i < total && samples[i].w != 0.0 {
            let s = samples[i];
            let pixel_index = i / count;
            let ray = pixel_ray(vec2<u32>(pixel_index % view.size.x, pixel_index / view.size.x));
            object[q] = u32(s.z);
            let o = objects[object[q]];
            p[q] = transform_point(o, ray[0] + s.x * ray[1]);
            d[q] = transform_vector(o, ray[1]);
            decoded[q] = true;
            any_decoded = true;
        }
    }
    var rgb: array<vec4<f32>, 6>;
    var sigma: array<vec4<f32>, 2>;
    if any_decoded {
        backbone(object, p);
        sigma = density_head();
        rgb = color_head(d);
    }
    for (var q = 0u; q < SAMPLES; q++) {
        if first + q < total {
            let h = q / 4u;
            let c = q % 4u;
            let value = vec4<f32>(rgb[3u * h][c], rgb[3u * h + 1u][c], rgb[3u * h + 2u][c], sigma[h][c]);
            radiance[first + q] = select(vec4<f32>(0.0), value, decoded[q]);
        }
    }
}

// Stage 3, a round, per pixel: the volume rendering integral over the round's decoded samples
// (no decoder calls in this loop), stopping where the transmittance falls below the threshold;
// the image so far over the view's background (the last round's is the frame).
@compute @workgroup_size(8, 8, 1)
fn integrate(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let count = view.size.w;
    let pixel = id.y * view.size.x + id.x;
    let base = pixel * count;
    let so_far = marches[2u * pixel];
    var state = marches[2u * pixel + 1u];
    var transmittance = so_far.w;
    var color = so_far.xyz;
    var depth = state.x;
    if state.z != 0.0 {
        let start = u32(state.y);
        let end = min(start + ROUND, count);
        for (var j = start; j < end; j++) {
            let s = samples[base + j];
            if s.w == 0.0 {
                continue;
            }
            let r = radiance[base + j];
            let alpha = 1.0 - exp(-r.w * s.y);
            let w = transmittance * alpha;
            color += w * r.xyz;
            depth += w * s.x;
            transmittance *= 1.0 - alpha;
            if transmittance < view.march.x {
                state.z = 0.0;
                break;
            }
        }
        state = vec4<f32>(depth, f32(end), select(0.0, state.z, end < count), 0.0);
        marches[2u * pixel] = vec4<f32>(color, transmittance);
        marches[2u * pixel + 1u] = state;
    }
    let opacity = 1.0 - transmittance;
    let rgb = color + transmittance * view.background.xyz;
    let expected = select(0.0, depth / opacity, opacity > 0.0);
    textureStore(color_out, vec2<i32>(id.xy), vec4<f32>(rgb, opacity));
    textureStore(depth_out, vec2<i32>(id.xy), vec4<f32>(expected, 0.0, 0.0, 0.0));
    pixels[pixel] = vec4<f32>(rgb, opacity);
    pixels[view.size.x * view.size.y + pixel] = vec4<f32>(expected, 0.0, 0.0, 0.0);
}

// The shadow stages (views with shadows only), as `render::shadow`: from each pixel's expected
// surface point (opacity ≥ ½), and from where its ray meets the table, one shadow ray toward
// the light. Their samples follow the primary ones: 2·S per pixel after W·H·S, the surface
// ray's first (leaving out samples in the volumes the surface lies in), then the table's.
fn shadow_base(pixel: u32) -> u32 {
    let count = view.size.w;
    return view.size.x * view.size.y * count + pixel * 2u * count;
}

// Where pixel's ray meets the table, if the table is drawn and the ray goes down to it.
fn table_hit(o: vec3<f32>, d: vec3<f32>) -> f32 {
    let t = (view.ground.x - o.z) / d.z;
    return select(-1.0, t, view.flags.x == 1u && d.z < 0.0 && t > 0.0);
}

fn march_shadow_ray(point: vec3<f32>, skip_own: bool, base: u32) {
    let l = view.light.xyz;
    let count = view.size.w;
    trace(point + l * SHADOW_BIAS, l, count);
    for (var j = 0u; j < count; j++) {
        var value = vec4<f32>(0.0);
        if iv_len > 0u {
            let s = next_sample();
            let own = skip_own && contains(objects[s.object], point);
            value = vec4<f32>(s.t, s.delta, f32(s.object), select(1.0, 0.0, own));
        }
        samples[base + j] = value;
    }
}

// Stage 4, per pixel: lay out both shadow rays' samples (empty where a ray is not cast).
@compute @workgroup_size(8, 8, 1)
fn march_shadows(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let pixel = id.y * view.size.x + id.x;
    let base = shadow_base(pixel);
    let count = view.size.w;
    let ray = pixel_ray(id.xy);
    let c = pixels[pixel];
    if c.w >= DEPTH_MIN_OPACITY {
        let depth = pixels[view.size.x * view.size.y + pixel].x;
        march_shadow_ray(ray[0] + ray[1] * depth, true, base);
    } else {
        for (var j = 0u; j < count; j++) {
            samples[base + j] = vec4<f32>(0.0);
        }
    }
    let t = table_hit(ray[0], ray[1]);
    if t > 0.0 {
        march_shadow_ray(ray[0] + ray[1] * t, false, base + count);
    } else {
        for (var j = 0u; j < count; j++) {
            samples[base + count + j] = vec4<f32>(0.0);
        }
    }
}

// Stage 5, one invocation per SAMPLES consecutive shadow samples: σ only. A sample's
// position is rebuilt from its pixel's shadow ray (surface or table).
@compute @workgroup_size(64, 1, 1)
fn decode_shadow_samples(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = (id.x + id.y * groups.x * 64u) * SAMPLES;
    let count = view.size.w;
    let pixel_count = view.size.x * view.size.y;
    let total = pixel_count * 2u * count;
    let l = view.light.xyz;
    var object: array<u32, 8>;
    var p: array<vec3<f32>, 8>;
    var decoded: array<bool, 8>;
    var any_decoded = false;
    for (var q = 0u; q < SAMPLES; q++) {
        let k = first + q;
        if k < total && samples[pixel_count * count + k].w != 0.0 {
            let s = samples[pixel_count * count + k];
            let pixel = k / (2u * count);
            let ray = pixel_ray(vec2<u32>(pixel % view.size.x, pixel / view.size.x));
            var along = pixels[pixel_count + pixel].x;
            if (k / count) % 2u == 1u {
                along = table_hit(ray[0], ray[1]);
            }
            let start = ray[0] + ray[1] * along + l * SHADOW_BIAS;
            object[q] = u32(s.z);
            p[q] = transform_point(objects[object[q]], start + s.x * l);
            decoded[q] = true;
            any_decoded = true;
        }
    }
    var sigma: array<vec4<f32>, 2>;
    if any_decoded {
        backbone(object, p);
        sigma = density_head();
    }
    for (var q = 0u; q < SAMPLES; q++) {
        if first + q < total {
            let value = select(0.0, sigma[q / 4u][q % 4u], decoded[q]);
            radiance[pixel_count * count + first + q] = vec4<f32>(0.0, 0.0, 0.0, value);
        }
    }
}

fn optical_depth(base: u32) -> f32 {
    var sum = 0.0;
    for (var j = 0u; j < view.size.w; j++) {
        sum += radiance[base + j].w * samples[base + j].y * samples[base + j].w;
    }
    return sum;
}

// Stage 6, per pixel: dim what the shadow rays' transmittance holds back, draw the table.
@compute @workgroup_size(8, 8, 1)
fn shade(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let pixel = id.y * view.size.x + id.x;
    let base = shadow_base(pixel);
    let c = pixels[pixel];
    let background = view.background.xyz;
    var rgb = c.xyz;
    if c.w >= DEPTH_MIN_OPACITY {
        let s = lit(1.0, exp(-optical_depth(base)));
        let behind = (1.0 - c.w) * background;
        rgb = (rgb - behind) * s + behind;
    }
    let ray = pixel_ray(id.xy);
    if table_hit(ray[0], ray[1]) > 0.0 {
        let s = lit(max(view.light.z, 0.0), exp(-optical_depth(base + view.size.w)));
        rgb += (1.0 - c.w) * (view.ground.yzw * s - background);
    }
    textureStore(color_out, vec2<i32>(id.xy), vec4<f32>(rgb, c.w));
}
