//! `eval pick`: grasping in clutter from one image, on the dataset's falling scenes. Every shoe
//! of a scene is fitted jointly from its view 0 (or its first `views`) with the instance masks (the paper's falling-
//! shoes task); grasps are proposed over all shoes, filtered against every shoe and the table,
//! and the top 1 and top 5 executed in clutter trials ([`crate::grasp::clutter`]) with every
//! other shoe present: a grasp that strikes, lifts or scatters a neighbour fails.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cached;
use super::grasps::{EVAL_MIN_SEPARATION, Executed, SuccessRates, rates};
use super::scenes::PhysicsJob;
use crate::data::falling::{FallingScene, scene_dir};
use crate::error::{Error, Result};
use crate::field::cpu::CpuDecoder;
use crate::grasp::annotate::object_dir_parts;
use crate::grasp::clutter::{
    ClutterConfig, ClutterScore, Obstacle, clutter_score, obstacle, settle,
};
use crate::grasp::filter::{FilterConfig, GripperClouds};
use crate::grasp::gripper::Gripper;
use crate::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES, propose_in_scene};
use crate::grasp::propose::Proposal;
use crate::grasp::propose::ProposalConfig;
use crate::grasp::rehearsal::RehearsalConfig;
use crate::grasp::trial::GraspObject;
use crate::pose::Pose;
use crate::scene::{NeuralObject, Scene};
use crate::train::fit::FitConfig;
use crate::train::model::Model;

/// Settings of `eval pick`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickEvalConfig {
    /// How every shoe of a scene is fitted, jointly from its first `views` views.
    pub fit: FitConfig,
    /// Input views of each scene's fit: its frames 0 to `views − 1` (1: the paper's one view).
    #[serde(default = "one_view")]
    pub views: usize,
    /// How many grasps are proposed over all shoes, and how far apart.
    pub proposal: ProposalConfig,
    /// The rows: each ranking, named, executed on the same fits.
    pub methods: Vec<(String, ProposalMethod)>,
    /// The collision filter, against every fitted shoe and the table.
    pub filter: FilterConfig,
    /// How a clutter trial runs and judges.
    pub clutter: ClutterConfig,
    /// Perturbed clutter trials per executed grasp, and the fraction that must succeed.
    pub trials: usize,
    /// Fraction of the clutter trials that must succeed for the grasp to count as a success.
    pub success_score: f32,
    /// Seed of the clutter trials' perturbations.
    pub seed: u64,
    /// Falling scenes evaluated, the first by id (`None`: all).
    pub max_scenes: Option<usize>,
}

fn one_view() -> usize {
    1
}

impl PickEvalConfig {
    /// Surface candidates ranked by Φ, and the same rehearsed alone and among the neighbours
    /// (the default of `grasp`); five grasps 3 cm apart, 50 trials.
    pub fn new(filter: FilterConfig) -> Self {
        PickEvalConfig {
            fit: FitConfig::default(),
            views: 1,
            proposal: ProposalConfig {
                min_separation: EVAL_MIN_SEPARATION,
                ..ProposalConfig::default()
            },
            methods: Self::rankings(RehearsalConfig::default()),
            filter,
            clutter: ClutterConfig::default(),
            trials: 50,
            success_score: 0.5,
            seed: 0,
            max_scenes: None,
        }
    }

    /// The rows: surface candidates ranked by Φ, the same rehearsed with `rehearsal` on each
    /// fitted shape alone, and (when `rehearsal.clutter` is not 0) then among the fitted
    /// neighbours too.
    pub fn rankings(rehearsal: RehearsalConfig) -> Vec<(String, ProposalMethod)> {
        let rehearsed = |rehearsal| ProposalMethod::Rehearsed {
            candidates: SURFACE_CANDIDATES,
            rehearsal,
        };
        let mut rows = vec![
            (
                "surface candidates ranked by Φ, filtered".into(),
                ProposalMethod::Surface {
                    candidates: SURFACE_CANDIDATES,
                },
            ),
            (
                "the same, rehearsed on each fitted shape alone".into(),
                rehearsed(RehearsalConfig {
                    clutter: 0,
                    ..rehearsal
                }),
            ),
        ];
        if rehearsal.clutter > 0 {
            rows.push((
                "the same, then the best rehearsed among the fitted neighbours (the default of \
                 `grasp`)"
                    .into(),
                rehearsed(rehearsal),
            ));
        }
        rows
    }

