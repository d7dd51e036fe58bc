//! The GPU shader's per-pixel algorithm in plain Rust, line for line, reading the packed
//! arrays as the shader does. Tests hold it equal to the CPU renderer, and the plugin's GPU
//! tests hold the shader equal to the CPU renderer, so a disagreement points at one side.
//!
//! Per pixel, with no sample buffers: the ray's intervals through every volume, sorted by entry
//! depth; each volume's share of the samples (as [`crate::raymarch`] shares them); then a
//! merge of the volumes' evenly spaced samples in depth order, each decoded and integrated as
//! it comes.

use glam::Vec3;

use super::{DecoderOffsets, MAX_OBJECTS, PackedDecoder, PackedObject, PackedScene, SHAPE_BOX};
use crate::field::cpu::math::{sigmoid, sin_cos_pi, softplus};
use crate::raymarch::share;
use crate::raytrace::{ray_box, ray_sphere};
use crate::render::image::DEPTH_MIN_OPACITY;
use crate::render::integrate::{RayAccumulator, RayColor};
use crate::render::shadow::{SHADOW_BIAS, lit};

/// The world ray through the centre of pixel (x, y).
pub fn pixel_ray(scene: &PackedScene, x: u32, y: u32) -> (Vec3, Vec3) {
    let v = &scene.view;
    let k = v.intrinsics;
    let local = Vec3::new(
        (x as f32 + 0.5 - k.z) / k.x,
        -(y as f32 + 0.5 - k.w) / k.y,
        -1.0,
    );
    let [c0, c1, c2] = v.camera;
    let d = c0.truncate() * local.x + c1.truncate() * local.y + c2.truncate() * local.z;
    (Vec3::new(c0.w, c1.w, c2.w), d.normalize())
}

fn intersect(object: &PackedObject, o: Vec3, d: Vec3) -> Option<(f32, f32)> {
    let (o, d) = (object.transform_point(o), object.transform_vector(d));
    if object.shape.w == SHAPE_BOX {
        ray_box(o, d, object.shape.truncate())
    } else {
        ray_sphere(o, d, object.shape.x)
    }
}

fn contains(object: &PackedObject, p: Vec3) -> bool {
    let p = object.transform_point(p);
    if object.shape.w == SHAPE_BOX {
        p.abs().cmple(object.shape.truncate()).all()
    } else {
        p.length_squared() <= object.shape.x * object.shape.x
    }
}

/// One interval a ray spends in a volume.
#[derive(Clone, Copy, Debug)]
struct Interval {
    t0: f32,
    t1: f32,
    object: usize,
}

/// Intervals sorted by entry depth, ties by object index (insertion sort, as the shader).
fn intervals(scene: &PackedScene, o: Vec3, d: Vec3) -> Vec<Interval> {
    let mut out: Vec<Interval> = Vec::with_capacity(MAX_OBJECTS);
    for (object, packed) in scene.objects.iter().enumerate() {
        if let Some((t0, t1)) = intersect(packed, o, d) {
            let mut i = out.len();
            out.push(Interval { t0, t1, object });
            while i > 0 && out[i - 1].t0 > t0 {
                out.swap(i - 1, i);
                i -= 1;
            }
        }
    }
    out
}

/// One sample: depth, stratum width and object.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Depth along the ray, metres.
    pub t: f32,
    /// Width of the sample's stratum, metres.
    pub delta: f32,
    /// Index of the object the sample belongs to.
    pub object: usize,
}

