//! `nerfgrasp dataset ...`: generate datasets; every job shows progress and resumes.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use nerfgrasp::Result;
use nerfgrasp::data::dataset::{DatasetManifest, ShoesJob, default_test_count, object_dir};
use nerfgrasp::data::falling::FallingJob;
use nerfgrasp::data::import::{MeshesJob, find_models};
use nerfgrasp::data::shoes::SHOE_CELL;
use nerfgrasp::data::views::ViewConfig;

use super::{bounds, progress};

#[derive(Subcommand, Debug)]
pub enum DatasetCommand {
    /// The procedural shoe category: meshes, views, depth, split.
    Shoes(ShoesArgs),
    /// Import OBJ / URDF models from a folder as a category.
    Meshes(MeshesArgs),
    /// Falling scenes: test objects dropped onto a plane in rapier3d, viewed from a hemisphere.
    Falling(FallingArgs),
    /// A contact sheet of every object's first view, to look at a dataset.
    Sheet(SheetArgs),
}

/// View settings shared by the dataset jobs.
#[derive(Args, Debug, Clone)]
pub struct ViewArgs {
    /// Views per object.
    #[arg(long, default_value_t = 400, value_parser = bounds::count(1, nerfgrasp::data::views::MAX_VIEWS))]
    views: usize,
    /// Image width and height.
    #[arg(long, default_value_t = 128, value_parser = bounds::image_side)]
    size: u32,
    /// Antialiasing samples per pixel.
    #[arg(long, default_value_t = 4, value_parser = bounds::spp)]
    spp: u32,
    /// Camera distance from the object centre, metres.
    #[arg(long, default_value_t = 1.0)]
    radius: f32,
}

impl ViewArgs {
    fn config(&self) -> ViewConfig {
        ViewConfig {
            views: self.views,
            width: self.size,
            height: self.size,
            spp: self.spp,
            radius: self.radius,
            ..ViewConfig::default()
        }
    }
}

#[derive(Args, Debug)]
pub struct ShoesArgs {
    /// Dataset folder (created; an interrupted job in it resumes).
    #[arg(long, default_value = "datasets/shoes")]
    out: PathBuf,
    /// Number of shoes.
    #[arg(long, default_value_t = 224, value_parser = bounds::count(1, nerfgrasp::data::dataset::MAX_OBJECTS))]
    objects: usize,
    /// Test shoes (default: 16 of 224, at least 5).
    #[arg(long)]
    test: Option<usize>,
    /// Seed of the generator: the same seed gives the same files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Marching-cubes cell size of the meshes, metres.
    #[arg(long, default_value_t = SHOE_CELL)]
    cell: f32,
    /// Generate only shoes i, i+n, i+2n, … (split the job over machines sharing `--out`).
    /// `auto/n` takes i from the scheduler (Kubernetes' JOB_COMPLETION_INDEX, Slurm's
    /// SLURM_ARRAY_TASK_ID); `auto` takes n from SLURM_ARRAY_TASK_COUNT too.
    #[arg(long, default_value = "0/1")]
    shard: nerfgrasp::shard::Shard,
    #[command(flatten)]
    view: ViewArgs,
}

#[derive(Args, Debug)]
pub struct MeshesArgs {
    /// Folder searched recursively for .obj and .urdf models.
    #[arg(long)]
    input: PathBuf,
    /// Dataset folder to write.
    #[arg(long, default_value = "datasets/meshes")]
    out: PathBuf,
    /// Test objects (default: 16 of 224, at least 5, at most all but one).
    #[arg(long)]
    test: Option<usize>,
    /// Seed of the generator: the same seed gives the same files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    view: ViewArgs,
}

#[derive(Args, Debug)]
pub struct FallingArgs {
    /// Dataset whose test objects are dropped; scenes go to its `scenes/` folder.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// Falling scenes to generate.
    #[arg(long, default_value_t = 32, value_parser = bounds::count(1, nerfgrasp::data::falling::MAX_SCENES))]
    scenes: usize,
    /// Fewest and most objects per scene.
    #[arg(long, default_value_t = 3, value_parser = bounds::count(1, nerfgrasp::data::falling::MAX_SCENE_OBJECTS))]
    min_objects: usize,
    /// Most objects per scene.
    #[arg(long, default_value_t = 5, value_parser = bounds::count(1, nerfgrasp::data::falling::MAX_SCENE_OBJECTS))]
    max_objects: usize,
    /// Seed of the drops: which objects, where, how they fall.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    view: ViewArgs,
}

#[derive(Args, Debug)]
pub struct SheetArgs {
    /// The dataset whose objects are shown.
    #[arg(long, default_value = "datasets/shoes")]
    dataset: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Which view of each object.
    #[arg(long, default_value_t = 0)]
    view: usize,
}

