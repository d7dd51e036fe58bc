//! Runs a checked script in a [`Session`]: loads the objects, places the cameras, then carries
//! out the commands in order. Every output is written atomically as its command finishes, so
//! a failure later on keeps what was written; the summary says what each command did.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use bevy::prelude::*;
use nerfgrasp::data::falling::{DropConfig, simulate_drop};
use nerfgrasp::data::truth::TrueObject;
use nerfgrasp::eval::{Metrics, Scorer};
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::occupancy::{DensityGrid, SURFACE_DENSITY};
use nerfgrasp::physics::PhysicsConfig;
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::render::image::DEPTH_MIN_OPACITY;
use nerfgrasp::scene::Scene;
use nerfgrasp::train::data::TargetImage;
use nerfgrasp::train::fit::FitConfig;
use nerfgrasp::{Error, Result};
use serde::Serialize;

use super::format::{Command, ExportKind, Overrides, Script, Source};
use super::session::{
    Photograph, Session, TrueShape, camera_spec_pose, input_path, over_white, upright,
};
use crate::coords::object_volume;
use crate::{CameraImage, GraspExecuted, GraspsProposed, Latent, ObjectVolume};

/// Samples per pixel of photographs and truth renders.
const PHOTO_SPP: u32 = 4;

/// What one command did, for the summary.
#[derive(Clone, Debug, Serialize)]
pub struct Step {
    pub index: usize,
    pub command: &'static str,
    pub seconds: f64,
    /// One line for people.
    pub detail: String,
    /// Files it wrote, relative to the output folder.
    pub files: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<Metrics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grasp: Option<GraspOutcome>,
}

/// An executed grasp.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct GraspOutcome {
    /// Its rank among the proposals.
    pub rank: usize,
    pub object: String,
    pub predicted: f32,
    pub held: bool,
    pub score: Option<f32>,
    /// With `place_at`: held through the carry, placed within tolerance, and how far off.
    pub carried: Option<bool>,
    pub placed: Option<bool>,
    pub distance_to_target: Option<f32>,
}

/// What a run did: `summary.json` in the output folder.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub script: PathBuf,
    pub steps: Vec<Step>,
    pub seconds: f64,
}

/// The name → entity tables of a run.
struct Names {
    objects: Vec<(String, Entity)>,
    cameras: HashMap<String, Entity>,
}

impl Names {
    fn object(&self, name: &str) -> Result<Entity> {
        self.objects
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, e)| *e)
            .ok_or_else(|| Error::invalid("object", format!("no object named \"{name}\"")))
    }

    fn camera(&self, name: &str) -> Result<Entity> {
        self.cameras
            .get(name)
            .copied()
            .ok_or_else(|| Error::invalid("camera", format!("no camera named \"{name}\"")))
    }

    fn name_of(&self, entity: Entity) -> String {
        self.objects
            .iter()
            .find(|(_, e)| *e == entity)
            .map_or_else(|| entity.to_string(), |(n, _)| n.clone())
    }
}

