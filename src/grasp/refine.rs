//! Proposals refined with the reconstructed geometry, beyond the paper (which ranks grid points
//! by Φ and filters by density alone). Along a grasp's closing axis the density says where the
//! two surfaces between the fingers are; the grasp is moved to the middle of them, and turned by
//! small angles about its approach axis to where the pads meet the surface most squarely
//! (near-antipodal normals, from the density's gradient). A move is made only when both pads'
//! paths, from the open fingers to the surfaces, stay in free space along every line across the
//! fingers' faces, so refinement never puts a finger into the object.

use glam::{Mat3, Quat, Vec2, Vec3};

use super::Grasp;
use super::gripper::Gripper;
use crate::occupancy::DensitySource;

/// Settings of the refinement.
#[derive(Clone, Debug, PartialEq)]
pub struct RefineConfig {
    /// Density (1/m) at and above which a point is matter: the surface's level.
    pub surface_density: f32,
    /// How far from the tool centre each open pad is, metres (half the opening, plus the
    /// pad's thickness so that the finger's back also stays clear).
    pub reach: f32,
    /// Spacing of the density samples along the closing axis, metres.
    pub step: f32,
    /// Step of the central differences that give the surface normals, metres.
    pub gradient_step: f32,
    /// Turns about the approach axis that are tried, radians.
    pub turns: Vec<f32>,
    /// Lines parallel to the closing axis across the fingers' faces, as offsets from the tool
    /// centre along (a×b, a), metres: a pad meets the matter on whichever line it reaches first,
    /// and no line may have matter in a pad's path. The centre line, (0, 0), comes first.
    pub pad_lines: Vec<Vec2>,
}

impl RefineConfig {
    /// For a gripper that opens to `opening` metres with pads `pad` metres thick.
    pub fn for_opening(opening: f32, pad: f32) -> Self {
        RefineConfig {
            surface_density: 50.0,
            reach: 0.5 * opening + pad,
            step: 0.001,
            gradient_step: 0.002,
            turns: [-20.0f32, -10.0, 0.0, 10.0, 20.0]
                .iter()
                .map(|d| d.to_radians())
                .collect(),
            pad_lines: vec![Vec2::ZERO],
        }
    }

    /// For `gripper`: the reach to the backs of its open fingers, and a 3 × 4 grid of lines over
    /// its fingers' faces, 2 mm inside their edges.
    pub fn for_gripper(gripper: &Gripper) -> Self {
        const INSET: f32 = 0.002;
        let (lo, hi) = gripper.finger_bounds();
        let mut config = RefineConfig::for_opening(gripper.max_opening(), 0.0);
        if !(lo.is_finite() && hi.is_finite()) {
            return config;
        }
        config.reach = lo.x.abs().max(hi.x.abs());
        let span = |a: f32, b: f32, n: usize| -> Vec<f32> {
            let (a, b) = (a + INSET, b - INSET);
            if b <= a {
                return vec![0.5 * (a + b)];
            }
            (0..n)
                .map(|k| a + (b - a) * k as f32 / (n - 1) as f32)
                .collect()
        };
        for y in span(lo.y, hi.y, 3) {
            for z in span(lo.z, hi.z, 4) {
                config.pad_lines.push(Vec2::new(y, z));
            }
        }
        config
    }
}

/// What one line across the pads meets.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Line {
    /// Nothing between the open pads.
    Empty,
    /// Matter past a pad, or more matter in a pad's path.
    Blocked,
    /// One run of matter: its surfaces, as signed distances along the closing axis.
    Span(f32, f32),
}

/// A refined grasp and its geometric margins.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    /// The grasp centred between the surfaces and turned, in the frame `grasp` was given in.
    pub grasp: Grasp,
    /// Distance between the two surfaces along the closing axis, metres.
    pub width: f32,
    /// The smaller of the two pads' cosines between the surface normal and the closing axis
    /// (1: the pad meets the surface square on).
    pub antipodal: f32,
    /// Free travel of the tighter pad before it meets the surface, metres.
    pub clearance: f32,
}

