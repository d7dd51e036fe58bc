//! Rehearsal: the best proposals tried in the grasp trial on the object as the field
//! reconstructs it (a collider carved from the fitted surface) before one is executed on the
//! real object, and ranked again by how they held there.
//!
//! Why: Φ predicts a grasp's score from a latent, learnt on a few thousand labels; the fitted
//! surface is a second, independent witness of the same object. A grasp that slips off the
//! reconstruction, or whose fingers meet nothing on it, rarely holds on the object, and a
//! rehearsal costs a few seconds of the physics that made the labels. Rehearsal and Φ estimate
//! the same thing (the fraction of perturbed trials that hold), so the ranking is a weighted
//! mean of the two, weighted to the rehearsal ([`REHEARSAL_WEIGHT`]): on the 16 test shoes, of
//! the executed grasps that rehearsed at 0.5 or more, 26 of 28 held on the true shoe and none
//! started inside it, whatever Φ said; of those under 0.25, 4 of 36 held.

use serde::{Deserialize, Serialize};

use super::clutter::{ClutterConfig, clutter_score, settle};
use super::gripper::Gripper;
use super::propose::{Proposal, top_proposals};
use super::trial::{GraspObject, TrialConfig, verify};
use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use crate::physics::collider::{ConvexParts, Decomposition};
use crate::pose::Pose;

/// How many proposals are rehearsed, and in how many trials each.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RehearsalConfig {
    /// Proposals rehearsed, taken down the ranking; the rest follow them unrehearsed.
    pub proposals: usize,
    /// Perturbed trials per rehearsed proposal.
    pub trials: usize,
    /// At most this many rehearsed proposals within `region` metres of one another (tool
    /// centres): Φ's best often crowd one spot, and the top five must be five places.
    pub per_region: usize,
    /// Radius of a region for `per_region`, metres.
    pub region: f32,
    /// The fitted shape is grown by this much (metres) for the rehearsal: a grasp must clear
    /// and hold an object somewhat larger than the fit, since fits err by millimetres.
    pub margin: f32,
    /// A proposal that held in fewer than this fraction of its rehearsal trials is refused,
    /// not offered to fill a slot: of such grasps executed on the 16 test shoes (Ψ at 20,000
    /// steps) 3 of 26 held and 8 began inside the true shoe.
    #[serde(default = "min_score_default")]
    pub min_score: f32,
    /// Proposals rehearsed in a second round, further down the ranking, when the first leaves
    /// an object with fewer distinct grasps that held half their rehearsals than are asked
    /// for: hard objects get more physics, easy ones none.
    #[serde(default = "extra_default")]
    pub extra: usize,
    /// The best this many places over all objects, after each object's own rehearsal, are
    /// rehearsed again among the fitted neighbours on the table ([`rehearse_in_clutter`]) when
    /// a scene has more than one object (0: never; and so in files written before it, which
    /// were made without).
    #[serde(default)]
    pub clutter: usize,
    /// Perturbed clutter trials of each proposal rehearsed among the neighbours.
    #[serde(default = "clutter_trials_default")]
    pub clutter_trials: usize,
}

fn min_score_default() -> f32 {
    RehearsalConfig::default().min_score
}

fn extra_default() -> usize {
    RehearsalConfig::default().extra
}

fn clutter_trials_default() -> usize {
    RehearsalConfig::default().clutter_trials
}

/// Largest number of proposals or trials a rehearsal takes (each trial is up to a few hundred
/// physics steps).
pub const MAX_REHEARSAL: usize = 1000;

impl Default for RehearsalConfig {
    fn default() -> Self {
        RehearsalConfig {
            proposals: 64,
            trials: 16,
            per_region: 2,
            region: 0.03,
            margin: 0.003,
            min_score: 0.1,
            extra: 64,
            clutter: 8,
            clutter_trials: 8,
        }
    }
}

