//! Grasp trials on simple objects whose outcome is known.

use super::*;
use crate::grasp::grasp_frame;
use crate::grasp::gripper::project_gripper_path;

fn gripper() -> Gripper {
    Gripper::load(project_gripper_path(8)).unwrap()
}

fn cuboid(half: Vec3) -> GraspObject {
    GraspObject {
        shape: SharedShape::cuboid(half.x, half.y, half.z),
    }
}

/// Closing along x, approaching from above (−z), tool centre at `at`.
fn top_grasp(at: Vec3) -> Grasp {
    Grasp {
        position: at,
        rotation: grasp_frame(Vec3::X, -Vec3::Z),
        width: 0.0,
        score: 0.0,
    }
}

#[test]
fn a_centred_grasp_on_a_small_box_holds() {
    let g = gripper();
    let object = cuboid(Vec3::splat(0.025));
    let config = TrialConfig::default();
    let grasp = top_grasp(Vec3::ZERO);
    let outcome = run_trial(&g, &object, &grasp.pose().unwrap(), &config);
    assert!(!outcome.collided_open);
    assert!(outcome.held, "{outcome:?}");
    // The fingers stopped on the box faces and never left the URDF's range.
    let closed = outcome.closed.unwrap();
    assert!(
        (closed.q[0] - 0.025).abs() < 0.002 && (closed.q[1] - 0.025).abs() < 0.002,
        "{:?}",
        closed.q
    );
    for (k, (lo, hi)) in outcome.finger_travel.iter().enumerate() {
        let f = &g.fingers[k];
        assert!(
            *lo >= f.lower - 1e-3 && *hi <= f.upper + 1e-3,
            "finger {k} travelled {lo}..{hi}"
        );
    }
    // Lifted with the hand: the box rose about 10 cm.
    let end = outcome.end.unwrap();
    assert!(end.object.translation().z > 0.08, "{:?}", end.object);
    let s = score(&g, &object, &grasp, 20, 7, &config).unwrap();
    assert!(s >= 0.9, "score {s}");
    assert_eq!(
        s,
        score(&g, &object, &grasp, 20, 7, &config).unwrap(),
        "same seed, same score"
    );
}

#[test]
fn bad_grasps_score_low() {
    let g = gripper();
    let config = TrialConfig::default();
    // Wider than the 8 cm stroke: the open fingers already hit it.
    let wide = cuboid(Vec3::new(0.05, 0.025, 0.025));
    assert!(score(&g, &wide, &top_grasp(Vec3::ZERO), 10, 1, &config).unwrap() <= 0.1);
    assert!(run_trial(&g, &wide, &top_grasp(Vec3::ZERO).pose().unwrap(), &config).collided_open);
    // Nothing between the fingers.
    let small = cuboid(Vec3::splat(0.025));
    assert!(
        score(
            &g,
            &small,
            &top_grasp(Vec3::new(0.0, 0.15, 0.0)),
            10,
            1,
            &config
        )
        .unwrap()
            <= 0.1
    );
    // At the very end of a long, heavy bar, closing across it: it twists out.
    let bar = cuboid(Vec3::new(0.25, 0.02, 0.02));
    let end = Grasp {
        position: Vec3::new(0.24, 0.0, 0.0),
        rotation: grasp_frame(Vec3::Y, -Vec3::Z),
        width: 0.04,
        score: 0.0,
    };
    let heavy = TrialConfig {
        object_density: 700.0,
        ..config
    };
    let centre = Grasp {
        position: Vec3::ZERO,
        ..end
    };
    let s_end = score(&g, &bar, &end, 10, 1, &heavy).unwrap();
    let s_centre = score(&g, &bar, &centre, 10, 1, &heavy).unwrap();
    assert!(s_end <= 0.1, "end grasp scored {s_end}");
    assert!(
        s_centre >= 0.9,
        "the same bar held at its centre scored {s_centre}"
    );
}
