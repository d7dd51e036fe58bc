//! Grasp trials in rapier3d: the gripper (loaded through rapier3d-urdf) closes on a free object
//! with force-capped finger motors, then gravity comes on and the hand lifts and shakes; the
//! grasp holds if both fingers still touch the object. A grasp's score is the fraction of
//! trials, each with the grasp pose randomly perturbed, that hold.
//!
//! Physics parameters (see `TrialConfig::default` and the README):
//! - 240 Hz steps with 8 solver iterations, and contacts stiffened to 240 Hz (ζ = 1). At
//!   rapier's default 30 Hz contact softness a 20 N grip sinks over a centimetre into the object.
//! - Coulomb friction 1.0 on fingers and object (rubber pads on a shoe).
//! - Finger motors are velocity-driven and force-based, capped at 20 N (or the URDF effort if
//!   lower), so that force is in newtons: they close at 0.1 m/s, then squeeze at the cap once
//!   a pad touches. The caps are skewed slightly to keep the object centred (coupled fingers).
//!   The fingers cannot sleep, or a slow finger would stop. Finger masses in the URDFs
//!   (0.15 kg) include the drive's reflected inertia.
//! - Gravity is off while the fingers close, as in ACRONYM-style labelling, so a free object does
//!   not fall before it is grasped. Then the hand lifts 10 cm in 0.5 s and shakes ±15° about two
//!   axes at 2 Hz for 1 s. The lift eases in and out (a cosine profile, peak acceleration
//!   h·π²/(2T²) ≈ 2 m/s²), as an arm's trajectory does: a lift that jumps to full speed in one
//!   step jerks a just-held object by 0.2 m/s, so the verdict would depend on the jerk rather than
//!   on whether the grip can carry the object's weight.
//! - A trial that has failed stops simulating ([`TrialConfig::early_stop`]): a hand that closed
//!   on nothing, or that no longer touches the object with either pad, cannot end up holding
//!   it.

use glam::{Quat, Vec3};
use rapier3d::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::gripper::Gripper;
use super::hand::Hand;
use crate::error::Result;
use crate::physics::{PhysicsConfig, World, to_rapier};
use crate::pose::Pose;
use crate::rng::Rng;

/// How a trial is run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialConfig {
    /// Physics time step, seconds.
    pub dt: f32,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Contact stiffness as a natural frequency, Hz (critically damped).
    pub contact_hz: f32,
    /// Largest finger force, newtons (the URDF effort caps it further).
    pub finger_force: f32,
    /// Speed at which the finger motors close, m/s.
    pub close_speed: f32,
    /// Coulomb friction coefficient of the fingers and the object.
    pub friction: f32,
    /// Object density, kg/m³ (0.15 g/cm³: a 1.5 L shoe hull weighs about 0.2 kg).
    pub object_density: f32,
    /// Seconds the fingers close for, gravity off (the limit with `settle_time`).
    pub close_time: f32,
    /// Height of the lift, metres.
    pub lift_height: f32,
    /// Seconds of the lift.
    pub lift_time: f32,
    /// Amplitude of the shake, radians.
    pub shake_angle: f32,
    /// Frequency of the shake, Hz.
    pub shake_frequency: f32,
    /// Seconds of the shake: half about X, then half about Y.
    pub shake_time: f32,
    /// Perturbation bounds of the grasp pose per trial: metres and radians.
    pub perturb_translation: f32,
    /// Rotation bound of the perturbation, radians (see `perturb_translation`).
    pub perturb_rotation: f32,
    /// Stop a trial as soon as it has failed (the verdict is the same; the full run exists to
    /// test that).
    #[serde(default = "early_stop_default")]
    pub early_stop: bool,
    /// Skip the fingers' free travel: both start this far (metres) short of where the first of
    /// them would touch the object. `None` closes from fully open, as the reference trial does.
    #[serde(default)]
    pub preclose_margin: Option<f32>,
    /// End the close phase this long (seconds) after both pads touch, instead of always closing
    /// for `close_time` (which stays the limit). `None` always closes for `close_time`.
    #[serde(default)]
    pub settle_time: Option<f32>,
    /// Continuous collision detection (see [`PhysicsConfig::ccd`]).
    #[serde(default = "ccd_default")]
    pub ccd: bool,
}

