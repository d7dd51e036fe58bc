//! A procedural shoe category. Each shoe is a signed distance field built from a footprint
//! outline (heel, arch waist, ball, rounded toe), a sole, an upper whose top rises from the toe
//! box to the heel counter, and a collar opening carved into it; marching cubes turns it into
//! a closed mesh, coloured per vertex (sole, upper, laces, side stripes, heel counter, toe cap).
//! All shoes share one canonical orientation: toe towards +x, sole down (−z), width along y.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::mesh::TriMesh;
use crate::mesh::marching::{Grid, marching_cubes};
use crate::rng::Rng;

/// Everything that makes one shoe differ from another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShoeParams {
    /// Heel to toe, metres (0.22–0.32).
    pub length: f32,
    /// Ball width / length.
    pub width_ratio: f32,
    /// Collar height / length.
    pub height_ratio: f32,
    /// Toe box height / collar height.
    pub toe_ratio: f32,
    /// Sole thickness, metres (0.014–0.032).
    pub sole_thickness: f32,
    /// Extra sole thickness under the heel.
    pub heel_lift: f32,
    /// Sideways bend of the footprint (left/right shoe shape), fraction of the width.
    pub bend: f32,
    /// Collar opening length / shoe length and width / ball width.
    pub opening_length: f32,
    /// Opening width over ball width (see `opening_length`).
    pub opening_width: f32,
    /// Colour of the upper, RGB in [0, 1].
    pub upper_color: [f32; 3],
    /// Colour of the sole, RGB in [0, 1].
    pub sole_color: [f32; 3],
    /// Colour of the side stripes, heel counter and toe cap, RGB in [0, 1].
    pub accent_color: [f32; 3],
    /// Colour of the laces, RGB in [0, 1].
    pub lace_color: [f32; 3],
    /// Number of side stripes (0–3).
    pub stripes: u32,
    /// Whether the shoe has laces.
    pub laces: bool,
    /// Whether the shoe has a heel counter (in the accent colour).
    pub heel_counter: bool,
    /// Whether the shoe has a toe cap (in the accent colour).
    pub toe_cap: bool,
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = h.rem_euclid(1.0) * 6.0;
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

impl ShoeParams {
    /// Random parameters of the category.
    pub fn sample(rng: &mut Rng) -> Self {
        let upper = hsv(
            rng.next_f32(),
            rng.uniform(0.2, 0.9),
            rng.uniform(0.35, 0.95),
        );
        let sole = match rng.below(4) {
            0 => [0.95, 0.95, 0.93],
            1 => [0.12, 0.12, 0.12],
            2 => [0.62, 0.45, 0.28],
            _ => hsv(rng.next_f32(), rng.uniform(0.0, 0.3), rng.uniform(0.6, 1.0)),
        };
        let accent = hsv(rng.next_f32(), rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0));
        let lace = if rng.below(2) == 0 {
            [0.95; 3]
        } else {
            hsv(rng.next_f32(), rng.uniform(0.0, 0.8), rng.uniform(0.2, 0.9))
        };
        ShoeParams {
            length: rng.uniform(0.22, 0.32),
            width_ratio: rng.uniform(0.34, 0.41),
            height_ratio: rng.uniform(0.27, 0.48),
            toe_ratio: rng.uniform(0.42, 0.6),
            sole_thickness: rng.uniform(0.014, 0.032),
            heel_lift: if rng.below(4) == 0 {
                rng.uniform(0.005, 0.02)
            } else {
                0.0
            },
            bend: rng.uniform(0.0, 0.08),
            opening_length: rng.uniform(0.24, 0.33),
            opening_width: rng.uniform(0.55, 0.68),
            upper_color: upper,
            sole_color: sole,
            accent_color: accent,
            lace_color: lace,
            stripes: rng.below(4) as u32,
            laces: rng.below(10) < 7,
            heel_counter: rng.below(2) == 0,
            toe_cap: rng.below(10) < 4,
        }
    }

    fn width(&self) -> f32 {
        self.width_ratio * self.length
    }

    fn height(&self) -> f32 {
        self.height_ratio * self.length
    }
}

fn smooth_max(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 - 0.5 * (b - a) / k).clamp(0.0, 1.0);
    a * h + b * (1.0 - h) + k * h * (1.0 - h)
}

