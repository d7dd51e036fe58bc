//! `eval views`: the paper's view-synthesis protocol. Per test object, latents are fitted from
//! each of the first 15 views (screened with a short fit on a few held-out views), the best
//! input view is kept, and the fitted object is rendered from the next 75 held-out views. The
//! table compares the paper's three fitting modes with a baseline that does not fit at all
//! (the mean training latent); few-view fits and the falling-scene task (all objects of a
//! scene fitted jointly from one image) follow.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{Metrics, Scorer, render_view, truth_view};
use crate::camera::Transforms;
use crate::data::dataset::DatasetManifest;
use crate::data::falling::{FallingScene, scene_dir};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::metrics::RgbImage;
use crate::raytrace::PlacedVolume;
use crate::train::data::{TargetImage, TrainObject};
use crate::train::fit::{FitConfig, FitMode, FitView, fit, initial_latents};
use crate::train::model::Model;

/// Settings of `eval views`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewEvalConfig {
    /// Candidate input views per object (the first views).
    pub candidates: usize,
    /// Held-out views per object (the views after the candidates).
    pub held_out: usize,
    /// Candidates are screened with fits of this many epochs…
    pub screen_epochs: usize,
    /// …scored on this many held-out views.
    pub screen_views: usize,
    /// The final fits.
    pub fit: FitConfig,
    /// Numbers of input views for the few-view rows (latent mode).
    pub few_view: Vec<usize>,
    /// Held-out views per falling scene (after its input view 0).
    pub falling_views: usize,
    pub max_objects: Option<usize>,
    pub max_scenes: Option<usize>,
}

impl Default for ViewEvalConfig {
    fn default() -> Self {
        ViewEvalConfig {
            candidates: 15,
            held_out: 75,
            screen_epochs: 25,
            screen_views: 10,
            fit: FitConfig::default(),
            few_view: vec![1, 2, 4],
            falling_views: 20,
            max_objects: None,
            max_scenes: None,
        }
    }
}

/// One test object's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectViews {
    pub object: String,
    /// The input view the screening chose.
    pub input_view: usize,
    pub methods: BTreeMap<String, Metrics>,
}

/// The falling-scene task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FallingEval {
    pub scenes: usize,
    pub fitted: Metrics,
    pub baseline: Metrics,
}

/// Everything `eval views` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewEvalReport {
    pub config: ViewEvalConfig,
    pub lpips: bool,
    pub objects: Vec<ObjectViews>,
    /// Method → mean over objects (`baseline`, `latent`, `model`, `both`).
    pub table: BTreeMap<String, Metrics>,
    /// (input views, latent-mode metrics).
    pub few_view: Vec<(usize, Metrics)>,
    pub falling: Option<FallingEval>,
}

/// Methods in the table's column order, with the paper's names.
pub const METHODS: [(&str, &str); 4] = [
    ("baseline", "no fit (mean latent)"),
    ("latent", "latent"),
    ("model", "model"),
    ("both", "both"),
];

struct Truth {
    frames: Vec<crate::camera::Frame>,
    images: Vec<RgbImage>,
}

fn render_all(model_params: &crate::field::DecoderParams, volumes: &[PlacedVolume], latents: &[Vec<f32>], truth: &Truth, count: usize, samples: usize) -> Vec<(RgbImage, RgbImage)> {
    let kernel = CpuDecoder::new(model_params);
    let refs: Vec<&[f32]> = latents.iter().map(Vec::as_slice).collect();
    let field = kernel.bind(&refs);
    truth
        .frames
        .iter()
        .zip(&truth.images)
        .take(count)
        .map(|(f, t)| (render_view(volumes, &field, &f.camera, samples), t.clone()))
        .collect()
}

fn fit_view(o: &TrainObject, view: usize) -> Result<FitView> {
    let frame = &o.frames[view];
    let path = Transforms::image_path(&o.dir, &frame.file_path);
    let image = TargetImage::load(&path)?;
    image.check_camera(&frame.camera, &path)?;
    Ok(FitView { camera: frame.camera, image, mask: None })
}