    fn validate(&self) -> Result<()> {
        self.filter.validate()?;
        if self.views == 0 {
            return Err(Error::invalid("views", "at least 1 input view"));
        }
        if self.methods.is_empty() {
            return Err(Error::invalid("methods", "no ranking to evaluate"));
        }
        for (_, method) in &self.methods {
            method.validate()?;
        }
        self.clutter.validate()?;
        crate::grasp::validate_trials("trials", self.trials)
    }

    /// What a cached scene was computed with (the scene limit changes none of them).
    fn cache_key(&self) -> Self {
        PickEvalConfig {
            max_scenes: None,
            ..self.clone()
        }
    }
}

/// One falling scene's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenePicks {
    /// The scene's id.
    pub scene: String,
    /// Objects in the scene.
    pub objects: usize,
    /// The joint fit's PSNR over its input pixels.
    pub fit_psnr: Option<f64>,
    /// Shoes that move as far as a knocked neighbour, or rise as far as a lifted one, in
    /// [`AT_REST_TIME`] of the trials' physics with no hand near: a scene not at rest under
    /// the physics that judges it fails grasps that did nothing wrong.
    #[serde(default)]
    pub restless: usize,
    /// One per ranking of the config, in its order.
    pub rows: Vec<PickRow>,
}

/// How long a scene is watched for [`ScenePicks::restless`], seconds: about a clutter trial.
pub const AT_REST_TIME: f32 = 2.0;

/// How many of `objects` move `config.displaced` sideways, or rise `config.lifted`, in
/// [`AT_REST_TIME`] on the table `z = table` with no hand.
pub fn restless(
    objects: &[(GraspObject, Pose)],
    table: f32,
    config: &ClutterConfig,
) -> Result<usize> {
    let rest = settle(objects, table, &config.trial, AT_REST_TIME)?;
    Ok(objects
        .iter()
        .zip(rest)
        .filter(|((_, from), to)| {
            let d = to.translation() - from.translation();
            d.truncate().length() >= config.displaced || d.z >= config.lifted
        })
        .count())
}

/// One ranking's executed grasps in one scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickRow {
    /// World frame; `starts_in_object` is the picked object.
    pub executed: Executed,
    /// The object each grasp picks, its clutter score, and whether the open gripper at the
    /// grasp (unperturbed) already meets a neighbour.
    pub picked: Vec<usize>,
    /// Each grasp's clutter trials: its score and each failure's share.
    pub clutter: Vec<ClutterScore>,
    /// Whether the open gripper at each grasp already meets a neighbour.
    pub starts_in_neighbour: Vec<bool>,
}

/// One ranking over all scenes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickRates {
    /// The ranking's name.
    pub method: String,
    /// Its success rates over all scenes.
    pub rates: SuccessRates,
    /// Executed grasps whose open gripper starts in a neighbour.
    pub start_in_neighbour: usize,
    /// Mean over executed grasps of each failure's share of the trials.
    pub failures: ClutterScore,
}

/// Everything `eval pick` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PickEvalReport {
    /// The settings it ran with.
    pub config: PickEvalConfig,
    /// Every scene's results.
    pub scenes: Vec<ScenePicks>,
    /// Every ranking's rates over all scenes, in the config's order.
    pub methods: Vec<PickRates>,
}