fn ccd_default() -> bool {
    true
}

fn early_stop_default() -> bool {
    true
}

impl Default for TrialConfig {
    /// The reference trial made cheaper where that does not change the judgement (see
    /// `bench physics`, which compares the two): 120 Hz steps with the same 8 substeps, the
    /// fingers' free travel skipped, the close phase ended once both pads have settled, and no
    /// continuous collision detection (the object moves with the hand; the pads are 12 mm thick
    /// and move under 5 mm a step).
    fn default() -> Self {
        TrialConfig {
            dt: crate::physics::STEP,
            preclose_margin: Some(0.002),
            settle_time: Some(0.15),
            ccd: false,
            ..TrialConfig::reference()
        }
    }
}

impl TrialConfig {
    /// The trial the first labels were made with: 240 Hz, fingers closing from fully open for
    /// the whole `close_time`.
    pub fn reference() -> Self {
        TrialConfig {
            dt: 1.0 / 240.0,
            solver_iterations: 8,
            contact_hz: crate::physics::CONTACT_HZ,
            finger_force: 20.0,
            close_speed: 0.1,
            friction: crate::physics::FRICTION,
            object_density: crate::physics::OBJECT_DENSITY,
            close_time: 0.45,
            lift_height: 0.10,
            lift_time: 0.5,
            shake_angle: 15f32.to_radians(),
            shake_frequency: 2.0,
            shake_time: 1.0,
            perturb_translation: 0.005,
            perturb_rotation: 5f32.to_radians(),
            early_stop: true,
            preclose_margin: None,
            settle_time: None,
            ccd: true,
        }
    }

    /// The physics world's settings for the trial (gravity off until the lift).
    pub fn physics(&self) -> PhysicsConfig {
        PhysicsConfig {
            dt: self.dt,
            solver_iterations: self.solver_iterations,
            contact: Some((self.contact_hz, 1.0)),
            gravity: 0.0,
            ccd: self.ccd,
        }
    }

    /// How far the hand has risen after `step` of the lift's `steps`: a cosine ease from rest to
    /// rest, so its acceleration is bounded by `lift_height·π²/(2·lift_time²)`.
    pub fn lift_offset(&self, step: usize, steps: usize) -> f32 {
        let s = (step as f32 / steps.max(1) as f32).clamp(0.0, 1.0);
        self.lift_height * 0.5 * (1.0 - (std::f32::consts::PI * s).cos())
    }
}

/// The object of a trial: its collider, in its own frame (it starts at the world origin).
#[derive(Clone)]
pub struct GraspObject {
    /// The object's collider.
    pub shape: SharedShape,
    /// The collider's mass properties at unit density, computed once: rapier would compute a
    /// compound's from every part's hull again for every trial, which costs more than the trial.
    unit_mass: MassProperties,
}

impl GraspObject {
    /// The object of a collider, with its unit-density mass properties computed.
    pub fn new(shape: SharedShape) -> Self {
        let unit_mass = shape.mass_properties(1.0);
        GraspObject { shape, unit_mass }
    }

    /// The collider's mass properties at `density`, kg/m³.
    pub fn mass_properties(&self, density: f32) -> MassProperties {
        MassProperties {
            inv_mass: self.unit_mass.inv_mass / density,
            inv_principal_inertia: self.unit_mass.inv_principal_inertia / density,
            ..self.unit_mass
        }
    }
}

/// Gripper and object at one moment of a trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialState {
    /// The palm's pose (trial world: the object's frame at the start).
    pub palm: Pose,
    /// Finger joint values, metres.
    pub q: [f32; 2],
    /// The object's pose (trial world).
    pub object: Pose,
}

