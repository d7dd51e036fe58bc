//! The scene representation of the paper: each object is a tuple (pose, bounding volume, latent
//! code); a scene is a list of them over a background colour.

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pose::Pose;

/// The bounding volume an object's field lives in, in the object frame (centred at its origin).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "VolumeJson", into = "VolumeJson")]
pub enum Volume {
    /// An oriented box with the given half extents along the object's x, y, z axes.
    Cuboid {
        /// Half the box's size along x, y and z, metres.
        half_extents: Vec3,
    },
    /// A sphere of the given radius.
    Sphere {
        /// Radius, metres.
        radius: f32,
    },
}

impl Volume {
    /// A box; every half extent must be finite and positive.
    pub fn cuboid(half_extents: Vec3) -> Result<Self> {
        for (axis, v) in ["x", "y", "z"].iter().zip(half_extents.to_array()) {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    "half_extents",
                    format!("{axis} must be a positive finite length in metres, got {v}"),
                ));
            }
        }
        Ok(Volume::Cuboid { half_extents })
    }

    /// A sphere; the radius must be finite and positive.
    pub fn sphere(radius: f32) -> Result<Self> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(Error::invalid(
                "radius",
                format!("must be a positive finite length in metres, got {radius}"),
            ));
        }
        Ok(Volume::Sphere { radius })
    }

    /// Half extents of the axis-aligned box (object frame) that encloses the volume.
    pub fn bounding_half_extents(&self) -> Vec3 {
        match *self {
            Volume::Cuboid { half_extents } => half_extents,
            Volume::Sphere { radius } => Vec3::splat(radius),
        }
    }

    /// Whether an object-frame point lies inside (boundary included).
    pub fn contains(&self, p: Vec3) -> bool {
        match *self {
            Volume::Cuboid { half_extents } => p.abs().cmple(half_extents).all(),
            Volume::Sphere { radius } => p.length_squared() <= radius * radius,
        }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum VolumeJson {
    Box { half_extents: [f32; 3] },
    Sphere { radius: f32 },
}

impl TryFrom<VolumeJson> for Volume {
    type Error = Error;
    fn try_from(v: VolumeJson) -> Result<Self> {
        match v {
            VolumeJson::Box { half_extents } => Volume::cuboid(Vec3::from_array(half_extents)),
            VolumeJson::Sphere { radius } => Volume::sphere(radius),
        }
    }
}

impl From<Volume> for VolumeJson {
    fn from(v: Volume) -> Self {
        match v {
            Volume::Cuboid { half_extents } => VolumeJson::Box {
                half_extents: half_extents.to_array(),
            },
            Volume::Sphere { radius } => VolumeJson::Sphere { radius },
        }
    }
}

/// One object: where it is, the volume its field fills, and the code that says what it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeuralObject {
    /// A name for people and scripts; need not be unique for rendering.
    #[serde(default)]
    pub name: String,
    /// Object frame to world.
    pub pose: Pose,
    /// The bounding volume in the object frame.
    pub volume: Volume,
    /// The latent code; its length must match the decoder's `latent_dim`.
    pub latent: Vec<f32>,
}

impl NeuralObject {
    /// An object; the latent must be finite (volume and pose are valid by construction).
    pub fn new(
        name: impl Into<String>,
        pose: Pose,
        volume: Volume,
        latent: Vec<f32>,
    ) -> Result<Self> {
        let object = NeuralObject {
            name: name.into(),
            pose,
            volume,
            latent,
        };
        object.validate()?;
        Ok(object)
    }

    fn validate(&self) -> Result<()> {
        if let Some(i) = self.latent.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                format!("latent[{i}]"),
                format!("must be finite, got {}", self.latent[i]),
            ));
        }
        Ok(())
    }
}

/// A scene: objects over a background colour (linear RGB in [0, 1]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Background colour, linear RGB in [0, 1] (default white).
    #[serde(default = "white")]
    pub background: [f32; 3],
    /// The objects.
    pub objects: Vec<NeuralObject>,
}

fn white() -> [f32; 3] {
    [1.0, 1.0, 1.0]
}

