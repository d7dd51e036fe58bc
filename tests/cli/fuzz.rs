//! The fuzz harness of issue 18 (item 7): every kind of input the program reads, fed through the
//! library's own loaders as files on disk.
//!
//! For each kind, one test replays the files of `tests/fuzz_corpus/<kind>/` (inputs that once
//! failed; tests/fuzz_corpus/README.md), a few built-in regressions (nesting 100,000 deep), then
//! `NERFGRASP_FUZZ_CASES` (default 150) structure-aware mutations of valid seed inputs. Every
//! case must end in `Ok` or `Err` (a panic fails it), within [`TIME_BOUND`], and without a single
//! allocation request over [`alloc_probe::LIMIT`] (1 GiB). Each test prints
//! `fuzz <kind>: N cases, ok K, err E, panics P, slowest X ms, largest allocation Y MiB` (N counts
//! the corpus and the built-in cases too) and fails listing every failing case: its kind, its
//! index, what went wrong and the first 200 bytes of its input.
//!
//! Mutations know the format: text (JSON, RON, XML, OBJ, MTL, ASCII STL) is cut into numbers,
//! words, punctuation and space, and numbers are replaced (NaN, ±inf, -1, 0, 1e39, 4294967295,
//! 1e300, 400-digit integers...), words and quoted strings swapped, tokens, lines and bracketed
//! blocks or XML elements deleted and duplicated, blocks nested up to 100,000 deep, and
//! format-specific pieces inserted (URDF joint cycles and odd geometry, RON extensions, OBJ and
//! MTL statements); PNGs have their IHDR fields, chunk lengths and chunks rewritten with
//! recomputed CRCs; safetensors files their header length, shapes, offsets, dtypes, metadata
//! (the decoder config) and data (with the checksum recomputed); binary STLs their triangle
//! count and coordinates; and every format gets byte flips, insertions and truncation. The
//! choices come from `arbitrary`'s `Unstructured` over bytes of the project's seeded [`Rng`],
//! so a case index always names the same input (`NERFGRASP_FUZZ_SEED` picks another sequence).
//!
//! Each case runs on a thread of its own with an 8 MiB stack (the size of the main thread, on
//! which the binary loads its inputs): the allocation probe counts per thread, so other tests'
//! allocations are not counted, and a case that never returns is noticed after [`HANG_BOUND`].
//! Its input is written to `$TMPDIR/nerfgrasp-fuzz-failures/<kind>-<index>` before it runs and
//! removed when it passes, so a case that kills the whole process (a stack overflow, an
//! allocation refused by the probe) still leaves its input there. Everything else lives in
//! `$TMPDIR/nerfgrasp-fuzz-<pid>/`, removed at the end.

use std::cell::{Cell, RefCell};
use std::io::Write as _;
use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use arbitrary::Unstructured;
use nerfgrasp::rng::Rng;

use super::common::repo;
use crate::alloc_probe;

type ArbResult<T> = arbitrary::Result<T>;

/// Mutated cases per kind when `NERFGRASP_FUZZ_CASES` is not set.
const DEFAULT_CASES: usize = 150;
/// Longest a case (all the loaders of its kind, one after another) may take.
const TIME_BOUND: Duration = Duration::from_secs(5);
/// How long a case is waited for before it counts as hung and the kind stops.
const HANG_BOUND: Duration = Duration::from_secs(60);
/// Stack of a case's thread: the main thread's, where the binary reads its inputs.
const CASE_STACK: usize = 8 << 20;
/// Bytes of randomness behind one case's choices.
const ENTROPY_BYTES: usize = 4096;
/// Most bytes one mutation may add (duplications and nesting are cut to fit).
const MAX_GROWTH: usize = 2 << 20;
/// The sequence of cases when `NERFGRASP_FUZZ_SEED` is not set.
const DEFAULT_SEED: u64 = 18;

macro_rules! kinds {
    ($($test:ident: $kind:literal),* $(,)?) => {
        /// Every input kind, as named in `tests/fuzz_corpus/`.
        const KINDS: &[&str] = &[$($kind),*];
        $(
            #[test]
            fn $test() {
                run_kind($kind);
            }
        )*
    };
}

kinds! {
    scene_json: "scene",
    camera_json: "camera",
    transforms_json: "transforms",
    grasps_json: "grasps",
    object_record: "object",
    png_image: "png",
    decoder_weights: "weights",
    model_folder: "model",
    urdf: "urdf",
    obj_mesh: "obj",
    mtl_materials: "mtl",
    stl_mesh: "stl",
    scene_script: "script",
}

/// Every folder of the corpus is named after a kind (a misspelt one would never be replayed).
#[test]
fn corpus_folders_name_input_kinds() {
    for entry in std::fs::read_dir(corpus_root()).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_dir() {
            let name = entry.file_name().to_string_lossy().into_owned();
            assert!(
                KINDS.contains(&name.as_str()),
                "tests/fuzz_corpus/{name}/ is not an input kind; kinds are {KINDS:?}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Input kinds: seeds, the files beside them, and the loaders.

/// A loader under test, called with the path of the input file.
type Probe = fn(&Path) -> Result<(), String>;
/// A kind's loaders, by name.
type Probes = &'static [(&'static str, Probe)];
/// Files beside the input, relative to the case folder.
type Fixtures = Vec<(&'static str, Vec<u8>)>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flavor {
    Json,
    Ron,
    Xml,
    Obj,
    Mtl,
    Stl,
}

#[derive(Clone, Copy, Debug)]
enum Format {
    Text(Flavor),
    Png,
    Tensors,
    BinaryStl,
}

/// A valid input, and the file name it is written under in the case folder.
struct Seed {
    file: &'static str,
    bytes: Vec<u8>,
    format: Format,
}

impl Seed {
    fn new(file: &'static str, bytes: impl Into<Vec<u8>>, format: Format) -> Self {
        Seed {
            file,
            bytes: bytes.into(),
            format,
        }
    }
}

struct Kind {
    name: &'static str,
    seeds: Vec<Seed>,
    /// Files the loaders read beside the input (an OBJ's MTL and texture, a URDF's meshes).
    fixtures: Fixtures,
    probes: Probes,
}

fn done<T, E: std::fmt::Display>(result: Result<T, E>) -> Result<(), String> {
    result.map(drop).map_err(|e| e.to_string())
}

fn folder(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

fn scene_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::scene::Scene::load(p))
}

fn camera_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::camera::Camera::load(p))
}

fn transforms_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::camera::Transforms::load(p))
}

fn grasp_file_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::grasp::annotate::GraspFile::load(p))
}

fn grasps_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::grasp::annotate::GraspFile::load_grasps(p))
}

fn object_record_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::io::load_json::<
        nerfgrasp::data::dataset::ObjectRecord,
    >(p))
}

fn object_dir_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::data::dataset::load_object_dir(folder(p)))
}

fn image_dimensions(p: &Path) -> Result<(), String> {
    done(nerfgrasp::io::image_dimensions(p))
}

fn open_image(p: &Path) -> Result<(), String> {
    done(nerfgrasp::io::open_image(p))
}

fn weights_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::field::weights::load(p, None))
}

fn weights_load_expected(p: &Path) -> Result<(), String> {
    done(nerfgrasp::field::weights::load(p, Some(&small_config())))
}

fn model_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::train::model::Model::load(folder(p), None))
}

fn urdf_read(p: &Path) -> Result<(), String> {
    done(nerfgrasp::urdf::read(p))
}

fn gripper_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::grasp::gripper::Gripper::load(p))
}

fn urdf_import(p: &Path) -> Result<(), String> {
    done(nerfgrasp::data::import::load_urdf(p))
}

fn obj_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::mesh::obj::load(p))
}

fn mtl_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::mesh::obj::load_mtl(p))
}

fn stl_load(p: &Path) -> Result<(), String> {
    done(nerfgrasp::mesh::stl::load(p))
}

/// What `nerfgrasp scene run` does before running anything: read, parse, check the script, and
/// check where its outputs would go.
fn script_check(p: &Path) -> Result<(), String> {
    let bytes = nerfgrasp::io::read(p).map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&bytes);
    let script = bevy_nerfgrasp::script::Script::parse(p, &text).map_err(|e| e.to_string())?;
    bevy_nerfgrasp::script::check(p, &text, &script).map_err(|e| e.to_string())?;
    let out = folder(p).join("out");
    let recording = out.join("recording.rrd");
    done(bevy_nerfgrasp::script::check_outputs(
        p,
        &text,
        &script,
        &out,
        Some(&recording),
    ))
}

const SCENE_PROBES: Probes = &[("Scene::load", scene_load)];
const CAMERA_PROBES: Probes = &[("Camera::load", camera_load)];
const TRANSFORMS_PROBES: Probes = &[("Transforms::load", transforms_load)];
const GRASPS_PROBES: Probes = &[
    ("GraspFile::load", grasp_file_load),
    ("GraspFile::load_grasps", grasps_load),
];
const OBJECT_PROBES: Probes = &[
    ("load_json::<ObjectRecord>", object_record_load),
    ("load_object_dir", object_dir_load),
];
const PNG_PROBES: Probes = &[
    ("io::image_dimensions", image_dimensions),
    ("io::open_image", open_image),
];
const WEIGHTS_PROBES: Probes = &[
    ("weights::load(None)", weights_load),
    ("weights::load(Some(config))", weights_load_expected),
];
const MODEL_PROBES: Probes = &[("Model::load", model_load)];
const URDF_PROBES: Probes = &[
    ("urdf::read", urdf_read),
    ("Gripper::load", gripper_load),
    ("import::load_urdf", urdf_import),
];
const OBJ_PROBES: Probes = &[("obj::load", obj_load)];
const MTL_PROBES: Probes = &[("obj::load_mtl", mtl_load)];
const STL_PROBES: Probes = &[("stl::load", stl_load)];
const SCRIPT_PROBES: Probes = &[("Script::parse + check + check_outputs", script_check)];

/// The decoder sizes of the weights seed: small, so that a case stays fast.
fn small_config() -> nerfgrasp::field::FieldConfig {
    nerfgrasp::field::FieldConfig {
        latent_dim: 8,
        position_frequencies: 2,
        direction_frequencies: 1,
        hidden: 16,
        color_hidden: 8,
        grasp_hidden: 8,
    }
}

