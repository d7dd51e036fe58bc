//! Rays marched a round at a time, as a terminating render and pre-training's termination pass
//! query the field: every live ray sends its next few samples, the field decodes them in one
//! batch, and a ray leaves once it ends or runs out of samples. A ray that ends early is then
//! not decoded to its back, and each round is still one large batch.

use std::ops::Range;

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
