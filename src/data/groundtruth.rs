//! The ground-truth renderer: a CPU ray tracer over triangle meshes, parallel over image rows.
//! Lambert shading with ambient light and one directional light with hard shadows, several
//! samples per pixel for antialiasing; RGBA (alpha = coverage), metric depth along the ray and
//! per-object instance masks. An optional ground plane receives shadows too.

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::mesh::TriMesh;
use crate::mesh::bvh::Bvh;
use crate::pose::Pose;

/// A mesh placed in the world, with what ray casting needs precomputed.
#[derive(Clone, Debug)]
pub struct Instance {
    /// The mesh in its object frame, metres.
    pub mesh: Arc<TriMesh>,
    /// Bounding volume hierarchy over the mesh's triangles.
    pub bvh: Arc<Bvh>,
    /// The mesh's vertex normals, for shading.
    pub normals: Arc<Vec<Vec3>>,
    /// Object frame to world.
    pub pose: Pose,
}

impl Instance {
    /// The mesh at `pose`, with its hierarchy and normals built.
    pub fn new(mesh: Arc<TriMesh>, pose: Pose) -> Self {
        Instance {
            bvh: Arc::new(Bvh::new(&mesh)),
            normals: Arc::new(mesh.vertex_normals()),
            mesh,
            pose,
        }
    }

    /// The same mesh at another pose (shares the hierarchy).
    pub fn placed(&self, pose: Pose) -> Self {
        Instance {
            pose,
            ..self.clone()
        }
    }
}

/// A horizontal plane `z = height` that receives light and shadows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    /// Height of the plane, metres (world frame).
    pub height: f32,
    /// Colour of the plane, RGB in [0, 1].
    pub color: [f32; 3],
}

/// One directional light plus ambient.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lighting {
    /// Unit vector pointing towards the light, world frame.
    pub to_light: Vec3,
    /// Fraction of the albedo seen without direct light.
    pub ambient: f32,
}

impl Default for Lighting {
    /// Light from above, a little in front and to the side; a third ambient.
    fn default() -> Self {
        Lighting {
            to_light: Vec3::new(0.3, -0.4, 1.0).normalize(),
            ambient: 0.35,
        }
    }
}

/// What the ground-truth renderer draws.
#[derive(Clone, Debug, Default)]
pub struct GtScene {
    /// The meshes drawn.
    pub instances: Vec<Instance>,
    /// The ground plane (`None`: none).
    pub ground: Option<Ground>,
    /// The light.
    pub lighting: Lighting,
}

/// A rendered view.
#[derive(Clone, Debug, PartialEq)]
pub struct GtImage {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Colour of what was hit (not premultiplied) and coverage over the pixel's samples.
    pub rgba: Vec<[f32; 4]>,
    /// Distance along the pixel-centre ray to the first surface; 0 where it hits nothing.
    pub depth: Vec<f32>,
    /// Instance hit by the pixel-centre ray, plus one; 0 for nothing or the ground.
    pub instance: Vec<u16>,
}

impl GtImage {
    /// Colour and coverage quantised to 8 bits, as dataset PNGs store them.
    pub fn rgba8(&self) -> Vec<[u8; 4]> {
        self.rgba
            .iter()
            .map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
            .collect()
    }
}

/// What a ray hits first.
enum Surface {
    Mesh {
        instance: usize,
        point: Vec3,
        normal: Vec3,
        color: [f32; 3],
    },
    Ground {
        point: Vec3,
        color: [f32; 3],
    },
}

/// Offsets from the shadow-ray origin along the normal, metres: above the surface's roundoff.
const SHADOW_BIAS: f32 = 2e-4;

impl GtScene {
    fn closest(&self, origin: Vec3, dir: Vec3) -> Option<(f32, Surface)> {
        let mut best: Option<(f32, Surface)> = None;
        for (i, inst) in self.instances.iter().enumerate() {
            let to_object = inst.pose.inverse();
            let o = to_object.transform_point(origin);
            let d = to_object.transform_vector(dir);
            let limit = best.as_ref().map_or(f32::INFINITY, |b| b.0);
            if let Some(hit) = inst.bvh.intersect(o, d, limit) {
                let tri = inst.mesh.triangles[hit.triangle as usize];
                let w = 1.0 - hit.u - hit.v;
                let [a, b, c] = tri.map(|k| inst.normals[k as usize]);
                let mut n = (a * w + b * hit.u + c * hit.v).normalize_or_zero();
                if n == Vec3::ZERO {
                    n = inst
                        .mesh
                        .face_normal(hit.triangle as usize)
                        .normalize_or_zero();
                }
                let n = inst.pose.transform_vector(n);
                best = Some((
                    hit.t,
                    Surface::Mesh {
                        instance: i,
                        point: origin + dir * hit.t,
                        // Two-sided: light the side facing the camera (e.g. inside a collar).
                        normal: if n.dot(dir) > 0.0 { -n } else { n },
                        color: inst.mesh.color_at(hit.triangle as usize, hit.u, hit.v),
                    },
                ));
            }
        }
        if let Some(ground) = self.ground
            && dir.z < 0.0
            && origin.z > ground.height
        {
            let t = (ground.height - origin.z) / dir.z;
            if best.as_ref().is_none_or(|b| t < b.0) {
                best = Some((
                    t,
                    Surface::Ground {
                        point: origin + dir * t,
                        color: ground.color,
                    },
                ));
            }
        }
        best
    }

