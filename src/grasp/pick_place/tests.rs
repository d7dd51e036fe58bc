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
    // Not pushed on the way in, held throughout.
    let d = out.diagnosis;
    assert!(d.approach_push < 1e-3 && d.lost_after.is_none(), "{d:?}");
    assert_eq!(d.describe(), "");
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
    assert_eq!(
        out.diagnosis.lost_after,
        Some(Phase::Close),
        "{:?}",
        out.diagnosis
    );
    assert_eq!(out.diagnosis.describe(), "not gripped");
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

/// A box set down in a bin on one placed there before rests higher than it was picked, and is
/// placed all the same: shoes cleared into a bin pile up.
#[test]
fn a_box_set_down_on_another_in_a_bin_is_placed() {
    let bin = Bin {
        centre: [0.3, 0.0],
        inner_half: [0.06, 0.06],
        wall_height: 0.06,
        wall_thickness: 0.01,
    };
    let objects = [box_on_table(0.0, 0.0), box_on_table(0.3, 0.0)];
    let out = pick_and_place(
        &gripper(),
        &objects,
        0,
        &top_grasp(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Bin(bin),
        0.0,
        &PickPlaceConfig::default(),
    )
    .unwrap();
    let at = out.final_object.translation();
    assert!(bin.contains(at) && at.z > 0.045, "{at:?}");
    assert!(out.held && out.placed, "{at:?}");
}

/// A small box on the approach's axis just behind the palm at the grasp: neither the grasp
/// pose nor the approach's start touches it, but the palm passes through it on the way in.
#[test]
fn a_grasp_whose_way_in_sweeps_through_an_object_is_refused() {
    use crate::grasp::filter::{FilterConfig, GripperClouds};
    let gripper = gripper();
    let grasp = top_grasp(Vec3::new(0.0, 0.0, 0.03));
    let clouds = GripperClouds::sample(&gripper, &FilterConfig::default()).unwrap();
    // The open hand's back, measured from the tool centre against the approach.
    let back = clouds.open.iter().map(|p| -p.z).fold(f32::MIN, f32::max);
    // 8 mm across, 6 mm behind the hand: at the approach's start, 8 cm further on, it lies
    // between the open fingers.
    let obstacle = (
        GraspObject::new(SharedShape::cuboid(0.004, 0.004, 0.004)),
        Pose::from_translation(grasp.position + Vec3::Z * (back + 0.01)).unwrap(),
    );
    let config = PickPlaceConfig::default();
    let controller = PickPlaceController::new(
        &gripper,
        &grasp,
        &Place::Spot([0.25, 0.1]),
        (&*box_on_table(0.0, 0.0).0.shape, box_on_table(0.0, 0.0).1),
        0.0,
        &config,
    )
    .unwrap();
    let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
    let touches = |palm: &Pose| gripper.intersects(palm, open, &*obstacle.0.shape, &obstacle.1);
    let at_grasp = gripper.palm_pose(&grasp.pose().unwrap());
    assert!(!touches(&at_grasp) && !touches(&controller.palm_start()));
    let objects = [box_on_table(0.0, 0.0), obstacle];
    let out = pick_and_place(
        &gripper,
        &objects,
        0,
        &grasp,
        &Place::Spot([0.25, 0.1]),
        0.0,
        &config,
    )
    .unwrap();
    assert!(
        out.collided_open && out.trajectory.is_empty(),
        "{:?}",
        out.diagnosis
    );
}

/// An object that could hang far below the grip is lifted higher than the config's lift,
/// so that it clears `carry_height`; a small one close to the grip is lifted the config's.
#[test]
fn the_lift_clears_what_the_object_could_hang_down_to() {
    let config = PickPlaceConfig::default();
    let tcp = Vec3::new(0.0, 0.0, 0.05);
    assert_eq!(
        super::controller::lift_height(&config, tcp, tcp, 0.01, 0.0),
        config.lift_height
    );
    // A 34 cm shoe held 14 cm from its centre, which reaches 17 cm from it.
    let lift = super::controller::lift_height(&config, tcp, tcp - Vec3::X * 0.14, 0.17, 0.0);
    assert!(
        (tcp.z + lift - 0.31 - config.carry_height).abs() < 1e-5,
        "{lift}"
    );
}
