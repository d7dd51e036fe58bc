//! Pick and place on a table in rapier: the objects rest on the table under gravity, and the
//! gripper runs approach → close → lift → carry → place → open → retreat with the grasp
//! trials' physics (time step, solver, contact stiffness, friction, force-capped finger
//! motors). The outcome says whether the object was held over the carry and whether it came
//! to rest within tolerance of the place target; the trajectory samples every phase.

use glam::Vec3;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::gripper::Gripper;
use super::hand::Hand;
use super::trial::{GraspObject, TrialConfig};
use crate::error::{Error, Result};
use crate::physics::{World, to_rapier};
use crate::pose::Pose;

mod controller;
pub use controller::{Command, Observation, PickPlaceController};

/// How a pick-and-place run moves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickPlaceConfig {
    /// Physics, finger force and closing, as in the grasp trials.
    pub trial: TrialConfig,
    /// The palm starts this far back along the approach axis, metres.
    pub approach_distance: f32,
    /// Seconds for the approach, and for the retreat back along it.
    pub approach_time: f32,
    /// The hand rises at least this far after closing, in `lift_time`; further where the
    /// object, hanging from the grip, could reach lower than `carry_height` above the table.
    pub lift_height: f32,
    /// Seconds for a lift of `lift_height` (a higher lift takes longer, at the same peak
    /// acceleration), and for the lowering onto the place.
    pub lift_time: f32,
    /// The lowest the carried object may reach above the table, metres: over the bin's walls
    /// and the shoes left lying, so that the carry strikes neither.
    pub carry_height: f32,
    /// Mean horizontal speed of the carry, m/s (every motion is eased from rest to rest).
    pub carry_speed: f32,
    /// The object is set down from this high above where it was picked, metres.
    pub place_clearance: f32,
    /// Seconds for the fingers to open after the place.
    pub open_time: f32,
    /// Simulated seconds after the retreat for the object to come to rest.
    pub settle_time: f32,
    /// A placement counts within this distance of the target (horizontal), metres.
    pub tolerance: f32,
    /// Trajectory samples per simulated second.
    pub sample_hz: f32,
}

impl Default for PickPlaceConfig {
    fn default() -> Self {
        PickPlaceConfig {
            // 240 Hz: the pick and place is stepped by hand or by bevy_rapier one step a frame,
            // and carries an object past others on a table, where the trials' 120 Hz steps
            // were never checked.
            trial: TrialConfig::reference(),
            approach_distance: 0.08,
            approach_time: 0.4,
            lift_height: 0.15,
            lift_time: 0.6,
            carry_height: 0.15,
            carry_speed: 0.3,
            place_clearance: 0.005,
            open_time: 0.4,
            settle_time: 0.5,
            tolerance: 0.05,
            sample_hz: 30.0,
        }
    }
}

/// Where the object goes: a spot on the table, or into a bin standing on it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Place {
    /// Its centre within the config's tolerance of (x, y).
    Spot([f32; 2]),
    /// Into this bin: its centre inside the walls.
    Bin(Bin),
}

/// An open box on the table: four walls around an inner rectangle, axis-aligned.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// Centre of the bin (x, y) on the table, world frame, metres.
    pub centre: [f32; 2],
    /// Half the inner length and width, metres.
    pub inner_half: [f32; 2],
    /// Height of the walls above the table, metres.
    pub wall_height: f32,
    /// Thickness of the walls, metres.
    pub wall_thickness: f32,
}

