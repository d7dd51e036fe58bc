//! Rays marched a round at a time, as a terminating render and pre-training's termination pass
//! query the field: every live ray sends its next few samples, the field decodes them in one
//! batch, and a ray leaves once it ends or runs out of samples. A ray that ends early is then
//! not decoded to its back, and each round is still one large batch.

use std::ops::Range;

use glam::Vec3;
use rayon::prelude::*;

use super::occupancy_grid::{OccupancyGrid, density_at};
use crate::field::RadianceField;

/// Kept samples each live ray sends to the field per round of [`terminate`]: a ray that ends
/// is decoded at most this many samples past its end, and every round is one batch of the field
/// over all live rays (thousands of samples in a training step).
pub const TERMINATION_ROUND: usize = 8;

/// A batch of rays whose samples lie in one range a ray ([`RayBatch`], [`SampledRays`]): what
/// skipping and termination read of it, and the two passes that leave samples out.
///
/// [`RayBatch`]: crate::train::data::RayBatch
/// [`SampledRays`]: crate::render::tensor::SampledRays
pub trait MarchedRays {
    /// Each ray's sample range, in ray order.
    fn sample_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_;

    /// What the passes read of each sample.
    fn samples(&self) -> MarchedSamples<'_>;

    /// Which samples lie in occupied cells of `grids` (one per volume, indexed as the samples').
    fn occupied(&self, grids: &[OccupancyGrid]) -> Vec<bool> {
        let samples = self.samples();
        OccupancyGrid::occupied_samples(grids, samples.volume, samples.position)
    }

    /// Of the samples `keep` marks, leave out those past where their ray's transmittance falls
    /// below `termination` ([`terminate`]; `field`'s volumes indexed as the samples'). Returns
    /// how many samples were decoded.
    fn terminate(&self, keep: &mut [bool], field: &dyn RadianceField, termination: f32) -> usize {
        terminate(
            self.sample_ranges(),
            self.samples(),
            keep,
            field,
            termination,
        )
    }
}

/// What [`terminate`] reads of each sample, indexed as the rays' ranges.
#[derive(Clone, Copy)]
pub struct MarchedSamples<'a> {
    /// Volume (latent) of each sample.
    pub volume: &'a [u32],
    /// Position in its volume's frame.
    pub position: &'a [Vec3],
    /// Stratum width along its ray.
    pub delta: &'a [f32],
}

/// Of the samples `keep` marks, leave out every one of a ray past the sample where the
/// transmittance through the kept samples (σ from `field`'s density-only pass) falls below
/// `termination`: what is left out would add less than `termination` to the ray's colour, and
/// gets no gradient. The sample that crosses the threshold is kept, as a terminating render
/// adds it before it stops.
///
/// The field is queried in rounds of [`TERMINATION_ROUND`] kept samples of every live ray, so a
/// ray that ends early is not decoded to its back; a sample's fate depends only on the samples
/// before it on its ray, so the rounds leave out what one pass over every kept sample would.
/// Returns how many samples were decoded.
pub fn terminate(
    rays: impl IntoIterator<Item = Range<usize>>,
    samples: MarchedSamples<'_>,
    keep: &mut [bool],
    field: &dyn RadianceField,
    termination: f32,
) -> usize {
    let mut rounds = Rounds::new(rays);
    // Per ray, the transmittance in front of its next sample.
    let mut transmittance = vec![1.0f32; rounds.live.len()];
    let (mut volume, mut position) = (Vec::new(), Vec::new());
    let mut decoded = 0;
    while !rounds.is_done() {
        let taken = rounds.gather(TERMINATION_ROUND, |i| keep[i]);
        volume.clear();
        position.clear();
        volume.extend(taken.iter().map(|&i| samples.volume[i]));
        position.extend(taken.iter().map(|&i| samples.position[i]));
        let sigma = density_at(field, &volume, &position);
        decoded += sigma.len();
        rounds.settle(|ray, share, rest| {
            let t = &mut transmittance[ray];
            for (j, i) in share {
                if *t < termination {
                    keep[i] = false;
                } else {
                    *t *= (-sigma[j] * samples.delta[i]).exp();
                }
            }
            let live = *t >= termination;
            if !live {
                rest.for_each(|i| keep[i] = false);
            }
            live
        });
    }
    decoded
}

