//! `ClearTable`: the table cleared into the bin, pick after pick, through the plugin's
//! messages: proposals over the objects still on the table, a pick and place into the bin in
//! the app's physics, a new photograph, a warm-started refit of what is left.

use std::time::Instant;

use bevy::prelude::*;
use nerfgrasp::eval::clear::{Progress, StopRule, pick_words, picks_per_cleared, verdict};
use nerfgrasp::grasp::pick_place::{Diagnosis, PickPlaceConfig};
use nerfgrasp::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES};
use nerfgrasp::grasp::rehearsal::RehearsalConfig;
use nerfgrasp::{Error, Result};
use serde::Serialize;

use super::grasping::bin_target;
use super::{Runner, Step, step};
use bevy_nerfgrasp::{GraspExecuted, GraspsProposed};

/// Grasps planned for a pick; it goes down them past those refused on the way in.
const TRIED_PER_PICK: usize = 5;

/// How one `ClearTable` went.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Clearing {
    /// Objects on the table at the start, and those in the bin at the end.
    pub present: usize,
    /// Objects in the bin at the end (see `present`).
    pub cleared: usize,
    /// Every pick, in order.
    pub picks: Vec<Pick>,
}

/// One pick of a clearing.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Pick {
    /// The object grasped; `None` when no grasp was proposed.
    pub object: Option<String>,
    /// Φ's score of the grasp.
    pub predicted: Option<f32>,
    /// Held in the grasp trial on the object alone (lift and shake, no neighbours).
    pub held_in_trial: bool,
    /// The open gripper met an object or the table at the grasp or the approach's start, so
    /// the pick and place did not move.
    pub refused: bool,
    /// Grasps further up the ranking refused so before this one was tried.
    pub refusals: usize,
    /// Held through the carry; and set down inside the bin, at rest, out of the hand.
    pub held: bool,
    /// Set down inside the bin, at rest, out of the hand (see `held`).
    pub placed: bool,
    /// Wall time: planning, the pick and place, and the photograph and refit after it.
    pub plan_seconds: f64,
    /// Wall seconds of the pick and place (see `plan_seconds`).
    pub physics_seconds: f64,
    /// Wall seconds of the photograph and refit after it (see `plan_seconds`).
    pub refit_seconds: f64,
    /// The refit's PSNR over the pixels of the objects left on the table (none once the table
    /// is empty or none of them is in view).
    pub refit_psnr: Option<f64>,
    /// Where the pick and place went wrong, if it did.
    pub diagnosis: Diagnosis,
}

impl Clearing {
    /// One line for the summary.
    pub fn line(&self) -> String {
        let n = self.picks.len().max(1) as f64;
        let mean = |f: fn(&Pick) -> f64| self.picks.iter().map(f).sum::<f64>() / n;
        // A record of no grasp proposed is not a pick.
        let executed = self.picks.iter().filter(|p| p.object.is_some()).count();
        let per_shoe = picks_per_cleared(executed, self.cleared)
            .map_or("none cleared".to_string(), |x| {
                format!("{x:.2} picks a cleared object")
            });
        let picks: Vec<String> = self
            .picks
            .iter()
            .map(|p| match &p.object {
                Some(o) => format!(
                    "{o} {}",
                    pick_words(
                        verdict(p.refused, p.held, p.placed, p.held_in_trial),
                        &p.diagnosis,
                        p.refusals
                    )
                ),
                None => "no grasp".into(),
            })
            .collect();
        format!(
            "{} of {} cleared in {} picks ({per_shoe}), {:.1} s a pick (planning {:.1}, pick and place {:.1}, photograph and refit {:.1}): {}",
            self.cleared,
            self.present,
            executed,
            mean(|p| p.plan_seconds + p.physics_seconds + p.refit_seconds),
            mean(|p| p.plan_seconds),
            mean(|p| p.physics_seconds),
            mean(|p| p.refit_seconds),
            picks.join(", ")
        )
    }
}

