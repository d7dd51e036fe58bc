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
use crate::occupancy::scene_density;
use crate::pose::Pose;
use crate::raytrace::PlacedVolume;
use crate::rng::Rng;

/// Settings of the filter. The thresholds are sums of density (1/m) over the cloud's points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterConfig {
    /// Points per cloud (the paper: 1000).
    pub points: usize,
    pub t_open: f32,
    pub t_closed: f32,
    /// Height (world z) of a ground plane no part of the gripper may go below.
    pub ground: Option<f32>,
    pub seed: u64,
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
        }
    }
}

impl FilterConfig {
    /// The thresholds calibrated for a model (`<model>/filter.json`), or the defaults.
    pub fn for_model(dir: &Path) -> Result<FilterConfig> {
        let path = dir.join("filter.json");
        if path.exists() {
            Ok(crate::io::load_json::<FilterCalibration>(&path)?.config)
        } else {
            Ok(FilterConfig::default())
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.points == 0 || !(self.t_open.is_finite() && self.t_closed.is_finite()) {
            return Err(Error::invalid(
                "filter",
                "needs at least one point and finite thresholds",
            ));
        }
        Ok(())
    }
}

/// How the filter's thresholds were chosen, stored as `filter.json` beside a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterCalibration {
    pub config: FilterConfig,
    pub method: String,
    pub objects: usize,
    pub grasps: usize,
    /// Quantiles of the open and closed sums over the good labelled grasps.
    pub open_quantiles: Vec<(f32, f32)>,
    pub closed_quantiles: Vec<(f32, f32)>,
}

/// The gripper's surface as points in the tool-centre frame, open and closed.
#[derive(Clone, Debug)]
pub struct GripperClouds {
    pub open: Vec<Vec3>,
    pub closed: Vec<Vec3>,
}

impl GripperClouds {
    /// `points` area-weighted samples of the collision geometry in each configuration.
    pub fn sample(gripper: &Gripper, points: usize, seed: u64) -> Result<Self> {
        let palm = gripper.palm_pose(&Pose::IDENTITY);
        let open_q = [gripper.fingers[0].upper, gripper.fingers[1].upper];
        let closed_q = [gripper.fingers[0].lower, gripper.fingers[1].lower];
        let mut rng = Rng::new(seed ^ 0xC10D);
        let mut cloud = |q| {
            let mesh = gripper.collision_mesh(&palm, q);
            let samples: Vec<Vec3> = mesh
                .sample_surface(points, &mut rng)
                .into_iter()
                .map(|(p, _)| p)
                .collect();
            if samples.len() == points {
                Ok(samples)
            } else {
                Err(Error::invalid(
                    format!("gripper {}", gripper.name),
                    "has no collision surface to sample",
                ))
            }
        };
        Ok(GripperClouds {
            open: cloud(open_q)?,
            closed: cloud(closed_q)?,
        })
    }
}

/// What the filter measured for one grasp.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterVerdict {
    pub open_density: f32,
    pub closed_density: f32,
    pub below_ground: bool,
    pub keep: bool,
}

/// The filter bound to one scene.
pub struct GraspFilter<'a> {
    pub clouds: &'a GripperClouds,
    pub config: &'a FilterConfig,
    pub volumes: &'a [PlacedVolume],
    pub field: &'a dyn RadianceField,
}

impl GraspFilter<'_> {
    /// Judge grasps given in the world frame.
    pub fn judge(&self, grasps: &[Grasp]) -> Result<Vec<FilterVerdict>> {
        let (open, closed) = (&self.clouds.open, &self.clouds.closed);
        let mut points = Vec::with_capacity(grasps.len() * (open.len() + closed.len()));
        for g in grasps {
            let pose = g.pose()?;
            points.extend(open.iter().chain(closed).map(|&p| pose.transform_point(p)));
        }
        let density = scene_density(self.volumes, self.field, &points);
        let per = open.len() + closed.len();
        Ok(density
            .chunks_exact(per)
            .zip(points.chunks_exact(per))
            .map(|(d, p)| {
                let open_density: f32 = d[..open.len()].iter().sum();
                let closed_density: f32 = d[open.len()..].iter().sum();
                let below_ground = self
                    .config
                    .ground
                    .is_some_and(|z| p.iter().any(|p| p.z < z));
                let keep = open_density < self.config.t_open
                    && closed_density > self.config.t_closed
                    && !below_ground;
                FilterVerdict {
                    open_density,
                    closed_density,
                    below_ground,
                    keep,
                }
            })
            .collect())
    }
}
