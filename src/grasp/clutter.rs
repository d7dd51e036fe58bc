//! Grasp trials in clutter: the picked object among its neighbours on a table, all of them
//! free bodies under gravity. The hand starts at the grasp pose (its approach checked by
//! geometry), closes, lifts and shakes as in the single-object trial ([`super::trial`]), and the
//! grasp succeeds only if the picked object is held and no neighbour came up with it or was
//! knocked away.
//!
//! Why a trial of its own: a grasp that holds a shoe alone may need to pass its fingers through
//! the shoe beside it, pinch a neighbour with it, or drag the pile along; the single-object
//! trial cannot see any of that.

use glam::Vec3;
use rapier3d::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::gripper::Gripper;
use super::hand::Hand;
use super::pick_place::{insert_objects, table_world};
use super::trial::{GraspObject, LiftAndShake, TrialConfig, perturb};
use crate::error::{Error, Result};
use crate::physics::{World, to_rapier};
use crate::pose::Pose;
use crate::rng::Rng;

/// How a clutter trial runs and judges.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClutterConfig {
    /// Physics, fingers, lift, shake and perturbation of the single-object trial; gravity is on
    /// throughout, since everything rests on the table.
    pub trial: TrialConfig,
    /// The open gripper must be clear of everything from this far back along its approach
    /// (metres) to the grasp: a hand that would strike something on the way in is refused
    /// before it moves.
    pub approach_distance: f32,
    /// A neighbour whose centre rose this much (metres) at any moment came up with the hand.
    pub lifted: f32,
    /// A neighbour whose centre ends this far (metres) from where it rested was knocked away.
    pub displaced: f32,
}

impl Default for ClutterConfig {
    fn default() -> Self {
        ClutterConfig {
            // Lifted as high as the pick and place lifts, so that a shaken shoe swings clear of
            // the pile it came from.
            trial: TrialConfig {
                lift_height: 0.15,
                ..TrialConfig::default()
            },
            approach_distance: 0.08,
            lifted: 0.03,
            displaced: 0.05,
        }
    }
}

impl ClutterConfig {
    /// Check that the distances lie in 0..=1 m.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("approach_distance", self.approach_distance),
            ("lifted", self.lifted),
            ("displaced", self.displaced),
        ] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(Error::invalid(
                    format!("clutter.{name}"),
                    format!("{value} is not a distance in 0..=1 m"),
                ));
            }
        }
        Ok(())
    }
}

/// What the open gripper meets before it moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Obstacle {
    /// The table.
    Table,
    /// The object to be picked.
    Picked,
    /// Another object, by its index.
    Neighbour(usize),
}

/// One clutter trial.
#[derive(Clone, Debug, PartialEq)]
pub struct ClutterOutcome {
    /// The open gripper met this at the grasp or on its approach: nothing was simulated.
    pub blocked: Option<Obstacle>,
    /// Both pads touch the picked object at the end.
    pub held: bool,
    /// Neighbours that rose with the hand, and neighbours knocked away.
    pub lifted: Vec<usize>,
    /// Neighbours knocked away (see `lifted`).
    pub displaced: Vec<usize>,
    /// Physics steps simulated.
    pub steps: usize,
}

impl ClutterOutcome {
    /// Held, and nothing else carried off or scattered.
    pub fn success(&self) -> bool {
        self.blocked.is_none() && self.held && self.lifted.is_empty() && self.displaced.is_empty()
    }
}

/// The table as a solid for geometric checks: the half-space under the plane `z = table` (a
/// slab of tens of metres loses the millimetres to GJK's tolerance).
fn table_slab(table: f32) -> Result<(HalfSpace, Pose)> {
    let pose = Pose::from_translation(Vec3::new(0.0, 0.0, table))?;
    Ok((HalfSpace::new(Vec3::Z), pose))
}