/// Visit the ray's samples in depth order (ties: the earlier interval first, as the CPU's
/// stable sort orders them).
fn march(intervals: &[Interval], samples_per_ray: usize, mut visit: impl FnMut(Sample)) {
    let k = intervals.len();
    if k == 0 {
        return;
    }
    let counts: Vec<usize> = (0..k).map(|r| share(samples_per_ray, k, r)).collect();
    let widths: Vec<f32> = (0..k)
        .map(|r| (intervals[r].t1 - intervals[r].t0) / counts[r].max(1) as f32)
        .collect();
    let mut next = vec![0usize; k];
    let depth = |r: usize, i: usize| {
        let iv = intervals[r];
        (iv.t0 + (i as f32 + 0.5) * widths[r]).clamp(iv.t0, iv.t1)
    };
    for _ in 0..samples_per_ray {
        let mut best = usize::MAX;
        let mut best_t = f32::INFINITY;
        for r in 0..k {
            if next[r] < counts[r] {
                let t = depth(r, next[r]);
                if best == usize::MAX || t < best_t {
                    best = r;
                    best_t = t;
                }
            }
        }
        visit(Sample {
            t: best_t,
            delta: widths[best],
            object: intervals[best].object,
        });
        next[best] += 1;
    }
}

/// Sinusoidal encoding of a 3-vector into `out` (raw xyz, then sines, then cosines).
fn encode(x: Vec3, frequencies: usize, out: &mut [f32]) {
    out[..3].copy_from_slice(&x.to_array());
    for axis in 0..3 {
        for l in 0..frequencies {
            let (s, c) = sin_cos_pi(x[axis] * (1u32 << l) as f32);
            out[3 + axis * frequencies + l] = s;
            out[3 + 3 * frequencies + axis * frequencies + l] = c;
        }
    }
}

/// The backbone's output at an object-frame point.
fn backbone(decoder: &PackedDecoder, layer1: &[f32], p: Vec3) -> Vec<f32> {
    let c = &decoder.config;
    let (w, o) = (&decoder.weights, decoder.offsets());
    let h = c.hidden;
    let mut pe = vec![0.0; c.position_features()];
    encode(p, c.position_frequencies, &mut pe);
    let h1: Vec<f32> = (0..h)
        .map(|j| {
            let acc = layer1[j]
                + (0..pe.len())
                    .map(|i| pe[i] * w[o.w1_position + i * h + j])
                    .sum::<f32>();
            acc.max(0.0)
        })
        .collect();
    (0..h)
        .map(|j| {
            let acc = w[o.b2 + j] + (0..h).map(|i| h1[i] * w[o.w2 + i * h + j]).sum::<f32>();
            acc.max(0.0)
        })
        .collect()
}

fn density_of(decoder: &PackedDecoder, o: &DecoderOffsets, hidden: &[f32]) -> f32 {
    let w = &decoder.weights;
    let acc = w[o.b_density]
        + (0..hidden.len())
            .map(|i| hidden[i] * w[o.w_density + i])
            .sum::<f32>();
    softplus(acc)
}

/// Ψ at an object-frame point and direction: (σ, rgb).
pub fn radiance(decoder: &PackedDecoder, layer1: &[f32], p: Vec3, d: Vec3) -> (f32, [f32; 3]) {
    let c = &decoder.config;
    let (w, o) = (&decoder.weights, decoder.offsets());
    let hidden = backbone(decoder, layer1, p);
    let sigma = density_of(decoder, &o, &hidden);
    let mut de = vec![0.0; c.direction_features()];
    encode(d, c.direction_frequencies, &mut de);
    let cc = c.color_hidden;
    let c1: Vec<f32> = (0..cc)
        .map(|j| {
            let acc = w[o.bc1 + j]
                + (0..hidden.len())
                    .map(|i| hidden[i] * w[o.wc1_hidden + i * cc + j])
                    .sum::<f32>()
                + (0..de.len())
                    .map(|i| de[i] * w[o.wc1_direction + i * cc + j])
                    .sum::<f32>();
            acc.max(0.0)
        })
        .collect();
    let rgb = std::array::from_fn(|k| {
        sigmoid(w[o.bc2 + k] + (0..cc).map(|i| c1[i] * w[o.wc2 + i * 3 + k]).sum::<f32>())
    });
    (sigma, rgb)
}

/// Ψ's density alone.
pub fn density(decoder: &PackedDecoder, layer1: &[f32], p: Vec3) -> f32 {
    density_of(decoder, &decoder.offsets(), &backbone(decoder, layer1, p))
}