/// Run the evaluation. `progress(message)` reports each stage.
pub fn evaluate_views(model: &Model, dataset: &Path, config: &ViewEvalConfig, progress: &dyn Fn(&str)) -> Result<ViewEvalReport> {
    let manifest = DatasetManifest::load(dataset)?;
    let scorer = Scorer::new()?;
    let mut test = manifest.split.test.clone();
    if let Some(n) = config.max_objects {
        test.truncate(n);
    }
    if test.is_empty() {
        return Err(Error::invalid("split.test", format!("{} has no test objects", dataset.display())));
    }
    let samples = config.fit.samples_per_ray;
    let mut objects = Vec::new();
    let mut few: BTreeMap<usize, Vec<Metrics>> = BTreeMap::new();
    for (n, id) in test.iter().enumerate() {
        let o = TrainObject::load(dataset, id, false)?;
        let needed = config.candidates + config.held_out;
        if o.frames.len() < needed {
            return Err(Error::invalid(id.clone(), format!("has {} views; the protocol needs {needed}", o.frames.len())));
        }
        let volumes = [o.placed()];
        let frames: Vec<_> = o.frames[config.candidates..needed].to_vec();
        let images = frames.iter().map(|f| truth_view(&o.dir, f, false)).collect::<Result<Vec<_>>>()?;
        let truth = Truth { frames, images };
        // Screen the candidate input views.
        let screen = FitConfig { epochs: config.screen_epochs, mode: FitMode::Latent, ..config.fit };
        let start = initial_latents(model, 1, FitMode::Latent, config.fit.seed);
        let mut scores = Vec::new();
        for c in 0..config.candidates {
            progress(&format!("object {}/{} {id}: screening input view {c}", n + 1, test.len()));
            let fitted = fit(model, &volumes, &start, &[fit_view(&o, c)?], &screen, &|_, _| true)?;
            let pairs = render_all(&model.params, &volumes, &fitted.latents, &truth, config.screen_views, samples);
            let m = scorer.score(&pairs)?;
            scores.push((c, m.psnr));
        }
        scores.sort_by(|a, b| b.1.total_cmp(&a.1));
        let best = scores[0].0;
        let mut methods = BTreeMap::new();
        let baseline = render_all(&model.params, &volumes, &start, &truth, config.held_out, samples);
        methods.insert("baseline".to_string(), scorer.score(&baseline)?);
        for (name, mode) in [("latent", FitMode::Latent), ("model", FitMode::Decoder), ("both", FitMode::Both)] {
            progress(&format!("object {}/{} {id}: fitting ({name}) from view {best}", n + 1, test.len()));
            let init = initial_latents(model, 1, mode, config.fit.seed);
            let fitted = fit(model, &volumes, &init, &[fit_view(&o, best)?], &FitConfig { mode, ..config.fit }, &|_, _| true)?;
            let pairs = render_all(&fitted.params, &volumes, &fitted.latents, &truth, config.held_out, samples);
            methods.insert(name.to_string(), scorer.score(&pairs)?);
        }
        for &k in &config.few_view {
            let views: Vec<FitView> = scores.iter().take(k).map(|&(c, _)| fit_view(&o, c)).collect::<Result<_>>()?;
            if views.len() < k {
                continue;
            }
            progress(&format!("object {}/{} {id}: fitting from {k} views", n + 1, test.len()));
            let fitted = fit(model, &volumes, &start, &views, &FitConfig { mode: FitMode::Latent, ..config.fit }, &|_, _| true)?;
            let pairs = render_all(&model.params, &volumes, &fitted.latents, &truth, config.held_out, samples);
            few.entry(k).or_default().push(scorer.score(&pairs)?);
        }
        objects.push(ObjectViews { object: id.clone(), input_view: best, methods });
    }
    let table = METHODS
        .iter()
        .map(|(m, _)| {
            let rows: Vec<Metrics> = objects.iter().filter_map(|o| o.methods.get(*m).copied()).collect();
            (m.to_string(), Metrics::mean(&rows))
        })
        .collect();
    let few_view = few.iter().map(|(&k, rows)| (k, Metrics::mean(rows))).collect();
    let falling = evaluate_falling(model, dataset, config, &scorer, progress)?;
    Ok(ViewEvalReport { config: config.clone(), lpips: scorer.has_lpips(), objects, table, few_view, falling })
}

