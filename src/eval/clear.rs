//! `eval clear`: clearing a falling scene's table into a bin, pick after pick, from one
//! photograph each time (or [`ClearConfig::views`] photographs, from cameras turned about the
//! table). The best grasp over the shoes still on the table is executed as a pick and place
//! into the bin with every shoe present; then the table is photographed again (the
//! ground-truth renderer, from the scene's view 0, or cameras around the shoes), the
//! remaining shoes are fitted again from their previous latents, and the next pick is
//! planned, until the table is empty or two picks in a row fail.
//!
//! With an output folder, each photograph is kept as `photos/<scene>/after_pick_<k>.png`.
//!
//! When a plan finds no grasp the clearing ends, unless asked for a second chance, measured
//! and off by default: a closer photograph and a full refit ([`ClearConfig::look_closer`]) or
//! a lower closed-fingers threshold ([`ClearConfig::relax_closed`]). A no-grasp record tallies
//! why ([`Rejections`]).
//!
//! Poses and boxes are known (the falling-shoes task's premise): after each pick the shoes'
//! boxes follow their true poses, as a tracker would report them. Shoes in the bin are not
//! drawn in the photographs (the bin stands outside the camera's view).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::pick::{scene_latents, true_objects};
use super::scenes::PhysicsJob;
use crate::camera::{Camera, Transforms};
use crate::data::falling::{FallingScene, scene_dir};
use crate::data::groundtruth::{Ground, GtScene, Instance, Lighting};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::grasp::Grasp;
use crate::grasp::annotate::object_dir_parts;
use crate::grasp::filter::{FilterConfig, GraspFilter, GripperClouds};
use crate::grasp::gripper::Gripper;
use crate::grasp::pick_place::{Bin, Diagnosis, PickPlaceConfig, Place, pick_and_place};
use crate::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES, propose_in_scene};
use crate::grasp::propose::ProposalConfig;
use crate::grasp::trial::GraspObject;
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::scene::{NeuralObject, Scene};
use crate::train::data::{TargetImage, pixels_hitting};
use crate::train::fit::{FitConfig, FitMode, FitView, fit, initial_latents};
use crate::train::model::Model;

/// Settings of `eval clear`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClearConfig {
    /// The first fit of a scene (shared with `eval pick`'s).
    pub fit: FitConfig,
    /// Epochs of each refit after a pick, warm-started from the latents before it.
    pub refit_epochs: usize,
    /// The refits' latent learning rate ([`REFIT_LR`]; `None`: the first fit's).
    #[serde(default)]
    pub refit_lr: Option<f32>,
    /// How grasps are proposed over the shoes on the table (the best five by default).
    pub proposal: ProposalConfig,
    /// How the proposals are ranked.
    pub method: ProposalMethod,
    /// The collision filter on the fitted shapes, along the whole way in.
    pub filter: FilterConfig,
    /// How each pick and place is executed.
    pub pick: PickPlaceConfig,
    /// The bin the shoes are placed in.
    pub bin: Bin,
    /// Stop after this many failed picks in a row.
    pub failures_in_a_row: usize,
    /// Samples per pixel of the photographs after a pick.
    pub spp: u32,
    /// Photographs every fit sees: the scene's view 0 and `views − 1` more from the same
    /// camera turned about the vertical through the point it looks at (a second camera over
    /// the table, as a robot cell has). With more than one, the first fit is made from such
    /// photographs too instead of the dataset's view 0 (which `eval pick` shares).
    #[serde(default = "one_view")]
    pub views: usize,
    /// When a plan finds no grasp, photograph the shoes left from a camera that frames them
    /// ([`framing_camera`]), fit them again as a first fit is (from their latents) and plan
    /// once more before the clearing ends.
    #[serde(default)]
    pub look_closer: bool,
    /// When a plan finds no grasp (after the closer look, if taken), plan once more with the
    /// filter's closed-fingers threshold `T_closed` at this fraction.
    #[serde(default)]
    pub relax_closed: Option<f32>,
    /// Clear only the first this-many scenes.
    pub max_scenes: Option<usize>,
}

fn one_view() -> usize {
    1
}

/// The latent learning rate of a refit after a pick (`eval clear`, the script's `ClearTable`),
/// a fifth of the first fit's: a refit starts from fitted latents with a fresh RMSprop, whose
/// first steps move every coordinate by about ten times the rate whatever the gradient. On the
/// first 4 falling scenes with the version-2 Φ it cleared 9 of 17 shoes at 1.33 picks a shoe,
/// against 0.01 (the first fit's) in the same build: see `assets/models/shoes/clear.md`.
pub const REFIT_LR: f32 = 0.002;

/// Most photographs a fit of `eval clear` takes.
pub const MAX_VIEWS: usize = 8;