impl RehearsalConfig {
    /// Check the settings: `region` in 0..=1 m, `margin` in 0..=0.05 m, `min_score` in 0..=1
    /// and the counts within their cap.
    pub fn validate(&self) -> Result<()> {
        for (name, value, max) in [("region", self.region, 1.0), ("margin", self.margin, 0.05)] {
            if !(value.is_finite() && (0.0..=max).contains(&value)) {
                return Err(Error::invalid(
                    format!("rehearsal.{name}"),
                    format!("{value} is not a distance in 0..={max} m"),
                ));
            }
        }
        if !(self.min_score.is_finite() && (0.0..=1.0).contains(&self.min_score)) {
            return Err(Error::invalid(
                "rehearsal.min_score",
                format!("{} is not a fraction in 0..=1", self.min_score),
            ));
        }
        for (name, value) in [("extra", self.extra), ("clutter", self.clutter)] {
            if value > MAX_REHEARSAL {
                return Err(Error::invalid(
                    format!("rehearsal.{name}"),
                    format!("{value} is not in 0..={MAX_REHEARSAL}"),
                ));
            }
        }
        for (name, value) in [
            ("proposals", self.proposals),
            ("trials", self.trials),
            ("per_region", self.per_region),
            ("clutter_trials", self.clutter_trials),
        ] {
            if !(1..=MAX_REHEARSAL).contains(&value) {
                return Err(Error::invalid(
                    format!("rehearsal.{name}"),
                    format!("{value} is not in 1..={MAX_REHEARSAL}"),
                ));
            }
        }
        Ok(())
    }
}

/// The physics object of a fitted surface (object frame), grown by `margin` metres: carved like
/// the true objects' colliders, so that a rehearsal and a label are the same trial on
/// different shapes.
pub fn fitted_object(mesh: &TriMesh, margin: f32) -> Result<GraspObject> {
    let parts = ConvexParts::decompose(mesh, Decomposition::default())?;
    Ok(GraspObject::new(parts.grown_shape(margin)?))
}

/// The proposals of one object (world frame; the object at `pose`) with `config.proposals`
/// more of them, chosen down the ranking (at most `per_region` rehearsed in a region),
/// rehearsed on `object`: every rehearsed proposal (those rehearsed before included) ranked by
/// the weighted mean of its rehearsal and Φ scores ([`rank`]), best first; the unrehearsed
/// follow in their order. Deterministic for a seed; a second round on the output (another
/// seed) goes further down the ranking.
pub fn rehearse(
    gripper: &Gripper,
    object: &GraspObject,
    pose: &Pose,
    proposals: &[Proposal],
    config: &RehearsalConfig,
    trial: &TrialConfig,
    seed: u64,
) -> Result<Vec<Proposal>> {
    config.validate()?;
    let chosen = choose(proposals, config);
    let local = pose.inverse();
    let grasps: Vec<_> = chosen
        .iter()
        .map(|&i| proposals[i].grasp.transformed(&local))
        .collect();
    let scores = verify(gripper, object, &grasps, config.trials, seed, trial)?;
    let mut out = proposals.to_vec();
    for (&i, s) in chosen.iter().zip(scores) {
        out[i].rehearsal = Some(s);
    }
    // A stable sort: the rehearsed first by rank (equal ranks keep Φ's order), then the rest
    // in theirs.
    out.sort_by(|a, b| match (a.rehearsal, b.rehearsal) {
        (Some(_), Some(_)) => rank(b).total_cmp(&rank(a)),
        (x, y) => y.is_some().cmp(&x.is_some()),
    });
    Ok(out)
}

/// How many places (tool centres `separation` apart) of one object's rehearsed proposals held
/// at least half their rehearsal trials, up to `wanted`: the top-K pick of those proposals.
pub fn good_places(proposals: &[Proposal], wanted: usize, separation: f32) -> Result<usize> {
    let good: Vec<Proposal> = proposals
        .iter()
        .filter(|p| p.rehearsal.is_some_and(|r| r >= 0.5))
        .copied()
        .collect();
    Ok(top_proposals(&good, wanted, separation, None)?.len())
}

/// Whether a rehearsed proposal may be offered: it held in at least `min_score` of its trials.
pub fn offered(p: &Proposal, config: &RehearsalConfig) -> bool {
    p.rehearsal.is_some_and(|r| r >= config.min_score)
}

