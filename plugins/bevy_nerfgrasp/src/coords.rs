//! Bevy is Y-up; the core is Z-up. This is the one place that converts.
//!
//! World points turn by a quarter turn about X (Bevy +Y becomes core +Z). Objects are Y-up in
//! their own frame too, so an object's pose turns on both sides: a shoe spawned with
//! `Transform::IDENTITY` stands upright in both worlds. Cameras use the OpenGL convention
//! (looking down −Z, +Y up in the image) in Bevy and in the core alike, so only their world
//! side turns.

use bevy::prelude::{GlobalTransform, Transform};
use glam::{Quat, Vec3};
use nerfgrasp::pose::Pose;
use nerfgrasp::scene::Volume;

/// Rotation taking Bevy's axes to the core's: +Y up becomes +Z up.
fn y_up_to_z_up() -> Quat {
    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
}

/// A point (or direction) of Bevy's world in the core's world; also an object-frame point.
pub fn to_core_point(p: Vec3) -> Vec3 {
    y_up_to_z_up() * p
}

/// A point of the core's world in Bevy's world.
pub fn from_core_point(p: Vec3) -> Vec3 {
    y_up_to_z_up().inverse() * p
}

fn rotation_translation(global: &GlobalTransform) -> (Quat, Vec3) {
    let (_, rotation, translation) = global.to_scale_rotation_translation();
    (rotation, translation)
}

/// An object's pose in the core's world (scale is ignored: volumes carry the size).
pub fn object_pose(global: &GlobalTransform) -> nerfgrasp::Result<Pose> {
    let (rotation, translation) = rotation_translation(global);
    let r = y_up_to_z_up();
    Pose::new((r * rotation * r.inverse()).normalize(), r * translation)
}

/// A core object pose as a Bevy transform.
pub fn object_transform(pose: &Pose) -> Transform {
    let r = y_up_to_z_up();
    Transform {
        translation: r.inverse() * pose.translation(),
        rotation: (r.inverse() * pose.rotation() * r).normalize(),
        scale: Vec3::ONE,
    }
}

/// An object's bounding volume, given in its Y-up frame, in the core's Z-up object frame.
pub fn object_volume(volume: &Volume) -> Volume {
    match *volume {
        Volume::Cuboid { half_extents: h } => Volume::Cuboid {
            half_extents: Vec3::new(h.x, h.z, h.y),
        },
        sphere => sphere,
    }
}

/// A rotation of the core's world (a tool's frame, say) as Bevy sees it.
pub fn from_core_rotation(rotation: Quat) -> Quat {
    (y_up_to_z_up().inverse() * rotation).normalize()
}

/// The map from an object's Y-up frame (Bevy meshes) to its Z-up frame (the core's).
pub fn object_frame_to_core() -> nerfgrasp::Result<Pose> {
    Pose::new(y_up_to_z_up(), Vec3::ZERO)
}

/// A rigid frame of Bevy's world (a camera, a gripper link) in the core's world: only its
/// world side turns, its own axes stay.
pub fn body_pose(rotation: Quat, translation: Vec3) -> nerfgrasp::Result<Pose> {
    let r = y_up_to_z_up();
    Pose::new((r * rotation).normalize(), r * translation)
}

/// A core rigid frame as a Bevy transform (the inverse of [`body_pose`]).
pub fn body_transform(pose: &Pose) -> Transform {
    Transform {
        translation: from_core_point(pose.translation()),
        rotation: from_core_rotation(pose.rotation()),
        scale: Vec3::ONE,
    }
}

/// The core's Z-up object frame inside an object's Y-up frame: where a shape built in the
/// core's frame (a collider) sits on the object's entity.
pub fn core_object_frame() -> Quat {
    y_up_to_z_up().inverse()
}

/// A camera's camera-to-world pose in the core's world.
pub fn camera_pose(global: &GlobalTransform) -> nerfgrasp::Result<Pose> {
    let (rotation, translation) = rotation_translation(global);
    body_pose(rotation, translation)
}

/// A core camera-to-world pose as a Bevy camera transform (the inverse of [`camera_pose`]).
pub fn camera_transform(pose: &Pose) -> Transform {
    body_transform(pose)
}

/// A core (Z-up) object-frame volume in the object's Y-up frame. The axis swap is its own
/// inverse.
pub fn volume_from_core(volume: &Volume) -> Volume {
    object_volume(volume)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bevy_up_is_core_up_and_poses_round_trip() {
        assert!(to_core_point(Vec3::Y).abs_diff_eq(Vec3::Z, 1e-6));
        assert!(to_core_point(Vec3::X).abs_diff_eq(Vec3::X, 1e-6));
        assert_eq!(
            object_pose(&GlobalTransform::IDENTITY).unwrap().rotation(),
            Quat::IDENTITY
        );
        let t = Transform::from_xyz(0.1, 0.2, -0.3).with_rotation(Quat::from_rotation_y(0.7));
        let pose = object_pose(&GlobalTransform::from(t)).unwrap();
        let back = object_transform(&pose);
        assert!(back.translation.abs_diff_eq(t.translation, 1e-6));
        assert!(back.rotation.angle_between(t.rotation) < 1e-5);
        // A point on the object lands at the same place by either route.
        let local = Vec3::new(0.05, -0.02, 0.01);
        let via_bevy = to_core_point(t.transform_point(local));
        let via_core = pose.transform_point(to_core_point(local));
        assert!(via_core.abs_diff_eq(via_bevy, 1e-6));
    }

    #[test]
    fn a_camera_looks_the_same_way_in_both_worlds() {
        // Bevy camera at +Z looking at the origin (down its −Z).
        let t = Transform::from_xyz(0.0, 0.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y);
        let pose = camera_pose(&GlobalTransform::from(t)).unwrap();
        let forward = pose.transform_vector(-Vec3::Z);
        assert!(forward.abs_diff_eq(to_core_point(-Vec3::Z), 1e-6));
        let up = pose.transform_vector(Vec3::Y);
        assert!(up.abs_diff_eq(Vec3::Z, 1e-6));
        let back = camera_transform(&pose);
        assert!(back.translation.abs_diff_eq(t.translation, 1e-6));
        assert!(back.rotation.angle_between(t.rotation) < 1e-5);
    }
}
