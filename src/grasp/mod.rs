//! Grasps: the parallel-jaw gripper model, physics trials that score a grasp, antipodal
//! candidates, and the annotation job that labels a dataset with physics-scored grasps.
//!
//! A grasp is the tool-centre pose of the paper: position `p` and rotation `R = [b, a×b, a]`,
//! where `a` is the approach direction and `b` the closing axis (towards the gripper's left
//! finger), both in the object's frame.

pub mod annotate;
pub mod candidates;
pub mod clutter;
pub mod filter;
pub mod gripper;
pub mod hand;
pub mod pick_place;
pub mod picture;
pub mod planner;
pub mod propose;
pub mod refine;
pub mod rehearsal;
pub mod sensitivity;
pub mod surface;
pub mod trial;

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pose::Pose;

/// Most perturbed trials per grasp score (the paper's N is 50): each is a physics simulation,
/// so this bounds the time one score may take (flags, scripts).
pub const MAX_TRIALS: usize = 1000;

/// A count of trials per grasp read from a configuration: 1 to [`MAX_TRIALS`], else an error
/// naming `field`.
pub fn validate_trials(field: &str, trials: usize) -> Result<()> {
    if (1..=MAX_TRIALS).contains(&trials) {
        return Ok(());
    }
    Err(Error::invalid(
        field,
        format!("{trials} is not in 1..={MAX_TRIALS}"),
    ))
}

/// Most antipodal candidates drawn per object when annotating (the default is 200).
pub const MAX_CANDIDATES: usize = 10_000;

/// Most cells per side of a grasp-proposal grid, the limit `propose` enforces: proposals are
/// decoded at every cell of every object's grid (flags, scripts).
pub const MAX_PROPOSAL_GRID: usize = 256;

/// One grasp on an object (object frame), with its physics score.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GraspJson", into = "GraspJson")]
pub struct Grasp {
    /// Tool centre point.
    pub position: Vec3,
    /// Columns: closing axis b, a×b, approach a.
    pub rotation: Mat3,
    /// Width of the object between the fingers at this grasp, metres.
    pub width: f32,
    /// Fraction of perturbed trials in which the object stayed in the gripper.
    pub score: f32,
}

impl Grasp {
    /// The tool-centre pose.
    pub fn pose(&self) -> Result<Pose> {
        Pose::new(
            glam::Quat::from_mat3(&self.rotation).normalize(),
            self.position,
        )
    }

    /// The approach direction a (the rotation's third column).
    pub fn approach(&self) -> Vec3 {
        self.rotation.z_axis
    }

    /// The closing axis b (the rotation's first column).
    pub fn closing_axis(&self) -> Vec3 {
        self.rotation.x_axis
    }

    /// The same grasp on an object moved by `pose` (object frame to world).
    pub fn transformed(&self, pose: &Pose) -> Grasp {
        Grasp {
            position: pose.transform_point(self.position),
            rotation: pose.rotation_matrix() * self.rotation,
            ..*self
        }
    }
}

/// JSON form: `rotation` as three rows.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct GraspJson {
    position: [f32; 3],
    rotation: [[f32; 3]; 3],
    width: f32,
    score: f32,
}

impl TryFrom<GraspJson> for Grasp {
    type Error = Error;
    fn try_from(g: GraspJson) -> Result<Self> {
        let rotation = Mat3::from_cols_array_2d(&g.rotation).transpose();
        let deviation = (rotation.transpose() * rotation - Mat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f32, |m, v| m.max(v.abs()));
        if !rotation.is_finite() || deviation > 1e-3 || rotation.determinant() < 0.0 {
            return Err(Error::invalid(
                "rotation",
                "must be a rotation matrix (orthonormal, determinant +1)",
            ));
        }
        if !Vec3::from_array(g.position).is_finite() {
            return Err(Error::invalid("position", "must be finite"));
        }
        if !(g.width.is_finite() && g.width >= 0.0) {
            return Err(Error::invalid(
                "width",
                format!("must be a non-negative length, got {}", g.width),
            ));
        }
        if !(0.0..=1.0).contains(&g.score) {
            return Err(Error::invalid(
                "score",
                format!("must lie in [0, 1], got {}", g.score),
            ));
        }
        Ok(Grasp {
            position: Vec3::from_array(g.position),
            rotation,
            width: g.width,
            score: g.score,
        })
    }
}

impl From<Grasp> for GraspJson {
    fn from(g: Grasp) -> Self {
        let r = g.rotation.transpose().to_cols_array_2d();
        GraspJson {
            position: g.position.to_array(),
            rotation: r,
            width: g.width,
            score: g.score,
        }
    }
}

/// The rotation of a grasp from its closing axis `b` and approach `a` (orthonormalised).
pub fn grasp_frame(closing: Vec3, approach: Vec3) -> Mat3 {
    let a = approach.normalize();
    let b = (closing - a * a.dot(closing)).normalize();
    Mat3::from_cols(b, a.cross(b), a)
}

/// The largest spacing of the poses an approach is judged at, metres.
pub const APPROACH_STEP: f32 = 0.01;

/// `pose` and the poses it passes on a straight approach along `approach` from `distance`
/// back, evenly at most [`APPROACH_STEP`] apart, nearest first: where the open gripper is
/// judged on its way in (the filter, the pick and place's refusal, the clutter trial).
pub fn approach_path(pose: &Pose, approach: Vec3, distance: f32) -> Vec<Pose> {
    let stops = (distance / APPROACH_STEP).ceil().max(0.0) as usize;
    (0..=stops)
        .map(|k| {
            let back = distance * k as f32 / stops.max(1) as f32;
            Pose::from_translation(-approach * back)
                .expect("a finite approach")
                .compose(pose)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip_and_validation() {
        let g = Grasp {
            position: Vec3::new(0.1, 0.0, -0.2),
            rotation: grasp_frame(Vec3::X, Vec3::new(0.0, 0.3, 1.0)),
            width: 0.04,
            score: 0.5,
        };
        let text = serde_json::to_string(&g).unwrap();
        let back: Grasp = serde_json::from_str(&text).unwrap();
        assert!((back.rotation - g.rotation).abs_diff_eq(Mat3::ZERO, 1e-6));
        assert_eq!(back.position, g.position);
        assert!(
            serde_json::from_str::<Grasp>(
                r#"{"position":[0,0,0],"rotation":[[2,0,0],[0,1,0],[0,0,1]],"width":0,"score":0}"#
            )
            .is_err()
        );
        assert!(
            serde_json::from_str::<Grasp>(
                r#"{"position":[0,0,0],"rotation":[[1,0,0],[0,1,0],[0,0,1]],"width":0,"score":3}"#
            )
            .is_err()
        );
        let moved = g.transformed(&Pose::from_translation(Vec3::X).unwrap());
        assert!((moved.position - Vec3::new(1.1, 0.0, -0.2)).length() < 1e-6);
    }
}
