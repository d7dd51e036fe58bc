//! Image quality metrics as NeRF papers report them: PSNR, SSIM (11×11 Gaussian window,
//! σ = 1.5, K1 = 0.01, K2 = 0.03, valid region, mean over channels) and LPIPS (AlexNet).

pub mod lpips;

use crate::error::{Error, Result};

/// An RGB image with values in [0, 1], row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Colours, row-major from the top row.
    pub pixels: Vec<[f32; 3]>,
}

impl RgbImage {
    /// An image of these pixels; panics unless there are `width × height` of them.
    pub fn new(width: u32, height: u32, pixels: Vec<[f32; 3]>) -> Self {
        assert_eq!(pixels.len(), width as usize * height as usize);
        RgbImage {
            width,
            height,
            pixels,
        }
    }

    /// As an 8-bit PNG.
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        let bytes = self
            .pixels
            .iter()
            .flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
            .collect();
        crate::render::image::save_rgb8(path.as_ref(), self.width, self.height, bytes)
    }

    fn check_same_size(&self, other: &RgbImage) -> Result<()> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(Error::invalid(
                "images",
                format!(
                    "sizes differ: {}×{} and {}×{}",
                    self.width, self.height, other.width, other.height
                ),
            ));
        }
        Ok(())
    }

    fn channel(&self, c: usize) -> Vec<f64> {
        self.pixels.iter().map(|p| p[c] as f64).collect()
    }
}

/// Peak signal-to-noise ratio for values in [0, 1]; infinite for identical images.
pub fn psnr(a: &RgbImage, b: &RgbImage) -> Result<f64> {
    a.check_same_size(b)?;
    Ok(psnr_over(a, b, |_| true).unwrap_or(f64::INFINITY))
}

/// PSNR over the pixels where `mask` is true (an object's pixels, so that a render on white
/// and one on a table compare); `None` where the mask is empty.
pub fn psnr_masked(a: &RgbImage, b: &RgbImage, mask: &[bool]) -> Result<Option<f64>> {
    a.check_same_size(b)?;
    if mask.len() != a.pixels.len() {
        return Err(Error::invalid(
            "mask",
            format!("{} values for {} pixels", mask.len(), a.pixels.len()),
        ));
    }
    Ok(psnr_over(a, b, |i| mask[i]))
}

fn psnr_over(a: &RgbImage, b: &RgbImage, keep: impl Fn(usize) -> bool) -> Option<f64> {
    let (mut se, mut n) = (0.0f64, 0usize);
    for (i, (p, q)) in a.pixels.iter().zip(&b.pixels).enumerate() {
        if keep(i) {
            se += (0..3)
                .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
                .sum::<f64>();
            n += 3;
        }
    }
    if n == 0 {
        return None;
    }
    let mse = se / n as f64;
    Some(if mse == 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    })
}

