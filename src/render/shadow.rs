//! Shadows between neural objects and on a table, as the paper's renderer raytraces the whole
//! scene: from each pixel's expected surface point one shadow ray goes toward the light, and
//! the transmittance of every neural volume it crosses dims the direct light there. A table
//! plane under the objects receives the same shadows, and so do solid boxes standing beside them
//! (see [`super::scenery`]).
//!
//! The decoder's colours already hold each object's own shading (the training images were lit
//! the same way), so a surface's shadow ray skips the volume it lies in: only other objects
//! shadow it.

use glam::Vec3;

use super::integrate::RayColor;
use super::scenery::{BoxHit, SolidBox, blocks_light, ray_boxes_intersect};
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
    /// The light: its direction and the ambient share.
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

/// What casts shadows: the neural volumes (through their field) and solid boxes.
pub struct ShadowCasters<'a> {
    /// The neural objects' volumes.
    pub volumes: &'a [PlacedVolume],
    /// The field bound to those objects.
    pub field: &'a dyn RadianceField,
    /// Opaque boxes (a bin's walls).
    pub scenery: &'a [SolidBox],
    /// Samples per shadow ray through the neural volumes.
    pub samples_per_ray: usize,
}

impl ShadowCasters<'_> {
    /// The share of the direct light that reaches each point: the transmittance through the
    /// neural volumes (but those `skip` names), or none where a box is in the way.
    fn light_reaching(
        &self,
        points: &[Vec3],
        to_light: Vec3,
        skip: &dyn Fn(usize, usize) -> bool,
    ) -> Vec<f32> {
        let through = transmittance_to_light(
            self.volumes,
            self.field,
            points,
            to_light,
            skip,
            self.samples_per_ray,
        );
        points
            .iter()
            .zip(through)
            .map(|(&p, t)| {
                let blocked = blocks_light(self.scenery, p + to_light * SHADOW_BIAS, to_light);
                if blocked { 0.0 } else { t }
            })
            .collect()
    }
}

/// Light the rendered rays as the photographs are lit: the objects shadowing one another, the
/// casters' boxes (a bin's walls) and the table, all shadowed by the casters. `colors` were
/// composited over `background`; their depth and opacity stay the neural objects'.
pub fn shade(
    colors: &mut [RayColor],
    rays: &Rays,
    background: [f32; 3],
    shadows: &Shadows,
    casters: &ShadowCasters,
) {
    shade_objects(colors, rays, background, shadows.lighting, casters);
    let boxes = ray_boxes_intersect(rays, casters.scenery);
    draw_boxes(colors, rays, &boxes, background, shadows.lighting, casters);
    if let Some(ground) = shadows.ground {
        draw_table(
            colors,
            rays,
            &boxes,
            background,
            ground,
            shadows.lighting,
            casters,
        );
    }
}

/// Dim each object surface's share of its pixel by the light reaching it past the others.
fn shade_objects(
    colors: &mut [RayColor],
    rays: &Rays,
    background: [f32; 3],
    lighting: Lighting,
    casters: &ShadowCasters,
) {
    // Object surfaces: pixels opaque enough to have a depth.
    let surfaces: Vec<usize> = (0..colors.len())
        .filter(|&i| colors[i].opacity >= DEPTH_MIN_OPACITY)
        .collect();
    let points: Vec<Vec3> = surfaces
        .iter()
        .map(|&i| rays.origins[i] + rays.directions[i] * colors[i].depth)
        .collect();
    let inside = |point: usize, volume: usize| {
        let v = &casters.volumes[volume];
        v.volume
            .contains(v.world_to_object.transform_point(points[point]))
    };
    let light = casters.light_reaching(&points, lighting.to_light.normalize(), &inside);
    for (k, &i) in surfaces.iter().enumerate() {
        let c = &mut colors[i];
        let s = lit(lighting.ambient, 1.0, light[k]);
        // Dim the object's share of the pixel, not the background's.
        for (ch, bg) in c.rgb.iter_mut().zip(background) {
            let behind = (1.0 - c.opacity) * bg;
            *ch = (*ch - behind) * s + behind;
        }
    }
}

/// Boxes where rays meet them: over the objects where nearer, else behind what the objects
/// let through.
fn draw_boxes(
    colors: &mut [RayColor],
    rays: &Rays,
    boxes: &[Option<BoxHit>],
    background: [f32; 3],
    lighting: Lighting,
    casters: &ShadowCasters,
) {
    let to_light = lighting.to_light.normalize();
    let hits: Vec<(usize, BoxHit)> = boxes
        .iter()
        .enumerate()
        .filter_map(|(i, hit)| hit.map(|h| (i, h)))
        .collect();
    let points: Vec<Vec3> = hits
        .iter()
        .map(|&(i, h)| rays.origins[i] + rays.directions[i] * h.t)
        .collect();
    let light = casters.light_reaching(&points, to_light, &|_, _| false);
    for (k, &(i, hit)) in hits.iter().enumerate() {
        let s = lit(
            lighting.ambient,
            hit.normal.dot(to_light).max(0.0),
            light[k],
        );
        let c = &mut colors[i];
        let in_front = c.opacity > 0.0 && c.depth < hit.t;
        let share = if in_front { 1.0 - c.opacity } else { 1.0 };
        for (ch, (bg, albedo)) in c.rgb.iter_mut().zip(background.iter().zip(hit.color)) {
            let own = if in_front { *ch - share * bg } else { 0.0 };
            *ch = own + share * albedo * s;
        }
    }
}

/// The table where rays reach it (before any box), behind what the objects let through.
fn draw_table(
    colors: &mut [RayColor],
    rays: &Rays,
    boxes: &[Option<BoxHit>],
    background: [f32; 3],
    ground: Ground,
    lighting: Lighting,
    casters: &ShadowCasters,
) {
    let to_light = lighting.to_light.normalize();
    let hits: Vec<(usize, Vec3)> = (0..colors.len())
        .filter(|&i| boxes[i].is_none())
        .filter_map(|i| {
            let (o, d) = (rays.origins[i], rays.directions[i]);
            let t = (ground.height - o.z) / d.z;
            (d.z < 0.0 && t > 0.0).then(|| (i, o + d * t))
        })
        .collect();
    let points: Vec<Vec3> = hits.iter().map(|&(_, p)| p).collect();
    let light = casters.light_reaching(&points, to_light, &|_, _| false);
    for (k, &(i, _)) in hits.iter().enumerate() {
        let c = &mut colors[i];
        let s = lit(lighting.ambient, to_light.z.max(0.0), light[k]);
        for (ch, (bg, table)) in c.rgb.iter_mut().zip(background.iter().zip(ground.color)) {
            *ch += (1.0 - c.opacity) * (table * s - bg);
        }
    }
}
