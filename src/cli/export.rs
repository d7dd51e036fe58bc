//! `nerfgrasp export ...`: 3D outputs of a fitted scene — depth maps, point clouds, voxel
//! occupancy and meshes.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use nerfgrasp::export::{
    check_mesh_path, points_from_depth, save_mesh, save_ply_points, save_voxels,
};
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::occupancy::{DensityGrid, SURFACE_DENSITY};
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::render::image::DEPTH_MIN_OPACITY;
use nerfgrasp::render::{RenderOptions, render_image};
use nerfgrasp::scene::Scene;
use nerfgrasp::train::model::Model;
use nerfgrasp::{Error, Result};

use super::render::CameraArgs;
use super::{bounds, progress};

#[derive(Subcommand, Debug)]
pub enum ExportCommand {
    /// Depth map from a camera (16-bit PNG, millimetres along the ray; 0 = no surface).
    Depth(ViewExportArgs),
    /// Coloured surface points seen from a camera (binary PLY, world frame).
    Points(ViewExportArgs),
    /// Voxel occupancy on a world grid (`.npy` of u8, with a `.json` giving origin and spacing).
    Voxels(GridExportArgs),
    /// Surface mesh by marching cubes (`.obj` or `.ply` by the extension, world frame).
    Mesh(GridExportArgs),
}

/// Which fitted scene, through which model.
#[derive(Args, Debug)]
pub struct SceneArgs {
    /// The model folder whose decoders render the latents.
    #[arg(long, default_value = nerfgrasp::train::model::SHIPPED_MODEL)]
    model: PathBuf,
    /// Scene JSON whose objects carry fitted latents.
    #[arg(long)]
    scene: PathBuf,
    /// The file to write (its kind by the extension).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ViewExportArgs {
    #[command(flatten)]
    scene: SceneArgs,
    #[command(flatten)]
    camera: CameraArgs,
    /// Samples per ray (J+1).
    #[arg(
        long,
        default_value_t = RenderOptions::default().samples_per_ray,
        value_parser = bounds::count(1, nerfgrasp::render::MAX_SAMPLES_PER_RAY)
    )]
    samples: usize,
}

#[derive(Args, Debug)]
pub struct GridExportArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Grid cells along the longest side of the objects' joint bounds.
    #[arg(
        long,
        default_value_t = 64,
        value_parser = bounds::count(2, nerfgrasp::occupancy::MAX_GRID_RESOLUTION)
    )]
    resolution: usize,
    /// Density (1/m) that counts as matter: voxels above it are occupied; the mesh is its level set.
    #[arg(long, default_value_t = SURFACE_DENSITY)]
    threshold: f32,
}

pub fn run(command: ExportCommand) -> Result<()> {
    match command {
        ExportCommand::Depth(args) => view(args, ViewOutput::Depth),
        ExportCommand::Points(args) => view(args, ViewOutput::Points),
        ExportCommand::Voxels(args) => grid(args, GridOutput::Voxels),
        ExportCommand::Mesh(args) => grid(args, GridOutput::Mesh),
    }
}

enum ViewOutput {
    Depth,
    Points,
}

enum GridOutput {
    Voxels,
    Mesh,
}

fn load(args: &SceneArgs) -> Result<(Model, Scene)> {
    let model = Model::load(&args.model, None)?;
    let scene = Scene::load(&args.scene)?;
    scene
        .check_latent_dim(model.config().latent_dim)
        .map_err(|e| e.in_file(&args.scene))?;
    Ok((model, scene))
}

fn view(args: ViewExportArgs, output: ViewOutput) -> Result<()> {
    let (model, scene) = load(&args.scene)?;
    let camera = args.camera.load()?;
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.for_scene(&scene)?;
    let options = RenderOptions {
        samples_per_ray: args.samples,
        ..RenderOptions::default()
    };
    let bar = progress::bar("render", camera.intrinsics.pixel_count() as u64, "rays");
    let image = render_image(&scene, &field, &camera, &options, &|n| bar.inc(n as u64));
    bar.finish_and_clear();
    let out = &args.scene.out;
    match output {
        ViewOutput::Depth => {
            image.save_depth(out)?;
            println!("wrote {} ({}×{})", out.display(), image.width, image.height);
        }
        ViewOutput::Points => {
            let points = points_from_depth(&camera, &image, DEPTH_MIN_OPACITY);
            save_ply_points(out, &points)?;
            println!("wrote {} ({} points)", out.display(), points.len());
        }
    }
    Ok(())
}

fn grid(args: GridExportArgs, output: GridOutput) -> Result<()> {
    if !(args.threshold.is_finite() && args.threshold > 0.0) {
        return Err(Error::invalid(
            "--threshold",
            format!("{} is not a positive density", args.threshold),
        ));
    }
    let out = &args.scene.out;
    if matches!(output, GridOutput::Mesh) {
        check_mesh_path(out)?;
    }
    let (model, scene) = load(&args.scene)?;
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.for_scene(&scene)?;
    let volumes = PlacedVolume::of_scene(&scene);
    let grid = DensityGrid::sample(&volumes, &field, args.resolution)?;
    match output {
        GridOutput::Voxels => {
            let info = save_voxels(out, &grid, args.threshold)?;
            let occupied = grid
                .occupancy(args.threshold)
                .iter()
                .filter(|&&v| v == 1)
                .count();
            println!(
                "wrote {} ({:?} voxels of {:.1} mm, {occupied} occupied) and its .json",
                out.display(),
                info.shape,
                info.spacing * 1000.0
            );
        }
        GridOutput::Mesh => {
            let mesh = grid.mesh(args.threshold);
            save_mesh(out, &mesh)?;
            println!(
                "wrote {} ({} vertices, {} triangles)",
                out.display(),
                mesh.positions.len(),
                mesh.triangles.len()
            );
        }
    }
    Ok(())
}
