//! Falling scenes: 3–5 test objects dropped onto a plane in rapier3d and simulated until they
//! rest, then rendered from a hemisphere with instance masks. Written as
//! `scenes/<id>/{scene.json, transforms.json, images/, depth/, masks/}` inside a dataset.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Quat, Vec3};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::dataset::{DatasetManifest, load_object, object_dir};
use super::groundtruth::{Ground, GtScene, Instance, Lighting};
use super::views::{ViewConfig, render_views, transforms_path};
use crate::error::{Error, Result};
use crate::mesh::TriMesh;
use crate::physics::collider::{ConvexParts, Decomposition};
use crate::physics::{PhysicsConfig, World, to_rapier};
use crate::pose::Pose;
use crate::rng::Rng;
use crate::scene::Volume;

/// One object of a falling scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacedObject {
    /// Dataset object id.
    pub object: String,
    /// Where it settled: object frame to world frame.
    pub pose: Pose,
    /// Its bounding volume, as in its `object.json`.
    pub volume: Volume,
}

/// `scenes/<id>/scene.json`: the settled objects on the plane `z = ground_height`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FallingScene {
    /// The scene's id, its folder's name (`scene_0000`).
    pub id: String,
    /// Height of the ground plane, metres (0 for generated scenes).
    pub ground_height: f32,
    /// Colour of the ground plane in renders, RGB in [0, 1].
    pub ground_color: [f32; 3],
    /// Simulated seconds until everything came to rest.
    pub settle_time: f32,
    /// The objects, as they settled.
    pub objects: Vec<PlacedObject>,
}

impl FallingScene {
    /// Load `scenes/<id>/scene.json` from a dataset folder.
    pub fn load(dataset: &Path, id: &str) -> Result<Self> {
        crate::io::load_json(scene_dir(dataset, id).join("scene.json"))
    }
}

/// Folder of scene `id`.
pub fn scene_dir(dataset: &Path, id: &str) -> PathBuf {
    dataset.join("scenes").join(id)
}

/// Id of falling scene `k`.
pub fn scene_id(k: usize) -> String {
    format!("scene_{k:04}")
}

/// Physical properties of dropped objects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DropConfig {
    /// kg/m³ of the collider's volume ([`crate::physics::OBJECT_DENSITY`] by default).
    pub density: f32,
    /// Coulomb friction coefficient of the objects and the ground.
    pub friction: f32,
    /// Restitution (bounciness) of the objects, 0 to 1.
    pub restitution: f32,
    /// Simulated-time limit of each phase (the damped fall, then the undamped rest), seconds.
    pub max_time: f32,
    /// Bodies are at rest when over `rest_time` seconds no one moves more than these
    /// (metres, radians).
    pub rest_translation: f32,
    /// Rotation tolerance for rest, radians (see `rest_translation`).
    pub rest_rotation: f32,
    /// Seconds the damped bodies must stay within the tolerances to be at rest.
    pub rest_time: f32,
    /// Seconds a pose of the undamped pile, set down afresh, must then stay within
    /// `still_translation`: as long as `eval pick` watches a scene with no hand near it, since
    /// a pile balanced by damping can pass a short window and topple after it.
    pub still_time: f32,
    /// Metres each body may move in `still_time` (see there): above the trials' creep
    /// (about 5 mm in 2 s), below what a knocked neighbour moves (5 cm).
    pub still_translation: f32,
    /// Linear and angular damping while the objects fall: air drag and rolling resistance, so
    /// piles stop rocking; once at rest the damping is taken off and they must come to rest
    /// again without it, as they stand in the trials.
    pub damping: (f32, f32),
}

impl Default for DropConfig {
    /// Weighed and rubbed as the grasp trials weigh and rub them, so that a pile at rest here
    /// is at rest when a trial starts on it.
    fn default() -> Self {
        DropConfig {
            density: crate::physics::OBJECT_DENSITY,
            friction: crate::physics::FRICTION,
            restitution: 0.1,
            max_time: 15.0,
            // A leaning shoe can creep about a millimetre per half second under soft contacts;
            // that is rest for a scene snapshot.
            rest_translation: 2e-3,
            rest_rotation: 1f32.to_radians(),
            rest_time: 0.5,
            still_time: 2.0,
            still_translation: 0.01,
            damping: (0.1, 1.0),
        }
    }
}

/// Where dropped bodies came to lie.
#[derive(Clone, Debug, PartialEq)]
pub struct Settled {
    /// Each body's final pose, in input order.
    pub poses: Vec<Pose>,
    /// Simulated seconds of the drop, not counting the checks from each candidate rest.
    pub time: f32,
    /// Whether the poses passed [`DropConfig::still_time`]'s check before the time limit;
    /// when not, they are where the pile was when time ran out.
    pub at_rest: bool,
}

