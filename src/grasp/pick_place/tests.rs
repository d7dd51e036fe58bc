//! Pick and place of a box on the table, where the outcome is known.

use super::*;
use crate::grasp::grasp_frame;
use crate::grasp::gripper::project_gripper_path;

fn gripper() -> Gripper {
    Gripper::load(project_gripper_path(8)).unwrap()
}

/// A 5 cm box resting on the table at (x, y).
fn box_on_table(x: f32, y: f32) -> (GraspObject, Pose) {
    (
        GraspObject::new(SharedShape::cuboid(0.025, 0.025, 0.025)),
        Pose::from_translation(Vec3::new(x, y, 0.025)).unwrap(),
    )
}

/// From above, closing along x, the tool centre at `at`.
fn top_grasp(at: Vec3) -> Grasp {
    Grasp {
        position: at,
        rotation: grasp_frame(Vec3::X, -Vec3::Z),
        width: 0.05,
        score: 0.0,
    }
}

#[test]
fn a_box_is_carried_to_the_target_and_set_down_there() {
    let objects = [box_on_table(0.0, 0.0), box_on_table(0.0, -0.15)];
    let config = PickPlaceConfig::default();
    let out = pick_and_place(
        &gripper(),
        &objects,
        0,
        &top_grasp(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Spot([0.25, 0.1]),
        0.0,
        &config,
    )
    .unwrap();
    assert!(!out.collided_open && out.held, "{:?}", out.final_object);
    assert!(
        out.placed,
        "{} m from the target: {:?}",
        out.distance, out.final_object
    );
    assert!(out.distance < config.tolerance);
    // Every phase is in the trajectory, in order, and the box rose during the carry.
    let phases: Vec<Phase> = out.trajectory.iter().map(|s| s.phase).collect::<Vec<_>>();
    let mut order = phases.clone();
    order.dedup();
    assert_eq!(
        order,
        [
            Phase::Approach,
            Phase::Close,
            Phase::Lift,
            Phase::Carry,
            Phase::Place,
            Phase::Open,
            Phase::Retreat,
            Phase::Settle
        ]
    );
    let carried = out.trajectory.iter().filter(|s| s.phase == Phase::Carry);
    assert!(
        carried.clone().all(|s| s.object.translation().z > 0.1),
        "carried low"
    );
    // Deterministic.
    let again = pick_and_place(
        &gripper(),
        &objects,
        0,
        &top_grasp(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Spot([0.25, 0.1]),
        0.0,
        &config,
    )
    .unwrap();
    assert_eq!(out, again);
}

#[test]
fn a_grasp_beside_the_box_lifts_nothing_and_places_nothing() {
    let objects = [box_on_table(0.0, 0.0)];
    let out = pick_and_place(
        &gripper(),
        &objects,
        0,
        &top_grasp(Vec3::new(0.0, 0.09, 0.03)),
        &Place::Spot([0.25, 0.1]),
        0.0,
        &PickPlaceConfig::default(),
    )
    .unwrap();
    assert!(!out.held && !out.placed);
    // The box stayed where it was.
    assert!(
        out.final_object.translation().truncate().length() < 0.01,
        "{:?}",
        out.final_object
    );
}

#[test]
fn a_grasp_through_a_neighbour_is_refused_before_anything_moves() {
    let objects = [box_on_table(0.0, 0.0), box_on_table(0.05, 0.0)];
    let out = pick_and_place(
        &gripper(),
        &objects,
        0,
        &top_grasp(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Spot([0.25, 0.1]),
        0.0,
        &PickPlaceConfig::default(),
    )
    .unwrap();
    assert!(out.collided_open && !out.placed && out.trajectory.is_empty());
}

#[test]
fn a_box_is_carried_over_the_walls_into_a_bin() {
    let bin = Bin {
        centre: [0.3, 0.0],
        inner_half: [0.06, 0.06],
        wall_height: 0.06,
        wall_thickness: 0.01,
    };
    let out = pick_and_place(
        &gripper(),
        &[box_on_table(0.0, 0.0)],
        0,
        &top_grasp(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Bin(bin),
        0.0,
        &PickPlaceConfig::default(),
    )
    .unwrap();
    assert!(out.held && out.placed, "{:?}", out.final_object);
    assert!(bin.contains(out.final_object.translation()));
    // On the table inside, not on a wall.
    assert!(
        out.final_object.translation().z < 0.03,
        "{:?}",
        out.final_object
    );
    assert_eq!(bin.walls(0.0).len(), 4);
}