fn kind(name: &'static str) -> Kind {
    let read =
        |path: &str| std::fs::read(repo().join(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    let json = Format::Text(Flavor::Json);
    let (seeds, fixtures, probes): (Vec<Seed>, Fixtures, Probes) = match name {
        "scene" => (
            vec![
                Seed::new("scene.json", read("scenes/three_boxes.json"), json),
                Seed::new("scene.json", SPHERE_SCENE, json),
            ],
            vec![],
            SCENE_PROBES,
        ),
        "camera" => (
            vec![
                Seed::new("camera.json", read("scenes/three_boxes.camera.json"), json),
                Seed::new("camera.json", FOV_CAMERA, json),
            ],
            vec![],
            CAMERA_PROBES,
        ),
        "transforms" => (
            vec![
                Seed::new("transforms.json", SYNTHETIC_TRANSFORMS, json),
                Seed::new("transforms.json", OPENCV_TRANSFORMS, json),
            ],
            vec![
                ("images/0.png", png_rgb(8, 6)),
                ("images/1.png", png_rgb(8, 6)),
            ],
            TRANSFORMS_PROBES,
        ),
        "grasps" => (
            vec![
                Seed::new("grasps.json", grasp_file(), json),
                Seed::new("grasps.json", pretty(&grasp_list()), json),
            ],
            vec![],
            GRASPS_PROBES,
        ),
        "object" => (
            object_records()
                .into_iter()
                .map(|bytes| Seed::new("object.json", bytes, json))
                .collect(),
            vec![("mesh.obj", CUBE_OBJ.into())],
            OBJECT_PROBES,
        ),
        "png" => (
            [png_rgba_1x1(), png_rgb(16, 12), png_gray16(5, 3)]
                .into_iter()
                .map(|bytes| Seed::new("image.png", bytes, Format::Png))
                .collect(),
            vec![],
            PNG_PROBES,
        ),
        "weights" => {
            let params = nerfgrasp::field::DecoderParams::init(small_config(), 7).unwrap();
            (
                vec![Seed::new(
                    "decoders.safetensors",
                    nerfgrasp::field::weights::to_bytes(&params),
                    Format::Tensors,
                )],
                vec![],
                WEIGHTS_PROBES,
            )
        }
        "model" => (
            vec![
                Seed::new(
                    "decoders.safetensors",
                    read("assets/models/shoes/decoders.safetensors"),
                    Format::Tensors,
                ),
                Seed::new(
                    "latents.safetensors",
                    read("assets/models/shoes/latents.safetensors"),
                    Format::Tensors,
                ),
            ],
            vec![("model.json", read("assets/models/shoes/model.json"))],
            MODEL_PROBES,
        ),
        "urdf" => (
            vec![
                Seed::new(
                    "gripper.urdf",
                    read("assets/grippers/parallel_jaw_8cm.urdf"),
                    Format::Text(Flavor::Xml),
                ),
                Seed::new("robot.urdf", ARM_URDF, Format::Text(Flavor::Xml)),
            ],
            vec![
                ("part.obj", TETRA_OBJ.into()),
                ("part.stl", ascii_stl().into_bytes()),
            ],
            URDF_PROBES,
        ),
        "obj" => (
            vec![
                Seed::new("model.obj", MODEL_OBJ, Format::Text(Flavor::Obj)),
                Seed::new("model.obj", CUBE_OBJ, Format::Text(Flavor::Obj)),
            ],
            vec![("model.mtl", MODEL_MTL.into()), ("tex.png", png_rgb(4, 4))],
            OBJ_PROBES,
        ),
        "mtl" => (
            vec![
                Seed::new("model.mtl", MODEL_MTL, Format::Text(Flavor::Mtl)),
                Seed::new("model.mtl", PLAIN_MTL, Format::Text(Flavor::Mtl)),
            ],
            vec![("tex.png", png_rgb(4, 4))],
            MTL_PROBES,
        ),
        "stl" => (
            vec![
                Seed::new("model.stl", ascii_stl(), Format::Text(Flavor::Stl)),
                Seed::new("model.stl", binary_stl(&TETRA), Format::BinaryStl),
            ],
            vec![],
            STL_PROBES,
        ),
        "script" => {
            let mut scripts: Vec<PathBuf> = std::fs::read_dir(repo().join("scenes"))
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "ron"))
                .collect();
            scripts.sort();
            assert!(!scripts.is_empty(), "no scenes/*.ron");
            (
                scripts
                    .iter()
                    .map(|p| {
                        let bytes = std::fs::read(p).unwrap();
                        Seed::new("script.ron", bytes, Format::Text(Flavor::Ron))
                    })
                    .collect(),
                vec![],
                SCRIPT_PROBES,
            )
        }
        other => panic!("no input kind {other:?}"),
    };
    Kind {
        name,
        seeds,
        fixtures,
        probes,
    }
}

const SPHERE_SCENE: &str = r#"{
  "background": [0.2, 0.3, 0.4],
  "objects": [
    {
      "name": "ball",
      "pose": {"translation": [0.0, 0.1, 0.05], "rotation": [0.0, 0.0, 0.0, 1.0]},
      "volume": {"sphere": {"radius": 0.05}},
      "latent": [0.5, -0.25, 0.125, 0.0]
    },
    {
      "pose": {"translation": [0.1, 0.0, 0.05], "rotation": [0.0, 0.0, 0.38268343, 0.9238795]},
      "volume": {"box": {"half_extents": [0.02, 0.03, 0.04]}},
      "latent": [1.0, 2.0, 3.0, 4.0]
    }
  ]
}
"#;

const FOV_CAMERA: &str = r#"{
  "w": 64,
  "h": 48,
  "camera_angle_x": 0.8,
  "cx": 31.5,
  "cy": 23.5,
  "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]]
}
"#;

/// NeRF-synthetic style: the first frame's size comes from its image's header.
const SYNTHETIC_TRANSFORMS: &str = r#"{
  "camera_angle_x": 0.6911112070083618,
  "aabb_scale": 4,
  "frames": [
    {
      "file_path": "./images/0",
      "rotation": 0.012566370614359171,
      "transform_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]
    },
    {
      "file_path": "images/1.png",
      "fl_x": 20.5, "fl_y": 21.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
      "transform_matrix": [[0, 0, 1, 1], [1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 0, 1]]
    }
  ]
}
"#;

/// Nerfstudio style: shared pinhole intrinsics with zero distortion at the top.
const OPENCV_TRANSFORMS: &str = r#"{
  "camera_model": "OPENCV",
  "fl_x": 10.0, "fl_y": 10.5, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
  "k1": 0, "k2": 0, "p1": 0, "p2": 0,
  "frames": [
    {"file_path": "images/0.png", "transform_matrix": [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]]},
    {"file_path": "images/1.png", "transform_matrix": [[0, 0, 1, 1], [1, 0, 0, 0], [0, 1, 0, 0.2], [0, 0, 0, 1]]}
  ]
}
"#;

fn pretty(value: &serde_json::Value) -> Vec<u8> {
    let mut text = serde_json::to_vec_pretty(value).unwrap();
    text.push(b'\n');
    text
}

fn grasp_list() -> serde_json::Value {
    serde_json::json!([
        {"position": [0.01, -0.02, 0.03], "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "width": 0.04, "score": 0.8},
        {"position": [0.0, 0.05, 0.01], "rotation": [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "width": 0.025, "score": 0.1},
        {"position": [-0.03, 0.0, 0.06], "rotation": [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], "width": 0.06, "score": 1.0}
    ])
}

/// An object's `grasps.json`, as `grasps annotate` writes it.
fn grasp_file() -> Vec<u8> {
    let settings = nerfgrasp::grasp::annotate::AnnotateSettings {
        gripper: "parallel_jaw_8cm".into(),
        trials: 10,
        seed: 3,
        candidates: Default::default(),
        trial: Default::default(),
    };
    pretty(&serde_json::json!({
        "object": "shoe_0003",
        "settings": settings,
        "grasps": grasp_list(),
    }))
}

/// `object.json` of a generated shoe and of an imported model.
fn object_records() -> Vec<Vec<u8>> {
    use nerfgrasp::data::dataset::{MeshSource, ObjectRecord, shoe_params};
    let volume = |json: &str| serde_json::from_str::<nerfgrasp::scene::Volume>(json).unwrap();
    let records = [
        ObjectRecord {
            id: "shoe_0003".into(),
            volume: volume(r#"{"box": {"half_extents": [0.15, 0.06, 0.05]}}"#),
            mesh: "mesh.obj".into(),
            mesh_hash: "0123456789abcdef".into(),
            triangles: 12,
            source: MeshSource::Procedural {
                params: shoe_params(0, 3),
            },
            centring_offset: [0.01, -0.02, 0.0],
            views: nerfgrasp::data::views::ViewConfig::default(),
            view_seed: 42,
        },
        ObjectRecord {
            id: "chair".into(),
            volume: volume(r#"{"sphere": {"radius": 0.09}}"#),
            mesh: "mesh.obj".into(),
            mesh_hash: "fedcba9876543210".into(),
            triangles: 12,
            source: MeshSource::Imported {
                path: "models/chair.obj".into(),
            },
            centring_offset: [0.0, 0.0, 0.0],
            views: nerfgrasp::data::views::ViewConfig {
                views: 3,
                width: 32,
                height: 24,
                hemisphere: true,
                min_elevation: 0.2,
                ..Default::default()
            },
            view_seed: 7,
        },
    ];
    records
        .iter()
        .map(|r| pretty(&serde_json::to_value(r).unwrap()))
        .collect()
}

fn encode_png(
    write: impl FnOnce(&mut std::io::Cursor<&mut Vec<u8>>) -> image::ImageResult<()>,
) -> Vec<u8> {
    let mut bytes = Vec::new();
    write(&mut std::io::Cursor::new(&mut bytes)).unwrap();
    bytes
}

fn png_rgb(width: u32, height: u32) -> Vec<u8> {
    encode_png(|w| {
        image::RgbImage::from_fn(width, height, |x, y| {
            image::Rgb([(x * 15) as u8, (y * 20) as u8, ((x + y) * 7) as u8])
        })
        .write_to(w, image::ImageFormat::Png)
    })
}

fn png_rgba_1x1() -> Vec<u8> {
    encode_png(|w| {
        image::RgbaImage::from_pixel(1, 1, image::Rgba([10, 20, 30, 255]))
            .write_to(w, image::ImageFormat::Png)
    })
}

fn png_gray16(width: u32, height: u32) -> Vec<u8> {
    encode_png(|w| {
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(width, height, |x, y| {
            image::Luma([(x * 9000 + y * 3000) as u16])
        })
        .write_to(w, image::ImageFormat::Png)
    })
}

const CUBE_OBJ: &str = "# a 10 cm cube
v -0.05 -0.05 -0.05
v 0.05 -0.05 -0.05
v 0.05 0.05 -0.05
v -0.05 0.05 -0.05
v -0.05 -0.05 0.05
v 0.05 -0.05 0.05
v 0.05 0.05 0.05
v -0.05 0.05 0.05
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
";

/// A textured quad and a triangle with vertex colours, through an MTL and a texture.
const MODEL_OBJ: &str = "# a textured quad and a coloured triangle
mtllib model.mtl
o quad
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 0.5 1 0.9 0.1 0.1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl textured
f 1/1/1 2/2/1 3/3/1 4/4/1
g tip
usemtl red
f 1 2 5
f -4 -3 -1
s off
";

const MODEL_MTL: &str = "# two materials, one textured
newmtl textured
Kd 0.8 0.8 0.8
map_Kd tex.png
newmtl red
Kd 0.9 0.1 0.1
";

const PLAIN_MTL: &str = "newmtl grey
Ka 0.1 0.1 0.1
Kd 0.5 0.5 0.5
Ks 0 0 0
Ns 10
d 1
illum 2
map_Kd -s 1 1 1 tex.png
";

const TETRA_OBJ: &str = "v 0 0 0
v 0.1 0 0
v 0 0.1 0
v 0 0 0.1
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
";

/// A closed tetrahedron, faces wound outwards.
const TETRA: [[[f32; 3]; 3]; 4] = [
    [[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.1, 0.0, 0.0]],
    [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.1]],
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.1, 0.0]],
    [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
];

fn ascii_stl() -> String {
    let mut text = String::from("solid tetrahedron\n");
    for triangle in TETRA {
        text.push_str("  facet normal 0 0 0\n    outer loop\n");
        for [x, y, z] in triangle {
            text.push_str(&format!("      vertex {x} {y} {z}\n"));
        }
        text.push_str("    endloop\n  endfacet\n");
    }
    text.push_str("endsolid tetrahedron\n");
    text
}

fn binary_stl(triangles: &[[[f32; 3]; 3]]) -> Vec<u8> {
    // The header must not start with "solid", or the file could pass for ASCII.
    let mut bytes = b"nerfgrasp fuzz seed: a binary tetrahedron".to_vec();
    bytes.resize(80, b' ');
    bytes.extend((triangles.len() as u32).to_le_bytes());
    for triangle in triangles {
        bytes.extend([0u8; 12]);
        for corner in triangle {
            for c in corner {
                bytes.extend(c.to_le_bytes());
            }
        }
        bytes.extend([0u8; 2]);
    }
    bytes
}

/// A small arm: primitives, a mesh of each format, materials and three joint types.
const ARM_URDF: &str = r#"<?xml version="1.0"?>
<robot name="arm">
  <material name="blue"><color rgba="0.1 0.2 0.8 1"/></material>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <geometry><box size="0.1 0.1 0.1"/></geometry>
    </collision>
  </link>
  <link name="upper">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 1.5708 0"/>
      <geometry><mesh filename="part.obj" scale="0.5 0.5 0.5"/></geometry>
    </visual>
    <collision>
      <geometry><mesh filename="part.stl"/></geometry>
    </collision>
  </link>
  <link name="tool">
    <visual>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="red"><color rgba="1 0 0 1"/></material>
    </visual>
  </link>
  <link name="flange"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57" upper="1.57" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist" type="continuous">
    <parent link="upper"/>
    <child link="tool"/>
    <origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="mount" type="fixed">
    <parent link="tool"/>
    <child link="flange"/>
    <origin xyz="0 0 0.02" rpy="0 0 3.14159"/>
  </joint>
</robot>
"#;

// ---------------------------------------------------------------------------------------------
// Running a kind.

fn corpus_root() -> PathBuf {
    repo().join("tests/fuzz_corpus")
}

/// The corpus files of a kind, by name.
fn corpus(kind: &str) -> Vec<(String, Vec<u8>)> {
    let Ok(entries) = std::fs::read_dir(corpus_root().join(kind)) else {
        return Vec::new();
    };
    let mut files: Vec<(String, Vec<u8>)> = entries
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            (!name.starts_with('.')).then(|| (name, std::fs::read(e.path()).unwrap()))
        })
        .collect();
    files.sort();
    files
}

