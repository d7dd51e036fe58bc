//! `nerfgrasp render`: a scene, a camera, a field, PNGs out.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use nerfgrasp::camera::{Camera, Transforms};
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::field::solid::{DEFAULT_LIGHT, SolidField};
use nerfgrasp::field::{RadianceField, weights};
use nerfgrasp::io::OutputSet;
use nerfgrasp::render::{RenderOptions, render_image};
use nerfgrasp::scene::Scene;
use nerfgrasp::{Error, Result};

use super::{bounds, progress};

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene JSON (objects with pose, volume, latent; background).
    #[arg(long)]
    scene: PathBuf,
    #[command(flatten)]
    camera: CameraArgs,
    /// Colour PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Depth PNG to write (16-bit, millimetres along the ray, 0 = no surface).
    #[arg(long)]
    depth: Option<PathBuf>,
    /// Decoder weights file (for `--field neural`).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Which field fills the volumes.
    #[arg(long, value_enum, default_value_t = FieldKind::Neural)]
    field: FieldKind,
    /// Samples per ray (J+1).
    #[arg(
        long,
        default_value_t = 64,
        value_parser = bounds::count(1, nerfgrasp::render::MAX_SAMPLES_PER_RAY)
    )]
    samples: usize,
}

/// The camera: a camera JSON, or one frame of a `transforms.json`.
#[derive(Args, Debug)]
pub struct CameraArgs {
    /// Camera JSON (`w h fl_x fl_y cx cy transform_matrix`).
    #[arg(
        long,
        required_unless_present = "transforms",
        conflicts_with = "transforms"
    )]
    camera: Option<PathBuf>,
    /// A `transforms.json`; the camera is frame `--frame`.
    #[arg(long)]
    transforms: Option<PathBuf>,
    /// Frame of `--transforms`.
    #[arg(long, default_value_t = 0, requires = "transforms")]
    frame: usize,
}

impl CameraArgs {
    pub fn load(&self) -> Result<Camera> {
        match (&self.camera, &self.transforms) {
            (Some(path), _) => Camera::load(path),
            (None, Some(path)) => Ok(Transforms::load(path)?
                .frame(self.frame)
                .map_err(|e| e.in_file(path))?
                .camera),
            (None, None) => unreachable!("clap requires --camera or --transforms"),
        }
    }
}

/// What fills the volumes when rendering.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FieldKind {
    /// The decoder, through each object's latent.
    Neural,
    /// Solid shaded volumes in palette colours: a view of where the volumes are.
    Volumes,
}

/// Density of the solid debug view, 1/m: a 5 cm chord is 99.99 % opaque.
pub const VOLUMES_DENSITY: f32 = 200.0;

pub fn run(args: RenderArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    let camera = args.camera.load()?;
    let options = RenderOptions {
        samples_per_ray: args.samples,
        ..RenderOptions::default()
    };
    let decoder;
    let field: Box<dyn RadianceField + '_> = match args.field {
        FieldKind::Neural => {
            let path = args.weights.as_deref().ok_or_else(|| {
                Error::invalid(
                    "--weights",
                    "the neural field needs decoder weights: pass --weights FILE \
                     (`nerfgrasp init-weights` makes an untrained one), \
                     or --field volumes to see the volumes themselves",
                )
            })?;
            decoder = CpuDecoder::new(&weights::load(path, None)?);
            Box::new(
                decoder
                    .for_scene(&scene)
                    .map_err(|e| e.in_file(&args.scene))?,
            )
        }
        FieldKind::Volumes => Box::new(SolidField::shaded(&scene, VOLUMES_DENSITY, DEFAULT_LIGHT)),
    };
    render_to_files(
        &scene,
        field.as_ref(),
        &camera,
        &options,
        &args.out,
        args.depth.as_deref(),
    )
}

/// Render with a progress bar and write the PNGs; prints what it wrote.
pub fn render_to_files(
    scene: &Scene,
    field: &dyn RadianceField,
    camera: &Camera,
    options: &RenderOptions,
    out: &Path,
    depth: Option<&Path>,
) -> Result<()> {
    let k = camera.intrinsics;
    let bar = progress::bar("render", k.pixel_count() as u64, "rays");
    let start = Instant::now();
    let image = render_image(scene, field, camera, options, &|n| bar.inc(n as u64));
    bar.finish_and_clear();
    // Both PNGs or neither: a depth that cannot be written leaves no colour image.
    let mut outputs = OutputSet::new();
    outputs.write_bytes(out, &image.rgb_png(out)?)?;
    if let Some(path) = depth {
        outputs.write_bytes(path, &image.depth_png(path)?)?;
    }
    outputs.commit()?;
    println!(
        "wrote {} ({}×{}, {} objects, {:.3} s)",
        out.display(),
        k.width,
        k.height,
        scene.objects.len(),
        start.elapsed().as_secs_f64()
    );
    if let Some(path) = depth {
        println!("wrote {}", path.display());
    }
    Ok(())
}
