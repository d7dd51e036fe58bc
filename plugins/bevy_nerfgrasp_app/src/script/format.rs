//! The scene-script format: RON, read through serde. Positions are metres in the core's Z-up
//! world (the table is the plane z = 0), angles are degrees. Input paths are relative to the
//! script's folder, output files to the run's output folder.
//!
//! Every number is checked as it is parsed, so that the error has its line and column: RON
//! reads `inf` and `NaN`, which are refused; sizes and distances must be positive; counts that
//! size work (image size, grids, trials, proposals) have caps.

use std::path::{Path, PathBuf};

use nerfgrasp::grasp::rehearsal::RehearsalConfig;
use nerfgrasp::grasp::{MAX_PROPOSAL_GRID, MAX_TRIALS};
use nerfgrasp::occupancy::MAX_GRID_RESOLUTION;
use serde::Deserialize;

/// A whole script: what is in the scene, where the cameras stand, and what to do.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// Pre-trained model folder; the shipped shoe model when absent.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// The hand every grasp of the script uses; the project's 8 cm parallel-jaw gripper when
    /// absent.
    #[serde(default)]
    pub gripper: Option<GripperChoice>,
    /// Width and height of every camera's images.
    #[serde(
        default = "default_image_size",
        deserialize_with = "checked::image_side"
    )]
    pub image_size: u32,
    /// The scene's objects.
    pub objects: Vec<ObjectSpec>,
    /// An open box standing on the table: in photographs, and a place to put objects.
    #[serde(default)]
    pub bin: Option<BinSpec>,
    /// The cameras, by name.
    #[serde(default)]
    pub cameras: Vec<CameraSpec>,
    /// What to do, in order.
    pub commands: Vec<Command>,
}

fn default_image_size() -> u32 {
    128
}

/// Which parallel-jaw hand a script grasps with.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum GripperChoice {
    /// One of the project's grippers by its opening in centimetres (8, 6 or 14), built in.
    Shipped(#[serde(deserialize_with = "checked::shipped_opening")] u32),
    /// A URDF, relative to the script, with the project's link and joint names (`hand`,
    /// `left_finger_joint`, `right_finger_joint`, `tcp`).
    File(PathBuf),
}

/// How many candidates a rehearsal tries on each fitted shape, and in how many trials.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RehearsalSize {
    /// The best candidates of each object rehearsed.
    #[serde(
        default = "rehearsal_default::proposals",
        deserialize_with = "checked::rehearsal_count"
    )]
    pub proposals: usize,
    /// Perturbed trials of each.
    #[serde(
        default = "rehearsal_default::trials",
        deserialize_with = "checked::rehearsal_count"
    )]
    pub trials: usize,
    /// Candidates rehearsed in a second round on an object left with fewer good places than
    /// asked for (0: none).
    #[serde(
        default = "rehearsal_default::extra",
        deserialize_with = "checked::rehearsal_extra"
    )]
    pub extra: usize,
}

impl RehearsalSize {
    /// The rehearsal of this size, the other settings the default's.
    pub fn config(&self) -> RehearsalConfig {
        RehearsalConfig {
            proposals: self.proposals,
            trials: self.trials,
            extra: self.extra,
            ..RehearsalConfig::default()
        }
    }
}

mod rehearsal_default {
    use nerfgrasp::grasp::rehearsal::RehearsalConfig;

    pub fn proposals() -> usize {
        RehearsalConfig::default().proposals
    }

    pub fn trials() -> usize {
        RehearsalConfig::default().trials
    }

    pub fn extra() -> usize {
        RehearsalConfig::default().extra
    }
}

/// One object of the scene.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// The object's name, as commands call it.
    pub name: String,
    /// Where its latent (and true shape) comes from.
    pub from: Source,
    /// Where it stands; a saved object keeps its saved pose when this is absent, the others
    /// stand upright on the table at the origin.
    #[serde(default)]
    pub at: Option<Placement>,
}

