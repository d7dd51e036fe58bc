//! A scene, a camera and the decoder packed into flat arrays for the GPU raymarching shader
//! (`plugins/bevy_nerfgrasp/src/gpu/neural_field.wgsl`, run by the Bevy plugin). Plain data and no graphics
//! API, so that the layout, and the per-pixel algorithm the shader runs ([`mod@reference`]), are
//! tested here against the CPU renderer.
//!
//! What changes rarely is split from what changes every frame: the decoder's weights
//! ([`PackedDecoder`]) are uploaded once; the objects ([`PackedObject`]) and each object's
//! latent share of the first layer (`b1 + z·W1_latent`, computed here once per latent, as the
//! CPU kernel hoists it) when objects move or are refitted; the view ([`PackedView`]) per
//! camera. What a render may leave out ([`PackedScene::with_skipping`]) travels with them: one
//! occupancy grid per object as bits ([`PackedGrid`]), and the transmittance at which a ray stops.

pub mod reference;

use glam::{Vec3, Vec4};

use super::occupancy_grid::OccupancyGrid;
use super::shadow::Shadows;
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::field::params::{DecoderParams, FieldConfig};
use crate::pose::Pose;
use crate::scene::{Scene, Volume};

/// The radiance decoder Ψ as one f32 array, in the order of [`DecoderOffsets`]: every matrix
/// stored inputs × outputs, row-major, as in [`DecoderParams`]. The grasp head is left out and
/// so is layer 1's latent part (it lives in [`PackedScene::layer1`]).
#[derive(Clone, Debug, PartialEq)]
pub struct PackedDecoder {
    /// The configuration the layout follows.
    pub config: FieldConfig,
    /// The packed parameters, [`DecoderOffsets::len`] of them.
    pub weights: Vec<f32>,
}

/// Where each of Ψ's parameters starts in [`PackedDecoder::weights`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecoderOffsets {
    /// Layer 1, position-encoding rows (P × H).
    pub w1_position: usize,
    /// Layer 2 (H × H) and its bias.
    pub w2: usize,
    /// Offset of layer 2's bias.
    pub b2: usize,
    /// Density head (H × 1) and its bias.
    pub w_density: usize,
    /// Offset of the density head's bias.
    pub b_density: usize,
    /// Colour layer 1: hidden rows (H × C), direction-encoding rows (Dd × C), bias.
    pub wc1_hidden: usize,
    /// Offset of colour layer 1's direction-encoding rows.
    pub wc1_direction: usize,
    /// Offset of colour layer 1's bias.
    pub bc1: usize,
    /// Colour layer 2 (C × 3) and its bias.
    pub wc2: usize,
    /// Offset of colour layer 2's bias.
    pub bc2: usize,
    /// Total length.
    pub len: usize,
}

impl DecoderOffsets {
    /// The offsets for a field configuration.
    pub fn new(c: &FieldConfig) -> Self {
        let (p, h, cc, dd) = (
            c.position_features(),
            c.hidden,
            c.color_hidden,
            c.direction_features(),
        );
        let w1_position = 0;
        let w2 = w1_position + p * h;
        let b2 = w2 + h * h;
        let w_density = b2 + h;
        let b_density = w_density + h;
        let wc1_hidden = b_density + 1;
        let wc1_direction = wc1_hidden + h * cc;
        let bc1 = wc1_direction + dd * cc;
        let wc2 = bc1 + cc;
        let bc2 = wc2 + cc * 3;
        DecoderOffsets {
            w1_position,
            w2,
            b2,
            w_density,
            b_density,
            wc1_hidden,
            wc1_direction,
            bc1,
            wc2,
            bc2,
            len: bc2 + 3,
        }
    }
}

