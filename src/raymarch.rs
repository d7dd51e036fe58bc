//! Raymarching: a fixed J+1 samples per ray, shared equally among the volumes the ray hits,
//! each sample inside its own volume's interval, all of a ray's samples sorted by depth.
//!
//! Each volume's interval is cut into as many equal strata as it has samples and every sample
//! stands for its stratum: `delta` is the stratum's width. The optical depth Σ σ·δ of a ray is
//! then the midpoint rule of ∫σ over each volume, which stays right when volumes overlap.

use crate::raytrace::RayHits;
use crate::rng::Rng;

/// Where a sample sits in its stratum.
pub enum Placement<'a> {
    /// At the stratum's centre: deterministic, for rendering.
    Midpoint,
    /// Uniformly at random within the stratum: stratified jitter, for training.
    Stratified(&'a mut Rng),
}

impl Placement<'_> {
    fn offset(&mut self) -> f32 {
        match self {
            Placement::Midpoint => 0.5,
            Placement::Stratified(rng) => rng.next_f32(),
        }
    }
}

/// Samples for N rays, `samples_per_ray` each, row-major (row = ray).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RaySamples {
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// Depth along the ray.
    pub t: Vec<f32>,
    /// Width of the sample's stratum (0 for rays that hit nothing).
    pub delta: Vec<f32>,
    /// Index of the volume (object) the sample belongs to.
    pub volume: Vec<u32>,
}

impl RaySamples {
    /// The number of rays.
    pub fn num_rays(&self) -> usize {
        self.t.len().checked_div(self.samples_per_ray).unwrap_or(0)
    }

    /// The sample range of ray `r`.
    pub fn ray(&self, r: usize) -> std::ops::Range<usize> {
        sample_range(None, self.samples_per_ray, r)
    }
}

/// The sample range of ray `r` of a batch: `samples_per_ray` each, or with `starts` (each ray's
/// first sample, the end last) the ray's own, once a batch has left samples out.
pub fn sample_range(
    starts: Option<&[usize]>,
    samples_per_ray: usize,
    r: usize,
) -> std::ops::Range<usize> {
    match starts {
        Some(starts) => starts[r]..starts[r + 1],
        None => r * samples_per_ray..(r + 1) * samples_per_ray,
    }
}

/// How many samples each of `k` hit volumes gets, in depth order: an equal share, the
/// remainder going one each to the nearest volumes.
pub fn share(samples_per_ray: usize, k: usize, rank: usize) -> usize {
    samples_per_ray / k + usize::from(rank < samples_per_ray % k)
}