/// A scene's objects fitted jointly from its first `views` views, kept under `<out>/fits/scenes/` keyed by what
/// the fit reads, so that runs differing only in Φ or the grasp settings share it.
pub(super) fn scene_latents(
    model: &Model,
    dataset: &Path,
    scene: &FallingScene,
    fit: &FitConfig,
    views: usize,
    out: Option<&Path>,
) -> Result<(Vec<Vec<f32>>, Option<f64>)> {
    cached(
        out,
        "fits/scenes",
        &scene.id,
        &(model.radiance_fingerprint(), *fit, views),
        || {
            let dir = scene_dir(dataset, &scene.id);
            let fitted = super::fit_scene_from_views(model, &dir, scene, fit, views)?.fitted;
            Ok((fitted.latents, fitted.psnr.last().copied()))
        },
    )
}

/// The scene's true objects as the clutter trials take them: carved colliders at their poses.
pub(super) fn true_objects(
    dataset: &Path,
    scene: &FallingScene,
) -> Result<Vec<(GraspObject, Pose)>> {
    scene
        .objects
        .iter()
        .map(|o| {
            let dir = crate::data::dataset::object_dir(dataset, &o.object);
            let (_, parts) = object_dir_parts(&dir)?;
            Ok((GraspObject::new(parts.shape()?), o.pose))
        })
        .collect()
}