impl ClearConfig {
    /// The defaults, with `filter` (the model's calibrated filter) judging along the approach.
    pub fn new(filter: FilterConfig) -> Self {
        let pick = PickPlaceConfig::default();
        ClearConfig {
            fit: FitConfig::default(),
            refit_epochs: 10,
            refit_lr: Some(REFIT_LR),
            // The best five: a pick goes down them past those refused on the way in.
            proposal: ProposalConfig {
                top_k: 5,
                min_separation: crate::eval::grasps::EVAL_MIN_SEPARATION,
                ..ProposalConfig::default()
            },
            // Φ's ranking of the surface candidates: on the first falling scenes it picked as
            // well as the rehearsed ranking (`eval pick`), which refuses every grasp of some
            // scenes, leaving a table that cannot be cleared, and costs minutes a pick.
            method: ProposalMethod::Surface {
                candidates: SURFACE_CANDIDATES,
            },
            // The open gripper judged along the whole way in, not only at the grasp: a pick
            // whose fingers sweep through a shoe on the approach pushes it out of the grip.
            filter: FilterConfig {
                approach: pick.approach_distance,
                ..filter
            },
            pick,
            // Beside the scenes' 0.8 m square, out of view 0; 60 cm square inside, so that a
            // 34 cm shoe lands in it however it hangs (40 × 30 cm placed 3 of the first
            // scenes' 17 shoes, this 4, on the same grasps).
            bin: Bin {
                centre: [0.0, -0.7],
                inner_half: [0.3, 0.3],
                wall_height: 0.08,
                wall_thickness: 0.01,
            },
            failures_in_a_row: 2,
            spp: 4,
            views: 1,
            // Off: on the first 8 falling scenes it cleared the same 13 of 32 shoes, at a first
            // fit's cost. A shoe left with no grasp had a fitted surface of the right size
            // (scene_0002's: 400 candidates with the table ignored, none with it): its every
            // antipodal pair narrower than the hand needs a finger below the table, which a
            // closer look does not change (`Rejections::without_table` counts them).
            look_closer: false,
            relax_closed: None,
            max_scenes: None,
        }
    }

    fn validate(&self) -> Result<()> {
        self.filter.validate()?;
        self.method.validate()?;
        if self.refit_epochs == 0 || self.failures_in_a_row == 0 || self.spp == 0 {
            return Err(Error::invalid(
                "clear",
                "refit epochs, failures in a row and samples per pixel must be at least 1",
            ));
        }
        if let Some(lr) = self.refit_lr
            && !(lr.is_finite() && lr > 0.0)
        {
            return Err(Error::invalid(
                "--refit-lr",
                format!("must be a positive number, got {lr}"),
            ));
        }
        if let Some(f) = self.relax_closed
            && !(f.is_finite() && f > 0.0 && f <= 1.0)
        {
            return Err(Error::invalid(
                "--relax-closed",
                format!("must lie in (0, 1], got {f}"),
            ));
        }
        if !(1..=MAX_VIEWS).contains(&self.views) {
            return Err(Error::invalid(
                "--views",
                format!("must lie in 1..={MAX_VIEWS}, got {}", self.views),
            ));
        }
        Ok(())
    }

    fn cache_key(&self) -> Self {
        ClearConfig {
            max_scenes: None,
            ..self.clone()
        }
    }
}

/// When a clearing stops, the same for `eval clear` and the plugin's `ClearTable`: the table
/// is empty, `failures_in_a_row` picks in a row did not place their object, or twice as many
/// picks as objects were made (a clearing that keeps moving shoes about must end).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StopRule {
    /// Picks in a row that did not place their object after which the clearing stops.
    pub failures_in_a_row: usize,
    /// Objects on the table at the start.
    pub present: usize,
}

/// Picks made so far, and how many of the last ones failed in a row.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Progress {
    /// Picks made.
    pub picks: usize,
    /// The last picks, in a row, that cleared nothing.
    pub failures: usize,
}

impl StopRule {
    /// Whether to pick again with `left` objects on the table.
    pub fn goes_on(&self, left: usize, progress: Progress) -> bool {
        left > 0 && progress.failures < self.failures_in_a_row && progress.picks < 2 * self.present
    }
}

impl Progress {
    /// Count a pick that cleared an object from the table or did not.
    pub fn record(&mut self, cleared: bool) {
        self.picks += 1;
        self.failures = if cleared { 0 } else { self.failures + 1 };
    }
}

/// A pick's outcome for summaries; `held_in_trial` where the grasp was also tried alone.
pub fn verdict(refused: bool, held: bool, placed: bool, held_in_trial: bool) -> &'static str {
    match (refused, held, placed) {
        (true, ..) => "refused (the open hand met something)",
        (_, _, true) => "placed",
        (_, true, false) => "held, not placed",
        _ if held_in_trial => "dropped (held in the trial alone)",
        _ => "dropped",
    }
}

/// A pick in words for summaries: its verdict, where it went wrong when it did, and how many
/// grasps were refused before it: "dropped: struck on the approach (23 mm), slipped in the
/// lift (2 refused before)".
pub fn pick_words(verdict: &str, diagnosis: &Diagnosis, refusals: usize) -> String {
    let mut words = match diagnosis.describe() {
        d if d.is_empty() => verdict.to_string(),
        d => format!("{verdict}: {d}"),
    };
    if refusals > 0 {
        words.push_str(&format!(" ({refusals} refused before)"));
    }
    words
}

