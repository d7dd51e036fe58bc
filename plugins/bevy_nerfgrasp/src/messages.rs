//! Requests and results. Requests are read each frame and start work on the
//! `AsyncComputeTaskPool`; results arrive as messages (and components) in a later frame.

use bevy::prelude::*;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::train::data::TargetImage;

use crate::reflect_core::{GraspReflect, PhaseReflect, ProposalMethodReflect, TargetImageReflect};

/// Fit the latents of `objects` jointly from camera images (decoders frozen).
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(Debug)]
pub struct FitLatents {
    /// The objects fitted, each a `NeuralObject`.
    pub objects: Vec<Entity>,
    /// The images fitted to.
    pub images: Vec<CameraImage>,
    /// Epochs of the fit.
    pub epochs: usize,
    /// The latents' learning rate (`None`: the default fit's). A refit warm-started from
    /// fitted latents takes a smaller one (`nerfgrasp::eval::clear::REFIT_LR`).
    pub lr: Option<f32>,
}

/// An image taken by a `NeuralCamera` entity, where it stands now.
#[derive(Clone, Debug, Reflect)]
#[reflect(Debug)]
pub struct CameraImage {
    /// The `NeuralCamera` entity that took it.
    pub camera: Entity,
    /// The image it took.
    #[reflect(remote = TargetImageReflect)]
    pub image: TargetImage,
    /// Instance mask, row-major: 0 where no object shows, k where the k-th of the request's
    /// objects does.
    pub mask: Option<Vec<u8>>,
}

/// The latents were fitted and written to the objects' `Latent`.
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(Debug)]
pub struct LatentsFitted {
    /// The objects fitted.
    pub objects: Vec<Entity>,
    /// PSNR over the images' object pixels after the last epoch.
    pub psnr: f64,
}

/// Propose grasps over every neural object; each gets its `GraspProposals`.
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(Debug, Default)]
pub struct ProposeGrasps {
    /// Proposals wanted over all objects, best first.
    pub top_k: usize,
    /// Run the collision filter (density summed over all objects).
    pub filter: bool,
    /// Height (Bevy world Y) of a ground the gripper may not go below.
    pub ground: Option<f32>,
    /// The filter also judges the open gripper this far back along each grasp's approach,
    /// metres: the path a pick and place comes in by (0: the grasp pose alone).
    pub approach: f32,
    /// Grid points per axis over each object's volume.
    pub resolution: usize,
    /// Skip grasps closer than this (metres) to a better one on the same object (0: plain
    /// top K).
    pub min_separation: f32,
    /// Where proposals come from: the grid (the paper's, and the default), surface
    /// candidates, or those rehearsed on the fitted shape (see `nerfgrasp::grasp::planner`).
    #[reflect(remote = ProposalMethodReflect)]
    pub method: nerfgrasp::grasp::planner::ProposalMethod,
    /// Grasps only on these objects (every object when empty); all of them stay obstacles, as
    /// objects already in a bin are to a clearing.
    pub objects: Vec<Entity>,
}

impl Default for ProposeGrasps {
    fn default() -> Self {
        ProposeGrasps {
            objects: Vec::new(),
            top_k: 5,
            filter: true,
            ground: None,
            approach: 0.0,
            resolution: nerfgrasp::grasp::propose::ProposalConfig::default().resolution,
            min_separation: 0.0,
            method: nerfgrasp::grasp::planner::ProposalMethod::Grid,
        }
    }
}

/// The proposals are on the objects; the best `top_k` over all of them, best first.
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(Debug)]
pub struct GraspsProposed {
    /// The best proposals over all objects, with the object each is on.
    pub best: Vec<(Entity, crate::ProposedGrasp)>,
}