impl Scene {
    /// A scene, validated.
    pub fn new(background: [f32; 3], objects: Vec<NeuralObject>) -> Result<Self> {
        let scene = Scene {
            background,
            objects,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Checks what serde cannot: background range, finite latents, one latent length for all.
    pub fn validate(&self) -> Result<()> {
        if let Some(c) = self.background.iter().find(|c| !(0.0..=1.0).contains(*c)) {
            return Err(Error::invalid(
                "background",
                format!("colour channels must lie in [0, 1], got {c}"),
            ));
        }
        for (i, object) in self.objects.iter().enumerate() {
            object
                .validate()
                .map_err(|e| e.within(&format!("objects[{i}]")))?;
        }
        if let Some(first) = self.objects.first() {
            let len = first.latent.len();
            if let Some((i, o)) = self
                .objects
                .iter()
                .enumerate()
                .find(|(_, o)| o.latent.len() != len)
            {
                return Err(Error::invalid(
                    format!("objects[{i}].latent"),
                    format!(
                        "has {} values but objects[0].latent has {len}",
                        o.latent.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Check the latents against the decoder's latent size.
    pub fn check_latent_dim(&self, latent_dim: usize) -> Result<()> {
        for (i, o) in self.objects.iter().enumerate() {
            if o.latent.len() != latent_dim {
                return Err(Error::invalid(
                    format!("objects[{i}].latent"),
                    format!(
                        "has {} values, the decoder expects latent_dim = {latent_dim}",
                        o.latent.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Load a scene from JSON; errors carry the file, line, column and field.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let scene: Scene = crate::io::load_json(path)?;
        scene.validate().map_err(|e| e.in_file(path))?;
        Ok(scene)
    }

    /// Parse a scene from JSON text (`origin` names it in errors).
    pub fn from_json(origin: impl AsRef<Path>, text: &str) -> Result<Self> {
        let scene: Scene = crate::io::parse_json(origin.as_ref(), text)?;
        scene.validate().map_err(|e| e.in_file(origin))?;
        Ok(scene)
    }

    /// Save as pretty JSON, atomically.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::save_json(path, self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;

    fn sample_scene() -> Scene {
        let a = NeuralObject::new(
            "a",
            Pose::new(Quat::from_rotation_z(0.7), Vec3::new(0.1, 0.0, 0.05)).unwrap(),
            Volume::cuboid(Vec3::new(0.15, 0.06, 0.06)).unwrap(),
            vec![0.25, -1.5, 3.0],
        )
        .unwrap();
        let b = NeuralObject::new(
            "b",
            Pose::from_translation(Vec3::new(-0.2, 0.1, 0.0)).unwrap(),
            Volume::sphere(0.08).unwrap(),
            vec![0.0, 1e-8, -7.0],
        )
        .unwrap();
        Scene::new([0.1, 0.2, 0.3], vec![a, b]).unwrap()
    }

    #[test]
    fn json_round_trip_is_exact() {
        let scene = sample_scene();
        let text = serde_json::to_string_pretty(&scene).unwrap();
        let back = Scene::from_json("mem.json", &text).unwrap();
        assert_eq!(back, scene);
    }

    #[test]
    fn constructors_reject_bad_extents() {
        assert!(Volume::cuboid(Vec3::new(0.1, 0.0, 0.1)).is_err());
        assert!(Volume::cuboid(Vec3::new(0.1, -0.2, 0.1)).is_err());
        assert!(Volume::cuboid(Vec3::new(f32::NAN, 0.2, 0.1)).is_err());
        assert!(Volume::sphere(0.0).is_err());
        assert!(Volume::sphere(f32::INFINITY).is_err());
        assert!(Volume::sphere(0.3).is_ok());
    }

    #[test]
    fn json_errors_name_the_field_and_line() {
        let text = r#"{
  "objects": [
    {"pose": {"translation": [0, 0, 0]},
     "volume": {"box": {"half_extents": [0.1, 0.0, 0.1]}},
     "latent": [0.0]}
  ]
}"#;
        let err = Scene::from_json("s.json", text).unwrap_err().to_string();
        assert!(err.starts_with("s.json:4:"), "{err}");
        assert!(err.contains("objects[0].volume"), "{err}");
        assert!(err.contains("positive"), "{err}");

        let nan = r#"{"objects": [{"pose": {"matrix": [[1,0,0,0],[0,1,0,0],[0,0,2,0],[0,0,0,1]]},
            "volume": {"sphere": {"radius": 0.1}}, "latent": []}]}"#;
        let err = Scene::from_json("s.json", nan).unwrap_err().to_string();
        assert!(err.contains("objects[0].pose"), "{err}");
        assert!(err.contains("orthonormal"), "{err}");

        let mismatch = r#"{"objects": [
            {"pose": {"translation": [0,0,0]}, "volume": {"sphere": {"radius": 0.1}}, "latent": [1]},
            {"pose": {"translation": [0,0,0]}, "volume": {"sphere": {"radius": 0.1}}, "latent": [1, 2]}]}"#;
        let err = Scene::from_json("s.json", mismatch)
            .unwrap_err()
            .to_string();
        assert!(err.contains("objects[1].latent"), "{err}");
    }

    #[test]
    fn latent_dimension_is_checked_against_the_decoder() {
        let scene = sample_scene();
        assert!(scene.check_latent_dim(3).is_ok());
        let err = scene.check_latent_dim(64).unwrap_err().to_string();
        assert!(err.contains("latent_dim = 64"), "{err}");
    }
}
