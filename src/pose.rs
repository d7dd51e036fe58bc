//! Rigid poses. Objects and cameras both carry one; constructors refuse anything that is not a
//! rotation plus a translation, because the renderer and the physics assume exactly that.

use glam::{Mat3, Mat4, Quat, Vec3, Vec4};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How far a matrix may stray from orthonormal (per entry of `RᵀR − I`) and still count as rigid.
/// Poses written by other tools in f32 sit near 1e-6; scaled or sheared ones far above this.
pub const RIGIDITY_TOLERANCE: f32 = 1e-3;

/// A rigid transform `x ↦ rotation · x + translation` (for an object: object frame to world).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PoseJson", into = "PoseJson")]
pub struct Pose {
    rotation: Quat,
    translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// No rotation, no translation.
    pub const IDENTITY: Pose = Pose {
        rotation: Quat::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// A pose from a rotation and a translation. The quaternion must be finite and of unit
    /// length within 1e-3 (it is renormalised); the translation finite.
    pub fn new(rotation: Quat, translation: Vec3) -> Result<Self> {
        if !rotation.is_finite() {
            return Err(Error::invalid(
                "rotation",
                format!("not finite: {rotation:?}"),
            ));
        }
        if !translation.is_finite() {
            return Err(Error::invalid(
                "translation",
                format!("not finite: {translation:?}"),
            ));
        }
        let norm = rotation.length();
        if (norm - 1.0).abs() > RIGIDITY_TOLERANCE {
            return Err(Error::invalid(
                "rotation",
                format!("quaternion must have unit length, got length {norm}"),
            ));
        }
        Ok(Pose {
            rotation: rotation / norm,
            translation,
        })
    }

    /// A pure translation.
    pub fn from_translation(translation: Vec3) -> Result<Self> {
        Self::new(Quat::IDENTITY, translation)
    }

    /// A pose from a 4×4 homogeneous matrix; refuses scale, shear, reflection and projective rows.
    pub fn from_matrix(m: Mat4) -> Result<Self> {
        if !m.is_finite() {
            return Err(Error::invalid("matrix", "contains NaN or infinity"));
        }
        let last = m.row(3);
        if (last - Vec4::new(0.0, 0.0, 0.0, 1.0)).abs().max_element() > RIGIDITY_TOLERANCE {
            return Err(Error::invalid(
                "matrix",
                format!("last row must be [0, 0, 0, 1], got {:?}", last.to_array()),
            ));
        }
        let r = Mat3::from_mat4(m);
        let deviation = (r.transpose() * r - Mat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f32, |acc, v| acc.max(v.abs()));
        if deviation > RIGIDITY_TOLERANCE {
            return Err(Error::invalid(
                "matrix",
                format!(
                    "rotation part is not orthonormal (max |RᵀR − I| = {deviation:.2e}): \
                     scale and shear are not allowed in a rigid pose"
                ),
            ));
        }
        if r.determinant() < 0.0 {
            return Err(Error::invalid(
                "matrix",
                "rotation part is a reflection (determinant −1)",
            ));
        }
        Self::new(Quat::from_mat3(&r).normalize(), m.w_axis.truncate())
    }

    /// A camera-style pose at `eye` whose local −Z looks at `target`, local +Y towards `up`.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3) -> Result<Self> {
        let forward = (target - eye).normalize_or_zero();
        let right = forward.cross(up).normalize_or_zero();
        if forward == Vec3::ZERO || right == Vec3::ZERO {
            return Err(Error::invalid(
                "look_at",
                "eye, target and up must not be collinear",
            ));
        }
        let true_up = right.cross(forward);
        let r = Mat3::from_cols(right, true_up, -forward);
        Self::new(Quat::from_mat3(&r).normalize(), eye)
    }

    /// The rotation.
    pub fn rotation(&self) -> Quat {
        self.rotation
    }

    /// The translation.
    pub fn translation(&self) -> Vec3 {
        self.translation
    }

    /// The rotation as a 3 × 3 matrix.
    pub fn rotation_matrix(&self) -> Mat3 {
        Mat3::from_quat(self.rotation)
    }

    /// The pose as a 4 × 4 homogeneous matrix.
    pub fn to_matrix(&self) -> Mat4 {
        Mat4::from_rotation_translation(self.rotation, self.translation)
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let inv = self.rotation.conjugate();
        Pose {
            rotation: inv,
            translation: -(inv * self.translation),
        }
    }

