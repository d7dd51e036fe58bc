//! Pinhole cameras in the NeRF-synthetic (OpenGL) convention: the camera looks along its local
//! −Z with +Y up and +X right, and pixel centres sit at +0.5.

mod transforms;

pub use transforms::{Frame, Transforms};

use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pose::{Pose, matrix_from_rows, matrix_to_rows};

/// Largest image side, in pixels, anywhere an image size enters (camera JSON,
/// `transforms.json`, PNG headers, flags, scripts): rays, renders and images are sized from it.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Most pixels in one image (16 Mi, 4096²): one ray per pixel is then about 400 MB, and every
/// buffer sized from an image stays within a few GB.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 24;

/// Refuse a `width`×`height` image that is empty or past [`MAX_IMAGE_SIDE`] or
/// [`MAX_IMAGE_PIXELS`]; the caller names the field.
pub fn check_image_size(width: u32, height: u32) -> std::result::Result<(), String> {
    if width == 0 || height == 0 {
        return Err(format!("image size must be non-zero, got {width}×{height}"));
    }
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(format!(
            "image size {width}×{height} is past the limit of {MAX_IMAGE_SIDE} pixels a side"
        ));
    }
    if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
        return Err(format!(
            "image size {width}×{height} is past the limit of {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    Ok(())
}

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f32,
    /// Vertical focal length, pixels.
    pub fy: f32,
    /// Principal point's column, pixels from the image's left edge.
    pub cx: f32,
    /// Principal point's row, pixels from the image's top edge.
    pub cy: f32,
}

impl Intrinsics {
    /// Intrinsics with every value checked: sizes non-zero and within the caps, focal lengths
    /// positive, all finite.
    pub fn new(width: u32, height: u32, fx: f32, fy: f32, cx: f32, cy: f32) -> Result<Self> {
        check_image_size(width, height).map_err(|m| Error::invalid("w/h", m))?;
        for (name, v) in [("fl_x", fx), ("fl_y", fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("focal length must be positive, got {v}"),
                ));
            }
        }
        for (name, v) in [("cx", cx), ("cy", cy)] {
            if !v.is_finite() {
                return Err(Error::invalid(name, format!("must be finite, got {v}")));
            }
        }
        Ok(Intrinsics {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
        })
    }

    /// Square pixels from a horizontal field of view (NeRF's `camera_angle_x`), centred.
    pub fn from_fov_x(width: u32, height: u32, fov_x: f32) -> Result<Self> {
        if !(fov_x.is_finite() && fov_x > 0.0 && fov_x < std::f32::consts::PI) {
            return Err(Error::invalid(
                "camera_angle_x",
                format!("must lie in (0, π) radians, got {fov_x}"),
            ));
        }
        let f = focal_from_fov(width, fov_x);
        Self::new(width, height, f, f, width as f32 / 2.0, height as f32 / 2.0)
    }

    /// Pixels in the image (width × height).
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Direction of pixel (x, y)'s centre in the camera frame, not normalised (z = −1).
    pub fn pixel_direction(&self, x: f32, y: f32) -> Vec3 {
        Vec3::new(
            (x + 0.5 - self.cx) / self.fx,
            -(y + 0.5 - self.cy) / self.fy,
            -1.0,
        )
    }

    /// The same camera at another resolution (focal lengths and centre scale with it).
    pub fn resized(&self, width: u32, height: u32) -> Result<Self> {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self::new(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
        )
    }
}

/// Focal length in pixels for a horizontal field of view.
pub fn focal_from_fov(width: u32, fov_x: f32) -> f32 {
    0.5 * width as f32 / (0.5 * fov_x).tan()
}

/// A camera: intrinsics plus camera-to-world pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CameraJson", into = "CameraJson")]
pub struct Camera {
    /// The pinhole model, in pixels.
    pub intrinsics: Intrinsics,
    /// The camera's pose in the world frame (NeRF-synthetic convention: it looks along its −Z).
    pub camera_to_world: Pose,
}

/// Rays in world space, one per pixel in row-major order; directions have unit length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rays {
    /// Ray origins, world frame, metres.
    pub origins: Vec<Vec3>,
    /// Unit ray directions, world frame.
    pub directions: Vec<Vec3>,
}

