//! Antipodal grasp candidates: a surface point, the point where its inward normal leaves the
//! object, and an approach direction around that axis for which the open gripper is clear of
//! the object. The friction-cone test is deliberately loose so that physics, not geometry,
//! separates good candidates from bad ones.

use glam::{Quat, Vec3};
use rapier3d::prelude::{HalfSpace, Shape};
use serde::{Deserialize, Serialize};

use super::gripper::Gripper;
use super::{Grasp, grasp_frame};
use crate::mesh::TriMesh;
use crate::mesh::bvh::Bvh;
use crate::pose::Pose;
use crate::rng::Rng;

/// How candidates are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateConfig {
    /// Candidates wanted per object.
    pub count: usize,
    /// Largest angle between the closing axis and either surface normal, radians.
    pub max_cone_angle: f32,
    /// Approach directions tried around the closing axis before giving up on a pair.
    pub approach_tries: usize,
    /// Surface points drawn per wanted candidate before the search stops.
    pub attempts_per_candidate: usize,
    /// Pairs wider than the open hand less twice this (metres) are skipped.
    #[serde(default)]
    pub release_margin: f32,
}

impl Default for CandidateConfig {
    fn default() -> Self {
        CandidateConfig {
            count: 200,
            max_cone_angle: 35f32.to_radians(),
            approach_tries: 12,
            attempts_per_candidate: 150,
            release_margin: 0.0,
        }
    }
}

/// Whether the open gripper at the tool-centre pose `tcp` is clear of the object.
pub fn open_gripper_clear(gripper: &Gripper, object: &dyn Shape, tcp: &Pose) -> bool {
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    !gripper.intersects(&gripper.palm_pose(tcp), open, object, &Pose::IDENTITY)
}

/// Whether the open gripper at `tcp` stays above the ground: the half-space under the plane
/// through `ground`'s origin, normal to its z axis (both in the object's frame).
fn above_ground(gripper: &Gripper, ground: &Pose, tcp: &Pose) -> bool {
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let below = HalfSpace::new(Vec3::Z);
    !gripper.intersects(&gripper.palm_pose(tcp), open, &below, ground)
}

/// Up to `config.count` collision-free antipodal candidates (object frame), deterministic for `rng`.
pub fn sample_candidates(
    gripper: &Gripper,
    mesh: &TriMesh,
    bvh: &Bvh,
    object: &dyn Shape,
    config: &CandidateConfig,
    rng: &mut Rng,
) -> Vec<Grasp> {
    sample_candidates_above(gripper, mesh, bvh, object, None, config, rng)
}

