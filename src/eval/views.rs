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

use super::{
    Metrics, SceneFit, Scorer, TruthView, ViewPair, cached, fit_scene_from_views, render_view,
    test_objects, truth_view,
};
use crate::data::falling::{FallingScene, scene_dir};
use crate::error::{Error, Result};
use crate::field::DecoderParams;
use crate::field::cpu::CpuDecoder;
use crate::raytrace::PlacedVolume;
use crate::train::data::TrainObject;
use crate::train::fit::{FitConfig, FitMode, FitView, fit, fit_latents, initial_latents};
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
    /// Test objects evaluated, the first in the split's order (`None`: all).
    pub max_objects: Option<usize>,
    /// Falling scenes evaluated, the first by id (`None`: all).
    pub max_scenes: Option<usize>,
}

impl Default for ViewEvalConfig {
    fn default() -> Self {
        ViewEvalConfig {
            candidates: 15,
            held_out: 75,
            screen_epochs: 10,
            screen_views: 5,
            fit: FitConfig::default(),
            few_view: vec![1, 2, 4],
            falling_views: 20,
            max_objects: None,
            max_scenes: None,
        }
    }
}

impl ViewEvalConfig {
    /// What a cached object or scene was computed with: the radiance decoder and latents (a
    /// model that differs only in Φ renders the same views) and the settings; how many are
    /// evaluated does not change any one of them, so a rerun with other limits reuses them.
    fn cache_key(&self, model: &Model) -> (Self, String) {
        let config = ViewEvalConfig {
            max_objects: None,
            max_scenes: None,
            ..self.clone()
        };
        (config, model.radiance_fingerprint())
    }
}

/// One test object's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectViews {
    /// The test object's id.
    pub object: String,
    /// The input view the screening chose.
    pub input_view: usize,
    /// Method (`baseline`, `latent`, `model`, `both`) → metrics over its held-out views.
    pub methods: BTreeMap<String, Metrics>,
    /// Input views → latent-mode metrics.
    pub few_view: BTreeMap<usize, Metrics>,
}

/// One falling scene's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneViews {
    /// The scene's id.
    pub scene: String,
    /// Metrics with all objects fitted jointly from the scene's view 0.
    pub fitted: Metrics,
    /// Metrics of the starting latents (the mean training latent), unfitted.
    pub baseline: Metrics,
}

/// The falling-scene task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FallingEval {
    /// Falling scenes evaluated.
    pub scenes: usize,
    /// Mean of the scenes' fitted metrics.
    pub fitted: Metrics,
    /// Mean of the scenes' baseline (unfitted) metrics.
    pub baseline: Metrics,
}

/// Everything `eval views` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewEvalReport {
    /// The settings it ran with.
    pub config: ViewEvalConfig,
    /// Whether LPIPS was scored.
    pub lpips: bool,
    /// Every test object's results.
    pub objects: Vec<ObjectViews>,
    /// Method → mean over objects (`baseline`, `latent`, `model`, `both`).
    pub table: BTreeMap<String, Metrics>,
    /// (input views, latent-mode metrics).
    pub few_view: Vec<(usize, Metrics)>,
    /// The falling-scene task (`None`: the dataset has no falling scenes).
    pub falling: Option<FallingEval>,
}

/// Methods in the table's column order, with the paper's names.
pub const METHODS: [(&str, &str); 4] = [
    ("baseline", "no fit (mean latent)"),
    ("latent", "latent"),
    ("model", "model"),
    ("both", "both"),
];

/// Held-out ground truth: cameras and images over white.
struct Truth {
    frames: Vec<crate::camera::Frame>,
    images: Vec<TruthView>,
}

impl Truth {
    fn load(dir: &Path, frames: Vec<crate::camera::Frame>, objects_only: bool) -> Result<Truth> {
        let images = frames
            .iter()
            .map(|f| truth_view(dir, f, objects_only))
            .collect::<Result<Vec<_>>>()?;
        Ok(Truth { frames, images })
    }

    /// Metrics of the field (`params`, `latents`) against the first `count` views.
    fn score(
        &self,
        scorer: &Scorer,
        params: &DecoderParams,
        volumes: &[PlacedVolume],
        latents: &[Vec<f32>],
        count: usize,
        samples: usize,
    ) -> Result<Metrics> {
        let kernel = CpuDecoder::new(params);
        let refs: Vec<&[f32]> = latents.iter().map(Vec::as_slice).collect();
        let field = kernel.bind(&refs);
        let pairs: Vec<ViewPair> = self
            .frames
            .iter()
            .zip(&self.images)
            .take(count)
            .map(|(f, t)| ViewPair {
                rendered: render_view(volumes, &field, &f.camera, samples),
                truth: t.clone(),
            })
            .collect();
        scorer.score(&pairs)
    }
}

