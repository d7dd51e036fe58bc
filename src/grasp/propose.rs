//! Grasp proposals from the grasp decoder Φ: a res³ grid of points over each object's volume,
//! Φ's score and rotation at every point, best first; optionally passed through the collision
//! filter until the top K survive. Grasps come out in the world frame (object pose applied).
//! Scenes are proposed for in [`super::planner`], which also has the methods beyond the grid.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::filter::{FilterVerdict, GraspFilter};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::pose::Pose;
use crate::scene::Volume;

/// Settings of a proposal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProposalConfig {
    /// Grid points per axis over each volume (the paper: 32).
    pub resolution: usize,
    /// Grasps returned.
    pub top_k: usize,
    /// A grasp closer than this (metres, tool centre) to a better one on the same object is
    /// skipped, so that the top K are K different grasps. 0: the paper's plain top K.
    #[serde(default)]
    pub min_separation: f32,
}

impl Default for ProposalConfig {
    fn default() -> Self {
        ProposalConfig {
            resolution: 32,
            top_k: 5,
            min_separation: 0.0,
        }
    }
}

/// One proposed grasp.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// Index of the object in the scene.
    pub object: usize,
    /// World frame; `score` is Φ's predicted score; `width` is the gripper's full opening,
    /// with which it approaches.
    pub grasp: Grasp,
    /// What the collision filter measured, when it ran.
    pub filter: Option<FilterVerdict>,
    /// The fraction of trials that held on the fitted shape, when the proposal was rehearsed
    /// ([`super::rehearsal`]).
    #[serde(default)]
    pub rehearsal: Option<f32>,
    /// The fraction of clutter trials among the fitted neighbours that succeeded, when the
    /// proposal was rehearsed there ([`super::rehearsal::rehearse_in_clutter`]).
    #[serde(default)]
    pub clutter: Option<f32>,
}

/// An object as the proposer sees it.
#[derive(Clone, Copy, Debug)]
pub struct ProposalObject<'a> {
    /// The object's pose: object frame to world frame.
    pub pose: Pose,
    /// The object's bounding volume in its object frame.
    pub volume: Volume,
    /// The object's latent code.
    pub latent: &'a [f32],
}

/// Cell centres of a res³ grid over the volume's bounds that lie inside the volume.
pub fn grid_points(volume: &Volume, resolution: usize) -> Vec<Vec3> {
    let h = volume.bounding_half_extents();
    let step = 2.0 * h / resolution as f32;
    let mut points = Vec::with_capacity(resolution.pow(3));
    for z in 0..resolution {
        for y in 0..resolution {
            for x in 0..resolution {
                let p = -h + step * (Vec3::new(x as f32, y as f32, z as f32) + 0.5);
                if volume.contains(p) {
                    points.push(p);
                }
            }
        }
    }
    points
}

/// Every grid proposal of every object, best score first (ties: object, then grid order).
pub fn grid_proposals(
    decoder: &CpuDecoder,
    objects: &[ProposalObject],
    resolution: usize,
    width: f32,
) -> Result<Vec<Proposal>> {
    let max = super::MAX_PROPOSAL_GRID;
    if !(1..=max).contains(&resolution) {
        return Err(Error::invalid(
            "resolution",
            format!("{resolution} is not in 1..={max}"),
        ));
    }
    let dim = decoder.config().latent_dim;
    let mut all = Vec::new();
    for (i, o) in objects.iter().enumerate() {
        if o.latent.len() != dim {
            return Err(Error::invalid(
                format!("objects[{i}].latent"),
                format!("has {} values; the decoder takes {dim}", o.latent.len()),
            ));
        }
        let points = grid_points(&o.volume, resolution);
        let predicted = decoder.grasp_predict(&vec![0; points.len()], &points, o.latent);
        all.extend(points.iter().zip(predicted).map(|(&p, (score, rotation))| {
            Proposal {
                object: i,
                grasp: Grasp {
                    position: p,
                    rotation,
                    width,
                    score,
                }
                .transformed(&o.pose),
                filter: None,
                rehearsal: None,
                clutter: None,
            }
        }));
    }
    // A stable sort keeps object and grid order among equal scores: deterministic.
    all.sort_by(|a, b| b.grasp.score.total_cmp(&a.grasp.score));
    Ok(all)
}

/// The top `config.top_k` proposals; with a filter, the best that pass it.
pub fn propose(
    decoder: &CpuDecoder,
    objects: &[ProposalObject],
    config: &ProposalConfig,
    width: f32,
    filter: Option<&GraspFilter>,
) -> Result<Vec<Proposal>> {
    let ranked = grid_proposals(decoder, objects, config.resolution, width)?;
    top_proposals(&ranked, config.top_k, config.min_separation, filter)
}

/// Whether `p` is at least `min_separation` from every kept grasp on its object.
fn separated(kept: &[Proposal], p: &Proposal, min_separation: f32) -> bool {
    kept.iter().all(|k| {
        k.object != p.object || k.grasp.position.distance(p.grasp.position) >= min_separation
    })
}

/// The first `top_k` of a ranking, each at least `min_separation` from the better ones on its
/// object; with a filter, the first such that pass it. Candidates are judged in batches down
/// the ranking, so only as many are filtered as needed.
pub fn top_proposals(
    ranked: &[Proposal],
    top_k: usize,
    min_separation: f32,
    filter: Option<&GraspFilter>,
) -> Result<Vec<Proposal>> {
    if top_k == 0 {
        return Err(Error::invalid("top_k", "asks for no grasps; use 1 or more"));
    }
    if !(min_separation.is_finite() && min_separation >= 0.0) {
        return Err(Error::invalid(
            "min_separation",
            format!("{min_separation} is not a distance ≥ 0"),
        ));
    }
    let Some(filter) = filter else {
        let mut kept: Vec<Proposal> = Vec::with_capacity(top_k.min(ranked.len()));
        for p in ranked {
            if kept.len() == top_k {
                break;
            }
            if separated(&kept, p, min_separation) {
                kept.push(*p);
            }
        }
        return Ok(kept);
    };
    const BATCH: usize = 64;
    let mut kept = Vec::with_capacity(top_k.min(ranked.len()));
    for batch in ranked.chunks(BATCH) {
        // Only candidates far enough from those kept so far are worth judging.
        let batch: Vec<Proposal> = batch
            .iter()
            .filter(|p| separated(&kept, p, min_separation))
            .copied()
            .collect();
        let grasps: Vec<Grasp> = batch.iter().map(|p| p.grasp).collect();
        for (p, verdict) in batch.iter().zip(filter.judge(&grasps)?) {
            if verdict.keep && kept.len() < top_k && separated(&kept, p, min_separation) {
                kept.push(Proposal {
                    filter: Some(verdict),
                    ..*p
                });
            }
        }
        if kept.len() == top_k {
            break;
        }
    }
    Ok(kept)
}

#[cfg(test)]
mod tests;