    fn in_shadow(&self, point: Vec3) -> bool {
        let l = self.lighting.to_light;
        self.instances.iter().any(|inst| {
            let to_object = inst.pose.inverse();
            inst.bvh.occluded(
                to_object.transform_point(point),
                to_object.transform_vector(l),
                f32::INFINITY,
            )
        })
    }

    fn shade(&self, surface: &Surface) -> [f32; 3] {
        let (point, normal, color) = match *surface {
            Surface::Mesh {
                point,
                normal,
                color,
                ..
            } => (point, normal, color),
            Surface::Ground { point, color } => (point, Vec3::Z, color),
        };
        let lambert = normal.dot(self.lighting.to_light).max(0.0);
        let lit = lambert > 0.0 && !self.in_shadow(point + normal * SHADOW_BIAS);
        let k =
            self.lighting.ambient + (1.0 - self.lighting.ambient) * if lit { lambert } else { 0.0 };
        color.map(|c| c * k)
    }

    /// Render a view with `spp` antialiasing samples per pixel (a fixed, well-spread pattern,
    /// so renders are deterministic).
    pub fn render(&self, camera: &Camera, spp: u32) -> GtImage {
        let k = camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let offsets = sample_offsets(spp.max(1));
        let mut rgba = vec![[0.0f32; 4]; w * h];
        let mut depth = vec![0.0f32; w * h];
        let mut instance = vec![0u16; w * h];
        rgba.par_chunks_mut(w)
            .zip(depth.par_chunks_mut(w))
            .zip(instance.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, ((rgba_row, depth_row), instance_row))| {
                let origin = camera.camera_to_world.translation();
                for x in 0..w {
                    let ray = |dx: f32, dy: f32| {
                        let d = k.pixel_direction(x as f32 + dx - 0.5, y as f32 + dy - 0.5);
                        camera.camera_to_world.transform_vector(d).normalize()
                    };
                    let mut sum = [0.0f32; 3];
                    let mut covered = 0u32;
                    for &(dx, dy) in &offsets {
                        if let Some((_, surface)) = self.closest(origin, ray(dx, dy)) {
                            let c = self.shade(&surface);
                            for i in 0..3 {
                                sum[i] += c[i];
                            }
                            covered += 1;
                        }
                    }
                    let alpha = covered as f32 / offsets.len() as f32;
                    let color = if covered > 0 {
                        sum.map(|s| s / covered as f32)
                    } else {
                        [0.0; 3]
                    };
                    rgba_row[x] = [color[0], color[1], color[2], alpha];
                    if let Some((t, surface)) = self.closest(origin, ray(0.5, 0.5)) {
                        depth_row[x] = t;
                        if let Surface::Mesh { instance: i, .. } = surface {
                            instance_row[x] = i as u16 + 1;
                        }
                    }
                }
            });
        GtImage {
            width: k.width,
            height: k.height,
            rgba,
            depth,
            instance,
        }
    }
}

/// Most antialiasing samples per pixel: a 32×32 grid, past any visible gain; the offsets
/// and every pixel's accumulation are sized by it.
pub const MAX_SPP: u32 = 1024;

/// Sample positions inside a pixel (in [0, 1)²). A square count gets an n×n grid whose rows and
/// columns are shifted so every sample has its own row and column band (a rotated grid for 4);
/// other counts take the Halton (2, 3) sequence.
pub fn sample_offsets(spp: u32) -> Vec<(f32, f32)> {
    let n = (spp as f32).sqrt().round() as u32;
    if n * n == spp {
        let nf = n as f32;
        return (0..n)
            .flat_map(|j| (0..n).map(move |i| (i, j)))
            .map(|(i, j)| {
                (
                    (i as f32 + (j as f32 + 0.5) / nf) / nf,
                    (j as f32 + (i as f32 + 0.5) / nf) / nf,
                )
            })
            .collect();
    }
    let halton = |mut i: u32, base: u32| {
        let mut f = 1.0f32;
        let mut r = 0.0f32;
        while i > 0 {
            f /= base as f32;
            r += f * (i % base) as f32;
            i /= base;
        }
        r
    };
    (1..=spp).map(|i| (halton(i, 2), halton(i, 3))).collect()
}

#[cfg(test)]
mod tests;
