//! The gripper's hand in rapier: the URDF as bodies and joints (through rapier3d-urdf), the
//! force-capped finger motors, and the contact and gap queries that say whether it holds.
//!
//! The pieces that do not depend on whose rapier world the hand lives in (the loader options,
//! the motor law, the joint value, the gap) are free functions, so that the grasp trials, the
//! pick and place and the Bevy plugin's physics drive a hand identically.

use std::path::Path;

use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfCollider, UrdfLoaderOptions, UrdfRobot};

use super::gripper::Gripper;
use super::trial::TrialConfig;
use crate::physics::{World, to_rapier};
use crate::pose::Pose;

/// The gripper's collision group: it collides with everything but itself.
pub const GRIPPER_GROUP: Group = Group::GROUP_1;

/// Motor velocity gain, high so each motor acts as a velocity constraint limited only by its
/// force cap.
pub const MOTOR_GAIN: f32 = 1.0e4;

/// Target closing speed once in contact, m/s. rapier solves a motor against the finger's own
/// inertia, so a stalled finger pushes with about m·v per substep: at the approach speed
/// (0.1 m/s) a 20 N finger squeezed with only 8 N; from 0.5 m/s on it reaches its cap.
pub const SQUEEZE_SPEED: f32 = 1.0;

/// How strongly the force caps re-centre an object: a 1 cm offset skews them by 10 %.
const CENTRING_GAIN: f32 = 10.0;
const MAX_SKEW: f32 = 0.25;

/// The gripper's URDF as rapier bodies, colliders and joints, all at the URDF's rest pose:
/// dynamic bodies that never sleep (a slow finger must not stop), massless colliders (the
/// URDF's inertials carry the mass) with the trials' friction, in [`GRIPPER_GROUP`].
///
/// rapier3d-urdf builds the primitives; it is built without mesh loaders (and would not
/// resolve `package://` paths), so each mesh collision is the gripper's own convex hull of it,
/// read through [`crate::urdf`] as every other use of the gripper's geometry is.
pub fn gripper_robot(gripper: &Gripper, config: &TrialConfig) -> UrdfRobot {
    let options = UrdfLoaderOptions {
        squeeze_empty_fixed_links: false,
        make_roots_fixed: false,
        enable_joint_collisions: false,
        rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
        collider_blueprint: ColliderBuilder::default()
            .density(0.0)
            .friction(config.friction)
            .collision_groups(InteractionGroups::new(
                GRIPPER_GROUP,
                !GRIPPER_GROUP,
                InteractionTestMode::And,
            )),
        ..Default::default()
    };
    let blueprint = options.collider_blueprint.clone();
    let mut robot = UrdfRobot::from_robot(
        &gripper.robot,
        options,
        gripper.path.parent().unwrap_or(Path::new("")),
    );
    // `Gripper::shapes` holds one hull per collision element, link by link, in URDF order.
    let mut shapes = gripper.shapes.iter();
    for (link, urdf) in robot.links.iter_mut().zip(&gripper.robot.links) {
        for collision in &urdf.collision {
            let Some(shape) = shapes.next() else {
                break;
            };
            if matches!(collision.geometry, urdf_rs::Geometry::Mesh { .. }) {
                let mut collider = blueprint.clone();
                collider.shape = shape.shape.clone();
                collider.position = to_rapier(&shape.origin);
                link.colliders.push(UrdfCollider {
                    collider: collider.build(),
                    visual: None,
                });
            }
        }
    }
    robot
}

/// Index of a link in the URDF (and so in [`UrdfRobot::links`]).
pub fn link_index(gripper: &Gripper, name: &str) -> usize {
    gripper
        .robot
        .links
        .iter()
        .position(|l| l.name == name)
        .expect("a loaded gripper's links exist")
}

/// Index of a joint in the URDF (and so in [`UrdfRobot::joints`]).
pub fn joint_index(gripper: &Gripper, name: &str) -> usize {
    gripper
        .robot
        .joints
        .iter()
        .position(|j| j.name == name)
        .expect("a loaded gripper's joints exist")
}

/// The finger force cap, newtons: the trials' force, or the URDF effort if lower.
pub fn finger_force(gripper: &Gripper, config: &TrialConfig) -> f32 {
    config.finger_force.min(
        gripper.fingers[0]
            .effort
            .min(gripper.fingers[1].effort)
            .max(1e-3),
    )
}

