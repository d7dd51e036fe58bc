//! An analytic field: each volume filled with a constant density and a flat colour, optionally
//! shaded by the volume's surface normal. It shows where the volumes are (a debug view, like a
//! physics engine's collider view) and gives tests a field whose renders are known in closed form.

use glam::Vec3;

use super::{FieldQuery, RadianceField};
use crate::pose::Pose;
use crate::scene::{Scene, Volume};

/// Colours given to volumes in turn.
pub const PALETTE: [[f32; 3]; 6] = [
    [0.90, 0.30, 0.25],
    [0.25, 0.55, 0.90],
    [0.35, 0.75, 0.35],
    [0.95, 0.75, 0.20],
    [0.65, 0.40, 0.80],
    [0.30, 0.80, 0.80],
];

/// Constant density and colour inside every volume.
#[derive(Clone, Debug)]
pub struct SolidField {
    /// Density σ in 1/m inside every volume.
    pub density: f32,
    volumes: Vec<SolidVolume>,
    /// Fraction of the colour that is ambient; 1 turns shading off.
    pub ambient: f32,
}

#[derive(Clone, Debug)]
struct SolidVolume {
    volume: Volume,
    color: [f32; 3],
    /// Direction towards the light, in the volume's frame.
    light: Vec3,
}

/// The light of the debug view: from above, slightly in front and to the left.
pub const DEFAULT_LIGHT: Vec3 = Vec3::new(-0.3, -0.5, 1.0);

impl SolidField {
    /// Unshaded: every volume has exactly its colour (what the closed-form tests need).
    pub fn flat(volumes: &[(Volume, [f32; 3])], density: f32) -> Self {
        SolidField {
            density,
            ambient: 1.0,
            volumes: volumes
                .iter()
                .map(|&(volume, color)| SolidVolume {
                    volume,
                    color,
                    light: Vec3::Z,
                })
                .collect(),
        }
    }

    /// The debug view of a scene: palette colours, Lambert shading from `light` (world frame).
    pub fn shaded(scene: &Scene, density: f32, light: Vec3) -> Self {
        let light = light.normalize();
        SolidField {
            density,
            ambient: 0.35,
            volumes: scene
                .objects
                .iter()
                .enumerate()
                .map(|(i, o)| SolidVolume {
                    volume: o.volume,
                    color: PALETTE[i % PALETTE.len()],
                    light: Pose::inverse(&o.pose).transform_vector(light),
                })
                .collect(),
        }
    }
}

/// Outward normal of the volume's surface nearest to `p` (object frame).
fn nearest_normal(volume: &Volume, p: Vec3) -> Vec3 {
    match *volume {
        Volume::Cuboid { half_extents } => {
            let r = p / half_extents;
            let a = r.abs();
            let axis = if a.x >= a.y && a.x >= a.z {
                0
            } else if a.y >= a.z {
                1
            } else {
                2
            };
            let mut n = Vec3::ZERO;
            n[axis] = r[axis].signum();
            n
        }
        Volume::Sphere { .. } => p.normalize_or(Vec3::Z),
    }
}

impl RadianceField for SolidField {
    fn query(&self, q: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
        for i in 0..q.len() {
            let v = &self.volumes[q.volume[i] as usize];
            sigma[i] = self.density;
            let shade = if self.ambient >= 1.0 {
                1.0
            } else {
                let lambert = nearest_normal(&v.volume, q.position[i])
                    .dot(v.light)
                    .max(0.0);
                self.ambient + (1.0 - self.ambient) * lambert
            };
            rgb[i] = v.color.map(|c| c * shade);
        }
    }
}