impl Rays {
    /// The number of rays.
    pub fn len(&self) -> usize {
        self.origins.len()
    }

    /// Whether there are no rays.
    pub fn is_empty(&self) -> bool {
        self.origins.is_empty()
    }

    /// The rays at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Rays {
        Rays {
            origins: indices.iter().map(|&i| self.origins[i]).collect(),
            directions: indices.iter().map(|&i| self.directions[i]).collect(),
        }
    }
}

impl Camera {
    /// A camera with these intrinsics at this camera-to-world pose.
    pub fn new(intrinsics: Intrinsics, camera_to_world: Pose) -> Self {
        Camera {
            intrinsics,
            camera_to_world,
        }
    }

    /// A camera at `eye` looking at `target` with `up` as the image's up direction.
    pub fn look_at(intrinsics: Intrinsics, eye: Vec3, target: Vec3, up: Vec3) -> Result<Self> {
        Ok(Camera::new(intrinsics, Pose::look_at(eye, target, up)?))
    }

    /// The ray through the centre of pixel (x, y): origin at the camera centre, unit direction.
    pub fn pixel_ray(&self, x: u32, y: u32) -> (Vec3, Vec3) {
        let d = self.intrinsics.pixel_direction(x as f32, y as f32);
        (
            self.camera_to_world.translation(),
            self.camera_to_world.transform_vector(d).normalize(),
        )
    }

    /// Rays for the pixels with the given row-major indices.
    pub fn rays_for_pixels(&self, pixels: impl IntoIterator<Item = usize>) -> Rays {
        let w = self.intrinsics.width as usize;
        let (origins, directions) = pixels
            .into_iter()
            .map(|i| self.pixel_ray((i % w) as u32, (i / w) as u32))
            .unzip();
        Rays {
            origins,
            directions,
        }
    }

    /// One ray per pixel, row-major.
    pub fn rays(&self) -> Rays {
        self.rays_for_pixels(0..self.intrinsics.pixel_count())
    }

    /// Load a camera JSON file (`w h fl_x fl_y cx cy transform_matrix`, as in `transforms.json`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        crate::io::load_json(path)
    }

    /// Save as a camera JSON file, as [`Camera::load`] reads it.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::save_json(path, self)
    }
}

/// JSON form of a single camera, using the field names of `transforms.json`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraJson {
    w: u32,
    h: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    camera_angle_x: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fl_x: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fl_y: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cx: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cy: Option<f32>,
    transform_matrix: [[f32; 4]; 4],
}

impl TryFrom<CameraJson> for Camera {
    type Error = Error;
    fn try_from(c: CameraJson) -> Result<Self> {
        let fx = match (c.fl_x, c.camera_angle_x) {
            (Some(f), _) => f,
            (None, Some(angle)) => Intrinsics::from_fov_x(c.w, c.h, angle)?.fx,
            (None, None) => {
                return Err(Error::invalid(
                    "fl_x",
                    "give fl_x (pixels) or camera_angle_x (radians)",
                ));
            }
        };
        let intrinsics = Intrinsics::new(
            c.w,
            c.h,
            fx,
            c.fl_y.unwrap_or(fx),
            c.cx.unwrap_or(c.w as f32 / 2.0),
            c.cy.unwrap_or(c.h as f32 / 2.0),
        )?;
        let pose = Pose::from_matrix(matrix_from_rows(c.transform_matrix))
            .map_err(|e| e.within("transform_matrix"))?;
        Ok(Camera::new(intrinsics, pose))
    }
}