/// Each finger's force cap. Two equal forces leave a squeezed object free to drift sideways
/// (the pair is neutrally stable), so the caps are skewed by how far the object sits off
/// centre (the fingers' values `q` differ), as a real hand's linkage keeps its fingers
/// symmetric.
pub fn finger_caps(q: [f32; 2], force: f32) -> [f32; 2] {
    let skew = (CENTRING_GAIN * (q[0] - q[1])).clamp(-MAX_SKEW, MAX_SKEW);
    [force * (1.0 + skew), force * (1.0 - skew)]
}

/// Set a finger joint's motor: close at `speed` (open when negative) with at most `cap`
/// newtons.
pub fn drive_finger(joint: &mut GenericJoint, speed: f32, cap: f32) {
    if let Some(prismatic) = joint.as_prismatic_mut() {
        prismatic
            .set_motor_model(MotorModel::ForceBased)
            .set_motor_velocity(-speed, MOTOR_GAIN)
            .set_motor_max_force(cap);
    }
}

/// The closing speed for the next step: the approach speed until a pad touches, then the
/// squeeze, a velocity target far beyond what contact allows, which keeps the motors at their
/// force caps.
pub fn closing_speed(speed: f32, touching: [bool; 2]) -> f32 {
    if speed < SQUEEZE_SPEED && touching.contains(&true) {
        SQUEEZE_SPEED
    } else {
        speed
    }
}

/// A prismatic joint's value (the finger's opening), metres, from its two bodies' poses.
pub fn prismatic_value(
    body1: &rapier3d::math::Pose,
    body2: &rapier3d::math::Pose,
    joint: &GenericJoint,
) -> f32 {
    let f1 = *body1 * joint.local_frame1;
    let f2 = *body2 * joint.local_frame2;
    (f1.inverse() * f2).translation.x
}

/// The smallest distance between any of `fingers` and `object`, metres (0 when they
/// overlap). Each collider is its world pose and shape.
pub fn gap<'a>(
    fingers: impl IntoIterator<Item = (rapier3d::math::Pose, &'a dyn Shape)>,
    object: (rapier3d::math::Pose, &dyn Shape),
) -> f32 {
    fingers
        .into_iter()
        .map(|(pose, shape)| {
            rapier3d::parry::query::distance(&pose, shape, &object.0, object.1).unwrap_or(0.0)
        })
        .fold(f32::INFINITY, f32::min)
}

/// Two colliders closer than this touch, metres.
pub const TOUCH_DISTANCE: f32 = 1e-3;

/// Whether a contact pair's colliders touch: a contact point within [`TOUCH_DISTANCE`].
/// rapier's `has_any_active_contact` also counts the speculative contacts it keeps up to its
/// prediction distance (2 cm), so a finger a centimetre short of the object would "touch".
pub fn pair_touches(pair: &ContactPair) -> bool {
    pair.manifolds
        .iter()
        .flat_map(|m| &m.points)
        .any(|p| p.dist <= TOUCH_DISTANCE)
}

/// Whether any of `colliders` is in contact with `object`.
fn touching(world: &World, colliders: &[ColliderHandle], object: ColliderHandle) -> bool {
    colliders.iter().any(|&c| {
        world
            .narrow_phase
            .contact_pair(c, object)
            .is_some_and(pair_touches)
    })
}

/// The gripper inserted into the core's [`World`]: its palm kinematic (the arm moves it), each
/// finger a prismatic joint driven by a force-capped velocity motor.
pub(crate) struct Hand {
    pub palm: RigidBodyHandle,
    fingers: [ImpulseJointHandle; 2],
    finger_colliders: [Vec<ColliderHandle>; 2],
    /// Finger force cap, newtons.
    force: f32,
}