/// Run `script` (from `path`) into `out`; `on_step(k, n, name)` is told as command `k` of `n`
/// starts.
pub fn run(
    path: &Path,
    script: &Script,
    overrides: &Overrides,
    out: &Path,
    plugins: impl FnOnce(&mut App),
    on_step: &dyn Fn(usize, usize, &str),
) -> Result<Summary> {
    let clock = Instant::now();
    let script_dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let paths = crate::ModelPaths {
        model: match (&overrides.model, &script.model) {
            (Some(m), _) => m.clone(),
            (None, Some(m)) => input_path(&script_dir, m),
            (None, None) => crate::ModelPaths::default().model,
        },
        ..crate::ModelPaths::default()
    };
    let model_dir = paths.model.clone();
    let mut session = Session::new(paths)?;
    plugins(&mut session.app);
    let latent_table = nerfgrasp::train::model::Model::load(&model_dir, None)?.latents;
    let size = overrides.image_size.unwrap_or(script.image_size);

    // Load every object before any command runs: a missing file fails here.
    let mut names = Names {
        objects: Vec::new(),
        cameras: HashMap::new(),
    };
    for (i, spec) in script.objects.iter().enumerate() {
        let within = |e: Error| e.within(&format!("objects[{i}]"));
        let (pose, volume, latent, truth) = match &spec.from {
            Source::Shoe { seed, index } => {
                let truth = TrueObject::generated_shoe(*seed, *index).map_err(within)?;
                (None, truth.volume, Vec::new(), Some(truth))
            }
            Source::Dataset { path, id } => {
                let truth =
                    TrueObject::from_dataset(&input_path(&script_dir, path), id).map_err(within)?;
                let latent = latent_table
                    .get(id)
                    .map(<[f32]>::to_vec)
                    .unwrap_or_default();
                (None, truth.volume, latent, Some(truth))
            }
            Source::Saved { path, object } => {
                let file = input_path(&script_dir, path);
                let saved = Scene::load(&file)?;
                let o = saved
                    .objects
                    .iter()
                    .find(|o| o.name == *object)
                    .ok_or_else(|| {
                        Error::invalid(
                            format!("objects[{i}].from.object"),
                            format!("{} has no object named \"{object}\"", file.display()),
                        )
                    })?;
                (Some(o.pose), o.volume, o.latent.clone(), None)
            }
        };
        let pose = match (spec.at, pose) {
            (Some(at), _) => upright(at.position, at.yaw)?,
            (None, Some(saved)) => saved,
            (None, None) => upright([0.0, 0.0, volume.bounding_half_extents().z], 0.0)?,
        };
        let entity =
            session.spawn_object(&spec.name, &pose, &volume, latent, truth.map(Arc::new))?;
        names.objects.push((spec.name.clone(), entity));
    }
    for spec in &script.cameras {
        let entity = session.spawn_camera(spec.name(), size, &camera_spec_pose(spec)?)?;
        names.cameras.insert(spec.name().to_string(), entity);
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;

    let mut steps = Vec::new();
    let mut runner = Runner {
        session,
        names,
        out: out.to_path_buf(),
        script_dir,
        overrides: overrides.clone(),
        scorer: None,
    };
    for (index, command) in script.commands.iter().enumerate() {
        on_step(index, script.commands.len(), command.name());
        let started = Instant::now();
        let mut step = runner.execute(command).map_err(|e| {
            Error::invalid(
                format!("commands[{index}] ({})", command.name()),
                e.to_string(),
            )
            .in_file(path)
        })?;
        // One more tick, so that what the command changed is seen (by a recorder, say).
        runner.session.app.update();
        step.index = index;
        step.seconds = started.elapsed().as_secs_f64();
        steps.push(step);
    }
    let summary = Summary {
        script: path.to_path_buf(),
        steps,
        seconds: clock.elapsed().as_secs_f64(),
    };
    nerfgrasp::io::save_json(out.join("summary.json"), &summary)?;
    nerfgrasp::io::write_bytes_atomic(out.join("summary.md"), summary.markdown().as_bytes())?;
    Ok(summary)
}

impl Summary {
    /// The summary as a markdown table, one row per command.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# {}\n\n| # | command | seconds | what it did | files |\n|---|---|---|---|---|\n",
            self.script.display()
        );
        for step in &self.steps {
            s.push_str(&format!(
                "| {} | {} | {:.2} | {} | {} |\n",
                step.index,
                step.command,
                step.seconds,
                step.detail,
                step.files.join(", ")
            ));
        }
        s.push_str(&format!(
            "\n{} commands in {:.1} s.\n",
            self.steps.len(),
            self.seconds
        ));
        s
    }
}

struct Runner {
    session: Session,
    names: Names,
    out: PathBuf,
    script_dir: PathBuf,
    overrides: Overrides,
    scorer: Option<Scorer>,
}

fn step(detail: String, files: Vec<String>) -> Step {
    Step {
        index: 0,
        command: "",
        seconds: 0.0,
        detail,
        files,
        metrics: None,
        grasp: None,
    }
}