/// Where an object's latent code (and, where there is one, its true shape) comes from.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Source {
    /// A procedurally generated shoe the model never saw (shape seed and index, as
    /// `dataset shoes --seed`): its true shape is known, its latent starts at the model's mean
    /// until a `Fit` command fits it.
    Shoe {
        /// The generator's seed.
        seed: u64,
        /// The shoe's index.
        index: usize,
    },
    /// Object `id` of a dataset folder: its true shape, and its latent from the model's table
    /// when the model was trained on it (else the mean).
    Dataset {
        /// The dataset folder, relative to the script.
        path: PathBuf,
        /// The object's id.
        id: String,
    },
    /// An object of a scene file written by `Save` (or `nerfgrasp fit`): its latent, volume
    /// and pose. It has no true shape.
    Saved {
        /// The scene file, relative to the script.
        path: PathBuf,
        /// The object's name in it.
        object: String,
    },
    /// A box of one colour (red, green, blue in 0..=1), its true shape exact: for scenes whose
    /// physics must be plain, such as tests. Its latent starts at the model's mean.
    Cuboid {
        /// Half the box's size along x, y and z, metres.
        #[serde(deserialize_with = "checked::positive_triple")]
        half_extents: [f32; 3],
        /// Its colour, RGB in 0..=1.
        #[serde(deserialize_with = "checked::unit_triple")]
        color: [f32; 3],
    },
}

/// An open box on the table, axis-aligned: inner size (x, y), wall height and thickness.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BinSpec {
    /// Centre of the bin (x, y) on the table, metres.
    #[serde(deserialize_with = "checked::finite_pair")]
    pub centre: [f32; 2],
    /// Inner length and width (x, y), metres.
    #[serde(deserialize_with = "checked::positive_pair")]
    pub inner_size: [f32; 2],
    #[serde(
        default = "default_wall_height",
        deserialize_with = "checked::positive"
    )]
    /// Height of the walls, metres (default 6 cm).
    pub wall_height: f32,
    #[serde(
        default = "default_wall_thickness",
        deserialize_with = "checked::positive"
    )]
    /// Thickness of the walls, metres (default 1 cm).
    pub wall_thickness: f32,
}

fn default_wall_height() -> f32 {
    0.06
}

fn default_wall_thickness() -> f32 {
    0.01
}

impl BinSpec {
    /// The bin as the core describes it.
    pub fn bin(&self) -> nerfgrasp::grasp::pick_place::Bin {
        nerfgrasp::grasp::pick_place::Bin {
            centre: self.centre,
            inner_half: [self.inner_size[0] / 2.0, self.inner_size[1] / 2.0],
            wall_height: self.wall_height,
            wall_thickness: self.wall_thickness,
        }
    }
}

/// Where `ExecuteGrasp` sets an object down.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub enum PlaceSpec {
    /// A spot (x, y) on the table.
    Spot(#[serde(deserialize_with = "checked::finite_pair")] [f32; 2]),
    /// Inside the script's bin.
    Bin,
}

/// A pose on or above the table: position and a turn about the vertical.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// Position of the object's centre, metres.
    #[serde(deserialize_with = "checked::finite_triple")]
    pub position: [f32; 3],
    /// Turn about the vertical, degrees.
    #[serde(default, deserialize_with = "checked::finite")]
    pub yaw: f32,
}

/// A camera, by name.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum CameraSpec {
    /// On a sphere around `target`: azimuth from +X towards +Y, elevation above the table.
    Orbit {
        /// The camera's name, as commands call it.
        name: String,
        /// Azimuth from +X towards +Y, degrees.
        #[serde(deserialize_with = "checked::finite")]
        azimuth: f32,
        /// Elevation above the table, degrees.
        #[serde(deserialize_with = "checked::finite")]
        elevation: f32,
        /// Distance from `target`, metres.
        #[serde(deserialize_with = "checked::positive")]
        distance: f32,
        /// The point looked at, metres (default the origin).
        #[serde(default, deserialize_with = "checked::finite_triple")]
        target: [f32; 3],
    },
    /// At `eye`, looking at `target`, Z up.
    LookAt {
        /// The camera's name, as commands call it.
        name: String,
        /// The camera's position, metres.
        #[serde(deserialize_with = "checked::finite_triple")]
        eye: [f32; 3],
        /// The point looked at, metres.
        #[serde(deserialize_with = "checked::finite_triple")]
        target: [f32; 3],
    },
}