/// Picks per cleared object, `None` when none was cleared.
pub fn picks_per_cleared(picks: usize, cleared: usize) -> Option<f64> {
    (cleared > 0).then(|| picks as f64 / cleared as f64)
}

/// One pick of a clearing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickRecord {
    /// Scene index of the shoe picked; `None` when no grasp was proposed.
    pub picked: Option<usize>,
    /// The executed grasp, world frame; `None` when no grasp was proposed.
    pub grasp: Option<Grasp>,
    /// The open gripper met a shoe on its way in (the true shapes), so nothing moved.
    #[serde(default)]
    pub refused: bool,
    /// Grasps further up the ranking refused so before this one was tried.
    #[serde(default)]
    pub refusals: usize,
    /// Both fingers still touched the shoe at the end of the carry.
    pub held: bool,
    /// Into the bin, resting, out of the hand.
    pub placed: bool,
    /// Wall time of the pick: planning, physics, photograph and refit; and of the first two and
    /// the last two apart.
    pub seconds: f64,
    /// Seconds of planning.
    #[serde(default)]
    pub plan_seconds: f64,
    /// Seconds of physics.
    #[serde(default)]
    pub physics_seconds: f64,
    /// Seconds of the photographs and the refit.
    #[serde(default)]
    pub refit_seconds: f64,
    /// The refit's PSNR over its input pixels after the pick.
    pub refit_psnr: Option<f64>,
    /// Where the pick went wrong, if it did.
    #[serde(default)]
    pub diagnosis: Diagnosis,
    /// When no grasp was proposed, why.
    #[serde(default)]
    pub no_grasp: Option<Rejections>,
    /// The plan found no grasp at first and the shoes were photographed closer and fitted
    /// again ([`ClearConfig::look_closer`]); its time is in the planning's.
    #[serde(default)]
    pub looked_closer: bool,
    /// The plan found no grasp at first and was made again with the closed fingers'
    /// threshold lowered ([`ClearConfig::relax_closed`]).
    #[serde(default)]
    pub relaxed: bool,
}

/// Why no grasp was proposed: each candidate's first failed test in the filter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rejections {
    /// Candidates drawn clear of the table at the grasp.
    pub candidates: usize,
    /// Candidates drawn on the same surfaces with the table ignored: many here and none above
    /// means every pair of surface points the hand spans needs a finger below the table.
    #[serde(default)]
    pub without_table: usize,
    /// Some part of the gripper below the table on its way in.
    pub below_ground: usize,
    /// The closed fingers would hold no matter.
    pub holding_nothing: usize,
    /// The largest closed fingers' density sum among the candidates (the filter asks for more
    /// than `T_closed`).
    #[serde(default)]
    pub most_held: Option<f32>,
    /// The open gripper starts in a fitted shoe at the grasp.
    pub open_in_shoe: usize,
    /// It is clear at the grasp but meets a fitted shoe on the way in.
    pub approach_in_shoe: usize,
}

impl Rejections {
    /// The tally in words.
    pub fn describe(&self) -> String {
        format!(
            "of {} candidates ({} with the table ignored): {} go below the table on the way in, {} hold nothing{}, {} start in a shoe, {} meet one on the way in",
            self.candidates,
            self.without_table,
            self.below_ground,
            self.holding_nothing,
            self.most_held
                .map_or(String::new(), |m| format!(" (the most any holds: {m:.0})")),
            self.open_in_shoe,
            self.approach_in_shoe
        )
    }
}

/// The filter's verdicts on every candidate a proposal would have judged, tallied.
fn why_no_grasp(
    decoder: &CpuDecoder,
    scene: &Scene,
    gripper: &Gripper,
    clouds: &GripperClouds,
    filter: &FilterConfig,
    method: &ProposalMethod,
) -> Result<Rejections> {
    let every = ProposalConfig {
        top_k: usize::MAX,
        min_separation: 0.0,
        ..ProposalConfig::default()
    };
    // Drawn as the proposal draws them (clear of the table at the grasp), kept whatever the
    // density says.
    let anything = FilterConfig {
        t_open: f32::MAX,
        t_closed: f32::MIN,
        approach: 0.0,
        ..filter.clone()
    };
    let candidates = propose_in_scene(
        decoder,
        scene,
        gripper,
        &every,
        method,
        Some((clouds, &anything)),
    )?;
    let volumes = PlacedVolume::of_scene(scene);
    let field = decoder.for_scene(scene)?;
    let density = filter.density_source(&volumes, &field)?;
    let judge = GraspFilter {
        clouds,
        config: filter,
        density: density.as_ref(),
    };
    let without_table = propose_in_scene(
        decoder,
        scene,
        gripper,
        &every,
        method,
        Some((
            clouds,
            &FilterConfig {
                ground: None,
                ..anything.clone()
            },
        )),
    )?
    .len();
    let grasps: Vec<Grasp> = candidates.iter().map(|p| p.grasp).collect();
    let mut tally = Rejections {
        candidates: grasps.len(),
        without_table,
        ..Rejections::default()
    };
    for v in judge.judge(&grasps)? {
        if let Some(c) = v.closed_density {
            tally.most_held = Some(tally.most_held.map_or(c, |m| m.max(c)));
        }
        match (
            v.below_ground,
            v.closed_density,
            v.open_density,
            v.approach_density,
        ) {
            (true, ..) => tally.below_ground += 1,
            (_, Some(c), ..) if c <= filter.t_closed => tally.holding_nothing += 1,
            (_, _, Some(o), _) if o >= filter.t_open => tally.open_in_shoe += 1,
            (_, _, _, Some(a)) if a >= filter.t_open => tally.approach_in_shoe += 1,
            _ => {}
        }
    }
    Ok(tally)
}