/// The normalised 1-D Gaussian of SSIM's window.
fn gaussian(size: usize, sigma: f64) -> Vec<f64> {
    let half = (size as f64 - 1.0) / 2.0;
    let g: Vec<f64> = (0..size)
        .map(|i| (-((i as f64 - half).powi(2)) / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = g.iter().sum();
    g.iter().map(|v| v / sum).collect()
}

/// Separable 'valid' filtering of a `w × h` plane.
fn filter_valid(plane: &[f64], w: usize, h: usize, kernel: &[f64]) -> (Vec<f64>, usize, usize) {
    let k = kernel.len();
    let (ow, oh) = (w + 1 - k, h + 1 - k);
    let mut rows = vec![0.0; ow * h];
    for y in 0..h {
        for x in 0..ow {
            rows[y * ow + x] = (0..k).map(|i| plane[y * w + x + i] * kernel[i]).sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = (0..k).map(|i| rows[(y + i) * ow + x] * kernel[i]).sum();
        }
    }
    (out, ow, oh)
}

/// Structural similarity as NeRF papers compute it (the JAX NeRF `compute_ssim`): data range 1.
pub fn ssim(a: &RgbImage, b: &RgbImage) -> Result<f64> {
    a.check_same_size(b)?;
    let (w, h) = (a.width as usize, a.height as usize);
    const SIZE: usize = 11;
    if w < SIZE || h < SIZE {
        return Err(Error::invalid(
            "images",
            format!("SSIM needs at least {SIZE}×{SIZE} pixels, got {w}×{h}"),
        ));
    }
    let kernel = gaussian(SIZE, 1.5);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let mut total = 0.0;
    for c in 0..3 {
        let (x, y) = (a.channel(c), b.channel(c));
        let product =
            |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(u, v)| u * v).collect::<Vec<f64>>();
        let (mu_x, _, _) = filter_valid(&x, w, h, &kernel);
        let (mu_y, _, _) = filter_valid(&y, w, h, &kernel);
        let (xx, _, _) = filter_valid(&product(&x, &x), w, h, &kernel);
        let (yy, _, _) = filter_valid(&product(&y, &y), w, h, &kernel);
        let (xy, _, _) = filter_valid(&product(&x, &y), w, h, &kernel);
        let n = mu_x.len();
        let mut sum = 0.0;
        for i in 0..n {
            let (mx, my) = (mu_x[i], mu_y[i]);
            let sxx = (xx[i] - mx * mx).max(0.0);
            let syy = (yy[i] - my * my).max(0.0);
            let sxy = (xy[i] - mx * my).clamp(-(sxx * syy).sqrt(), (sxx * syy).sqrt());
            sum += ((2.0 * mx * my + c1) * (2.0 * sxy + c2))
                / ((mx * mx + my * my + c1) * (sxx + syy + c2));
        }
        total += sum / n as f64;
    }
    Ok(total / 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> RgbImage {
        RgbImage::new(
            w,
            h,
            (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| f(x, y))
                .collect(),
        )
    }

    #[test]
    fn psnr_on_hand_derived_cases() {
        let a = image(16, 12, |x, y| [x as f32 / 16.0, y as f32 / 12.0, 0.5]);
        assert_eq!(psnr(&a, &a).unwrap(), f64::INFINITY);
        // A constant offset of 0.1 everywhere: MSE = 0.01, PSNR = 20 dB.
        let b = RgbImage::new(
            16,
            12,
            a.pixels.iter().map(|p| p.map(|v| v + 0.1)).collect(),
        );
        assert!((psnr(&a, &b).unwrap() - 20.0).abs() < 1e-4);
        assert!(psnr(&a, &image(8, 8, |_, _| [0.0; 3])).is_err());
        // Only the masked pixels count: offset 0.1 on the left half, 0.3 on the right.
        let c = RgbImage::new(
            16,
            12,
            a.pixels
                .iter()
                .enumerate()
                .map(|(i, p)| p.map(|v| v + if i % 16 < 8 { 0.1 } else { 0.3 }))
                .collect(),
        );
        let left: Vec<bool> = (0..16 * 12).map(|i| i % 16 < 8).collect();
        assert!((psnr_masked(&a, &c, &left).unwrap().unwrap() - 20.0).abs() < 1e-4);
        assert_eq!(psnr_masked(&a, &c, &[false; 16 * 12]).unwrap(), None);
        assert!(psnr_masked(&a, &c, &[true; 3]).is_err());
    }

    #[test]
    fn ssim_on_hand_derived_cases() {
        let a = image(32, 32, |x, y| {
            let v = ((x / 4 + y / 4) % 2) as f32;
            [v, 0.5 * v, 1.0 - v]
        });
        assert!((ssim(&a, &a).unwrap() - 1.0).abs() < 1e-9);
        // Two flat images 0.5 and 0.6: σ = 0, so SSIM = (2·0.5·0.6 + C1) / (0.5² + 0.6² + C1).
        let flat = |v: f32| image(16, 16, move |_, _| [v; 3]);
        let want = (2.0 * 0.5 * 0.6 + 1e-4) / (0.25 + 0.36 + 1e-4);
        assert!((ssim(&flat(0.5), &flat(0.6)).unwrap() - want).abs() < 1e-6);
        // An inverted checkerboard anti-correlates: SSIM well below zero structure-wise.
        let inverted = RgbImage::new(
            32,
            32,
            a.pixels.iter().map(|p| p.map(|v| 1.0 - v)).collect(),
        );
        assert!(ssim(&a, &inverted).unwrap() < 0.0);
        // Noise lowers SSIM monotonically.
        let mut rng = crate::rng::Rng::new(1);
        let noisy = |amount: f32, rng: &mut crate::rng::Rng| {
            RgbImage::new(
                32,
                32,
                a.pixels
                    .iter()
                    .map(|p| p.map(|v| v + amount * rng.normal()))
                    .collect(),
            )
        };
        let (s1, s2) = (
            ssim(&a, &noisy(0.05, &mut rng)).unwrap(),
            ssim(&a, &noisy(0.2, &mut rng)).unwrap(),
        );
        assert!(1.0 > s1 && s1 > s2, "{s1} {s2}");
    }
}
