//! The region of latent space the training codes fill, and keeping a fit inside it.
//!
//! The paper fits a latent by gradient descent on the image loss alone. From one photograph
//! such a fit walks out of the training codes' cloud: on the falling scenes the fitted codes
//! reach two to three times the norm of any training code, where the decoders were never
//! trained and the density becomes a blob the grasp sampler cannot approach and Φ cannot
//! judge. Bounding the fit to the cloud (an ellipsoid in the codes' own spread) keeps it
//! among shapes the decoders learned.

use serde::{Deserialize, Serialize};

use super::model::LatentTable;

/// The training codes' mean, their spread per dimension, and the largest distance of any
/// code from the mean in units of that spread.
#[derive(Clone, Debug, PartialEq)]
pub struct LatentRegion {
    mean: Vec<f32>,
    spread: Vec<f32>,
    radius: f32,
}

/// How far past the training codes a fit may go.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatentBound {
    /// The bound's radius as a multiple of the farthest training code's distance from the
    /// mean (in the codes' spread): 1 keeps a fit as close to the cloud as its farthest code.
    pub scale: f32,
}

impl LatentBound {
    /// The radius must be a positive finite multiple.
    pub fn validate(&self) -> crate::error::Result<()> {
        if self.scale.is_finite() && self.scale > 0.0 {
            Ok(())
        } else {
            Err(crate::error::Error::invalid(
                "fit.latent_bound.scale",
                format!("must be a positive finite number, got {}", self.scale),
            ))
        }
    }
}

/// Spread below which a dimension counts as this much (codes that all agree on one
/// coordinate would otherwise pin it to the mean exactly).
const MIN_SPREAD: f32 = 1e-3;

impl LatentRegion {
    /// The region of `table`'s codes (a single code: a ball of spread 1 around it).
    pub fn of(table: &LatentTable) -> Self {
        let mean = table.mean();
        let n = table.ids.len().max(1) as f32;
        let spread: Vec<f32> = (0..table.dim)
            .map(|k| {
                let var = table
                    .codes
                    .iter()
                    .skip(k)
                    .step_by(table.dim.max(1))
                    .map(|&x| (x - mean[k]).powi(2))
                    .sum::<f32>()
                    / n;
                if table.ids.len() > 1 {
                    var.sqrt().max(MIN_SPREAD)
                } else {
                    1.0
                }
            })
            .collect();
        let mut region = LatentRegion {
            mean,
            spread,
            radius: 0.0,
        };
        region.radius = table
            .codes
            .chunks_exact(table.dim.max(1))
            .map(|z| region.distance(z))
            .fold(0.0, f32::max)
            .max(f32::MIN_POSITIVE);
        region
    }

    /// A code's distance from the mean, in units of the spread.
    pub fn distance(&self, z: &[f32]) -> f32 {
        z.iter()
            .zip(&self.mean)
            .zip(&self.spread)
            .map(|((&x, &m), &s)| ((x - m) / s).powi(2))
            .sum::<f32>()
            .sqrt()
    }

    /// The farthest training code's distance (see [`distance`](Self::distance)).
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Pull `z` back along the line to the mean onto the bound, if it lies outside.
    pub fn clamp(&self, z: &mut [f32], bound: &LatentBound) {
        let limit = bound.scale * self.radius;
        let d = self.distance(z);
        if d > limit {
            let keep = limit / d;
            for (x, &m) in z.iter_mut().zip(&self.mean) {
                *x = m + (*x - m) * keep;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> LatentTable {
        LatentTable {
            ids: vec!["a".into(), "b".into(), "c".into()],
            dim: 2,
            codes: vec![1.0, 0.0, -1.0, 0.5, 0.0, -0.5],
        }
    }

    /// Every training code lies inside the bound at scale 1, the farthest on it; a code far
    /// out is pulled onto it along the line to the mean, and one inside is left alone.
    #[test]
    fn the_bound_holds_every_training_code_and_pulls_far_codes_onto_it() {
        let t = table();
        let region = LatentRegion::of(&t);
        let unit = LatentBound { scale: 1.0 };
        for z in t.codes.chunks_exact(2) {
            assert!(region.distance(z) <= region.radius() + 1e-6);
            let mut kept = z.to_vec();
            region.clamp(&mut kept, &unit);
            assert_eq!(kept, z);
        }
        let mut far = vec![30.0, -12.0];
        region.clamp(&mut far, &unit);
        assert!((region.distance(&far) - region.radius()).abs() < 1e-4);
        // Along the line to the mean (which is the origin here): the direction is kept.
        assert!((far[0] / far[1] - 30.0 / -12.0).abs() < 1e-4);
        let mut wider = vec![30.0, -12.0];
        region.clamp(&mut wider, &LatentBound { scale: 2.0 });
        assert!((region.distance(&wider) - 2.0 * region.radius()).abs() < 1e-3);
        assert!(LatentBound { scale: 0.0 }.validate().is_err());
        assert!(LatentBound { scale: f32::NAN }.validate().is_err());
    }
}
