//! `nerfgrasp fit`: latents for unseen objects from one image (or a few), by inverse rendering.

use std::path::{Path, PathBuf};

use clap::Args;
use nerfgrasp::camera::{Camera, Transforms};
use nerfgrasp::data::dataset::ObjectRecord;
use nerfgrasp::data::falling::FallingScene;
use nerfgrasp::io::OutputSet;
use nerfgrasp::pose::Pose;
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::scene::{NeuralObject, Scene, Volume};
use nerfgrasp::train::data::{TargetImage, load_mask};
use nerfgrasp::train::fit::{FitConfig, FitMode, FitView, fit, initial_latents};
use nerfgrasp::train::model::Model;
use nerfgrasp::{Error, Result};
use serde::Deserialize;

use super::{bounds, progress};

#[derive(Args, Debug)]
pub struct FitArgs {
    /// Model folder (decoders + latent table).
    #[arg(long)]
    model: PathBuf,
    /// Input image(s); repeat with --camera (and --mask) for few-view fitting.
    #[arg(long)]
    image: Vec<PathBuf>,
    /// Camera JSON of each image.
    #[arg(long)]
    camera: Vec<PathBuf>,
    /// Mask PNG of each image (non-zero = object); optional.
    #[arg(long)]
    mask: Vec<PathBuf>,
    /// The object's pose and volume: `{"pose": …, "volume": …}`.
    #[arg(long, conflicts_with_all = ["scene", "falling", "object"])]
    object_box: Option<PathBuf>,
    /// A dataset object folder (`<dataset>/objects/<id>`): its box, and views `--frame` of its
    /// `transforms.json` as the input (repeat `--frame` for a few-view fit).
    #[arg(long, conflicts_with_all = ["scene", "falling", "image"])]
    object: Option<PathBuf>,
    /// Several objects (a scene JSON, latents ignored) fitted jointly.
    #[arg(long, conflicts_with = "falling")]
    scene: Option<PathBuf>,
    /// A falling scene folder (`<dataset>/scenes/<id>`): its objects, from frame `--frame`.
    #[arg(long)]
    falling: Option<PathBuf>,
    /// Input view(s) of `--object` or `--falling` (default 0).
    #[arg(long)]
    frame: Vec<usize>,
    /// What the fit tunes: the latent, the decoders, or both.
    #[arg(long, value_enum, default_value_t = FitMode::Latent)]
    mode: FitMode,
    /// Passes over the pixels that see an object.
    #[arg(long, default_value_t = FitConfig::default().epochs, value_parser = super::bounds::count(1, nerfgrasp::train::fit::MAX_EPOCHS))]
    epochs: usize,
    /// Samples per ray (J+1).
    #[arg(
        long,
        default_value_t = FitConfig::default().samples_per_ray,
        value_parser = bounds::count(1, nerfgrasp::render::MAX_SAMPLES_PER_RAY)
    )]
    samples: usize,
    /// Seed of the ray batches (and of the random latent of `--mode decoder`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The fitted scene (objects with their latents), renderable with `nerfgrasp render`.
    #[arg(long)]
    out: PathBuf,
    /// Where to write tuned decoders (modes `decoder` and `both`).
    #[arg(long)]
    out_decoder: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectBox {
    #[serde(default)]
    name: String,
    pose: Pose,
    volume: Volume,
}

/// Views `indices` (default: view 0) of the `transforms.json` in `dir`.
fn frames(dir: &Path, indices: &[usize], with_mask: bool) -> Result<Vec<FitView>> {
    let path = dir.join("transforms.json");
    let transforms = Transforms::load(&path)?;
    let indices = if indices.is_empty() {
        &[0][..]
    } else {
        indices
    };
    indices
        .iter()
        .map(|&k| {
            FitView::from_frame(
                dir,
                transforms.frame(k).map_err(|e| e.in_file(&path))?,
                with_mask,
            )
        })
        .collect()
}

/// An object to fit: name, pose, volume.
type Named = (String, Pose, Volume);