impl Bin {
    /// The walls as boxes on the table `z = table`: centre pose and half extents.
    pub fn walls(&self, table: f32) -> Vec<(Pose, Vec3)> {
        let [cx, cy] = self.centre;
        let [hx, hy] = self.inner_half;
        let (t, h) = (self.wall_thickness / 2.0, self.wall_height / 2.0);
        let z = table + h;
        [
            (Vec3::new(cx + hx + t, cy, z), Vec3::new(t, hy + 2.0 * t, h)),
            (Vec3::new(cx - hx - t, cy, z), Vec3::new(t, hy + 2.0 * t, h)),
            (Vec3::new(cx, cy + hy + t, z), Vec3::new(hx, t, h)),
            (Vec3::new(cx, cy - hy - t, z), Vec3::new(hx, t, h)),
        ]
        .into_iter()
        .map(|(c, half)| (Pose::from_translation(c).expect("finite"), half))
        .collect()
    }

    /// Whether a point's (x, y) lies inside the walls.
    pub fn contains(&self, p: Vec3) -> bool {
        (p.x - self.centre[0]).abs() <= self.inner_half[0]
            && (p.y - self.centre[1]).abs() <= self.inner_half[1]
    }
}

impl Place {
    /// Where the object should end up (x, y): the spot, or the bin's centre.
    pub fn centre(&self) -> glam::Vec2 {
        match self {
            Place::Spot(at) => (*at).into(),
            Place::Bin(bin) => bin.centre.into(),
        }
    }
}

/// The phases, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// The palm moves in from `approach_distance` back to the grasp, fingers open.
    Approach,
    /// The fingers close.
    Close,
    /// The hand rises.
    Lift,
    /// The hand carries the object horizontally over the target.
    Carry,
    /// The hand lowers the object to `place_clearance` above the height it was picked from.
    Place,
    /// The fingers open.
    Open,
    /// The palm moves back out along the approach.
    Retreat,
    /// The object comes to rest.
    Settle,
}

/// The gripper and the picked object at one moment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Simulated seconds since the start.
    pub time: f32,
    /// The phase running.
    pub phase: Phase,
    /// Tool-centre pose.
    pub tcp: Pose,
    /// Finger joint values, metres.
    pub fingers: [f32; 2],
    /// The picked object's pose, world frame.
    pub object: Pose,
}

/// What a pick and place did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickPlaceOutcome {
    /// The open gripper already intersected an object at the grasp or approach pose: nothing
    /// was run.
    pub collided_open: bool,
    /// Both fingers still touched the object at the end of the carry.
    pub held: bool,
    /// The object rests within tolerance of the spot (or inside the bin), on the table, out of
    /// the hand.
    pub placed: bool,
    /// Horizontal distance from the object's final centre to the spot or the bin's centre.
    pub distance: f32,
    /// The picked object's pose at the end, world frame.
    pub final_object: Pose,
    /// Where every object ended up (they may be bumped), in input order.
    pub final_poses: Vec<Pose>,
    /// Where the pick went wrong, if it did.
    #[serde(default)]
    pub diagnosis: Diagnosis,
    /// The gripper and the picked object sampled at `sample_hz` through every phase.
    pub trajectory: Vec<Sample>,
}

/// What the controller saw at the ends of the phases that decide a pick: how far the hand
/// pushed the object before it held it, and the phase after which it no longer held it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Diagnosis {
    /// How far the object's centre moved over the approach, metres: the open fingers or the
    /// palm struck it on the way in.
    pub approach_push: f32,
    /// How far it moved while the fingers closed (one finger meeting it before the other).
    pub close_push: f32,
    /// The first of close, lift and carry at whose end the fingers did not both touch it.
    pub lost_after: Option<Phase>,
}

impl Diagnosis {
    /// Pushed further than this on the way in counts as struck, metres.
    pub const STRUCK: f32 = 0.01;

    /// In words, for summaries: "struck on the approach (23 mm), lost in the lift".
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.approach_push > Self::STRUCK {
            parts.push(format!(
                "struck on the approach ({:.0} mm)",
                1e3 * self.approach_push
            ));
        }
        if self.close_push > Self::STRUCK {
            parts.push(format!("pushed closing ({:.0} mm)", 1e3 * self.close_push));
        }
        match self.lost_after {
            Some(Phase::Close) => parts.push("not gripped".into()),
            Some(Phase::Lift) => parts.push("slipped in the lift".into()),
            Some(Phase::Carry) => parts.push("dropped in the carry".into()),
            _ => {}
        }
        parts.join(", ")
    }
}