impl Runner {
    fn execute(&mut self, command: &Command) -> Result<Step> {
        let mut done = self.dispatch(command)?;
        done.command = command.name();
        Ok(done)
    }

    fn dispatch(&mut self, command: &Command) -> Result<Step> {
        match command {
            Command::Drop { objects } => self.drop_objects(objects),
            Command::Photograph { camera, file } => self.take_photograph(camera, file),
            Command::Fit {
                camera,
                objects,
                image,
                epochs,
            } => self.fit(camera, objects, image.as_deref(), *epochs),
            Command::Move { object, to } => {
                let e = self.names.object(object)?;
                let pose = self.session.pose(e)?;
                let moved = nerfgrasp::pose::Pose::new(pose.rotation(), Vec3::from_array(*to))?;
                self.session.set_pose(e, &moved);
                Ok(step(format!("{object} to {to:?}"), vec![]))
            }
            Command::Rotate { object, yaw } => {
                let e = self.names.object(object)?;
                let pose = self.session.pose(e)?;
                let turned = nerfgrasp::pose::Pose::new(
                    Quat::from_rotation_z(yaw.to_radians()) * pose.rotation(),
                    pose.translation(),
                )?;
                self.session.set_pose(e, &turned);
                Ok(step(format!("{object} by {yaw}°"), vec![]))
            }
            Command::PlaceOnTable { object, at, yaw } => {
                let e = self.names.object(object)?;
                let volume = self
                    .session
                    .world()
                    .get::<ObjectVolume>(e)
                    .map(|v| object_volume(&v.0));
                let hz = volume.map_or(0.0, |v| v.bounding_half_extents().z);
                self.session
                    .set_pose(e, &upright([at[0], at[1], hz], *yaw)?);
                Ok(step(format!("{object} upright at {at:?}, {yaw}°"), vec![]))
            }
            Command::Duplicate {
                object,
                name,
                offset,
            } => self.duplicate(object, name, *offset),
            Command::Remove { object } => {
                let e = self.names.object(object)?;
                self.session.world().despawn(e);
                self.names.objects.retain(|(n, _)| n != object);
                Ok(step(format!("{object} removed"), vec![]))
            }
            Command::SwapLatents { a, b } => {
                let (ea, eb) = (self.names.object(a)?, self.names.object(b)?);
                let world = self.session.world();
                let la = world.get::<Latent>(ea).cloned().unwrap_or_default();
                let lb = world.get::<Latent>(eb).cloned().unwrap_or_default();
                world.entity_mut(ea).insert(lb);
                world.entity_mut(eb).insert(la);
                Ok(step(format!("{a} ↔ {b}"), vec![]))
            }
            Command::Render {
                camera,
                rgb,
                depth,
                shadows,
            } => {
                let shadows = shadows.then(crate::CameraShadows::default);
                let image = self.session.render(self.names.camera(camera)?, shadows)?;
                image.save_rgb(self.out.join(rgb))?;
                let mut files = vec![rgb.clone()];
                if let Some(depth) = depth {
                    image.save_depth(self.out.join(depth))?;
                    files.push(depth.clone());
                }
                Ok(step(
                    format!("{camera}: {}×{}", image.width, image.height),
                    files,
                ))
            }
            Command::Score { camera, truth } => self.score(camera, truth.as_deref()),
            Command::Export { kind, file } => self.export(kind, file),
            Command::ProposeGrasps {
                top_k,
                min_separation,
                file,
            } => self.propose(*top_k, *min_separation, file.as_deref()),
            Command::ExecuteGrasp {
                rank,
                trials,
                place_at,
                attempts,
            } => self.execute_grasp(*rank, *trials, *place_at, *attempts),
            Command::Save { file } => {
                let (_, scene) = self.session.scene()?;
                scene.save(self.out.join(file))?;
                Ok(step(
                    format!("{} objects", scene.objects.len()),
                    vec![file.clone()],
                ))
            }
        }
    }