/// Place `samples_per_ray` samples on every ray of `hits`. Rays that hit nothing get zero-width
/// samples that contribute nothing; prune them first to save the work.
pub fn raymarch(hits: &RayHits, samples_per_ray: usize, placement: &mut Placement) -> RaySamples {
    let s = samples_per_ray;
    let n = hits.num_rays;
    let mut out = RaySamples {
        samples_per_ray: s,
        t: vec![0.0; n * s],
        delta: vec![0.0; n * s],
        volume: vec![0; n * s],
    };
    let mut entered: Vec<(f32, f32, u32)> = Vec::with_capacity(hits.num_volumes);
    let mut ray_samples: Vec<(f32, f32, u32)> = Vec::with_capacity(s);
    for r in 0..n {
        entered.clear();
        entered.extend(
            (0..hits.num_volumes)
                .filter_map(|v| hits.interval(r, v).map(|(a, b)| (a, b, v as u32))),
        );
        if entered.is_empty() {
            continue;
        }
        entered.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
        ray_samples.clear();
        let k = entered.len();
        for (rank, &(t0, t1, v)) in entered.iter().enumerate() {
            let count = share(s, k, rank);
            let width = (t1 - t0) / count.max(1) as f32;
            for i in 0..count {
                let t = (t0 + (i as f32 + placement.offset()) * width).clamp(t0, t1);
                ray_samples.push((t, width, v));
            }
        }
        // Stable: equal depths keep the depth order of their volumes' entries.
        ray_samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (j, &(t, width, v)) in ray_samples.iter().enumerate() {
            let i = r * s + j;
            out.t[i] = t;
            out.delta[i] = width;
            out.volume[i] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Rays;
    use crate::pose::Pose;
    use crate::raytrace::{PlacedVolume, ray_volume_intersect};
    use crate::scene::Volume;
    use glam::Vec3;

    fn two_overlapping_boxes_and_rays() -> (Vec<PlacedVolume>, Rays) {
        let volumes = vec![
            PlacedVolume::new(Pose::IDENTITY, Volume::cuboid(Vec3::splat(0.2)).unwrap()),
            PlacedVolume::new(
                Pose::from_translation(Vec3::new(0.1, 0.0, -0.15)).unwrap(),
                Volume::cuboid(Vec3::new(0.2, 0.3, 0.2)).unwrap(),
            ),
            PlacedVolume::new(
                Pose::from_translation(Vec3::new(0.0, 0.0, -1.0)).unwrap(),
                Volume::sphere(0.25).unwrap(),
            ),
        ];
        let mut rng = Rng::new(3);
        let mut rays = Rays::default();
        for _ in 0..500 {
            let o = Vec3::new(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 1.0);
            let d = Vec3::new(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), -1.0).normalize();
            rays.origins.push(o);
            rays.directions.push(d);
        }
        (volumes, rays)
    }

    fn check_invariants(hits: &RayHits, samples: &RaySamples) -> usize {
        let s = samples.samples_per_ray;
        let mut multi = 0;
        for r in 0..hits.num_rays {
            let range = samples.ray(r);
            let hit: Vec<usize> = (0..hits.num_volumes)
                .filter(|&v| hits.is_hit(r, v))
                .collect();
            if hit.is_empty() {
                assert!(samples.delta[range].iter().all(|&d| d == 0.0));
                continue;
            }
            if hit.len() > 1 {
                multi += 1;
            }
            // Sorted by depth.
            assert!(samples.t[range.clone()].windows(2).all(|w| w[0] <= w[1]));
            // Every sample inside its own volume's interval, and only hit volumes get samples.
            for i in range.clone() {
                let (a, b) = hits
                    .interval(r, samples.volume[i] as usize)
                    .expect("sample in a missed volume");
                assert!(samples.t[i] >= a && samples.t[i] <= b);
            }
            // Equal share per hit volume (differing by at most one), S in total.
            let counts: Vec<usize> = hit
                .iter()
                .map(|&v| {
                    samples.volume[range.clone()]
                        .iter()
                        .filter(|&&x| x as usize == v)
                        .count()
                })
                .collect();
            assert_eq!(counts.iter().sum::<usize>(), s);
            let (lo, hi) = (counts.iter().min().unwrap(), counts.iter().max().unwrap());
            assert!(hi - lo <= 1, "unequal share {counts:?}");
            // Volumes go without samples only when there are more volumes than samples.
            assert!(counts.iter().all(|&c| c > 0) || hit.len() > s);
            // Widths of a sampled volume's strata add up to its chord.
            for (&v, _) in hit.iter().zip(&counts).filter(|(_, c)| **c > 0) {
                let (a, b) = hits.interval(r, v).unwrap();
                let total: f32 = range
                    .clone()
                    .filter(|&i| samples.volume[i] as usize == v)
                    .map(|i| samples.delta[i])
                    .sum();
                assert!((total - (b - a)).abs() < 1e-4 * (1.0 + b - a));
            }
        }
        multi
    }

    #[test]
    fn invariants_hold_for_midpoint_and_jittered_samples() {
        let (volumes, rays) = two_overlapping_boxes_and_rays();
        let hits = ray_volume_intersect(&rays, &volumes);
        for s in [64, 7, 2] {
            let mid = raymarch(&hits, s, &mut Placement::Midpoint);
            assert_eq!(mid.t.len(), hits.num_rays * s);
            let multi = check_invariants(&hits, &mid);
            assert!(multi > 50, "test rays should cross overlapping boxes");
            let mut rng = Rng::new(9);
            let jittered = raymarch(&hits, s, &mut Placement::Stratified(&mut rng));
            check_invariants(&hits, &jittered);
            assert_ne!(jittered.t, mid.t);
            // Deterministic positions for rendering.
            assert_eq!(raymarch(&hits, s, &mut Placement::Midpoint), mid);
        }
    }

    #[test]
    fn remainder_goes_to_the_nearest_volumes() {
        assert_eq!(
            (0..3).map(|r| share(64, 3, r)).collect::<Vec<_>>(),
            vec![22, 21, 21]
        );
        assert_eq!(
            (0..5).map(|r| share(7, 5, r)).collect::<Vec<_>>(),
            vec![2, 2, 1, 1, 1]
        );
        assert_eq!(share(2, 3, 2), 0);
        // Two volumes one behind the other on one ray: the nearer gets the extra sample.
        let volumes = vec![
            PlacedVolume::new(
                Pose::from_translation(Vec3::new(0.0, 0.0, -1.0)).unwrap(),
                Volume::sphere(0.1).unwrap(),
            ),
            PlacedVolume::new(Pose::IDENTITY, Volume::sphere(0.1).unwrap()),
        ];
        let rays = Rays {
            origins: vec![Vec3::new(0.0, 0.0, 1.0)],
            directions: vec![-Vec3::Z],
        };
        let hits = ray_volume_intersect(&rays, &volumes);
        let samples = raymarch(&hits, 5, &mut Placement::Midpoint);
        assert_eq!(samples.volume, vec![1, 1, 1, 0, 0]);
    }
}