/// Drop `shapes` (object frame = mesh frame) from `starts` onto the plane z = 0 and simulate
/// until they rest, damped, under `physics`; then undamped under `rest`, the physics that
/// will judge them, until a pose of the pile passes [`still`]: set down there afresh, as a
/// trial sets it, nothing moves `still_translation` in `still_time`. A pile that damping held
/// together slides apart in a grasp trial with no hand near it, and under the trials' stiff
/// contacts a resting shoe creeps about 2.5 mm a second, so rest is judged over the span a
/// trial lasts rather than forever.
pub fn simulate_drop(
    shapes: &[SharedShape],
    starts: &[Pose],
    drop: &DropConfig,
    physics: &PhysicsConfig,
    rest: &PhysicsConfig,
) -> Settled {
    let (mut world, handles) = drop_world(shapes, starts, drop, physics, drop.damping);
    let mut time = 0.0;
    rest_within(&mut world, &handles, drop, &mut time, |_| true);
    world.params = rest.integration_parameters();
    for &h in &handles {
        world.bodies[h].set_linear_damping(0.0);
        world.bodies[h].set_angular_damping(0.0);
    }
    match rest_within(&mut world, &handles, drop, &mut time, |poses| {
        still(shapes, poses, drop, rest)
    }) {
        Some(poses) => Settled {
            poses,
            time,
            at_rest: true,
        },
        None => Settled {
            poses: world_poses(&world, &handles),
            time,
            at_rest: false,
        },
    }
}

/// Step `world` for at most `drop.max_time`, adding to `time`, and return the first poses that
/// moved within the rest tolerances over a `rest_time` window and pass `accept`. Poses rather
/// than velocities: contact solvers leave resting compounds with a small zero-mean jitter.
fn rest_within(
    world: &mut World,
    handles: &[RigidBodyHandle],
    drop: &DropConfig,
    time: &mut f32,
    accept: impl Fn(&[Pose]) -> bool,
) -> Option<Vec<Pose>> {
    let window = ((drop.rest_time / world.params.dt).ceil() as usize).max(1);
    let mut anchor = world_poses(world, handles);
    for step in 1..=(drop.max_time / world.params.dt).ceil() as usize {
        world.step();
        *time += world.params.dt;
        if step.is_multiple_of(window) {
            let now = world_poses(world, handles);
            let settled = now.iter().zip(&anchor).all(|(a, b)| {
                (a.translation() - b.translation()).length() < drop.rest_translation
                    && a.rotation().angle_between(b.rotation()) < drop.rest_rotation
            });
            if settled && accept(&now) {
                return Some(now);
            }
            anchor = now;
        }
    }
    None
}

/// Whether `poses`, set down at rest under `rest` with no damping, stay within
/// `drop.still_translation` of where they were for `drop.still_time`: what a trial starting
/// from them sees.
pub fn still(
    shapes: &[SharedShape],
    poses: &[Pose],
    drop: &DropConfig,
    rest: &PhysicsConfig,
) -> bool {
    let (mut world, handles) = drop_world(shapes, poses, drop, rest, (0.0, 0.0));
    for _ in 0..(drop.still_time / world.params.dt).ceil() as usize {
        world.step();
    }
    world_poses(&world, &handles)
        .iter()
        .zip(poses)
        .all(|(a, b)| (a.translation() - b.translation()).length() < drop.still_translation)
}

/// A world of the plane z = 0 and one dynamic body per shape at its pose.
fn drop_world(
    shapes: &[SharedShape],
    starts: &[Pose],
    drop: &DropConfig,
    physics: &PhysicsConfig,
    damping: (f32, f32),
) -> (World, Vec<RigidBodyHandle>) {
    let mut world = World::new(physics);
    world.add_ground(0.0, drop.friction);
    let handles = shapes
        .iter()
        .zip(starts)
        .map(|(shape, start)| {
            let body = world.bodies.insert(
                // Awake throughout, as in the trials: a body put to sleep is still by fiat,
                // and one that slept through the fall would pass the undamped rest unjudged.
                RigidBodyBuilder::dynamic()
                    .pose(to_rapier(start))
                    .can_sleep(false)
                    .linear_damping(damping.0)
                    .angular_damping(damping.1),
            );
            world.colliders.insert_with_parent(
                ColliderBuilder::new(shape.clone())
                    .density(drop.density)
                    .friction(drop.friction)
                    .restitution(drop.restitution),
                body,
                &mut world.bodies,
            );
            body
        })
        .collect();
    (world, handles)
}

fn world_poses(world: &World, handles: &[RigidBodyHandle]) -> Vec<Pose> {
    handles.iter().map(|&h| world.pose(h)).collect()
}