impl CameraSpec {
    /// The camera's name.
    pub fn name(&self) -> &str {
        match self {
            CameraSpec::Orbit { name, .. } | CameraSpec::LookAt { name, .. } => name,
        }
    }
}

/// What `Export` writes.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum ExportKind {
    /// Marching cubes on a density grid of `resolution`³ per scene box (`.obj` or `.ply`).
    Mesh {
        /// Grid points along each side.
        #[serde(deserialize_with = "checked::grid_resolution")]
        resolution: usize,
    },
    /// Occupancy `.npy` (plus its `.json`) on a `resolution`³ grid.
    Voxels {
        /// Grid points along each side.
        #[serde(deserialize_with = "checked::grid_resolution")]
        resolution: usize,
    },
    /// The expected-depth points of a camera's render, as a `.ply`.
    Points {
        /// The camera whose render gives the points.
        camera: String,
    },
}

/// One step of the session, run in order.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Command {
    /// Drop objects (all, when empty) from where they are onto the table in physics, on their
    /// true shapes, until they rest.
    Drop {
        /// The objects dropped, by name (all when empty).
        #[serde(default)]
        objects: Vec<String>,
    },
    /// Ray-trace what the camera sees of the true objects and the table (with shadows) and
    /// save it; `Fit` uses the latest photograph of its camera.
    Photograph {
        /// The camera's name.
        camera: String,
        /// The image file written, relative to the output folder.
        file: String,
    },
    /// Fit the latents of `objects` jointly from the camera's latest photograph, or from an
    /// image file (relative to the script) taken from that camera.
    Fit {
        /// The camera the image was taken from.
        camera: String,
        /// The objects fitted, by name.
        objects: Vec<String>,
        /// An image file to fit instead of the latest photograph, relative to the script.
        #[serde(default)]
        image: Option<PathBuf>,
        /// Epochs of the fit (`None`: the fit's default).
        #[serde(default, deserialize_with = "checked::some_epochs")]
        epochs: Option<usize>,
    },
    /// Put an object at a position, keeping its orientation.
    Move {
        /// The object's name.
        object: String,
        /// Where its centre goes, metres.
        #[serde(deserialize_with = "checked::finite_triple")]
        to: [f32; 3],
    },
    /// Turn an object about the vertical through its centre.
    Rotate {
        /// The object's name.
        object: String,
        /// The turn, degrees.
        #[serde(deserialize_with = "checked::finite")]
        yaw: f32,
    },
    /// Stand an object upright with its box on the table at (x, y), turned by `yaw`.
    PlaceOnTable {
        /// The object's name.
        object: String,
        /// Where its box stands on the table (x, y), metres.
        #[serde(deserialize_with = "checked::finite_pair")]
        at: [f32; 2],
        /// Its turn about the vertical, degrees.
        #[serde(default, deserialize_with = "checked::finite")]
        yaw: f32,
    },
    /// A copy of an object (latent, volume, true shape) under a new name, moved by `offset`.
    Duplicate {
        /// The object copied.
        object: String,
        /// The copy's name.
        name: String,
        /// How far the copy is moved from the original, metres.
        #[serde(default, deserialize_with = "checked::finite_triple")]
        offset: [f32; 3],
    },
    /// Take an object out of the scene.
    Remove {
        /// The object's name.
        object: String,
    },
    /// Exchange two objects' latents: each takes the other's appearance and shape.
    SwapLatents {
        /// One object's name.
        a: String,
        /// The other object's name.
        b: String,
    },
    /// The neural render of the scene from a camera: colour, and depth when named; with
    /// `shadows`, on the table with the objects' shadows under the photographs' light.
    Render {
        /// The camera's name.
        camera: String,
        /// The colour image written, relative to the output folder.
        rgb: String,
        /// The depth image written, relative to the output folder (`None`: none).
        #[serde(default)]
        depth: Option<String>,
        /// Draw the table and the objects' shadows on it.
        #[serde(default)]
        shadows: bool,
    },
    /// Render the scene from a camera and score it against the ray-traced truth of the same
    /// configuration (objects only, over white): PSNR, SSIM, LPIPS in the summary.
    Score {
        /// The camera's name.
        camera: String,
        /// Also save the truth render under this name, relative to the output folder.
        #[serde(default)]
        truth: Option<String>,
    },
    /// A 3D output of the whole scene.
    Export {
        /// What is written.
        kind: ExportKind,
        /// The file written, relative to the output folder.
        file: String,
    },
    /// Grasp proposals over every object, collision-filtered against all of them and the table;
    /// each at least `min_separation` metres from the better ones on its object.
    ProposeGrasps {
        /// Proposals wanted over all objects (default 5).
        #[serde(default = "default_top_k", deserialize_with = "checked::top_k")]
        top_k: usize,
        /// Least distance between the tool centres of one object's proposals, metres.
        #[serde(default, deserialize_with = "checked::non_negative")]
        min_separation: f32,
        /// Write the proposals as JSON under this name, relative to the output folder.
        #[serde(default)]
        file: Option<String>,
    },
    /// Execute the `rank`-th grasp of the latest proposals in physics on its object's true
    /// shape, and score it over `trials` perturbed trials; with `place`, also pick the object
    /// up and set it down on a spot of the table or in the bin, among all the objects there.
    ExecuteGrasp {
        /// Which proposal, from 0 (the best).
        #[serde(default, deserialize_with = "checked::rank")]
        rank: usize,
        /// Perturbed trials for the score (default 50).
        #[serde(default = "default_trials", deserialize_with = "checked::trials")]
        trials: usize,
        /// Also pick the object up and set it down there.
        #[serde(default)]
        place: Option<PlaceSpec>,
        /// Try up to this many proposals, from `rank` down the list, until one holds (with
        /// `place`: until one is carried), as a robot tries its next grasp after a miss.
        #[serde(default = "one", deserialize_with = "checked::attempts")]
        attempts: usize,
    },
    /// Clear the table into the script's bin, pick after pick: the best grasp over the
    /// objects still on the table (surface candidates ranked by Φ, filtered against every
    /// object and the table) is carried into the bin with every object present; then the
    /// table is photographed again from `camera`, the objects left on it are fitted again
    /// from their latents for `epochs`, and the next pick is planned, until the table is
    /// empty, `failures` picks in a row fail or twice as many picks as objects were made.
    /// The first pick plans from the latents as they are: `Fit` the objects before.
    ClearTable {
        /// The camera that photographs the table after each pick.
        camera: String,
        /// The objects on the table (every object with a true shape when empty).
        #[serde(default)]
        objects: Vec<String>,
        /// Epochs of each refit (default 10).
        #[serde(default = "default_refit_epochs", deserialize_with = "checked::epochs")]
        epochs: usize,
        /// Failed picks in a row that stop the clearing (default 2).
        #[serde(default = "two", deserialize_with = "checked::attempts")]
        failures: usize,
        /// A folder for the photographs taken after each pick (`after_pick_<k>.png`).
        #[serde(default)]
        photos: Option<String>,
        /// Rehearse the best candidates on the fitted shapes before picking (the `grasp`
        /// command's default method) instead of taking Φ's best that passes the filter.
        #[serde(default)]
        rehearse: bool,
        /// How much `rehearse` tries (default: the `grasp` command's, 64 candidates an object
        /// and 64 more where few held, 16 trials each); a smaller rehearsal plans faster.
        #[serde(default)]
        rehearsal: Option<RehearsalSize>,
    },
    /// Write the scene (objects with poses, volumes, latents) as a scene file that `Saved`
    /// objects, `nerfgrasp render` and `nerfgrasp grasp` load.
    Save {
        /// The scene file written, relative to the output folder.
        file: String,
    },
}

