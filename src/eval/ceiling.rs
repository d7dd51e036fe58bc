//! `eval ceiling`: what the hand could pick from the falling scenes' tables if every shoe's
//! shape were known. Candidates are drawn on each true shoe's mesh as the planner draws them
//! on a fitted surface (antipodal, the open gripper clear of the shoe and of the table), and
//! each is executed in clutter trials with every other shoe present. A shoe none of whose
//! candidates holds cannot be picked from where it lies by any ranking of such candidates:
//! this bounds `eval pick` and a clearing's picks apart from the fit, and says how the bound
//! depends on how a shoe lies.

use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::scenes::PhysicsJob;
use crate::data::falling::FallingScene;
use crate::error::{Error, Result};
use crate::grasp::annotate::dataset_grasp_object;
use crate::grasp::candidates::{CandidateConfig, sample_candidates_above};
use crate::grasp::clutter::{ClutterConfig, clutter_score};
use crate::grasp::gripper::Gripper;
use crate::mesh::bvh::Bvh;
use crate::pose::Pose;
use crate::rng::Rng;

/// Settings of `eval ceiling`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CeilingConfig {
    /// How candidates are drawn on each true shoe (`count` a shoe).
    pub candidates: CandidateConfig,
    /// How a clutter trial runs and judges (as `eval pick`'s).
    pub clutter: ClutterConfig,
    /// Perturbed clutter trials per candidate.
    pub trials: usize,
    /// Fraction of a candidate's trials that must succeed for it to hold.
    pub success_score: f32,
    /// Seed of the candidates and the trials.
    pub seed: u64,
    /// Falling scenes evaluated, the first by id (`None`: all).
    pub max_scenes: Option<usize>,
}

impl Default for CeilingConfig {
    fn default() -> Self {
        CeilingConfig {
            candidates: CandidateConfig {
                count: 24,
                ..CandidateConfig::default()
            },
            clutter: ClutterConfig::default(),
            trials: 8,
            success_score: 0.5,
            seed: 0,
            max_scenes: None,
        }
    }
}

impl CeilingConfig {
    fn validate(&self) -> Result<()> {
        self.clutter.validate()?;
        if self.candidates.count == 0 || self.candidates.count > MAX_CANDIDATES {
            return Err(Error::invalid(
                "--candidates",
                format!(
                    "must lie in 1..={MAX_CANDIDATES}, got {}",
                    self.candidates.count
                ),
            ));
        }
        crate::grasp::validate_trials("--trials", self.trials)?;
        if !(self.success_score > 0.0 && self.success_score <= 1.0) {
            return Err(Error::invalid(
                "success score",
                format!("must lie in (0, 1], got {}", self.success_score),
            ));
        }
        Ok(())
    }

    fn cache_key(&self) -> Self {
        CeilingConfig {
            max_scenes: None,
            ..self.clone()
        }
    }
}

/// The most candidates a shoe may be asked for.
pub const MAX_CANDIDATES: usize = 10_000;

/// How a shoe lies: which of its axes (x length, y width, z height, the dataset's frame)
/// stands closest to vertical.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Lying {
    /// Height vertical, sole down.
    Upright,
    /// Height vertical, sole up.
    UpsideDown,
    /// Width vertical: lying on its inner or outer side.
    OnItsSide,
    /// Length vertical: standing on its toe or heel.
    OnEnd,
}

impl Lying {
    /// How a shoe at `pose` (object frame to world, z up) lies.
    pub fn of(pose: &Pose) -> Self {
        let up = pose.inverse().transform_vector(Vec3::Z);
        let a = up.abs();
        if a.z >= a.x && a.z >= a.y {
            if up.z > 0.0 {
                Lying::Upright
            } else {
                Lying::UpsideDown
            }
        } else if a.y >= a.x {
            Lying::OnItsSide
        } else {
            Lying::OnEnd
        }
    }