/// Layouts a scene tries before its job gives up on it.
pub const DROP_TRIES: usize = 8;

/// Most falling scenes one job generates.
pub const MAX_SCENES: usize = 100_000;
/// Most objects dropped into one scene: the GPU pass traces at most 16 objects a frame.
pub const MAX_SCENE_OBJECTS: usize = crate::render::packed::MAX_OBJECTS;

/// Settings of `dataset falling`.
#[derive(Clone, Debug, PartialEq)]
pub struct FallingJob {
    /// Scenes to generate.
    pub scenes: usize,
    /// Fewest objects dropped into a scene.
    pub min_objects: usize,
    /// Most objects dropped into a scene (at most [`MAX_SCENE_OBJECTS`]).
    pub max_objects: usize,
    /// The job's seed: which test objects fall, from where, and the views.
    pub seed: u64,
    /// How every scene's views are rendered.
    pub views: ViewConfig,
    /// The dropped objects' physical properties.
    pub drop: DropConfig,
    /// The simulation's settings while the objects fall.
    pub physics: PhysicsConfig,
    /// The settings they must then rest under: the grasp trials'.
    pub rest_physics: PhysicsConfig,
}

impl Default for FallingJob {
    /// The paper's 32 scenes of 3–5 shoes, 400 hemisphere views at 1 m.
    fn default() -> Self {
        FallingJob {
            scenes: 32,
            min_objects: 3,
            max_objects: 5,
            seed: 0,
            views: ViewConfig {
                hemisphere: true,
                min_elevation: 15f32.to_radians(),
                ..ViewConfig::default()
            },
            drop: DropConfig::default(),
            physics: PhysicsConfig::default(),
            // The grasp trials' steps and contacts.
            rest_physics: PhysicsConfig {
                dt: crate::physics::STEP,
                contact: Some((crate::physics::CONTACT_HZ, 1.0)),
                ..PhysicsConfig::default()
            },
        }
    }
}

/// Colour of the plane in renders.
pub const GROUND_COLOR: [f32; 3] = [0.62, 0.6, 0.58];

/// A test object ready to drop and draw.
struct Prepared {
    record_volume: Volume,
    instance: Instance,
    shape: SharedShape,
    radius: f32,
}

impl FallingJob {
    /// Check the settings: 1 to [`MAX_SCENES`] scenes, 1 ≤ min ≤ max ≤ [`MAX_SCENE_OBJECTS`]
    /// objects, and valid views.
    pub fn validate(&self) -> Result<()> {
        if self.scenes == 0 || self.scenes > MAX_SCENES {
            return Err(Error::invalid(
                "--scenes",
                format!("must lie in 1..={MAX_SCENES}, got {}", self.scenes),
            ));
        }
        if self.max_objects > MAX_SCENE_OBJECTS {
            return Err(Error::invalid(
                "--max-objects",
                format!(
                    "at most {MAX_SCENE_OBJECTS} objects a scene, got {}",
                    self.max_objects
                ),
            ));
        }
        if self.min_objects == 0 || self.min_objects > self.max_objects {
            return Err(Error::invalid(
                "objects",
                format!(
                    "need 1 ≤ min ≤ max, got {}–{}",
                    self.min_objects, self.max_objects
                ),
            ));
        }
        self.views.validate()
    }

    /// The drop runs on the collider the grasp trials judge with: a pile that came to rest on
    /// other hulls slides apart under it with no hand near (in the scenes first dropped on
    /// V-HACD's hulls, 5 mm proud of the mesh, 28 of 131 shoes moved 5 cm or more in 3 s).
    fn prepare(dataset: &Path, id: &str) -> Result<Prepared> {
        let (record, mesh) = load_object(dataset, id)?;
        let parts = ConvexParts::cached(&object_dir(dataset, id), &mesh, Decomposition::default())?;
        let radius = mesh
            .positions
            .iter()
            .map(|p| p.length())
            .fold(0.0, f32::max);
        Ok(Prepared {
            record_volume: record.volume,
            instance: Instance::new(Arc::new(mesh), Pose::IDENTITY),
            shape: parts.shape()?,
            radius,
        })
    }