fn default_top_k() -> usize {
    5
}

fn default_trials() -> usize {
    50
}

fn one() -> usize {
    1
}

fn two() -> usize {
    2
}

/// Epochs of each warm-started refit of a clearing (as `eval clear`'s).
fn default_refit_epochs() -> usize {
    10
}

impl Command {
    /// The command's name, as written in scripts.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Drop { .. } => "Drop",
            Command::Photograph { .. } => "Photograph",
            Command::Fit { .. } => "Fit",
            Command::Move { .. } => "Move",
            Command::Rotate { .. } => "Rotate",
            Command::PlaceOnTable { .. } => "PlaceOnTable",
            Command::Duplicate { .. } => "Duplicate",
            Command::Remove { .. } => "Remove",
            Command::SwapLatents { .. } => "SwapLatents",
            Command::Render { .. } => "Render",
            Command::Score { .. } => "Score",
            Command::Export { .. } => "Export",
            Command::ProposeGrasps { .. } => "ProposeGrasps",
            Command::ExecuteGrasp { .. } => "ExecuteGrasp",
            Command::ClearTable { .. } => "ClearTable",
            Command::Save { .. } => "Save",
        }
    }
}

/// What every script may be asked to shrink to, for quick runs and CI.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// A model folder instead of the script's.
    pub model: Option<PathBuf>,
    /// A gripper URDF instead of the script's (the project's by their checkout paths).
    pub gripper: Option<PathBuf>,
    /// Width and height of every camera's images instead of the script's.
    pub image_size: Option<u32>,
    /// Epochs of every fit and refit instead of the script's.
    pub epochs: Option<usize>,
    /// Perturbed trials of every `ExecuteGrasp` instead of the script's.
    pub trials: Option<usize>,
    /// Grasp proposal grid resolution.
    pub grasp_grid: Option<usize>,
}

