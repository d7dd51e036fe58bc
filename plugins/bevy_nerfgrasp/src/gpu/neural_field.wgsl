// Compositional neural-field raymarching on the GPU in stages, as nerfacc splits it (three; six
// with shadows, see the shadow stages below):
// `march_rays` (per pixel: trace every object's volume, share the ray's samples among the
// volumes it hits, merge their evenly spaced samples in depth order), `decode_samples` (one
// invocation per sample: Ψ) and `integrate` (per pixel: the volume rendering integral). The
// algorithm is `nerfgrasp::render::packed::reference` (whose tests hold it equal to the CPU
// renderer). Decoding once per invocation rather than in a per-pixel sample loop is also what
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

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// The decoder's working arrays, one set per invocation.
// The position encoding from 0, the direction encoding after it.
var<private> features: array<f32, POSITION_FEATURES + DIRECTION_FEATURES>;
var<private> h1: array<f32, HIDDEN>;
var<private> hidden: array<f32, HIDDEN>;
var<private> c1: array<f32, COLOR_HIDDEN>;

// Raw xyz, then sin and cos of 2^l π x per axis and frequency, into `features` from `at`.
fn encode(v: vec3<f32>, frequencies: u32, at: u32) {
    features[at] = v.x;
    features[at + 1u] = v.y;
    features[at + 2u] = v.z;
    for (var k = 0u; k < 3u * frequencies; k++) {
        let sc = sin_cos_pi(v[k / frequencies] * f32(1u << (k % frequencies)));
        features[at + 3u + k] = sc.x;
        features[at + 3u + 3u * frequencies + k] = sc.y;
    }
}

// The backbone at an object-frame point, into `hidden`: layer 1 from the object's latent
// share (`layer1`) plus the position rows, then layer 2, ReLU after both. Each product is one
// flat loop over (input, output) pairs: W[i·n + j] = W[k].
fn backbone(object: u32, p: vec3<f32>) {
    encode(p, POSITION_FREQUENCIES, 0u);
    for (var j = 0u; j < HIDDEN; j++) {
        h1[j] = layer1[object * HIDDEN + j];
    }
    for (var k = 0u; k < POSITION_FEATURES * HIDDEN; k++) {
        h1[k % HIDDEN] += features[k / HIDDEN] * weights[W1_POSITION + k];
    }
    for (var j = 0u; j < HIDDEN; j++) {
        hidden[j] = weights[B2 + j];
        h1[j] = max(h1[j], 0.0);
    }
    for (var k = 0u; k < HIDDEN * HIDDEN; k++) {
        hidden[k % HIDDEN] += h1[k / HIDDEN] * weights[W2 + k];
    }
    for (var j = 0u; j < HIDDEN; j++) {
        hidden[j] = max(hidden[j], 0.0);
    }
}

fn density_head() -> f32 {
    var acc = weights[B_DENSITY];
    for (var j = 0u; j < HIDDEN; j++) {
        acc += hidden[j] * weights[W_DENSITY + j];
    }
    return softplus(acc);
}

