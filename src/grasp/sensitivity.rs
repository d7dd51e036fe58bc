//! How the scores of a fixed set of grasps move with each trial setting: the squeeze force, the
//! pads' friction, the shake's amplitude and rate, and the perturbation's size, each halved and
//! doubled around the defaults. A label that flips when a setting moves within what a real
//! hand could have says more about the setting than about the grasp.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::Grasp;
use super::gripper::Gripper;
use super::trial::{GraspObject, TrialConfig, verify};
use crate::error::Result;

/// One trial setting at one value.
#[derive(Clone, Debug, PartialEq)]
pub struct Variation {
    /// The setting varied (`defaults` for the unvaried row).
    pub setting: &'static str,
    /// Its value in the variation (0 in the `defaults` row).
    pub value: f32,
    /// The trial settings with it.
    pub config: TrialConfig,
}

/// The defaults, then each setting halved and doubled.
pub fn variations(base: &TrialConfig) -> Vec<Variation> {
    type Knob = (&'static str, fn(&mut TrialConfig) -> &mut f32);
    let knobs: [Knob; 6] = [
        ("finger force (N)", |c| &mut c.finger_force),
        ("friction", |c| &mut c.friction),
        ("shake angle (rad)", |c| &mut c.shake_angle),
        ("shake frequency (Hz)", |c| &mut c.shake_frequency),
        ("perturbation (m)", |c| &mut c.perturb_translation),
        ("perturbation (rad)", |c| &mut c.perturb_rotation),
    ];
    let mut out = vec![Variation {
        setting: "defaults",
        value: 0.0,
        config: *base,
    }];
    for (setting, knob) in knobs {
        for factor in [0.5, 2.0] {
            let mut config = *base;
            *knob(&mut config) *= factor;
            out.push(Variation {
                setting,
                value: *knob(&mut config),
                config,
            });
        }
    }
    out
}

/// What one variation did to the grasps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensitivityRow {
    /// The setting varied (`defaults` for the unvaried row).
    pub setting: String,
    /// Its value (0 in the `defaults` row).
    pub value: f32,
    /// Mean score over all grasps.
    pub mean_score: f64,
    /// Grasps that count as a success (score ≥ `success`).
    pub successes: usize,
    /// Grasps whose verdict differs from the defaults'.
    pub flipped: usize,
    /// Grasps scored.
    pub grasps: usize,
}

/// Score every object's grasps under each variation; `progress` sees each row as it finishes.
pub fn sensitivity(
    gripper: &Gripper,
    objects: &[(GraspObject, Vec<Grasp>)],
    trials: usize,
    seed: u64,
    success: f32,
    base: &TrialConfig,
    progress: &dyn Fn(&SensitivityRow),
) -> Result<Vec<SensitivityRow>> {
    let mut rows = Vec::new();
    let mut reference: Option<Vec<bool>> = None;
    for v in variations(base) {
        let mut scores = Vec::new();
        for (object, grasps) in objects {
            scores.extend(verify(gripper, object, grasps, trials, seed, &v.config)?);
        }
        let verdicts: Vec<bool> = scores.iter().map(|&s| s >= success).collect();
        let flipped = reference.as_ref().map_or(0, |r| {
            r.iter().zip(&verdicts).filter(|(a, b)| a != b).count()
        });
        let row = SensitivityRow {
            setting: v.setting.to_string(),
            value: v.value,
            mean_score: scores.iter().map(|&s| f64::from(s)).sum::<f64>()
                / scores.len().max(1) as f64,
            successes: verdicts.iter().filter(|&&h| h).count(),
            flipped,
            grasps: scores.len(),
        };
        progress(&row);
        reference.get_or_insert(verdicts);
        rows.push(row);
    }
    Ok(rows)
}

/// The rows as a markdown table.
pub fn markdown(rows: &[SensitivityRow]) -> String {
    let mut s = String::from(
        "| setting | value | mean score | successes | verdicts flipped |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {} / {} | {} |",
            r.setting,
            if r.setting == "defaults" {
                "—".to_string()
            } else {
                format!("{:.4}", r.value)
            },
            r.mean_score,
            r.successes,
            r.grasps,
            r.flipped
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::grasp_frame;
    use crate::grasp::gripper::project_gripper_path;
    use glam::Vec3;
    use rapier3d::prelude::SharedShape;

    #[test]
    fn each_setting_is_halved_and_doubled_and_heavier_loads_flip_verdicts() {
        let base = TrialConfig::default();
        let v = variations(&base);
        assert_eq!(v.len(), 13);
        assert_eq!(v[0].config, base);
        assert_eq!(v[1].config.finger_force, 0.5 * base.finger_force);
        assert_eq!(v[2].config.finger_force, 2.0 * base.finger_force);
        assert_eq!(v[4].config.friction, 2.0 * base.friction);

        // A heavy box that the default grip just carries: half the force drops it.
        let gripper = Gripper::load(project_gripper_path(8)).unwrap();
        let object = GraspObject::new(SharedShape::cuboid(0.025, 0.025, 0.025));
        let grasp = Grasp {
            position: Vec3::ZERO,
            rotation: grasp_frame(Vec3::X, -Vec3::Z),
            width: 0.05,
            score: 0.0,
        };
        // 2μF = m·g at 14 N: the default 20 N holds it, 10 N does not.
        let base = TrialConfig {
            object_density: 2.0 * 1.0 * 14.0 / 9.81 / 0.05f32.powi(3),
            ..TrialConfig::default()
        };
        let rows = sensitivity(
            &gripper,
            &[(object, vec![grasp])],
            4,
            0,
            0.5,
            &base,
            &|_| {},
        )
        .unwrap();
        assert_eq!(rows[0].successes, 1, "{rows:?}");
        assert_eq!(
            (rows[1].setting.as_str(), rows[1].flipped),
            ("finger force (N)", 1)
        );
        assert_eq!(rows[2].flipped, 0, "doubling the force keeps it held");
        assert!(markdown(&rows).contains("| finger force (N) | 10.0000 |"));
    }
}