/// Which of a kind's files a corpus file replaces: the seed file its name ends with
/// (`x.latents.safetensors` for a model's latents), else the first seed's.
fn target_for(kind: &Kind, name: &str) -> &'static str {
    kind.seeds
        .iter()
        .map(|s| s.file)
        .find(|file| {
            name.strip_suffix(file)
                .is_some_and(|rest| rest.ends_with('.'))
        })
        .unwrap_or(kind.seeds[0].file)
}

/// Inputs nested 100,000 deep, which once overflowed the stack in recursive parsers.
fn regressions(kind: &Kind) -> Vec<(&'static str, Vec<u8>)> {
    const DEEP: usize = 100_000;
    let seed: &[u8] = &kind.seeds[0].bytes;
    let nested = |open: &str, close: &str, inner: &[u8]| {
        [
            open.repeat(DEEP).as_bytes(),
            inner,
            close.repeat(DEEP).as_bytes(),
        ]
        .concat()
    };
    let after = |pattern: &[u8], piece: &[u8]| {
        let at = find(seed, pattern, 0).map_or(0, |i| i + pattern.len());
        splice(seed, at..at, piece)
    };
    match kind.seeds[0].format {
        Format::Text(Flavor::Json) => vec![
            ("nest-wrap-100000", nested("[", "]", seed)),
            (
                "nest-member-100000",
                after(
                    b"{",
                    &[b"\"nest\": ".as_slice(), &nested("[", "]", b""), b", "].concat(),
                ),
            ),
        ],
        Format::Text(Flavor::Ron) => vec![
            ("nest-wrap-100000", nested("(", ")", seed)),
            (
                "nest-open-100000",
                ["[".repeat(DEEP).as_bytes(), seed].concat(),
            ),
        ],
        Format::Text(Flavor::Xml) => {
            let robot = find(seed, b"<robot", 0).unwrap_or(0);
            let at = find(seed, b">", robot).map_or(0, |i| i + 1);
            vec![
                (
                    "nest-elements-100000",
                    splice(seed, at..at, &nested("<x>", "</x>", b"")),
                ),
                (
                    "nest-open-100000",
                    splice(seed, at..at, "<link>".repeat(DEEP).as_bytes()),
                ),
            ]
        }
        Format::Tensors => {
            let header = nested("[", "]", b"");
            let header = [b"{\"__metadata__\": ".as_slice(), &header, b"}"].concat();
            vec![(
                "nest-header-100000",
                [(header.len() as u64).to_le_bytes().as_slice(), &header].concat(),
            )]
        }
        _ => vec![],
    }
}

fn cases() -> usize {
    match std::env::var("NERFGRASP_FUZZ_CASES") {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("NERFGRASP_FUZZ_CASES must be a count, got {v:?}")),
        Err(_) => DEFAULT_CASES,
    }
}

fn base_seed() -> u64 {
    match std::env::var("NERFGRASP_FUZZ_SEED") {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("NERFGRASP_FUZZ_SEED must be a number, got {v:?}")),
        Err(_) => DEFAULT_SEED,
    }
}

/// FNV-1a, to give every kind its own stream of cases.
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn failures_dir() -> PathBuf {
    std::env::temp_dir().join("nerfgrasp-fuzz-failures")
}

/// A kind's scratch folder under the per-process one; removed on drop, with the per-process
/// folder once the last kind is done.
struct WorkDir(PathBuf);

impl WorkDir {
    fn new(kind: &str) -> Self {
        let dir = std::env::temp_dir()
            .join(format!("nerfgrasp-fuzz-{}", std::process::id()))
            .join(kind);
        let _ = std::fs::remove_dir_all(&dir);
        create_dir(&dir);
        WorkDir(dir)
    }

    fn write(&self, file: &str, bytes: &[u8]) -> PathBuf {
        let path = self.0.join(file);
        if let Some(parent) = path.parent() {
            create_dir(parent);
        }
        std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        path
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        if let Some(parent) = self.0.parent() {
            // Fails while another kind still has its folder there.
            let _ = std::fs::remove_dir(parent);
        }
    }
}

/// `create_dir_all`, tried again should another kind remove the per-process folder between
/// its steps.
fn create_dir(dir: &Path) {
    let mut result = std::fs::create_dir_all(dir);
    for _ in 0..3 {
        if result.is_ok() {
            return;
        }
        result = std::fs::create_dir_all(dir);
    }
    result.unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
}

enum Outcome {
    Accepted,
    Refused,
    Panic(String),
}

/// What a case's thread sends back.
struct Report {
    outcomes: Vec<Outcome>,
    elapsed: Duration,
    largest: usize,
}

thread_local! {
    /// Set on a case's thread: its panics are reported by the harness, not printed.
    static IN_CASE: Cell<bool> = const { Cell::new(false) };
    /// Where the last panic on this thread happened.
    static PANIC_AT: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Keep the location of a case's panic for its report, and keep it off the output; panics
/// elsewhere go to the hook that was there before.
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(Cell::get) {
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}:{}", l.file(), l.line(), l.column()))
                    .unwrap_or_default();
                PANIC_AT.set(Some(at));
            } else {
                previous(info);
            }
        }));
    });
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let message = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(a panic without a message)".into());
    format!("{message}{}", PANIC_AT.take().unwrap_or_default())
}

#[derive(Default)]
struct Stats {
    cases: usize,
    ok: usize,
    err: usize,
    panics: usize,
    slowest: Duration,
    largest: usize,
    failures: Vec<String>,
    hung: bool,
}

struct Runner<'a> {
    kind: &'a Kind,
    work: &'a WorkDir,
    /// Each seed file's content between cases.
    baseline: Vec<(&'static str, Vec<u8>)>,
    stats: Stats,
}

impl Runner<'_> {
    /// Run the kind's loaders on `input` written as `target`.
    fn case(&mut self, label: &str, target: &'static str, input: &[u8]) {
        let kind = self.kind;
        let saved = if target == kind.seeds[0].file || label.ends_with(target) {
            format!("{}-{label}", kind.name)
        } else {
            format!("{}-{label}.{target}", kind.name)
        };
        // Left there should the case take the whole process down.
        let pending = failures_dir().join(saved);
        create_dir(&failures_dir());
        std::fs::write(&pending, input).unwrap();
        let path = self.work.write(target, input);

        let (send, receive) = mpsc::channel();
        let probes = kind.probes;
        let thread = std::thread::Builder::new()
            .name(format!("fuzz {} {label}", kind.name))
            .stack_size(CASE_STACK)
            .spawn(move || {
                IN_CASE.set(true);
                alloc_probe::start();
                let started = Instant::now();
                let mut outcomes = Vec::with_capacity(probes.len());
                for (name, probe) in probes {
                    outcomes.push(
                        match catch_unwind(AssertUnwindSafe(|| probe(path.as_path()))) {
                            Ok(Ok(())) => Outcome::Accepted,
                            Ok(Err(_)) => Outcome::Refused,
                            Err(payload) => Outcome::Panic(format!(
                                "{name} panicked: {}",
                                panic_message(&*payload)
                            )),
                        },
                    );
                }
                let elapsed = started.elapsed();
                let largest = alloc_probe::stop();
                let _ = send.send(Report {
                    outcomes,
                    elapsed,
                    largest,
                });
            })
            .unwrap();

        let stats = &mut self.stats;
        stats.cases += 1;
        let Ok(report) = receive.recv_timeout(HANG_BOUND) else {
            // The thread cannot be stopped: report the case and run no more of this kind.
            stats.hung = true;
            let problem = format!("no result after {} s (hung)", HANG_BOUND.as_secs());
            stats
                .failures
                .push(describe(kind.name, label, &[problem], input, &pending));
            return;
        };
        let _ = thread.join();
        let mut problems: Vec<String> = Vec::new();
        for outcome in &report.outcomes {
            if let Outcome::Panic(message) = outcome {
                problems.push(message.clone());
            }
        }
        if !problems.is_empty() {
            stats.panics += 1;
        } else if report
            .outcomes
            .iter()
            .all(|o| matches!(o, Outcome::Accepted))
        {
            stats.ok += 1;
        } else {
            stats.err += 1;
        }
        if report.elapsed > TIME_BOUND {
            problems.push(format!(
                "took {} ms, more than the {} s a case may take",
                report.elapsed.as_millis(),
                TIME_BOUND.as_secs()
            ));
        }
        if report.largest > alloc_probe::LIMIT {
            problems.push(format!(
                "asked for {} bytes in one allocation, more than the {} MiB allowed",
                report.largest,
                alloc_probe::LIMIT >> 20
            ));
        }
        stats.slowest = stats.slowest.max(report.elapsed);
        stats.largest = stats.largest.max(report.largest);
        if problems.is_empty() {
            let _ = std::fs::remove_file(&pending);
        } else {
            stats
                .failures
                .push(describe(kind.name, label, &problems, input, &pending));
        }
        // The next case starts from the seeds' files.
        match self.baseline.iter().find(|(file, _)| *file == target) {
            Some((_, bytes)) => {
                self.work.write(target, bytes);
            }
            None => {
                let _ = std::fs::remove_file(self.work.0.join(target));
            }
        }
    }
}

fn describe(kind: &str, label: &str, problems: &[String], input: &[u8], saved: &Path) -> String {
    let head = String::from_utf8_lossy(&input[..input.len().min(200)]);
    format!(
        "{kind} case {label}: {}\n    input ({} bytes) begins {head:?}\n    saved as {}",
        problems.join("; "),
        input.len(),
        saved.display()
    )
}

