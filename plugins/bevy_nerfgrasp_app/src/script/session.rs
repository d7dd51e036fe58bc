//! A scene-editing session: the script's objects and cameras as entities of a headless Bevy
//! app with the nerfgrasp plugin, and each command carried out through the plugin's messages
//! and components (fitting, rendering, proposing and executing grasps), the app ticking while
//! the work runs on the `AsyncComputeTaskPool`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use bevy::ecs::system::RunSystemOnce;
use bevy::prelude::*;
use glam::Quat;
use nerfgrasp::camera::Camera;
use nerfgrasp::data::groundtruth::{Ground, GtImage};
use nerfgrasp::data::truth::TrueObject;
use nerfgrasp::metrics::RgbImage;
use nerfgrasp::pose::Pose;
use nerfgrasp::scene::Scene;
use nerfgrasp::train::data::TargetImage;
use nerfgrasp::{Error, Result};

use bevy_nerfgrasp::NerfgraspModel;
use bevy_nerfgrasp::coords::{camera_pose, camera_transform, object_pose, object_transform};
use bevy_nerfgrasp::snapshot::{ObjectQuery, snapshot};
use bevy_nerfgrasp::{
    CameraImage, GraspExecuted, GraspsProposed, LatentsFitted, NerfgraspError, NeuralCamera,
    NeuralFrame, NeuralObject, ProposedGrasp,
};

/// An object's true shape, for photographs, drops and grasp execution.
#[derive(Component, Clone)]
pub struct TrueShape(pub Arc<TrueObject>);

/// Every message of type `M` written so far, kept for the session to read.
#[derive(Resource)]
struct Seen<M>(Vec<M>);

fn collect<M: Message + Clone>(mut reader: MessageReader<M>, mut seen: ResMut<Seen<M>>) {
    seen.0.extend(reader.read().cloned());
}

/// The latest photograph of a camera.
pub(crate) struct Photograph {
    pub image: TargetImage,
    /// Object entity per pixel (none for the table and the sky).
    pub objects: Vec<Option<Entity>>,
}

/// A headless app with the plugin, driven one request at a time.
pub struct Session {
    /// The app, headless, with the plugin.
    pub app: App,
    pub(crate) photographs: Vec<(Entity, Photograph)>,
    /// The latest grasp proposals, best first.
    pub(crate) proposals: Vec<(Entity, ProposedGrasp)>,
    /// How long to wait for one request before giving up.
    pub timeout: Duration,
    /// An open box on the table: in photographs, and where objects can be put.
    pub bin: Option<nerfgrasp::grasp::pick_place::Bin>,
}

/// The table: the plane z = 0 of the core's world, in the datasets' colour.
pub fn table() -> Ground {
    Ground {
        height: 0.0,
        color: nerfgrasp::data::falling::GROUND_COLOR,
    }
}

impl Session {
    /// A headless app with the plugin and its model loaded from `assets`; a model that fails
    /// to load is an error here, before any work.
    pub fn new(assets: bevy_nerfgrasp::NerfgraspAssets) -> Result<Self> {
        let mut app = App::new();
        app.add_plugins((
            MinimalPlugins,
            TransformPlugin,
            bevy_nerfgrasp::NerfgraspPlugin {
                assets,
                ..default()
            },
        ));
        // A pick and place steps physics once a frame: one thread runs a frame fastest.
        bevy_nerfgrasp::single_threaded_schedules(&mut app);
        watch::<LatentsFitted>(&mut app);
        watch::<GraspsProposed>(&mut app);
        watch::<GraspExecuted>(&mut app);
        watch::<NerfgraspError>(&mut app);
        bevy_nerfgrasp::wait_for_model(&mut app)?;
        Ok(Session {
            app,
            photographs: Vec::new(),
            proposals: Vec::new(),
            timeout: Duration::from_secs(3600),
            bin: None,
        })
    }

    /// The app's world.
    pub fn world(&mut self) -> &mut World {
        self.app.world_mut()
    }