impl Runner {
    pub(super) fn clear_table(
        &mut self,
        camera: &str,
        objects: &[String],
        (epochs, failures_in_a_row): (usize, usize),
        photos: Option<&str>,
        rehearsal: Option<RehearsalConfig>,
    ) -> Result<Step> {
        let camera = self.names.camera(camera)?;
        let bin = self
            .session
            .bin
            .ok_or_else(|| Error::invalid("place", "ClearTable: the script has no bin"))?;
        let place = bin_target(&bin);
        let mut remaining: Vec<Entity> = if objects.is_empty() {
            self.session
                .true_objects()?
                .into_iter()
                .map(|(e, _, _)| e)
                .collect()
        } else {
            objects
                .iter()
                .map(|o| self.names.object(o))
                .collect::<Result<_>>()?
        };
        let epochs = self.overrides.epochs.unwrap_or(epochs);
        let present = remaining.len();
        let mut picks = Vec::new();
        let mut files = Vec::new();
        let rule = StopRule {
            failures_in_a_row,
            present,
        };
        let mut progress = Progress::default();
        while rule.goes_on(remaining.len(), progress) {
            let start = Instant::now();
            let ranked = self.best_grasps_on(&remaining, rehearsal)?;
            if ranked.is_empty() {
                // The same table would plan the same again.
                picks.push(Pick {
                    object: None,
                    predicted: None,
                    held_in_trial: false,
                    refused: false,
                    refusals: 0,
                    held: false,
                    placed: false,
                    plan_seconds: start.elapsed().as_secs_f64(),
                    physics_seconds: 0.0,
                    refit_seconds: 0.0,
                    refit_psnr: None,
                    diagnosis: Diagnosis::default(),
                });
                break;
            }
            let plan_seconds = start.elapsed().as_secs_f64();
            // Down the ranking past the grasps whose open hand would meet an object on the
            // way in (nothing moves for those), as an arm's planner takes the next it can reach.
            let mut refusals = 0;
            let (object, grasp, executed) = loop {
                let (object, grasp) = ranked[refusals];
                let k = self.session.seen::<GraspExecuted>();
                self.session
                    .world()
                    .write_message(bevy_nerfgrasp::ExecuteGrasp {
                        object,
                        grasp: grasp.core,
                        trials: 0,
                        place: Some(place),
                    });
                let executed = self.session.wait_for::<GraspExecuted>("execute grasp", k)?;
                let refused = executed
                    .placed
                    .as_ref()
                    .is_none_or(|p| p.trajectory.is_empty());
                if !refused || refusals + 1 == ranked.len() {
                    break (object, grasp, executed);
                }
                refusals += 1;
            };
            let physics_seconds = start.elapsed().as_secs_f64() - plan_seconds;
            let (held, placed, refused, diagnosis) = executed
                .placed
                .as_ref()
                .map_or((false, false, true, Diagnosis::default()), |p| {
                    (p.held, p.placed, p.trajectory.is_empty(), p.diagnosis)
                });
            // Off the table is in the bin, whichever pick put it there (a box pushed over the
            // wall by its neighbour's pick counts as cleared too).
            let mut on_table = Vec::new();
            for &e in &remaining {
                if !bin.contains(self.session.pose(e)?.translation()) {
                    on_table.push(e);
                }
            }
            // A pick fails when it clears nothing: one that carried its shoe into the bin
            // still touching a finger ("held, not placed") cleared it.
            progress.record(on_table.len() < remaining.len());
            remaining = on_table;
            let refit_psnr = if remaining.is_empty() {
                None
            } else {
                let file = photos.map(|f| format!("{f}/after_pick_{}.png", picks.len() + 1));
                self.shoot(camera, file.as_ref().map(|f| self.out.join(f)).as_deref())?;
                files.extend(file);
                // Those the photograph shows; one knocked out of view keeps its latent.
                let seen = self.shown(camera, &remaining);
                if seen.is_empty() {
                    None
                } else {
                    // Warm-started, as `eval clear` refits (`REFIT_LR`).
                    Some(self.fit_photographed(
                        camera,
                        seen,
                        epochs,
                        Some(nerfgrasp::eval::clear::REFIT_LR),
                    )?)
                }
            };
            let seconds = start.elapsed().as_secs_f64();
            picks.push(Pick {
                object: Some(self.names.name_of(object)),
                predicted: Some(grasp.score),
                held_in_trial: executed.held,
                refused,
                refusals,
                held,
                placed,
                plan_seconds,
                physics_seconds,
                refit_seconds: seconds - plan_seconds - physics_seconds,
                refit_psnr,
                diagnosis,
            });
        }
        let clearing = Clearing {
            present,
            cleared: present - remaining.len(),
            picks,
        };
        let mut done = step(clearing.line(), files);
        done.clearing = Some(clearing);
        Ok(done)
    }

    /// Which of `objects` the camera's latest photograph shows (one pixel is enough).
    fn shown(&self, camera: Entity, objects: &[Entity]) -> Vec<Entity> {
        let photo = self.session.photographs.iter().find(|(c, _)| *c == camera);
        objects
            .iter()
            .copied()
            .filter(|e| photo.is_some_and(|(_, p)| p.objects.contains(&Some(*e))))
            .collect()
    }

    /// The best grasps over `objects`, at least 3 cm apart (surface candidates ranked by Φ,
    /// filtered against every object and the table along the whole approach, and
    /// with a `rehearsal` tried on the fitted shapes first), best first; none when nothing
    /// passes.
    fn best_grasps_on(
        &mut self,
        objects: &[Entity],
        rehearsal: Option<RehearsalConfig>,
    ) -> Result<Vec<(Entity, bevy_nerfgrasp::ProposedGrasp)>> {
        let candidates = SURFACE_CANDIDATES;
        let method = match rehearsal {
            Some(rehearsal) => ProposalMethod::Rehearsed {
                candidates,
                rehearsal,
            },
            None => ProposalMethod::Surface { candidates },
        };
        let k = self.session.seen::<GraspsProposed>();
        self.session
            .world()
            .write_message(bevy_nerfgrasp::ProposeGrasps {
                top_k: TRIED_PER_PICK,
                min_separation: nerfgrasp::eval::grasps::EVAL_MIN_SEPARATION,
                filter: true,
                // The table is Bevy's y = 0.
                ground: Some(0.0),
                // The whole way the pick and place comes in, clear of every fitted shape.
                approach: PickPlaceConfig::default().approach_distance,
                method,
                objects: objects.to_vec(),
                ..bevy_nerfgrasp::ProposeGrasps::default()
            });
        let proposed = self
            .session
            .wait_for::<GraspsProposed>("propose grasps", k)?;
        Ok(proposed.best)
    }
}
