//! The paper's collision filter for proposed grasps. The open and the closed gripper are each
//! a cloud of points on the URDF's collision geometry (tool-centre frame). For a proposal,
//! both clouds are moved to the grasp and the radiance field's density is summed over them,
//! across every object of the scene. A grasp is kept when the open gripper sits in free space
//! (sum below `t_open`) and the closed fingers would hold matter (sum above `t_closed`), and
//! no point of either cloud is below the ground plane.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::Grasp;
use super::gripper::Gripper;
use std::path::Path;

use crate::error::{Error, Result};
use crate::field::RadianceField;
use crate::occupancy::{DensityGrid, DensitySource, SceneDensity};
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::rng::Rng;

/// Most points per gripper cloud (the paper uses 1000): each grasp judged costs this many
/// field queries per cloud, and every judged grasp's points are held at once.
pub const MAX_FILTER_POINTS: usize = 10_000;

/// Most cells along the longest side of the filter's density grid (the shipped model's is
/// 128): a 256³ grid is 17 M field queries, seconds on the CPU kernel, not hours.
pub const MAX_FILTER_GRID: usize = 256;

/// Settings of the filter. The thresholds are sums of density (1/m) over the cloud's points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterConfig {
    /// Points per cloud (the paper: 1000).
    pub points: usize,
    /// Keep a grasp only when the open gripper's sum is below this (1/m summed over the points).
    pub t_open: f32,
    /// Keep a grasp only when the closed fingers' sum is above this (1/m summed over the points).
    pub t_closed: f32,
    /// Height (world z) of a ground plane no part of the gripper may go below.
    pub ground: Option<f32>,
    /// Seed of the clouds' points.
    pub seed: u64,
    /// Sample the scene's density once on a grid of this many cells along its longest side
    /// and interpolate the clouds' points in it; `None` queries the field at every point.
    #[serde(default = "default_grid")]
    pub grid: Option<usize>,
    /// How far (metres) the open gripper must stay clear of the fitted surface: the open
    /// cloud's points sit this far out along the gripper's surface normals. A one-view fit
    /// is off by millimetres, so a gripper that only just clears the fitted shape often
    /// starts inside the real one.
    #[serde(default)]
    pub clearance: f32,
    /// The open gripper must also be clear this far back along its approach, metres (judged
    /// every [`APPROACH_STEP`]): the path a pick and place comes in by. 0 judges the grasp
    /// pose alone, as the grasp trials start there.
    #[serde(default)]
    pub approach: f32,
}

/// The largest clearance accepted (metres).
pub const MAX_CLEARANCE: f32 = 0.05;

/// The longest approach judged (metres).
pub const MAX_APPROACH: f32 = 0.5;
pub use super::APPROACH_STEP;

fn default_grid() -> Option<usize> {
    Some(128)
}

impl Default for FilterConfig {
    /// Thresholds for the shipped model, chosen on its training objects by
    /// `nerfgrasp grasps calibrate-filter` (`assets/models/shoes/filter.json` records how).
    fn default() -> Self {
        FilterConfig {
            points: 1000,
            t_open: 200.0,
            t_closed: 100.0,
            ground: None,
            seed: 0,
            grid: default_grid(),
            clearance: 0.0,
            approach: 0.0,
        }
    }
}

impl FilterConfig {
    /// The thresholds calibrated for a model (`<model>/filter.json`), or the defaults. The
    /// file's settings are validated here, so that errors name it.
    pub fn for_model(dir: &Path) -> Result<FilterConfig> {
        use crate::train::model::{FILTER_FILE, is_embedded, shipped};
        let path = dir.join(FILTER_FILE);
        if is_embedded(dir) {
            Self::from_calibration(&path, shipped::FILTER)
        } else if path.exists() {
            Self::from_calibration(&path, &crate::io::read(&path)?)
        } else {
            Ok(FilterConfig::default())
        }
    }