fn run_kind(name: &'static str) {
    install_panic_hook();
    let kind = kind(name);
    let work = WorkDir::new(name);
    for (file, bytes) in &kind.fixtures {
        work.write(file, bytes);
    }
    let mut baseline: Vec<(&'static str, Vec<u8>)> = Vec::new();
    for seed in &kind.seeds {
        if !baseline.iter().any(|(file, _)| *file == seed.file) {
            work.write(seed.file, &seed.bytes);
            baseline.push((seed.file, seed.bytes.clone()));
        }
    }
    let mut runner = Runner {
        kind: &kind,
        work: &work,
        baseline,
        stats: Stats::default(),
    };

    for (file, bytes) in corpus(name) {
        if runner.stats.hung {
            break;
        }
        runner.case(&file, target_for(&kind, &file), &bytes);
    }
    for (label, bytes) in regressions(&kind) {
        if runner.stats.hung {
            break;
        }
        runner.case(label, kind.seeds[0].file, &bytes);
    }
    let stream = base_seed() ^ fnv(name.as_bytes());
    for index in 0..cases() {
        if runner.stats.hung {
            break;
        }
        let mut rng = Rng::stream(stream, index as u64);
        let entropy: Vec<u8> = (0..ENTROPY_BYTES / 8)
            .flat_map(|_| rng.next_u64().to_le_bytes())
            .collect();
        let mut u = Unstructured::new(&entropy);
        let seed = &kind.seeds[below(&mut u, kind.seeds.len()).unwrap_or(0)];
        let input = mutate(seed, &mut u);
        runner.case(&index.to_string(), seed.file, &input);
    }

    let s = &runner.stats;
    let line = format!(
        "fuzz {name}: {} cases, ok {}, err {}, panics {}, slowest {} ms, largest allocation {:.1} MiB\n",
        s.cases,
        s.ok,
        s.err,
        s.panics,
        s.slowest.as_millis(),
        s.largest as f64 / f64::from(1u32 << 20)
    );
    // Straight to stderr, past the test harness's capture: the line is the run's record.
    let _ = std::io::stderr().write_all(line.as_bytes());
    if !s.failures.is_empty() {
        panic!(
            "{}fuzz {name}: {} failing cases (their inputs are in {}; once fixed, add them to \
             tests/fuzz_corpus/{name}/):\n{}",
            line,
            s.failures.len(),
            failures_dir().display(),
            s.failures.join("\n")
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Mutations.

fn below(u: &mut Unstructured, n: usize) -> ArbResult<usize> {
    if n <= 1 {
        Ok(0)
    } else {
        u.int_in_range(0..=n - 1)
    }
}

/// One of `choices`, which must not be empty.
fn pick<'b, T>(u: &mut Unstructured, choices: &'b [T]) -> ArbResult<&'b T> {
    Ok(&choices[below(u, choices.len())?])
}

fn random_bytes(u: &mut Unstructured, n: usize) -> Vec<u8> {
    (0..n).map(|_| u.arbitrary::<u8>().unwrap_or(0)).collect()
}

fn splice(src: &[u8], range: Range<usize>, with: &[u8]) -> Vec<u8> {
    [&src[..range.start], with, &src[range.end..]].concat()
}

fn find(haystack: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    if needle.is_empty() || from >= haystack.len() {
        return None;
    }
    haystack[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .map(|i| i + from)
}

/// `piece` repeated `times`, fewer where that would pass [`MAX_GROWTH`].
fn repeat_capped(piece: &[u8], times: usize) -> Vec<u8> {
    piece.repeat(times.min(MAX_GROWTH / piece.len().max(1)).max(1))
}

/// One to three mutations of a seed, each on the result of the last.
fn mutate(seed: &Seed, u: &mut Unstructured) -> Vec<u8> {
    let rounds = u.int_in_range(1..=3u8).unwrap_or(1);
    let mut bytes = seed.bytes.clone();
    for _ in 0..rounds {
        let next = match seed.format {
            Format::Text(flavor) => text::mutate(&bytes, flavor, u),
            Format::Png => png::mutate(&bytes, u),
            Format::Tensors => tensors::mutate(&bytes, u),
            Format::BinaryStl => stl::mutate(&bytes, u),
        };
        match next {
            Ok(next) => bytes = next,
            Err(_) => break,
        }
        if bytes.len() > MAX_GROWTH {
            break;
        }
    }
    bytes
}

/// Format-blind: truncation, byte flips, inserted bytes.
fn generic(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    match u.int_in_range(0..=2u8)? {
        0 => truncate(src, u),
        1 => flip_bytes(src, u),
        _ => insert_random(src, u),
    }
}

fn truncate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let at = below(u, src.len())?;
    Ok(src[..at].to_vec())
}

fn flip_bytes(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let mut bytes = src.to_vec();
    if bytes.is_empty() {
        bytes.push(u.arbitrary()?);
        return Ok(bytes);
    }
    for _ in 0..u.int_in_range(1..=8u8)? {
        let i = below(u, bytes.len())?;
        if u.arbitrary::<bool>()? {
            bytes[i] ^= 1u8 << u.int_in_range(0..=7u8)?;
        } else {
            bytes[i] = u.arbitrary()?;
        }
    }
    Ok(bytes)
}

fn insert_random(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let at = below(u, src.len() + 1)?;
    let n = u.int_in_range(1..=64usize)?;
    let bytes = random_bytes(u, n);
    Ok(splice(src, at..at, &bytes))
}

/// Numbers a text field may be given instead of its own.
const NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "Infinity",
    "-Infinity",
    "infinity",
    "-1",
    "0",
    "-0",
    "-0.0",
    "1",
    "2",
    "0.5",
    "1e39",
    "-1e39",
    "3.4028236e38",
    "1e-46",
    "4294967295",
    "4294967296",
    "-4294967296",
    "2147483648",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1e300",
    "-1e300",
    "1e309",
    "4096",
    "8192",
    "8193",
    "65536",
    "16777217",
    "1000001",
];

/// Text formats: tokens, lines, blocks, nesting, and format-specific pieces.
mod text {
    use super::*;

    #[derive(Clone, Copy, PartialEq, Eq)]
    pub enum Tk {
        Num,
        Word,
        Punct,
        Space,
        Other,
    }

    #[derive(Clone, Copy)]
    pub struct Tok {
        pub kind: Tk,
        pub start: usize,
        pub end: usize,
    }

    impl Tok {
        fn range(&self) -> Range<usize> {
            self.start..self.end
        }
    }

    /// Where a number starting at `i` ends: sign, digits, fraction, exponent.
    fn number_end(b: &[u8], i: usize) -> Option<usize> {
        let digit = |k: usize| b.get(k).is_some_and(u8::is_ascii_digit);
        let mut j = i;
        if matches!(b[j], b'-' | b'+') {
            j += 1;
        }
        let int_start = j;
        while digit(j) {
            j += 1;
        }
        let mut any = j > int_start;
        if b.get(j) == Some(&b'.') && (any || digit(j + 1)) {
            j += 1;
            while digit(j) {
                j += 1;
                any = true;
            }
        }
        if !any {
            return None;
        }
        if matches!(b.get(j), Some(b'e' | b'E')) {
            let mut k = j + 1;
            if matches!(b.get(k), Some(b'-' | b'+')) {
                k += 1;
            }
            if digit(k) {
                while digit(k) {
                    k += 1;
                }
                j = k;
            }
        }
        Some(j)
    }

    pub fn tokenize(b: &[u8]) -> Vec<Tok> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < b.len() {
            let c = b[i];
            let start = i;
            let kind = if let Some(end) = number_end(b, i) {
                i = end;
                Tk::Num
            } else if c.is_ascii_alphabetic() || c == b'_' {
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                Tk::Word
            } else if c.is_ascii_whitespace() {
                while i < b.len() && b[i].is_ascii_whitespace() {
                    i += 1;
                }
                Tk::Space
            } else if c.is_ascii_punctuation() {
                i += 1;
                Tk::Punct
            } else {
                while i < b.len() && !(b[i].is_ascii_graphic() || b[i].is_ascii_whitespace()) {
                    i += 1;
                }
                Tk::Other
            };
            out.push(Tok {
                kind,
                start,
                end: i,
            });
        }
        out
    }

    fn is(src: &[u8], t: &Tok, c: u8) -> bool {
        t.kind == Tk::Punct && src[t.start] == c
    }

    fn indices(toks: &[Tok], keep: impl Fn(&Tok) -> bool) -> Vec<usize> {
        (0..toks.len()).filter(|&i| keep(&toks[i])).collect()
    }

    /// Each line with its newline.
    fn lines(src: &[u8]) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for (i, &b) in src.iter().enumerate() {
            if b == b'\n' {
                out.push(start..i + 1);
                start = i + 1;
            }
        }
        if start < src.len() {
            out.push(start..src.len());
        }
        out
    }

    /// A bracketed block or an XML element: all of it, and what is inside.
    struct Block {
        outer: Range<usize>,
        inner: Range<usize>,
        /// XML: the start tag and the element's name.
        start_tag: Range<usize>,
        name: Range<usize>,
        self_closing: bool,
    }

    fn bracket_blocks(src: &[u8], toks: &[Tok]) -> Vec<Block> {
        let mut stack: Vec<(u8, Tok)> = Vec::new();
        let mut out = Vec::new();
        for t in toks.iter().filter(|t| t.kind == Tk::Punct) {
            match src[t.start] {
                c @ (b'(' | b'[' | b'{') => stack.push((c, *t)),
                c @ (b')' | b']' | b'}') => {
                    let opener = match c {
                        b')' => b'(',
                        b']' => b'[',
                        _ => b'{',
                    };
                    if stack.last().is_some_and(|(o, _)| *o == opener) {
                        let (_, open) = stack.pop().unwrap();
                        out.push(Block {
                            outer: open.start..t.end,
                            inner: open.end..t.start,
                            start_tag: open.range(),
                            name: open.range(),
                            self_closing: false,
                        });
                    }
                }
                _ => {}
            }
        }
        out
    }

    fn xml_elements(src: &[u8], toks: &[Tok]) -> Vec<Block> {
        let mut stack: Vec<(Range<usize>, Range<usize>)> = Vec::new();
        let mut out = Vec::new();
        let mut k = 0;
        while k < toks.len() {
            if !is(src, &toks[k], b'<') {
                k += 1;
                continue;
            }
            let Some(end) = (k + 1..toks.len()).find(|&j| is(src, &toks[j], b'>')) else {
                break;
            };
            let tag = toks[k].start..toks[end].end;
            match toks.get(k + 1) {
                Some(n) if n.kind == Tk::Word => {
                    if is(src, &toks[end - 1], b'/') {
                        out.push(Block {
                            outer: tag.clone(),
                            inner: tag.end..tag.end,
                            start_tag: tag,
                            name: n.range(),
                            self_closing: true,
                        });
                    } else {
                        stack.push((n.range(), tag));
                    }
                }
                Some(n) if is(src, n, b'/') => {
                    if let Some(close) = toks.get(k + 2).filter(|t| t.kind == Tk::Word) {
                        let name = &src[close.range()];
                        if let Some(at) = stack.iter().rposition(|(n, _)| &src[n.clone()] == name) {
                            let (name, start_tag) = stack[at].clone();
                            stack.truncate(at);
                            out.push(Block {
                                outer: start_tag.start..tag.end,
                                inner: start_tag.end..tag.start,
                                start_tag,
                                name,
                                self_closing: false,
                            });
                        }
                    }
                }
                // Comments, declarations, processing instructions.
                _ => {}
            }
            k = end + 1;
        }
        out
    }

    fn blocks(src: &[u8], toks: &[Tok], flavor: Flavor) -> Vec<Block> {
        match flavor {
            Flavor::Json | Flavor::Ron => bracket_blocks(src, toks),
            Flavor::Xml => xml_elements(src, toks),
            Flavor::Obj | Flavor::Mtl | Flavor::Stl => Vec::new(),
        }
    }

    fn separator(flavor: Flavor) -> &'static [u8] {
        match flavor {
            Flavor::Json | Flavor::Ron => b", ",
            Flavor::Xml | Flavor::Obj | Flavor::Mtl | Flavor::Stl => b"\n",
        }
    }

    pub fn mutate(src: &[u8], flavor: Flavor, u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        let toks = tokenize(src);
        let out = match u.int_in_range(0..=20u8)? {
            0..=2 => replace_number(src, &toks, u)?,
            3 => perturb_number(src, &toks, u)?,
            4 => replace_word(src, &toks, u)?,
            5 => replace_quoted(src, &toks, u)?,
            6 => swap_tokens(src, &toks, u)?,
            7 => delete_token(src, &toks, u)?,
            8 => duplicate_token(src, &toks, flavor, u)?,
            9 => delete_lines(src, u)?,
            10 => duplicate_lines(src, u)?,
            11 => swap_lines(src, u)?,
            12 => delete_block(src, &toks, flavor, u)?,
            13 => duplicate_block(src, &toks, flavor, u)?,
            14 | 15 => nest(src, &toks, flavor, u)?,
            16 | 17 => structural(src, &toks, flavor, u)?,
            18 => Some(insert_snippet(src, u)?),
            19 => Some(truncate(src, u)?),
            _ => Some(flip_bytes(src, u)?),
        };
        match out {
            Some(out) => Ok(out),
            None => generic(src, u),
        }
    }

    /// A number becomes NaN, inf, a huge or negative value, 400 digits...; sometimes every
    /// number of its line (`v nan nan nan`).
    fn replace_number(
        src: &[u8],
        toks: &[Tok],
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let numbers = indices(toks, |t| t.kind == Tk::Num);
        if numbers.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &numbers)?];
        let value: Vec<u8> = if u.ratio(1u8, 12u8)? {
            b"9".repeat(400)
        } else {
            pick(u, NUMBERS)?.as_bytes().to_vec()
        };
        if !u.ratio(1u8, 4u8)? {
            return Ok(Some(splice(src, t.range(), &value)));
        }
        let line_start = src[..t.start]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |i| i + 1);
        let line_end = find(src, b"\n", t.start).unwrap_or(src.len());
        // In one pass: a line can hold 100,000 numbers (a face with that many corners).
        let mut budget = MAX_GROWTH / value.len().max(1);
        let mut out = Vec::with_capacity(src.len());
        let mut copied = 0;
        for &i in &numbers {
            let n = toks[i];
            if n.start >= line_start && n.end <= line_end && budget > 0 {
                out.extend_from_slice(&src[copied..n.start]);
                out.extend_from_slice(&value);
                copied = n.end;
                budget -= 1;
            }
        }
        out.extend_from_slice(&src[copied..]);
        Ok(Some(out))
    }

    /// A number negated, scaled by 1e6 or 1e30, off by one, past 2³²...
    fn perturb_number(
        src: &[u8],
        toks: &[Tok],
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let numbers = indices(toks, |t| t.kind == Tk::Num);
        if numbers.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &numbers)?];
        let x: f64 = std::str::from_utf8(&src[t.range()])
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0.0);
        let y = match u.int_in_range(0..=7u8)? {
            0 => -x,
            1 => x * 1e6,
            2 => x * 1e30,
            3 => x + 1.0,
            4 => x - 1.0,
            5 => x / 1e6,
            6 => x + 4_294_967_296.0,
            _ => x.trunc(),
        };
        let text = if y.fract() == 0.0 && y.abs() < 1e18 {
            format!("{}", y as i64)
        } else {
            format!("{y}")
        };
        Ok(Some(splice(src, t.range(), text.as_bytes())))
    }

    const WORDS: &[&str] = &[
        "NaN",
        "inf",
        "true",
        "false",
        "null",
        "None",
        "Some",
        "x",
        "box",
        "sphere",
        "cylinder",
        "mesh",
        "F32",
        "prismatic",
        "revolute",
        "continuous",
        "fixed",
        "floating",
        "planar",
    ];

    /// A word becomes another word of the file (a field name, an enum variant, a keyword) or
    /// a keyword of some format.
    fn replace_word(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let words = indices(toks, |t| t.kind == Tk::Word);
        if words.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &words)?];
        let with: Vec<u8> = if u.arbitrary::<bool>()? {
            src[toks[*pick(u, &words)?].range()].to_vec()
        } else {
            pick(u, WORDS)?.as_bytes().to_vec()
        };
        Ok(Some(splice(src, t.range(), &with)))
    }

    const STRINGS: &[&str] = &[
        "",
        " ",
        ".",
        "..",
        "./",
        "../escape.png",
        "/nonexistent/absolute.png",
        "a/../../b.png",
        "summary.json",
        "script.ron",
        "out/recording.rrd",
        "NaN",
        "\\u0000",
        "\\ud800",
        "\\",
        "é",
        "file://part.obj",
        "package://x/part.obj",
    ];

    /// What is between two quotes becomes another quoted string of the file (a link name, an
    /// object or camera name, a key) or a path that tries to leave its folder.
    fn replace_quoted(
        src: &[u8],
        toks: &[Tok],
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let quotes = indices(toks, |t| {
            is(src, t, b'"') && (t.start == 0 || src[t.start - 1] != b'\\')
        });
        let spans: Vec<Range<usize>> = quotes
            .chunks_exact(2)
            .map(|pair| toks[pair[0]].end..toks[pair[1]].start)
            .collect();
        if spans.is_empty() {
            return Ok(None);
        }
        let span = pick(u, &spans)?.clone();
        let with: Vec<u8> = match u.int_in_range(0..=4u8)? {
            0 | 1 => src[pick(u, &spans)?.clone()].to_vec(),
            2 => b"a".repeat(70_000),
            _ => pick(u, STRINGS)?.as_bytes().to_vec(),
        };
        Ok(Some(splice(src, span, &with)))
    }

    fn solid(toks: &[Tok]) -> Vec<usize> {
        indices(toks, |t| t.kind != Tk::Space)
    }

    fn swap_tokens(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let solid = solid(toks);
        if solid.len() < 2 {
            return Ok(None);
        }
        let (a, b) = (*pick(u, &solid)?, *pick(u, &solid)?);
        let (a, b) = (toks[a.min(b)], toks[a.max(b)]);
        if a.start == b.start {
            return Ok(None);
        }
        Ok(Some(
            [
                &src[..a.start],
                &src[b.range()],
                &src[a.end..b.start],
                &src[a.range()],
                &src[b.end..],
            ]
            .concat(),
        ))
    }

    fn delete_token(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let solid = solid(toks);
        if solid.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &solid)?];
        Ok(Some(splice(src, t.range(), b"")))
    }

    fn duplicate_token(
        src: &[u8],
        toks: &[Tok],
        flavor: Flavor,
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let solid = solid(toks);
        if solid.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &solid)?];
        let times = *pick(u, &[1usize, 2, 100, 10_000])?;
        let sep: &[u8] = if flavor == Flavor::Json || flavor == Flavor::Ron {
            b", "
        } else {
            b" "
        };
        let piece = [sep, &src[t.range()]].concat();
        Ok(Some(splice(
            src,
            t.end..t.end,
            &repeat_capped(&piece, times),
        )))
    }

    fn delete_lines(src: &[u8], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let lines = lines(src);
        if lines.is_empty() {
            return Ok(None);
        }
        let a = below(u, lines.len())?;
        let b = (a + below(u, 4)?).min(lines.len() - 1);
        Ok(Some(splice(src, lines[a].start..lines[b].end, b"")))
    }

    fn duplicate_lines(src: &[u8], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let lines = lines(src);
        if lines.is_empty() {
            return Ok(None);
        }
        let a = below(u, lines.len())?;
        let b = (a + below(u, 8)?).min(lines.len() - 1);
        let mut piece = src[lines[a].start..lines[b].end].to_vec();
        if piece.last() != Some(&b'\n') {
            piece.push(b'\n');
        }
        let times = *pick(u, &[1usize, 2, 10, 100, 1000, 100_000])?;
        let at = lines[b].end;
        let mut out = src[..at].to_vec();
        if out.last().is_some_and(|&c| c != b'\n') {
            out.push(b'\n');
        }
        out.extend(repeat_capped(&piece, times));
        out.extend_from_slice(&src[at..]);
        Ok(Some(out))
    }

    fn swap_lines(src: &[u8], u: &mut Unstructured) -> ArbResult<Option<Vec<u8>>> {
        let lines = lines(src);
        if lines.len() < 2 {
            return Ok(None);
        }
        let mut order: Vec<Range<usize>> = lines.clone();
        let (a, b) = (below(u, lines.len())?, below(u, lines.len())?);
        order.swap(a, b);
        let mut out = Vec::with_capacity(src.len() + 1);
        for line in order {
            out.extend_from_slice(&src[line]);
            if out.last() != Some(&b'\n') {
                out.push(b'\n');
            }
        }
        Ok(Some(out))
    }

    /// A block or element goes, or only its content.
    fn delete_block(
        src: &[u8],
        toks: &[Tok],
        flavor: Flavor,
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let blocks = blocks(src, toks, flavor);
        if blocks.is_empty() {
            return Ok(None);
        }
        let block = pick(u, &blocks)?;
        let range = if u.arbitrary::<bool>()? {
            block.outer.clone()
        } else {
            block.inner.clone()
        };
        Ok(Some(splice(src, range, b"")))
    }

    /// A block or element repeated, up to 100,000 times (an array that long, 100,000 links).
    fn duplicate_block(
        src: &[u8],
        toks: &[Tok],
        flavor: Flavor,
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let blocks = blocks(src, toks, flavor);
        if blocks.is_empty() {
            return Ok(None);
        }
        let block = pick(u, &blocks)?;
        let times = *pick(u, &[1usize, 2, 10, 1000, 100_000])?;
        let piece = [separator(flavor), &src[block.outer.clone()]].concat();
        let at = block.outer.end;
        Ok(Some(splice(src, at..at, &repeat_capped(&piece, times))))
    }

    /// Nesting, up to 100,000 deep: a token, an element or the whole document wrapped, or
    /// openers without their closers, or an empty nest put in.
    fn nest(
        src: &[u8],
        toks: &[Tok],
        flavor: Flavor,
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        let pairs: &[(&str, &str)] = match flavor {
            Flavor::Json => &[("[", "]"), ("{\"a\": ", "}"), ("[0, ", "]")],
            Flavor::Ron => &[("[", "]"), ("(", ")"), ("Some(", ")"), ("(a: ", ")")],
            Flavor::Xml => &[
                ("<x>", "</x>"),
                ("<link>", "</link>"),
                ("<visual>", "</visual>"),
                ("<geometry>", "</geometry>"),
            ],
            Flavor::Obj | Flavor::Mtl | Flavor::Stl => return Ok(None),
        };
        let depth = *pick(u, &[2usize, 63, 64, 65, 127, 128, 129, 1000, 100_000])?;
        let (mut open, mut close) = {
            let (o, c) = *pick(u, pairs)?;
            (o.as_bytes().to_vec(), c.as_bytes().to_vec())
        };
        let mode = u.int_in_range(0..=4u8)?;
        // Where nesting goes in: before a token, or for XML after a tag.
        let places = if flavor == Flavor::Xml {
            indices(toks, |t| is(src, t, b'>'))
        } else {
            solid(toks)
        };
        if places.is_empty() {
            return Ok(None);
        }
        let t = toks[*pick(u, &places)?];
        let mut wrapped = if flavor == Flavor::Xml {
            t.end..t.end
        } else {
            t.range()
        };
        if mode == 4 {
            // An element inside copies of itself, or a token inside copies of its block.
            let blocks: Vec<Block> = blocks(src, toks, flavor)
                .into_iter()
                .filter(|b| !b.self_closing)
                .collect();
            if blocks.is_empty() {
                return Ok(None);
            }
            let b = pick(u, &blocks)?;
            open = src[b.start_tag.clone()].to_vec();
            close = if flavor == Flavor::Xml {
                [b"</".as_slice(), &src[b.name.clone()], b">"].concat()
            } else {
                src[b.inner.end..b.outer.end].to_vec()
            };
            wrapped = b.outer.clone();
        }
        let depth = depth
            .min(MAX_GROWTH / (open.len() + close.len()).max(1))
            .max(1);
        let (open, close) = (open.repeat(depth), close.repeat(depth));
        Ok(Some(match mode {
            1 => [open.as_slice(), src, &close].concat(),
            2 => splice(src, wrapped.start..wrapped.start, &open),
            3 => splice(src, wrapped.start..wrapped.start, &[open, close].concat()),
            _ => [
                &src[..wrapped.start],
                &open,
                &src[wrapped.clone()],
                &close,
                &src[wrapped.end..],
            ]
            .concat(),
        }))
    }

    const SNIPPETS: &[&str] = &[
        "\0",
        "\u{feff}",
        "\u{fffd}",
        "\r",
        "\r\n",
        "\n",
        "\"",
        "'",
        "\\",
        "\\u0000",
        "<",
        ">",
        "</",
        "/>",
        "]]>",
        "<!--",
        "-->",
        "<?",
        "?>",
        "&",
        "&amp;",
        "&#0;",
        "&#x110000;",
        "&nosuch;",
        "#",
        "//",
        "/*",
        "*/",
        "(",
        ")",
        "[",
        "]",
        "{",
        "}",
        ",",
        ":",
        ";",
        "r#\"",
        "\"#",
        "b\"",
        "e",
        "E+",
        "-",
        "+",
        ".",
        "0x",
        "1_000",
    ];

    /// A piece of syntax, or a byte that is not UTF-8, anywhere.
    fn insert_snippet(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        let at = below(u, src.len() + 1)?;
        let piece: Vec<u8> = if u.ratio(1u8, 8u8)? {
            vec![*pick(u, &[0xffu8, 0xfe, 0xc0, 0x80, 0xed])?]
        } else {
            pick(u, SNIPPETS)?.as_bytes().to_vec()
        };
        Ok(splice(src, at..at, &piece))
    }

    /// Where a new line can go: the start of a random line.
    fn line_start(src: &[u8], u: &mut Unstructured) -> ArbResult<usize> {
        let lines = lines(src);
        Ok(if lines.is_empty() {
            0
        } else {
            lines[below(u, lines.len() + 1)?.min(lines.len() - 1)].start
        })
    }

    const OBJ_LINES: &[&str] = &[
        "v nan nan nan",
        "v inf 0 0",
        "v 1e39 0 0",
        "v 1000001 0 0",
        "v 0 0 0 2 0 0",
        "v 0 0 0 nan 0.5 0.5",
        "v 1 2",
        "v",
        "vt nan nan",
        "vt",
        "vn nan nan nan",
        "f 1 2 3",
        "f 1 1 1",
        "f 0 0 0",
        "f 1 2 4294967296",
        "f -1 -2 -3",
        "f -100000000000 1 2",
        "f 1/99 2/1 3/1",
        "f 1//1 2//1 3//1",
        "f 1/ 2/ 3/",
        "f 1 2",
        "f",
        "mtllib model.mtl",
        "mtllib missing.mtl",
        "mtllib ../model.mtl",
        "mtllib model.obj",
        "mtllib .",
        "mtllib",
        "usemtl textured",
        "usemtl missing",
        "usemtl",
        "o",
        "s 1",
        "l 1 2",
        "curv 0 1 1 2",
    ];

    const MTL_LINES: &[&str] = &[
        "newmtl",
        "newmtl textured",
        "newmtl fuzz",
        "Kd nan nan nan",
        "Kd 1e39 0 0",
        "Kd -1 0 0",
        "Kd 2 0 0",
        "Kd 1 1",
        "Kd",
        "map_Kd",
        "map_Kd missing.png",
        "map_Kd tex.png",
        "map_Kd -s 1 1 1 tex.png",
        "map_Kd .",
        "map_Kd model.mtl",
        "map_Kd ../tex.png",
        "Ns nan",
        "illum 2",
    ];

    const STL_LINES: &[&str] = &[
        "solid",
        "solid fuzz",
        "endsolid",
        "facet normal nan nan nan",
        "facet normal 0 0 1",
        "outer loop",
        "endloop",
        "endfacet",
        "vertex nan nan nan",
        "vertex inf 0 0",
        "vertex 1e39 0 0",
        "vertex 1000001 0 0",
        "vertex 0 0",
        "vertex 0 0 0 0",
        "vertex",
    ];

    /// Pieces that mean something in the format: a URDF joint that closes a cycle, odd
    /// geometry, an entity bomb; a JSON member; RON extensions; OBJ, MTL and STL statements.
    fn structural(
        src: &[u8],
        toks: &[Tok],
        flavor: Flavor,
        u: &mut Unstructured,
    ) -> ArbResult<Option<Vec<u8>>> {
        Ok(Some(match flavor {
            Flavor::Json => {
                let braces = indices(toks, |t| is(src, t, b'{'));
                if braces.is_empty() {
                    return Ok(None);
                }
                let at = toks[*pick(u, &braces)?].end;
                let key = *pick(
                    u,
                    &[
                        "nest",
                        "frames",
                        "w",
                        "h",
                        "objects",
                        "grasps",
                        "__metadata__",
                        "extra",
                        "name",
                    ],
                )?;
                let value = match u.int_in_range(0..=5u8)? {
                    0 => number(u)?.to_string(),
                    1 => "[]".into(),
                    2 => "{}".into(),
                    3 => "null".into(),
                    4 => "\"text\"".into(),
                    _ => format!("{}{}", "[".repeat(200), "]".repeat(200)),
                };
                splice(src, at..at, format!("\"{key}\": {value}, ").as_bytes())
            }
            Flavor::Ron => {
                if u.arbitrary::<bool>()? {
                    let extensions = *pick(
                        u,
                        &[
                            "implicit_some",
                            "unwrap_newtypes",
                            "unwrap_variant_newtypes",
                            "explicit_struct_names",
                            "implicit_some, unwrap_newtypes, unwrap_variant_newtypes",
                            "no_such_extension",
                        ],
                    )?;
                    [format!("#![enable({extensions})]\n").as_bytes(), src].concat()
                } else {
                    let parens = indices(toks, |t| is(src, t, b'('));
                    if parens.is_empty() {
                        return Ok(None);
                    }
                    let at = toks[*pick(u, &parens)?].end;
                    let key = *pick(
                        u,
                        &[
                            "image_size",
                            "bin",
                            "objects",
                            "cameras",
                            "commands",
                            "model",
                            "name",
                            "zz",
                        ],
                    )?;
                    let value = match u.int_in_range(0..=5u8)? {
                        0 => number(u)?.to_string(),
                        1 => "None".into(),
                        2 => "Some(NaN)".into(),
                        3 => "[]".into(),
                        4 => "\"\"".into(),
                        _ => "Some((centre: (NaN, 0.0), inner_size: (0.4, 0.2)))".into(),
                    };
                    splice(src, at..at, format!("{key}: {value}, ").as_bytes())
                }
            }
            Flavor::Xml => xml_piece(src, toks, u)?,
            Flavor::Obj | Flavor::Mtl | Flavor::Stl => {
                let list = match flavor {
                    Flavor::Obj => OBJ_LINES,
                    Flavor::Mtl => MTL_LINES,
                    _ => STL_LINES,
                };
                let line = if flavor == Flavor::Obj && u.ratio(1u8, 16u8)? {
                    // One face with 100,000 corners: a fan of 99,998 triangles.
                    format!("f{}\n", " 1 2 3".repeat(33_334))
                } else {
                    format!("{}\n", pick(u, list)?)
                };
                let at = line_start(src, u)?;
                let times = *pick(u, &[1usize, 1, 1, 1000])?;
                splice(src, at..at, &repeat_capped(line.as_bytes(), times))
            }
        }))
    }

    /// A number for a new field: odd or ordinary.
    fn number(u: &mut Unstructured) -> ArbResult<&'static str> {
        Ok(if u.arbitrary::<bool>()? {
            *pick(u, NUMBERS)?
        } else {
            *pick(u, &["0.05", "0.1", "1", "-0.05", "0"])?
        })
    }

    /// URDF geometry with odd sizes, or a mesh file that is missing, of another format, a
    /// URDF, outside the folder.
    fn geometry(u: &mut Unstructured) -> ArbResult<String> {
        let (n1, n2, n3) = (number(u)?, number(u)?, number(u)?);
        Ok(match u.int_in_range(0..=4u8)? {
            0 => format!("<box size=\"{n1} {n2} {n3}\"/>"),
            1 => format!("<cylinder radius=\"{n1}\" length=\"{n2}\"/>"),
            2 => format!("<sphere radius=\"{n1}\"/>"),
            3 => format!("<capsule radius=\"{n1}\" length=\"{n2}\"/>"),
            _ => {
                let file = *pick(
                    u,
                    &[
                        "part.obj",
                        "part.stl",
                        "missing.obj",
                        "robot.urdf",
                        "gripper.urdf",
                        "../part.obj",
                        "",
                        ".",
                        "part.OBJ",
                        "package://x/part.obj",
                        "file://part.obj",
                    ],
                )?;
                format!("<mesh filename=\"{file}\" scale=\"{n1} {n2} {n3}\"/>")
            }
        })
    }

    fn xml_piece(src: &[u8], toks: &[Tok], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        // Link names, from `<link name="...">`.
        let mut links: Vec<String> = Vec::new();
        let mut from = 0;
        while let Some(at) = find(src, b"<link name=\"", from) {
            let start = at + b"<link name=\"".len();
            let end = find(src, b"\"", start).unwrap_or(src.len());
            links.push(String::from_utf8_lossy(&src[start..end]).into_owned());
            from = end;
        }
        links.push("missing".into());
        let a = pick(u, &links)?.clone();
        let b = pick(u, &links)?.clone();
        let end = find(src, b"</robot>", 0).unwrap_or(src.len());
        let before_end = |piece: String| splice(src, end..end, format!("{piece}\n").as_bytes());
        Ok(match u.int_in_range(0..=7u8)? {
            // A joint between any two links: a cycle, a self-joint, a second parent, a
            // missing link.
            0 | 1 => {
                let kind = *pick(
                    u,
                    &[
                        "fixed",
                        "prismatic",
                        "revolute",
                        "continuous",
                        "floating",
                        "planar",
                    ],
                )?;
                before_end(format!(
                    "<joint name=\"fuzz_joint\" type=\"{kind}\"><parent link=\"{a}\"/><child \
                     link=\"{b}\"/><limit lower=\"{}\" upper=\"{}\" effort=\"{}\" \
                     velocity=\"1\"/></joint>",
                    number(u)?,
                    number(u)?,
                    number(u)?
                ))
            }
            // A link of the same name, or one joined to nothing.
            2 => before_end(format!("<link name=\"{a}\"/><link name=\"fuzz_orphan\"/>")),
            // A link with odd collision and visual geometry and mass.
            3 | 4 => {
                let (collision, visual) = (geometry(u)?, geometry(u)?);
                let (m, i1, i2) = (number(u)?, number(u)?, number(u)?);
                before_end(format!(
                    "<link name=\"fuzz_link\"><inertial><mass value=\"{m}\"/><inertia \
                     ixx=\"{i1}\" ixy=\"0\" ixz=\"0\" iyy=\"{i2}\" iyz=\"0\" izz=\"{i1}\"/>\
                     </inertial><visual><geometry>{visual}</geometry><material \
                     name=\"fuzz\"><color rgba=\"{m} {i1} {i2} 1\"/></material></visual>\
                     <collision><origin xyz=\"{i1} 0 0\" rpy=\"{i2} 0 0\"/><geometry>\
                     {collision}</geometry></collision></link><joint name=\"fuzz_link_joint\" \
                     type=\"fixed\"><parent link=\"{a}\"/><child link=\"fuzz_link\"/></joint>"
                ))
            }
            // An entity that expands a thousandfold.
            5 => {
                let doctype = b"<!DOCTYPE robot [<!ENTITY a \"aaaaaaaaaaaaaaaaaaaa\"><!ENTITY b \
                    \"&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;\"><!ENTITY c \"&b;&b;&b;&b;&b;&b;&b;&b;&b;\
                    &b;\">]>\n";
                let with = before_end("<link name=\"&c;\"/>".into());
                let at = find(&with, b"?>", 0).map_or(0, |i| i + 2);
                splice(&with, at..at, doctype)
            }
            // Markup the nesting check must skip as the XML parser does.
            _ => {
                let tags = indices(toks, |t| is(src, t, b'>'));
                let at = if tags.is_empty() {
                    0
                } else {
                    toks[*pick(u, &tags)?].end
                };
                let piece = *pick(
                    u,
                    &[
                        "<!-- <link> -->",
                        "<![CDATA[<link><link>]]>",
                        "<?pi <link> ?>",
                        "<!-- -- -->",
                        "<![CDATA[",
                        "<!--",
                        "<?",
                        "<a b='>'><c d=\"<\"/></a>",
                    ],
                )?;
                splice(src, at..at, piece.as_bytes())
            }
        })
    }
}