/// One scene's clearing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneClearing {
    /// The scene's id.
    pub scene: String,
    /// Shoes on the table at the start.
    pub present: usize,
    /// Shoes placed in the bin.
    pub cleared: usize,
    /// Every pick, in order.
    pub picks: Vec<PickRecord>,
}

/// The shoes still on the table, where they are, and their latents: what the next pick plans
/// with.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Scene indices of the shoes on the table.
    pub remaining: Vec<usize>,
    /// Every shoe's pose (scene order), as physics left it.
    pub poses: Vec<Pose>,
    /// Every shoe's latent (scene order), the last fit's.
    pub latents: Vec<Vec<f32>>,
}

impl Table {
    /// After a pick and place of shoe `picked` that left every shoe at `final_poses` (scene
    /// order): a shoe placed in the bin leaves the table.
    pub fn after_pick(&mut self, picked: usize, placed: bool, final_poses: &[Pose]) {
        for (&i, pose) in self.remaining.iter().zip(final_poses) {
            self.poses[i] = *pose;
        }
        if placed {
            self.remaining.retain(|&i| i != picked);
        }
    }

    /// The shoes on the table as a scene of neural objects, for planning.
    pub fn scene(&self, falling: &FallingScene) -> Result<Scene> {
        let objects = self
            .remaining
            .iter()
            .map(|&i| {
                let o = &falling.objects[i];
                NeuralObject::new(&o.object, self.poses[i], o.volume, self.latents[i].clone())
            })
            .collect::<Result<Vec<_>>>()?;
        Scene::new([1.0; 3], objects)
    }

    /// The latents a refit of `shoes` (scene indices) starts from: theirs from the last fit.
    pub fn warm_start(&self, shoes: &[usize]) -> Vec<Vec<f32>> {
        shoes.iter().map(|&i| self.latents[i].clone()).collect()
    }
}

/// `n` cameras evenly around `target` (the shoes' centre on the table), each looking at it
/// from `camera`'s distance and elevation (measured to the point at `target`'s height at the
/// centre of its image); the first at `camera`'s azimuth. As a robot cell aims its cameras at
/// where its tracker says the objects are.
pub fn cameras_around(camera: &Camera, target: glam::Vec3, n: usize) -> Result<Vec<Camera>> {
    let pose = camera.camera_to_world;
    let eye = pose.translation();
    let forward = pose.rotation() * glam::Vec3::NEG_Z;
    if forward.z > -1e-3 {
        return Err(Error::invalid(
            "camera",
            "the first camera does not look down at the table; cannot turn it about the table",
        ));
    }
    let offset = -forward * ((target.z - eye.z) / forward.z);
    (0..n)
        .map(|k| {
            let turn = glam::Quat::from_rotation_z(std::f32::consts::TAU * k as f32 / n as f32);
            Camera::look_at(
                camera.intrinsics,
                target + turn * offset,
                target,
                glam::Vec3::Z,
            )
        })
        .collect()
}

/// The cameras of a photograph: the scene's own for one view, else `views` around the shoes
/// still on the table.
fn table_cameras(camera: &Camera, table: &Table, views: usize) -> Result<Vec<Camera>> {
    if views == 1 || table.remaining.is_empty() {
        return Ok(vec![*camera]);
    }
    let centre = table
        .remaining
        .iter()
        .map(|&i| table.poses[i].translation())
        .sum::<glam::Vec3>()
        / table.remaining.len() as f32;
    cameras_around(camera, centre, views)
}

/// A camera looking the way `camera` looks, moved along its axis to frame the boxes of the
/// shoes still on the table (their bounding sphere fills the narrower field of view, with a
/// margin), aimed at their centre.
pub fn framing_camera(camera: &Camera, table: &Table, scene: &FallingScene) -> Result<Camera> {
    let boxes: Vec<(glam::Vec3, f32)> = table
        .remaining
        .iter()
        .map(|&i| {
            let half = scene.objects[i].volume.bounding_half_extents();
            (table.poses[i].translation(), half.length())
        })
        .collect();
    frame_spheres(camera, &boxes)
}

/// [`framing_camera`] for spheres (centre, radius); `camera` itself when there are none.
fn frame_spheres(camera: &Camera, spheres: &[(glam::Vec3, f32)]) -> Result<Camera> {
    if spheres.is_empty() {
        return Ok(*camera);
    }
    let centre = spheres.iter().map(|s| s.0).sum::<glam::Vec3>() / spheres.len() as f32;
    let radius = spheres
        .iter()
        .map(|(c, r)| c.distance(centre) + r)
        .fold(0.0_f32, f32::max);
    let k = camera.intrinsics;
    let half_fov = (0.5 * k.width as f32 / k.fx)
        .atan()
        .min((0.5 * k.height as f32 / k.fy).atan());
    let distance = 1.1 * radius / half_fov.sin();
    let rotation = camera.camera_to_world.rotation();
    let forward = rotation * glam::Vec3::NEG_Z;
    let up = rotation * glam::Vec3::Y;
    Camera::look_at(k, centre - forward * distance, centre, up)
}