impl Overrides {
    /// Refuse overrides past the caps the script's own values have (they come from flags or
    /// callers, not through the parser).
    pub fn validate(&self) -> nerfgrasp::Result<()> {
        if let Some(size) = self.image_size {
            nerfgrasp::camera::check_image_size(size, size)
                .map_err(|m| nerfgrasp::Error::invalid("image_size", m))?;
        }
        let max_epochs = nerfgrasp::train::fit::MAX_EPOCHS;
        if let Some(epochs) = self.epochs
            && !(1..=max_epochs).contains(&epochs)
        {
            return Err(nerfgrasp::Error::invalid(
                "epochs",
                format!("must be 1 to {max_epochs}, got {epochs}"),
            ));
        }
        if let Some(trials) = self.trials
            && trials > MAX_TRIALS
        {
            return Err(nerfgrasp::Error::invalid(
                "trials",
                format!("must be 0 to {MAX_TRIALS}, got {trials}"),
            ));
        }
        if let Some(grid) = self.grasp_grid
            && !(2..=MAX_PROPOSAL_GRID).contains(&grid)
        {
            return Err(nerfgrasp::Error::invalid(
                "grid",
                format!("must be 2 to {MAX_PROPOSAL_GRID}, got {grid}"),
            ));
        }
        Ok(())
    }
}

impl Script {
    /// Parse a script; errors name the file, line and column, the field (as
    /// `cameras[0].Orbit.distance`) and what was expected there.
    pub fn parse(path: &Path, text: &str) -> nerfgrasp::Result<Script> {
        let located = |e: ron::error::SpannedError, field: String| nerfgrasp::Error::Parse {
            path: path.to_path_buf(),
            line: e.span.start.line,
            column: e.span.start.col,
            field,
            message: e.code.to_string(),
        };
        let mut de = ron::Deserializer::from_str_with_options(text, &ron::Options::default())
            .map_err(|e| located(e, String::new()))?;
        let mut track = serde_path_to_error::Track::new();
        let parsed =
            Script::deserialize(serde_path_to_error::Deserializer::new(&mut de, &mut track));
        let script = match parsed {
            Ok(script) => script,
            Err(e) => {
                let field = track.path().to_string();
                let field = if field == "." { String::new() } else { field };
                return Err(located(de.span_error(e), field));
            }
        };
        de.end()
            .map_err(|e| located(de.span_error(e), String::new()))?;
        Ok(script)
    }
}