/// CRC-32 as PNG chunks use it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// PNG: header fields, chunk lengths, chunks and image data, with CRCs recomputed so that the
/// decoder gets past them.
mod png {
    use super::*;

    const SIDES: &[u32] = &[
        0,
        1,
        2,
        255,
        4096,
        4097,
        8191,
        8192,
        8193,
        16_384,
        65_535,
        65_536,
        100_000,
        1 << 24,
        0x7fff_ffff,
        0x8000_0000,
        u32::MAX,
    ];

    #[derive(Clone, Copy)]
    struct Chunk {
        /// Offset of its length field.
        at: usize,
        len: usize,
        kind: [u8; 4],
    }

    impl Chunk {
        fn data(&self) -> Range<usize> {
            self.at + 8..self.at + 8 + self.len
        }

        fn end(&self) -> usize {
            self.at + 12 + self.len
        }
    }

    fn chunks(b: &[u8]) -> Vec<Chunk> {
        let mut out = Vec::new();
        let mut at = 8;
        while at + 12 <= b.len() {
            let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
            if at + 12 + len > b.len() {
                break;
            }
            let kind = [b[at + 4], b[at + 5], b[at + 6], b[at + 7]];
            out.push(Chunk { at, len, kind });
            at += 12 + len;
        }
        out
    }

    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let body = [kind.as_slice(), data].concat();
        [
            (data.len() as u32).to_be_bytes().as_slice(),
            &body,
            &crc32(&body).to_be_bytes(),
        ]
        .concat()
    }

    fn refresh_crc(b: &mut [u8], c: Chunk) {
        let crc = crc32(&b[c.at + 4..c.at + 8 + c.len]);
        b[c.at + 8 + c.len..c.end()].copy_from_slice(&crc.to_be_bytes());
    }

    fn adler32(bytes: &[u8]) -> u32 {
        let (mut a, mut b) = (1u32, 0u32);
        for &x in bytes {
            a = (a + u32::from(x)) % 65_521;
            b = (b + a) % 65_521;
        }
        (b << 16) | a
    }

    /// A valid zlib stream of stored blocks holding `data`.
    fn zlib_stored(data: &[u8]) -> Vec<u8> {
        let mut out = vec![0x78, 0x01];
        let blocks: Vec<&[u8]> = if data.is_empty() {
            vec![&[]]
        } else {
            data.chunks(65_535).collect()
        };
        for (i, block) in blocks.iter().enumerate() {
            out.push(u8::from(i + 1 == blocks.len()));
            let n = block.len() as u16;
            out.extend(n.to_le_bytes());
            out.extend((!n).to_le_bytes());
            out.extend_from_slice(block);
        }
        out.extend(adler32(data).to_be_bytes());
        out
    }

    pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        let cs = chunks(src);
        let ihdr = cs
            .first()
            .copied()
            .filter(|c| &c.kind == b"IHDR" && c.len >= 13);
        let idats: Vec<Chunk> = cs.iter().copied().filter(|c| &c.kind == b"IDAT").collect();
        let mut b = src.to_vec();
        let out: Option<Vec<u8>> = match u.int_in_range(0..=13u8)? {
            // The 59-byte file that claims 100000²: width and height, CRC recomputed.
            0..=2 => match ihdr {
                Some(c) => {
                    let d = c.data().start;
                    let (w, h) = (*pick(u, SIDES)?, *pick(u, SIDES)?);
                    match below(u, 3)? {
                        0 => b[d..d + 4].copy_from_slice(&w.to_be_bytes()),
                        1 => b[d + 4..d + 8].copy_from_slice(&h.to_be_bytes()),
                        _ => {
                            b[d..d + 4].copy_from_slice(&w.to_be_bytes());
                            b[d + 4..d + 8].copy_from_slice(&h.to_be_bytes());
                        }
                    }
                    refresh_crc(&mut b, c);
                    Some(b)
                }
                None => None,
            },
            // Bit depth, colour type, compression, filter, interlace.
            3 => match ihdr {
                Some(c) => {
                    let field = below(u, 5)?;
                    let values: &[u8] = match field {
                        0 => &[0, 1, 2, 3, 4, 8, 16, 32, 255],
                        1 => &[0, 1, 2, 3, 4, 5, 6, 7, 255],
                        4 => &[0, 1, 2, 255],
                        _ => &[0, 1, 255],
                    };
                    b[c.data().start + 8 + field] = *pick(u, values)?;
                    refresh_crc(&mut b, c);
                    Some(b)
                }
                None => None,
            },
            // A chunk's length field (not covered by its CRC).
            4 => {
                if cs.is_empty() {
                    None
                } else {
                    let c = *pick(u, &cs)?;
                    let len = c.len as u32;
                    let values = [
                        0,
                        1,
                        len.wrapping_sub(1),
                        len.wrapping_add(1),
                        0x7fff_ffff,
                        0x8000_0000,
                        u32::MAX,
                        1 << 24,
                        1 << 30,
                    ];
                    b[c.at..c.at + 4].copy_from_slice(&pick(u, &values)?.to_be_bytes());
                    Some(b)
                }
            }
            // Corrupt compressed data, CRC recomputed.
            5 => {
                if idats.is_empty() {
                    None
                } else {
                    let c = *pick(u, &idats)?;
                    if c.len > 0 {
                        for _ in 0..u.int_in_range(1..=4u8)? {
                            let i = c.data().start + below(u, c.len)?;
                            b[i] = u.arbitrary()?;
                        }
                    }
                    refresh_crc(&mut b, c);
                    Some(b)
                }
            }
            // A chunk dropped (IHDR, IDAT, IEND...).
            6 => {
                if cs.is_empty() {
                    None
                } else {
                    let c = *pick(u, &cs)?;
                    Some(splice(src, c.at..c.end(), b""))
                }
            }
            // A chunk repeated.
            7 => {
                if cs.is_empty() {
                    None
                } else {
                    let c = *pick(u, &cs)?;
                    let times = *pick(u, &[1usize, 2, 100, 10_000])?;
                    let piece = repeat_capped(&src[c.at..c.end()], times);
                    Some(splice(src, c.end()..c.end(), &piece))
                }
            }
            // A chunk put in after IHDR or before the last chunk.
            8 | 9 => {
                let extra = extra_chunk(u)?;
                let at = match (ihdr, cs.last()) {
                    (Some(h), Some(last)) => {
                        if u.arbitrary::<bool>()? {
                            h.end()
                        } else {
                            last.at
                        }
                    }
                    _ => 8.min(src.len()),
                };
                Some(splice(src, at..at, &extra))
            }
            // The image data replaced by a valid zlib stream of too little, too much or
            // badly filtered data.
            10 => {
                if idats.is_empty() {
                    None
                } else {
                    let n = *pick(u, &[0usize, 1, 2, 17, 64, 1000, 100_000])?;
                    let data = random_bytes(u, n);
                    let first = idats[0];
                    let mut out = src[..first.at].to_vec();
                    out.extend(chunk(b"IDAT", &zlib_stored(&data)));
                    let mut at = first.at;
                    for c in cs.iter().filter(|c| c.at >= first.at) {
                        if &c.kind != b"IDAT" {
                            out.extend_from_slice(&src[c.at..c.end()]);
                        }
                        at = c.end();
                    }
                    out.extend_from_slice(&src[at..]);
                    Some(out)
                }
            }
            11 => Some(truncate(src, u)?),
            12 => Some(flip_bytes(src, u)?),
            _ => Some(insert_random(src, u)?),
        };
        match out {
            Some(out) => Ok(out),
            None => generic(src, u),
        }
    }

    /// A chunk the seed does not have: animation control with huge frames, a palette of the
    /// wrong size, compressed text or a colour profile of junk, a second IHDR, an unknown
    /// critical chunk...
    fn side(u: &mut Unstructured) -> ArbResult<[u8; 4]> {
        Ok(pick(u, SIDES)?.to_be_bytes())
    }

    fn junk(u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        let n = below(u, 65)?;
        Ok(random_bytes(u, n))
    }

    fn extra_chunk(u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        Ok(match u.int_in_range(0..=11u8)? {
            0 => {
                let frames = *pick(u, &[0u32, 1, 2, u32::MAX])?;
                chunk(b"acTL", &[frames.to_be_bytes(), [0; 4]].concat())
            }
            1 => {
                let (w, h) = (side(u)?, side(u)?);
                let offset = pick(u, &[0u32, 1, u32::MAX])?.to_be_bytes();
                let tail = [
                    0,
                    1,
                    0,
                    1,
                    *pick(u, &[0u8, 1, 2, 3, 255])?,
                    *pick(u, &[0u8, 1, 2])?,
                ];
                chunk(
                    b"fcTL",
                    &[&[0u8; 4][..], &w, &h, &offset, &offset, &tail].concat(),
                )
            }
            2 => {
                let entries = *pick(u, &[0usize, 1, 2, 256, 257])?;
                chunk(b"PLTE", &random_bytes(u, entries * 3))
            }
            3 => {
                let n = *pick(u, &[0usize, 1, 6, 256, 300])?;
                chunk(b"tRNS", &random_bytes(u, n))
            }
            4 => chunk(
                b"gAMA",
                &pick(u, &[0u32, 1, 45_455, u32::MAX])?.to_be_bytes(),
            ),
            5 => chunk(b"iCCP", &[b"icc\0\0".as_slice(), &junk(u)?].concat()),
            6 => chunk(b"zTXt", &[b"Comment\0\0".as_slice(), &junk(u)?].concat()),
            7 => chunk(
                b"iTXt",
                &[b"Comment\0\x01\0\0\0".as_slice(), &junk(u)?].concat(),
            ),
            8 => {
                let n = *pick(u, &[0usize, 1000, 70_000])?;
                chunk(
                    b"tEXt",
                    &[b"Comment\0".as_slice(), &b"a".repeat(n)].concat(),
                )
            }
            9 => {
                let (w, h) = (side(u)?, side(u)?);
                chunk(b"IHDR", &[&w[..], &h, &[8u8, 6, 0, 0, 0]].concat())
            }
            10 => chunk(b"IDAT", &junk(u)?),
            _ => chunk(
                if u.arbitrary::<bool>()? {
                    b"FUZZ"
                } else {
                    b"fuZz"
                },
                &junk(u)?,
            ),
        })
    }
}