    /// The thresholds in a `filter.json`'s bytes, validated; errors name `path`.
    pub fn from_calibration(path: &Path, bytes: &[u8]) -> Result<FilterConfig> {
        let text = std::str::from_utf8(bytes)
            .map_err(|_| Error::invalid("", "not UTF-8 text").in_file(path))?;
        let config = crate::io::parse_json::<FilterCalibration>(path, text)?.config;
        config
            .validate()
            .map_err(|e| e.within("config").in_file(path))?;
        Ok(config)
    }

    /// Where the filter's sums come from for a scene: the grid of `self.grid`, or the field.
    pub fn density_source<'a>(
        &self,
        volumes: &'a [PlacedVolume],
        field: &'a dyn RadianceField,
    ) -> Result<Box<dyn DensitySource + 'a>> {
        Ok(match self.grid {
            Some(resolution) => Box::new(DensityGrid::sample(volumes, field, resolution)?),
            None => Box::new(SceneDensity { volumes, field }),
        })
    }

    /// Refuse settings the filter cannot run with, or that would hang it or exhaust memory:
    /// points and grid within their caps, thresholds and the ground finite, `t_open` not
    /// negative.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_FILTER_POINTS).contains(&self.points) {
            return Err(Error::invalid(
                "points",
                format!("must be 1 to {MAX_FILTER_POINTS}, got {}", self.points),
            ));
        }
        // Sums of density are never negative: a t_open below 0 keeps no grasp. A negative
        // t_closed is meaningful (no closed-finger requirement), an infinite one is not.
        if !(self.t_open.is_finite() && self.t_open >= 0.0) {
            return Err(Error::invalid(
                "t_open",
                format!(
                    "must be a finite density sum of 0 or more, got {}",
                    self.t_open
                ),
            ));
        }
        if !self.t_closed.is_finite() {
            return Err(Error::invalid(
                "t_closed",
                format!("must be a finite density sum, got {}", self.t_closed),
            ));
        }
        if let Some(z) = self.ground
            && !z.is_finite()
        {
            return Err(Error::invalid(
                "ground",
                format!("must be a finite height, got {z}"),
            ));
        }
        if !(0.0..=MAX_CLEARANCE).contains(&self.clearance) {
            return Err(Error::invalid(
                "clearance",
                format!("must be 0 to {MAX_CLEARANCE} m, got {}", self.clearance),
            ));
        }
        if !(0.0..=MAX_APPROACH).contains(&self.approach) {
            return Err(Error::invalid(
                "approach",
                format!("must be 0 to {MAX_APPROACH} m, got {}", self.approach),
            ));
        }
        if let Some(grid) = self.grid
            && !(2..=MAX_FILTER_GRID).contains(&grid)
        {
            return Err(Error::invalid(
                "grid",
                format!("must be 2 to {MAX_FILTER_GRID} cells, got {grid}"),
            ));
        }
        Ok(())
    }
}

/// How the filter's thresholds were chosen, stored as `filter.json` beside a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterCalibration {
    /// The calibrated settings.
    pub config: FilterConfig,
    /// How the thresholds were chosen, in words.
    pub method: String,
    /// Labelled training objects measured.
    pub objects: usize,
    /// Good labelled grasps measured.
    pub grasps: usize,
    /// Quantiles of the open and closed sums over the good labelled grasps.
    pub open_quantiles: Vec<(f32, f32)>,
    /// Quantiles of the closed sums, `(quantile, sum)` (see `open_quantiles`).
    pub closed_quantiles: Vec<(f32, f32)>,
}

/// The gripper's surface as points in the tool-centre frame, open and closed.
#[derive(Clone, Debug)]
pub struct GripperClouds {
    /// Points of the open gripper, pushed out along its surface normals by the clearance.
    pub open: Vec<Vec3>,
    /// Points of the closed gripper.
    pub closed: Vec<Vec3>,
}