    /// In words, for the tables.
    pub fn name(self) -> &'static str {
        match self {
            Lying::Upright => "upright",
            Lying::UpsideDown => "upside down",
            Lying::OnItsSide => "on its side",
            Lying::OnEnd => "on its toe or heel",
        }
    }

    const ALL: [Lying; 4] = [
        Lying::Upright,
        Lying::UpsideDown,
        Lying::OnItsSide,
        Lying::OnEnd,
    ];
}

/// One shoe's candidates and how they did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CeilingShoe {
    /// The shoe's object id.
    pub object: String,
    /// How it lies at the scene's start.
    pub lies: Lying,
    /// Candidates drawn clear of the shoe and the table (at most the config's count).
    pub candidates: usize,
    /// Each candidate's clutter score (fraction of its trials that succeeded), in draw order.
    pub scores: Vec<f32>,
}

impl CeilingShoe {
    /// Candidates that hold (their score at least `success_score`).
    pub fn holding(&self, success_score: f32) -> usize {
        self.scores.iter().filter(|&&s| s >= success_score).count()
    }

    /// Whether some candidate holds.
    pub fn pickable(&self, success_score: f32) -> bool {
        self.holding(success_score) > 0
    }
}

/// One falling scene's shoes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneCeiling {
    /// The scene's id.
    pub scene: String,
    /// Its shoes, in scene order.
    pub shoes: Vec<CeilingShoe>,
}

/// Everything `eval ceiling` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CeilingReport {
    /// The settings it ran with.
    pub config: CeilingConfig,
    /// Every scene's shoes.
    pub scenes: Vec<SceneCeiling>,
}

/// The candidates of every shoe of every falling scene (the first `max_scenes`), executed in
/// clutter; with `out`, finished scenes are kept and a rerun skips them.
pub fn evaluate_ceiling(
    dataset: &Path,
    gripper: &Gripper,
    config: &CeilingConfig,
    out: Option<&Path>,
    progress: &dyn Fn(&super::Step),
) -> Result<CeilingReport> {
    config.validate()?;
    let job = PhysicsJob {
        job: "eval ceiling",
        dataset,
        max: config.max_scenes,
        out,
        kind: "ceiling",
    };
    let scenes = job.run(config.cache_key(), gripper, progress, |scene| {
        scene_ceiling(dataset, scene, gripper, config)
    })?;
    Ok(CeilingReport {
        config: config.clone(),
        scenes,
    })
}

fn scene_ceiling(
    dataset: &Path,
    scene: &FallingScene,
    gripper: &Gripper,
    config: &CeilingConfig,
) -> Result<SceneCeiling> {
    let loaded = scene
        .objects
        .iter()
        .map(|o| dataset_grasp_object(dataset, &o.object))
        .collect::<Result<Vec<_>>>()?;
    let truth: Vec<_> = loaded
        .iter()
        .zip(&scene.objects)
        .map(|((_, object), o)| (object.clone(), o.pose))
        .collect();
    let table = Pose::from_translation(Vec3::Z * scene.ground_height)?;
    let mut shoes = Vec::with_capacity(loaded.len());
    for (i, ((mesh, object), placed)) in loaded.iter().zip(&scene.objects).enumerate() {
        let ground = placed.pose.inverse().compose(&table);
        let mut rng = Rng::stream(config.seed ^ 0xCE11, i as u64);
        let candidates = sample_candidates_above(
            gripper,
            mesh,
            &Bvh::new(mesh),
            object.shape.as_ref(),
            Some(&ground),
            &config.candidates,
            &mut rng,
        );
        let scores = candidates
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let grasp = c.transformed(&placed.pose);
                let seed = Rng::stream(config.seed, ((i as u64) << 32) | k as u64).next_u64();
                clutter_score(
                    gripper,
                    &truth,
                    i,
                    &grasp,
                    scene.ground_height,
                    config.trials,
                    seed,
                    &config.clutter,
                )
                .map(|s| s.score)
            })
            .collect::<Result<Vec<_>>>()?;
        shoes.push(CeilingShoe {
            object: placed.object.clone(),
            lies: Lying::of(&placed.pose),
            candidates: candidates.len(),
            scores,
        });
    }
    Ok(SceneCeiling {
        scene: scene.id.clone(),
        shoes,
    })
}