/// Safetensors (weights, latents): the header's length, each tensor's shape, offsets and
/// dtype, the metadata (the decoder config, which the checksum does not cover, the latents'
/// ids, format, version, checksum), and the data with its checksum recomputed.
mod tensors {
    use super::*;
    use serde_json::{Map, Value, json};

    const DIMS: &[u64] = &[
        0,
        1,
        2,
        3,
        7,
        64,
        4096,
        4_294_967_295,
        4_294_967_296,
        1 << 62,
        u64::MAX,
    ];

    const VALUES: &[f32] = &[f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -0.0];

    fn checksum(data: &[u8]) -> String {
        format!("{:016x}", fnv(data))
    }

    fn split(b: &[u8]) -> Option<(Map<String, Value>, usize)> {
        let len = u64::from_le_bytes(b.get(..8)?.try_into().ok()?);
        let end = 8usize.checked_add(usize::try_from(len).ok()?)?;
        match serde_json::from_slice::<Value>(b.get(8..end)?).ok()? {
            Value::Object(header) => Some((header, end)),
            _ => None,
        }
    }

    fn build(header: &Map<String, Value>, data: &[u8], pad: bool) -> Vec<u8> {
        let mut text = serde_json::to_vec(header).unwrap();
        while pad && text.len() % 8 != 0 {
            text.push(b' ');
        }
        [(text.len() as u64).to_le_bytes().as_slice(), &text, data].concat()
    }

