//! `transforms.json` as NeRF, instant-ngp and nerfstudio write it: shared intrinsics at the top
//! (`camera_angle_x`, or `fl_x fl_y cx cy w h`), per-frame overrides allowed, and
//! `frames[].file_path` plus `frames[].transform_matrix` (camera to world, OpenGL axes).
//! Unknown fields are kept and written back, so files from other tools survive a round trip.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::{Camera, Intrinsics, MAX_IMAGE_SIDE, focal_from_fov};
use crate::error::{Error, Result};
use crate::pose::{Pose, matrix_from_rows, matrix_to_rows};

/// One view: the image it refers to and the camera that took it.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// As written in the file, relative to the file's folder (NeRF-synthetic omits ".png").
    pub file_path: String,
    /// The file's intrinsics (the frame's own where it overrides them) at its `transform_matrix`.
    pub camera: Camera,
    /// Other per-frame fields (`mask_path`, `depth_file_path`, ...), kept verbatim.
    pub extra: Map<String, Value>,
}

/// A parsed `transforms.json`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Transforms {
    /// The views, in the file's order.
    pub frames: Vec<Frame>,
    /// Other top-level fields (`aabb_scale`, ...), kept verbatim.
    pub extra: Map<String, Value>,
}

/// Intrinsic fields that may appear at the top level or in a frame.
#[derive(Clone, Default, Serialize, Deserialize)]
struct RawIntrinsics {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_angle_x: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_angle_y: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fl_x: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fl_y: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cx: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cy: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    w: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    h: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_model: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k3: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    k4: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    p1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    p2: Option<f64>,
}

impl RawIntrinsics {
    /// Frame values override shared ones field by field.
    fn overlay(&self, frame: &RawIntrinsics) -> RawIntrinsics {
        RawIntrinsics {
            camera_angle_x: frame.camera_angle_x.or(self.camera_angle_x),
            camera_angle_y: frame.camera_angle_y.or(self.camera_angle_y),
            fl_x: frame.fl_x.or(self.fl_x),
            fl_y: frame.fl_y.or(self.fl_y),
            cx: frame.cx.or(self.cx),
            cy: frame.cy.or(self.cy),
            w: frame.w.or(self.w),
            h: frame.h.or(self.h),
            camera_model: frame.camera_model.clone().or(self.camera_model.clone()),
            k1: frame.k1.or(self.k1),
            k2: frame.k2.or(self.k2),
            k3: frame.k3.or(self.k3),
            k4: frame.k4.or(self.k4),
            p1: frame.p1.or(self.p1),
            p2: frame.p2.or(self.p2),
        }
    }

    /// Resolve to pixel intrinsics; `image_size` is asked for only when `w`/`h` are absent.
    fn resolve(&self, image_size: impl FnOnce() -> Result<(u32, u32)>) -> Result<Intrinsics> {
        if let Some(model) = &self.camera_model
            && !matches!(model.as_str(), "PINHOLE" | "SIMPLE_PINHOLE" | "OPENCV")
        {
            return Err(Error::invalid(
                "camera_model",
                format!("only pinhole cameras are supported, got {model:?}"),
            ));
        }
        for (name, v) in [
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("p1", self.p1),
            ("p2", self.p2),
        ] {
            if v.is_some_and(|v| v != 0.0) {
                return Err(Error::invalid(
                    name,
                    "lens distortion is not supported: undistort the images first",
                ));
            }
        }
        let (w, h) = match (self.w, self.h) {
            (Some(w), Some(h)) => (pixel_count("w", w)?, pixel_count("h", h)?),
            _ => image_size()?,
        };
        let fx = match (self.fl_x, self.camera_angle_x) {
            (Some(f), _) => f as f32,
            (None, Some(a)) => focal_from_fov(w, field_of_view("camera_angle_x", a)?),
            (None, None) => {
                return Err(Error::invalid(
                    "fl_x",
                    "give fl_x (pixels) or camera_angle_x (radians)",
                ));
            }
        };
        let fy = match (self.fl_y, self.camera_angle_y) {
            (Some(f), _) => f as f32,
            (None, Some(a)) => focal_from_fov(h, field_of_view("camera_angle_y", a)?),
            (None, None) => fx,
        };
        Intrinsics::new(
            w,
            h,
            fx,
            fy,
            self.cx.map_or(w as f32 / 2.0, |v| v as f32),
            self.cy.map_or(h as f32 / 2.0, |v| v as f32),
        )
    }