/// Objects and input views from the arguments.
fn inputs(args: &FitArgs) -> Result<(Vec<Named>, Vec<FitView>)> {
    if let Some(dir) = &args.falling {
        let scene: FallingScene = nerfgrasp::io::load_json(dir.join("scene.json"))?;
        let objects = scene
            .objects
            .iter()
            .map(|o| (o.object.clone(), o.pose, o.volume))
            .collect();
        return Ok((objects, frames(dir, &args.frame, true)?));
    }
    if let Some(dir) = &args.object {
        let record: ObjectRecord = nerfgrasp::io::load_json(dir.join("object.json"))?;
        return Ok((
            vec![(record.id, Pose::IDENTITY, record.volume)],
            frames(dir, &args.frame, false)?,
        ));
    }
    if args.image.is_empty() || args.image.len() != args.camera.len() {
        return Err(Error::invalid(
            "--image/--camera",
            format!(
                "give one --camera per --image ({} images, {} cameras)",
                args.image.len(),
                args.camera.len()
            ),
        ));
    }
    if !args.mask.is_empty() && args.mask.len() != args.image.len() {
        return Err(Error::invalid(
            "--mask",
            format!(
                "give a --mask for every --image or none ({} images, {} masks)",
                args.image.len(),
                args.mask.len()
            ),
        ));
    }
    let mut views = Vec::new();
    for (i, (image_path, camera_path)) in args.image.iter().zip(&args.camera).enumerate() {
        let camera = Camera::load(camera_path)?;
        let image = TargetImage::load(image_path)?;
        image.check_camera(&camera, image_path)?;
        let mask = match args.mask.get(i) {
            Some(path) if !path.exists() => {
                return Err(Error::io(
                    path,
                    std::io::Error::new(std::io::ErrorKind::NotFound, "mask not found"),
                ));
            }
            Some(path) => Some(load_mask(path, &camera)?),
            None => None,
        };
        views.push(FitView {
            camera,
            image,
            mask,
        });
    }
    let objects = if let Some(path) = &args.object_box {
        let b: ObjectBox = nerfgrasp::io::load_json(path)?;
        vec![(
            if b.name.is_empty() {
                "object".into()
            } else {
                b.name
            },
            b.pose,
            b.volume,
        )]
    } else if let Some(path) = &args.scene {
        Scene::load(path)?
            .objects
            .into_iter()
            .map(|o| (o.name, o.pose, o.volume))
            .collect()
    } else {
        return Err(Error::invalid(
            "--object-box",
            "say where the object is: --object-box, --scene or --falling",
        ));
    };
    Ok((objects, views))
}

pub fn run(args: FitArgs) -> Result<()> {
    let model = Model::load(&args.model, None)?;
    let (objects, views) = inputs(&args)?;
    let placed: Vec<PlacedVolume> = objects
        .iter()
        .map(|(_, pose, volume)| PlacedVolume::new(*pose, *volume))
        .collect();
    let config = FitConfig {
        mode: args.mode,
        epochs: args.epochs,
        samples_per_ray: args.samples,
        seed: args.seed,
        ..FitConfig::default()
    };
    let start = initial_latents(&model, objects.len(), args.mode, args.seed);
    let bar = progress::bar("fit", args.epochs as u64, "epochs");
    let outcome = fit(&model, &placed, &start, &views, &config, &|epoch, psnr| {
        bar.set_position(epoch as u64);
        bar.set_message(format!("psnr {psnr:.2} dB"));
        true
    })?;
    bar.finish_and_clear();
    let fitted = Scene::new(
        [1.0; 3],
        objects
            .iter()
            .zip(&outcome.latents)
            .map(|((name, pose, volume), z)| {
                NeuralObject::new(name.clone(), *pose, *volume, z.clone())
            })
            .collect::<Result<_>>()?,
    )?;
    // The scene and the decoders it was fitted with, or neither: latents without their tuned
    // decoders would render as something else.
    let mut outputs = OutputSet::new();
    outputs.write_json(&args.out, &fitted)?;
    if let Some(path) = &args.out_decoder {
        outputs.write_bytes(path, &nerfgrasp::field::weights::to_bytes(&outcome.params))?;
    }
    outputs.commit()?;
    println!(
        "wrote {} ({} objects, {} view(s), mode {:?}): PSNR on the input pixels {:.2} → {:.2} dB",
        args.out.display(),
        objects.len(),
        views.len(),
        args.mode,
        outcome.psnr.first().copied().unwrap_or(0.0),
        outcome.psnr.last().copied().unwrap_or(0.0)
    );
    Ok(())
}
