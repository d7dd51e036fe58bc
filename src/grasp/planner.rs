//! Grasps for a whole scene by one of three methods, through the collision filter, top K: the
//! entry point of `nerfgrasp grasp`, the Bevy plugin and the main job.
//!
//! - [`ProposalMethod::Grid`], the paper's: Φ's score and rotation at the points of a grid over
//!   each volume ([`super::propose`]).
//! - [`ProposalMethod::Surface`]: antipodal candidates drawn on each object's fitted surface as
//!   labels are drawn on the true one, ranked by Φ ([`super::surface`]).
//! - [`ProposalMethod::Rehearsed`]: surface candidates tried in the grasp trial on the fitted
//!   shape, ranked by rehearsal and Φ together (and below those that pass if the filter
//!   rejects them); one that rarely held there is refused; in a scene of several objects the
//!   best places are tried again among the fitted neighbours on the table
//!   ([`super::rehearsal`]).
//!
//! `eval grasps` measures all three on the same fits.

use serde::{Deserialize, Serialize};

use super::filter::{FilterConfig, GraspFilter, GripperClouds};
use super::gripper::Gripper;
use super::propose::{Proposal, ProposalConfig, ProposalObject, grid_proposals, top_proposals};
use super::rehearsal::{
    RehearsalConfig, fitted_object, good_places, offered, rank, rehearse, rehearse_in_clutter,
};
use super::surface::surface_proposals;
use super::trial::TrialConfig;
use super::{MAX_CANDIDATES, candidates::CandidateConfig};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::mesh::TriMesh;
use crate::occupancy::{DensityGrid, SURFACE_DENSITY};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::scene::{Scene, Volume};

/// Where proposals come from and how they are ranked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProposalMethod {
    /// Φ on the proposal grid (`ProposalConfig::resolution`), with Φ's rotations.
    #[default]
    Grid,
    /// This many antipodal candidates on each object's fitted surface, ranked by Φ.
    Surface {
        /// Candidates drawn on each object's fitted surface.
        candidates: usize,
    },
    /// Surface candidates rehearsed on the fitted shape; only those that held there are offered,
    /// so fewer than the top K may come back.
    Rehearsed {
        /// Surface candidates drawn on each object's fitted surface.
        candidates: usize,
        /// How many are rehearsed, and in how many trials.
        rehearsal: RehearsalConfig,
    },
}

/// Candidates drawn on each fitted surface (the labels draw 200 on the true one).
pub const SURFACE_CANDIDATES: usize = 400;

/// Bumped when the proposals a method makes from the same inputs change, so that evaluations
/// cached before (`eval grasps`, `eval pick`, `eval clear`) are computed again: 2, the
/// [`RELEASE_MARGIN`].
pub const PLANNER_VERSION: u32 = 2;

/// How much narrower than the open hand a proposal's pair must be, each side, metres: a shoe
/// whose pair the open pads clear by less jams between them when it turns in the hand, and
/// stays on the fingers when they open over the bin (2 of the main job's 4 picks with the
/// 14 cm hand; none with this margin). Labels keep every pair the hand spans.
pub const RELEASE_MARGIN: f32 = 0.005;

/// Cells along the longest side of the density grid a fitted surface is meshed from (about
/// 3 mm on a shoe).
pub const SURFACE_GRID: usize = 96;

impl ProposalMethod {
    /// Surface candidates, rehearsed with the default settings.
    pub fn rehearsed() -> Self {
        ProposalMethod::Rehearsed {
            candidates: SURFACE_CANDIDATES,
            rehearsal: RehearsalConfig::default(),
        }
    }

    /// Check the candidate count (1 to `MAX_CANDIDATES`) and the rehearsal's settings.
    pub fn validate(&self) -> Result<()> {
        let candidates = match self {
            ProposalMethod::Grid => return Ok(()),
            ProposalMethod::Surface { candidates } => candidates,
            ProposalMethod::Rehearsed {
                candidates,
                rehearsal,
            } => {
                rehearsal.validate()?;
                candidates
            }
        };
        if !(1..=MAX_CANDIDATES).contains(candidates) {
            return Err(Error::invalid(
                "method.candidates",
                format!("{candidates} is not in 1..={MAX_CANDIDATES}"),
            ));
        }
        Ok(())
    }
}