impl Hand {
    /// Insert `gripper` with its palm at `palm0` and its fingers at values `q0`. With
    /// `drop_frames`, links with neither collider nor mass (the tool-centre frame) are left out:
    /// they would only add a fixed joint for the solver to satisfy every substep. (The pick and
    /// place keeps them, as the Bevy plugin's hand does, so that both step alike.)
    pub(crate) fn insert(
        world: &mut World,
        gripper: &Gripper,
        palm0: &Pose,
        q0: [f32; 2],
        config: &TrialConfig,
        drop_frames: bool,
    ) -> Hand {
        let handles = gripper_robot(gripper, config).insert_using_impulse_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.impulse_joints,
        );
        let body_of = |name: &str| handles.links[link_index(gripper, name)].body;
        let palm = body_of(&gripper.spec.palm_link);
        world.bodies[palm].set_body_type(RigidBodyType::KinematicPositionBased, true);
        for (name, pose) in gripper.link_poses(palm0, q0) {
            world.bodies[body_of(&name)].set_position(to_rapier(&pose), true);
        }
        let driven: Vec<RigidBodyHandle> = std::iter::once(palm)
            .chain(gripper.fingers.iter().map(|f| body_of(&f.link)))
            .collect();
        for link in &handles.links {
            let body = &world.bodies[link.body];
            if drop_frames
                && !driven.contains(&link.body)
                && body.colliders().is_empty()
                && body.mass() == 0.0
            {
                world.bodies.remove(
                    link.body,
                    &mut world.islands,
                    &mut world.colliders,
                    &mut world.impulse_joints,
                    &mut world.multibody_joints,
                    true,
                );
            }
        }
        let finger_colliders = [0, 1].map(|k| {
            world.bodies[body_of(&gripper.fingers[k].link)]
                .colliders()
                .to_vec()
        });
        Hand {
            palm,
            fingers: [0, 1]
                .map(|k| handles.joints[joint_index(gripper, &gripper.fingers[k].joint)].joint),
            finger_colliders,
            force: finger_force(gripper, config),
        }
    }

    /// Each finger's joint value (opening), metres.
    pub(crate) fn q(&self, world: &World) -> [f32; 2] {
        self.fingers.map(|j| {
            let j = world.impulse_joints.get(j).expect("finger joint exists");
            prismatic_value(
                world.bodies[j.body1()].position(),
                world.bodies[j.body2()].position(),
                &j.data,
            )
        })
    }

    /// Whether each finger touches `object`.
    pub(crate) fn touching(&self, world: &World, object: ColliderHandle) -> [bool; 2] {
        [0, 1].map(|k| touching(world, &self.finger_colliders[k], object))
    }

    /// The smallest distance between a finger and `object`, metres (0 when they overlap).
    pub(crate) fn gap(&self, world: &World, object: ColliderHandle) -> f32 {
        let o = &world.colliders[object];
        gap(
            self.finger_colliders.iter().flatten().map(|&c| {
                let f = &world.colliders[c];
                (*f.position(), f.shape())
            }),
            (*o.position(), o.shape()),
        )
    }

    /// Drive the fingers closed at `speed` (open when negative), with [`finger_caps`].
    pub(crate) fn drive(&self, world: &mut World, speed: f32) {
        let caps = finger_caps(self.q(world), self.force);
        for (&j, cap) in self.fingers.iter().zip(caps) {
            if let Some(joint) = world.impulse_joints.get_mut(j, true) {
                drive_finger(&mut joint.data, speed, cap);
            }
        }
    }

    /// Close at the approach speed for at most `steps` steps, squeezing once a pad touches
    /// ([`closing_speed`]), and stop `config.settle_time` after both pads touch when that is
    /// set. `after_step` sees the world after every step. Returns the speed to keep driving at
    /// and the steps taken.
    pub(crate) fn close(
        &self,
        world: &mut World,
        object: ColliderHandle,
        config: &TrialConfig,
        steps: usize,
        after_step: &mut dyn FnMut(&World),
    ) -> (f32, usize) {
        let settle = config.settle_time.map(|t| (t / config.dt).round() as usize);
        let mut speed = config.close_speed;
        let mut both_since = None;
        for step in 0..steps {
            let touching = self.touching(world, object);
            if let Some(settle) = settle {
                if touching == [true, true] {
                    if step - *both_since.get_or_insert(step) >= settle {
                        return (speed, step);
                    }
                } else {
                    both_since = None;
                }
            }
            speed = closing_speed(speed, touching);
            self.drive(world, speed);
            world.step();
            after_step(world);
        }
        (speed, steps)
    }
}
