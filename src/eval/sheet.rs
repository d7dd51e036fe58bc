//! The contact sheet: every test object's ground truth beside its one-view fit, from a few
//! novel views, in one PNG, so that mottled colour, missing openings and blobby shapes are
//! seen at a glance. One row per object; each view is a pair of tiles, truth then fit.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{fitted_latent, render_view, test_objects, truth_view};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::metrics::RgbImage;
use crate::train::data::TrainObject;
use crate::train::fit::FitConfig;
use crate::train::model::Model;

/// Settings of a contact sheet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SheetConfig {
    /// The view each object is fitted from (as `eval grasps` fits it).
    pub input_view: usize,
    /// The novel views shown.
    pub views: Vec<usize>,
    /// How each object's latent is fitted.
    pub fit: FitConfig,
    /// Test objects shown, the first in the split's order (`None`: all).
    pub max_objects: Option<usize>,
}

impl Default for SheetConfig {
    fn default() -> Self {
        SheetConfig {
            input_view: 0,
            views: vec![100, 200, 300],
            fit: FitConfig::default(),
            max_objects: None,
        }
    }
}

/// Gap between tiles, in pixels (white on a grey sheet).
const GAP: u32 = 4;
/// Side of a tile, in pixels.
const TILE: u32 = 128;
/// Margin around the object in a tile, as a fraction of the object's larger side.
const MARGIN: f32 = 0.15;
const SHEET_GREY: [f32; 3] = [0.6; 3];

/// The sheet of the dataset's test objects. With `out`, the fits are kept in (and reused
/// from) `<out>/fits/objects/`, which is where `eval grasps --out <out>` keeps its one-view
/// fits.
pub fn contact_sheet(
    model: &Model,
    dataset: &Path,
    config: &SheetConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&str),
) -> Result<RgbImage> {
    if config.views.is_empty() {
        return Err(Error::invalid("--views", "name at least one view"));
    }
    let ids = test_objects(dataset, config.max_objects)?;
    let mut rows = Vec::new();
    for (n, id) in ids.iter().enumerate() {
        progress(&format!("object {}/{} {id}", n + 1, ids.len()));
        let (latent, _) = fitted_latent(
            model,
            dataset,
            id,
            &[config.input_view],
            &config.fit,
            out,
            "objects",
        )?;
        let o = TrainObject::load(dataset, id, false)?;
        let decoder = CpuDecoder::new(&model.params);
        let field = decoder.bind(&[latent.as_slice()]);
        let volumes = [o.placed()];
        let mut tiles = Vec::new();
        for &v in &config.views {
            let frame = o.frames.get(v).ok_or_else(|| {
                Error::invalid("--views", format!("{id} has {} views", o.frames.len()))
            })?;
            let truth = truth_view(&o.dir, frame, false)?;
            let render = render_view(&volumes, &field, &frame.camera, config.fit.samples_per_ray);
            // The object fills little of a 1 m view: both tiles show the square around the
            // pixels either of them covers, enlarged.
            let covered: Vec<bool> = truth
                .object
                .iter()
                .zip(&render.opacity)
                .map(|(&t, &a)| t || a >= 0.05)
                .collect();
            let square = object_square(&covered, truth.image.width, truth.image.height);
            tiles.push(crop(&truth.image, square, TILE));
            tiles.push(crop(&render.image, square, TILE));
        }
        rows.push(tiles);
    }
    tile(&rows)
}

/// The square (x0, y0, side) around the `true` pixels of a mask, with a margin, inside the
/// image where it fits; the whole image's largest square when nothing is covered.
fn object_square(covered: &[bool], width: u32, height: u32) -> (u32, u32, u32) {
    let (mut x_lo, mut y_lo, mut x_hi, mut y_hi) = (u32::MAX, u32::MAX, 0, 0);
    for (i, _) in covered.iter().enumerate().filter(|(_, c)| **c) {
        let (x, y) = (i as u32 % width, i as u32 / width);
        (x_lo, y_lo, x_hi, y_hi) = (x_lo.min(x), y_lo.min(y), x_hi.max(x), y_hi.max(y));
    }
    let full = width.min(height);
    if x_lo > x_hi {
        return (0, 0, full);
    }
    let extent = (x_hi - x_lo).max(y_hi - y_lo) + 1;
    let side = ((extent as f32 * (1.0 + 2.0 * MARGIN)).ceil() as u32).clamp(1, full);
    let centre = |lo: u32, hi: u32, limit: u32| {
        let c = (lo + hi).div_ceil(2);
        c.saturating_sub(side / 2).min(limit - side)
    };
    (centre(x_lo, x_hi, width), centre(y_lo, y_hi, height), side)
}

