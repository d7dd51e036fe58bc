//! The scene-script format: RON, read through serde. Positions are metres in the core's Z-up
//! world (the table is the plane z = 0), angles are degrees. Input paths are relative to the
//! script's folder, output files to the run's output folder.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// A whole script: what is in the scene, where the cameras stand, and what to do.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Script {
    /// Pre-trained model folder; the shipped shoe model when absent.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Width and height of every camera's images.
    #[serde(default = "default_image_size")]
    pub image_size: u32,
    pub objects: Vec<ObjectSpec>,
    /// An open box standing on the table: in photographs, and a place to put objects.
    #[serde(default)]
    pub bin: Option<BinSpec>,
    #[serde(default)]
    pub cameras: Vec<CameraSpec>,
    pub commands: Vec<Command>,
}

fn default_image_size() -> u32 {
    128
}

/// One object of the scene.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    pub name: String,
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
    Shoe { seed: u64, index: usize },
    /// Object `id` of a dataset folder: its true shape, and its latent from the model's table
    /// when the model was trained on it (else the mean).
    Dataset { path: PathBuf, id: String },
    /// An object of a scene file written by `Save` (or `nerfgrasp fit`): its latent, volume
    /// and pose. It has no true shape.
    Saved { path: PathBuf, object: String },
}

/// An open box on the table, axis-aligned: inner size (x, y), wall height and thickness.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BinSpec {
    pub centre: [f32; 2],
    pub inner_size: [f32; 2],
    #[serde(default = "default_wall_height")]
    pub wall_height: f32,
    #[serde(default = "default_wall_thickness")]
    pub wall_thickness: f32,
}

fn default_wall_height() -> f32 {
    0.06
}

fn default_wall_thickness() -> f32 {
    0.01
}

impl BinSpec {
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
    Spot([f32; 2]),
    /// Inside the script's bin.
    Bin,
}

/// A pose on or above the table: position and a turn about the vertical.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    pub position: [f32; 3],
    #[serde(default)]
    pub yaw: f32,
}

/// A camera, by name.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum CameraSpec {
    /// On a sphere around `target`: azimuth from +X towards +Y, elevation above the table.
    Orbit {
        name: String,
        azimuth: f32,
        elevation: f32,
        distance: f32,
        #[serde(default)]
        target: [f32; 3],
    },
    /// At `eye`, looking at `target`, Z up.
    LookAt {
        name: String,
        eye: [f32; 3],
        target: [f32; 3],
    },
}

impl CameraSpec {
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
    Mesh { resolution: usize },
    /// Occupancy `.npy` (plus its `.json`) on a `resolution`³ grid.
    Voxels { resolution: usize },
    /// The expected-depth points of a camera's render, as a `.ply`.
    Points { camera: String },
}

/// One step of the session, run in order.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Command {
    /// Drop objects (all, when empty) from where they are onto the table in physics, on their
    /// true shapes, until they rest.
    Drop {
        #[serde(default)]
        objects: Vec<String>,
    },
    /// Ray-trace what the camera sees of the true objects and the table (with shadows) and
    /// save it; `Fit` uses the latest photograph of its camera.
    Photograph {
        camera: String,
        file: String,
    },
    /// Fit the latents of `objects` jointly from the camera's latest photograph, or from an
    /// image file (relative to the script) taken from that camera.
    Fit {
        camera: String,
        objects: Vec<String>,
        #[serde(default)]
        image: Option<PathBuf>,
        #[serde(default)]
        epochs: Option<usize>,
    },
    /// Put an object at a position, keeping its orientation.
    Move {
        object: String,
        to: [f32; 3],
    },
    /// Turn an object about the vertical through its centre.
    Rotate {
        object: String,
        yaw: f32,
    },
    /// Stand an object upright with its box on the table at (x, y), turned by `yaw`.
    PlaceOnTable {
        object: String,
        at: [f32; 2],
        #[serde(default)]
        yaw: f32,
    },
    /// A copy of an object (latent, volume, true shape) under a new name, moved by `offset`.
    Duplicate {
        object: String,
        name: String,
        #[serde(default)]
        offset: [f32; 3],
    },
    Remove {
        object: String,
    },
    /// Exchange two objects' latents: each takes the other's appearance and shape.
    SwapLatents {
        a: String,
        b: String,
    },
    /// The neural render of the scene from a camera: colour, and depth when named; with
    /// `shadows`, on the table with the objects' shadows under the photographs' light.
    Render {
        camera: String,
        rgb: String,
        #[serde(default)]
        depth: Option<String>,
        #[serde(default)]
        shadows: bool,
    },
    /// Render the scene from a camera and score it against the ray-traced truth of the same
    /// configuration (objects only, over white): PSNR, SSIM, LPIPS in the summary.
    Score {
        camera: String,
        #[serde(default)]
        truth: Option<String>,
    },
    /// A 3D output of the whole scene.
    Export {
        kind: ExportKind,
        file: String,
    },
    /// Grasp proposals over every object, collision-filtered against all of them and the table;
    /// each at least `min_separation` metres from the better ones on its object.
    ProposeGrasps {
        #[serde(default = "default_top_k")]
        top_k: usize,
        #[serde(default)]
        min_separation: f32,
        #[serde(default)]
        file: Option<String>,
    },
    /// Execute the `rank`-th grasp of the latest proposals in physics on its object's true
    /// shape, and score it over `trials` perturbed trials; with `place`, also pick the object
    /// up and set it down on a spot of the table or in the bin, among all the objects there.
    ExecuteGrasp {
        #[serde(default)]
        rank: usize,
        #[serde(default = "default_trials")]
        trials: usize,
        #[serde(default)]
        place: Option<PlaceSpec>,
        /// Try up to this many proposals, from `rank` down the list, until one holds (with
        /// `place`: until one is carried), as a robot tries its next grasp after a miss.
        #[serde(default = "one")]
        attempts: usize,
    },
    /// Write the scene (objects with poses, volumes, latents) as a scene file that `Saved`
    /// objects, `nerfgrasp render` and `nerfgrasp grasp` load.
    Save {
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
            Command::Save { .. } => "Save",
        }
    }
}

/// What every script may be asked to shrink to, for quick runs and CI.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// A model folder instead of the script's.
    pub model: Option<PathBuf>,
    pub image_size: Option<u32>,
    pub epochs: Option<usize>,
    pub trials: Option<usize>,
    /// Grasp proposal grid resolution.
    pub grasp_grid: Option<usize>,
}

impl Script {
    /// Parse a script; errors name the file, line and column and what was expected there.
    pub fn parse(path: &Path, text: &str) -> nerfgrasp::Result<Script> {
        ron::Options::default()
            .from_str::<Script>(text)
            .map_err(|e| nerfgrasp::Error::Parse {
                path: path.to_path_buf(),
                line: e.span.start.line,
                column: e.span.start.col,
                field: String::new(),
                message: e.code.to_string(),
            })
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
}
