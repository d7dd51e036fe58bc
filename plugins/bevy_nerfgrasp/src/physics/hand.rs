//! The URDF gripper as bevy_rapier entities: each link of rapier3d-urdf's robot a rigid body
//! (the palm kinematic, moved by the arm), its colliders child entities, each joint an
//! `ImpulseJoint` on its child link. The motor law, joint value and gap are the core's
//! (`nerfgrasp::grasp::hand`), so this hand drives exactly as the grasp trials' one.

use bevy::prelude::*;
use bevy_rapier3d::prelude::{
    AdditionalMassProperties, Collider, ColliderMassProperties, CollisionGroups, Friction,
    GenericJoint, Group, ImpulseJoint, MassProperties, RapierContext, RigidBody, Sleeping,
    TypedJoint,
};
use nerfgrasp::grasp::gripper::Gripper;
use nerfgrasp::grasp::hand::{
    drive_finger, finger_caps, finger_force, gap, gripper_robot, link_index, pair_touches,
    prismatic_value,
};
use nerfgrasp::grasp::trial::TrialConfig;
use nerfgrasp::pose::Pose;
use rapier3d::dynamics::RigidBodyAdditionalMassProps;

use super::context::link as in_context;
use crate::coords::body_transform;

/// A link of a gripper spawned by a pick and place.
#[derive(Component, Clone, Debug)]
pub struct GripperLink {
    /// The link's URDF name.
    pub name: String,
}

/// A collider of a [`GripperLink`], a child entity of it.
#[derive(Component, Clone, Copy, Debug)]
pub struct GripperCollider;

/// The entities of a spawned gripper.
#[derive(Clone, Debug)]
pub(crate) struct SpawnedHand {
    /// Every link, palm first.
    pub links: Vec<Entity>,
    pub palm: Entity,
    /// Each finger's link, which carries its joint.
    pub fingers: [Entity; 2],
    pub finger_colliders: [Vec<Entity>; 2],
    /// Finger force cap, newtons.
    force: f32,
}

/// A rapier pose from a Bevy transform (any frame: joint values and distances do not care).
fn rapier_pose(t: &Transform) -> rapier3d::math::Pose {
    rapier3d::math::Pose::from_parts(t.translation, t.rotation)
}

fn rapier_global(t: &GlobalTransform) -> rapier3d::math::Pose {
    let (_, rotation, translation) = t.to_scale_rotation_translation();
    rapier3d::math::Pose::from_parts(translation, rotation)
}