fn bump(s: f32, centre: f32, width: f32) -> f32 {
    (-((s - centre) / width).powi(2)).exp()
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The shoe's shape, in a frame with the heel at x = −L/2, the toe at +L/2 and the ground at z = 0.
pub struct Shoe {
    /// What shapes and colours this shoe.
    pub params: ShoeParams,
}

impl Shoe {
    /// The shoe of these parameters.
    pub fn new(params: ShoeParams) -> Self {
        Shoe { params }
    }

    /// Position along the shoe, −1 at the heel and +1 at the toe.
    fn s(&self, x: f32) -> f32 {
        x / (0.5 * self.params.length)
    }

    /// Half width of the footprint at `x`.
    fn half_width(&self, x: f32) -> f32 {
        let s = self.s(x);
        let ends = (1.0 - s * s).max(0.0).powf(0.3);
        let profile = 0.7 + 0.3 * bump(s, 0.35, 0.45) - 0.1 * bump(s, -0.15, 0.25);
        0.5 * self.params.width() * ends * profile
    }

    /// Sideways centre of the footprint at `x` (the bend of a left or right shoe).
    fn centre_line(&self, x: f32) -> f32 {
        let s = self.s(x);
        self.params.bend * self.params.width() * (s * s - 0.3)
    }

    /// Signed 2D distance (approximate) to the footprint outline, grown by `grow`.
    fn footprint(&self, x: f32, y: f32, grow: f32) -> f32 {
        let side = (y - self.centre_line(x)).abs() - self.half_width(x) - grow;
        side.max(x.abs() - 0.5 * self.params.length - grow)
    }

    fn sole_top(&self, x: f32) -> f32 {
        let p = &self.params;
        p.sole_thickness + p.heel_lift * smoothstep(-0.2, -0.6, self.s(x))
    }

    /// Height of the upper's top surface: low at the toe box, rising to the collar, domed across.
    fn upper_top(&self, x: f32, y: f32) -> f32 {
        let p = &self.params;
        let h = p.height();
        let toe = p.toe_ratio * h;
        let s = self.s(x);
        // Up from the toe box to the throat, a dip along the collar, a tab at the heel.
        let rise = toe + (h - toe) * smoothstep(0.9, 0.0, s) - 0.12 * h * bump(s, -0.5, 0.25)
            + 0.05 * h * smoothstep(-0.75, -1.0, s);
        let w = self.half_width(x).max(1e-3);
        let across = ((y - self.centre_line(x)) / w).clamp(-1.0, 1.0);
        self.sole_top(x) + rise - 0.25 * toe * across * across
    }

    /// Centre and radii of the collar opening (an ellipsoid carved from the upper).
    fn opening(&self) -> (Vec3, Vec3) {
        let p = &self.params;
        let l = p.length;
        let a = 0.5 * p.opening_length * l;
        let cx = -0.5 * l + 0.04 * l + a;
        let wall = 0.006;
        let b = (p.opening_width * 0.5 * p.width()).min(self.half_width(cx) - wall);
        let top = self.sole_top(cx) + p.height();
        let depth = top - (self.sole_top(cx) + 0.012);
        (
            Vec3::new(cx, self.centre_line(cx), top),
            Vec3::new(a, b, depth),
        )
    }

    /// Signed distance (approximate; negative inside) of the whole shoe.
    pub fn distance(&self, p: Vec3) -> f32 {
        let k = 0.004;
        let sole = smooth_max(
            smooth_max(self.footprint(p.x, p.y, 0.003), p.z - self.sole_top(p.x), k),
            -p.z,
            k,
        );
        let upper = smooth_max(
            smooth_max(
                self.footprint(p.x, p.y, 0.0),
                p.z - self.upper_top(p.x, p.y),
                0.012,
            ),
            0.5 * self.params.sole_thickness - p.z,
            k,
        );
        let (c, r) = self.opening();
        let q = (p - c) / r;
        let opening = (q.length() - 1.0) * r.min_element();
        let upper = smooth_max(upper, -opening, 0.006);
        sole.min(upper)
    }

    /// Surface colour at a point on (or near) the surface.
    pub fn color(&self, p: Vec3) -> [f32; 3] {
        let params = &self.params;
        if p.z < self.sole_top(p.x) + 0.002 {
            return params.sole_color;
        }
        let s = self.s(p.x);
        let (c, r) = self.opening();
        let w = self.half_width(p.x).max(1e-3);
        let across = (p.y - self.centre_line(p.x)) / w;
        let top = self.upper_top(p.x, p.y);
        // Laces across the vamp, in front of the opening, near the top.
        let vamp_start = c.x + r.x * 0.85;
        let vamp_end = vamp_start + 0.3 * params.length;
        if params.laces
            && p.x > vamp_start
            && p.x < vamp_end
            && across.abs() < 0.38
            && p.z > top - 0.015
        {
            let period = 0.014;
            if ((p.x - vamp_start) / period).fract() < 0.4 {
                return params.lace_color;
            }
        }
        if params.toe_cap && s > 0.78 {
            return params.accent_color;
        }
        if params.heel_counter
            && p.x < c.x - 0.4 * r.x
            && p.z < self.sole_top(p.x) + 0.75 * params.height()
        {
            return params.accent_color;
        }
        if params.stripes > 0 && across.abs() > 0.55 && s > -0.55 && s < 0.45 {
            let u = (p.x + 0.7 * (p.z - self.sole_top(p.x))) / (0.05 * params.length);
            let band = u.rem_euclid(1.0);
            let index = u.floor() as i32;
            if band < 0.45 && (0..params.stripes as i32).contains(&(index.rem_euclid(4))) {
                return params.accent_color;
            }
        }
        params.upper_color
    }

    /// The shoe as a closed, vertex-coloured mesh; `cell` is the marching-cubes cell size.
    pub fn mesh(&self, cell: f32) -> TriMesh {
        let p = &self.params;
        let margin = 3.0 * cell + 0.01;
        let min = Vec3::new(
            -0.5 * p.length,
            -0.5 * p.width() * (1.0 + 2.0 * p.bend),
            0.0,
        ) - Vec3::splat(margin);
        let max = Vec3::new(
            0.5 * p.length,
            0.5 * p.width() * (1.0 + 2.0 * p.bend),
            p.height() + p.sole_thickness + p.heel_lift,
        ) + Vec3::splat(margin);
        let resolution = ((max - min).max_element() / cell).ceil() as usize;
        let grid = Grid::covering(min, max, resolution);
        let values = grid.sample(|q| self.distance(q));
        let mut mesh = marching_cubes(&grid, &values, 0.0);
        mesh.colors = Some(mesh.positions.iter().map(|&q| self.color(q)).collect());
        mesh.materials = vec![crate::mesh::Material {
            name: "shoe".into(),
            color: [1.0; 3],
            texture: None,
        }];
        mesh.material = vec![0; mesh.triangles.len()];
        mesh
    }
}

/// Marching-cubes cell size for dataset shoes: 2.5 mm, well below a 128² view's pixel at 1 m.
pub const SHOE_CELL: f32 = 0.0025;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_shoe_and_seeds_differ() {
        let a = Shoe::new(ShoeParams::sample(&mut Rng::stream(7, 3))).mesh(0.005);
        let b = Shoe::new(ShoeParams::sample(&mut Rng::stream(7, 3))).mesh(0.005);
        let c = Shoe::new(ShoeParams::sample(&mut Rng::stream(7, 4))).mesh(0.005);
        assert_eq!(a.content_hash(), b.content_hash());
        assert_ne!(a.content_hash(), c.content_hash());
        // Pinned: a change here means shoes differ between builds or processes (bump
        // GENERATOR_VERSION when that is intended).
        assert_eq!(format!("{:016x}", a.content_hash()), "a83b18152f8f753e");
    }

    #[test]
    fn shoes_are_closed_and_shoe_sized() {
        for i in 0..6 {
            let params = ShoeParams::sample(&mut Rng::stream(1, i));
            let shoe = Shoe::new(params.clone());
            let mesh = shoe.mesh(0.004);
            assert!(mesh.is_watertight(), "shoe {i} is not watertight");
            assert!(mesh.volume() > 0.0);
            let (lo, hi) = mesh.bounds().unwrap();
            let size = hi - lo;
            assert!(
                (size.x - params.length).abs() < 0.02,
                "length {} vs {}",
                size.x,
                params.length
            );
            assert!(
                size.y < size.x && size.z < size.x,
                "a shoe is longest heel to toe: {size}"
            );
            assert!(lo.z > -0.005, "sole below the ground");
            // The collar opening makes a cavity: a point inside it, below the collar, is outside.
            let (c, r) = shoe.opening();
            assert!(shoe.distance(c - Vec3::Z * 0.5 * r.z) > 0.0);
            assert!(
                shoe.distance(Vec3::new(
                    0.3 * params.length,
                    0.0,
                    0.5 * params.sole_thickness
                )) < 0.0
            );
        }
    }
}