/// The matter along one line through `centre` parallel to the closing axis `axis`, out to the
/// pads' reach either side.
fn line(density: &dyn DensitySource, centre: Vec3, axis: Vec3, config: &RefineConfig) -> Line {
    let n = (config.reach / config.step).ceil() as i64;
    let ts: Vec<f32> = (-n..=n).map(|k| k as f32 * config.step).collect();
    let points: Vec<Vec3> = ts.iter().map(|&t| centre + t * axis).collect();
    let matter: Vec<bool> = density
        .density_at(&points)
        .iter()
        .map(|&d| d >= config.surface_density)
        .collect();
    // The run of matter nearest the centre.
    let middle = n as usize;
    let Some(seed) = (0..=middle).find_map(|d| {
        [middle - d, middle + d]
            .into_iter()
            .find(|&i| i < matter.len() && matter[i])
    }) else {
        return Line::Empty;
    };
    let mut lo = seed;
    while lo > 0 && matter[lo - 1] {
        lo -= 1;
    }
    let mut hi = seed;
    while hi + 1 < matter.len() && matter[hi + 1] {
        hi += 1;
    }
    if lo == 0
        || hi + 1 == matter.len()
        || matter[..lo].contains(&true)
        || matter[hi + 1..].contains(&true)
    {
        return Line::Blocked;
    }
    // Half a sample outside the first and last matter samples: the surfaces.
    Line::Span(ts[lo] - 0.5 * config.step, ts[hi] + 0.5 * config.step)
}