    fn set_checksum(header: &mut Map<String, Value>, data: &[u8]) {
        if let Some(Value::Object(meta)) = header.get_mut("__metadata__") {
            meta.insert("checksum".into(), Value::String(checksum(data)));
        }
    }

    pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        let Some((mut header, end)) = split(src) else {
            return generic(src, u);
        };
        let header_len = (end - 8) as u64;
        let mut data = src[end..].to_vec();
        let names: Vec<String> = header
            .keys()
            .filter(|k| *k != "__metadata__")
            .cloned()
            .collect();
        let pad = u.ratio(7u8, 8u8)?;
        Ok(match u.int_in_range(0..=12u8)? {
            // The header's length: 0, one off, past the file, past the cap, u64::MAX.
            0 | 1 => {
                let total = src.len() as u64;
                let values = [
                    0,
                    1,
                    7,
                    8,
                    header_len.saturating_sub(1),
                    header_len + 1,
                    header_len + 8,
                    total,
                    total.saturating_sub(8),
                    1 << 24,
                    (1 << 24) + 1,
                    u64::from(u32::MAX),
                    u64::MAX,
                    u.arbitrary::<u64>()?,
                ];
                let mut out = src.to_vec();
                out[..8].copy_from_slice(&pick(u, &values)?.to_le_bytes());
                out
            }
            // A tensor's shape: a huge or zero dimension, one more or fewer, reversed.
            2 | 3 => {
                if names.is_empty() {
                    return generic(src, u);
                }
                let name = pick(u, &names)?.clone();
                if let Some(Value::Object(entry)) = header.get_mut(&name) {
                    let mut shape: Vec<Value> = entry
                        .get("shape")
                        .and_then(Value::as_array)
                        .cloned()
                        .unwrap_or_default();
                    match u.int_in_range(0..=5u8)? {
                        0 if !shape.is_empty() => {
                            let i = below(u, shape.len())?;
                            shape[i] = json!(*pick(u, DIMS)?);
                        }
                        0 | 1 => shape.push(json!(*pick(u, DIMS)?)),
                        2 => {
                            shape.pop();
                        }
                        3 => shape.reverse(),
                        4 => shape.clear(),
                        _ => shape = vec![json!(4_294_967_296u64), json!(4_294_967_296u64)],
                    }
                    entry.insert("shape".into(), Value::Array(shape));
                }
                build(&header, &data, pad)
            }
            // A tensor's byte range: moved, swapped, overlapping another, past the data.
            4 => {
                if names.is_empty() {
                    return generic(src, u);
                }
                let name = pick(u, &names)?.clone();
                let other = pick(u, &names)?.clone();
                let other_offsets = header
                    .get(&other)
                    .and_then(|e| e.get("data_offsets"))
                    .cloned();
                if let Some(Value::Object(entry)) = header.get_mut(&name) {
                    let offsets: Vec<u64> = entry
                        .get("data_offsets")
                        .and_then(Value::as_array)
                        .map(|a| a.iter().filter_map(Value::as_u64).collect())
                        .unwrap_or_default();
                    let (start, stop) = match offsets[..] {
                        [a, b] => (a, b),
                        _ => (0, 0),
                    };
                    let len = data.len() as u64;
                    let value = match u.int_in_range(0..=4u8)? {
                        0 | 1 => {
                            let values = [
                                0,
                                4,
                                start + 4,
                                stop.saturating_sub(4),
                                stop + 4,
                                len,
                                len + 4,
                                1 << 32,
                                1 << 63,
                                u64::MAX,
                            ];
                            let v = *pick(u, &values)?;
                            if u.arbitrary::<bool>()? {
                                json!([v, stop])
                            } else {
                                json!([start, v])
                            }
                        }
                        2 => json!([stop, start]),
                        3 => other_offsets.unwrap_or_else(|| json!([0, 0])),
                        _ => json!([start, stop, stop]),
                    };
                    entry.insert("data_offsets".into(), value);
                }
                build(&header, &data, pad)
            }
            // A tensor's dtype.
            5 => {
                if names.is_empty() {
                    return generic(src, u);
                }
                let name = pick(u, &names)?.clone();
                let dtypes = [
                    json!("F16"),
                    json!("BF16"),
                    json!("F64"),
                    json!("I32"),
                    json!("U8"),
                    json!("BOOL"),
                    json!("f32"),
                    json!(""),
                    json!("F32 "),
                    json!(32),
                    Value::Null,
                ];
                let dtype = pick(u, &dtypes)?.clone();
                if let Some(Value::Object(entry)) = header.get_mut(&name) {
                    if u.ratio(1u8, 8u8)? {
                        entry.remove("dtype");
                    } else {
                        entry.insert("dtype".into(), dtype);
                    }
                }
                build(&header, &data, pad)
            }
            // Tensors missing, renamed, duplicated (overlapping), added past the data, or not
            // objects at all.
            6 => {
                if names.is_empty() {
                    return generic(src, u);
                }
                let name = pick(u, &names)?.clone();
                let len = data.len() as u64;
                match u.int_in_range(0..=5u8)? {
                    0 => {
                        header.remove(&name);
                    }
                    1 => {
                        let entry = header[&name].clone();
                        header.insert(format!("{name}.copy"), entry);
                    }
                    2 => {
                        let entry = header.remove(&name).unwrap_or(Value::Null);
                        header.insert("renamed".into(), entry);
                    }
                    3 => {
                        header.insert(
                            "extra".into(),
                            json!({"dtype": "F32", "shape": [u64::MAX, 2], "data_offsets": [len, len + 8]}),
                        );
                    }
                    4 => {
                        header.insert(
                            "empty".into(),
                            json!({"dtype": "F32", "shape": [0], "data_offsets": [len, len]}),
                        );
                    }
                    _ => {
                        let junk = [json!(1), json!([]), json!("x"), Value::Null];
                        header.insert(name, pick(u, &junk)?.clone());
                    }
                }
                build(&header, &data, pad)
            }
            // The metadata.
            7 | 8 => {
                match u.int_in_range(0..=7u8)? {
                    0 => {
                        header.remove("__metadata__");
                    }
                    1 => {
                        let junk = [json!([1]), json!("x"), Value::Null, json!(7)];
                        header.insert("__metadata__".into(), pick(u, &junk)?.clone());
                    }
                    op => {
                        if let Some(Value::Object(meta)) = header.get_mut("__metadata__") {
                            metadata(meta, op, u)?;
                        }
                    }
                }
                build(&header, &data, pad)
            }
            // A parameter NaN or infinite, the checksum recomputed (so only the loader's own
            // checks can refuse it).
            9 => {
                if data.len() >= 4 {
                    let i = below(u, data.len() / 4)? * 4;
                    data[i..i + 4].copy_from_slice(&pick(u, VALUES)?.to_le_bytes());
                }
                set_checksum(&mut header, &data);
                build(&header, &data, pad)
            }
            // The data shorter or longer, the checksum recomputed.
            10 => {
                match u.int_in_range(0..=2u8)? {
                    0 => data.truncate(data.len().saturating_sub(4 * (1 + below(u, 4)?))),
                    1 => data.extend(vec![0u8; 4 * (1 + below(u, 4)?)]),
                    _ => data.truncate(below(u, data.len() + 1)?),
                }
                set_checksum(&mut header, &data);
                build(&header, &data, pad)
            }
            // The header's JSON text, mutated as text; its length follows.
            11 => {
                let text = super::text::mutate(&src[8..end], Flavor::Json, u)?;
                [(text.len() as u64).to_le_bytes().as_slice(), &text, &data].concat()
            }
            _ => generic(src, u)?,
        })
    }

    fn metadata(meta: &mut Map<String, Value>, op: u8, u: &mut Unstructured) -> ArbResult<()> {
        match op {
            // The decoder config: a size past the caps, zero, not a multiple of 8, negative,
            // fractional, of the wrong type; a field missing or unknown.
            2 | 3 => {
                let mut config: Value = match meta.get("config") {
                    Some(Value::String(s)) => serde_json::from_str(s).unwrap_or(Value::Null),
                    _ => json!({"latent_dim": 8}),
                };
                if let Value::Object(fields) = &mut config {
                    let keys: Vec<String> = fields.keys().cloned().collect();
                    let values = [
                        json!(0),
                        json!(1),
                        json!(7),
                        json!(8),
                        json!(4096),
                        json!(4104),
                        json!(65_536),
                        json!(1u64 << 32),
                        json!(1u64 << 40),
                        json!(u64::MAX),
                        json!(-1),
                        json!(1.5),
                        json!("8"),
                        Value::Null,
                        json!([8]),
                    ];
                    match u.int_in_range(0..=5u8)? {
                        0..=3 if !keys.is_empty() => {
                            let key = pick(u, &keys)?.clone();
                            fields.insert(key, pick(u, &values)?.clone());
                        }
                        4 if !keys.is_empty() => {
                            fields.remove(pick(u, &keys)?);
                        }
                        _ => {
                            fields.insert("unknown".into(), json!(1));
                        }
                    }
                }
                meta.insert("config".into(), Value::String(config.to_string()));
            }
            // The latents' ids: one twice, none, one fewer, a thousand more, not strings.
            4 => {
                let mut ids: Vec<Value> = match meta.get("ids") {
                    Some(Value::String(s)) => serde_json::from_str(s).unwrap_or_default(),
                    _ => vec![json!("a")],
                };
                match u.int_in_range(0..=4u8)? {
                    0 => {
                        if let Some(first) = ids.first().cloned() {
                            ids.push(first);
                        }
                    }
                    1 => ids.clear(),
                    2 => {
                        ids.pop();
                    }
                    3 => ids.extend((0..1000).map(|i| json!(format!("fuzz_{i}")))),
                    _ => {
                        if let Some(first) = ids.first_mut() {
                            *first = json!(1);
                        }
                    }
                }
                meta.insert("ids".into(), Value::String(Value::Array(ids).to_string()));
            }
            // Format and version.
            5 => {
                let key = *pick(u, &["format", "version"])?;
                let values = [
                    json!(""),
                    json!("1"),
                    json!("2"),
                    json!("nerfgrasp-decoders"),
                    json!("nerfgrasp-latents"),
                    json!("safetensors"),
                    json!(1),
                ];
                meta.insert(key.into(), pick(u, &values)?.clone());
            }
            // The checksum.
            6 => {
                let values = [json!(""), json!("0000000000000000"), json!("zz"), json!(1)];
                if u.arbitrary::<bool>()? {
                    meta.remove("checksum");
                } else {
                    meta.insert("checksum".into(), pick(u, &values)?.clone());
                }
            }
            // A megabyte of metadata.
            _ => {
                meta.insert("note".into(), Value::String("a".repeat(1 << 20)));
            }
        }
        Ok(())
    }
}