/// What the open gripper with its tool centre at `tcp` (world) meets, at the grasp or anywhere
/// on the straight approach from `approach_distance` back (checked every centimetre): the
/// table first, then the picked object, then the neighbours in order. A table height or
/// distance that is not finite, or an object index out of range, is an error.
pub fn obstacle(
    gripper: &Gripper,
    objects: &[(GraspObject, Pose)],
    picked: usize,
    tcp: &Pose,
    table: f32,
    approach_distance: f32,
) -> Result<Option<Obstacle>> {
    check_scene(objects, picked, table)?;
    if !(approach_distance.is_finite() && (0.0..=1.0).contains(&approach_distance)) {
        return Err(Error::invalid(
            "approach_distance",
            format!("{approach_distance} is not a distance in 0..=1 m"),
        ));
    }
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let palm = gripper.palm_pose(tcp);
    let palms = super::approach_path(&palm, tcp.rotation() * Vec3::Z, approach_distance);
    let (slab, slab_pose) = table_slab(table)?;
    let meets = |shape: &dyn Shape, pose: &Pose| {
        palms
            .iter()
            .any(|p| gripper.intersects(p, open, shape, pose))
    };
    if meets(&slab, &slab_pose) {
        return Ok(Some(Obstacle::Table));
    }
    let order = std::iter::once(picked).chain((0..objects.len()).filter(|&i| i != picked));
    for i in order {
        let (object, pose) = &objects[i];
        if meets(object.shape.as_ref(), pose) {
            return Ok(Some(if i == picked {
                Obstacle::Picked
            } else {
                Obstacle::Neighbour(i)
            }));
        }
    }
    Ok(None)
}

/// Check the objects and the picked index.
fn check_scene(objects: &[(GraspObject, Pose)], picked: usize, table: f32) -> Result<()> {
    if picked >= objects.len() {
        return Err(Error::invalid(
            "picked",
            format!("object {picked} of {}", objects.len()),
        ));
    }
    if !table.is_finite() {
        return Err(Error::invalid("table", format!("{table} is not a height")));
    }
    Ok(())
}

/// One trial of picking `objects[picked]` with the tool centre at `tcp` (world frame), every
/// object resting at its pose on the table `z = table`.
pub fn run_clutter_trial(
    gripper: &Gripper,
    objects: &[(GraspObject, Pose)],
    picked: usize,
    tcp: &Pose,
    table: f32,
    config: &ClutterConfig,
) -> Result<ClutterOutcome> {
    check_scene(objects, picked, table)?;
    config.validate()?;
    let trial = &config.trial;
    let mut outcome = ClutterOutcome {
        blocked: obstacle(
            gripper,
            objects,
            picked,
            tcp,
            table,
            config.approach_distance,
        )?,
        held: false,
        lifted: Vec::new(),
        displaced: Vec::new(),
        steps: 0,
    };
    if outcome.blocked.is_some() {
        return Ok(outcome);
    }
    let palm0 = gripper.palm_pose(tcp);
    let mut world = table_world(table, trial);
    let (bodies, colliders) = insert_objects(&mut world, objects, trial);
    // The free travel is the least over everything the fingers could meet while closing.
    let travel = trial.preclose_margin.map_or(0.0, |margin| {
        objects
            .iter()
            .map(|(object, pose)| {
                gripper.free_travel(
                    &pose.inverse().compose(&palm0),
                    object.shape.as_ref(),
                    margin,
                )
            })
            .fold(f32::INFINITY, f32::min)
    });
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let hand = Hand::insert(
        &mut world,
        gripper,
        &palm0,
        [open[0] - travel, open[1] - travel],
        trial,
        true,
    );
    let start: Vec<Vec3> = objects.iter().map(|(_, p)| p.translation()).collect();
    let mut rise = vec![0.0f32; objects.len()];
    let mut watch = |world: &World| {
        for ((r, &b), s) in rise.iter_mut().zip(&bodies).zip(&start) {
            *r = r.max(world.bodies[b].translation().z - s.z);
        }
    };
    let target = colliders[picked];
    let close_steps = ((trial.close_time - travel / trial.close_speed.max(1e-6)).max(0.0)
        / trial.dt)
        .round() as usize;
    let (speed, steps) = hand.close(&mut world, target, trial, close_steps, &mut watch);
    outcome.steps = steps;
    if !(trial.early_stop && hand.touching(&world, target) == [false, false]) {
        let motion = LiftAndShake::new(gripper, &palm0, trial);
        for step in 1..=motion.steps() {
            world.bodies[hand.palm].set_next_kinematic_position(to_rapier(&motion.palm(step)));
            hand.drive(&mut world, speed);
            world.step();
            outcome.steps += 1;
            watch(&world);
            if trial.early_stop && step % 12 == 0 && hand.touching(&world, target) == [false, false]
            {
                break;
            }
        }
        outcome.held = hand.touching(&world, target) == [true, true];
    }
    for (i, (&b, s)) in bodies.iter().zip(&start).enumerate() {
        if i == picked {
            continue;
        }
        if rise[i] >= config.lifted {
            outcome.lifted.push(i);
        }
        let moved = world.bodies[b].translation() - *s;
        if moved.truncate().length() >= config.displaced {
            outcome.displaced.push(i);
        }
    }
    Ok(outcome)
}