/// The matter between the fingers of a grasp at `centre` with frame `rotation`: where each pad
/// first meets it over all of `config.pad_lines` (signed distances along the closing axis), or
/// `None` where there is none, or where a line has matter past a pad or in a pad's path.
fn surfaces(
    density: &dyn DensitySource,
    centre: Vec3,
    rotation: Mat3,
    config: &RefineConfig,
) -> Option<(f32, f32)> {
    let mut span: Option<(f32, f32)> = None;
    for offset in &config.pad_lines {
        let origin = centre + offset.x * rotation.y_axis + offset.y * rotation.z_axis;
        match line(density, origin, rotation.x_axis, config) {
            Line::Blocked => return None,
            Line::Empty => {}
            Line::Span(lo, hi) => {
                span = Some(span.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
            }
        }
    }
    span
}

/// The outward surface normal at `point`: minus the density's gradient, normalised.
fn normal(density: &dyn DensitySource, point: Vec3, h: f32) -> Option<Vec3> {
    let offsets = [Vec3::X, Vec3::Y, Vec3::Z];
    let points: Vec<Vec3> = offsets
        .iter()
        .flat_map(|&e| [point + h * e, point - h * e])
        .collect();
    let d = density.density_at(&points);
    let gradient = Vec3::new(d[0] - d[1], d[2] - d[3], d[4] - d[5]);
    (-gradient).try_normalize()
}

/// One orientation's candidate: centred between its surfaces if both pads' paths are free.
fn centred(
    density: &dyn DensitySource,
    grasp: &Grasp,
    rotation: Mat3,
    config: &RefineConfig,
) -> Option<Refined> {
    let axis = rotation.x_axis;
    let (lo, hi) = surfaces(density, grasp.position, rotation, config)?;
    let shift = 0.5 * (lo + hi);
    let centre = grasp.position + shift * axis;
    // From the new centre the same matter must lie between the pads with every path clear.
    let (lo, hi) = surfaces(density, centre, rotation, config)?;
    // The normals where the centre line meets the matter; a centre line through empty space
    // (the pads meet it off centre) has no squareness to offer.
    let antipodal = match line(density, centre, axis, config) {
        Line::Span(a, b) => {
            let h = config.gradient_step;
            let out_lo = normal(density, centre + (a + h) * axis, h)?;
            let out_hi = normal(density, centre + (b - h) * axis, h)?;
            (-out_lo.dot(axis)).min(out_hi.dot(axis))
        }
        _ => 0.0,
    };
    Some(Refined {
        grasp: Grasp {
            position: centre,
            rotation,
            width: hi - lo,
            ..*grasp
        },
        width: hi - lo,
        antipodal,
        clearance: config.reach - lo.abs().max(hi.abs()),
    })
}

/// Refine `grasp` against the scene's `density`: over the turns about its approach axis, the
/// centred pose with the squarest pads (ties go to the smaller turn). `None` when no turn has
/// matter between free pads, in which case the grasp should be left as it was.
pub fn refine(
    grasp: &Grasp,
    density: &dyn DensitySource,
    config: &RefineConfig,
) -> Option<Refined> {
    let approach = grasp.approach();
    let mut best: Option<(f32, Refined)> = None;
    for &turn in &config.turns {
        let rotation = Mat3::from_quat(Quat::from_axis_angle(approach, turn)) * grasp.rotation;
        let Some(r) = centred(density, grasp, rotation, config) else {
            continue;
        };
        let better = best.as_ref().is_none_or(|(t, b)| {
            r.antipodal > b.antipodal + 1e-3
                || ((r.antipodal - b.antipodal).abs() <= 1e-3 && turn.abs() < t.abs())
        });
        if better {
            best = Some((turn, r));
        }
    }
    best.map(|(_, r)| r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::grasp_frame;
    use crate::rng::Rng;

    /// A box's density with a 1 mm soft edge, as a field's would be.
    struct BoxDensity {
        centre: Vec3,
        half: Vec3,
    }

    impl BoxDensity {
        fn sdf(&self, p: Vec3) -> f32 {
            let q = (p - self.centre).abs() - self.half;
            q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
        }
    }

    impl DensitySource for BoxDensity {
        fn density_at(&self, points: &[Vec3]) -> Vec<f32> {
            points
                .iter()
                .map(|&p| 1000.0 / (1.0 + (self.sdf(p) / 0.001).exp()))
                .collect()
        }
    }

    fn config() -> RefineConfig {
        RefineConfig::for_opening(0.08, 0.012)
    }

    fn grasp(at: Vec3, closing: Vec3) -> Grasp {
        Grasp {
            position: at,
            rotation: grasp_frame(closing, -Vec3::Z),
            width: 0.0,
            score: 0.5,
        }
    }

    #[test]
    fn an_off_centre_grasp_moves_to_the_centre_line_and_squares_up() {
        let object = BoxDensity {
            centre: Vec3::new(0.01, -0.02, 0.0),
            half: Vec3::new(0.02, 0.05, 0.03),
        };
        // 1.5 cm off centre along its closing axis, and turned 15° off square.
        let closing = Quat::from_rotation_z(15f32.to_radians()) * Vec3::X;
        let g = grasp(Vec3::new(0.025, -0.02, 0.0), closing);
        let r = refine(&g, &object, &config()).expect("matter between the pads");
        let b = r.grasp.closing_axis();
        assert!(b.x.abs() > 20f32.to_radians().cos(), "closing axis {b}");
        // On the box's centre plane normal to x, within a millimetre.
        assert!(
            (r.grasp.position.x - 0.01).abs() < 0.001,
            "{}",
            r.grasp.position
        );
        // The surfaces are where the soft edge falls to the surface level, 1 mm·ln 19 outside
        // each face.
        let edge = 0.001 * 19f32.ln();
        let expected = (0.04 + 2.0 * edge) / b.x.abs();
        assert!(
            (r.width - expected).abs() < 0.002,
            "width {} vs {expected}",
            r.width
        );
        assert!(r.antipodal > 0.95, "antipodal {}", r.antipodal);
        // Squarer than the unturned grasp would be.
        let unturned = RefineConfig {
            turns: vec![0.0],
            ..config()
        };
        assert!(refine(&g, &object, &unturned).unwrap().antipodal < r.antipodal);
    }

    #[test]
    fn a_grasp_is_never_moved_into_the_object() {
        // Wider than the open gripper along x: nothing to centre on, so no move.
        let wide = BoxDensity {
            centre: Vec3::ZERO,
            half: Vec3::new(0.06, 0.02, 0.02),
        };
        let turns = RefineConfig {
            turns: vec![0.0],
            ..config()
        };
        assert!(refine(&grasp(Vec3::ZERO, Vec3::X), &wide, &turns).is_none());
        // Random grasps around a small box: whatever comes back has both pads' paths, from
        // the open fingers to the surfaces, in free space.
        let object = BoxDensity {
            centre: Vec3::ZERO,
            half: Vec3::new(0.02, 0.03, 0.025),
        };
        let c = config();
        let mut rng = Rng::new(5);
        let mut refined = 0;
        for _ in 0..200 {
            let at = Vec3::new(
                rng.uniform(-0.05, 0.05),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-0.03, 0.03),
            );
            let closing = Vec3::new(rng.normal(), rng.normal(), 0.0);
            let g = grasp(at, closing);
            let Some(r) = refine(&g, &object, &c) else {
                continue;
            };
            refined += 1;
            let b = r.grasp.closing_axis();
            let p = r.grasp.position;
            let half = 0.5 * r.width;
            let path: Vec<Vec3> = (0..=20)
                .flat_map(|k| {
                    let t = half + 0.0015 + (c.reach - half - 0.0015) * k as f32 / 20.0;
                    [p + t * b, p - t * b]
                })
                .collect();
            let worst = object.density_at(&path).into_iter().fold(0.0f32, f32::max);
            assert!(
                worst < c.surface_density,
                "a pad path crosses matter: {worst}"
            );
            assert!(r.clearance >= 0.0);
        }
        assert!(refined > 20, "only {refined} grasps refined");
    }

    /// Two boxes: the sum of their densities.
    struct TwoBoxes(BoxDensity, BoxDensity);

    impl DensitySource for TwoBoxes {
        fn density_at(&self, points: &[Vec3]) -> Vec<f32> {
            let (a, b) = (self.0.density_at(points), self.1.density_at(points));
            a.iter().zip(b).map(|(a, b)| a + b).collect()
        }
    }

    #[test]
    fn matter_beside_the_centre_line_in_a_fingers_path_blocks_the_move() {
        let gripper = Gripper::load(crate::grasp::gripper::project_gripper_path(8)).unwrap();
        let c = RefineConfig {
            turns: vec![0.0],
            ..RefineConfig::for_gripper(&gripper)
        };
        // The 8 cm hand's fingers: 12 mm thick behind 4 cm pads, 2 cm wide, 5.2 cm long.
        assert!((c.reach - 0.052).abs() < 1e-4, "reach {}", c.reach);
        assert_eq!(c.pad_lines.len(), 13);
        let object = BoxDensity {
            centre: Vec3::ZERO,
            half: Vec3::new(0.015, 0.03, 0.03),
        };
        // Approach from above (−z): the tool-centre frame's y is world ±y.
        let g = grasp(Vec3::new(0.004, 0.0, 0.0), Vec3::X);
        let alone = refine(&g, &object, &c).expect("a box between the pads");
        assert!(alone.grasp.position.x.abs() < 0.001);
        // A thin post 7 mm beside the centre line, in the left pad's path: the centre line
        // alone sees nothing of it, the finger's face does.
        let post = BoxDensity {
            centre: Vec3::new(0.03, 0.007, 0.0),
            half: Vec3::new(0.002, 0.002, 0.03),
        };
        let centre_only = RefineConfig {
            pad_lines: vec![Vec2::ZERO],
            ..c.clone()
        };
        let both = TwoBoxes(object, post);
        assert!(refine(&g, &both, &centre_only).is_some());
        assert!(refine(&g, &both, &c).is_none());
    }
}