    fn from_intrinsics(k: &Intrinsics) -> Self {
        RawIntrinsics {
            camera_angle_x: Some(2.0 * (0.5 * k.width as f64 / k.fx as f64).atan()),
            fl_x: Some(k.fx as f64),
            fl_y: Some(k.fy as f64),
            cx: Some(k.cx as f64),
            cy: Some(k.cy as f64),
            w: Some(k.width as f64),
            h: Some(k.height as f64),
            ..Default::default()
        }
    }
}

/// An image side from the file: a whole number of pixels, 1 to [`MAX_IMAGE_SIDE`].
fn pixel_count(name: &str, v: f64) -> Result<u32> {
    if v.fract() == 0.0 && v >= 1.0 && v <= f64::from(MAX_IMAGE_SIDE) {
        Ok(v as u32)
    } else {
        Err(Error::invalid(
            name,
            format!("must be a whole number of pixels from 1 to {MAX_IMAGE_SIDE}, got {v}"),
        ))
    }
}

/// A field of view from the file, in (0, π) radians: outside it the tangent gives no lens.
fn field_of_view(name: &str, v: f64) -> Result<f32> {
    if v.is_finite() && v > 0.0 && v < std::f64::consts::PI {
        Ok(v as f32)
    } else {
        Err(Error::invalid(
            name,
            format!("must lie in (0, π) radians, got {v}"),
        ))
    }
}

#[derive(Deserialize, Serialize)]
struct RawFrame {
    file_path: String,
    transform_matrix: [[f32; 4]; 4],
    #[serde(flatten)]
    intrinsics: RawIntrinsics,
    #[serde(flatten)]
    extra: Map<String, Value>,
}

#[derive(Deserialize, Serialize)]
struct RawTransforms {
    #[serde(flatten)]
    intrinsics: RawIntrinsics,
    frames: Vec<RawFrame>,
    #[serde(flatten)]
    extra: Map<String, Value>,
}