/// Longest a scene is left to settle ([`settle`]), seconds.
pub const MAX_SETTLE: f32 = 5.0;

/// Where `objects` come to rest on the table `z = table` after `seconds` under gravity with no
/// hand among them. Why: fitted shapes at the poses they were fitted at touch the table and
/// one another only to within millimetres, so they sink, float or interpenetrate; a rehearsal
/// that started from those poses would count their settling as a knocked neighbour.
pub fn settle(
    objects: &[(GraspObject, Pose)],
    table: f32,
    trial: &TrialConfig,
    seconds: f32,
) -> Result<Vec<Pose>> {
    if !table.is_finite() {
        return Err(Error::invalid("table", format!("{table} is not a height")));
    }
    if !(seconds.is_finite() && (0.0..=MAX_SETTLE).contains(&seconds)) {
        return Err(Error::invalid(
            "settle",
            format!("{seconds} is not a time in 0..={MAX_SETTLE} s"),
        ));
    }
    let mut world = table_world(table, trial);
    let (bodies, _) = insert_objects(&mut world, objects, trial);
    for _ in 0..(seconds / trial.dt).round() as usize {
        world.step();
    }
    Ok(bodies.iter().map(|&b| world.pose(b)).collect())
}

/// A grasp's clutter score and why its trials failed, as fractions of the trials.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClutterScore {
    /// Trials that succeeded ([`ClutterOutcome::success`]).
    pub score: f32,
    /// Trials refused before moving: the gripper met the table, the picked object, or a
    /// neighbour.
    pub blocked_table: f32,
    /// Trials refused at the picked object (see `blocked_table`).
    pub blocked_picked: f32,
    /// Trials refused at a neighbour (see `blocked_table`).
    pub blocked_neighbour: f32,
    /// Trials in which a neighbour came up with the hand, or was knocked away.
    pub lifted: f32,
    /// Trials in which a neighbour was knocked away (see `lifted`).
    pub displaced: f32,
}

/// Score `grasp` (world frame) on `objects[picked]` in `trials` perturbed clutter trials (the
/// single-object trial's perturbation). Deterministic for a seed; trials run in parallel.
#[allow(clippy::too_many_arguments)]
pub fn clutter_score(
    gripper: &Gripper,
    objects: &[(GraspObject, Pose)],
    picked: usize,
    grasp: &Grasp,
    table: f32,
    trials: usize,
    seed: u64,
    config: &ClutterConfig,
) -> Result<ClutterScore> {
    let tcp = grasp.pose()?;
    let t = &config.trial;
    let outcomes = (0..trials)
        .into_par_iter()
        .map(|k| {
            let mut rng = Rng::stream(seed, k as u64);
            let perturbed = perturb(&tcp, t.perturb_translation, t.perturb_rotation, &mut rng);
            run_clutter_trial(gripper, objects, picked, &perturbed, table, config)
        })
        .collect::<Result<Vec<_>>>()?;
    let n = trials.max(1) as f32;
    let share =
        |f: &dyn Fn(&ClutterOutcome) -> bool| outcomes.iter().filter(|o| f(o)).count() as f32 / n;
    Ok(ClutterScore {
        score: share(&|o| o.success()),
        blocked_table: share(&|o| o.blocked == Some(Obstacle::Table)),
        blocked_picked: share(&|o| o.blocked == Some(Obstacle::Picked)),
        blocked_neighbour: share(&|o| matches!(o.blocked, Some(Obstacle::Neighbour(_)))),
        lifted: share(&|o| !o.lifted.is_empty()),
        displaced: share(&|o| !o.displaced.is_empty()),
    })
}

#[cfg(test)]
mod tests;
