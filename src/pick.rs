//! The whole pipeline on one table, from one image to a verified grasp: unseen shoes are
//! generated and dropped onto the table by physics, one camera image is taken, a latent per
//! shoe is fitted from it through a pre-trained model, novel views and depth are rendered from
//! the latents and scored against the truth, grasps are proposed over all shoes and filtered
//! against the whole scene and the table, and every kept grasp is scored in the grasp-physics
//! trials on its true shoe, the best also executed once unperturbed. `cargo run --release` runs this.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::data::dataset::{ShoesJob, load_object};
use crate::data::falling::{FallingJob, FallingScene, scene_dir, scene_id};
use crate::data::shoes::SHOE_CELL;
use crate::data::views::ViewConfig;
use crate::error::{Error, Result};
use crate::eval::{Metrics, SceneFit, Scorer, fit_scene_from_first_view, truth_view};
use crate::field::cpu::CpuDecoder;
use crate::grasp::annotate::dataset_grasp_object;
use crate::grasp::filter::{FilterConfig, GripperClouds};
use crate::grasp::gripper::Gripper;
use crate::grasp::propose::{ProposalConfig, propose_in_scene};
use crate::grasp::trial::{GraspObject, TrialConfig, run_trial, verify};
use crate::grasp::{Grasp, filter::FilterVerdict};
use crate::metrics::RgbImage;
use crate::render::{RenderOptions, render_image};
use crate::scene::{NeuralObject, Scene};
use crate::train::fit::{FitConfig, FitMode};
use crate::train::model::Model;

/// Settings of a pick-and-place run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickConfig {
    /// Shoes on the table.
    pub shoes: usize,
    /// Seed of the shoes' shapes; the shipped model was trained on seed 0's shoes.
    pub shape_seed: u64,
    /// Camera views of the table: view 0 is the input, the others are held out.
    pub views: usize,
    pub image_size: u32,
    pub fit: FitConfig,
    pub proposal: ProposalConfig,
    /// Perturbed trials the executed grasp is scored with.
    pub trials: usize,
}

impl Default for PickConfig {
    fn default() -> Self {
        PickConfig {
            shoes: 3,
            shape_seed: 1000,
            views: 4,
            image_size: 128,
            fit: FitConfig::default(),
            proposal: ProposalConfig::default(),
            trials: 50,
        }
    }
}