/// Indices of the unrehearsed proposals to rehearse: down the ranking, skipping one with
/// `per_region` rehearsed (before or now) within `region` of it.
fn choose(proposals: &[Proposal], config: &RehearsalConfig) -> Vec<usize> {
    let mut rehearsed: Vec<usize> = (0..proposals.len())
        .filter(|&i| proposals[i].rehearsal.is_some())
        .collect();
    let mut chosen: Vec<usize> = Vec::with_capacity(config.proposals);
    for (i, p) in proposals.iter().enumerate() {
        if chosen.len() == config.proposals {
            break;
        }
        if p.rehearsal.is_some() {
            continue;
        }
        let near = rehearsed
            .iter()
            .filter(|&&j| {
                let q = &proposals[j];
                q.object == p.object && q.grasp.position.distance(p.grasp.position) < config.region
            })
            .count();
        if near < config.per_region {
            chosen.push(i);
            rehearsed.push(i);
        }
    }
    chosen
}

/// The rehearsal's share of a rehearsed proposal's rank; Φ has the rest.
pub const REHEARSAL_WEIGHT: f32 = 0.75;

/// What the density filter's rejection costs a rehearsed proposal's rank: one that rehearsed
/// at 0.5 or more still ranks above one that passed and rehearsed at 0 (of such rejects on
/// the test shoes, 16 of 21 held on the true shoe and 2 started inside it).
pub const FILTER_PENALTY: f32 = 0.25;

/// A rehearsed proposal's rank: the weighted mean of its two estimates of the fraction that
/// holds, less [`FILTER_PENALTY`] if the filter rejected it.
pub fn rank(p: &Proposal) -> f32 {
    let rejected = p.filter.is_some_and(|v| !v.keep);
    REHEARSAL_WEIGHT * p.rehearsal.unwrap_or(0.0) + (1.0 - REHEARSAL_WEIGHT) * p.grasp.score
        - if rejected { FILTER_PENALTY } else { 0.0 }
}

/// How long a fitted scene settles before it is rehearsed in, seconds.
pub const SETTLE_TIME: f32 = 0.5;

/// The clutter rehearsal's share of a proposal's rank; its own rehearsal and Φ ([`rank`]) have
/// the rest.
pub const CLUTTER_WEIGHT: f32 = 0.5;

/// A proposal's rank after the rehearsal among its neighbours: the weighted mean of its clutter
/// rehearsal and its [`rank`]; one not rehearsed there keeps its rank.
pub fn clutter_rank(p: &Proposal) -> f32 {
    match p.clutter {
        Some(c) => CLUTTER_WEIGHT * c + (1.0 - CLUTTER_WEIGHT) * rank(p),
        None => rank(p),
    }
}