impl PackedDecoder {
    /// Pack Ψ's parameters (without the grasp head and layer 1's latent rows).
    pub fn new(params: &DecoderParams) -> Self {
        let c = params.config;
        let (p, h) = (c.position_features(), c.hidden);
        let [l1, l2] = &params.backbone;
        let [c1, c2] = &params.color;
        let mut weights = Vec::with_capacity(DecoderOffsets::new(&c).len);
        weights.extend_from_slice(l1.weight_rows(0..p));
        weights.extend_from_slice(&l2.weight);
        weights.extend_from_slice(&l2.bias);
        weights.extend_from_slice(&params.density.weight);
        weights.extend_from_slice(&params.density.bias);
        weights.extend_from_slice(&c1.weight);
        weights.extend_from_slice(&c1.bias);
        weights.extend_from_slice(&c2.weight);
        weights.extend_from_slice(&c2.bias);
        debug_assert_eq!(weights.len(), DecoderOffsets::new(&c).len);
        debug_assert_eq!(c1.inputs, h + c.direction_features());
        PackedDecoder { config: c, weights }
    }

    /// Where each parameter starts in [`PackedDecoder::weights`].
    pub fn offsets(&self) -> DecoderOffsets {
        DecoderOffsets::new(&self.config)
    }

    /// Sizes and offsets as named constants for the shader (`#{NAME}` shader defs), so its
    /// loops have fixed bounds and its arrays fixed sizes.
    pub fn shader_constants(&self) -> Vec<(&'static str, u32)> {
        let c = &self.config;
        let o = self.offsets();
        [
            ("LATENT_DIM", c.latent_dim),
            ("POSITION_FREQUENCIES", c.position_frequencies),
            ("DIRECTION_FREQUENCIES", c.direction_frequencies),
            ("POSITION_FEATURES", c.position_features()),
            ("DIRECTION_FEATURES", c.direction_features()),
            ("HIDDEN", c.hidden),
            ("COLOR_HIDDEN", c.color_hidden),
            ("W1_POSITION", o.w1_position),
            ("W2", o.w2),
            ("B2", o.b2),
            ("W_DENSITY", o.w_density),
            ("B_DENSITY", o.b_density),
            ("WC1_HIDDEN", o.wc1_hidden),
            ("WC1_DIRECTION", o.wc1_direction),
            ("BC1", o.bc1),
            ("WC2", o.wc2),
            ("BC2", o.bc2),
        ]
        .map(|(name, v)| (name, v as u32))
        .to_vec()
    }

    /// Layer 1's latent share for one object: `b1 + z · W1_latent` (length H).
    pub fn layer1_offset(params: &DecoderParams, latent: &[f32]) -> Vec<f32> {
        let l1 = &params.backbone[0];
        let p = params.config.position_features();
        let w = l1.weight_rows(p..p + latent.len());
        let mut out = l1.bias.clone();
        for (zi, row) in latent.iter().zip(w.chunks_exact(l1.outputs)) {
            for (o, wi) in out.iter_mut().zip(row) {
                *o += zi * wi;
            }
        }
        out
    }
}

/// Volume kinds as the shader numbers them (`shape.w`).
pub const SHAPE_BOX: f32 = 0.0;
/// A sphere (see [`SHAPE_BOX`]).
pub const SHAPE_SPHERE: f32 = 1.0;

/// One object for the shader: world → object as the three rows of a 3 × 4 matrix, and its
/// volume (`shape.xyz` the box's half extents or the sphere's radius in `x`; `shape.w` the
/// kind), and where its occupancy grid lies. 80 bytes, the layout of the shader's `Object`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackedObject {
    /// World frame to object frame, the rows of a 3 × 4 matrix.
    pub world_to_object: [Vec4; 3],
    /// Box half extents (or the sphere's radius in `x`) in `xyz`, the kind in `w`.
    pub shape: Vec4,
    /// The object's occupancy grid: cells along x, y and z, then its first word in
    /// [`PackedScene::occupancy`]. `[0; 4]` where there is none: every sample is decoded.
    pub grid: [u32; 4],
}

impl PackedObject {
    /// An object at `object_to_world` (its pose) with this volume.
    pub fn new(object_to_world: Pose, volume: Volume) -> Self {
        let to_object = object_to_world.inverse();
        let r = to_object.rotation_matrix();
        let t = to_object.translation();
        let row = |i: usize| Vec4::new(r.col(0)[i], r.col(1)[i], r.col(2)[i], t[i]);
        let shape = match volume {
            Volume::Cuboid { half_extents } => half_extents.extend(SHAPE_BOX),
            Volume::Sphere { radius } => Vec4::new(radius, radius, radius, SHAPE_SPHERE),
        };
        PackedObject {
            world_to_object: [row(0), row(1), row(2)],
            shape,
            grid: [0; 4],
        }
    }