impl From<Camera> for CameraJson {
    fn from(c: Camera) -> Self {
        let k = c.intrinsics;
        CameraJson {
            w: k.width,
            h: k.height,
            camera_angle_x: None,
            fl_x: Some(k.fx),
            fl_y: Some(k.fy),
            cx: Some(k.cx),
            cy: Some(k.cy),
            transform_matrix: matrix_to_rows(c.camera_to_world.to_matrix()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_pixel_looks_down_minus_z() {
        let k = Intrinsics::from_fov_x(128, 128, 0.6911).unwrap();
        let cam = Camera::new(k, Pose::IDENTITY);
        // Pixel (63.5, 63.5) is the centre; pixels 63 and 64 straddle it symmetrically.
        let (_, a) = cam.pixel_ray(63, 63);
        let (_, b) = cam.pixel_ray(64, 64);
        assert!((a.x + b.x).abs() < 1e-6 && (a.y + b.y).abs() < 1e-6);
        assert!(
            a.z < -0.99 && a.x < 0.0 && a.y > 0.0,
            "top-left of centre: {a}"
        );
    }

    #[test]
    fn corner_ray_matches_the_field_of_view() {
        let fov = 0.6911f32;
        let k = Intrinsics::from_fov_x(100, 80, fov).unwrap();
        let d = k.pixel_direction(-0.5, 39.5); // left edge of the image, middle row
        assert!(((-d.x).atan2(1.0) - fov / 2.0).abs() < 1e-5);
    }

    #[test]
    fn camera_json_round_trip() {
        let k = Intrinsics::new(64, 48, 50.0, 51.0, 31.0, 25.0).unwrap();
        let cam = Camera::look_at(k, Vec3::new(1.0, 0.5, 0.3), Vec3::ZERO, Vec3::Z).unwrap();
        let text = serde_json::to_string(&cam).unwrap();
        let back: Camera = serde_json::from_str(&text).unwrap();
        let (o1, d1) = cam.pixel_ray(10, 20);
        let (o2, d2) = back.pixel_ray(10, 20);
        assert!((o1 - o2).length() < 1e-6 && (d1 - d2).length() < 1e-6);
        assert!(Intrinsics::new(0, 10, 1.0, 1.0, 0.0, 0.0).is_err());
        assert!(Intrinsics::new(10, 10, -1.0, 1.0, 0.0, 0.0).is_err());
    }

    /// A camera file claiming 4294967295² pixels once panicked allocating its rays; sizes past
    /// the caps, non-finite focal lengths, fields of view outside (0, π) and non-finite matrices
    /// are refused where they are read, naming the file and the field.
    #[test]
    fn camera_json_sizes_and_numbers_are_bounded() {
        let parse = |w: u64, h: u64, intrinsics: &str, corner: &str| {
            let text = format!(
                r#"{{"w": {w}, "h": {h}, {intrinsics}, "transform_matrix": [[1,0,0,{corner}],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}"#
            );
            crate::io::parse_json::<Camera>("cam.json", &text).map_err(|e| e.to_string())
        };
        let e = parse(4294967295, 4294967295, r#""fl_x": 100"#, "0").unwrap_err();
        assert!(
            e.starts_with("cam.json:") && e.contains("w/h") && e.contains("8192 pixels a side"),
            "{e}"
        );
        let e = parse(8192, 8192, r#""fl_x": 100"#, "0").unwrap_err();
        assert!(e.contains("w/h") && e.contains("16777216 pixels"), "{e}");
        assert!(parse(4096, 4096, r#""fl_x": 100"#, "0").is_ok());
        assert!(parse(8192, 2048, r#""fl_x": 100"#, "0").is_ok());
        let e = parse(64, 64, r#""camera_angle_x": 3.5"#, "0").unwrap_err();
        assert!(e.contains("camera_angle_x"), "{e}");
        // 1e39 does not fit an f32: it reads as infinity.
        let e = parse(64, 64, r#""fl_x": 1e39"#, "0").unwrap_err();
        assert!(e.contains("fl_x"), "{e}");
        let e = parse(64, 64, r#""fl_x": 50, "cy": -1e39"#, "0").unwrap_err();
        assert!(e.contains("cy") && e.contains("finite"), "{e}");
        let e = parse(64, 64, r#""fl_x": 50"#, "1e39").unwrap_err();
        assert!(e.contains("transform_matrix"), "{e}");
        assert!(Intrinsics::new(u32::MAX, u32::MAX, 1.0, 1.0, 0.0, 0.0).is_err());
        assert!(Intrinsics::from_fov_x(100_000, 100_000, 0.7).is_err());
        let k = Intrinsics::new(64, 64, 50.0, 50.0, 32.0, 32.0).unwrap();
        assert!(k.resized(100_000, 100_000).is_err());
    }
}