/// The samples of `rays` (each a range of sample indices) that `keep` marks, in order, and
/// where each ray's kept samples start among them, with the end last: how a batch leaves out
/// samples (empty cells, terminated rays) and keeps every ray.
pub fn kept_samples(
    rays: impl IntoIterator<Item = Range<usize>>,
    keep: &[bool],
) -> (Vec<usize>, Vec<usize>) {
    let mut kept = Vec::new();
    let mut starts = vec![0];
    for ray in rays {
        kept.extend(ray.filter(|&i| keep[i]));
        starts.push(kept.len());
    }
    (kept, starts)
}

/// `values` at `indices`.
pub fn gather<T: Copy + Send + Sync>(values: &[T], indices: &[usize]) -> Vec<T> {
    indices
        .par_iter()
        .with_min_len(4096)
        .map(|&i| values[i])
        .collect()
}

/// A ray's share of a round: `(position in the round, sample)` pairs.
pub type Share<'a> = std::iter::Zip<Range<usize>, std::iter::Copied<std::slice::Iter<'a, usize>>>;

/// The live rays of a march in rounds, and the samples of the current round.
pub struct Rounds {
    /// Per live ray: its index and the samples it has not yet looked at.
    live: Vec<(usize, Range<usize>)>,
    /// This round's samples, in ray order.
    taken: Vec<usize>,
    /// Where each live ray's share of `taken` ends.
    ends: Vec<usize>,
}

impl Rounds {
    /// Rounds over rays whose samples are `rays` (ray `k`'s sample range is the `k`th).
    pub fn new(rays: impl IntoIterator<Item = Range<usize>>) -> Self {
        Self {
            live: rays.into_iter().enumerate().collect(),
            taken: Vec::new(),
            ends: Vec::new(),
        }
    }

    /// Gathers the next round: up to `round` samples of each live ray for which `keep` holds,
    /// the ones passed over left out for good. Returns the round's samples, empty once no ray
    /// has any left.
    pub fn gather(&mut self, round: usize, mut keep: impl FnMut(usize) -> bool) -> &[usize] {
        self.taken.clear();
        self.ends.clear();
        for (_, next) in &mut self.live {
            let mut n = 0;
            while n < round
                && let Some(i) = next.next()
            {
                if keep(i) {
                    self.taken.push(i);
                    n += 1;
                }
            }
            self.ends.push(self.taken.len());
        }
        &self.taken
    }

    /// Hands each live ray its share of this round, as `(ray, share, rest)`: `share` yields
    /// `(j, i)` for its samples `i` at position `j` of the round, `rest` is its samples not yet
    /// looked at. A ray stays live while `settle` returns true and it has samples left.
    pub fn settle(&mut self, mut settle: impl FnMut(usize, Share<'_>, Range<usize>) -> bool) {
        let mut start = 0;
        let mut l = 0;
        let taken = &self.taken;
        self.live.retain(|(ray, next)| {
            let share = start..self.ends[l];
            start = share.end;
            l += 1;
            let samples = taken[share.clone()].iter().copied();
            settle(*ray, share.zip(samples), next.clone()) && !next.is_empty()
        });
    }

    /// Whether no ray is left.
    pub fn is_done(&self) -> bool {
        self.live.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kept sample is gathered once, in ray order, a round at a time; a ray that stops
    /// leaves with the rest of its samples.
    #[test]
    fn rounds_gather_kept_samples_and_drop_stopped_rays() {
        // Ray 0: samples 0..10, ray 1: 10..13, ray 2: 13..20; odd samples are skipped.
        let mut rounds = Rounds::new([0..10, 10..13, 13..20]);
        let keep = |i: usize| i.is_multiple_of(2);
        assert_eq!(rounds.gather(2, keep), &[0, 2, 10, 12, 14, 16]);
        let mut seen = Vec::new();
        rounds.settle(|ray, share, rest| {
            seen.push((ray, share.collect::<Vec<_>>(), rest));
            ray != 2
        });
        let expected = vec![
            (0, vec![(0, 0), (1, 2)], 3..10),
            (1, vec![(2, 10), (3, 12)], 13..13),
            (2, vec![(4, 14), (5, 16)], 17..20),
        ];
        assert_eq!(seen, expected);
        // Ray 1 ran out and ray 2 stopped: only ray 0 is live.
        assert_eq!(rounds.gather(2, keep), &[4, 6]);
        rounds.settle(|_, _, _| true);
        assert_eq!(rounds.gather(10, keep), &[8]);
        rounds.settle(|_, _, _| true);
        assert!(rounds.is_done());
        assert!(rounds.gather(1, keep).is_empty());
    }
}