/// Binary STL: the triangle count against the file's size, coordinates, an ASCII-looking
/// header.
mod stl {
    use super::*;

    const VALUES: &[f32] = &[
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        f32::MIN,
        1.0e7,
        -1.0e7,
        1.0e6,
        1_000_001.0,
        f32::MIN_POSITIVE,
        -0.0,
        0.0,
        0.5,
    ];

    fn set_count(b: &mut [u8], n: u32) {
        b[80..84].copy_from_slice(&n.to_le_bytes());
    }

    pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
        if src.len() < 84 {
            return generic(src, u);
        }
        let mut b = src.to_vec();
        let count = u32::from_le_bytes([b[80], b[81], b[82], b[83]]);
        let in_file = (b.len() - 84) / 50;
        match u.int_in_range(0..=9u8)? {
            // A count that does not fit the file.
            0 | 1 => {
                let values = [
                    0,
                    1,
                    count.wrapping_sub(1),
                    count.wrapping_add(1),
                    u32::MAX,
                    0x7fff_ffff,
                    10_000_001,
                    1 << 24,
                    in_file as u32 + 1,
                ];
                set_count(&mut b, *pick(u, &values)?);
            }
            // More or fewer triangles, the count following.
            2 => {
                let n = *pick(u, &[0usize, 1, 2, in_file * 2, 1000, 10_000])?;
                let triangles = b[84..84 + in_file * 50].to_vec();
                b.truncate(84);
                if in_file > 0 {
                    for k in 0..n {
                        let t = (k % in_file) * 50;
                        b.extend_from_slice(&triangles[t..t + 50]);
                    }
                }
                set_count(&mut b, if in_file > 0 { n as u32 } else { 0 });
            }
            // A normal or corner coordinate: NaN, infinite, past the coordinate cap.
            3..=5 => {
                if in_file > 0 {
                    let at = 84 + below(u, in_file)? * 50 + below(u, 12)? * 4;
                    b[at..at + 4].copy_from_slice(&pick(u, VALUES)?.to_le_bytes());
                }
            }
            // A header that starts like an ASCII STL.
            6 => b[..11].copy_from_slice(b"solid fuzz\n"),
            // The attribute byte count.
            7 => {
                if in_file > 0 {
                    let at = 84 + below(u, in_file)? * 50 + 48;
                    b[at..at + 2].copy_from_slice(&u16::MAX.to_le_bytes());
                }
            }
            _ => return generic(src, u),
        }
        Ok(b)
    }
}