    /// Whether the grid leaves out an object-frame point: its cell is empty (found as
    /// [`OccupancyGrid::cell_of`] finds it, over the box the shape bounds).
    pub fn skips(&self, occupancy: &[u32], p: Vec3) -> bool {
        let [nx, ny, nz, first] = self.grid;
        if nx == 0 {
            return false;
        }
        let half = self.shape.truncate();
        let dims = [nx, ny, nz];
        let cell = 2.0 * half / Vec3::new(nx as f32, ny as f32, nz as f32);
        let q = ((p + half) / cell).to_array();
        let index = |a: usize| (q[a].max(0.0) as u32).min(dims[a] - 1);
        let c = (index(2) * ny + index(1)) * nx + index(0);
        occupancy
            .get((first + c / 32) as usize)
            .is_some_and(|word| word & (1 << (c % 32)) == 0)
    }

    /// A world point in the object frame.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        let m = &self.world_to_object;
        Vec3::new(
            m[0].truncate().dot(p) + m[0].w,
            m[1].truncate().dot(p) + m[1].w,
            m[2].truncate().dot(p) + m[2].w,
        )
    }

    /// A world direction in the object frame.
    pub fn transform_vector(&self, v: Vec3) -> Vec3 {
        let m = &self.world_to_object;
        Vec3::new(
            m[0].truncate().dot(v),
            m[1].truncate().dot(v),
            m[2].truncate().dot(v),
        )
    }
}

/// Per-camera values: the uniform block of the shader's `View` (world frame of the core, Z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackedView {
    /// Camera → world rotation columns (x right, y up, looking down −z) and the centre in `w`
    /// of the first three (`camera[i].w` = centre's coordinate i).
    pub camera: [Vec4; 3],
    /// fx, fy, cx, cy in pixels.
    pub intrinsics: Vec4,
    /// width, height, object count, samples per ray.
    pub size: [u32; 4],
    /// Background colour (rgb) and 1 where shadows are cast, else 0 (w).
    pub background: Vec4,
    /// Unit vector toward the light and the ambient share (w).
    pub light: Vec4,
    /// Table: height, then its colour; the table is drawn where `ground_on` is 1.
    pub ground: Vec4,
    /// 1 where the table is drawn, else 0; the rest padding.
    pub flags: [u32; 4],
    /// The transmittance below which a ray stops (`x`; 0: never), the rest padding.
    pub march: Vec4,
}

impl PackedView {
    /// The view block for a camera, `objects` objects and `samples_per_ray`; with `shadows`, the
    /// light and, where given, the table.
    pub fn new(
        camera: &Camera,
        objects: u32,
        samples_per_ray: u32,
        background: [f32; 3],
        shadows: Option<&Shadows>,
    ) -> Self {
        let r = camera.camera_to_world.rotation_matrix();
        let c = camera.camera_to_world.translation();
        let i = &camera.intrinsics;
        let (light, ground, shadows_on, ground_on) = match shadows {
            Some(s) => {
                let l = s.lighting.to_light.normalize();
                let (g, on) = match s.ground {
                    Some(g) => (Vec4::new(g.height, g.color[0], g.color[1], g.color[2]), 1),
                    None => (Vec4::ZERO, 0),
                };
                (l.extend(s.lighting.ambient), g, 1.0, on)
            }
            None => (Vec4::ZERO, Vec4::ZERO, 0.0, 0),
        };
        PackedView {
            camera: [
                r.col(0).extend(c.x),
                r.col(1).extend(c.y),
                r.col(2).extend(c.z),
            ],
            intrinsics: Vec4::new(i.fx, i.fy, i.cx, i.cy),
            size: [i.width, i.height, objects, samples_per_ray],
            background: Vec3::from(background).extend(shadows_on),
            light,
            ground,
            flags: [ground_on, 0, 0, 0],
            march: Vec4::ZERO,
        }
    }
}