/// What happened in one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialOutcome {
    /// Both fingers still touched the object at the end.
    pub held: bool,
    /// The open gripper already intersected the object at the grasp pose.
    pub collided_open: bool,
    /// Smallest and largest value each finger joint took.
    pub finger_travel: [(f32, f32); 2],
    /// After closing, and at the end.
    pub closed: Option<TrialState>,
    /// At the end (see `closed`).
    pub end: Option<TrialState>,
    /// Physics steps simulated (fewer when the trial stopped early).
    pub steps: usize,
}

/// Run one trial with the tool centre at `tcp` (object frame).
pub fn run_trial(
    gripper: &Gripper,
    object: &GraspObject,
    tcp: &Pose,
    config: &TrialConfig,
) -> TrialOutcome {
    let palm0 = gripper.palm_pose(tcp);
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let mut outcome = TrialOutcome {
        held: false,
        collided_open: false,
        finger_travel: [(open[0], open[0]), (open[1], open[1])],
        closed: None,
        end: None,
        steps: 0,
    };
    if gripper.intersects(&palm0, open, object.shape.as_ref(), &Pose::IDENTITY) {
        outcome.collided_open = true;
        return outcome;
    }
    let mut world = World::new(&config.physics());
    let object_body = world
        .bodies
        .insert(RigidBodyBuilder::dynamic().can_sleep(false));
    let object_collider = world.colliders.insert_with_parent(
        ColliderBuilder::new(object.shape.clone())
            .mass_properties(object.mass_properties(config.object_density))
            .friction(config.friction),
        object_body,
        &mut world.bodies,
    );
    // Both fingers close together through free space first; with `preclose_margin` that travel
    // is skipped, and the time it took comes off the close phase.
    let travel = config.preclose_margin.map_or(0.0, |margin| {
        gripper.free_travel(&palm0, object.shape.as_ref(), margin)
    });
    let q0 = [open[0] - travel, open[1] - travel];
    let hand = Hand::insert(&mut world, gripper, &palm0, q0, config, true);
    let palm = hand.palm;
    let record = |world: &World, outcome: &mut TrialOutcome| {
        for (travel, q) in outcome.finger_travel.iter_mut().zip(hand.q(world)) {
            *travel = (travel.0.min(q), travel.1.max(q));
        }
    };
    let state = |world: &World| TrialState {
        palm: world.pose(palm),
        q: hand.q(world),
        object: world.pose(object_body),
    };

    let dt = config.dt;
    let close_steps = ((config.close_time - travel / config.close_speed.max(1e-6)).max(0.0) / dt)
        .round() as usize;
    let (speed, steps) = hand.close(
        &mut world,
        object_collider,
        config,
        close_steps,
        &mut |world| record(world, &mut outcome),
    );
    outcome.steps = steps;
    outcome.closed = Some(state(&world));
    if config.early_stop && hand.touching(&world, object_collider) == [false, false] {
        // Closed on nothing: without gravity the object stays where it was, out of reach.
        outcome.end = outcome.closed;
        return outcome;
    }
    world.gravity = Vec3::new(0.0, 0.0, -9.81);

    let motion = LiftAndShake::new(gripper, &palm0, config);
    for step in 1..=motion.steps() {
        let target = motion.palm(step);
        world.bodies[palm].set_next_kinematic_position(to_rapier(&target));
        hand.drive(&mut world, speed);
        world.step();
        outcome.steps += 1;
        record(&world, &mut outcome);
        // Once neither pad touches the object it can only fall: the trial has failed.
        if config.early_stop
            && step % 12 == 0
            && hand.touching(&world, object_collider) == [false, false]
        {
            break;
        }
    }
    outcome.end = Some(state(&world));
    outcome.held = hand.touching(&world, object_collider) == [true, true];
    outcome
}