/// Photograph the table from `cameras` (kept as `photos/<scene>/<name>[_camera_<k>].png`
/// under `out`) and fit the shoes any camera sees again, from their latents, with `fit`; one
/// knocked out of every view keeps its latent. The fit's last PSNR, if any shoe was seen.
#[allow(clippy::too_many_arguments)]
fn refit_table(
    model: &Model,
    meshes: &[Arc<crate::mesh::TriMesh>],
    table: &mut Table,
    scene: &FallingScene,
    cameras: &[Camera],
    fit_config: &FitConfig,
    spp: u32,
    out: Option<(&Path, &str)>,
) -> Result<Option<f64>> {
    let views: Vec<FitView> = cameras
        .iter()
        .map(|c| photograph(meshes, table, scene, c, spp))
        .collect();
    if let Some((out, name)) = out {
        for (k, view) in views.iter().enumerate() {
            let camera = if k == 0 {
                String::new()
            } else {
                format!("_camera_{k}")
            };
            let path = out
                .join("photos")
                .join(&scene.id)
                .join(format!("{name}{camera}.png"));
            let image = &view.image;
            crate::render::image::save_rgba8(
                &path,
                image.width,
                image.height,
                image.rgba.concat(),
            )?;
        }
    }
    let (seen, volumes): (Vec<usize>, Vec<PlacedVolume>) = table
        .remaining
        .iter()
        .map(|&i| {
            (
                i,
                PlacedVolume::new(table.poses[i], scene.objects[i].volume),
            )
        })
        .filter(|(_, v)| {
            cameras
                .iter()
                .any(|c| !pixels_hitting(c, std::slice::from_ref(v)).is_empty())
        })
        .unzip();
    if seen.is_empty() {
        return Ok(None);
    }
    let refit = fit(
        model,
        &volumes,
        &table.warm_start(&seen),
        &views,
        fit_config,
        &|_, _| true,
    )?;
    for (&i, z) in seen.iter().zip(refit.latents) {
        table.latents[i] = z;
    }
    Ok(refit.psnr.last().copied())
}

/// A photograph of the shoes on the table from `camera`, with its instance mask.
fn photograph(
    meshes: &[Arc<crate::mesh::TriMesh>],
    table: &Table,
    scene: &FallingScene,
    camera: &Camera,
    spp: u32,
) -> FitView {
    let gt = GtScene {
        instances: table
            .remaining
            .iter()
            .map(|&i| Instance::new(meshes[i].clone(), table.poses[i]))
            .collect(),
        ground: Some(Ground {
            height: scene.ground_height,
            color: scene.ground_color,
        }),
        lighting: Lighting::default(),
    };
    let image = gt.render(camera, spp);
    FitView {
        camera: *camera,
        mask: Some(image.instance.iter().map(|&k| k.min(255) as u8).collect()),
        image: TargetImage {
            width: image.width,
            height: image.height,
            rgba: image.rgba8(),
        },
    }
}

