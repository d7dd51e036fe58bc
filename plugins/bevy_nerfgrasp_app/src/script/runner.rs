//! Runs a checked script in a [`Session`]: loads the objects, places the cameras, then carries
//! out the commands in order. Every output is written atomically as its command finishes, so
//! a failure later on keeps what was written; the summary says what each command did.

mod clearing;
mod edit;
mod grasping;
mod views;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use bevy::prelude::*;
use nerfgrasp::data::truth::TrueObject;
use nerfgrasp::eval::{Metrics, Scorer};
use nerfgrasp::scene::Scene;
use nerfgrasp::{Error, Result};
use serde::Serialize;

use super::format::{Command, GripperChoice, Overrides, Script, Source};
use super::session::{Session, camera_spec_pose, input_path, upright};
pub use clearing::{Clearing, Pick};

/// Samples per pixel of photographs and truth renders.
const PHOTO_SPP: u32 = 4;

/// What one command did, for the summary.
#[derive(Clone, Debug, Serialize)]
pub struct Step {
    /// The command's index in the script, from 0.
    pub index: usize,
    /// The command's name (`Drop`, `Fit`, ...).
    pub command: &'static str,
    /// Wall seconds it took.
    pub seconds: f64,
    /// One line for people.
    pub detail: String,
    /// Files it wrote, relative to the output folder.
    pub files: Vec<String>,
    /// What `Score` measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<Metrics>,
    /// What `ExecuteGrasp` did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grasp: Option<GraspOutcome>,
    /// What `ClearTable` did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clearing: Option<Clearing>,
}

/// An executed grasp.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct GraspOutcome {
    /// Its rank among the proposals.
    pub rank: usize,
    /// The object's name.
    pub object: String,
    /// Φ's predicted score of the grasp.
    pub predicted: f32,
    /// Whether the unperturbed trial held the object after lifting and shaking.
    pub held: bool,
    /// Fraction of the perturbed trials that held (`None` with no trials).
    pub score: Option<f32>,
    /// With `place`: held through the carry, placed (within tolerance, or inside the bin),
    /// and how far from the target's centre.
    pub carried: Option<bool>,
    /// Placed: within tolerance of the spot, or inside the bin (see `carried`).
    pub placed: Option<bool>,
    /// Horizontal distance from the object's centre to the target's, metres (see `carried`).
    pub distance_to_target: Option<f32>,
}

/// What a run did: `summary.json` in the output folder.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The script file run.
    pub script: PathBuf,
    /// Every command's step, in order.
    pub steps: Vec<Step>,
    /// Wall seconds of the whole run.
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

    fn camera_name(&self, entity: Entity) -> String {
        self.cameras
            .iter()
            .find(|(_, e)| **e == entity)
            .map_or_else(|| entity.to_string(), |(n, _)| n.clone())
    }

    fn name_of(&self, entity: Entity) -> String {
        self.objects
            .iter()
            .find(|(_, e)| *e == entity)
            .map_or_else(|| entity.to_string(), |(n, _)| n.clone())
    }
}

/// The model and gripper the plugin loads: the overrides', else the script's, else the
/// shipped ones.
fn assets(
    script: &Script,
    overrides: &Overrides,
    script_dir: &Path,
) -> Result<bevy_nerfgrasp::NerfgraspAssets> {
    let assets = bevy_nerfgrasp::NerfgraspAssets::default();
    let assets = match (&overrides.model, &script.model) {
        (Some(m), _) => assets.with_model_folder(m),
        (None, Some(m)) => assets.with_model_folder(&input_path(script_dir, m)),
        (None, None) => assets,
    };
    let spec = nerfgrasp::grasp::gripper::GripperSpec::default();
    Ok(match (&overrides.gripper, &script.gripper) {
        (Some(g), _) => assets.with_gripper_file(g, spec),
        (None, Some(GripperChoice::Shipped(cm))) => assets
            .with_shipped_gripper(*cm)
            .map_err(|e| e.within("gripper"))?,
        (None, Some(GripperChoice::File(g))) => {
            assets.with_gripper_file(&input_path(script_dir, g), spec)
        }
        (None, None) => assets,
    })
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
    let mut session = Session::new(assets(script, overrides, &script_dir)?)?;
    plugins(&mut session.app);
    // The plugin has loaded the model (`Session::new` refused a broken one): its latent table.
    let model = session
        .app
        .world()
        .resource::<bevy_nerfgrasp::NerfgraspModel>()
        .get()?
        .model
        .clone();
    let latent_table = &model.latents;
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
            Source::Cuboid {
                half_extents,
                color,
            } => {
                let truth =
                    TrueObject::cuboid(Vec3::from_array(*half_extents), *color).map_err(within)?;
                (None, truth.volume, Vec::new(), Some(truth))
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
    session.bin = script.bin.map(|b| b.bin());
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
    // Both summaries or neither, so that the two never describe different runs.
    let mut outputs = nerfgrasp::io::OutputSet::new();
    outputs.write_json(out.join("summary.json"), &summary)?;
    outputs.write_bytes(out.join("summary.md"), summary.markdown().as_bytes())?;
    outputs.commit()?;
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
        clearing: None,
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
            Command::Move { object, to } => self.move_to(object, *to),
            Command::Rotate { object, yaw } => self.rotate(object, *yaw),
            Command::PlaceOnTable { object, at, yaw } => self.place_on_table(object, *at, *yaw),
            Command::Duplicate {
                object,
                name,
                offset,
            } => self.duplicate(object, name, *offset),
            Command::Remove { object } => self.remove(object),
            Command::SwapLatents { a, b } => self.swap_latents(a, b),
            Command::Render {
                camera,
                rgb,
                depth,
                shadows,
            } => self.render(camera, rgb, depth.as_deref(), *shadows),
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
                place,
                attempts,
            } => self.execute_grasp(*rank, *trials, *place, *attempts),
            Command::ClearTable {
                camera,
                objects,
                epochs,
                failures,
                photos,
                rehearse,
                rehearsal,
            } => self.clear_table(
                camera,
                objects,
                (*epochs, *failures),
                photos.as_deref(),
                rehearse.then(|| rehearsal.map_or_else(Default::default, |r| r.config())),
            ),
            Command::Save { file } => self.save(file),
        }
    }
}