    /// Which objects scene `k` drops, and from where.
    fn layout(
        &self,
        k: usize,
        attempt: usize,
        test: &[String],
        radius: &HashMap<String, f32>,
    ) -> Result<(Vec<String>, Vec<Pose>)> {
        // Attempt 0 is the scene's first layout; later ones are fresh draws.
        let seed = self.seed ^ 0xFA11 ^ (attempt as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = Rng::stream(seed, k as u64);
        let count = self.min_objects + rng.below(self.max_objects - self.min_objects + 1);
        let ids: Vec<String> = if test.len() >= count {
            rng.sample_indices(test.len(), count)
                .into_iter()
                .map(|i| test[i].clone())
                .collect()
        } else {
            (0..count)
                .map(|_| test[rng.below(test.len())].clone())
                .collect()
        };
        // Stacked high enough that no two bounding spheres overlap at the start.
        let mut height = 0.0;
        let mut starts = Vec::new();
        for id in &ids {
            let r = radius[id];
            height += r + 0.01;
            let q =
                Quat::from_xyzw(rng.normal(), rng.normal(), rng.normal(), rng.normal()).normalize();
            let t = Vec3::new(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), height);
            starts.push(Pose::new(q, t)?);
            height += r;
        }
        Ok((ids, starts))
    }

    /// Scene `k`'s objects dropped until a layout comes to rest, undamped, within the time
    /// limit: a pile still moving would fail grasps that did nothing wrong.
    fn drop_at_rest(
        &self,
        k: usize,
        test: &[String],
        prepared: &HashMap<String, Prepared>,
        radius: &HashMap<String, f32>,
    ) -> Result<(Vec<String>, Settled)> {
        for attempt in 0..DROP_TRIES {
            let (ids, starts) = self.layout(k, attempt, test, radius)?;
            let shapes: Vec<SharedShape> = ids.iter().map(|i| prepared[i].shape.clone()).collect();
            let settled = simulate_drop(
                &shapes,
                &starts,
                &self.drop,
                &self.physics,
                &self.rest_physics,
            );
            if settled.at_rest {
                return Ok((ids, settled));
            }
        }
        Err(Error::invalid(
            scene_id(k),
            format!(
                "none of {DROP_TRIES} drops came to rest within {} s (still {} s within {} m)",
                self.drop.max_time, self.drop.still_time, self.drop.still_translation
            ),
        ))
    }

    /// Simulate and render every scene (resuming); `on_view(scene, view)` may stop the job.
    pub fn run(
        &self,
        dataset: &Path,
        on_view: &(dyn Fn(usize, usize) -> bool + Sync),
    ) -> Result<bool> {
        self.validate()?;
        let manifest = DatasetManifest::load(dataset)?;
        let _lock = crate::job::JobLock::acquire(dataset, "dataset falling")?;
        let test = &manifest.split.test;
        if test.is_empty() {
            return Err(Error::invalid(
                "split.test",
                format!("{} has no test objects to drop", dataset.display()),
            ));
        }
        let mut prepared: HashMap<String, Prepared> = HashMap::new();
        for id in test {
            prepared.insert(id.clone(), Self::prepare(dataset, id)?);
        }
        let radius: HashMap<String, f32> = prepared
            .iter()
            .map(|(k, p)| (k.clone(), p.radius))
            .collect();
        for k in 0..self.scenes {
            let id = scene_id(k);
            let dir = scene_dir(dataset, &id);
            if transforms_path(&dir).exists() {
                continue;
            }
            let scene_path = dir.join("scene.json");
            let scene = if scene_path.exists() {
                FallingScene::load(dataset, &id)?
            } else {
                let (ids, settled) = self.drop_at_rest(k, test, &prepared, &radius)?;
                let scene = FallingScene {
                    id: id.clone(),
                    ground_height: 0.0,
                    ground_color: GROUND_COLOR,
                    settle_time: settled.time,
                    objects: ids
                        .iter()
                        .zip(settled.poses)
                        .map(|(object, pose)| PlacedObject {
                            object: object.clone(),
                            pose,
                            volume: prepared[object].record_volume,
                        })
                        .collect(),
                };
                crate::io::save_json(&scene_path, &scene)?;
                scene
            };
            let gt = GtScene {
                instances: scene
                    .objects
                    .iter()
                    .map(|o| prepared[&o.object].instance.placed(o.pose))
                    .collect(),
                ground: Some(Ground {
                    height: scene.ground_height,
                    color: scene.ground_color,
                }),
                lighting: Lighting::default(),
            };
            let view_seed = Rng::stream(self.seed ^ 0x5CE7E, k as u64).next_u64();
            let cameras = self.views.cameras(Vec3::ZERO, view_seed)?;
            if !render_views(&dir, &gt, &cameras, self.views.spp, true, &|v| {
                on_view(k, v)
            })? {
                return Ok(false);
            }
        }
        Ok(true)
    }
}

/// The meshes of a scene's objects, placed in the world.
pub fn placed_meshes(dataset: &Path, scene: &FallingScene) -> Result<Vec<TriMesh>> {
    scene
        .objects
        .iter()
        .map(|o| {
            let (_, mut mesh) = load_object(dataset, &o.object)?;
            mesh.transform(&o.pose, Vec3::ONE);
            Ok(mesh)
        })
        .collect()
}

#[cfg(test)]
mod tests;
