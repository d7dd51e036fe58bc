//! Rendered images and the PNG files they are written to.

use std::io::Cursor;
use std::path::Path;

use image::{ImageBuffer, ImageFormat, Luma, Rgb, Rgba};

use super::integrate::RayColor;
use crate::error::{Error, Result};

/// Depth PNGs store millimetres in 16 bits.
pub const DEPTH_PNG_SCALE: f32 = 1000.0;

/// Pixels less opaque than this have no surface in the depth PNG (written as 0).
pub const DEPTH_MIN_OPACITY: f32 = 0.5;

/// A rendered image: colour over the background, expected depth and opacity per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Colour over the background per pixel, row-major, RGB in [0, 1].
    pub rgb: Vec<[f32; 3]>,
    /// Metres along the ray (not along the optical axis); 0 where nothing was hit.
    pub depth: Vec<f32>,
    /// Opacity per pixel, 0 to 1.
    pub opacity: Vec<f32>,
}

impl RenderedImage {
    /// Assemble from per-pixel ray results in row-major order.
    pub fn from_rays(width: u32, height: u32, colors: &[RayColor]) -> Self {
        assert_eq!(colors.len(), width as usize * height as usize);
        RenderedImage {
            width,
            height,
            rgb: colors.iter().map(|c| c.rgb).collect(),
            depth: colors.iter().map(|c| c.depth).collect(),
            opacity: colors.iter().map(|c| c.opacity).collect(),
        }
    }

    /// 8-bit RGB pixels (values in [0, 1] map linearly to 0–255).
    pub fn rgb8(&self) -> Vec<u8> {
        self.rgb
            .iter()
            .flat_map(|c| c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8))
            .collect()
    }

    /// Depth along the optical axis, metres, as depth images are read (rerun, OpenCV): the
    /// ray depth times the cosine between the pixel's ray and the axis, for intrinsics `k` of
    /// this image's size; 0 for pixels without a surface. `None` when `k` is another size.
    pub fn axial_depth(&self, k: &crate::camera::Intrinsics) -> Option<Vec<f32>> {
        if (k.width, k.height) != (self.width, self.height) {
            return None;
        }
        let w = self.width as usize;
        Some(
            self.depth
                .iter()
                .zip(&self.opacity)
                .enumerate()
                .map(|(i, (&d, &a))| {
                    if a < DEPTH_MIN_OPACITY {
                        return 0.0;
                    }
                    // The direction has unit length along the axis (z = −1).
                    let direction = k.pixel_direction((i % w) as f32, (i / w) as f32);
                    d / direction.length()
                })
                .collect(),
        )
    }

    /// 16-bit depth in millimetres, 0 for pixels without a surface.
    pub fn depth16(&self) -> Vec<u16> {
        self.depth
            .iter()
            .zip(&self.opacity)
            .map(|(&d, &a)| {
                if a < DEPTH_MIN_OPACITY {
                    0
                } else {
                    depth_to_mm(d)
                }
            })
            .collect()
    }

    /// The colour image as the bytes of an 8-bit RGB PNG (`path` names it in errors).
    pub fn rgb_png(&self, path: &Path) -> Result<Vec<u8>> {
        encode_rgb8(path, self.width, self.height, self.rgb8())
    }

    /// Depth as the bytes of a 16-bit greyscale PNG in millimetres (see [`DEPTH_PNG_SCALE`]).
    pub fn depth_png(&self, path: &Path) -> Result<Vec<u8>> {
        encode_gray16(path, self.width, self.height, self.depth16())
    }

    /// Write the colour image as an 8-bit RGB PNG, atomically.
    pub fn save_rgb(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        crate::io::write_bytes_atomic(path, &self.rgb_png(path)?)
    }

    /// Write depth as a 16-bit greyscale PNG in millimetres (see [`DEPTH_PNG_SCALE`]), atomically.
    pub fn save_depth(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        crate::io::write_bytes_atomic(path, &self.depth_png(path)?)
    }
}

