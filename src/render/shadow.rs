//! Shadows between neural objects and on a table, as the paper's renderer raytraces the whole
//! scene: from each pixel's expected surface point one shadow ray goes toward the light, and
//! the transmittance of every neural volume it crosses dims the direct light there. A table
//! plane under the objects receives the same shadows.
//!
//! The decoder's colours already hold each object's own shading (the training images were lit
//! the same way), so a surface's shadow ray skips the volume it lies in: only other objects
//! shadow it.

use glam::Vec3;

use super::integrate::RayColor;
use crate::camera::Rays;
use crate::data::groundtruth::{Ground, Lighting};
use crate::field::{FieldQuery, RadianceField};
use crate::raymarch::Placement;
use crate::raytrace::PlacedVolume;
use crate::render::image::DEPTH_MIN_OPACITY;
use crate::render::place_samples;

/// What shadows are cast with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shadows {
    pub lighting: Lighting,
    /// A table under the objects, drawn where rays miss them, receiving their shadows.
    pub ground: Option<Ground>,
}

/// How far along the shadow ray it starts, metres: off the surface it leaves.
pub(crate) const SHADOW_BIAS: f32 = 1e-3;

/// Transmittance toward the light from each point, through `volumes` except, for point `i`,
/// the volumes `skip(i)` says it lies in.
pub fn transmittance_to_light(
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    points: &[Vec3],
    to_light: Vec3,
    skip: &dyn Fn(usize, usize) -> bool,
    samples_per_ray: usize,
) -> Vec<f32> {
    let mut out = vec![1.0; points.len()];
    if volumes.is_empty() || points.is_empty() {
        return out;
    }
    let rays = Rays {
        origins: points.iter().map(|&p| p + to_light * SHADOW_BIAS).collect(),
        directions: vec![to_light; points.len()],
    };
    let placed = place_samples(&rays, volumes, samples_per_ray, &mut Placement::Midpoint);
    let query = FieldQuery {
        volume: &placed.samples.volume,
        position: &placed.positions,
        direction: &placed.directions,
    };
    let mut sigma = vec![0.0; query.len()];
    field.density(&query, &mut sigma);
    for (k, &ray) in placed.rays.iter().enumerate() {
        let optical_depth: f32 = placed
            .samples
            .ray(k)
            .filter(|&i| !skip(ray, placed.samples.volume[i] as usize))
            .map(|i| sigma[i] * placed.samples.delta[i])
            .sum();
        out[ray] = (-optical_depth).exp();
    }
    out
}

/// Light reaching a surface, as the ground-truth renderer shades: ambient plus the direct
/// Lambert share that the transmittance lets by. Objects pass `lambert = 1`: their colours
/// hold their own shading already.
pub(crate) fn lit(ambient: f32, lambert: f32, transmittance: f32) -> f32 {
    ambient + (1.0 - ambient) * lambert * transmittance
}

/// Add shadows (and the table) to rendered rays. `colors` were composited over `background`.
pub fn shade(
    colors: &mut [RayColor],
    rays: &Rays,
    volumes: &[PlacedVolume],
    field: &dyn RadianceField,
    background: [f32; 3],
    shadows: &Shadows,
    samples_per_ray: usize,
) {
    let to_light = shadows.lighting.to_light.normalize();
    // Object surfaces: pixels opaque enough to have a depth.
    let surfaces: Vec<usize> = (0..colors.len())
        .filter(|&i| colors[i].opacity >= DEPTH_MIN_OPACITY)
        .collect();
    let points: Vec<Vec3> = surfaces
        .iter()
        .map(|&i| rays.origins[i] + rays.directions[i] * colors[i].depth)
        .collect();
    let inside = |point: usize, volume: usize| {
        let v = &volumes[volume];
        v.volume
            .contains(v.world_to_object.transform_point(points[point]))
    };
    let light = transmittance_to_light(volumes, field, &points, to_light, &inside, samples_per_ray);
    for (k, &i) in surfaces.iter().enumerate() {
        let c = &mut colors[i];
        let s = lit(shadows.lighting.ambient, 1.0, light[k]);
        // Dim the object's share of the pixel, not the background's.
        for (ch, bg) in c.rgb.iter_mut().zip(background) {
            let behind = (1.0 - c.opacity) * bg;
            *ch = (*ch - behind) * s + behind;
        }
    }
    let Some(ground) = shadows.ground else {
        return;
    };
    // The table where rays reach it, behind whatever the objects let through.
    let hits: Vec<(usize, Vec3)> = (0..colors.len())
        .filter_map(|i| {
            let (o, d) = (rays.origins[i], rays.directions[i]);
            let t = (ground.height - o.z) / d.z;
            (d.z < 0.0 && t > 0.0).then(|| (i, o + d * t))
        })
        .collect();
    let points: Vec<Vec3> = hits.iter().map(|&(_, p)| p).collect();
    let light = transmittance_to_light(
        volumes,
        field,
        &points,
        to_light,
        &|_, _| false,
        samples_per_ray,
    );
    for (k, &(i, _)) in hits.iter().enumerate() {
        let c = &mut colors[i];
        let s = lit(shadows.lighting.ambient, to_light.z.max(0.0), light[k]);
        for (ch, (bg, table)) in c.rgb.iter_mut().zip(background.iter().zip(ground.color)) {
            *ch += (1.0 - c.opacity) * (table * s - bg);
        }
    }
}