/// The best `config.clutter` places of `ranked` (best first, world frame; at least `separation`
/// apart on an object; only those on `objects`) tried again in clutter trials on the fitted scene: `fitted[k]` is the
/// fitted shape of scene object `objects[k]` at its pose, settled on the table `z = table`
/// first ([`settle`]). Those come first, ranked by [`clutter_rank`]; the rest follow in their
/// order. Why: a grasp that holds its shoe alone may lift the shoe lying on it or sweep a
/// neighbour off the pile, and half the failed clutter trials on the falling scenes did; the
/// fitted neighbours show that before the hand moves. Deterministic for a seed.
#[allow(clippy::too_many_arguments)]
pub fn rehearse_in_clutter(
    gripper: &Gripper,
    fitted: &[(GraspObject, Pose)],
    objects: &[usize],
    ranked: &[Proposal],
    table: f32,
    separation: f32,
    config: &RehearsalConfig,
    seed: u64,
) -> Result<Vec<Proposal>> {
    config.validate()?;
    if fitted.len() != objects.len() {
        return Err(Error::invalid(
            "fitted",
            format!("{} shapes for {} objects", fitted.len(), objects.len()),
        ));
    }
    // Only proposals on an object with a fitted shape can be tried among the others.
    let shaped: Vec<Proposal> = ranked
        .iter()
        .filter(|p| objects.contains(&p.object))
        .copied()
        .collect();
    let chosen = top_proposals(&shaped, config.clutter, separation, None)?;
    if chosen.is_empty() {
        return Ok(ranked.to_vec());
    }
    let clutter = ClutterConfig::default();
    let rest = settle(fitted, table, &clutter.trial, SETTLE_TIME)?;
    let settled: Vec<(GraspObject, Pose)> = fitted
        .iter()
        .zip(&rest)
        .map(|((object, _), pose)| (object.clone(), *pose))
        .collect();
    let mut tried = Vec::with_capacity(chosen.len());
    for (k, p) in chosen.iter().enumerate() {
        let picked = objects
            .iter()
            .position(|&o| o == p.object)
            .unwrap_or_default();
        // The grasp rides with its object as the scene settles.
        let moved = rest[picked].compose(&fitted[picked].1.inverse());
        let grasp = p.grasp.transformed(&moved);
        let stream = crate::rng::Rng::stream(seed, k as u64).next_u64();
        let score = clutter_score(
            gripper,
            &settled,
            picked,
            &grasp,
            table,
            config.clutter_trials,
            stream,
            &clutter,
        )?;
        tried.push(Proposal {
            clutter: Some(score.score),
            ..*p
        });
    }
    tried.sort_by(|a, b| clutter_rank(b).total_cmp(&clutter_rank(a)));
    let rest = ranked.iter().filter(|p| !chosen.contains(p)).copied();
    Ok(tried.into_iter().chain(rest).collect())
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::grasp::gripper::project_gripper_path;
    use crate::grasp::{Grasp, grasp_frame};

    fn proposal(position: Vec3, axis: Vec3, approach: Vec3, score: f32) -> Proposal {
        Proposal {
            object: 0,
            grasp: Grasp {
                position,
                rotation: grasp_frame(axis, approach),
                width: 0.08,
                score,
            },
            filter: None,
            rehearsal: None,
            clutter: None,
        }
    }

    #[test]
    fn among_its_neighbours_a_grasp_that_would_lift_the_shoe_on_top_ranks_below_one_on_that_shoe() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        let boxed = |half: Vec3, at: Vec3| {
            (
                fitted_object(&crate::mesh::cuboid(half), 0.0).unwrap(),
                Pose::from_translation(at).unwrap(),
            )
        };
        // A small box (scene object 7) resting on a tall one (scene object 4).
        let fitted = [
            boxed(Vec3::new(0.025, 0.025, 0.045), Vec3::new(0.0, 0.0, 0.045)),
            boxed(Vec3::splat(0.02), Vec3::new(0.0, 0.0, 0.1105)),
        ];
        let objects = [4, 7];
        // Each held alone; the tall one's grasp, from the side, ranks first until the small
        // one rides up with it.
        let mut under = proposal(Vec3::new(0.0, 0.0, 0.05), Vec3::X, Vec3::Y, 0.9);
        under.object = 4;
        under.rehearsal = Some(1.0);
        let mut over = proposal(Vec3::new(0.0, 0.0, 0.115), Vec3::X, -Vec3::Z, 0.8);
        over.object = 7;
        over.rehearsal = Some(0.9);
        let mut elsewhere = proposal(Vec3::new(0.5, 0.0, 0.05), Vec3::X, Vec3::Y, 0.1);
        elsewhere.object = 9;
        let ranked = [under, over, elsewhere];
        assert!(rank(&under) > rank(&over));
        let config = RehearsalConfig {
            clutter: 4,
            clutter_trials: 4,
            ..RehearsalConfig::default()
        };
        let out = rehearse_in_clutter(&gripper, &fitted, &objects, &ranked, 0.0, 0.03, &config, 1)
            .unwrap();
        assert_eq!(out.len(), 3);
        assert_eq!(out[0].grasp, over.grasp, "{out:?}");
        assert!(out[0].clutter.unwrap() > out[1].clutter.unwrap(), "{out:?}");
        assert_eq!(out[1].clutter, Some(0.0), "lifts both: {out:?}");
        // An object without a fitted shape is not tried among the others.
        assert_eq!(out[2], elsewhere);
        assert!(clutter_rank(&out[0]) > clutter_rank(&out[1]));
        let again =
            rehearse_in_clutter(&gripper, &fitted, &objects, &ranked, 0.0, 0.03, &config, 1)
                .unwrap();
        assert_eq!(out, again, "deterministic");
        let e = rehearse_in_clutter(
            &gripper,
            &fitted[..1],
            &objects,
            &ranked,
            0.0,
            0.03,
            &config,
            1,
        )
        .unwrap_err();
        assert!(e.to_string().contains("fitted"), "{e}");
        let bad = RehearsalConfig {
            clutter_trials: 0,
            ..config
        };
        let e = rehearse_in_clutter(&gripper, &fitted, &objects, &ranked, 0.0, 0.03, &bad, 1)
            .unwrap_err();
        assert!(e.to_string().contains("rehearsal.clutter_trials"), "{e}");
    }

    #[test]
    fn a_grasp_that_holds_on_the_reconstruction_outranks_one_that_closes_on_nothing() {
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        // The reconstruction: a 4 × 6 × 12 cm block; the object stands at x = 0.3.
        let half = Vec3::new(0.02, 0.03, 0.06);
        let object = fitted_object(&crate::mesh::cuboid(half), 0.0).unwrap();
        let pose = Pose::from_translation(Vec3::new(0.3, 0.0, 0.0)).unwrap();
        let at = |p: Vec3| pose.transform_point(p);
        // Φ prefers a grasp 3 cm beside the block (its fingers close on air) over a grasp
        // across the block's 4 cm from above, and both over one left unrehearsed.
        let ranked = [
            proposal(at(Vec3::new(0.0, 0.08, 0.03)), Vec3::X, -Vec3::Z, 0.9),
            proposal(at(Vec3::new(0.0, 0.0, 0.03)), Vec3::X, -Vec3::Z, 0.6),
            proposal(at(Vec3::new(0.0, 0.0, 0.0)), Vec3::X, -Vec3::Z, 0.95),
        ];
        let config = RehearsalConfig {
            proposals: 2,
            trials: 4,
            ..RehearsalConfig::default()
        };
        let trial = TrialConfig::default();
        let out = rehearse(&gripper, &object, &pose, &ranked, &config, &trial, 3).unwrap();
        assert_eq!(out.len(), 3);
        assert_eq!(out[0].grasp, ranked[1].grasp, "{out:?}");
        assert_eq!(out[0].rehearsal, Some(1.0));
        assert_eq!(out[1].grasp, ranked[0].grasp);
        assert_eq!(out[1].rehearsal, Some(0.0));
        // Beyond the rehearsed head the order is Φ's, unrehearsed.
        assert_eq!(out[2], ranked[2]);
        // One place held half its trials; the one that closed on nothing is not offered.
        assert_eq!(good_places(&out, 5, 0.03).unwrap(), 1);
        assert!(offered(&out[0], &config) && !offered(&out[1], &config));
        assert!(!offered(&out[2], &config), "unrehearsed");
        // A second round rehearses only what the first did not, and keeps the first's scores.
        let second = RehearsalConfig {
            proposals: 5,
            ..config
        };
        let more = rehearse(&gripper, &object, &pose, &out, &second, &trial, 4).unwrap();
        assert!(more.iter().all(|p| p.rehearsal.is_some()), "{more:?}");
        for p in &out[..2] {
            assert!(more.contains(p), "{p:?} kept");
        }
        // Deterministic, and the same as scoring the grasps in the object's own frame.
        let again = rehearse(&gripper, &object, &pose, &ranked, &config, &trial, 3).unwrap();
        assert_eq!(out, again);
        // A crowded spot gives up its place to one further down the ranking.
        let crowded = [ranked[1], ranked[1], ranked[1], ranked[0]];
        let config = RehearsalConfig {
            proposals: 3,
            per_region: 2,
            ..config
        };
        let out = rehearse(&gripper, &object, &pose, &crowded, &config, &trial, 3).unwrap();
        let rehearsed: Vec<_> = out.iter().map(|p| p.rehearsal.is_some()).collect();
        assert_eq!(rehearsed, [true, true, true, false]);
        assert_eq!(out[2].grasp, ranked[0].grasp);
        assert_eq!(out[3].grasp, ranked[1].grasp);
        assert!(
            rehearse(
                &gripper,
                &object,
                &pose,
                &ranked,
                &RehearsalConfig {
                    trials: 0,
                    ..config
                },
                &trial,
                3
            )
            .is_err()
        );
    }
}
