//! Solid boxes that stand in the scene beside the neural objects, such as a bin's walls. They
//! are ray-traced exactly and lit as the ground-truth renderer lights its meshes. The objects
//! shadow them, and they shadow the objects and the table. An object shows in front of a box
//! where its expected depth is nearer, as the GPU path's composite depth-tests the neural
//! render against Bevy's meshes.

use glam::Vec3;

use crate::camera::Rays;
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::scene::Volume;

/// An opaque box: where it stands and what colour it is (the photographs' albedo).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolidBox {
    /// Its frame: its centre and axes, world frame.
    pub pose: Pose,
    /// Half its size along its axes, metres.
    pub half_extents: Vec3,
    /// Its colour (albedo), RGB in [0, 1].
    pub color: [f32; 3],
}

/// Where a ray first meets a box: its depth along the ray, the face's outward normal (world
/// frame) and the box's colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxHit {
    /// Depth along the ray, in units of the direction's length.
    pub t: f32,
    /// Outward normal of the face entered, world frame.
    pub normal: Vec3,
    /// The box's colour.
    pub color: [f32; 3],
}

impl SolidBox {
    /// The depth at which the ray enters the box and the face it enters by, if it does so
    /// ahead of its origin.
    pub fn intersect(&self, origin: Vec3, direction: Vec3) -> Option<(f32, Vec3)> {
        let placed = PlacedVolume::new(
            self.pose,
            Volume::Cuboid {
                half_extents: self.half_extents,
            },
        );
        let (t_in, _) = placed.intersect(origin, direction)?;
        if t_in <= 0.0 {
            return None;
        }
        // The entered face is the one the entry point lies on: its largest coordinate
        // relative to the half extent.
        let local = placed
            .world_to_object
            .transform_point(origin + direction * t_in)
            / self.half_extents;
        let axis = (0..3)
            .max_by(|&a, &b| local[a].abs().total_cmp(&local[b].abs()))
            .unwrap_or(0);
        let mut normal = Vec3::ZERO;
        normal[axis] = local[axis].signum();
        Some((t_in, self.pose.transform_vector(normal)))
    }
}

/// Each ray's nearest hit on any of `boxes`.
pub fn ray_boxes_intersect(rays: &Rays, boxes: &[SolidBox]) -> Vec<Option<BoxHit>> {
    (0..rays.len())
        .map(|i| nearest_hit(boxes, rays.origins[i], rays.directions[i]))
        .collect()
}

fn nearest_hit(boxes: &[SolidBox], origin: Vec3, direction: Vec3) -> Option<BoxHit> {
    boxes
        .iter()
        .filter_map(|b| {
            b.intersect(origin, direction).map(|(t, normal)| BoxHit {
                t,
                normal,
                color: b.color,
            })
        })
        .min_by(|a, b| a.t.total_cmp(&b.t))
}

/// Whether a box stands between `point` and the light (hard shadows, as the photographs').
pub fn blocks_light(boxes: &[SolidBox], point: Vec3, to_light: Vec3) -> bool {
    boxes.iter().any(|b| b.intersect(point, to_light).is_some())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;

    fn wall() -> SolidBox {
        SolidBox {
            pose: Pose::new(Quat::from_rotation_z(0.5), Vec3::new(0.0, 0.0, 0.1)).unwrap(),
            half_extents: Vec3::new(0.2, 0.01, 0.1),
            color: [0.2, 0.35, 0.6],
        }
    }

    #[test]
    fn a_ray_enters_the_face_it_meets_first_with_its_outward_normal() {
        let w = wall();
        // Straight down onto the top face, 0.5 m above it.
        let (t, n) = w.intersect(Vec3::new(0.0, 0.0, 0.7), -Vec3::Z).unwrap();
        assert!((t - 0.5).abs() < 1e-5, "{t}");
        assert!(n.abs_diff_eq(Vec3::Z, 1e-5), "{n}");
        // Horizontally onto the broad side: its normal is the wall's turned y axis.
        let side = Quat::from_rotation_z(0.5) * Vec3::Y;
        let (t, n) = w.intersect(Vec3::new(0.0, 0.0, 0.1) + side, -side).unwrap();
        assert!((t - 0.99).abs() < 1e-5, "{t}");
        assert!(n.abs_diff_eq(side, 1e-5), "{n}");
    }

    #[test]
    fn rays_that_miss_or_start_past_a_box_do_not_hit_it() {
        let w = wall();
        assert_eq!(w.intersect(Vec3::new(1.0, 1.0, 0.7), -Vec3::Z), None);
        assert_eq!(w.intersect(Vec3::new(0.0, 0.0, 0.7), Vec3::Z), None);
        // From inside (a point on a face, biased inward) is not a hit either.
        assert_eq!(w.intersect(Vec3::new(0.0, 0.0, 0.15), Vec3::Z), None);
    }

    #[test]
    fn the_nearest_box_wins_and_boxes_block_the_light_behind_them() {
        let near = wall();
        let mut far = wall();
        far.pose = Pose::from_translation(Vec3::new(0.0, 0.0, -0.5)).unwrap();
        far.color = [1.0, 0.0, 0.0];
        let rays = Rays {
            origins: vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 1.0)],
            directions: vec![-Vec3::Z, Vec3::X],
        };
        let hits = ray_boxes_intersect(&rays, &[far, near]);
        assert_eq!(hits[0].map(|h| h.color), Some(near.color));
        assert_eq!(hits[1], None);
        assert!(blocks_light(&[near], Vec3::new(0.0, 0.0, -0.3), Vec3::Z));
        assert!(!blocks_light(&[near], Vec3::new(0.0, 0.0, 0.3), Vec3::Z));
    }
}