impl GripperClouds {
    /// `config.points` area-weighted samples of the collision geometry in each
    /// configuration; the open cloud's lie `config.clearance` out from the surface.
    pub fn sample(gripper: &Gripper, config: &FilterConfig) -> Result<Self> {
        let palm = gripper.palm_pose(&Pose::IDENTITY);
        let open_q = [gripper.fingers[0].upper, gripper.fingers[1].upper];
        let closed_q = [gripper.fingers[0].lower, gripper.fingers[1].lower];
        let mut rng = Rng::new(config.seed ^ 0xC10D);
        let mut cloud = |q, offset: f32| {
            let mesh = gripper.collision_mesh(&palm, q);
            let samples: Vec<Vec3> = mesh
                .sample_surface(config.points, &mut rng)
                .into_iter()
                .map(|(p, n)| p + n * offset)
                .collect();
            if samples.len() == config.points {
                Ok(samples)
            } else {
                Err(Error::invalid(
                    format!("gripper {}", gripper.name),
                    "has no collision surface to sample",
                ))
            }
        };
        Ok(GripperClouds {
            open: cloud(open_q, config.clearance)?,
            closed: cloud(closed_q, 0.0)?,
        })
    }
}

/// What the filter measured for one grasp. Sums it did not need are not measured: none for a
/// grasp below the ground, and no open sum when the closed fingers would hold nothing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterVerdict {
    /// The open gripper's density sum at the grasp (`None`: not measured).
    pub open_density: Option<f32>,
    /// The closed fingers' density sum (`None`: not measured).
    pub closed_density: Option<f32>,
    /// Whether some part of the gripper goes below the ground plane, at the grasp or on the way in.
    pub below_ground: bool,
    /// The largest open sum back along the approach (none when it was not judged).
    #[serde(default)]
    pub approach_density: Option<f32>,
    /// Whether the filter keeps the grasp.
    pub keep: bool,
}

/// The filter bound to one scene.
pub struct GraspFilter<'a> {
    /// The gripper's clouds.
    pub clouds: &'a GripperClouds,
    /// The thresholds and the rest of the settings.
    pub config: &'a FilterConfig,
    /// The scene's summed density (all objects).
    pub density: &'a dyn DensitySource,
}