/// Everything the shader reads for one scene and camera.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedScene {
    /// The per-camera values.
    pub view: PackedView,
    /// The objects, in the scene's order.
    pub objects: Vec<PackedObject>,
    /// Layer 1's latent share of every object, objects × H.
    pub layer1: Vec<f32>,
    /// The objects' occupancy grids, one bit a cell (x fastest, 32 cells a word), each grid
    /// from the word its object's `grid` names.
    pub occupancy: Vec<u32>,
}

/// Most objects one shader pass traces per pixel (its per-pixel interval list is this long).
pub const MAX_OBJECTS: usize = 16;

impl PackedScene {
    /// Pack a scene for `camera`: its objects and their latents' share of layer 1. Errors when the
    /// latents do not fit the decoder, past [`MAX_OBJECTS`] objects or with no samples per ray.
    pub fn new(
        scene: &Scene,
        params: &DecoderParams,
        camera: &Camera,
        samples_per_ray: usize,
        shadows: Option<&Shadows>,
    ) -> Result<Self> {
        scene.check_latent_dim(params.config.latent_dim)?;
        if scene.objects.len() > MAX_OBJECTS {
            return Err(Error::invalid(
                "objects",
                format!(
                    "the GPU pass traces at most {MAX_OBJECTS} objects, the scene has {}",
                    scene.objects.len()
                ),
            ));
        }
        if samples_per_ray == 0 {
            return Err(Error::invalid("samples_per_ray", "must be at least 1"));
        }
        Ok(PackedScene {
            view: PackedView::new(
                camera,
                scene.objects.len() as u32,
                samples_per_ray as u32,
                scene.background,
                shadows,
            ),
            objects: scene
                .objects
                .iter()
                .map(|o| PackedObject::new(o.pose, o.volume))
                .collect(),
            layer1: scene
                .objects
                .iter()
                .flat_map(|o| PackedDecoder::layer1_offset(params, &o.latent))
                .collect(),
            occupancy: Vec::new(),
        })
    }

    /// Leave out what the CPU renderer's [`Skipping`](crate::render::Skipping) leaves out:
    /// samples in the empty cells of one occupancy grid per object (built for the objects'
    /// volumes, in their order, and packed; `None`: none), and the rest of a ray once its
    /// transmittance falls below `termination` (0: never). Errors when the grids are not one per
    /// object or `termination` is not in [0, 1).
    pub fn with_skipping(mut self, grids: Option<&[PackedGrid]>, termination: f32) -> Result<Self> {
        if !(0.0..1.0).contains(&termination) {
            return Err(Error::invalid(
                "termination",
                format!("must be a transmittance in [0, 1), got {termination}"),
            ));
        }
        self.view.march.x = termination;
        self.occupancy.clear();
        for object in &mut self.objects {
            object.grid = [0; 4];
        }
        let Some(grids) = grids else {
            return Ok(self);
        };
        if grids.len() != self.objects.len() {
            return Err(Error::invalid(
                "occupancy grids",
                format!(
                    "one per object: {} grids for {} objects",
                    grids.len(),
                    self.objects.len()
                ),
            ));
        }
        for (object, grid) in self.objects.iter_mut().zip(grids) {
            let [nx, ny, nz] = grid.dims;
            object.grid = [nx, ny, nz, self.occupancy.len() as u32];
            self.occupancy.extend_from_slice(&grid.words);
        }
        Ok(self)
    }
}

/// One object's occupancy grid as the shader reads it: cells along x, y and z, and one bit a
/// cell (x fastest, 32 cells a word). Packed once per grid, so that a caller who keeps it (the
/// plugin's extract step, while a latent stays) hands the GPU words without packing per frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PackedGrid {
    /// Cells along x, y and z.
    pub dims: [u32; 3],
    /// Bit `c % 32` of word `c / 32` is set where cell `c` is occupied.
    pub words: Vec<u32>,
}

impl From<&OccupancyGrid> for PackedGrid {
    fn from(grid: &OccupancyGrid) -> Self {
        let mut words = vec![0; grid.cells().div_ceil(32)];
        for c in (0..grid.cells()).filter(|&c| grid.is_cell_occupied(c)) {
            words[c / 32] |= 1 << (c % 32);
        }
        PackedGrid {
            dims: grid.dims().map(|d| d as u32),
            words,
        }
    }
}

#[cfg(test)]
mod tests;