impl Transforms {
    /// Load `transforms.json`. Where `w`/`h` are absent (as in NeRF-synthetic), the size is read
    /// from each frame's image header.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let raw: RawTransforms = crate::io::load_json(path)?;
        let folder = path.parent().unwrap_or(Path::new("")).to_path_buf();
        let frames = raw
            .frames
            .into_iter()
            .enumerate()
            .map(|(i, f)| {
                let field = format!("frames[{i}]");
                let shared = raw.intrinsics.overlay(&f.intrinsics);
                let intrinsics = shared
                    .resolve(|| image_size(&folder, &f.file_path))
                    .map_err(|e| e.within(&field).in_file(path))?;
                let pose = Pose::from_matrix(matrix_from_rows(f.transform_matrix))
                    .map_err(|e| e.within(&format!("{field}.transform_matrix")).in_file(path))?;
                Ok(Frame {
                    file_path: f.file_path,
                    camera: Camera::new(intrinsics, pose),
                    extra: f.extra,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Transforms {
            frames,
            extra: raw.extra,
        })
    }

    /// Write the file atomically. Intrinsics shared by every frame go to the top level (with
    /// `camera_angle_x` for tools that read only that); differing ones go into each frame.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let first = self.frames.first().map(|f| f.camera.intrinsics);
        let shared = first.filter(|k| self.frames.iter().all(|f| f.camera.intrinsics == *k));
        let raw = RawTransforms {
            intrinsics: shared
                .as_ref()
                .map(RawIntrinsics::from_intrinsics)
                .unwrap_or_default(),
            frames: self
                .frames
                .iter()
                .map(|f| RawFrame {
                    file_path: f.file_path.clone(),
                    transform_matrix: matrix_to_rows(f.camera.camera_to_world.to_matrix()),
                    intrinsics: if shared.is_some() {
                        RawIntrinsics::default()
                    } else {
                        RawIntrinsics::from_intrinsics(&f.camera.intrinsics)
                    },
                    extra: f.extra.clone(),
                })
                .collect(),
            extra: self.extra.clone(),
        };
        crate::io::save_json(path, &raw)
    }

    /// The frame at `index`, or an error naming the valid range.
    pub fn frame(&self, index: usize) -> Result<&Frame> {
        self.frames.get(index).ok_or_else(|| {
            Error::invalid(
                "frames",
                format!(
                    "frame {index} requested but the file has {} frames",
                    self.frames.len()
                ),
            )
        })
    }

    /// Where a frame's image is on disk, given the folder of the `transforms.json`.
    pub fn image_path(folder: &Path, file_path: &str) -> PathBuf {
        let direct = folder.join(file_path);
        if direct.extension().is_none() && !direct.exists() {
            direct.with_extension("png")
        } else {
            direct
        }
    }
}

/// The size in an image's header, read without decoding it (and refused past the caps).
fn image_size(folder: &Path, file_path: &str) -> Result<(u32, u32)> {
    let image = Transforms::image_path(folder, file_path);
    // The error names the image's path.
    crate::io::image_dimensions(&image).map_err(|e| {
        Error::invalid(
            "w/h",
            format!("absent, and the image size could not be read: {e}"),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn temp_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-tf-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// A NeRF-synthetic style file: `camera_angle_x` only, no w/h, paths without extension.
    #[test]
    fn loads_nerf_synthetic_and_rays_follow_the_convention() {
        let dir = temp_dir("synthetic");
        std::fs::create_dir_all(dir.join("train")).unwrap();
        image::RgbaImage::new(40, 30)
            .save(dir.join("train/r_0.png"))
            .unwrap();
        // Camera 4 m up the +Z axis looking down at the origin, image +Y along world +Y.
        let text = r#"{
            "camera_angle_x": 0.6911112070083618,
            "frames": [{
                "file_path": "./train/r_0",
                "rotation": 0.012566370614359171,
                "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]
            }]
        }"#;
        std::fs::write(dir.join("transforms.json"), text).unwrap();
        let t = Transforms::load(dir.join("transforms.json")).unwrap();
        let cam = t.frame(0).unwrap().camera;
        assert_eq!((cam.intrinsics.width, cam.intrinsics.height), (40, 30));
        let f = 20.0 / (0.6911112f32 / 2.0).tan();
        assert!((cam.intrinsics.fx - f).abs() < 1e-3);
        assert_eq!(cam.intrinsics.cx, 20.0);
        // The ray through the pixel right of centre on the top row goes to +x, +y, -z.
        let (o, d) = cam.pixel_ray(20, 0);
        assert_eq!(o, Vec3::new(0.0, 0.0, 4.0));
        assert!(d.x > 0.0 && d.y > 0.0 && d.z < 0.0, "{d}");
        let expected = Vec3::new(0.5 / f, (15.0 - 0.5) / f, -1.0).normalize();
        assert!((d - expected).length() < 1e-6);
        // Unknown frame fields survive.
        assert!(t.frames[0].extra.contains_key("rotation"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn loads_explicit_intrinsics_and_round_trips() {
        let dir = temp_dir("explicit");
        let text = r#"{
            "fl_x": 100.5, "fl_y": 101.5, "cx": 31.0, "cy": 33.0, "w": 64, "h": 66,
            "aabb_scale": 4,
            "frames": [
              {"file_path": "images/0.png", "transform_matrix": [[0,0,1,1],[1,0,0,0],[0,1,0,0.2],[0,0,0,1]]},
              {"file_path": "images/1.png", "fl_x": 90.0, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,1],[0,0,0,1]]}
            ]
        }"#;
        std::fs::write(dir.join("transforms.json"), text).unwrap();
        let t = Transforms::load(dir.join("transforms.json")).unwrap();
        assert_eq!(t.frames[0].camera.intrinsics.fx, 100.5);
        assert_eq!(t.frames[1].camera.intrinsics.fx, 90.0);
        assert_eq!(t.frames[1].camera.intrinsics.fy, 101.5);
        t.save(dir.join("out.json")).unwrap();
        let back = Transforms::load(dir.join("out.json")).unwrap();
        assert_eq!(back.frames.len(), 2);
        for (a, b) in t.frames.iter().zip(&back.frames) {
            assert_eq!(a.camera.intrinsics, b.camera.intrinsics);
            let (o1, d1) = a.camera.pixel_ray(5, 7);
            let (o2, d2) = b.camera.pixel_ray(5, 7);
            assert!((o1 - o2).length() < 1e-6 && (d1 - d2).length() < 1e-6);
        }
        assert_eq!(back.extra.get("aabb_scale"), Some(&Value::from(4)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_files_are_errors_with_location() {
        let dir = temp_dir("bad");
        let write = |text: &str| {
            std::fs::write(dir.join("t.json"), text).unwrap();
            Transforms::load(dir.join("t.json"))
                .unwrap_err()
                .to_string()
        };
        let e = write(
            r#"{"camera_angle_x": 0.7, "frames": [{"file_path": "missing", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#,
        );
        assert!(e.contains("frames[0]") && e.contains("image size"), "{e}");
        let e = write(
            r#"{"fl_x": 10, "w": 8, "h": 8, "frames": [{"file_path": "a", "transform_matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#,
        );
        assert!(e.contains("frames[0].transform_matrix"), "{e}");
        let e = write(
            r#"{"fl_x": 10, "w": 8, "h": 8, "k1": 0.1, "frames": [{"file_path": "a", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#,
        );
        assert!(
            e.contains("frames[0].k1") && e.contains("distortion"),
            "{e}"
        );
        let e = write(r#"{"fl_x": 10, "w": 8, "h": 8, "frames": [{"file_path": "a"}]}"#);
        assert!(e.contains("t.json:1:"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Sizes past the caps, fields of view outside (0, π) and non-finite numbers are refused
    /// where the file is read, naming the file and the field, before any ray is allocated.
    #[test]
    fn sizes_angles_and_numbers_are_bounded() {
        let dir = temp_dir("bounds");
        let load = |top: &str| {
            let text = format!(
                r#"{{{top}, "frames": [{{"file_path": "a", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}]}}"#
            );
            std::fs::write(dir.join("t.json"), text).unwrap();
            Transforms::load(dir.join("t.json")).map_err(|e| e.to_string())
        };
        let e = load(r#""fl_x": 10, "w": 4294967295, "h": 4294967295"#).unwrap_err();
        assert!(
            e.contains("t.json") && e.contains("frames[0].w") && e.contains("8192"),
            "{e}"
        );
        let e = load(r#""fl_x": 10, "w": 8192, "h": 8192"#).unwrap_err();
        assert!(e.contains("frames[0].w/h") && e.contains("pixels"), "{e}");
        assert!(load(r#""fl_x": 10, "w": 64, "h": 64"#).is_ok());
        // 2π + 0.5 has a positive tangent, and was once taken for a 0.5 rad lens.
        let e = load(r#""camera_angle_x": 6.7831, "w": 64, "h": 64"#).unwrap_err();
        assert!(e.contains("frames[0].camera_angle_x"), "{e}");
        let e =
            load(r#""camera_angle_x": 0.7, "camera_angle_y": 0, "w": 64, "h": 64"#).unwrap_err();
        assert!(e.contains("frames[0].camera_angle_y"), "{e}");
        let e = load(r#""fl_x": 1e300, "w": 64, "h": 64"#).unwrap_err();
        assert!(e.contains("frames[0].fl_x"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A 59-byte PNG whose header claims 100000² pixels: without `w`/`h` the size is read from
    /// the header, which is refused before anything is decoded or allocated.
    #[test]
    fn a_huge_image_header_is_refused() {
        let dir = temp_dir("huge");
        std::fs::write(
            dir.join("a.png"),
            crate::io::tests::png_claiming(100_000, 100_000),
        )
        .unwrap();
        let text = r#"{"camera_angle_x": 0.7, "frames": [{"file_path": "a", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}"#;
        std::fs::write(dir.join("t.json"), text).unwrap();
        let e = Transforms::load(dir.join("t.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("frames[0].w/h") && e.contains("a.png") && e.contains("8192"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
