//! Rigid-body physics on rapier3d (whose math types are glam's, so poses pass straight
//! through): convex-decomposition colliders made from meshes, and a small world you step by
//! hand. Falling scenes and grasp trials build on it.

pub mod carve;
pub mod collider;

use glam::Vec3;
use rapier3d::prelude::*;

use crate::pose::Pose;

/// Which physics a result was simulated with, kept with labels and cached results so that
/// those of other physics are not mixed in: 1, rapier's contact recycling on (every label and
/// figure before 2026-12-23); 2, every contact recomputed each step and "touching" within
/// [`crate::grasp::hand::TOUCH_DISTANCE`].
pub const PHYSICS_VERSION: u32 = 2;

/// Density of every simulated object, kg/m³ of its collider (a 30 cm shoe of about 2 L weighs
/// about 0.3 kg), and its Coulomb friction with everything it touches: the grasp trials and the
/// falling scenes share them, so that a pile dropped at rest is at rest when a trial starts.
pub const OBJECT_DENSITY: f32 = 150.0;
/// Friction coefficient of every simulated object and the ground (see [`OBJECT_DENSITY`]).
pub const FRICTION: f32 = 1.0;
/// Time step of the grasp trials and the falling scenes, seconds.
pub const STEP: f32 = 1.0 / 120.0;
/// Contact stiffness of the grasp trials and the falling scenes, Hz (damping ratio 1).
pub const CONTACT_HZ: f32 = 240.0;

/// Parameters shared by every simulation in the project, chosen for stable resting contact
/// and firm grasps (see the README's physics section for why).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhysicsConfig {
    /// Time step, seconds.
    pub dt: f32,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Contact stiffness (natural frequency in Hz, damping ratio) for dynamic contacts; `None`
    /// keeps rapier's soft default (30 Hz, ζ = 10), which is calm for resting piles but lets a
    /// 20 N grip sink more than a centimetre into an object.
    pub contact: Option<(f32, f32)>,
    /// Gravitational acceleration, m/s², pulling along world −Z.
    pub gravity: f32,
    /// Continuous collision detection for bodies fast enough to tunnel. Its sweep computes
    /// every part's mass properties each step, which on a many-part compound costs more than
    /// the step: grasp trials, whose object moves with the hand, turn it off.
    pub ccd: bool,
}

impl PhysicsConfig {
    /// rapier's parameters for these settings: what the core's [`World`] and the Bevy
    /// plugin's rapier context both step with.
    pub fn integration_parameters(&self) -> IntegrationParameters {
        let mut params = IntegrationParameters {
            dt: self.dt,
            num_solver_iterations: self.solver_iterations,
            // rapier 0.35 keeps a contact pair's manifold, normal and points frozen until the
            // bodies have moved 5 cm relative to each other (contact recycling). A finger
            // sliding down past a box's edge kept the diagonal normal it had at the edge and
            // pressed the box 7 mm into the table from 15 mm away; fingers closing and pads
            // sliding are what grasps are judged on, so every pair is recomputed every step.
            normalized_contact_recycle_distance: 0.0,
            ..Default::default()
        };
        if !self.ccd {
            params.max_ccd_substeps = 0;
        }
        if let Some((hz, damping)) = self.contact {
            params.contact_softness = SpringCoefficients::new(hz, damping);
        }
        params
    }
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 1.0 / 240.0,
            solver_iterations: 8,
            contact: None,
            gravity: 9.81,
            ccd: true,
        }
    }
}

/// Every rapier set plus the pipeline: a world stepped explicitly with [`World::step`].
pub struct World {
    /// rapier's rigid bodies.
    pub bodies: RigidBodySet,
    /// rapier's colliders.
    pub colliders: ColliderSet,
    /// rapier's impulse joints.
    pub impulse_joints: ImpulseJointSet,
    /// rapier's multibody joints.
    pub multibody_joints: MultibodyJointSet,
    /// rapier's island manager.
    pub islands: IslandManager,
    /// rapier's broad phase.
    pub broad_phase: DefaultBroadPhase,
    /// rapier's narrow phase.
    pub narrow_phase: NarrowPhase,
    /// rapier's continuous collision detection solver.
    pub ccd: CCDSolver,
    /// rapier's physics pipeline.
    pub pipeline: PhysicsPipeline,
    /// Step length and solver settings, from the [`PhysicsConfig`].
    pub params: IntegrationParameters,
    /// Gravity, world frame, m/s².
    pub gravity: Vec3,
}

impl World {
    /// An empty world with these settings.
    pub fn new(config: &PhysicsConfig) -> Self {
        let params = config.integration_parameters();
        World {
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            ccd: CCDSolver::new(),
            pipeline: PhysicsPipeline::new(),
            params,
            gravity: Vec3::new(0.0, 0.0, -config.gravity),
        }
    }

    /// A fixed ground: the half-space below the plane `z = height`.
    pub fn add_ground(&mut self, height: f32, friction: f32) -> ColliderHandle {
        self.colliders.insert(
            ColliderBuilder::new(SharedShape::halfspace(Vec3::Z))
                .translation(Vec3::new(0.0, 0.0, height))
                .friction(friction),
        )
    }

    /// Advance the simulation by one time step.
    pub fn step(&mut self) {
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.ccd,
            &(),
            &(),
        );
    }

    /// The pose of a body as the project's [`Pose`].
    pub fn pose(&self, body: RigidBodyHandle) -> Pose {
        let p = self.bodies[body].position();
        Pose::new(p.rotation, p.translation).unwrap_or(Pose::IDENTITY)
    }
}

/// rapier's pose type from the project's.
pub fn to_rapier(pose: &Pose) -> rapier3d::math::Pose {
    rapier3d::math::Pose::from_parts(pose.translation(), pose.rotation())
}
