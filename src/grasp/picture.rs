//! Pictures of grasps: the object and the gripper's visual meshes at a moment of a trial, drawn
//! by the ground-truth ray tracer.

use std::sync::Arc;

use glam::Vec3;

use super::gripper::Gripper;
use super::trial::TrialState;
use crate::camera::{Camera, Intrinsics};
use crate::data::groundtruth::{GtImage, GtScene, Instance, Lighting};
use crate::error::Result;
use crate::mesh::TriMesh;
use crate::pose::Pose;

/// A camera `distance` from the tool centre, looking across the hand (perpendicular to the
/// approach and closing axes) from the side where less of the object is, so the palm and both
/// fingers show beside the gripped part.
pub fn grasp_camera(
    gripper: &Gripper,
    state: &TrialState,
    size: u32,
    distance: f32,
) -> Result<Camera> {
    let tcp = state.palm.compose(&gripper.tcp);
    let centre = tcp.translation();
    let closing = tcp.transform_vector(Vec3::X);
    let approach = tcp.transform_vector(Vec3::Z);
    let side = approach.cross(closing).normalize_or(Vec3::Y);
    let towards_object = state.object.translation() - centre;
    let side = if side.dot(towards_object) > 0.0 {
        -side
    } else {
        side
    };
    let view = (side - 0.3 * approach).normalize();
    let up = if view.cross(Vec3::Z).length() > 1e-3 {
        Vec3::Z
    } else {
        Vec3::Y
    };
    Camera::look_at(
        Intrinsics::from_fov_x(size, size, 0.6911)?,
        centre + view * distance,
        centre,
        up,
    )
}

/// Render the object mesh and the gripper at `state`.
pub fn render_state(
    gripper: &Gripper,
    object: Arc<TriMesh>,
    state: &TrialState,
    camera: &Camera,
    spp: u32,
) -> Result<GtImage> {
    let poses = gripper.link_poses(&state.palm, state.q);
    let mut instances = vec![Instance::new(object, state.object)];
    for (link, mesh) in gripper.link_meshes()? {
        if let Some(pose) = poses.get(&link) {
            instances.push(Instance::new(mesh, *pose));
        }
    }
    let scene = GtScene {
        instances,
        ground: None,
        lighting: Lighting::default(),
    };
    Ok(scene.render(camera, spp))
}

/// The open gripper at a grasp's tool-centre pose, with the object at `object`.
pub fn open_at(gripper: &Gripper, tcp: &Pose, object: Pose) -> TrialState {
    TrialState {
        palm: gripper.palm_pose(tcp),
        q: [gripper.fingers[0].upper, gripper.fingers[1].upper],
        object,
    }
}

/// Same-sized images side by side over white, as one RGB8 picture `(width, height, pixels)`.
pub fn strip(images: &[GtImage]) -> (u32, u32, Vec<u8>) {
    let (w, h) = images
        .first()
        .map_or((0, 0), |i| (i.width as usize, i.height as usize));
    let total = w * images.len();
    let mut pixels = vec![255u8; total * h * 3];
    for (k, image) in images.iter().enumerate() {
        for y in 0..h {
            for x in 0..w {
                let p = image.rgba[y * w + x];
                let dst = 3 * (y * total + k * w + x);
                for c in 0..3 {
                    pixels[dst + c] =
                        ((p[c] * p[3] + (1.0 - p[3])).clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
    }
    (total as u32, h as u32, pixels)
}
