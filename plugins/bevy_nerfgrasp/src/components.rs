//! A neural object is an entity: its pose is its `Transform`, plus a bounding volume and a
//! latent code. Spawning `NeuralObject` brings the rest with defaults.

use std::sync::Arc;

use bevy::prelude::*;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::grasp::filter::FilterVerdict;
use nerfgrasp::mesh::TriMesh;
use nerfgrasp::scene::Volume;

use crate::reflect_core::{GraspReflect, VolumeReflect};

/// An object of the compositional field. The name is what outputs call it.
#[derive(Component, Clone, Debug, Default, Reflect)]
#[reflect(Component, Default, Debug)]
#[require(Transform, ObjectVolume, Latent)]
pub struct NeuralObject {
    /// The object's name.
    pub name: String,
}

/// The object's bounding volume in its own frame (Y-up, centred on the entity's origin).
#[derive(Component, Clone, Copy, Debug, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct ObjectVolume(#[reflect(remote = VolumeReflect)] pub Volume);

impl Default for ObjectVolume {
    /// A shoe-sized box: 30 × 12 × 12 cm, long along X, as the shipped model's objects.
    fn default() -> Self {
        ObjectVolume(Volume::Cuboid {
            half_extents: Vec3::new(0.15, 0.06, 0.06),
        })
    }
}

/// The latent code. Empty until fitted or set; the plugin then uses the model's mean
/// training latent (the paper's no-fit baseline).
#[derive(Component, Clone, Debug, Default, PartialEq, Reflect)]
#[reflect(Component, Default, Debug, PartialEq)]
pub struct Latent(pub Vec<f32>);

/// The object's true shape for physics (object frame, Y-up), where the simulation has it:
/// grasps on it are executed in the grasp-physics trials. Not reflected, as the proposals and
/// frames are not: it is the simulation's data, not the scene's description.
#[derive(Component, Clone, Debug)]
pub struct SimulationMesh(pub Arc<TriMesh>);

/// The latest grasp proposals on this object, best first, in Bevy's world frame.
#[derive(Component, Clone, Debug, Default, Reflect)]
#[reflect(Component, Default, Debug)]
pub struct GraspProposals(pub Vec<ProposedGrasp>);

/// One grasp proposal on an object.
#[derive(Clone, Copy, Debug, Reflect)]
#[reflect(Debug)]
pub struct ProposedGrasp {
    /// Tool-centre pose in Bevy's world.
    pub transform: Transform,
    /// The grasp decoder's predicted success.
    pub score: f32,
    /// The grasp in the core's world frame (what `ExecuteGrasp` takes back).
    #[reflect(remote = GraspReflect)]
    pub core: Grasp,
    /// What the collision filter measured, where it ran.
    pub filter: Option<GraspVerdict>,
}

/// The collision filter's verdict on a proposal (the core's `FilterVerdict`, as a type of the
/// plugin so that it reflects inside an `Option`).
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct GraspVerdict {
    /// Density summed over the open gripper's points; `None` where it was not needed.
    pub open_density: Option<f32>,
    /// Density summed between the closed fingers.
    pub closed_density: Option<f32>,
    /// Whether some part of the gripper goes below the ground plane.
    pub below_ground: bool,
    /// The largest open sum back along the approach, where that was judged.
    pub approach_density: Option<f32>,
    /// Whether the filter kept the grasp.
    pub keep: bool,
}

impl From<FilterVerdict> for GraspVerdict {
    fn from(v: FilterVerdict) -> Self {
        GraspVerdict {
            open_density: v.open_density,
            closed_density: v.closed_density,
            below_ground: v.below_ground,
            approach_density: v.approach_density,
            keep: v.keep,
        }
    }
}

impl From<GraspVerdict> for FilterVerdict {
    fn from(v: GraspVerdict) -> Self {
        FilterVerdict {
            open_density: v.open_density,
            closed_density: v.closed_density,
            below_ground: v.below_ground,
            approach_density: v.approach_density,
            keep: v.keep,
        }
    }
}