/// A square of `image` resampled (nearest pixel) to `size`².
fn crop(image: &RgbImage, (x0, y0, side): (u32, u32, u32), size: u32) -> RgbImage {
    let pixels = (0..size * size)
        .map(|i| {
            let (x, y) = (i % size, i / size);
            let sx = x0 + (x * side / size).min(side - 1);
            let sy = y0 + (y * side / size).min(side - 1);
            image.pixels[(sy * image.width + sx) as usize]
        })
        .collect();
    RgbImage::new(size, size, pixels)
}

/// Lay rows of equally sized tiles out on a grey sheet.
fn tile(rows: &[Vec<RgbImage>]) -> Result<RgbImage> {
    let first = rows
        .first()
        .and_then(|r| r.first())
        .ok_or_else(|| Error::invalid("sheet", "nothing to show"))?;
    let (w, h) = (first.width, first.height);
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let width = columns * (w + GAP) + GAP;
    let height = rows.len() as u32 * (h + GAP) + GAP;
    let mut pixels = vec![SHEET_GREY; width as usize * height as usize];
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            if (t.width, t.height) != (w, h) {
                return Err(Error::invalid(
                    "sheet",
                    format!("a {}×{} view among {w}×{h} ones", t.width, t.height),
                ));
            }
            let x0 = GAP + c as u32 * (w + GAP);
            let y0 = GAP + r as u32 * (h + GAP);
            for y in 0..h {
                let src = (y * w) as usize;
                let dst = ((y0 + y) * width + x0) as usize;
                pixels[dst..dst + w as usize].copy_from_slice(&t.pixels[src..src + w as usize]);
            }
        }
    }
    Ok(RgbImage::new(width, height, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_land_where_they_belong() {
        let flat = |v: f32| RgbImage::new(2, 3, vec![[v; 3]; 6]);
        let sheet = tile(&[vec![flat(0.0), flat(1.0)], vec![flat(0.5)]]).unwrap();
        assert_eq!((sheet.width, sheet.height), (2 * 6 + 4, 2 * 7 + 4));
        let at = |x: u32, y: u32| sheet.pixels[(y * sheet.width + x) as usize];
        assert_eq!(at(GAP, GAP), [0.0; 3]);
        assert_eq!(at(GAP + 6, GAP + 2), [1.0; 3]);
        assert_eq!(at(GAP, GAP + 7), [0.5; 3]);
        // The missing tile and the gaps stay grey.
        assert_eq!(at(GAP + 6, GAP + 7), SHEET_GREY);
        assert_eq!(at(0, 0), SHEET_GREY);
        assert!(tile(&[vec![flat(0.0), RgbImage::new(3, 3, vec![[0.0; 3]; 9])]]).is_err());
        assert!(tile(&[]).is_err());
    }

    #[test]
    fn the_square_holds_the_object_with_a_margin_and_stays_inside() {
        let (w, h) = (40u32, 30u32);
        let mut covered = vec![false; (w * h) as usize];
        for y in 10..20 {
            for x in 5..9 {
                covered[(y * w + x) as usize] = true;
            }
        }
        let (x0, y0, side) = object_square(&covered, w, h);
        assert_eq!(side, 13, "10 rows and a 15 % margin each side, rounded up");
        assert!(x0 <= 5 && x0 + side >= 9 && y0 <= 10 && y0 + side >= 20);
        // Near an edge it moves inside; with nothing covered it is the largest square.
        covered.fill(false);
        covered[0] = true;
        let (x0, y0, _) = object_square(&covered, w, h);
        assert_eq!((x0, y0), (0, 0));
        assert_eq!(
            object_square(&vec![false; (w * h) as usize], w, h),
            (0, 0, 30)
        );
        let image = RgbImage::new(2, 2, vec![[0.0; 3], [1.0; 3], [0.5; 3], [0.25; 3]]);
        let big = crop(&image, (0, 0, 2), 4);
        assert_eq!(big.pixels[0], [0.0; 3]);
        assert_eq!(big.pixels[3], [1.0; 3]);
        assert_eq!(big.pixels[15], [0.25; 3]);
    }
}
