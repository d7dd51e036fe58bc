//! Commands that rearrange the scene: drops in physics, moves, turns, placing, copies,
//! removals and latent swaps.

use bevy::prelude::*;
use nerfgrasp::data::falling::{DropConfig, simulate_drop};
use nerfgrasp::grasp::pick_place::PickPlaceConfig;
use nerfgrasp::physics::PhysicsConfig;
use nerfgrasp::pose::Pose;
use nerfgrasp::{Error, Result};

use super::super::session::{TrueShape, upright};
use super::{Runner, Step, step};
use bevy_nerfgrasp::coords::object_volume;
use bevy_nerfgrasp::{Latent, ObjectVolume};

/// Simulated seconds each phase of a script's `Drop` may take, the fall and the rest: a
/// pile of carved shoes creeps under rapier's contacts and can take the falling scenes'
/// 15 s without settling, which a script waits for in wall time.
const DROP_PHASE_TIME: f32 = 5.0;

impl Runner {
    pub(super) fn drop_objects(&mut self, names: &[String]) -> Result<Step> {
        let all = self.session.true_objects()?;
        let chosen: Vec<_> = all
            .into_iter()
            .filter(|(e, _, _)| {
                names.is_empty() || names.iter().any(|n| self.names.object(n).ok() == Some(*e))
            })
            .collect();
        let shapes: Vec<_> = chosen.iter().map(|(_, t, _)| t.shape.clone()).collect();
        let starts: Vec<_> = chosen.iter().map(|(_, _, p)| *p).collect();
        // The pick and place's contacts (stiff, 240 Hz) throughout: a pile settled with softer
        // ones rests millimetres deep in itself, and the first pick's stiffer contacts push it
        // apart, flinging a shoe before the hand reaches it. Damped, then undamped until a
        // trial set down there would find it still.
        let physics = PhysicsConfig {
            gravity: PhysicsConfig::default().gravity,
            ..PickPlaceConfig::default().trial.physics()
        };
        let drop = DropConfig {
            max_time: DROP_PHASE_TIME,
            ..DropConfig::default()
        };
        let settled = simulate_drop(&shapes, &starts, &drop, &physics, &physics);
        for ((e, _, _), pose) in chosen.iter().zip(&settled.poses) {
            self.session.set_pose(*e, pose);
        }
        Ok(step(
            format!(
                "{} objects {} after {:.2} simulated s",
                chosen.len(),
                if settled.at_rest {
                    "came to rest"
                } else {
                    "were still moving"
                },
                settled.time
            ),
            vec![],
        ))
    }

    pub(super) fn move_to(&mut self, object: &str, to: [f32; 3]) -> Result<Step> {
        let e = self.names.object(object)?;
        let pose = self.session.pose(e)?;
        self.session
            .set_pose(e, &Pose::new(pose.rotation(), Vec3::from_array(to))?);
        Ok(step(format!("{object} to {to:?}"), vec![]))
    }

    pub(super) fn rotate(&mut self, object: &str, yaw: f32) -> Result<Step> {
        let e = self.names.object(object)?;
        let pose = self.session.pose(e)?;
        let turned = Pose::new(
            Quat::from_rotation_z(yaw.to_radians()) * pose.rotation(),
            pose.translation(),
        )?;
        self.session.set_pose(e, &turned);
        Ok(step(format!("{object} by {yaw}°"), vec![]))
    }

    pub(super) fn place_on_table(&mut self, object: &str, at: [f32; 2], yaw: f32) -> Result<Step> {
        let e = self.names.object(object)?;
        let volume = self
            .session
            .world()
            .get::<ObjectVolume>(e)
            .map(|v| object_volume(&v.0));
        let hz = volume.map_or(0.0, |v| v.bounding_half_extents().z);
        self.session.set_pose(e, &upright([at[0], at[1], hz], yaw)?);
        Ok(step(format!("{object} upright at {at:?}, {yaw}°"), vec![]))
    }

    pub(super) fn duplicate(&mut self, object: &str, name: &str, offset: [f32; 3]) -> Result<Step> {
        let source = self.names.object(object)?;
        let pose = self.session.pose(source)?;
        let world = self.session.world();
        let volume = world
            .get::<ObjectVolume>(source)
            .map(|v| object_volume(&v.0));
        let latent = world.get::<Latent>(source).cloned().unwrap_or_default();
        let truth = world.get::<TrueShape>(source).map(|t| t.0.clone());
        let volume = volume
            .ok_or_else(|| Error::invalid("object", format!("\"{object}\" has no volume")))?;
        let moved = nerfgrasp::pose::Pose::new(
            pose.rotation(),
            pose.translation() + Vec3::from_array(offset),
        )?;
        let entity = self
            .session
            .spawn_object(name, &moved, &volume, latent.0, truth)?;
        self.names.objects.push((name.into(), entity));
        Ok(step(
            format!("{object} as {name}, moved by {offset:?}"),
            vec![],
        ))
    }

    pub(super) fn remove(&mut self, object: &str) -> Result<Step> {
        let e = self.names.object(object)?;
        self.session.world().despawn(e);
        self.names.objects.retain(|(n, _)| n != object);
        Ok(step(format!("{object} removed"), vec![]))
    }

    pub(super) fn swap_latents(&mut self, a: &str, b: &str) -> Result<Step> {
        let (ea, eb) = (self.names.object(a)?, self.names.object(b)?);
        let world = self.session.world();
        let la = world.get::<Latent>(ea).cloned().unwrap_or_default();
        let lb = world.get::<Latent>(eb).cloned().unwrap_or_default();
        world.entity_mut(ea).insert(lb);
        world.entity_mut(eb).insert(la);
        Ok(step(format!("{a} ↔ {b}"), vec![]))
    }
}