// Ψ's colour at the features in `hidden`, seen along object-frame direction `d`.
fn color_head(d: vec3<f32>) -> vec3<f32> {
    encode(d, DIRECTION_FREQUENCIES, POSITION_FEATURES);
    for (var j = 0u; j < COLOR_HIDDEN; j++) {
        c1[j] = weights[BC1 + j];
    }
    for (var k = 0u; k < HIDDEN * COLOR_HIDDEN; k++) {
        c1[k % COLOR_HIDDEN] += hidden[k / COLOR_HIDDEN] * weights[WC1_HIDDEN + k];
    }
    for (var k = 0u; k < DIRECTION_FEATURES * COLOR_HIDDEN; k++) {
        c1[k % COLOR_HIDDEN] += features[POSITION_FEATURES + k / COLOR_HIDDEN] * weights[WC1_DIRECTION + k];
    }
    var logit = vec3<f32>(weights[BC2], weights[BC2 + 1u], weights[BC2 + 2u]);
    for (var i = 0u; i < COLOR_HIDDEN; i++) {
        let row = WC2 + i * 3u;
        logit += max(c1[i], 0.0) * vec3<f32>(weights[row], weights[row + 1u], weights[row + 2u]);
    }
    return vec3<f32>(sigmoid(logit.x), sigmoid(logit.y), sigmoid(logit.z));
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
// `samples[pixel·S + j] = (t, δ, object, 1)`; (0, 0, 0, 0) where the ray hits nothing.
@compute @workgroup_size(8, 8, 1)
fn march_rays(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let ray = pixel_ray(id.xy);
    let count = view.size.w;
    let base = (id.y * view.size.x + id.x) * count;
    trace(ray[0], ray[1], count);
    for (var j = 0u; j < count; j++) {
        var value = vec4<f32>(0.0);
        if iv_len > 0u {
            let s = next_sample();
            value = vec4<f32>(s.t, s.delta, f32(s.object), 1.0);
        }
        samples[base + j] = value;
    }
}

// Stage 2, one invocation per sample: Ψ at the sample, `radiance[i] = (rgb, σ)`.
@compute @workgroup_size(64, 1, 1)
fn decode_samples(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = id.x + id.y * groups.x * 64u;
    let count = view.size.w;
    if i >= view.size.x * view.size.y * count {
        return;
    }
    let s = samples[i];
    if s.w == 0.0 {
        radiance[i] = vec4<f32>(0.0);
        return;
    }
    let pixel_index = i / count;
    let ray = pixel_ray(vec2<u32>(pixel_index % view.size.x, pixel_index / view.size.x));
    let object_index = u32(s.z);
    let object = objects[object_index];
    backbone(object_index, transform_point(object, ray[0] + s.x * ray[1]));
    let sigma = density_head();
    radiance[i] = vec4<f32>(color_head(transform_vector(object, ray[1])), sigma);
}

// Stage 3, per pixel: the volume rendering integral over the decoded samples (no decoder
// calls in this loop), over the view's background.
@compute @workgroup_size(8, 8, 1)
fn integrate(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= view.size.x || id.y >= view.size.y {
        return;
    }
    let count = view.size.w;
    let base = (id.y * view.size.x + id.x) * count;
    var transmittance = 1.0;
    var color = vec3<f32>(0.0);
    var depth = 0.0;
    for (var j = 0u; j < count; j++) {
        let s = samples[base + j];
        let r = radiance[base + j];
        let alpha = 1.0 - exp(-r.w * s.y);
        let w = transmittance * alpha;
        color += w * r.xyz;
        depth += w * s.x;
        transmittance *= 1.0 - alpha;
    }
    let opacity = 1.0 - transmittance;
    let rgb = color + transmittance * view.background.xyz;
    let expected = select(0.0, depth / opacity, opacity > 0.0);
    textureStore(color_out, vec2<i32>(id.xy), vec4<f32>(rgb, opacity));
    textureStore(depth_out, vec2<i32>(id.xy), vec4<f32>(expected, 0.0, 0.0, 0.0));
    let pixel = id.y * view.size.x + id.x;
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

// Stage 5, one invocation per shadow sample: σ only. A sample's position is rebuilt from its
// pixel's shadow ray (surface or table).
@compute @workgroup_size(64, 1, 1)
fn decode_shadow_samples(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let k = id.x + id.y * groups.x * 64u;
    let count = view.size.w;
    let pixel_count = view.size.x * view.size.y;
    if k >= pixel_count * 2u * count {
        return;
    }
    let i = pixel_count * count + k;
    let s = samples[i];
    if s.w == 0.0 {
        radiance[i] = vec4<f32>(0.0);
        return;
    }
    let pixel = k / (2u * count);
    let ray = pixel_ray(vec2<u32>(pixel % view.size.x, pixel / view.size.x));
    var along = pixels[pixel_count + pixel].x;
    if (k / count) % 2u == 1u {
        along = table_hit(ray[0], ray[1]);
    }
    let l = view.light.xyz;
    let start = ray[0] + ray[1] * along + l * SHADOW_BIAS;
    let object_index = u32(s.z);
    backbone(object_index, transform_point(objects[object_index], start + s.x * l));
    radiance[i] = vec4<f32>(0.0, 0.0, 0.0, density_head());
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