/// Clear one scene.
#[allow(clippy::too_many_arguments)]
fn clear_scene(
    model: &Model,
    dataset: &Path,
    scene: &FallingScene,
    gripper: &Gripper,
    clouds: &GripperClouds,
    config: &ClearConfig,
    out: Option<&Path>,
) -> Result<SceneClearing> {
    let dir = scene_dir(dataset, &scene.id);
    let camera = Transforms::load(dir.join("transforms.json"))?
        .frames
        .first()
        .map(|f| f.camera)
        .ok_or_else(|| Error::invalid("frames", format!("{} has no views", dir.display())))?;
    let truth: Vec<GraspObject> = true_objects(dataset, scene)?
        .into_iter()
        .map(|(o, _)| o)
        .collect();
    let meshes = scene
        .objects
        .iter()
        .map(|o| {
            let (mesh, _) =
                object_dir_parts(&crate::data::dataset::object_dir(dataset, &o.object))?;
            Ok(Arc::new(mesh))
        })
        .collect::<Result<Vec<_>>>()?;
    // The fit starts from the mean training latent (a shoe no camera sees keeps it).
    let mut table = Table {
        remaining: (0..scene.objects.len()).collect(),
        poses: scene.objects.iter().map(|o| o.pose).collect(),
        latents: initial_latents(model, scene.objects.len(), FitMode::Latent, config.fit.seed),
    };
    table.latents = if config.views == 1 {
        scene_latents(model, dataset, scene, &config.fit, 1, out)?.0
    } else {
        let key = (
            model.radiance_fingerprint(),
            config.fit,
            config.views,
            config.spp,
        );
        crate::eval::cached(out, "fits/views", &scene.id, &key, || {
            let mut first = table.clone();
            let cameras = table_cameras(&camera, &table, config.views)?;
            let fit_config = FitConfig {
                mode: FitMode::Latent,
                ..config.fit
            };
            refit_table(
                model,
                &meshes,
                &mut first,
                scene,
                &cameras,
                &fit_config,
                config.spp,
                None,
            )?;
            Ok(first.latents)
        })?
    };
    let filter = FilterConfig {
        ground: Some(scene.ground_height),
        grid: None,
        ..config.filter.clone()
    };
    let decoder = CpuDecoder::new(&model.params);
    let mut picks = Vec::new();
    let rule = StopRule {
        failures_in_a_row: config.failures_in_a_row,
        present: scene.objects.len(),
    };
    let mut progress = Progress::default();
    while rule.goes_on(table.remaining.len(), progress) {
        let start = Instant::now();
        let mut looked_closer = false;
        let mut relaxed = false;
        let (on_table, proposals) = loop {
            let on_table = table.scene(scene)?;
            let judged_by = match config.relax_closed {
                Some(fraction) if relaxed => FilterConfig {
                    t_closed: filter.t_closed * fraction,
                    ..filter.clone()
                },
                _ => filter.clone(),
            };
            let proposals = propose_in_scene(
                &decoder,
                &on_table,
                gripper,
                &config.proposal,
                &config.method,
                Some((clouds, &judged_by)),
            )?;
            if !proposals.is_empty() {
                break (on_table, proposals);
            }
            if config.look_closer && !looked_closer {
                // No grasp on what the fits show: one closer look, a camera framing the shoes
                // left, fitted as a first fit is (warm-started), before giving up.
                looked_closer = true;
                let closer = framing_camera(&camera, &table, scene)?;
                let name = format!("closer_{}", picks.len() + 1);
                refit_table(
                    model,
                    &meshes,
                    &mut table,
                    scene,
                    &[closer],
                    &FitConfig {
                        mode: FitMode::Latent,
                        ..config.fit
                    },
                    config.spp,
                    out.map(|o| (o, name.as_str())),
                )?;
            } else if config.relax_closed.is_some() && !relaxed {
                // Every candidate may have been refused as holding nothing by a threshold set
                // on training latents, denser than one-view fits of a pile: plan once more
                // with a lower one.
                relaxed = true;
            } else {
                break (on_table, proposals);
            }
        };
        let plan_seconds = start.elapsed().as_secs_f64();
        if proposals.is_empty() {
            // Nothing to try, even after the closer look or the lower threshold (if taken).
            let why = why_no_grasp(
                &decoder,
                &on_table,
                gripper,
                clouds,
                &filter,
                &config.method,
            )?;
            picks.push(PickRecord {
                no_grasp: Some(why),
                picked: None,
                grasp: None,
                refused: false,
                refusals: 0,
                held: false,
                placed: false,
                seconds: plan_seconds,
                plan_seconds,
                physics_seconds: 0.0,
                refit_seconds: 0.0,
                refit_psnr: None,
                diagnosis: Diagnosis::default(),
                looked_closer,
                relaxed,
            });
            break;
        }
        let present: Vec<(GraspObject, Pose)> = table
            .remaining
            .iter()
            .map(|&i| (truth[i].clone(), table.poses[i]))
            .collect();
        // Down the ranking past the grasps whose open hand would meet a shoe on the way in
        // (nothing moves for those), as an arm's planner takes the next grasp it can reach.
        let mut refusals = 0;
        let (best, outcome) = loop {
            let best = &proposals[refusals];
            let outcome = pick_and_place(
                gripper,
                &present,
                best.object,
                &best.grasp,
                &Place::Bin(config.bin),
                scene.ground_height,
                &config.pick,
            )?;
            if !outcome.collided_open || refusals + 1 == proposals.len() {
                break (best, outcome);
            }
            refusals += 1;
        };
        let picked = table.remaining[best.object];
        let physics_seconds = start.elapsed().as_secs_f64() - plan_seconds;
        table.after_pick(picked, outcome.placed, &outcome.final_poses);
        progress.record(outcome.placed);
        let refit_psnr = if table.remaining.is_empty() {
            None
        } else {
            let cameras = table_cameras(&camera, &table, config.views)?;
            let name = format!("after_pick_{}", picks.len() + 1);
            refit_table(
                model,
                &meshes,
                &mut table,
                scene,
                &cameras,
                &FitConfig {
                    mode: FitMode::Latent,
                    epochs: config.refit_epochs,
                    lr_latent: config.refit_lr.unwrap_or(config.fit.lr_latent),
                    ..config.fit
                },
                config.spp,
                out.map(|o| (o, name.as_str())),
            )?
        };
        let seconds = start.elapsed().as_secs_f64();
        picks.push(PickRecord {
            picked: Some(picked),
            grasp: Some(best.grasp),
            refused: outcome.collided_open,
            refusals,
            held: outcome.held,
            placed: outcome.placed,
            seconds,
            plan_seconds,
            physics_seconds,
            refit_seconds: seconds - plan_seconds - physics_seconds,
            refit_psnr,
            diagnosis: outcome.diagnosis,
            no_grasp: None,
            looked_closer,
            relaxed,
        });
    }
    Ok(SceneClearing {
        scene: scene.id.clone(),
        present: scene.objects.len(),
        cleared: scene.objects.len() - table.remaining.len(),
        picks,
    })
}