/// Most proposals a script may ask for, rank or try (`top_k`, `rank`, `attempts`).
pub const MAX_PROPOSALS: usize = 1000;

/// Numbers checked as they are parsed, so that the error carries the value's line and column.
mod checked {
    use serde::de::{Deserialize, Deserializer, Error};

    use super::{MAX_GRID_RESOLUTION, MAX_PROPOSALS, MAX_TRIALS};

    /// A finite number (RON also reads `inf` and `NaN`).
    struct Finite(f32);

    impl<'de> Deserialize<'de> for Finite {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let v = f32::deserialize(d)?;
            if v.is_finite() {
                Ok(Finite(v))
            } else {
                Err(D::Error::custom(format!(
                    "must be a finite number, got {v}"
                )))
            }
        }
    }

    /// A finite number above zero: a size or a distance.
    struct Positive(f32);

    impl<'de> Deserialize<'de> for Positive {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            let Finite(v) = Finite::deserialize(d)?;
            if v > 0.0 {
                Ok(Positive(v))
            } else {
                Err(D::Error::custom(format!("must be positive, got {v}")))
            }
        }
    }

    pub fn finite<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        Finite::deserialize(d).map(|v| v.0)
    }

    pub fn positive<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        Positive::deserialize(d).map(|v| v.0)
    }

    pub fn non_negative<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        let Finite(v) = Finite::deserialize(d)?;
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(D::Error::custom(format!("must be 0 or more, got {v}")))
        }
    }

    pub fn finite_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 2], D::Error> {
        <[Finite; 2]>::deserialize(d).map(|a| a.map(|v| v.0))
    }

    pub fn finite_triple<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
        <[Finite; 3]>::deserialize(d).map(|a| a.map(|v| v.0))
    }

    pub fn positive_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 2], D::Error> {
        <[Positive; 2]>::deserialize(d).map(|a| a.map(|v| v.0))
    }

    pub fn positive_triple<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
        <[Positive; 3]>::deserialize(d).map(|a| a.map(|v| v.0))
    }

    /// Three numbers in 0..=1: a colour.
    pub fn unit_triple<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 3], D::Error> {
        let v = finite_triple(d)?;
        match v.iter().find(|c| !(0.0..=1.0).contains(*c)) {
            Some(c) => Err(D::Error::custom(format!("must be 0 to 1, got {c}"))),
            None => Ok(v),
        }
    }

    /// The opening of one of the project's grippers.
    pub fn shipped_opening<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
        let cm = u32::deserialize(d)?;
        nerfgrasp::grasp::gripper::shipped_gripper(cm).map_err(D::Error::custom)?;
        Ok(cm)
    }

    /// A square image's side, within the camera caps.
    pub fn image_side<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
        let side = u32::deserialize(d)?;
        nerfgrasp::camera::check_image_size(side, side).map_err(D::Error::custom)?;
        Ok(side)
    }

    fn count<'de, D: Deserializer<'de>>(d: D, min: usize, max: usize) -> Result<usize, D::Error> {
        let v = usize::deserialize(d)?;
        if (min..=max).contains(&v) {
            Ok(v)
        } else {
            Err(D::Error::custom(format!("must be {min} to {max}, got {v}")))
        }
    }

    pub fn grid_resolution<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 2, MAX_GRID_RESOLUTION)
    }

    pub fn top_k<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 1, MAX_PROPOSALS)
    }

    pub fn rank<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 0, MAX_PROPOSALS - 1)
    }

    pub fn attempts<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 1, MAX_PROPOSALS)
    }

    pub fn epochs<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 1, nerfgrasp::train::fit::MAX_EPOCHS)
    }

    /// `Some(epochs)` or `None`, as serde reads an `Option` field.
    pub fn some_epochs<'de, D: Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
        struct Epochs(usize);
        impl<'de> Deserialize<'de> for Epochs {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                epochs(d).map(Epochs)
            }
        }
        Ok(Option::<Epochs>::deserialize(d)?.map(|e| e.0))
    }

    /// Perturbed trials (0: only the unperturbed one).
    pub fn trials<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 0, MAX_TRIALS)
    }

    pub fn rehearsal_count<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 1, nerfgrasp::grasp::rehearsal::MAX_REHEARSAL)
    }

    pub fn rehearsal_extra<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
        count(d, 0, nerfgrasp::grasp::rehearsal::MAX_REHEARSAL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"(
    objects: [
        (name: "a", from: Shoe(seed: 1000, index: 0)),
    ],
    cameras: [Orbit(name: "front", azimuth: 30.0, elevation: 35.0, distance: 0.8)],
    commands: [
        Photograph(camera: "front", file: "in.png"),
        Fit(camera: "front", objects: ["a"]),
    ],
)"#;

    #[test]
    fn a_script_parses_with_defaults() {
        let script = Script::parse(Path::new("s.ron"), SMALL).unwrap();
        assert_eq!(script.image_size, 128);
        assert_eq!(
            script.objects[0].from,
            Source::Shoe {
                seed: 1000,
                index: 0
            }
        );
        assert_eq!(script.cameras[0].name(), "front");
        assert_eq!(
            script.commands[1],
            Command::Fit {
                camera: "front".into(),
                objects: vec!["a".into()],
                image: None,
                epochs: None
            }
        );
    }

    #[test]
    fn a_malformed_script_names_the_line_and_column() {
        // Line 7, column 9: a command that does not exist.
        let bad = SMALL.replace("Photograph(camera", "Photgraph(camera");
        let message = Script::parse(Path::new("s.ron"), &bad)
            .unwrap_err()
            .to_string();
        assert!(message.starts_with("s.ron:7:9: "), "{message}");
        assert!(
            message.contains("expected one of `Drop`, `Photograph`"),
            "{message}"
        );
        assert!(message.contains("Photgraph"), "{message}");
        // A missing comma between fields, on line 5 after `azimuth: 30.0`.
        let bad = SMALL.replace("azimuth: 30.0,", "azimuth: 30.0");
        let message = Script::parse(Path::new("s.ron"), &bad)
            .unwrap_err()
            .to_string();
        assert!(message.starts_with("s.ron:5:"), "{message}");
    }

    const NUMBERS: &str = r#"(
    bin: Some((centre: (0.0, -0.6), inner_size: (0.4, 0.26))),
    objects: [(name: "a", from: Shoe(seed: 1000, index: 0)), (name: "b", from: Cuboid(half_extents: (0.03, 0.02, 0.02), color: (0.5, 0.5, 0.5)))],
    cameras: [Orbit(name: "front", azimuth: 30.0, elevation: 35.0, distance: 0.8)],
    commands: [
        Fit(camera: "front", objects: ["a"], image: Some("x.png"), epochs: Some(5)),
        ClearTable(camera: "front", epochs: 10, failures: 2, rehearse: true, rehearsal: Some((proposals: 16, trials: 8, extra: 0))),
        ProposeGrasps(top_k: 5, min_separation: 0.03),
        ExecuteGrasp(trials: 50, place: Some(Spot((0.1, 0.2))), attempts: 2),
        Export(kind: Mesh(resolution: 64), file: "m.obj"),
        Move(object: "a", to: (0.0, 0.0, 0.1)),
    ],
)"#;

    /// RON reads `inf` and `NaN`; a bin centre of NaN once panicked in the pick and place.
    /// Every number is checked as it is parsed: the error names the line and column of the
    /// value and its field.
    #[test]
    fn numbers_are_checked_where_they_are_written() {
        let parse = |text: &str| {
            Script::parse(Path::new("s.ron"), text)
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        parse(NUMBERS).unwrap();
        let e = parse(&NUMBERS.replace("(0.0, -0.6)", "(NaN, -0.6)")).unwrap_err();
        assert!(
            e.starts_with("s.ron:2:25: bin.centre[0]: must be a finite number, got NaN"),
            "{e}"
        );
        let e = parse(&NUMBERS.replace("distance: 0.8", "distance: inf")).unwrap_err();
        assert!(
            e.starts_with("s.ron:4:78: cameras[0]") && e.contains("distance: must be a finite"),
            "{e}"
        );
        for (from, to, field, message) in [
            (
                "(0.4, 0.26)",
                "(0.4, -0.26)",
                "bin.inner_size[1]",
                "must be positive",
            ),
            (
                "distance: 0.8",
                "distance: 0",
                "distance",
                "must be positive",
            ),
            ("azimuth: 30.0", "azimuth: -inf", "azimuth", "finite"),
            // 1e39 is past f32: it reads as infinity.
            ("(0.0, 0.0, 0.1)", "(0.0, 1e39, 0.1)", "to[1]", "finite"),
            ("(0.1, 0.2)", "(0.1, NaN)", "[1]", "finite"),
            (
                "min_separation: 0.03",
                "min_separation: -1",
                "min_separation",
                "0 or more",
            ),
            ("trials: 50", "trials: 100000000", "trials", "0 to 1000"),
            ("top_k: 5", "top_k: 0", "top_k", "1 to"),
            (
                "(0.03, 0.02, 0.02)",
                "(0.03, 0.0, 0.02)",
                "half_extents[1]",
                "must be positive",
            ),
            ("(0.5, 0.5, 0.5)", "(0.5, 1.5, 0.5)", "color", "0 to 1"),
            (
                "epochs: Some(5)",
                "epochs: Some(100000000000)",
                "epochs",
                "1 to 10000",
            ),
            ("epochs: 10", "epochs: 0", "epochs", "1 to 10000"),
            ("failures: 2", "failures: 0", "failures", "1 to"),
            ("proposals: 16", "proposals: 0", "proposals", "1 to 1000"),
            ("trials: 8", "trials: 5000", "trials", "1 to 1000"),
            ("extra: 0", "extra: 1001", "extra", "0 to 1000"),
            (
                "attempts: 2",
                "attempts: 18446744073709551615",
                "attempts",
                "1 to",
            ),
            ("trials: 50", "rank: 18446744073709551615", "rank", "0 to"),
            (
                "resolution: 64",
                "resolution: 100000",
                "resolution",
                "2 to 512",
            ),
        ] {
            let e = parse(&NUMBERS.replace(from, to)).unwrap_err();
            assert!(e.starts_with("s.ron:") && e.contains(field), "{to}: {e}");
            assert!(e.contains(message), "{to}: {e}");
        }
        let sized =
            |size: &str| NUMBERS.replacen("(\n", &format!("(\n    image_size: {size},\n"), 1);
        parse(&sized("256")).unwrap();
        for size in ["0", "100000", "8192"] {
            let e = parse(&sized(size)).unwrap_err();
            assert!(e.starts_with("s.ron:2:") && e.contains("image_size"), "{e}");
        } // A shipped gripper by its opening; one no shipped hand has names the line and field.
        let hand = |g: &str| NUMBERS.replacen("(\n", &format!("(\n    gripper: Some({g}),\n"), 1);
        let script = Script::parse(Path::new("s.ron"), &hand("Shipped(14)")).unwrap();
        assert_eq!(script.gripper, Some(GripperChoice::Shipped(14)));
        parse(&hand("File(\"hands/mine.urdf\")")).unwrap();
        let e = parse(&hand("Shipped(7)")).unwrap_err();
        assert!(e.starts_with("s.ron:2:") && e.contains("gripper"), "{e}");
        assert!(e.contains("8, 6 or 14"), "{e}");
    }

    #[test]
    fn overrides_are_bounded_like_the_script() {
        assert!(Overrides::default().validate().is_ok());
        for bad in [
            Overrides {
                image_size: Some(100_000),
                ..Overrides::default()
            },
            Overrides {
                trials: Some(MAX_TRIALS + 1),
                ..Overrides::default()
            },
            Overrides {
                grasp_grid: Some(MAX_PROPOSAL_GRID + 1),
                ..Overrides::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
