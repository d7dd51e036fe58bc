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
    pub fit: FitConfig,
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
            tiles.push(truth_view(&o.dir, frame, false)?.image);
            tiles.push(
                render_view(&volumes, &field, &frame.camera, config.fit.samples_per_ray).image,
            );
        }
        rows.push(tiles);
    }
    tile(&rows)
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
}