/// What a run measured, written as `report.json` (and `report.md`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PickReport {
    pub config: PickConfig,
    pub model: PathBuf,
    pub shoes: Vec<String>,
    /// PSNR over the shoes' pixels of the input view at the start and end of the fit.
    pub fit_psnr: (f64, f64),
    /// Held-out views, shoes only, against the ray-traced truth.
    pub novel_views: Metrics,
    /// Proposals kept by the filter, best first (world frame).
    pub grasps: Vec<Grasp>,
    pub grasp_objects: Vec<usize>,
    pub filter_verdicts: Vec<Option<FilterVerdict>>,
    /// Each kept grasp's fraction of held perturbed trials, in ranking order.
    pub physics_scores: Vec<f32>,
    /// The executed grasp (the best kept one), its shoe, whether it held in the unperturbed
    /// trial, and the fraction of perturbed trials in which it held.
    pub executed: Option<Executed>,
    pub seconds: Timings,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Executed {
    pub object: String,
    pub held: bool,
    pub score: f32,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Timings {
    pub data: f64,
    pub fit: f64,
    pub render: f64,
    pub grasp: f64,
    pub execute: f64,
}

/// The files a run writes into its output folder.
pub mod files {
    pub const INPUT: &str = "input.png";
    pub const SCENE: &str = "fitted_scene.json";
    pub const GRASPS: &str = "grasps.json";
    pub const REPORT: &str = "report.json";
    pub const REPORT_MD: &str = "report.md";

    /// Novel view `k`, rendered from the latents, and its depth and the truth.
    pub fn novel(k: usize) -> [String; 3] {
        [
            format!("novel_{k}.png"),
            format!("novel_{k}_depth.png"),
            format!("novel_{k}_truth.png"),
        ]
    }
}

/// Run everything into `out` (the generated data lands in `out/data` and is reused by a
/// rerun). `progress(stage)` names each stage as it starts.
pub fn run_pick(
    model_dir: &Path,
    gripper: &Gripper,
    filter: &FilterConfig,
    config: &PickConfig,
    out: &Path,
    progress: &dyn Fn(&str),
) -> Result<PickReport> {
    if config.views < 2 || config.shoes == 0 {
        return Err(Error::invalid(
            "pick",
            "needs at least one shoe and two views (an input and a held-out one)",
        ));
    }
    let model = Model::load(model_dir, None)?;
    let mut seconds = Timings::default();

    progress("generating unseen shoes and dropping them on the table");
    let clock = Instant::now();
    let data = out.join("data");
    let (table, dir) = table_scene(&data, config)?;
    seconds.data = clock.elapsed().as_secs_f64();

    progress("fitting a latent per shoe from the input image");
    let clock = Instant::now();
    let fit_config = FitConfig {
        mode: FitMode::Latent,
        ..config.fit
    };
    let SceneFit {
        transforms, fitted, ..
    } = fit_scene_from_first_view(&model, &dir, &table, &fit_config)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    crate::io::write_bytes_atomic(
        out.join(files::INPUT),
        &crate::io::read(dir.join(&transforms.frames[0].file_path))?,
    )?;
    let scene = Scene::new(
        [1.0; 3],
        table
            .objects
            .iter()
            .zip(&fitted.latents)
            .map(|(o, z)| NeuralObject::new(o.object.clone(), o.pose, o.volume, z.clone()))
            .collect::<Result<_>>()?,
    )?;
    scene.save(out.join(files::SCENE))?;
    seconds.fit = clock.elapsed().as_secs_f64();

    progress("rendering held-out views and depth from the latents");
    let clock = Instant::now();
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.for_scene(&scene)?;
    let options = RenderOptions {
        samples_per_ray: fit_config.samples_per_ray,
        ..RenderOptions::default()
    };
    let mut pairs = Vec::new();
    for (k, frame) in transforms.frames.iter().enumerate().skip(1) {
        let [rgb, depth, truth] = files::novel(k);
        let image = render_image(&scene, &field, &frame.camera, &options, &|_| {});
        image.save_rgb(out.join(rgb))?;
        image.save_depth(out.join(depth))?;
        let truth_image = truth_view(&dir, frame, true)?;
        truth_image.save(out.join(truth))?;
        // The scene's background is white, as the truth's is.
        pairs.push((
            RgbImage::new(image.width, image.height, image.rgb),
            truth_image,
        ));
    }
    let novel_views = Scorer::new()?.score(&pairs)?;
    seconds.render = clock.elapsed().as_secs_f64();

    progress("proposing grasps over all shoes, filtered against the scene and the table");
    let clock = Instant::now();
    let filter = FilterConfig {
        ground: Some(table.ground_height),
        ..filter.clone()
    };
    let clouds = GripperClouds::sample(gripper, filter.points, filter.seed)?;
    let proposals = propose_in_scene(
        &decoder,
        &scene,
        gripper,
        &config.proposal,
        Some((&clouds, &filter)),
    )?;
    seconds.grasp = clock.elapsed().as_secs_f64();

    progress("scoring the kept grasps in physics on the true shoes and executing the best");
    let clock = Instant::now();
    // Every kept proposal is scored in the perturbed trials; the best one is also executed
    // once unperturbed, as a robot would.
    let trial = TrialConfig::default();
    let mut verified = Vec::with_capacity(proposals.len());
    let mut executed = None;
    let mut shoes: Vec<Option<GraspObject>> = vec![None; table.objects.len()];
    for (k, p) in proposals.iter().enumerate() {
        let placed = &table.objects[p.object];
        let object = match &mut shoes[p.object] {
            Some(object) => object,
            slot => slot.insert(dataset_grasp_object(&data, &placed.object)?.1),
        };
        // The trials hold the object at the origin: the grasp in the shoe's own frame.
        let grasp = p.grasp.transformed(&placed.pose.inverse());
        let score = verify(gripper, object, &[grasp], config.trials, 0, &trial)?[0];
        verified.push(score);
        if k == 0 {
            executed = Some(Executed {
                object: placed.object.clone(),
                held: run_trial(gripper, object, &grasp.pose()?, &trial).held,
                score,
            });
        }
    }
    seconds.execute = clock.elapsed().as_secs_f64();

    let report = PickReport {
        config: config.clone(),
        model: model_dir.to_path_buf(),
        shoes: table.objects.iter().map(|o| o.object.clone()).collect(),
        fit_psnr: (
            fitted.psnr.first().copied().unwrap_or(f64::NAN),
            fitted.psnr.last().copied().unwrap_or(f64::NAN),
        ),
        novel_views,
        grasps: proposals.iter().map(|p| p.grasp).collect(),
        grasp_objects: proposals.iter().map(|p| p.object).collect(),
        filter_verdicts: proposals.iter().map(|p| p.filter).collect(),
        physics_scores: verified,
        executed,
        seconds,
    };
    crate::io::save_json(out.join(files::GRASPS), &report.grasps)?;
    crate::io::save_json(out.join(files::REPORT), &report)?;
    crate::io::write_bytes_atomic(out.join(files::REPORT_MD), report.markdown().as_bytes())?;
    Ok(report)
}

/// The generated shoes (all test objects: the model never saw them) and one falling scene of
/// all of them, with its views; reused when already there.
fn table_scene(data: &Path, config: &PickConfig) -> Result<(FallingScene, PathBuf)> {
    let views = ViewConfig {
        views: config.views,
        width: config.image_size,
        height: config.image_size,
        ..ViewConfig::default()
    };
    // A dataset needs a training object; the one extra shoe is never used.
    ShoesJob {
        objects: config.shoes + 1,
        test: config.shoes,
        seed: config.shape_seed,
        // Only the scene's views are used; one view per shoe keeps the dataset valid.
        views: ViewConfig { views: 1, ..views },
        cell: SHOE_CELL,
    }
    .run(data, &|_, _| true)?;
    let falling = FallingJob {
        scenes: 1,
        min_objects: config.shoes,
        max_objects: config.shoes,
        seed: config.shape_seed,
        views: ViewConfig {
            hemisphere: true,
            min_elevation: 30f32.to_radians(),
            ..views
        },
        ..FallingJob::default()
    };
    falling.run(data, &|_, _| true)?;
    let id = scene_id(0);
    let scene = FallingScene::load(data, &id)?;
    for o in &scene.objects {
        load_object(data, &o.object)?;
    }
    Ok((scene, scene_dir(data, &id)))
}

impl PickReport {
    pub fn markdown(&self) -> String {
        let m = &self.novel_views;
        let lpips = m
            .lpips
            .map_or("n/a (LPIPS weights absent)".into(), |l| format!("{l:.3}"));
        let mut s = format!(
            "# Pick and place from one image\n\n{} unseen shoes dropped on a table; model `{}`.\n\n\
             - fit from the input view: PSNR {:.2} → {:.2} dB on the shoes' pixels ({} epochs)\n\
             - {} held-out views, shoes only: PSNR {:.2} dB, SSIM {:.3}, LPIPS {lpips}\n\
             - grasps kept by the collision filter (scene + table): {}\n",
            self.shoes.len(),
            self.model.display(),
            self.fit_psnr.0,
            self.fit_psnr.1,
            self.config.fit.epochs,
            m.views,
            m.psnr,
            m.ssim,
            self.grasps.len(),
        );
        match &self.executed {
            Some(e) => s.push_str(&format!(
                "- executed the best on {}: {} in the unperturbed trial; held in {:.0} % of {} perturbed trials\n",
                e.object,
                if e.held { "held" } else { "dropped" },
                100.0 * e.score,
                self.config.trials
            )),
            None => s.push_str("- no grasp passed the filter, so none was executed\n"),
        }
        if !self.physics_scores.is_empty() {
            let scores: Vec<String> = self
                .physics_scores
                .iter()
                .map(|s| format!("{:.0} %", 100.0 * s))
                .collect();
            s.push_str(&format!(
                "- all kept grasps, best first, held in: {}\n",
                scores.join(", ")
            ));
        }
        let t = &self.seconds;
        s.push_str(&format!(
            "\nSeconds: data {:.1}, fit {:.1}, render {:.1}, grasp {:.2}, execute {:.1}.\n",
            t.data, t.fit, t.render, t.grasp, t.execute
        ));
        s
    }
}