/// An object's fitted surface: the level set [`SURFACE_DENSITY`] of its density over its own
/// volume, in its own frame (empty where the field holds no matter).
pub fn fitted_surface(decoder: &CpuDecoder, volume: &Volume, latent: &[f32]) -> Result<TriMesh> {
    let field = decoder.bind(&[latent]);
    let volumes = [PlacedVolume::new(Pose::IDENTITY, *volume)];
    Ok(DensityGrid::sample(&volumes, &field, SURFACE_GRID)?.mesh(SURFACE_DENSITY))
}

/// An object's surface candidates (world frame, object index `index`), ranked by Φ.
fn object_surface_proposals(
    decoder: &CpuDecoder,
    index: usize,
    object: &ProposalObject,
    mesh: &TriMesh,
    gripper: &Gripper,
    candidates: usize,
    ground: Option<f32>,
) -> Result<Vec<Proposal>> {
    let config = CandidateConfig {
        count: candidates,
        release_margin: RELEASE_MARGIN,
        ..CandidateConfig::default()
    };
    let mut ranked = surface_proposals(
        decoder,
        object,
        mesh,
        gripper,
        &config,
        ground,
        index as u64,
    )?;
    for p in &mut ranked {
        p.object = index;
    }
    Ok(ranked)
}

/// `proposals` with the filter's verdict on each.
fn judged(proposals: &[Proposal], filter: &GraspFilter) -> Result<Vec<Proposal>> {
    let grasps: Vec<_> = proposals.iter().map(|p| p.grasp).collect();
    Ok(proposals
        .iter()
        .zip(filter.judge(&grasps)?)
        .map(|(p, verdict)| Proposal {
            filter: Some(verdict),
            ..*p
        })
        .collect())
}

/// The rehearsal of one object's proposals: those that pass the filter, and (half as many)
/// those it rejects, since one that still holds on the fitted shape may fill a slot, ranked
/// below those that pass by the filter's penalty in the rank. A second round, `extra` further
/// down both rankings, when the first leaves fewer good places than the top K.
struct Rounds<'a> {
    gripper: &'a Gripper,
    object: &'a super::trial::GraspObject,
    pose: Pose,
    config: &'a RehearsalConfig,
    trial: &'a TrialConfig,
    seed: u64,
}

impl Rounds<'_> {
    /// Every rehearsed proposal, passed and rejected together.
    fn run(
        &self,
        mut passed: Vec<Proposal>,
        mut rejected: Vec<Proposal>,
        proposal: &ProposalConfig,
    ) -> Result<Vec<Proposal>> {
        let budgets = [
            (self.config.proposals, self.config.proposals / 2),
            (self.config.extra, self.config.extra / 2),
        ];
        for (round, (main, backup)) in budgets.into_iter().enumerate() {
            if round > 0 {
                if main == 0 {
                    break;
                }
                let mut so_far: Vec<Proposal> = passed
                    .iter()
                    .chain(&rejected)
                    .filter(|p| p.rehearsal.is_some())
                    .copied()
                    .collect();
                so_far.sort_by(|a, b| rank(b).total_cmp(&rank(a)));
                if good_places(&so_far, proposal.top_k, proposal.min_separation)? >= proposal.top_k
                {
                    break;
                }
            }
            // Each round and list its own seed, so no two rehearsals share trial streams.
            let seed = |list: u64| self.seed.wrapping_add((2 * round as u64 + list) << 32);
            passed = self.round(&passed, main, seed(0))?;
            if backup > 0 && !rejected.is_empty() {
                rejected = self.round(&rejected, backup, seed(1))?;
            }
        }
        Ok(passed
            .into_iter()
            .chain(rejected)
            .filter(|p| p.rehearsal.is_some())
            .collect())
    }

    fn round(&self, proposals: &[Proposal], count: usize, seed: u64) -> Result<Vec<Proposal>> {
        let config = RehearsalConfig {
            proposals: count,
            ..*self.config
        };
        rehearse(
            self.gripper,
            self.object,
            &self.pose,
            proposals,
            &config,
            self.trial,
            seed,
        )
    }
}

/// The top `config.top_k` proposals over every object of a scene by `method`; with filter
/// settings, the filter sums density over the whole scene (and its ground plane).
pub fn propose_in_scene(
    decoder: &CpuDecoder,
    scene: &Scene,
    gripper: &Gripper,
    config: &ProposalConfig,
    method: &ProposalMethod,
    filter: Option<(&GripperClouds, &FilterConfig)>,
) -> Result<Vec<Proposal>> {
    let every: Vec<usize> = (0..scene.objects.len()).collect();
    propose_on(decoder, scene, &every, gripper, config, method, filter)
}