fn layer1<'a>(scene: &'a PackedScene, decoder: &PackedDecoder, object: usize) -> &'a [f32] {
    let h = decoder.config.hidden;
    &scene.layer1[object * h..(object + 1) * h]
}

/// Colour, expected depth and opacity of one world ray through the scene's fields, over the
/// view's background. A sample in an empty cell of its object's grid is left out, and so is the
/// rest of the ray once its transmittance is below the view's termination threshold.
pub fn render_ray(scene: &PackedScene, decoder: &PackedDecoder, o: Vec3, d: Vec3) -> RayColor {
    let background = scene.view.background.truncate().to_array();
    let spr = scene.view.size[3] as usize;
    let termination = scene.view.march.x;
    // As the shader's stages: lay out the samples, decode those in occupied cells, integrate.
    let mut ray = RayAccumulator::default();
    march(&intervals(scene, o, d), spr, |s| {
        let object = &scene.objects[s.object];
        let p = object.transform_point(o + s.t * d);
        if ray.transmittance() < termination || object.skips(&scene.occupancy, p) {
            return;
        }
        let dir = object.transform_vector(d);
        let (density, c) = radiance(decoder, layer1(scene, decoder, s.object), p, dir);
        ray.add(s.t, s.delta, density, c);
    });
    ray.finish(background)
}

/// Transmittance from `point` toward the light through every volume, leaving out the volumes
/// the point lies in when `skip_own` is set (a surface is not shadowed by its own field).
pub fn transmittance_to_light(
    scene: &PackedScene,
    decoder: &PackedDecoder,
    point: Vec3,
    skip_own: bool,
) -> f32 {
    let to_light = scene.view.light.truncate();
    let o = point + to_light * SHADOW_BIAS;
    let mut optical_depth = 0.0f32;
    march(
        &intervals(scene, o, to_light),
        scene.view.size[3] as usize,
        |s| {
            let object = &scene.objects[s.object];
            if skip_own && contains(object, point) {
                return;
            }
            let p = object.transform_point(o + s.t * to_light);
            optical_depth += density(decoder, layer1(scene, decoder, s.object), p) * s.delta;
        },
    );
    (-optical_depth).exp()
}

/// One pixel as the shader renders it, shadows and table included where the view asks.
pub fn render_pixel(scene: &PackedScene, decoder: &PackedDecoder, x: u32, y: u32) -> RayColor {
    let (o, d) = pixel_ray(scene, x, y);
    let mut c = render_ray(scene, decoder, o, d);
    let v = &scene.view;
    if v.background.w == 0.0 {
        return c;
    }
    let background = v.background.truncate();
    let ambient = v.light.w;
    if c.opacity >= DEPTH_MIN_OPACITY {
        let light = transmittance_to_light(scene, decoder, o + d * c.depth, true);
        let s = lit(ambient, 1.0, light);
        for (ch, bg) in c.rgb.iter_mut().zip(background.to_array()) {
            let behind = (1.0 - c.opacity) * bg;
            *ch = (*ch - behind) * s + behind;
        }
    }
    let height = v.ground.x;
    let t = (height - o.z) / d.z;
    if v.flags[0] == 1 && d.z < 0.0 && t > 0.0 {
        let light = transmittance_to_light(scene, decoder, o + d * t, false);
        let s = lit(ambient, v.light.z.max(0.0), light);
        let table = [v.ground.y, v.ground.z, v.ground.w];
        for k in 0..3 {
            c.rgb[k] += (1.0 - c.opacity) * (table[k] * s - background[k]);
        }
    }
    c
}

/// A whole image, row-major.
pub fn render_image(scene: &PackedScene, decoder: &PackedDecoder) -> Vec<RayColor> {
    let [w, h, ..] = scene.view.size;
    (0..w * h)
        .map(|i| render_pixel(scene, decoder, i % w, i / w))
        .collect()
}