    /// `self ∘ other`: apply `other` first.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: (self.rotation * other.rotation).normalize(),
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Transform a point: rotate, then translate.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// Transform a direction: rotate only.
    pub fn transform_vector(&self, v: Vec3) -> Vec3 {
        self.rotation * v
    }
}

/// Row-major 4×4 matrix as JSON writes it: `[[r00, r01, r02, tx], ...]`.
pub fn matrix_to_rows(m: Mat4) -> [[f32; 4]; 4] {
    let t = m.transpose().to_cols_array_2d();
    [t[0], t[1], t[2], t[3]]
}

/// Inverse of [`matrix_to_rows`].
pub fn matrix_from_rows(rows: [[f32; 4]; 4]) -> Mat4 {
    Mat4::from_cols_array_2d(&rows).transpose()
}

/// JSON forms of a pose: `{"translation": [x,y,z], "rotation": [qx,qy,qz,qw]}` or
/// `{"matrix": [[..4], [..4], [..4], [..4]]}` (row-major). Written in the first form.
#[derive(Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
enum PoseJson {
    Parts {
        translation: [f32; 3],
        #[serde(default = "identity_quat")]
        rotation: [f32; 4],
    },
    Matrix {
        matrix: [[f32; 4]; 4],
    },
}

fn identity_quat() -> [f32; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl TryFrom<PoseJson> for Pose {
    type Error = Error;
    fn try_from(value: PoseJson) -> Result<Self> {
        match value {
            PoseJson::Parts {
                translation,
                rotation,
            } => Pose::new(Quat::from_array(rotation), Vec3::from_array(translation)),
            PoseJson::Matrix { matrix } => Pose::from_matrix(matrix_from_rows(matrix)),
        }
    }
}

impl From<Pose> for PoseJson {
    fn from(p: Pose) -> Self {
        PoseJson::Parts {
            translation: p.translation.to_array(),
            rotation: p.rotation.to_array(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_round_trip_and_inverse() {
        let p = Pose::new(
            Quat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0),
            Vec3::new(1.0, 2.0, 3.0),
        )
        .unwrap();
        let q = Pose::from_matrix(p.to_matrix()).unwrap();
        let x = Vec3::new(0.2, -0.4, 0.9);
        assert!((p.transform_point(x) - q.transform_point(x)).length() < 1e-5);
        assert!((p.inverse().transform_point(p.transform_point(x)) - x).length() < 1e-5);
        let rows = matrix_to_rows(p.to_matrix());
        assert_eq!(rows[3], [0.0, 0.0, 0.0, 1.0]);
        assert!((rows[0][3] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn rejects_non_rigid_and_nan() {
        let scaled = Mat4::from_scale(Vec3::new(1.0, 2.0, 1.0));
        assert!(Pose::from_matrix(scaled).is_err());
        let mirror = Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0));
        assert!(Pose::from_matrix(mirror).is_err());
        let mut nan = Mat4::IDENTITY;
        nan.w_axis.x = f32::NAN;
        assert!(Pose::from_matrix(nan).is_err());
        assert!(Pose::new(Quat::from_xyzw(0.0, 0.0, 0.0, 2.0), Vec3::ZERO).is_err());
        assert!(Pose::new(Quat::IDENTITY, Vec3::new(f32::NAN, 0.0, 0.0)).is_err());
    }

    #[test]
    fn look_at_points_minus_z_at_target() {
        let eye = Vec3::new(0.35, -0.35, 0.25);
        let p = Pose::look_at(eye, Vec3::ZERO, Vec3::Z).unwrap();
        let forward = p.transform_vector(-Vec3::Z);
        assert!((forward - (-eye).normalize()).length() < 1e-6);
        assert!(
            p.transform_vector(Vec3::Y).z > 0.0,
            "camera +Y leans to world up"
        );
    }

    #[test]
    fn json_accepts_both_forms() {
        let a: Pose = serde_json::from_str(r#"{"translation":[1,2,3]}"#).unwrap();
        assert_eq!(a.translation(), Vec3::new(1.0, 2.0, 3.0));
        let b: Pose =
            serde_json::from_str(r#"{"matrix":[[1,0,0,1],[0,1,0,2],[0,0,1,3],[0,0,0,1]]}"#)
                .unwrap();
        assert!((b.translation() - a.translation()).length() < 1e-6);
        let text = serde_json::to_string(&a).unwrap();
        let back: Pose = serde_json::from_str(&text).unwrap();
        assert_eq!(back, a);
        assert!(
            serde_json::from_str::<Pose>(r#"{"matrix":[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#)
                .is_err()
        );
    }
}