impl SpawnedHand {
    /// Spawn `gripper` in the rapier `context` with its palm at `palm0` (core world) and its
    /// fingers open.
    pub fn spawn(
        commands: &mut Commands,
        context: Entity,
        gripper: &Gripper,
        palm0: &Pose,
        config: &TrialConfig,
    ) -> SpawnedHand {
        let robot = gripper_robot(gripper, config);
        let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
        let poses = gripper.link_poses(palm0, open);
        let palm_index = link_index(gripper, &gripper.spec.palm_link);
        let mut colliders_of = vec![Vec::new(); robot.links.len()];
        let links: Vec<Entity> = robot
            .links
            .iter()
            .zip(&gripper.robot.links)
            .enumerate()
            .map(|(i, (link, urdf))| {
                let kind = if i == palm_index {
                    RigidBody::KinematicPositionBased
                } else {
                    RigidBody::Dynamic
                };
                let mass = match link
                    .body
                    .mass_properties()
                    .additional_local_mprops
                    .as_deref()
                {
                    Some(RigidBodyAdditionalMassProps::MassProps(m)) => {
                        AdditionalMassProperties::MassProperties(MassProperties::from_rapier(*m))
                    }
                    Some(RigidBodyAdditionalMassProps::Mass(m)) => {
                        AdditionalMassProperties::Mass(*m)
                    }
                    None => AdditionalMassProperties::Mass(0.0),
                };
                let pose = poses.get(&urdf.name).copied().unwrap_or(*palm0);
                let mut entity = commands.spawn((
                    GripperLink {
                        name: urdf.name.clone(),
                    },
                    Name::new(format!("gripper/{}", urdf.name)),
                    in_context(context),
                    kind,
                    mass,
                    Sleeping::disabled(),
                    body_transform(&pose),
                ));
                entity.with_children(|parent| {
                    for c in &link.colliders {
                        let c = &c.collider;
                        // Not yet attached to a body, a collider's position is its pose in
                        // the link's frame.
                        let p = c.position_wrt_parent().unwrap_or(c.position());
                        let local =
                            Transform::from_translation(p.translation).with_rotation(p.rotation);
                        let groups = c.collision_groups();
                        let id = parent
                            .spawn((
                                GripperCollider,
                                in_context(context),
                                Collider::from(c.shared_shape().clone()),
                                local,
                                Friction::coefficient(c.friction()),
                                ColliderMassProperties::Density(c.density()),
                                CollisionGroups::new(
                                    Group::from_bits_truncate(groups.memberships.bits()),
                                    Group::from_bits_truncate(groups.filter.bits()),
                                ),
                            ))
                            .id();
                        colliders_of[i].push(id);
                    }
                });
                entity.id()
            })
            .collect();
        for joint in robot.joints {
            commands
                .entity(links[joint.link2])
                .insert(ImpulseJoint::new(
                    links[joint.link1],
                    TypedJoint::GenericJoint(GenericJoint { raw: joint.joint }),
                ));
        }
        let finger = |k: usize| link_index(gripper, &gripper.fingers[k].link);
        SpawnedHand {
            palm: links[palm_index],
            fingers: [links[finger(0)], links[finger(1)]],
            finger_colliders: [
                colliders_of[finger(0)].clone(),
                colliders_of[finger(1)].clone(),
            ],
            links,
            force: finger_force(gripper, config),
        }
    }

    /// Each finger's joint value, metres; `None` until the entities exist.
    pub fn q(
        &self,
        bodies: &Query<&mut Transform, With<GripperLink>>,
        joints: &Query<&mut ImpulseJoint>,
    ) -> Option<[f32; 2]> {
        let palm = rapier_pose(bodies.get(self.palm).ok()?);
        let mut q = [0.0; 2];
        for (k, &finger) in self.fingers.iter().enumerate() {
            let joint = joints.get(finger).ok()?;
            let body1 = bodies.get(joint.parent).map_or(palm, rapier_pose);
            let body2 = rapier_pose(bodies.get(finger).ok()?);
            q[k] = prismatic_value(&body1, &body2, &joint.data.as_ref().raw);
        }
        Some(q)
    }

    /// Whether each finger touches `object` (a collider entity).
    pub fn touching(&self, context: &RapierContext, object: Entity) -> [bool; 2] {
        self.finger_colliders.clone().map(|colliders| {
            colliders.iter().any(|&c| {
                context
                    .contact_pair(c, object)
                    .is_some_and(|pair| pair_touches(pair.raw))
            })
        })
    }

    /// Set the finger motors for closing at `speed` (opening when negative).
    pub fn drive(&self, q: [f32; 2], speed: f32, joints: &mut Query<&mut ImpulseJoint>) {
        for (&finger, cap) in self.fingers.iter().zip(finger_caps(q, self.force)) {
            if let Ok(mut joint) = joints.get_mut(finger) {
                drive_finger(&mut joint.data.as_mut().raw, speed, cap);
            }
        }
    }

    /// The smallest distance between a finger and the `object` collider entity, metres.
    pub fn gap(
        &self,
        colliders: &Query<(&Collider, &GlobalTransform)>,
        object: Entity,
    ) -> Option<f32> {
        let (shape, at) = colliders.get(object).ok()?;
        let fingers: Vec<_> = self
            .finger_colliders
            .iter()
            .flatten()
            .filter_map(|&c| colliders.get(c).ok())
            .map(|(s, t)| (rapier_global(t), &*s.raw))
            .collect();
        Some(gap(
            fingers
                .iter()
                .map(|(p, s)| (*p, *s as &dyn rapier3d::geometry::Shape)),
            (rapier_global(at), &*shape.raw),
        ))
    }

    pub fn despawn(&self, commands: &mut Commands) {
        for &link in &self.links {
            commands.entity(link).despawn();
        }
    }
}