/// Execute a grasp (as proposed) on an object's `SimulationMesh`: the grasp-physics trials,
/// and optionally a pick and place.
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(Debug)]
pub struct ExecuteGrasp {
    /// The `NeuralObject` whose `SimulationMesh` the grasp is executed on.
    pub object: Entity,
    /// Core world frame, as in `ProposedGrasp::core`.
    #[reflect(remote = GraspReflect)]
    pub grasp: Grasp,
    /// Perturbed trials for the score (0: only the unperturbed one).
    pub trials: usize,
    /// Also pick the object up and set it down there: a pick and place in the app's
    /// bevy_rapier3d world ([`crate::physics`]), on the table, with every object that has a
    /// `SimulationMesh` as a dynamic body. The objects' `Transform`s are where physics leaves
    /// them.
    pub place: Option<PlaceTarget>,
}

/// Where a pick and place sets the object down (Bevy world frame).
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct PlaceTarget {
    /// A point on the table: the spot, or the bin's centre.
    pub at: Vec3,
    /// Walls around `at`, which the object must end up inside.
    pub bin: Option<BinWalls>,
}

/// An open box standing on the table, axis-aligned.
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct BinWalls {
    /// Half the inner size along world X and Z.
    pub inner_half: Vec2,
    /// Height of the walls above the table, metres.
    pub height: f32,
    /// Thickness of the walls, metres.
    pub thickness: f32,
}

impl PlaceTarget {
    /// The same in the core's frame, and the table's height there.
    pub fn to_core(&self) -> (nerfgrasp::grasp::pick_place::Place, f32) {
        use nerfgrasp::grasp::pick_place::{Bin, Place};
        let at = crate::coords::to_core_point(self.at);
        let place = match self.bin {
            None => Place::Spot([at.x, at.y]),
            // Bevy's X and Z are the core's X and −Y: the same half sizes.
            Some(walls) => Place::Bin(Bin {
                centre: [at.x, at.y],
                inner_half: walls.inner_half.to_array(),
                wall_height: walls.height,
                wall_thickness: walls.thickness,
            }),
        };
        (place, at.z)
    }
}

/// A grasp was executed: the trials' verdict and, where asked, the pick and place.
#[derive(Message, Clone, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct GraspExecuted {
    /// The object the grasp was executed on.
    pub object: Entity,
    /// Whether the unperturbed trial held the object after lifting and shaking.
    pub held: bool,
    /// Fraction of the perturbed trials that held (`None` with no trials).
    pub score: Option<f32>,
    /// The pick-and-place run, when one was asked for.
    pub placed: Option<Placed>,
}

/// How a pick and place went (Bevy world frame).
#[derive(Clone, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct Placed {
    /// Held through the carry.
    pub held: bool,
    /// At rest on the table within tolerance of the target, out of the hand.
    pub placed: bool,
    /// Horizontal distance from the object's centre to the target, metres.
    pub distance: f32,
    /// Where the pick went wrong, if it did (not reflected: plain numbers and a phase).
    #[reflect(ignore)]
    pub diagnosis: nerfgrasp::grasp::pick_place::Diagnosis,
    /// The gripper's tool centre and the object over time, with each sample's phase.
    pub trajectory: Vec<TrajectorySample>,
}

/// The gripper and the object at one moment of a pick and place (Bevy world frame).
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct TrajectorySample {
    /// Simulated seconds since the approach began.
    pub time: f32,
    /// The phase running.
    #[reflect(remote = PhaseReflect)]
    pub phase: nerfgrasp::grasp::pick_place::Phase,
    /// The tool-centre pose.
    pub tcp: Transform,
    /// The object's pose.
    pub object: Transform,
}

/// A request that could not be done, and why: the core's typed error (the file, line and
/// field where it is one of them). Reflected as an opaque value.
#[derive(Message, Clone, Debug, Reflect)]
#[reflect(opaque, Debug, Clone)]
pub struct NerfgraspError {
    /// The request that failed (`fit latents`, `propose grasps`, `render`, ...).
    pub request: &'static str,
    /// Why.
    pub error: nerfgrasp::Error,
}

impl NerfgraspError {
    /// A request that could not be done for a reason the plugin finds (no such entity, a
    /// camera that cannot image), not in a file.
    pub fn invalid(
        request: &'static str,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        NerfgraspError {
            request,
            error: nerfgrasp::Error::invalid(field, message),
        }
    }
}

impl std::fmt::Display for NerfgraspError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.request, self.error)
    }
}