/// Depth in metres to the PNG's millimetres; 0 (no surface) stays 0, real depths are at least 1.
pub fn depth_to_mm(depth: f32) -> u16 {
    if depth <= 0.0 {
        0
    } else {
        (depth * DEPTH_PNG_SCALE)
            .round()
            .clamp(1.0, u16::MAX as f32) as u16
    }
}

/// PNG depth in millimetres back to metres (0 stays 0).
pub fn depth_from_mm(mm: u16) -> f32 {
    mm as f32 / DEPTH_PNG_SCALE
}

/// PNG bytes of `data` as `P` pixels; `path`, the file they are for, names them in errors.
fn encode<P: image::Pixel + image::PixelWithColorType>(
    path: &Path,
    width: u32,
    height: u32,
    data: Vec<P::Subpixel>,
) -> Result<Vec<u8>>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let buffer: ImageBuffer<P, Vec<P::Subpixel>> = ImageBuffer::from_raw(width, height, data)
        .ok_or_else(|| Error::Image {
            path: path.to_path_buf(),
            message: format!("pixel buffer does not match {width}×{height}"),
        })?;
    let mut bytes = Cursor::new(Vec::new());
    buffer
        .write_to(&mut bytes, ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(bytes.into_inner())
}

fn save_buffer<P: image::Pixel + image::PixelWithColorType>(
    path: &Path,
    width: u32,
    height: u32,
    data: Vec<P::Subpixel>,
) -> Result<()>
where
    [P::Subpixel]: image::EncodableLayout,
{
    crate::io::write_bytes_atomic(path, &encode::<P>(path, width, height, data)?)
}

/// An 8-bit RGB PNG's bytes, for a file staged in a [`crate::io::OutputSet`].
pub fn encode_rgb8(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<Vec<u8>> {
    encode::<Rgb<u8>>(path, width, height, data)
}

/// A 16-bit greyscale PNG's bytes, for a file staged in a [`crate::io::OutputSet`].
pub fn encode_gray16(path: &Path, width: u32, height: u32, data: Vec<u16>) -> Result<Vec<u8>> {
    encode::<Luma<u16>>(path, width, height, data)
}

/// Write an 8-bit RGB PNG atomically.
pub fn save_rgb8(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<()> {
    save_buffer::<Rgb<u8>>(path, width, height, data)
}

/// Write an 8-bit RGBA PNG atomically.
pub fn save_rgba8(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<()> {
    save_buffer::<Rgba<u8>>(path, width, height, data)
}

/// Write an 8-bit greyscale PNG atomically.
pub fn save_gray8(path: &Path, width: u32, height: u32, data: Vec<u8>) -> Result<()> {
    save_buffer::<Luma<u8>>(path, width, height, data)
}

/// Write a 16-bit greyscale PNG atomically.
pub fn save_gray16(path: &Path, width: u32, height: u32, data: Vec<u16>) -> Result<()> {
    save_buffer::<Luma<u16>>(path, width, height, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    /// A wall facing the camera 2 m away is 2 m deep at every pixel along the axis, though its
    /// corners are farther along their rays; uncovered pixels stay 0.
    #[test]
    fn axial_depth_of_a_facing_wall_is_its_distance_everywhere() {
        let k = Intrinsics::new(8, 6, 5.0, 5.0, 4.0, 3.0).unwrap();
        let colors: Vec<RayColor> = (0..48)
            .map(|i| RayColor {
                rgb: [0.0; 3],
                depth: 2.0 * k.pixel_direction((i % 8) as f32, (i / 8) as f32).length(),
                opacity: if i == 5 { 0.1 } else { 1.0 },
            })
            .collect();
        let image = RenderedImage::from_rays(8, 6, &colors);
        let axial = image.axial_depth(&k).unwrap();
        assert!(image.depth[0] > 2.2, "a corner's ray is longer");
        for (i, d) in axial.iter().enumerate() {
            let want = if i == 5 { 0.0 } else { 2.0 };
            assert!((d - want).abs() < 1e-5, "pixel {i}: {d}");
        }
        assert!(
            image
                .axial_depth(&Intrinsics::new(4, 3, 5.0, 5.0, 2.0, 1.5).unwrap())
                .is_none()
        );
    }
}