/// All objects of each falling scene fitted jointly from its view 0 (with instance masks), then
/// rendered from held-out views; compared on the objects only (floor pixels set to white).
fn evaluate_falling(model: &Model, dataset: &Path, config: &ViewEvalConfig, scorer: &Scorer, progress: &dyn Fn(&str)) -> Result<Option<FallingEval>> {
    let mut ids: Vec<String> = match std::fs::read_dir(dataset.join("scenes")) {
        Ok(entries) => entries.filter_map(|e| e.ok()).filter(|e| e.path().join("transforms.json").exists()).map(|e| e.file_name().to_string_lossy().into_owned()).collect(),
        Err(_) => return Ok(None),
    };
    ids.sort();
    if let Some(n) = config.max_scenes {
        ids.truncate(n);
    }
    if ids.is_empty() {
        return Ok(None);
    }
    let (mut fitted_rows, mut baseline_rows) = (Vec::new(), Vec::new());
    for (n, id) in ids.iter().enumerate() {
        progress(&format!("falling scene {}/{} {id}", n + 1, ids.len()));
        let dir = scene_dir(dataset, id);
        let scene = FallingScene::load(dataset, id)?;
        let transforms = Transforms::load(dir.join("transforms.json"))?;
        let input = &transforms.frames[0];
        let path = Transforms::image_path(&dir, &input.file_path);
        let image = TargetImage::load(&path)?;
        image.check_camera(&input.camera, &path)?;
        let mask_path = input.extra.get("mask_path").and_then(|v| v.as_str()).map(|p| dir.join(p)).ok_or_else(|| Error::invalid("mask_path", format!("{id} frame 0 has no instance mask")))?;
        let mask = image::open(&mask_path).map_err(|e| Error::Image { path: mask_path.clone(), message: e.to_string() })?.to_luma8().into_raw();
        let volumes: Vec<PlacedVolume> = scene.objects.iter().map(|o| PlacedVolume::new(o.pose, o.volume)).collect();
        let start = initial_latents(model, volumes.len(), FitMode::Latent, config.fit.seed);
        let fitted = fit(model, &volumes, &start, &[FitView { camera: input.camera, image, mask: Some(mask) }], &FitConfig { mode: FitMode::Latent, ..config.fit }, &|_, _| true)?;
        let frames: Vec<_> = transforms.frames.iter().skip(1).take(config.falling_views).cloned().collect();
        let images = frames.iter().map(|f| truth_view(&dir, f, true)).collect::<Result<Vec<_>>>()?;
        let truth = Truth { frames, images };
        fitted_rows.push(scorer.score(&render_all(&model.params, &volumes, &fitted.latents, &truth, config.falling_views, config.fit.samples_per_ray))?);
        baseline_rows.push(scorer.score(&render_all(&model.params, &volumes, &start, &truth, config.falling_views, config.fit.samples_per_ray))?);
    }
    Ok(Some(FallingEval { scenes: ids.len(), fitted: Metrics::mean(&fitted_rows), baseline: Metrics::mean(&baseline_rows) }))
}

impl ViewEvalReport {
    /// The table in the shape of the paper's Table 1, plus the few-view and falling rows.
    pub fn markdown(&self) -> String {
        let lp = |m: &Metrics| m.lpips.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        let mut s = String::new();
        let _ = writeln!(s, "Novel views of {} test objects: best of {} input views, {} held-out views each.\n", self.objects.len(), self.config.candidates, self.config.held_out);
        let _ = writeln!(s, "| metric | {} |", METHODS.iter().map(|(_, n)| *n).collect::<Vec<_>>().join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(METHODS.len()));
        for (label, f) in [("PSNR ↑", 0usize), ("SSIM ↑", 1), ("LPIPS ↓", 2)] {
            let cells: Vec<String> = METHODS
                .iter()
                .map(|(m, _)| {
                    let row = self.table[*m];
                    match f {
                        0 => format!("{:.2}", row.psnr),
                        1 => format!("{:.3}", row.ssim),
                        _ => lp(&row),
                    }
                })
                .collect();
            let _ = writeln!(s, "| {label} | {} |", cells.join(" | "));
        }
        if !self.few_view.is_empty() {
            let _ = writeln!(s, "\nFew-view fitting (latent mode):\n\n| input views | PSNR | SSIM | LPIPS |\n|---|---|---|---|");
            for (k, m) in &self.few_view {
                let _ = writeln!(s, "| {k} | {:.2} | {:.3} | {} |", m.psnr, m.ssim, lp(m));
            }
        }
        if let Some(f) = &self.falling {
            let _ = writeln!(s, "\nFalling scenes ({} scenes, all objects fitted jointly from one view, {} held-out views, objects only):\n\n| | PSNR | SSIM | LPIPS |\n|---|---|---|---|", f.scenes, self.config.falling_views);
            let _ = writeln!(s, "| no fit (mean latents) | {:.2} | {:.3} | {} |", f.baseline.psnr, f.baseline.ssim, lp(&f.baseline));
            let _ = writeln!(s, "| latents fitted | {:.2} | {:.3} | {} |", f.fitted.psnr, f.fitted.ssim, lp(&f.fitted));
        }
        if !self.lpips {
            let _ = writeln!(s, "\nLPIPS: weights absent (run `python3 assets/lpips/fetch.py`).");
        }
        s
    }
}