    /// Tick the app until `done` gives a result or the plugin reports an error.
    pub fn pump<T>(
        &mut self,
        request: &str,
        mut done: impl FnMut(&mut App) -> Option<T>,
    ) -> Result<T> {
        let errors_before = self.app.world().resource::<Seen<NerfgraspError>>().0.len();
        let start = Instant::now();
        loop {
            self.app.update();
            if let Some(error) =
                self.app.world().resource::<Seen<NerfgraspError>>().0[errors_before..].first()
            {
                return Err(error.error.clone());
            }
            if let Some(result) = done(&mut self.app) {
                return Ok(result);
            }
            if start.elapsed() > self.timeout {
                return Err(Error::invalid(request, "timed out"));
            }
            // Waiting on the task pools, let them have the cores; a pick and place, whose
            // work is the frames themselves, runs flat out.
            if !bevy_nerfgrasp::physics::is_running(self.app.world()) {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }

    /// Messages of type `M` seen so far.
    pub(crate) fn seen<M: Message + Clone>(&self) -> usize {
        self.app.world().resource::<Seen<M>>().0.len()
    }

    /// Tick until the `k`-th message of type `M` (counting from 0 since the start) arrives.
    pub(crate) fn wait_for<M: Message + Clone>(&mut self, request: &str, k: usize) -> Result<M> {
        self.pump(request, |app| {
            app.world().resource::<Seen<M>>().0.get(k).cloned()
        })
    }

    /// Wait until no work is in flight.
    pub fn settle(&mut self) -> Result<()> {
        self.pump("settle", |app| {
            bevy_nerfgrasp::is_idle(app.world()).then_some(())
        })
    }

    /// Spawn a neural object at a core pose, with its true shape where it has one.
    pub fn spawn_object(
        &mut self,
        name: &str,
        pose: &Pose,
        volume: &nerfgrasp::scene::Volume,
        latent: Vec<f32>,
        truth: Option<Arc<TrueObject>>,
    ) -> Result<Entity> {
        let mut entity = self.app.world_mut().spawn((
            NeuralObject { name: name.into() },
            object_transform(pose),
            bevy_nerfgrasp::ObjectVolume(bevy_nerfgrasp::coords::volume_from_core(volume)),
            bevy_nerfgrasp::Latent(latent),
        ));
        if let Some(truth) = truth {
            let mut mesh = truth.mesh.as_ref().clone();
            mesh.transform(
                &bevy_nerfgrasp::coords::object_frame_to_core()?.inverse(),
                Vec3::ONE,
            );
            entity.insert((
                bevy_nerfgrasp::SimulationMesh(Arc::new(mesh)),
                TrueShape(truth),
            ));
        }
        Ok(entity.id())
    }

    /// Spawn a neural camera at a core camera-to-world pose.
    pub fn spawn_camera(&mut self, name: &str, size: u32, pose: &Pose) -> Result<Entity> {
        Ok(self
            .app
            .world_mut()
            .spawn((
                NeuralCamera::square(size)?,
                camera_transform(pose),
                Name::new(name.to_string()),
            ))
            .id())
    }

    /// An object's pose in the core's world.
    pub fn pose(&self, entity: Entity) -> Result<Pose> {
        let transform = self
            .app
            .world()
            .get::<Transform>(entity)
            .ok_or_else(|| Error::invalid("object", format!("{entity} is gone")))?;
        object_pose(&GlobalTransform::from(*transform))
    }

    /// Move an object to a pose in the core's world.
    pub fn set_pose(&mut self, entity: Entity, pose: &Pose) {
        if let Some(mut t) = self.app.world_mut().get_mut::<Transform>(entity) {
            *t = object_transform(pose);
        }
    }

    /// A camera as the core sees it.
    pub fn camera(&self, entity: Entity) -> Result<Camera> {
        let world = self.app.world();
        let (Some(camera), Some(t)) = (
            world.get::<NeuralCamera>(entity),
            world.get::<Transform>(entity),
        ) else {
            return Err(Error::invalid(
                "camera",
                format!("{entity} is not a neural camera"),
            ));
        };
        Ok(Camera {
            intrinsics: camera.intrinsics,
            camera_to_world: camera_pose(&GlobalTransform::from(*t))?,
        })
    }

    /// The neural objects as a core scene, in spawn order.
    pub fn scene(&mut self) -> Result<(Vec<Entity>, Scene)> {
        self.app.update();
        let snapshot = self
            .app
            .world_mut()
            .run_system_once(|objects: ObjectQuery, model: Res<NerfgraspModel>| {
                let loaded = model.get()?;
                snapshot(&objects, loaded)
            })
            .map_err(|e| Error::invalid("scene", e.to_string()))?;
        let (mut entities, scene) = snapshot?;
        // Query order is not spawn order; entities sort by index, which is.
        let mut order: Vec<usize> = (0..entities.len()).collect();
        order.sort_by_key(|&i| entities[i]);
        let objects = order.iter().map(|&i| scene.objects[i].clone()).collect();
        entities = order.iter().map(|&i| entities[i]).collect();
        Ok((entities, Scene::new(scene.background, objects)?))
    }

    /// The objects that have true shapes, with their core poses, in spawn order.
    pub fn true_objects(&mut self) -> Result<Vec<(Entity, Arc<TrueObject>, Pose)>> {
        let mut found: Vec<(Entity, Arc<TrueObject>)> = self
            .app
            .world_mut()
            .query::<(Entity, &TrueShape)>()
            .iter(self.app.world())
            .map(|(e, t)| (e, t.0.clone()))
            .collect();
        found.sort_by_key(|(e, _)| *e);
        found
            .into_iter()
            .map(|(e, t)| Ok((e, t, self.pose(e)?)))
            .collect()
    }

    /// Ray-trace the true objects from a camera, with or without the table.
    pub fn photograph(
        &mut self,
        camera: Entity,
        with_table: bool,
        spp: u32,
    ) -> Result<(GtImage, Vec<Entity>)> {
        let camera = self.camera(camera)?;
        let objects = self.true_objects()?;
        let placed: Vec<(&TrueObject, Pose)> =
            objects.iter().map(|(_, t, p)| (t.as_ref(), *p)).collect();
        // The bin stands on the table: both are scenery of the photographs, not of the truth
        // that neural renders are scored against.
        let scenery = match (with_table, &self.bin) {
            (true, Some(bin)) => nerfgrasp::data::truth::bin_instances(bin, 0.0),
            _ => Vec::new(),
        };
        let image = nerfgrasp::data::truth::photograph(
            &placed,
            &scenery,
            with_table.then(table),
            &camera,
            spp,
        );
        Ok((image, objects.iter().map(|(e, _, _)| *e).collect()))
    }

    /// The camera's neural render of the scene as it is now, with or without shadows.
    pub fn render(
        &mut self,
        camera: Entity,
        shadows: Option<bevy_nerfgrasp::CameraShadows>,
    ) -> Result<nerfgrasp::render::RenderedImage> {
        // Renders started before the last edit may still land; wait for them, then ask anew.
        self.settle()?;
        if let Some(mut c) = self.app.world_mut().get_mut::<NeuralCamera>(camera) {
            c.shadows = shadows;
        }
        self.app
            .world_mut()
            .entity_mut(camera)
            .remove::<NeuralFrame>();
        self.pump("render", |app| {
            app.world().get::<NeuralFrame>(camera).map(|f| f.0.clone())
        })
    }

    /// Fit the objects' latents from images of cameras; returns the PSNR after the fit.
    pub fn fit(
        &mut self,
        objects: Vec<Entity>,
        images: Vec<CameraImage>,
        epochs: usize,
        lr: Option<f32>,
    ) -> Result<f64> {
        let k = self.seen::<LatentsFitted>();
        self.world().write_message(bevy_nerfgrasp::FitLatents {
            objects,
            images,
            epochs,
            lr,
        });
        Ok(self.wait_for::<LatentsFitted>("fit latents", k)?.psnr)
    }
}

fn watch<M: Message + Clone>(app: &mut App) {
    app.insert_resource(Seen::<M>(Vec::new()))
        .add_systems(Last, collect::<M>);
}

/// A ray-traced image over white (objects only) as the metrics take it.
pub fn over_white(image: &GtImage) -> RgbImage {
    RgbImage::new(
        image.width,
        image.height,
        image
            .rgba
            .iter()
            .map(|p| std::array::from_fn(|k| p[k] * p[3] + (1.0 - p[3])))
            .collect(),
    )
}

/// A camera's pose from its spec.
pub fn camera_spec_pose(spec: &super::format::CameraSpec) -> Result<Pose> {
    use super::format::CameraSpec;
    let (eye, target) = match spec {
        CameraSpec::Orbit {
            azimuth,
            elevation,
            distance,
            target,
            ..
        } => {
            let (az, el) = (azimuth.to_radians(), elevation.to_radians());
            let t = Vec3::from_array(*target);
            (
                t + *distance * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()),
                t,
            )
        }
        CameraSpec::LookAt { eye, target, .. } => {
            (Vec3::from_array(*eye), Vec3::from_array(*target))
        }
    };
    Pose::look_at(eye, target, Vec3::Z).map_err(|e| e.within(&format!("cameras.{}", spec.name())))
}

/// An upright pose at `position`, turned `yaw` degrees about the vertical.
pub fn upright(position: [f32; 3], yaw: f32) -> Result<Pose> {
    Pose::new(
        Quat::from_rotation_z(yaw.to_radians()),
        Vec3::from_array(position),
    )
}

/// Resolve a script-relative input path.
pub fn input_path(script_dir: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        script_dir.join(path)
    }
}
