//! A third-party gripper as the plugin's setting: a two-finger hand written in the Franka
//! hand's style (its link and joint names, a mimic joint, mesh visuals and collisions named by
//! `package://` paths, one finger mesh turned about z for the other finger), with STL meshes
//! of its own, picks and places a cube.

use nerfgrasp::grasp::gripper::GripperSpec;
use nerfgrasp::mesh::TriMesh;

use super::*;

/// A box of `half` extents centred at `at`, in its link's frame.
fn part(half: Vec3, at: Vec3) -> TriMesh {
    let mut mesh = nerfgrasp::mesh::cuboid(half);
    mesh.transform(&Pose::from_translation(at).unwrap(), Vec3::ONE);
    mesh
}

const HAND_URDF: &str = r#"<?xml version="1.0"?>
<robot name="franka_style_hand">
  <link name="panda_hand">
    <inertial><mass value="0.73"/><origin xyz="0 0 0.03"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0004"/></inertial>
    <visual><geometry><mesh filename="package://franka_description/meshes/visual/hand.stl"/></geometry></visual>
    <collision><geometry><mesh filename="package://franka_description/meshes/collision/hand.stl"/></geometry></collision>
  </link>
  <link name="panda_leftfinger">
    <inertial><mass value="0.15"/><origin xyz="0 0.006 0.026"/>
      <inertia ixx="3.5e-5" ixy="0" ixz="0" iyy="3.5e-5" iyz="0" izz="7e-6"/></inertial>
    <visual><geometry><mesh filename="package://franka_description/meshes/visual/finger.stl"/></geometry></visual>
    <collision><geometry><mesh filename="package://franka_description/meshes/collision/finger.stl"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    <inertial><mass value="0.15"/><origin xyz="0 -0.006 0.026"/>
      <inertia ixx="3.5e-5" ixy="0" ixz="0" iyy="3.5e-5" iyz="0" izz="7e-6"/></inertial>
    <visual><origin rpy="0 0 3.141592653589793"/>
      <geometry><mesh filename="package://franka_description/meshes/visual/finger.stl"/></geometry></visual>
    <collision><origin rpy="0 0 3.141592653589793"/>
      <geometry><mesh filename="package://franka_description/meshes/collision/finger.stl"/></geometry></collision>
  </link>
  <link name="panda_hand_tcp"/>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/><child link="panda_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/><child link="panda_rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
    <mimic joint="panda_finger_joint1"/>
  </joint>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <parent link="panda_hand"/><child link="panda_hand_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
</robot>
"#;

/// The hand's package in a folder of its own: `franka_description/{urdf,meshes/...}`.
pub(super) fn write_hand(tag: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("bevy-nerfgrasp-{tag}-{}", std::process::id()));
    let package = root.join("franka_description");
    for sub in ["urdf", "meshes/visual", "meshes/collision"] {
        std::fs::create_dir_all(package.join(sub)).unwrap();
    }
    let hand = part(Vec3::new(0.03, 0.1, 0.03), Vec3::new(0.0, 0.0, 0.03));
    // The left finger's pad faces −y, its inner face on the centre line when closed.
    let finger = part(Vec3::new(0.01, 0.006, 0.026), Vec3::new(0.0, 0.006, 0.026));
    for kind in ["visual", "collision"] {
        for (part, mesh) in [("hand", &hand), ("finger", &finger)] {
            let path = package.join(format!("meshes/{kind}/{part}.stl"));
            std::fs::write(path, nerfgrasp::mesh::stl::to_ascii(mesh, part)).unwrap();
        }
    }
    let urdf = package.join("urdf/hand.urdf");
    std::fs::write(&urdf, HAND_URDF).unwrap();
    urdf
}

/// The hand's parts by their Franka names.
pub(super) fn franka_spec() -> GripperSpec {
    GripperSpec {
        palm_link: "panda_hand".into(),
        finger_joints: ["panda_finger_joint1".into(), "panda_finger_joint2".into()],
        tcp_link: "panda_hand_tcp".into(),
    }
}

#[test]
fn a_franka_style_hand_with_package_meshes_is_the_plugins_gripper_and_picks_and_places_a_cube() {
    let spec = franka_spec();
    let mut app = app_with(
        NerfgraspAssets::default()
            .with_model_folder(&model_dir("franka-model"))
            .with_gripper_file(&write_hand("franka-hand"), spec),
    );
    let cube = spawn_cube(&mut app, "cube", Vec3::new(0.0, 0.025, 0.0));
    app.update();
    pick_and_place_cube(&mut app, cube, Vec3::new(0.0, 0.0, 0.03), None);
    let mut links: Vec<String> = Vec::new();
    pump(&mut app, |app| {
        let world = app.world_mut();
        for link in world.query::<&physics::GripperLink>().iter(world) {
            if !links.contains(&link.name) {
                links.push(link.name.clone());
            }
        }
        !seen::<GraspExecuted>(app).is_empty() || !seen::<NerfgraspError>(app).is_empty()
    });
    assert!(
        seen::<NerfgraspError>(&app).is_empty(),
        "{:?}",
        seen::<NerfgraspError>(&app)
    );
    links.sort();
    assert_eq!(
        links,
        [
            "panda_hand",
            "panda_hand_tcp",
            "panda_leftfinger",
            "panda_rightfinger"
        ]
    );
    let placed = seen::<GraspExecuted>(&app)[0].placed.clone().unwrap();
    assert!(placed.held && placed.placed, "{:?}", placed.distance);
    app.update();
    let at = app.world().get::<Transform>(cube).unwrap().translation;
    assert!(
        (at - PLACE_AT).xz().length() < 0.03 && at.y < 0.04,
        "cube at {at}, asked for {PLACE_AT}"
    );
}