fn evaluate_scene(
    model: &Model,
    dataset: &Path,
    scene: &FallingScene,
    gripper: &Gripper,
    clouds: &GripperClouds,
    config: &PickEvalConfig,
    out: Option<&Path>,
) -> Result<ScenePicks> {
    let (latents, fit_psnr) = scene_latents(model, dataset, scene, &config.fit, config.views, out)?;
    let objects = scene
        .objects
        .iter()
        .zip(latents)
        .map(|(o, z)| NeuralObject::new(&o.object, o.pose, o.volume, z))
        .collect::<Result<Vec<_>>>()?;
    let neural = Scene::new([1.0; 3], objects)?;
    let filter = FilterConfig {
        ground: Some(scene.ground_height),
        grid: None,
        ..config.filter.clone()
    };
    let decoder = CpuDecoder::new(&model.params);
    let truth = true_objects(dataset, scene)?;
    let rows = config
        .methods
        .iter()
        .map(|(_, method)| {
            let proposals = propose_in_scene(
                &decoder,
                &neural,
                gripper,
                &config.proposal,
                method,
                Some((clouds, &filter)),
            )?;
            execute(
                gripper,
                &truth,
                scene.ground_height,
                &proposals,
                &filter,
                config,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ScenePicks {
        scene: scene.id.clone(),
        objects: scene.objects.len(),
        fit_psnr,
        restless: restless(&truth, scene.ground_height, &config.clutter)?,
        rows,
    })
}

/// Proposals (world frame) executed in clutter trials on the true objects.
fn execute(
    gripper: &Gripper,
    truth: &[(GraspObject, Pose)],
    table: f32,
    proposals: &[Proposal],
    filter: &FilterConfig,
    config: &PickEvalConfig,
) -> Result<PickRow> {
    let mut clutter = Vec::with_capacity(proposals.len());
    let mut starts_in_object = Vec::with_capacity(proposals.len());
    let mut starts_in_neighbour = Vec::with_capacity(proposals.len());
    for (k, p) in proposals.iter().enumerate() {
        let tcp = p.grasp.pose()?;
        let start = obstacle(gripper, truth, p.object, &tcp, table, 0.0)?;
        starts_in_object.push(start == Some(Obstacle::Picked));
        starts_in_neighbour.push(matches!(start, Some(Obstacle::Neighbour(_))));
        let seed = crate::rng::Rng::stream(config.seed, k as u64).next_u64();
        clutter.push(clutter_score(
            gripper,
            truth,
            p.object,
            &p.grasp,
            table,
            config.trials,
            seed,
            &config.clutter,
        )?);
    }
    let t_open = filter.t_open;
    Ok(PickRow {
        executed: Executed {
            grasps: proposals.iter().map(|p| p.grasp).collect(),
            physics_scores: clutter.iter().map(|c| c.score).collect(),
            filter: proposals.iter().map(|p| p.filter).collect(),
            starts_in_object,
            starts_in_fitted: proposals
                .iter()
                .map(|p| {
                    p.filter
                        .is_some_and(|v| v.open_density.is_some_and(|d| d >= t_open))
                })
                .collect(),
            rehearsal: proposals.iter().map(|p| p.rehearsal).collect(),
            clutter: proposals.iter().map(|p| p.clutter).collect(),
        },
        picked: proposals.iter().map(|p| p.object).collect(),
        clutter,
        starts_in_neighbour,
    })
}

/// Run the clutter benchmark over the dataset's falling scenes; with `out`, finished scenes
/// (and their fits) are kept and a rerun skips them.
pub fn evaluate_picks(
    model: &Model,
    dataset: &Path,
    gripper: &Gripper,
    config: &PickEvalConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<PickEvalReport> {
    config.validate()?;
    // Every scene has the views asked, before any is fitted.
    let ids = super::scenes::scene_ids(dataset, config.max_scenes)
        .map_err(|e| Error::io(dataset.join("scenes"), e))?;
    for id in &ids {
        super::input_views(&scene_dir(dataset, id), config.views)?;
    }
    let clouds = GripperClouds::sample(gripper, &config.filter)?;
    let job = PhysicsJob {
        job: "eval pick",
        dataset,
        max: config.max_scenes,
        out,
        kind: "scenes",
    };
    let key = (config.cache_key(), model.fingerprint());
    let scenes = job.run(key, gripper, progress, |scene| {
        evaluate_scene(model, dataset, scene, gripper, &clouds, config, out)
    })?;
    let methods = config
        .methods
        .iter()
        .enumerate()
        .map(|(m, (name, _))| {
            let rows: Vec<&PickRow> = scenes.iter().filter_map(|s| s.rows.get(m)).collect();
            pick_rates(name, &rows, config)
        })
        .collect();
    Ok(PickEvalReport {
        config: config.clone(),
        scenes,
        methods,
    })
}

/// One ranking's rates over its scenes.
fn pick_rates(name: &str, rows: &[&PickRow], config: &PickEvalConfig) -> PickRates {
    let executed: Vec<&Executed> = rows.iter().map(|r| &r.executed).collect();
    let all: Vec<&ClutterScore> = rows.iter().flat_map(|r| &r.clutter).collect();
    let n = all.len().max(1) as f32;
    let mean = |f: fn(&ClutterScore) -> f32| all.iter().map(|c| f(c)).sum::<f32>() / n;
    PickRates {
        method: name.to_string(),
        rates: rates(&executed, config.proposal.top_k, config.success_score),
        start_in_neighbour: rows
            .iter()
            .map(|r| r.starts_in_neighbour.iter().filter(|&&b| b).count())
            .sum(),
        failures: ClutterScore {
            score: mean(|c| c.score),
            blocked_table: mean(|c| c.blocked_table),
            blocked_picked: mean(|c| c.blocked_picked),
            blocked_neighbour: mean(|c| c.blocked_neighbour),
            lifted: mean(|c| c.lifted),
            displaced: mean(|c| c.displaced),
        },
    }
}

impl PickEvalReport {
    /// The report as Markdown: the protocol in words, then each ranking's rates and where its
    /// trials went.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let objects: usize = self.scenes.iter().map(|s| s.objects).sum();
        let mut md = format!(
            "Grasps in clutter on {} falling scenes ({objects} shoes), every shoe of a scene fitted \
             jointly from {} with instance masks ({} epochs); the top {} over all shoes, at \
             least {} cm apart, filtered against every shoe and the table; each executed in {} \
             perturbed clutter trials with every other shoe present, a success when at least \
             {:.0} % succeed (held, no neighbour lifted {:.0} cm or knocked {:.0} cm away, the \
             approach from {:.0} cm back clear).\n\n",
            self.scenes.len(),
            if c.views == 1 {
                "view 0".to_string()
            } else {
                format!("views 0 to {}", c.views - 1)
            },
            c.fit.epochs,
            c.proposal.top_k,
            c.proposal.min_separation * 100.0,
            c.trials,
            c.success_score * 100.0,
            c.clutter.lifted * 100.0,
            c.clutter.displaced * 100.0,
            c.clutter.approach_distance * 100.0,
        );
        let restless: usize = self.scenes.iter().map(|s| s.restless).sum();
        let _ = writeln!(
            md,
            "The scenes at rest under the trials' physics: {restless} of the {objects} shoes \
             move {:.0} cm or rise {:.0} cm in {AT_REST_TIME} s with no hand near.\n",
            c.clutter.displaced * 100.0,
            c.clutter.lifted * 100.0,
        );
        let _ = writeln!(
            md,
            "| ranking | top-1 success | top-5 success | top-1 score | executed | open gripper starts in the picked shoe / in a neighbour / in the fitted shapes |\n|---|---|---|---|---|---|"
        );
        for m in &self.methods {
            let r = &m.rates;
            let _ = writeln!(
                md,
                "| {} | {:.1} % | {:.1} % | {:.3} | {} | {} / {} / {} |",
                m.method,
                100.0 * r.top1,
                100.0 * r.top5,
                r.top1_score,
                r.executed,
                r.start_in_object,
                m.start_in_neighbour,
                r.start_in_fitted,
            );
        }
        let _ = writeln!(
            md,
            "\nWhere the executed grasps' trials went (mean share: succeeded; refused at the table, the picked shoe, a neighbour; a neighbour lifted, knocked away):\n"
        );
        for m in &self.methods {
            let f = &m.failures;
            let _ = writeln!(
                md,
                "- {}: {:.1} %; {:.1} / {:.1} / {:.1} %; {:.1} / {:.1} %",
                m.method,
                100.0 * f.score,
                100.0 * f.blocked_table,
                100.0 * f.blocked_picked,
                100.0 * f.blocked_neighbour,
                100.0 * f.lifted,
                100.0 * f.displaced,
            );
        }
        let names: Vec<&str> = self.methods.iter().map(|m| m.method.as_str()).collect();
        let _ = writeln!(
            md,
            "\n| scene | shoes | fit PSNR | top-5 scores ({}) |\n|---|---|---|---|",
            names.join("; ")
        );
        for s in &self.scenes {
            let rows: Vec<String> = s
                .rows
                .iter()
                .map(|r| {
                    let scores: Vec<String> = r
                        .executed
                        .physics_scores
                        .iter()
                        .map(|x| format!("{x:.2}"))
                        .collect();
                    if scores.is_empty() {
                        "none".into()
                    } else {
                        scores.join(" ")
                    }
                })
                .collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                s.scene,
                s.objects,
                s.fit_psnr.map_or("–".into(), |p| format!("{p:.2} dB")),
                rows.join("; "),
            );
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use glam::{Quat, Vec3};
    use rapier3d::prelude::SharedShape;

    use super::*;

    #[test]
    fn a_toppling_pole_is_restless_and_a_lying_box_is_not() {
        let placed = |half: Vec3, pose: Pose| {
            (
                GraspObject::new(SharedShape::cuboid(half.x, half.y, half.z)),
                pose,
            )
        };
        let lying = placed(
            Vec3::splat(0.025),
            Pose::from_translation(Vec3::new(0.3, 0.0, 0.025)).unwrap(),
        );
        // A 40 cm pole standing on its end, tilted 10°: its centre falls 20 cm sideways.
        let tilt = Quat::from_rotation_y(10f32.to_radians());
        let pole = placed(
            Vec3::new(0.01, 0.01, 0.2),
            Pose::new(tilt, tilt * Vec3::new(0.0, 0.0, 0.2) + Vec3::Z * 0.002).unwrap(),
        );
        let config = ClutterConfig::default();
        assert_eq!(
            restless(std::slice::from_ref(&lying), 0.0, &config).unwrap(),
            0
        );
        assert_eq!(restless(&[lying, pole], 0.0, &config).unwrap(), 1);
    }
}