    fn drop_objects(&mut self, names: &[String]) -> Result<Step> {
        let all = self.session.true_objects()?;
        let chosen: Vec<_> = all
            .into_iter()
            .filter(|(e, _, _)| {
                names.is_empty() || names.iter().any(|n| self.names.object(n).ok() == Some(*e))
            })
            .collect();
        let shapes: Vec<_> = chosen.iter().map(|(_, t, _)| t.shape.clone()).collect();
        let starts: Vec<_> = chosen.iter().map(|(_, _, p)| *p).collect();
        let (poses, seconds) = simulate_drop(
            &shapes,
            &starts,
            &DropConfig::default(),
            &PhysicsConfig::default(),
        );
        for ((e, _, _), pose) in chosen.iter().zip(&poses) {
            self.session.set_pose(*e, pose);
        }
        Ok(step(
            format!(
                "{} objects came to rest after {seconds:.2} simulated s",
                chosen.len()
            ),
            vec![],
        ))
    }

    fn take_photograph(&mut self, camera: &str, file: &str) -> Result<Step> {
        let entity = self.names.camera(camera)?;
        let (image, objects) = self.session.photograph(entity, true, PHOTO_SPP)?;
        let rgba = image.rgba8();
        save_rgba(&self.out.join(file), image.width, image.height, &rgba)?;
        let photograph = Photograph {
            image: TargetImage {
                width: image.width,
                height: image.height,
                rgba,
            },
            objects: image
                .instance
                .iter()
                .map(|&k| (k > 0).then(|| objects[k as usize - 1]))
                .collect(),
        };
        self.session.photographs.retain(|(c, _)| *c != entity);
        self.session.photographs.push((entity, photograph));
        Ok(step(
            format!(
                "{camera}: {} objects, {}×{}",
                objects.len(),
                image.width,
                image.height
            ),
            vec![file.into()],
        ))
    }

    fn fit(
        &mut self,
        camera: &str,
        objects: &[String],
        image: Option<&Path>,
        epochs: Option<usize>,
    ) -> Result<Step> {
        let camera_entity = self.names.camera(camera)?;
        let entities: Vec<Entity> = objects
            .iter()
            .map(|o| self.names.object(o))
            .collect::<Result<_>>()?;
        let (target, mask) = match image {
            Some(file) => {
                let file = input_path(&self.script_dir, file);
                let target = TargetImage::load(&file)?;
                target.check_camera(&self.session.camera(camera_entity)?, &file)?;
                (target, None)
            }
            None => {
                let (_, photo) = self
                    .session
                    .photographs
                    .iter()
                    .find(|(c, _)| *c == camera_entity)
                    .ok_or_else(|| {
                        Error::invalid("camera", format!("\"{camera}\" has no photograph"))
                    })?;
                // Pixels of the fitted objects are 1..=n, in the request's order; the rest 0.
                let mask = photo
                    .objects
                    .iter()
                    .map(|o| {
                        o.and_then(|e| entities.iter().position(|&x| x == e))
                            .map_or(0, |k| k as u8 + 1)
                    })
                    .collect();
                (photo.image.clone(), Some(mask))
            }
        };
        let epochs = self
            .overrides
            .epochs
            .or(epochs)
            .unwrap_or(FitConfig::default().epochs);
        let psnr = self.session.fit(
            entities,
            vec![CameraImage {
                camera: camera_entity,
                image: target,
                mask,
            }],
            epochs,
        )?;
        Ok(step(
            format!(
                "{} objects from {camera}, {epochs} epochs: PSNR {psnr:.2} dB on their pixels",
                objects.len()
            ),
            vec![],
        ))
    }