/// [`sample_candidates`] on an object standing on the ground (`ground`, object frame, as in
/// `above_ground`): each pair's approach is the first around its axis that clears both, so
/// that an object on a table gets its candidates from above rather than through the table.
/// With `None`, the same candidates as [`sample_candidates`].
pub fn sample_candidates_above(
    gripper: &Gripper,
    mesh: &TriMesh,
    bvh: &Bvh,
    object: &dyn Shape,
    ground: Option<&Pose>,
    config: &CandidateConfig,
    rng: &mut Rng,
) -> Vec<Grasp> {
    let max_width = gripper.max_opening() - 2.0 * config.release_margin;
    let points = mesh.sample_surface(config.count * config.attempts_per_candidate, rng);
    let mut out = Vec::with_capacity(config.count);
    for (p1, n1) in points {
        if out.len() >= config.count {
            break;
        }
        if n1 == Vec3::ZERO {
            continue;
        }
        // Into the object along the inward normal, to where the ray leaves it.
        let Some(hit) = bvh.intersect(p1 - n1 * 1e-4, -n1, f32::INFINITY) else {
            continue;
        };
        let p2 = p1 - n1 * (1e-4 + hit.t);
        let n2 = mesh.face_normal(hit.triangle as usize).normalize_or_zero();
        let axis = p2 - p1;
        let width = axis.length();
        if width < 2e-3 || width > max_width {
            continue;
        }
        let axis = axis / width;
        let cone = axis.angle_between(-n1).max(axis.angle_between(n2));
        if cone > config.max_cone_angle {
            continue;
        }
        let centre = (p1 + p2) / 2.0;
        let start = axis.any_orthonormal_vector();
        let offset = rng.uniform(0.0, std::f32::consts::TAU);
        for k in 0..config.approach_tries {
            let angle = offset + std::f32::consts::TAU * k as f32 / config.approach_tries as f32;
            let approach = Quat::from_axis_angle(axis, angle) * start;
            let rotation = grasp_frame(axis, approach);
            let tcp = Pose::new(Quat::from_mat3(&rotation).normalize(), centre).expect("rigid");
            // The ground first: a half-space test is a support point, the object's a BVH
            // walk over its mesh, and on a table most approaches go through the ground.
            if ground.is_none_or(|g| above_ground(gripper, g, &tcp))
                && open_gripper_clear(gripper, object, &tcp)
            {
                out.push(Grasp {
                    position: centre,
                    rotation,
                    width,
                    score: 0.0,
                });
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::gripper::project_gripper_path;
    use rapier3d::prelude::SharedShape;

    #[test]
    fn candidates_are_antipodal_and_clear_and_colliding_poses_are_rejected() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        let half = Vec3::new(0.02, 0.03, 0.08);
        let mesh = crate::mesh::cuboid(half);
        let bvh = Bvh::new(&mesh);
        let shape = SharedShape::cuboid(half.x, half.y, half.z);
        let config = CandidateConfig {
            count: 40,
            ..CandidateConfig::default()
        };
        let grasps = sample_candidates(
            &gripper,
            &mesh,
            &bvh,
            shape.as_ref(),
            &config,
            &mut Rng::new(4),
        );
        assert_eq!(grasps.len(), 40);
        for g in &grasps {
            // On a box, antipodal pairs sit on opposite faces: the width is one of its sizes.
            let sizes = (half * 2.0).to_array();
            assert!(
                sizes.iter().any(|s| (g.width - s).abs() < 1e-3),
                "width {}",
                g.width
            );
            assert!(g.width <= gripper.max_opening());
            assert!(open_gripper_clear(
                &gripper,
                shape.as_ref(),
                &g.pose().unwrap()
            ));
            assert!((g.rotation.determinant() - 1.0).abs() < 1e-4);
        }
        // From above, across its 4 cm: clear with the tool centre 3 cm below the top face, but
        // with the tool centre at the box centre the palm sinks into the box.
        let top = Quat::from_mat3(&grasp_frame(Vec3::X, -Vec3::Z));
        assert!(open_gripper_clear(
            &gripper,
            shape.as_ref(),
            &Pose::new(top, Vec3::new(0.0, 0.0, half.z - 0.03)).unwrap()
        ));
        assert!(!open_gripper_clear(
            &gripper,
            shape.as_ref(),
            &Pose::new(top, Vec3::ZERO).unwrap()
        ));
        // A 10 cm wide box cannot even be approached by an 8 cm gripper across its width.
        let wide = SharedShape::cuboid(0.05, 0.01, 0.01);
        let across =
            Pose::new(Quat::from_mat3(&grasp_frame(Vec3::X, -Vec3::Z)), Vec3::ZERO).unwrap();
        assert!(!open_gripper_clear(&gripper, wide.as_ref(), &across));
    }

    /// A pair the open pads barely clear is drawn for labels, and skipped with a release margin.
    #[test]
    fn a_release_margin_skips_pairs_nearly_as_wide_as_the_open_hand() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        // 4 cm and 7.5 cm across (and 16 cm, beyond the hand).
        let half = Vec3::new(0.02, 0.0375, 0.08);
        let mesh = crate::mesh::cuboid(half);
        let bvh = Bvh::new(&mesh);
        let shape = SharedShape::cuboid(half.x, half.y, half.z);
        let widths = |release_margin: f32| -> Vec<f32> {
            let config = CandidateConfig {
                count: 60,
                release_margin,
                ..CandidateConfig::default()
            };
            sample_candidates(
                &gripper,
                &mesh,
                &bvh,
                shape.as_ref(),
                &config,
                &mut Rng::new(9),
            )
            .iter()
            .map(|g| g.width)
            .collect()
        };
        let all = widths(0.0);
        assert!(all.iter().any(|w| (w - 0.075).abs() < 1e-3), "{all:?}");
        let released = widths(0.005);
        assert!(!released.is_empty());
        assert!(
            released.iter().all(|w| (w - 0.04).abs() < 1e-3),
            "{released:?}"
        );
    }

    #[test]
    fn candidates_on_the_ground_come_from_above_and_none_is_the_plain_sampler() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        // A 4 × 6 × 10 cm box lying on the ground: its centre 2 cm above it.
        let half = Vec3::new(0.05, 0.03, 0.02);
        let mesh = crate::mesh::cuboid(half);
        let bvh = Bvh::new(&mesh);
        let shape = SharedShape::cuboid(half.x, half.y, half.z);
        let config = CandidateConfig {
            count: 30,
            ..CandidateConfig::default()
        };
        let plain = sample_candidates(
            &gripper,
            &mesh,
            &bvh,
            shape.as_ref(),
            &config,
            &mut Rng::new(2),
        );
        let same = sample_candidates_above(
            &gripper,
            &mesh,
            &bvh,
            shape.as_ref(),
            None,
            &config,
            &mut Rng::new(2),
        );
        assert_eq!(plain, same);
        let ground = Pose::from_translation(Vec3::new(0.0, 0.0, -half.z)).unwrap();
        let below = |g: &Grasp| !above_ground(&gripper, &ground, &g.pose().unwrap());
        assert!(
            plain.iter().any(below),
            "some plain candidates go through the ground"
        );
        let above = sample_candidates_above(
            &gripper,
            &mesh,
            &bvh,
            shape.as_ref(),
            Some(&ground),
            &config,
            &mut Rng::new(2),
        );
        assert_eq!(above.len(), 30);
        for g in &above {
            assert!(!below(g));
            assert!(open_gripper_clear(
                &gripper,
                shape.as_ref(),
                &g.pose().unwrap()
            ));
            // The palm is above the tool centre: the approach points down.
            assert!(g.approach().z < 0.0, "{:?}", g.approach());
        }
    }
}