/// The palm's path once the fingers have closed: the eased lift, then the shake about the
/// lifted tool centre around two horizontal axes. Every trial (alone or in clutter) moves so.
pub(crate) struct LiftAndShake {
    palm0: Pose,
    lifted: Pose,
    pivot: Vec3,
    lift_steps: usize,
    shake_steps: usize,
    config: TrialConfig,
}

impl LiftAndShake {
    pub(crate) fn new(gripper: &Gripper, palm0: &Pose, config: &TrialConfig) -> Self {
        let lifted = Pose::from_translation(Vec3::Z * config.lift_height)
            .expect("finite")
            .compose(palm0);
        LiftAndShake {
            palm0: *palm0,
            lifted,
            pivot: lifted.compose(&gripper.tcp).translation(),
            lift_steps: (config.lift_time / config.dt).round() as usize,
            shake_steps: (config.shake_time / config.dt).round() as usize,
            config: *config,
        }
    }

    pub(crate) fn steps(&self) -> usize {
        self.lift_steps + self.shake_steps
    }

    /// The palm's kinematic target after `step` (1-based) steps.
    pub(crate) fn palm(&self, step: usize) -> Pose {
        let c = &self.config;
        if step <= self.lift_steps {
            let h = c.lift_offset(step, self.lift_steps);
            return Pose::from_translation(Vec3::Z * h)
                .expect("finite")
                .compose(&self.palm0);
        }
        let t = (step - self.lift_steps) as f32 * c.dt;
        let axis = if t < 0.5 * c.shake_time {
            Vec3::X
        } else {
            Vec3::Y
        };
        let angle = c.shake_angle * (std::f32::consts::TAU * c.shake_frequency * t).sin();
        let turn = Quat::from_axis_angle(axis, angle);
        Pose::new(turn, self.pivot - turn * self.pivot)
            .expect("rigid")
            .compose(&self.lifted)
    }
}

/// `tcp` moved by a random offset within `translation` and a random rotation of at most
/// `rotation` radians about its own centre.
pub fn perturb(tcp: &Pose, translation: f32, rotation: f32, rng: &mut Rng) -> Pose {
    let offset = loop {
        let v = Vec3::new(
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
        );
        if v.length_squared() <= 1.0 {
            break v * translation;
        }
    };
    let axis = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize_or(Vec3::Z);
    let turn = Quat::from_axis_angle(axis, rng.uniform(0.0, rotation));
    Pose::new(
        (turn * tcp.rotation()).normalize(),
        tcp.translation() + offset,
    )
    .expect("rigid")
}

/// A grasp's score: the fraction of `trials` perturbed trials that hold. Deterministic for a
/// seed; trials run in parallel.
pub fn score(
    gripper: &Gripper,
    object: &GraspObject,
    grasp: &Grasp,
    trials: usize,
    seed: u64,
    config: &TrialConfig,
) -> Result<f32> {
    let tcp = grasp.pose()?;
    let held: usize = (0..trials)
        .into_par_iter()
        .map(|t| {
            let mut rng = Rng::stream(seed, t as u64);
            let perturbed = perturb(
                &tcp,
                config.perturb_translation,
                config.perturb_rotation,
                &mut rng,
            );
            usize::from(run_trial(gripper, object, &perturbed, config).held)
        })
        .sum();
    Ok(held as f32 / trials.max(1) as f32)
}

/// Score given grasps (object frame) on a ground-truth object: the verification API that the
/// evaluation and the Bevy plugins reuse. Grasp `k` uses seed stream `k` of `seed`.
pub fn verify(
    gripper: &Gripper,
    object: &GraspObject,
    grasps: &[Grasp],
    trials: usize,
    seed: u64,
    config: &TrialConfig,
) -> Result<Vec<f32>> {
    grasps
        .iter()
        .enumerate()
        .map(|(k, g)| {
            score(
                gripper,
                object,
                g,
                trials,
                Rng::stream(seed, k as u64).next_u64(),
                config,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests;
