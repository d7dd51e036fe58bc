//! The input kinds, one entry each: the valid inputs its cases start from, the files its
//! loaders read beside the input, and the loaders.

use std::path::PathBuf;

use super::loaders::{self, Probes};
use super::seeds::{
    ARM_URDF, CUBE_OBJ, FOV_CAMERA, MODEL_MTL, MODEL_OBJ, OPENCV_TRANSFORMS, PLAIN_MTL,
    SPHERE_SCENE, SYNTHETIC_TRANSFORMS, TETRA, TETRA_OBJ, ascii_stl, binary_stl, grasp_file,
    grasp_list, object_records, png_gray16, png_rgb, png_rgba_1x1, pretty, small_config,
};
use crate::cli::common::repo;

/// Files beside the input, relative to the case folder.
pub type Fixtures = Vec<(&'static str, Vec<u8>)>;

/// The syntax a text seed is written in: what its tokens, blocks and pieces are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flavor {
    Json,
    Ron,
    Xml,
    Obj,
    Mtl,
    Stl,
}

/// Which mutator a seed goes to.
#[derive(Clone, Copy, Debug)]
pub enum Format {
    Text(Flavor),
    Png,
    Tensors,
    BinaryStl,
}

/// A valid input, and the file name it is written under in the case folder.
pub struct Seed {
    pub file: &'static str,
    pub bytes: Vec<u8>,
    pub format: Format,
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

/// An input kind: its seeds, the files beside them, and its loaders.
pub struct Kind {
    pub name: &'static str,
    pub seeds: Vec<Seed>,
    /// Files the loaders read beside the input (an OBJ's MTL and texture, a URDF's meshes).
    pub fixtures: Fixtures,
    pub probes: Probes,
}

impl Kind {
    /// The kind named `name`, as in `tests/fuzz_corpus/`.
    pub fn named(name: &'static str) -> Kind {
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
                loaders::SCENE,
            ),
            "camera" => (
                vec![
                    Seed::new("camera.json", read("scenes/three_boxes.camera.json"), json),
                    Seed::new("camera.json", FOV_CAMERA, json),
                ],
                vec![],
                loaders::CAMERA,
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
                loaders::TRANSFORMS,
            ),
            "grasps" => (
                vec![
                    Seed::new("grasps.json", grasp_file(), json),
                    Seed::new("grasps.json", pretty(&grasp_list()), json),
                ],
                vec![],
                loaders::GRASPS,
            ),
            "object" => (
                object_records()
                    .into_iter()
                    .map(|bytes| Seed::new("object.json", bytes, json))
                    .collect(),
                vec![("mesh.obj", CUBE_OBJ.into())],
                loaders::OBJECT,
            ),
            "png" => (
                [png_rgba_1x1(), png_rgb(16, 12), png_gray16(5, 3)]
                    .into_iter()
                    .map(|bytes| Seed::new("image.png", bytes, Format::Png))
                    .collect(),
                vec![],
                loaders::PNG,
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
                    loaders::WEIGHTS,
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
                loaders::MODEL,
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
                loaders::URDF,
            ),
            "obj" => (
                vec![
                    Seed::new("model.obj", MODEL_OBJ, Format::Text(Flavor::Obj)),
                    Seed::new("model.obj", CUBE_OBJ, Format::Text(Flavor::Obj)),
                ],
                vec![("model.mtl", MODEL_MTL.into()), ("tex.png", png_rgb(4, 4))],
                loaders::OBJ,
            ),
            "mtl" => (
                vec![
                    Seed::new("model.mtl", MODEL_MTL, Format::Text(Flavor::Mtl)),
                    Seed::new("model.mtl", PLAIN_MTL, Format::Text(Flavor::Mtl)),
                ],
                vec![("tex.png", png_rgb(4, 4))],
                loaders::MTL,
            ),
            "stl" => (
                vec![
                    Seed::new("model.stl", ascii_stl(), Format::Text(Flavor::Stl)),
                    Seed::new("model.stl", binary_stl(&TETRA), Format::BinaryStl),
                ],
                vec![],
                loaders::STL,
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
                    loaders::SCRIPT,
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
}