/// Run the evaluation; with `out`, finished objects and scenes are kept there and skipped when
/// the run is repeated. `progress(message)` reports each stage.
pub fn evaluate_views(
    model: &Model,
    dataset: &Path,
    config: &ViewEvalConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<ViewEvalReport> {
    let _lock = out
        .map(|o| crate::job::JobLock::acquire(o, "eval views"))
        .transpose()?;
    let scorer = Scorer::new()?;
    let test = test_objects(dataset, config.max_objects)?;
    let mut objects = Vec::new();
    for (n, id) in test.iter().enumerate() {
        let step = |note: &str| {
            progress(&super::Step {
                stage: "objects",
                index: n,
                total: test.len(),
                item: id,
                note,
            })
        };
        step("");
        objects.push(cached(
            out,
            "objects",
            id,
            &config.cache_key(model),
            || evaluate_object(model, dataset, id, config, &scorer, &|m| step(m)),
        )?);
    }
    let table = METHODS
        .iter()
        .map(|(m, _)| {
            let rows: Vec<Metrics> = objects
                .iter()
                .filter_map(|o| o.methods.get(*m).copied())
                .collect();
            (m.to_string(), Metrics::mean(&rows))
        })
        .collect();
    let mut few: BTreeMap<usize, Vec<Metrics>> = BTreeMap::new();
    for o in &objects {
        for (&k, &m) in &o.few_view {
            few.entry(k).or_default().push(m);
        }
    }
    let few_view = few
        .iter()
        .map(|(&k, rows)| (k, Metrics::mean(rows)))
        .collect();
    let falling = evaluate_falling(model, dataset, config, &scorer, out, progress)?;
    Ok(ViewEvalReport {
        config: config.clone(),
        lpips: scorer.has_lpips(),
        objects,
        table,
        few_view,
        falling,
    })
}

/// One test object: screen the candidate input views, fit in every mode from the best, and
/// fit from the best k views for the few-view rows.
fn evaluate_object(
    model: &Model,
    dataset: &Path,
    id: &str,
    config: &ViewEvalConfig,
    scorer: &Scorer,
    progress: &dyn Fn(&str),
) -> Result<ObjectViews> {
    let o = TrainObject::load(dataset, id, false)?;
    let needed = config.candidates + config.held_out;
    if o.frames.len() < needed {
        return Err(Error::invalid(
            id.to_string(),
            format!("has {} views; the protocol needs {needed}", o.frames.len()),
        ));
    }
    let volumes = [o.placed()];
    let samples = config.fit.samples_per_ray;
    let truth = Truth::load(&o.dir, o.frames[config.candidates..needed].to_vec(), false)?;
    let start = initial_latents(model, 1, FitMode::Latent, config.fit.seed);
    let mut scores = Vec::new();
    let screen = FitConfig {
        epochs: config.screen_epochs,
        mode: FitMode::Latent,
        ..config.fit
    };
    for c in 0..config.candidates {
        progress(&format!("screening input view {c}"));
        let fitted = fit(
            model,
            &volumes,
            &start,
            &[FitView::from_frame(&o.dir, &o.frames[c], false)?],
            &screen,
            &|_, _| true,
        )?;
        scores.push((
            c,
            truth
                .score(
                    scorer,
                    &model.params,
                    &volumes,
                    &fitted.latents,
                    config.screen_views,
                    samples,
                )?
                .psnr,
        ));
    }
    scores.sort_by(|a, b| b.1.total_cmp(&a.1));
    let best = scores[0].0;
    let mut methods = BTreeMap::new();
    methods.insert(
        "baseline".to_string(),
        truth.score(
            scorer,
            &model.params,
            &volumes,
            &start,
            config.held_out,
            samples,
        )?,
    );
    for (name, mode) in [
        ("latent", FitMode::Latent),
        ("model", FitMode::Decoder),
        ("both", FitMode::Both),
    ] {
        progress(&format!("fitting ({name}) from view {best}"));
        let init = initial_latents(model, 1, mode, config.fit.seed);
        let fitted = fit(
            model,
            &volumes,
            &init,
            &[FitView::from_frame(&o.dir, &o.frames[best], false)?],
            &FitConfig { mode, ..config.fit },
            &|_, _| true,
        )?;
        methods.insert(
            name.to_string(),
            truth.score(
                scorer,
                &fitted.params,
                &volumes,
                &fitted.latents,
                config.held_out,
                samples,
            )?,
        );
    }
    let mut few_view = BTreeMap::new();
    for &k in config.few_view.iter().filter(|&&k| k <= scores.len()) {
        // One view is the latent row itself: same view, start and settings.
        let m = if k == 1 {
            methods["latent"]
        } else {
            progress(&format!("fitting from {k} views"));
            let views: Vec<FitView> = scores
                .iter()
                .take(k)
                .map(|&(c, _)| FitView::from_frame(&o.dir, &o.frames[c], false))
                .collect::<Result<_>>()?;
            let fitted = fit_latents(model, &volumes, &views, &config.fit)?;
            truth.score(
                scorer,
                &model.params,
                &volumes,
                &fitted.latents,
                config.held_out,
                samples,
            )?
        };
        few_view.insert(k, m);
    }
    Ok(ObjectViews {
        object: id.to_string(),
        input_view: best,
        methods,
        few_view,
    })
}

/// All objects of each falling scene fitted jointly from its view 0 (with instance masks), then
/// rendered from held-out views; compared on the objects only (floor pixels set to white).
fn evaluate_falling(
    model: &Model,
    dataset: &Path,
    config: &ViewEvalConfig,
    scorer: &Scorer,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<Option<FallingEval>> {
    let Ok(ids) = super::scenes::scene_ids(dataset, config.max_scenes) else {
        return Ok(None);
    };
    if ids.is_empty() {
        return Ok(None);
    }
    let rows = super::scenes::each_scene(
        dataset,
        config.max_scenes,
        out,
        "scenes",
        &config.cache_key(model),
        progress,
        |scene| evaluate_scene(model, dataset, scene, config, scorer),
    )?;
    let fitted: Vec<Metrics> = rows.iter().map(|r| r.fitted).collect();
    let baseline: Vec<Metrics> = rows.iter().map(|r| r.baseline).collect();
    Ok(Some(FallingEval {
        scenes: ids.len(),
        fitted: Metrics::mean(&fitted),
        baseline: Metrics::mean(&baseline),
    }))
}

fn evaluate_scene(
    model: &Model,
    dataset: &Path,
    scene: &FallingScene,
    config: &ViewEvalConfig,
    scorer: &Scorer,
) -> Result<SceneViews> {
    let id = scene.id.as_str();
    let dir = scene_dir(dataset, id);
    let SceneFit {
        transforms,
        volumes,
        start,
        fitted,
    } = fit_scene_from_views(model, &dir, scene, &config.fit, 1)?;
    let truth = Truth::load(
        &dir,
        transforms
            .frames
            .iter()
            .skip(1)
            .take(config.falling_views)
            .cloned()
            .collect(),
        true,
    )?;
    let samples = config.fit.samples_per_ray;
    Ok(SceneViews {
        scene: id.to_string(),
        fitted: truth.score(
            scorer,
            &model.params,
            &volumes,
            &fitted.latents,
            config.falling_views,
            samples,
        )?,
        baseline: truth.score(
            scorer,
            &model.params,
            &volumes,
            &start,
            config.falling_views,
            samples,
        )?,
    })
}

impl ViewEvalReport {
    /// The table in the shape of the paper's Table 1, plus the few-view and falling rows.
    pub fn markdown(&self) -> String {
        let lp = |m: &Metrics| m.lpips.map_or("n/a".to_string(), |v| format!("{v:.3}"));
        let op = |m: &Metrics| {
            m.object_psnr
                .map_or("n/a".to_string(), |v| format!("{v:.2}"))
        };
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Novel views of {} test objects: best of {} input views, {} held-out views each.\n",
            self.objects.len(),
            self.config.candidates,
            self.config.held_out
        );
        let _ = writeln!(
            s,
            "| metric | {} |",
            METHODS
                .iter()
                .map(|(_, n)| *n)
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "|---|{}", "---|".repeat(METHODS.len()));
        for (label, f) in [
            ("PSNR ↑", 0usize),
            ("PSNR, object pixels ↑", 3),
            ("SSIM ↑", 1),
            ("LPIPS ↓", 2),
        ] {
            let cells: Vec<String> = METHODS
                .iter()
                .map(|(m, _)| {
                    let row = self.table[*m];
                    match f {
                        0 => format!("{:.2}", row.psnr),
                        1 => format!("{:.3}", row.ssim),
                        2 => lp(&row),
                        _ => op(&row),
                    }
                })
                .collect();
            let _ = writeln!(s, "| {label} | {} |", cells.join(" | "));
        }
        if !self.few_view.is_empty() {
            let _ = writeln!(
                s,
                "\nFew-view fitting (latent mode):\n\n| input views | PSNR | PSNR, object pixels | SSIM | LPIPS |\n|---|---|---|---|---|"
            );
            for (k, m) in &self.few_view {
                let _ = writeln!(
                    s,
                    "| {k} | {:.2} | {} | {:.3} | {} |",
                    m.psnr,
                    op(m),
                    m.ssim,
                    lp(m)
                );
            }
        }
        if let Some(f) = &self.falling {
            let _ = writeln!(
                s,
                "\nFalling scenes ({} scenes, all objects fitted jointly from one view, {} held-out views, objects only):\n\n| | PSNR | PSNR, object pixels | SSIM | LPIPS |\n|---|---|---|---|---|",
                f.scenes, self.config.falling_views
            );
            let _ = writeln!(
                s,
                "| no fit (mean latents) | {:.2} | {} | {:.3} | {} |",
                f.baseline.psnr,
                op(&f.baseline),
                f.baseline.ssim,
                lp(&f.baseline)
            );
            let _ = writeln!(
                s,
                "| latents fitted | {:.2} | {} | {:.3} | {} |",
                f.fitted.psnr,
                op(&f.fitted),
                f.fitted.ssim,
                lp(&f.fitted)
            );
        }
        if !self.lpips {
            let _ = writeln!(
                s,
                "\nLPIPS: weights absent (run `python3 assets/lpips/fetch.py`)."
            );
        }
        s
    }
}