/// Pick `objects[picked]` with `grasp` (world frame) and set it down at `place` on the table
/// `z = table`. Every object rests at its pose on the table and takes part (and the bin's
/// walls, when there is one).
pub fn pick_and_place(
    gripper: &Gripper,
    objects: &[(GraspObject, Pose)],
    picked: usize,
    grasp: &Grasp,
    place: &Place,
    table: f32,
    config: &PickPlaceConfig,
) -> Result<PickPlaceOutcome> {
    if picked >= objects.len() {
        return Err(Error::invalid(
            "picked",
            format!("object {picked} of {}", objects.len()),
        ));
    }
    let trial = &config.trial;
    let (object, pose) = &objects[picked];
    let mut controller = PickPlaceController::new(
        gripper,
        grasp,
        place,
        (object.shape.as_ref(), *pose),
        table,
        config,
    )?;
    let shapes: Vec<(&dyn Shape, Pose)> = objects
        .iter()
        .map(|(object, pose)| (object.shape.as_ref(), *pose))
        .collect();
    if controller.blocked(gripper, &shapes) {
        return Ok(controller.blocked_outcome(objects.iter().map(|(_, p)| *p).collect()));
    }

    let mut world = table_world(table, trial);
    if let Place::Bin(bin) = place {
        for (pose, half) in bin.walls(table) {
            world.colliders.insert(
                ColliderBuilder::cuboid(half.x, half.y, half.z)
                    .position(to_rapier(&pose))
                    .friction(trial.friction),
            );
        }
    }
    let (bodies, colliders) = insert_objects(&mut world, objects, trial);
    let (body, collider) = (bodies[picked], colliders[picked]);
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let hand = Hand::insert(
        &mut world,
        gripper,
        &controller.palm_start(),
        open,
        trial,
        false,
    );
    let observe = |world: &World| Observation {
        palm: world.pose(hand.palm),
        q: hand.q(world),
        touching: hand.touching(world, collider),
        object: world.pose(body),
    };
    let mut seen = observe(&world);
    while let Some(command) = controller.next(&seen) {
        world.bodies[hand.palm].set_next_kinematic_position(to_rapier(&command.palm));
        hand.drive(&mut world, command.speed);
        world.step();
        seen = observe(&world);
    }
    let final_poses = bodies.iter().map(|&b| world.pose(b)).collect();
    Ok(controller.finish(&seen, hand.gap(&world, collider), final_poses))
}

/// The trials' physics with gravity on and the table `z = table` as ground: the world of the
/// pick and place, the clutter trials and a scene left to settle.
pub(crate) fn table_world(table: f32, trial: &TrialConfig) -> World {
    let mut world = World::new(&crate::physics::PhysicsConfig {
        gravity: crate::physics::PhysicsConfig::default().gravity,
        ..trial.physics()
    });
    world.add_ground(table, trial.friction);
    world
}

/// Every object as a dynamic body at its pose with the trials' density and friction: the
/// bodies and their colliders, in input order.
pub(crate) fn insert_objects(
    world: &mut World,
    objects: &[(GraspObject, Pose)],
    trial: &TrialConfig,
) -> (Vec<RigidBodyHandle>, Vec<ColliderHandle>) {
    objects
        .iter()
        .map(|(object, pose)| {
            let body = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(to_rapier(pose))
                    .can_sleep(false),
            );
            let collider = world.colliders.insert_with_parent(
                ColliderBuilder::new(object.shape.clone())
                    .mass_properties(object.mass_properties(trial.object_density))
                    .friction(trial.friction),
                body,
                &mut world.bodies,
            );
            (body, collider)
        })
        .unzip()
}

#[cfg(test)]
mod tests;