pub fn run(command: DatasetCommand) -> Result<()> {
    match command {
        DatasetCommand::Shoes(args) => shoes(args),
        DatasetCommand::Meshes(args) => meshes(args),
        DatasetCommand::Falling(args) => falling(args),
        DatasetCommand::Sheet(args) => sheet(args),
    }
}

fn shoes(args: ShoesArgs) -> Result<()> {
    let job = ShoesJob {
        objects: args.objects,
        test: args
            .test
            .unwrap_or_else(|| default_test_count(args.objects)),
        seed: args.seed,
        views: args.view.config(),
        cell: args.cell,
    };
    job.validate()?;
    let shard = args.shard;
    let mine = (0..job.objects).filter(|&i| shard.contains(i)).count();
    let bar = progress::bar("shoes", (mine * job.views.views) as u64, "views");
    job.run_shard(&args.out, shard, &|_, _| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    let manifest = DatasetManifest::load(&args.out)?;
    let of_shard = if shard.count > 1 {
        format!(
            "; shard {}/{}: {mine} of the shoes",
            shard.index, shard.count
        )
    } else {
        String::new()
    };
    println!(
        "wrote {} ({} train / {} test shoes, {} views each at {}×{}{of_shard})",
        args.out.display(),
        manifest.split.train.len(),
        manifest.split.test.len(),
        job.views.views,
        job.views.width,
        job.views.height
    );
    Ok(())
}

fn meshes(args: MeshesArgs) -> Result<()> {
    let files = find_models(&args.input)?;
    let job = MeshesJob {
        input: args.input.clone(),
        test: args.test.unwrap_or_else(|| default_test_count(files.len())),
        seed: args.seed,
        views: args.view.config(),
    };
    let bar = progress::bar("meshes", (files.len() * job.views.views) as u64, "views");
    job.run(&args.out, &|_, _| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    let manifest = DatasetManifest::load(&args.out)?;
    println!(
        "wrote {} ({} train / {} test models from {})",
        args.out.display(),
        manifest.split.train.len(),
        manifest.split.test.len(),
        args.input.display()
    );
    Ok(())
}

fn falling(args: FallingArgs) -> Result<()> {
    let defaults = FallingJob::default();
    let job = FallingJob {
        scenes: args.scenes,
        min_objects: args.min_objects,
        max_objects: args.max_objects,
        seed: args.seed,
        views: ViewConfig {
            hemisphere: true,
            min_elevation: defaults.views.min_elevation,
            ..args.view.config()
        },
        ..defaults
    };
    job.validate()?;
    let bar = progress::bar("falling", (job.scenes * job.views.views) as u64, "views");
    job.run(&args.dataset, &|_, _| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    println!(
        "wrote {} falling scenes of {}–{} objects to {}",
        job.scenes,
        job.min_objects,
        job.max_objects,
        args.dataset.join("scenes").display()
    );
    Ok(())
}

fn sheet(args: SheetArgs) -> Result<()> {
    let manifest = DatasetManifest::load(&args.dataset)?;
    let ids = manifest.objects();
    let images: Vec<(String, image::RgbaImage)> = ids
        .iter()
        .map(|id| {
            let path = object_dir(&args.dataset, id).join(format!("images/{:04}.png", args.view));
            let image = nerfgrasp::io::open_image(&path)?.to_rgba8();
            Ok((id.clone(), image))
        })
        .collect::<Result<_>>()?;
    write_sheet(&args.out, &images)?;
    println!("wrote {} ({} objects)", args.out.display(), images.len());
    Ok(())
}

/// Tile images on white, as many columns as make it roughly square.
fn write_sheet(out: &Path, images: &[(String, image::RgbaImage)]) -> Result<()> {
    let (w, h) = images.first().map_or((1, 1), |(_, i)| i.dimensions());
    let cols = (images.len() as f32).sqrt().ceil().max(1.0) as u32;
    let rows = (images.len() as u32).div_ceil(cols).max(1);
    let mut sheet = image::RgbImage::from_pixel(cols * w, rows * h, image::Rgb([255, 255, 255]));
    for (k, (_, img)) in images.iter().enumerate() {
        let (cx, cy) = ((k as u32 % cols) * w, (k as u32 / cols) * h);
        for (x, y, p) in img.enumerate_pixels() {
            let a = p.0[3] as f32 / 255.0;
            let c = std::array::from_fn(|i| (p.0[i] as f32 * a + 255.0 * (1.0 - a)).round() as u8);
            sheet.put_pixel(cx + x, cy + y, image::Rgb(c));
        }
    }
    let (sw, sh) = sheet.dimensions();
    nerfgrasp::render::image::save_rgb8(out, sw, sh, sheet.into_raw())
}
