//! Commands that grasp: proposals through the plugin, and their execution in physics, with
//! retries down the list.

use bevy::prelude::*;
use nerfgrasp::{Error, Result};
use serde::Serialize;

use super::super::format::PlaceSpec;
use super::{GraspOutcome, Runner, Step, step};
use bevy_nerfgrasp::{GraspExecuted, GraspsProposed};

impl Runner {
    pub(super) fn propose(
        &mut self,
        top_k: usize,
        min_separation: f32,
        file: Option<&str>,
    ) -> Result<Step> {
        let k = self.session.seen::<GraspsProposed>();
        let resolution = self
            .overrides
            .grasp_grid
            .unwrap_or(bevy_nerfgrasp::ProposeGrasps::default().resolution);
        self.session
            .world()
            .write_message(bevy_nerfgrasp::ProposeGrasps {
                top_k,
                filter: true,
                // The table is Bevy's y = 0.
                ground: Some(0.0),
                resolution,
                min_separation,
                ..bevy_nerfgrasp::ProposeGrasps::default()
            });
        let proposed = self
            .session
            .wait_for::<GraspsProposed>("propose grasps", k)?;
        self.session.proposals = proposed.best.clone();
        let mut files = Vec::new();
        if let Some(file) = file {
            let listed: Vec<ListedGrasp> = proposed
                .best
                .iter()
                .map(|(e, g)| ListedGrasp {
                    object: self.names.name_of(*e),
                    grasp: g.core,
                    filter: g.filter.map(Into::into),
                })
                .collect();
            nerfgrasp::io::save_json(self.out.join(file), &listed)?;
            files.push(file.to_string());
        }
        let best = proposed.best.first().map_or("none".into(), |(e, g)| {
            format!(
                "best on {} (predicted {:.2})",
                self.names.name_of(*e),
                g.score
            )
        });
        Ok(step(
            format!(
                "{} grasps kept by the filter at {resolution}³; {best}",
                proposed.best.len()
            ),
            files,
        ))
    }

    pub(super) fn execute_grasp(
        &mut self,
        rank: usize,
        trials: usize,
        place: Option<PlaceSpec>,
        attempts: usize,
    ) -> Result<Step> {
        let trials = self.overrides.trials.unwrap_or(trials);
        let mut lines = Vec::new();
        let mut last = None;
        for r in rank..rank + attempts.max(1) {
            let Some(&(object, grasp)) = self.session.proposals.get(r) else {
                // The filter may keep fewer grasps than asked for: the session goes on.
                lines.push(format!(
                    "no proposal {r} to execute (the filter kept {})",
                    self.session.proposals.len()
                ));
                break;
            };
            let (outcome, line) = self.execute_one(r, object, grasp, trials, place)?;
            lines.push(line);
            let done = outcome.carried.unwrap_or(outcome.held);
            last = Some(outcome);
            if done {
                break;
            }
        }
        let mut done = step(lines.join("; then "), vec![]);
        done.grasp = last;
        Ok(done)
    }

    /// A script's place on the table (Z-up, z = 0) as the plugin takes it.
    pub(super) fn place_target(&self, place: PlaceSpec) -> Result<bevy_nerfgrasp::PlaceTarget> {
        Ok(match place {
            PlaceSpec::Spot(at) => bevy_nerfgrasp::PlaceTarget {
                at: on_table(at),
                bin: None,
            },
            PlaceSpec::Bin => bin_target(
                &self
                    .session
                    .bin
                    .ok_or_else(|| Error::invalid("place", "Bin: the script has no bin"))?,
            ),
        })
    }

    /// Execute proposal `rank`; the outcome and one line saying how it went.
    fn execute_one(
        &mut self,
        rank: usize,
        object: Entity,
        grasp: bevy_nerfgrasp::ProposedGrasp,
        trials: usize,
        place: Option<PlaceSpec>,
    ) -> Result<(GraspOutcome, String)> {
        let name = self.names.name_of(object);
        if self
            .session
            .world()
            .get::<bevy_nerfgrasp::SimulationMesh>(object)
            .is_none()
        {
            return Err(Error::invalid(
                "object",
                format!("\"{name}\" has no true shape to grasp"),
            ));
        }
        let k = self.session.seen::<GraspExecuted>();
        let place = place.map(|p| self.place_target(p)).transpose()?;
        self.session
            .world()
            .write_message(bevy_nerfgrasp::ExecuteGrasp {
                object,
                grasp: grasp.core,
                trials,
                place,
            });
        let executed = self.session.wait_for::<GraspExecuted>("execute grasp", k)?;
        let outcome = GraspOutcome {
            rank,
            object: name.clone(),
            predicted: grasp.score,
            held: executed.held,
            score: executed.score,
            carried: executed.placed.as_ref().map(|p| p.held),
            placed: executed.placed.as_ref().map(|p| p.placed),
            distance_to_target: executed.placed.as_ref().map(|p| p.distance),
        };
        let held_in = executed.score.map_or(String::new(), |s| {
            format!(", held in {:.0} % of {trials} perturbed trials", 100.0 * s)
        });
        let place = executed.placed.as_ref().map_or(String::new(), |p| {
            format!(
                ", pick and place: {}, {} ({:.0} mm from the target)",
                if p.held { "carried" } else { "not carried" },
                if p.placed { "placed" } else { "not placed" },
                1000.0 * p.distance
            )
        });
        let line = format!(
            "grasp {rank} on {name}: {} in the unperturbed trial{held_in}{place}",
            if executed.held { "held" } else { "dropped" }
        );
        Ok((outcome, line))
    }
}

/// A grasp as `ProposeGrasps` lists it.
#[derive(Serialize)]
struct ListedGrasp {
    object: String,
    grasp: nerfgrasp::grasp::Grasp,
    filter: Option<nerfgrasp::grasp::filter::FilterVerdict>,
}

/// A point of the table (core x, y) in Bevy's world.
fn on_table([x, y]: [f32; 2]) -> Vec3 {
    bevy_nerfgrasp::coords::from_core_point(Vec3::new(x, y, 0.0))
}

/// The pick-and-place target of putting an object into `bin`.
pub(super) fn bin_target(bin: &nerfgrasp::grasp::pick_place::Bin) -> bevy_nerfgrasp::PlaceTarget {
    bevy_nerfgrasp::PlaceTarget {
        at: on_table(bin.centre),
        bin: Some(bevy_nerfgrasp::BinWalls {
            inner_half: Vec2::from(bin.inner_half),
            height: bin.wall_height,
            thickness: bin.wall_thickness,
        }),
    }
}