impl GraspFilter<'_> {
    /// The poses the open gripper passes on its way in to `grasp` at `pose`, nearest first
    /// (the grasp pose itself not among them).
    fn approach_poses(&self, grasp: &Grasp, pose: &Pose) -> Vec<Pose> {
        if self.config.approach <= 0.0 {
            return Vec::new();
        }
        let mut path = super::approach_path(pose, grasp.approach(), self.config.approach);
        path.remove(0);
        path
    }

    /// Judge grasps given in the world frame, cheapest test first: the ground plane (no
    /// queries), then the closed fingers' sum, then the open gripper's sum for the survivors,
    /// then the open gripper back along the approach for those still kept.
    pub fn judge(&self, grasps: &[Grasp]) -> Result<Vec<FilterVerdict>> {
        let poses = grasps.iter().map(Grasp::pose).collect::<Result<Vec<_>>>()?;
        let (open, closed) = (&self.clouds.open, &self.clouds.closed);
        let below = |pose: &Pose, cloud: &[Vec3]| {
            self.config
                .ground
                .is_some_and(|z| cloud.iter().any(|&p| pose.transform_point(p).z < z))
        };
        let below_ground: Vec<bool> = grasps
            .iter()
            .zip(&poses)
            .map(|(grasp, pose)| {
                below(pose, open)
                    || below(pose, closed)
                    || self
                        .approach_poses(grasp, pose)
                        .iter()
                        .any(|p| below(p, open))
            })
            .collect();
        let above: Vec<usize> = (0..grasps.len()).filter(|&i| !below_ground[i]).collect();
        let closed_sums = self.sums(closed, &poses, &above);
        let holding: Vec<usize> = above
            .iter()
            .zip(&closed_sums)
            .filter(|&(_, &sum)| sum > self.config.t_closed)
            .map(|(&i, _)| i)
            .collect();
        let open_sums = self.sums(open, &poses, &holding);
        let mut verdicts = vec![
            FilterVerdict {
                open_density: None,
                closed_density: None,
                below_ground: false,
                approach_density: None,
                keep: false,
            };
            grasps.len()
        ];
        for (i, v) in verdicts.iter_mut().enumerate() {
            v.below_ground = below_ground[i];
        }
        for (&i, &sum) in above.iter().zip(&closed_sums) {
            verdicts[i].closed_density = Some(sum);
        }
        for (&i, &sum) in holding.iter().zip(&open_sums) {
            verdicts[i].open_density = Some(sum);
            verdicts[i].keep = sum < self.config.t_open;
        }
        if self.config.approach > 0.0 {
            let kept: Vec<usize> = (0..grasps.len()).filter(|&i| verdicts[i].keep).collect();
            let paths: Vec<Vec<Pose>> = kept
                .iter()
                .map(|&i| self.approach_poses(&grasps[i], &poses[i]))
                .collect();
            let flat: Vec<Pose> = paths.iter().flatten().copied().collect();
            let sums = self.sums(open, &flat, &(0..flat.len()).collect::<Vec<_>>());
            let mut at = 0;
            for (&i, path) in kept.iter().zip(&paths) {
                let worst = sums[at..at + path.len()]
                    .iter()
                    .fold(0f32, |m, &s| m.max(s));
                at += path.len();
                verdicts[i].approach_density = Some(worst);
                verdicts[i].keep = worst < self.config.t_open;
            }
        }
        Ok(verdicts)
    }

    /// The scene's density summed over `cloud` placed at each of the grasps `which`.
    fn sums(&self, cloud: &[Vec3], poses: &[Pose], which: &[usize]) -> Vec<f32> {
        let points: Vec<Vec3> = which
            .iter()
            .flat_map(|&i| cloud.iter().map(move |&p| poses[i].transform_point(p)))
            .collect();
        self.density
            .density_at(&points)
            .chunks_exact(cloud.len())
            .map(|d| d.iter().sum())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A model folder whose `filter.json` holds `config` (JSON text).
    fn model_with_filter(tag: &str, config: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("nerfgrasp-filter-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = format!(
            r#"{{"config": {config}, "method": "test", "objects": 1, "grasps": 1, "open_quantiles": [], "closed_quantiles": []}}"#
        );
        std::fs::write(dir.join("filter.json"), text).unwrap();
        dir
    }

    /// A huge `grid` once hung the filter and huge `points` exhausted memory; thresholds past
    /// f32 read as infinite. Each is refused when `filter.json` is read, naming the file and
    /// the field.
    #[test]
    fn filter_json_settings_are_bounded_and_checked() {
        let good = r#"{"points": 1000, "t_open": 14.0, "t_closed": 2800.0, "ground": null, "seed": 0, "grid": 128}"#;
        let dir = model_with_filter("good", good);
        assert_eq!(FilterConfig::for_model(&dir).unwrap().grid, Some(128));
        std::fs::remove_dir_all(&dir).unwrap();
        for (tag, bad, field) in [
            ("grid", good.replace("128", "1000000000"), "config.grid"),
            (
                "points",
                good.replace("1000", "1000000000"),
                "config.points",
            ),
            ("no-points", good.replace("1000", "0"), "config.points"),
            ("open", good.replace("14.0", "1e39"), "config.t_open"),
            ("open-negative", good.replace("14.0", "-3"), "config.t_open"),
            ("closed", good.replace("2800.0", "-1e39"), "config.t_closed"),
            ("ground", good.replace("null", "-1e39"), "config.ground"),
        ] {
            let dir = model_with_filter(tag, &bad);
            let e = FilterConfig::for_model(&dir).unwrap_err().to_string();
            assert!(e.contains("filter.json") && e.contains(field), "{tag}: {e}");
            std::fs::remove_dir_all(&dir).unwrap();
        }
        assert!(FilterConfig::default().validate().is_ok());
        let unsampled = FilterConfig {
            grid: None,
            ..FilterConfig::default()
        };
        assert!(unsampled.validate().is_ok());
    }
}