/// As [`propose_in_scene`], with grasps only on the objects `on` (scene indices, which the
/// proposals' `object` keeps): the others are obstacles, as shoes already in a bin are to a
/// clearing.
pub fn propose_on(
    decoder: &CpuDecoder,
    scene: &Scene,
    on: &[usize],
    gripper: &Gripper,
    config: &ProposalConfig,
    method: &ProposalMethod,
    filter: Option<(&GripperClouds, &FilterConfig)>,
) -> Result<Vec<Proposal>> {
    method.validate()?;
    scene.check_latent_dim(decoder.config().latent_dim)?;
    let n = scene.objects.len();
    if let Some(&bad) = on.iter().find(|&&i| i >= n) {
        return Err(Error::invalid(
            "objects",
            format!("object {bad} of a scene of {n}"),
        ));
    }
    let objects: Vec<ProposalObject> = on
        .iter()
        .map(|&i| {
            let o = &scene.objects[i];
            ProposalObject {
                pose: o.pose,
                volume: o.volume,
                latent: &o.latent,
            }
        })
        .collect();
    let volumes = PlacedVolume::of_scene(scene);
    let field = decoder.for_scene(scene)?;
    let density = match filter {
        Some((_, filter_config)) => {
            filter_config.validate()?;
            Some(filter_config.density_source(&volumes, &field)?)
        }
        None => None,
    };
    let filter = filter
        .zip(density.as_ref())
        .map(|((clouds, config), density)| GraspFilter {
            clouds,
            config,
            density: density.as_ref(),
        });
    let filter = filter.as_ref();
    let width = gripper.max_opening();
    let ground = filter.and_then(|f| f.config.ground);
    let surfaces = |candidates: usize| -> Result<Vec<(TriMesh, Vec<Proposal>)>> {
        objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let mesh = fitted_surface(decoder, &o.volume, o.latent)?;
                let mut ranked =
                    object_surface_proposals(decoder, i, o, &mesh, gripper, candidates, ground)?;
                // Seeded by the place in `on`, numbered by scene index, as the caller's are.
                for p in &mut ranked {
                    p.object = on[i];
                }
                Ok((mesh, ranked))
            })
            .collect()
    };
    match method {
        ProposalMethod::Grid => {
            let mut ranked = grid_proposals(decoder, &objects, config.resolution, width)?;
            // The grid numbers objects by their place in `on`; the caller's are scene indices.
            for p in &mut ranked {
                p.object = on[p.object];
            }
            top_proposals(&ranked, config.top_k, config.min_separation, filter)
        }
        ProposalMethod::Surface { candidates } => {
            let mut ranked: Vec<Proposal> = surfaces(*candidates)?
                .into_iter()
                .flat_map(|s| s.1)
                .collect();
            ranked.sort_by(|a, b| b.grasp.score.total_cmp(&a.grasp.score));
            top_proposals(&ranked, config.top_k, config.min_separation, filter)
        }
        ProposalMethod::Rehearsed {
            candidates,
            rehearsal,
        } => {
            let trial = TrialConfig::default();
            let mut ranked = Vec::new();
            // Every fitted shape at its pose, by scene index, for the rehearsal among them.
            let mut fitted = Vec::new();
            let mut shaped = Vec::new();
            for (i, (mesh, proposals)) in surfaces(*candidates)?.into_iter().enumerate() {
                // One the filter rejects may still fill a slot if it holds on the fitted shape,
                // unless the hand would have to go through the ground.
                let (passed, rejected) = match filter {
                    Some(filter) => judged(&proposals, filter)?
                        .into_iter()
                        .filter(|p| p.filter.is_none_or(|v| !v.below_ground))
                        .partition(|p| p.filter.is_none_or(|v| v.keep)),
                    None => (proposals, Vec::new()),
                };
                if mesh.triangles.is_empty() {
                    // Nothing to rehearse on: Φ's ranking stands.
                    ranked.extend(passed);
                    continue;
                }
                let object = fitted_object(&mesh, rehearsal.margin)?;
                let rounds = Rounds {
                    gripper,
                    object: &object,
                    pose: objects[i].pose,
                    config: rehearsal,
                    trial: &trial,
                    seed: i as u64,
                };
                let rehearsed = rounds.run(passed, rejected, config)?;
                ranked.extend(rehearsed.into_iter().filter(|p| offered(p, rehearsal)));
                fitted.push((object, objects[i].pose));
                shaped.push(on[i]);
            }
            // Rehearsed proposals of every object first, by their joint rank; then the rest.
            ranked.sort_by(|a, b| {
                let key = |p: &Proposal| (p.rehearsal.is_some(), rank(p));
                let (ka, kb) = (key(a), key(b));
                kb.0.cmp(&ka.0).then(kb.1.total_cmp(&ka.1))
            });
            // Among the neighbours, on the table the filter knows, when there are neighbours.
            if let Some(table) = ground.filter(|_| rehearsal.clutter > 0 && fitted.len() > 1) {
                ranked = rehearse_in_clutter(
                    gripper,
                    &fitted,
                    &shaped,
                    &ranked,
                    table,
                    config.min_separation,
                    rehearsal,
                    on.len() as u64,
                )?;
            }
            // The filter has judged every one of them already.
            top_proposals(&ranked, config.top_k, config.min_separation, None)
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::field::{DecoderParams, FieldConfig};
    use crate::grasp::gripper::project_gripper_path;
    use crate::grasp::propose::propose;
    use crate::scene::NeuralObject;

    #[test]
    fn the_grid_method_is_the_papers_proposal_and_bad_methods_are_refused() {
        let params = DecoderParams::init(FieldConfig::default(), 5).unwrap();
        let decoder = CpuDecoder::new(&params);
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        let latent: Vec<f32> = (0..params.config.latent_dim)
            .map(|i| 0.05 * i as f32)
            .collect();
        let pose = Pose::from_translation(Vec3::new(0.2, 0.1, 0.0)).unwrap();
        let volume = Volume::cuboid(Vec3::new(0.03, 0.04, 0.05)).unwrap();
        let scene = Scene::new(
            [1.0; 3],
            vec![NeuralObject::new("a", pose, volume, latent.clone()).unwrap()],
        )
        .unwrap();
        let config = ProposalConfig {
            resolution: 8,
            top_k: 4,
            min_separation: 0.01,
        };
        let planned = propose_in_scene(
            &decoder,
            &scene,
            &gripper,
            &config,
            &ProposalMethod::Grid,
            None,
        )
        .unwrap();
        let object = ProposalObject {
            pose,
            volume,
            latent: &latent,
        };
        let direct = propose(&decoder, &[object], &config, gripper.max_opening(), None).unwrap();
        assert_eq!(planned, direct);

        // Grasps on one object of two: the same as in a scene of it alone, numbered as in the
        // scene; an index past the scene is refused.
        let other = NeuralObject::new(
            "b",
            Pose::from_translation(Vec3::new(-0.3, 0.0, 0.0)).unwrap(),
            volume,
            vec![0.0; params.config.latent_dim],
        )
        .unwrap();
        let pair = Scene::new([1.0; 3], vec![other, scene.objects[0].clone()]).unwrap();
        for method in [
            ProposalMethod::Grid,
            ProposalMethod::Surface { candidates: 20 },
        ] {
            let alone =
                propose_in_scene(&decoder, &scene, &gripper, &config, &method, None).unwrap();
            let on = propose_on(&decoder, &pair, &[1], &gripper, &config, &method, None).unwrap();
            assert!(!on.is_empty() || method != ProposalMethod::Grid);
            assert!(on.iter().all(|p| p.object == 1));
            let grasps = |ps: &[Proposal]| ps.iter().map(|p| p.grasp).collect::<Vec<_>>();
            assert_eq!(grasps(&on), grasps(&alone));
        }
        let e = propose_on(
            &decoder,
            &pair,
            &[2],
            &gripper,
            &config,
            &ProposalMethod::Grid,
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("object 2 of a scene of 2"), "{e}");
        for bad in [
            ProposalMethod::Surface { candidates: 0 },
            ProposalMethod::Rehearsed {
                candidates: 10,
                rehearsal: RehearsalConfig {
                    proposals: 0,
                    ..RehearsalConfig::default()
                },
            },
        ] {
            let e = propose_in_scene(&decoder, &scene, &gripper, &config, &bad, None).unwrap_err();
            assert!(
                e.to_string().contains("method.candidates")
                    || e.to_string().contains("rehearsal.proposals"),
                "{e}"
            );
        }
    }
}