impl CeilingReport {
    /// Shoes with a candidate that holds, and shoes, over all scenes with `lies` (`None`: every
    /// shoe).
    pub fn pickable(&self, lies: Option<Lying>) -> (usize, usize) {
        self.shoes(lies).fold((0, 0), |(p, n), s| {
            (
                p + usize::from(s.pickable(self.config.success_score)),
                n + 1,
            )
        })
    }

    /// Every scene's shoes that lie as `lies` says (`None`: every shoe).
    fn shoes(&self, lies: Option<Lying>) -> impl Iterator<Item = &CeilingShoe> {
        self.scenes
            .iter()
            .flat_map(|s| &s.shoes)
            .filter(move |s| lies.is_none_or(|l| s.lies == l))
    }

    /// The tables in markdown.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let mut md = format!(
            "The hand's ceiling on {} falling scenes: up to {} candidates on each true shoe (antipodal, the open gripper clear of the shoe and the table), each executed in {} perturbed clutter trials with every other shoe present; a shoe is pickable when one candidate holds in at least {:.0} % of its trials.\n\n",
            self.scenes.len(),
            c.candidates.count,
            c.trials,
            100.0 * c.success_score
        );
        md.push_str("| how the shoe lies | shoes | pickable | candidates a shoe | holding a shoe |\n|---|---|---|---|---|\n");
        let mut row = |name: &str, lies: Option<Lying>| {
            let (p, n) = self.pickable(lies);
            if n == 0 {
                return;
            }
            let per = |f: &dyn Fn(&CeilingShoe) -> usize| {
                self.shoes(lies).map(f).sum::<usize>() as f64 / n as f64
            };
            let _ = writeln!(
                md,
                "| {name} | {n} | {p} ({:.1} %) | {:.1} | {:.1} |",
                100.0 * p as f64 / n as f64,
                per(&|s| s.candidates),
                per(&|s| s.holding(c.success_score)),
            );
        };
        for lies in Lying::ALL {
            row(lies.name(), Some(lies));
        }
        row("**all**", None);
        md.push_str("\n| scene | shoes (how it lies: holding candidates of drawn) |\n|---|---|\n");
        for s in &self.scenes {
            let cells: Vec<String> = s
                .shoes
                .iter()
                .map(|shoe| {
                    format!(
                        "{} ({}: {} of {})",
                        shoe.object,
                        shoe.lies.name(),
                        shoe.holding(c.success_score),
                        shoe.candidates
                    )
                })
                .collect();
            let _ = writeln!(md, "| {} | {} |", s.scene, cells.join("; "));
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use glam::Quat;

    use super::*;

    #[test]
    fn how_a_shoe_lies_is_read_from_its_vertical_axis() {
        let at = |q: Quat| Lying::of(&Pose::new(q, Vec3::new(0.1, 0.2, 0.05)).unwrap());
        assert_eq!(at(Quat::IDENTITY), Lying::Upright);
        assert_eq!(
            at(Quat::from_rotation_x(std::f32::consts::PI)),
            Lying::UpsideDown
        );
        // Rolled 80° about its length: the width stands nearly vertical.
        assert_eq!(
            at(Quat::from_rotation_x(80f32.to_radians())),
            Lying::OnItsSide
        );
        assert_eq!(at(Quat::from_rotation_y(-85f32.to_radians())), Lying::OnEnd);
        // Turned about the vertical only: still upright.
        assert_eq!(at(Quat::from_rotation_z(2.0)), Lying::Upright);
    }

    #[test]
    fn bad_settings_are_refused() {
        let ok = CeilingConfig::default();
        assert!(ok.validate().is_ok());
        for bad in [
            CeilingConfig {
                trials: 0,
                ..ok.clone()
            },
            CeilingConfig {
                success_score: 0.0,
                ..ok.clone()
            },
            CeilingConfig {
                candidates: CandidateConfig {
                    count: 0,
                    ..ok.candidates
                },
                ..ok.clone()
            },
        ] {
            assert!(bad.validate().is_err());
        }
    }
}
