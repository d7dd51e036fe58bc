//! Clutter trials on analytic boxes whose outcome is known.

use super::*;
use crate::grasp::grasp_frame;
use crate::grasp::gripper::project_gripper_path;

fn gripper() -> Gripper {
    Gripper::load(project_gripper_path(8)).unwrap()
}

/// A box of half extents `half` resting with its centre at `at`.
fn placed_box(half: Vec3, at: Vec3) -> (GraspObject, Pose) {
    (
        GraspObject::new(SharedShape::cuboid(half.x, half.y, half.z)),
        Pose::from_translation(at).unwrap(),
    )
}

/// Closing along x with the tool centre at `at`, approaching along `approach`.
fn grasp_at(at: Vec3, approach: Vec3) -> Grasp {
    Grasp {
        position: at,
        rotation: grasp_frame(Vec3::X, approach),
        width: 0.0,
        score: 0.0,
    }
}

const CUBE: Vec3 = Vec3::splat(0.025);

#[test]
fn a_box_alone_on_the_table_is_picked_and_a_far_neighbour_is_left_alone() {
    let g = gripper();
    let objects = [
        placed_box(CUBE, Vec3::new(0.0, 0.0, 0.025)),
        placed_box(CUBE, Vec3::new(0.3, 0.0, 0.025)),
    ];
    let grasp = grasp_at(Vec3::new(0.0, 0.0, 0.03), -Vec3::Z);
    let config = ClutterConfig::default();
    let outcome = run_clutter_trial(&g, &objects, 0, &grasp.pose().unwrap(), 0.0, &config).unwrap();
    assert!(outcome.success(), "{outcome:?}");
    let s = clutter_score(&g, &objects, 0, &grasp, 0.0, 10, 3, &config).unwrap();
    assert!(s.score >= 0.9, "{s:?}");
    assert_eq!(
        s,
        clutter_score(&g, &objects, 0, &grasp, 0.0, 10, 3, &config).unwrap(),
        "same seed, same score"
    );
}

#[test]
fn a_grasp_whose_fingers_would_strike_a_neighbour_is_refused_before_it_moves() {
    let g = gripper();
    let config = ClutterConfig::default();
    let grasp = grasp_at(Vec3::new(0.0, 0.0, 0.03), -Vec3::Z);
    let tcp = grasp.pose().unwrap();
    // A neighbour against the target's +x face, where the open finger comes down.
    let beside = [
        placed_box(CUBE, Vec3::new(0.0, 0.0, 0.025)),
        placed_box(CUBE, Vec3::new(0.06, 0.0, 0.025)),
    ];
    let outcome = run_clutter_trial(&g, &beside, 0, &tcp, 0.0, &config).unwrap();
    assert_eq!(outcome.blocked, Some(Obstacle::Neighbour(1)), "{outcome:?}");
    assert_eq!(outcome.steps, 0);
    assert!(!outcome.success());
    // A neighbour the hand would meet only on its way down: clear at the grasp, refused on
    // the approach.
    let above = [
        placed_box(CUBE, Vec3::new(0.0, 0.0, 0.025)),
        placed_box(CUBE, Vec3::new(0.0, 0.0, 0.2)),
    ];
    assert_eq!(obstacle(&g, &above, 0, &tcp, 0.0, 0.0).unwrap(), None);
    assert_eq!(
        obstacle(&g, &above, 0, &tcp, 0.0, config.approach_distance).unwrap(),
        Some(Obstacle::Neighbour(1))
    );
    let s = clutter_score(&g, &beside, 0, &grasp, 0.0, 8, 1, &config).unwrap();
    assert_eq!((s.score, s.blocked_neighbour), (0.0, 1.0), "{s:?}");
    // Fingers through the table.
    let low = grasp_at(Vec3::new(0.0, 0.0, 0.0), -Vec3::Z).pose().unwrap();
    assert_eq!(
        obstacle(&g, &beside[..1], 0, &low, 0.0, 0.0).unwrap(),
        Some(Obstacle::Table)
    );
}

#[test]
fn a_grasp_that_lifts_two_objects_is_scored_a_failure() {
    let g = gripper();
    let config = ClutterConfig::default();
    // A small box resting on a tall target; the hand comes from the side (its palm, 6 cm
    // high, clear of the table) and carries both.
    let objects = [
        placed_box(Vec3::new(0.025, 0.025, 0.045), Vec3::new(0.0, 0.0, 0.045)),
        placed_box(Vec3::new(0.015, 0.015, 0.01), Vec3::new(0.0, 0.0, 0.1005)),
    ];
    let grasp = grasp_at(Vec3::new(0.0, 0.0, 0.05), Vec3::Y);
    let outcome = run_clutter_trial(&g, &objects, 0, &grasp.pose().unwrap(), 0.0, &config).unwrap();
    assert_eq!(outcome.blocked, None, "{outcome:?}");
    assert!(outcome.held, "{outcome:?}");
    assert_eq!(outcome.lifted, vec![1], "{outcome:?}");
    assert!(!outcome.success());
    // The same grasp with nothing on top succeeds.
    let alone =
        run_clutter_trial(&g, &objects[..1], 0, &grasp.pose().unwrap(), 0.0, &config).unwrap();
    assert!(alone.success(), "{alone:?}");
}

#[test]
fn bad_scenes_and_settings_are_refused() {
    let g = gripper();
    let objects = [placed_box(CUBE, Vec3::new(0.0, 0.0, 0.025))];
    let tcp = grasp_at(Vec3::new(0.0, 0.0, 0.03), -Vec3::Z)
        .pose()
        .unwrap();
    let config = ClutterConfig::default();
    let e = run_clutter_trial(&g, &objects, 1, &tcp, 0.0, &config).unwrap_err();
    assert!(e.to_string().contains("picked"), "{e}");
    let e = run_clutter_trial(&g, &objects, 0, &tcp, f32::NAN, &config).unwrap_err();
    assert!(e.to_string().contains("table"), "{e}");
    for (table, distance) in [(f32::NAN, 0.05), (0.0, f32::NAN), (0.0, -1.0)] {
        assert!(obstacle(&g, &objects, 0, &tcp, table, distance).is_err());
    }
    let bad = ClutterConfig {
        lifted: -0.1,
        ..config
    };
    let e = run_clutter_trial(&g, &objects, 0, &tcp, 0.0, &bad).unwrap_err();
    assert!(e.to_string().contains("clutter.lifted"), "{e}");
}

#[test]
fn a_scene_settles_onto_the_table_and_a_resting_one_stays_put() {
    let trial = ClutterConfig::default().trial;
    let objects = [
        // Floating 2 cm above the table, and resting on it.
        placed_box(CUBE, Vec3::new(0.0, 0.0, 0.045)),
        placed_box(CUBE, Vec3::new(0.3, 0.0, 0.025)),
    ];
    let rest = settle(&objects, 0.0, &trial, 0.5).unwrap();
    assert!(
        (rest[0].translation().z - 0.025).abs() < 0.002,
        "{:?}",
        rest[0]
    );
    let still = rest[1].translation() - objects[1].1.translation();
    assert!(still.length() < 0.001, "{still:?}");
    // No time, no motion; a time that is not one, or past the cap, is refused.
    assert_eq!(settle(&objects, 0.0, &trial, 0.0).unwrap()[0], objects[0].1);
    for bad in [f32::NAN, -1.0, MAX_SETTLE + 1.0] {
        let e = settle(&objects, 0.0, &trial, bad).unwrap_err();
        assert!(e.to_string().contains("settle"), "{e}");
    }
    assert!(settle(&objects, f32::INFINITY, &trial, 0.5).is_err());
}