    fn duplicate(&mut self, object: &str, name: &str, offset: [f32; 3]) -> Result<Step> {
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

    fn score(&mut self, camera: &str, truth_file: Option<&str>) -> Result<Step> {
        let entity = self.names.camera(camera)?;
        let render = self.session.render(entity, None)?;
        let (truth, _) = self.session.photograph(entity, false, PHOTO_SPP)?;
        let truth = over_white(&truth);
        let mut files = Vec::new();
        if let Some(file) = truth_file {
            truth.save(self.out.join(file))?;
            files.push(file.to_string());
        }
        if self.scorer.is_none() {
            self.scorer = Some(Scorer::new()?);
        }
        let rendered = nerfgrasp::metrics::RgbImage::new(render.width, render.height, render.rgb);
        let metrics = self
            .scorer
            .as_ref()
            .expect("made above")
            .score(&[(rendered, truth)])?;
        let lpips = metrics
            .lpips
            .map_or("n/a (no LPIPS weights)".into(), |l| format!("{l:.3}"));
        let mut done = step(
            format!(
                "{camera}: PSNR {:.2} dB, SSIM {:.3}, LPIPS {lpips}",
                metrics.psnr, metrics.ssim
            ),
            files,
        );
        done.metrics = Some(metrics);
        Ok(done)
    }

    fn export(&mut self, kind: &ExportKind, file: &str) -> Result<Step> {
        let path = self.out.join(file);
        if matches!(kind, ExportKind::Mesh { .. }) {
            nerfgrasp::export::check_mesh_path(&path)?;
        }
        let (_, scene) = self.session.scene()?;
        let model = self
            .session
            .app
            .world()
            .resource::<crate::NerfgraspModel>()
            .get()
            .map_err(|m| Error::invalid("model", m))?
            .model
            .clone();
        let decoder = CpuDecoder::new(&model.params);
        let field = decoder.for_scene(&scene)?;
        let grid = |resolution: usize| {
            let resolution = self
                .overrides
                .grasp_grid
                .map_or(resolution, |r| r.min(resolution));
            DensityGrid::sample(&PlacedVolume::of_scene(&scene), &field, resolution)
        };
        let detail = match kind {
            ExportKind::Mesh { resolution } => {
                let mesh = grid(*resolution)?.mesh(SURFACE_DENSITY);
                nerfgrasp::export::save_mesh(&path, &mesh)?;
                format!(
                    "{} vertices, {} triangles",
                    mesh.positions.len(),
                    mesh.triangles.len()
                )
            }
            ExportKind::Voxels { resolution } => {
                let info =
                    nerfgrasp::export::save_voxels(&path, &grid(*resolution)?, SURFACE_DENSITY)?;
                format!("{:?} voxels of {:.1} mm", info.shape, info.spacing * 1000.0)
            }
            ExportKind::Points { camera } => {
                let entity = self.names.camera(camera)?;
                let image = self.session.render(entity, None)?;
                let points = nerfgrasp::export::points_from_depth(
                    &self.session.camera(entity)?,
                    &image,
                    DEPTH_MIN_OPACITY,
                );
                nerfgrasp::export::save_ply_points(&path, &points)?;
                format!("{} points seen from {camera}", points.len())
            }
        };
        Ok(step(detail, vec![file.into()]))
    }

    fn propose(&mut self, top_k: usize, min_separation: f32, file: Option<&str>) -> Result<Step> {
        let k = self.session.seen::<GraspsProposed>();
        let resolution = self
            .overrides
            .grasp_grid
            .unwrap_or(crate::ProposeGrasps::default().resolution);
        self.session.world().write_message(crate::ProposeGrasps {
            top_k,
            filter: true,
            // The table is Bevy's y = 0.
            ground: Some(0.0),
            resolution,
            min_separation,
        });
        let proposed = self
            .session
            .wait_for::<GraspsProposed>("propose grasps", k)?;
        self.session.proposals = proposed.best.clone();
        let mut files = Vec::new();
        if let Some(file) = file {
            let listed: Vec<ListedGrasp> = proposed
                .best
                .iter()
                .map(|(e, g)| ListedGrasp {
                    object: self.names.name_of(*e),
                    grasp: g.core,
                    filter: g.filter,
                })
                .collect();
            nerfgrasp::io::save_json(self.out.join(file), &listed)?;
            files.push(file.to_string());
        }
        let best = proposed.best.first().map_or("none".into(), |(e, g)| {
            format!(
                "best on {} (predicted {:.2})",
                self.names.name_of(*e),
                g.score
            )
        });
        Ok(step(
            format!(
                "{} grasps kept by the filter at {resolution}³; {best}",
                proposed.best.len()
            ),
            files,
        ))
    }

    fn execute_grasp(
        &mut self,
        rank: usize,
        trials: usize,
        place_at: Option<[f32; 2]>,
        attempts: usize,
    ) -> Result<Step> {
        let trials = self.overrides.trials.unwrap_or(trials);
        let mut lines = Vec::new();
        let mut last = None;
        for r in rank..rank + attempts.max(1) {
            let Some(&(object, grasp)) = self.session.proposals.get(r) else {
                // The filter may keep fewer grasps than asked for: the session goes on.
                lines.push(format!(
                    "no proposal {r} to execute (the filter kept {})",
                    self.session.proposals.len()
                ));
                break;
            };
            let (outcome, line) = self.execute_one(r, object, grasp, trials, place_at)?;
            lines.push(line);
            let done = outcome.carried.unwrap_or(outcome.held);
            last = Some(outcome);
            if done {
                break;
            }
        }
        let mut done = step(lines.join("; then "), vec![]);
        done.grasp = last;
        Ok(done)
    }

    /// Execute proposal `rank`; the outcome and one line saying how it went.
    fn execute_one(
        &mut self,
        rank: usize,
        object: Entity,
        grasp: crate::ProposedGrasp,
        trials: usize,
        place_at: Option<[f32; 2]>,
    ) -> Result<(GraspOutcome, String)> {
        let name = self.names.name_of(object);
        if self
            .session
            .world()
            .get::<crate::SimulationMesh>(object)
            .is_none()
        {
            return Err(Error::invalid(
                "object",
                format!("\"{name}\" has no true shape to grasp"),
            ));
        }
        let k = self.session.seen::<GraspExecuted>();
        self.session.world().write_message(crate::ExecuteGrasp {
            object,
            grasp: grasp.core,
            trials,
            place_at: place_at.map(|[x, y]| crate::coords::from_core_point(Vec3::new(x, y, 0.0))),
        });
        let executed = self.session.wait_for::<GraspExecuted>("execute grasp", k)?;
        let outcome = GraspOutcome {
            rank,
            object: name.clone(),
            predicted: grasp.score,
            held: executed.held,
            score: executed.score,
            carried: executed.placed.as_ref().map(|p| p.held),
            placed: executed.placed.as_ref().map(|p| p.placed),
            distance_to_target: executed.placed.as_ref().map(|p| p.distance),
        };
        let held_in = executed.score.map_or(String::new(), |s| {
            format!(", held in {:.0} % of {trials} perturbed trials", 100.0 * s)
        });
        let place = executed.placed.as_ref().map_or(String::new(), |p| {
            format!(
                ", pick and place: {}, {} ({:.0} mm from the target)",
                if p.held { "carried" } else { "not carried" },
                if p.placed { "placed" } else { "not placed" },
                1000.0 * p.distance
            )
        });
        let line = format!(
            "grasp {rank} on {name}: {} in the unperturbed trial{held_in}{place}",
            if executed.held { "held" } else { "dropped" }
        );
        Ok((outcome, line))
    }
}

/// A grasp as `ProposeGrasps` lists it.
#[derive(Serialize)]
struct ListedGrasp {
    object: String,
    grasp: nerfgrasp::grasp::Grasp,
    filter: Option<nerfgrasp::grasp::filter::FilterVerdict>,
}

/// An RGBA8 image as PNG, atomically.
fn save_rgba(path: &Path, width: u32, height: u32, rgba: &[[u8; 4]]) -> Result<()> {
    let rgb: Vec<[f32; 3]> = rgba
        .iter()
        .map(|p| std::array::from_fn(|k| p[k] as f32 / 255.0))
        .collect();
    nerfgrasp::metrics::RgbImage::new(width, height, rgb).save(path)
}
