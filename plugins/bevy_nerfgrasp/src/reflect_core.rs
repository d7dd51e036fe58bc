//! bevy_reflect's views of the core's plain types that the plugin's components and messages
//! hold (the core crate has no Bevy dependency): a leaf, used with `#[reflect(remote = ...)]`.

use bevy::prelude::*;
use bevy::reflect::reflect_remote;
use nerfgrasp::camera::Intrinsics;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::grasp::pick_place::Phase;
use nerfgrasp::grasp::planner::ProposalMethod;
use nerfgrasp::grasp::rehearsal::RehearsalConfig;
use nerfgrasp::scene::Volume;
use nerfgrasp::train::data::TargetImage;

#[reflect_remote(Volume)]
pub enum VolumeReflect {
    Cuboid { half_extents: Vec3 },
    Sphere { radius: f32 },
}

#[reflect_remote(Intrinsics)]
pub struct IntrinsicsReflect {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

#[reflect_remote(Grasp)]
pub struct GraspReflect {
    pub position: Vec3,
    pub rotation: Mat3,
    pub width: f32,
    pub score: f32,
}

#[reflect_remote(Phase)]
pub enum PhaseReflect {
    Approach,
    Close,
    Lift,
    Carry,
    Place,
    Open,
    Retreat,
    Settle,
}

#[reflect_remote(TargetImage)]
pub struct TargetImageReflect {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<[u8; 4]>,
}

#[reflect_remote(RehearsalConfig)]
pub struct RehearsalConfigReflect {
    pub proposals: usize,
    pub trials: usize,
    pub per_region: usize,
    pub region: f32,
    pub margin: f32,
    pub min_score: f32,
    pub extra: usize,
    pub clutter: usize,
    pub clutter_trials: usize,
}

#[reflect_remote(ProposalMethod)]
pub enum ProposalMethodReflect {
    Grid,
    Surface {
        candidates: usize,
    },
    Rehearsed {
        candidates: usize,
        #[reflect(remote = RehearsalConfigReflect)]
        rehearsal: RehearsalConfig,
    },
}