/// Everything `eval clear` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClearReport {
    /// The settings it ran with.
    pub config: ClearConfig,
    /// Every scene's clearing.
    pub scenes: Vec<SceneClearing>,
}

/// Clear every falling scene (the first `max_scenes`); with `out`, finished scenes are kept
/// and a rerun skips them.
pub fn evaluate_clearing(
    model: &Model,
    dataset: &Path,
    gripper: &Gripper,
    config: &ClearConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<ClearReport> {
    config.validate()?;
    let clouds = GripperClouds::sample(gripper, &config.filter)?;
    let job = PhysicsJob {
        job: "eval clear",
        dataset,
        max: config.max_scenes,
        out,
        kind: "clearings",
    };
    let key = (config.cache_key(), model.fingerprint());
    let scenes = job.run(key, gripper, progress, |scene| {
        clear_scene(model, dataset, scene, gripper, &clouds, config, out)
    })?;
    Ok(ClearReport {
        config: config.clone(),
        scenes,
    })
}

impl ClearReport {
    /// The report as Markdown: the totals, then a row per scene.
    pub fn markdown(&self) -> String {
        let present: usize = self.scenes.iter().map(|s| s.present).sum();
        let cleared: usize = self.scenes.iter().map(|s| s.cleared).sum();
        let picks: Vec<&PickRecord> = self.scenes.iter().flat_map(|s| &s.picks).collect();
        let seconds: f64 = picks.iter().map(|p| p.seconds).sum();
        let mean = |f: &dyn Fn(&PickRecord) -> f64| {
            picks.iter().map(|p| f(p)).sum::<f64>() / picks.len().max(1) as f64
        };
        // A record of no grasp proposed is not a pick.
        let executed = picks.iter().filter(|p| p.picked.is_some()).count();
        let mut md = format!(
            "Clearing {} falling scenes into a bin: the best grasp over the shoes on the table \
             ({}, the shoes fitted jointly; refits warm-started, {} epochs) executed \
             as a pick and place with every shoe present, until the table is empty or {} picks \
             in a row fail.\n\n\
             | shoes cleared | picks per cleared shoe | time per pick (planning / physics / \
             photograph and refit) |\n|---|---|---|\n\
             | {cleared} of {present} ({:.1} %) | {} | {:.1} s ({:.1} / {:.1} / {:.1} s) |\n\n\
             | scene | shoes | cleared | picks (shoe: held, placed) |\n|---|---|---|---|\n",
            self.scenes.len(),
            if self.config.views == 1 {
                "one photograph".to_string()
            } else {
                format!(
                    "{} photographs from cameras around the table",
                    self.config.views
                )
            },
            self.config.refit_epochs,
            self.config.failures_in_a_row,
            100.0 * cleared as f64 / present.max(1) as f64,
            picks_per_cleared(executed, cleared).map_or("–".to_string(), |x| format!("{x:.2}")),
            seconds / picks.len().max(1) as f64,
            mean(&|p| p.plan_seconds),
            mean(&|p| p.physics_seconds),
            mean(&|p| p.refit_seconds),
        );
        for s in &self.scenes {
            let picks: Vec<String> = s
                .picks
                .iter()
                .map(|p| match p.picked {
                    Some(i) => format!(
                        "{i}: {}",
                        pick_words(
                            verdict(p.refused, p.held, p.placed, false),
                            &p.diagnosis,
                            p.refusals
                        )
                    ),
                    None => match &p.no_grasp {
                        Some(why) => format!("no grasp ({})", why.describe()),
                        None => "no grasp".into(),
                    },
                })
                .collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                s.scene,
                s.present,
                s.cleared,
                picks.join("; ")
            );
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cameras around the table stand at the first one's height and distance from the
    /// target, evenly turned about it, each looking at it.
    #[test]
    fn cameras_around_the_table_look_at_the_target() {
        use glam::Vec3;
        let k = crate::camera::Intrinsics::from_fov_x(32, 32, 0.7).unwrap();
        let first = Camera::look_at(k, Vec3::new(0.6, 0.3, 0.8), Vec3::ZERO, Vec3::Z).unwrap();
        let target = Vec3::new(0.1, -0.05, 0.0);
        let eye = |c: &Camera| c.camera_to_world.translation();
        let flat = |v: Vec3| Vec3::new(v.x, v.y, 0.0);
        let cameras = cameras_around(&first, target, 4).unwrap();
        for (k, c) in cameras.iter().enumerate() {
            assert!((eye(c).z - eye(&first).z).abs() < 1e-5);
            assert!((eye(c).distance(target) - eye(&first).length()).abs() < 1e-5);
            let forward = c.camera_to_world.rotation() * Vec3::NEG_Z;
            assert!(
                forward.cross((target - eye(c)).normalize()).length() < 1e-5,
                "{k}"
            );
            let turned = flat(eye(&first)).angle_between(flat(eye(c) - target));
            let expected = std::f32::consts::FRAC_PI_2 * k.min(4 - k) as f32;
            assert!((turned - expected).abs() < 1e-4, "{k}: {turned}");
        }
        let level = Camera::look_at(k, Vec3::new(1.0, 0.0, 0.0), Vec3::ZERO, Vec3::Z).unwrap();
        assert!(cameras_around(&level, Vec3::ZERO, 2).is_err());
    }

    /// The closer look keeps the camera's direction and frames every shoe's box: each sphere
    /// lies in front of the camera and inside its field of view, and the widest one nearly
    /// touches its edge.
    #[test]
    fn the_framing_camera_keeps_its_direction_and_sees_every_box_whole() {
        use glam::Vec3;
        let k = crate::camera::Intrinsics::from_fov_x(64, 48, 0.9).unwrap();
        let first = Camera::look_at(k, Vec3::new(0.9, 0.4, 1.2), Vec3::ZERO, Vec3::Z).unwrap();
        let spheres = [
            (Vec3::new(0.3, 0.1, 0.05), 0.15),
            (Vec3::new(0.45, -0.2, 0.05), 0.12),
        ];
        let closer = frame_spheres(&first, &spheres).unwrap();
        let axis = |c: &Camera| c.camera_to_world.rotation() * Vec3::NEG_Z;
        assert!(axis(&closer).distance(axis(&first)) < 1e-5);
        let world_to_camera = closer.camera_to_world.inverse();
        // The tangent half-angle of each sphere off the axis, against the narrower half-field.
        let half_fov = (0.5 * 48.0 / k.fy).atan();
        let mut widest = 0.0_f32;
        for (c, r) in spheres {
            let p = world_to_camera.transform_point(c);
            assert!(-p.z > r, "in front: {p}");
            let off_axis = (p.x.hypot(p.y) / -p.z).atan() + (r / p.length()).asin();
            assert!(off_axis < half_fov, "{off_axis} < {half_fov}");
            widest = widest.max(off_axis);
        }
        assert!(
            widest > 0.7 * half_fov,
            "framed tightly: {widest} of {half_fov}"
        );
        assert_eq!(frame_spheres(&first, &[]).unwrap(), first);
    }

    /// A clearing stops on an empty table, after the failures in a row (a placed pick resets
    /// them), and at twice as many picks as objects.
    #[test]
    fn the_stop_rule_ends_on_an_empty_table_failures_in_a_row_or_too_many_picks() {
        let rule = StopRule {
            failures_in_a_row: 2,
            present: 2,
        };
        let mut progress = Progress::default();
        assert!(rule.goes_on(2, progress));
        assert!(!rule.goes_on(0, progress));
        progress.record(false);
        assert!(rule.goes_on(2, progress));
        progress.record(true);
        assert_eq!(
            progress,
            Progress {
                picks: 2,
                failures: 0
            }
        );
        progress.record(false);
        assert!(rule.goes_on(1, progress));
        progress.record(false);
        assert!(!rule.goes_on(1, progress), "two failures in a row");
        let busy = Progress {
            picks: 4,
            failures: 0,
        };
        assert!(!rule.goes_on(1, busy), "twice as many picks as objects");
        assert_eq!(
            verdict(true, true, true, true),
            "refused (the open hand met something)"
        );
        assert_eq!(verdict(false, true, false, false), "held, not placed");
        assert_eq!(
            verdict(false, false, false, true),
            "dropped (held in the trial alone)"
        );
        let struck = Diagnosis {
            approach_push: 0.023,
            close_push: 0.0,
            lost_after: Some(crate::grasp::pick_place::Phase::Lift),
        };
        assert_eq!(
            pick_words("dropped", &struck, 2),
            "dropped: struck on the approach (23 mm), slipped in the lift (2 refused before)"
        );
        assert_eq!(pick_words("placed", &Diagnosis::default(), 0), "placed");
        assert_eq!(picks_per_cleared(3, 0), None);
        assert_eq!(picks_per_cleared(3, 2), Some(1.5));
    }

    #[test]
    fn a_placed_shoe_leaves_the_table_and_the_refit_starts_from_the_latents_before() {
        let pose = |x: f32| Pose::from_translation(glam::Vec3::new(x, 0.0, 0.05)).unwrap();
        let mut table = Table {
            remaining: vec![0, 1, 2],
            poses: vec![pose(0.0), pose(0.2), pose(0.4)],
            latents: vec![vec![0.0; 4], vec![1.0; 4], vec![2.0; 4]],
        };
        // A missed pick bumps shoe 2 but leaves everything on the table.
        table.after_pick(1, false, &[pose(0.0), pose(0.2), pose(0.45)]);
        assert_eq!(table.remaining, vec![0, 1, 2]);
        assert_eq!(table.poses[2], pose(0.45));
        // A placed one is gone; the refit starts from the others' latents, in order.
        table.after_pick(1, true, &[pose(0.01), pose(-0.7), pose(0.45)]);
        assert_eq!(table.remaining, vec![0, 2]);
        assert_eq!(table.poses[0], pose(0.01));
        assert_eq!(
            table.warm_start(&table.remaining),
            vec![vec![0.0; 4], vec![2.0; 4]]
        );
    }
}
