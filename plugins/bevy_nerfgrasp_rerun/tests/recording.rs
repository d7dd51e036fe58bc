//! The recording is written, reads back as rerun data, and holds the expected entity paths.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bevy::prelude::*;
use bevy_nerfgrasp::coords;
use bevy_nerfgrasp::*;
use bevy_nerfgrasp_rerun::{Recording, RerunRecordingPlugin};
use nerfgrasp::field::FieldConfig;
use nerfgrasp::train::model::{Model, ModelRecord};
use rerun::log::{Chunk, LogMsg};

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nerfgrasp-rerun-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A freshly initialised model (untrained decoders with structure).
fn model_dir(dir: &Path) -> PathBuf {
    let path = dir.join("model");
    Model::fresh(FieldConfig::default(), 3)
        .unwrap()
        .save(&path, &ModelRecord::untrained(3, "test"))
        .unwrap();
    path
}

/// Entity paths of every data chunk in an `.rrd` file.
fn entity_paths(rrd: &Path) -> BTreeSet<String> {
    let file = std::io::BufReader::new(std::fs::File::open(rrd).unwrap());
    let mut paths = BTreeSet::new();
    for message in re_log_encoding::Decoder::<LogMsg>::decode_eager(file).unwrap() {
        if let LogMsg::ArrowMsg(_, arrow) = message.unwrap() {
            paths.insert(
                Chunk::from_arrow_msg(&arrow)
                    .unwrap()
                    .entity_path()
                    .to_string(),
            );
        }
    }
    paths
}

#[derive(Resource, Default)]
struct Seen {
    proposed: usize,
    executed: usize,
}

fn count(
    mut proposed: MessageReader<GraspsProposed>,
    mut executed: MessageReader<GraspExecuted>,
    mut seen: ResMut<Seen>,
) {
    seen.proposed += proposed.read().count();
    seen.executed += executed.read().count();
}

#[test]
fn a_recording_holds_objects_cameras_renders_and_grasps() {
    let dir = scratch("paths");
    let rrd = dir.join("run.rrd");
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        NerfgraspPlugin {
            assets: NerfgraspAssets::default().with_model_folder(&model_dir(&dir)),
            ..default()
        },
        RerunRecordingPlugin::to_file(&rrd),
    ))
    .init_resource::<Seen>()
    .add_systems(Last, count);
    // A 5 cm cube on the table, with its true shape for the pick and place.
    let cube = app
        .world_mut()
        .spawn((
            NeuralObject {
                name: "left shoe".into(),
            },
            Transform::from_xyz(0.0, 0.025, 0.0),
            SimulationMesh(std::sync::Arc::new(nerfgrasp::mesh::cuboid(Vec3::splat(
                0.025,
            )))),
        ))
        .id();
    let mut camera = NeuralCamera::square(16).unwrap();
    camera.samples_per_ray = 8;
    app.world_mut().spawn((
        camera,
        Name::new("front"),
        Transform::from_xyz(0.0, 0.3, 0.8).looking_at(Vec3::new(0.0, 0.06, 0.0), Vec3::Y),
    ));
    app.world_mut().write_message(ProposeGrasps {
        top_k: 3,
        filter: false,
        resolution: 6,
        ..ProposeGrasps::default()
    });
    // From above, closing along X (core frame), then carried 20 cm along the table.
    app.world_mut().write_message(ExecuteGrasp {
        object: cube,
        grasp: nerfgrasp::grasp::Grasp {
            position: Vec3::new(0.0, 0.0, 0.03),
            rotation: glam::Mat3::from_cols(Vec3::X, -Vec3::Y, -Vec3::Z),
            width: 0.05,
            score: 0.0,
        },
        trials: 0,
        place: Some(PlaceTarget {
            at: Vec3::new(0.2, 0.0, 0.0),
            bin: Some(bevy_nerfgrasp::BinWalls {
                inner_half: Vec2::splat(0.06),
                height: 0.05,
                thickness: 0.01,
            }),
        }),
    });
    let mut ticks = 0;
    while ticks < 20_000
        && !(app.world().resource::<Seen>().proposed == 1
            && app.world().resource::<Seen>().executed == 1
            && bevy_nerfgrasp::is_idle(app.world())
            && app
                .world_mut()
                .query::<&NeuralFrame>()
                .iter(app.world())
                .count()
                == 1)
    {
        app.update();
        std::thread::sleep(Duration::from_millis(2));
        ticks += 1;
    }
    app.update();
    app.world().resource::<Recording>().flush().unwrap();
    assert!(std::fs::metadata(&rrd).unwrap().len() > 0);
    let paths = entity_paths(&rrd);
    for expected in [
        "/world/objects/left_shoe",
        "/world/objects/left_shoe/box",
        "/world/cameras/front",
        "/world/cameras/front/render",
        "/world/cameras/front/depth",
        "/world/grasps",
        "/world/grasps/approach",
        "/world/gripper",
        "/world/gripper/tool",
        "/world/gripper/path",
        "/world/objects/left_shoe/path",
        "/world/gripper/links/left_finger",
        "/world/gripper/links/hand",
        "/world/bin/wall_0/box",
        "/world/bin/wall_3",
        "/log/grasp",
        // Plotted outcomes, and the gripper cleared when the run took it away.
        "/metrics/grasp_held",
        "/metrics/placed",
        "/world/gripper/links",
    ] {
        assert!(
            paths.contains(expected),
            "{expected} missing from {paths:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unwritable_recording_is_an_error_message_and_the_app_runs_on() {
    let dir = scratch("unwritable");
    // A file where the recording's folder should be.
    std::fs::write(dir.join("blocked"), b"").unwrap();
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        NerfgraspPlugin {
            assets: NerfgraspAssets::default().with_model_folder(&model_dir(&dir)),
            ..default()
        },
        RerunRecordingPlugin::to_file(dir.join("blocked/run.rrd")),
    ));
    #[derive(Resource, Default)]
    struct Errors(Vec<NerfgraspError>);
    app.init_resource::<Errors>().add_systems(
        Last,
        |mut reader: MessageReader<NerfgraspError>, mut seen: ResMut<Errors>| {
            seen.0.extend(reader.read().cloned());
        },
    );
    for _ in 0..3 {
        app.update();
    }
    let errors = &app.world().resource::<Errors>().0;
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!(errors[0].request, "open rerun recording");
    assert!(
        errors[0].error.to_string().contains("blocked"),
        "{}",
        errors[0].error.to_string()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The last batch of a component logged at `entity`, deserialised.
fn last_batch<C: rerun::Component>(
    rrd: &Path,
    entity: &str,
    descriptor: rerun::ComponentDescriptor,
) -> Vec<C> {
    let file = std::io::BufReader::new(std::fs::File::open(rrd).unwrap());
    let mut last = None;
    for message in re_log_encoding::Decoder::<LogMsg>::decode_eager(file).unwrap() {
        let LogMsg::ArrowMsg(_, arrow) = message.unwrap() else {
            continue;
        };
        let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
        if chunk.entity_path().to_string() != entity {
            continue;
        }
        for row in 0..chunk.num_rows() {
            if let Some(Ok(batch)) = chunk.component_batch::<C>(descriptor.component, row) {
                last = Some(batch);
            }
        }
    }
    last.unwrap_or_else(|| panic!("no {descriptor} at {entity}"))
}

/// A depth image read back from the recording and unprojected as rerun unprojects it (pixel
/// centres at +0.5, the logged pinhole with its principal point, the camera's logged pose)
/// lands on the scene's surface: here a model whose density is a constant, so that the
/// object's volume box is its surface. Depth along the ray, as the core renders it, would put
/// the pixels away from the axis centimetres behind the box.
#[test]
fn a_recorded_depth_image_unprojects_onto_the_scene() {
    let dir = scratch("depth");
    let rrd = dir.join("run.rrd");
    let model = dir.join("model");
    let mut fields = Model::fresh(FieldConfig::default(), 3).unwrap();
    fields.params.density.weight.fill(0.0);
    fields.params.density.bias.fill(2000.0);
    fields
        .save(&model, &ModelRecord::untrained(3, "test"))
        .unwrap();
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        NerfgraspPlugin {
            assets: NerfgraspAssets::default().with_model_folder(&model),
            ..default()
        },
        RerunRecordingPlugin::to_file(&rrd),
    ));
    let object = app
        .world_mut()
        .spawn((
            NeuralObject { name: "box".into() },
            Transform::from_xyz(0.02, 0.06, -0.01).with_rotation(Quat::from_rotation_y(0.3)),
        ))
        .id();
    let mut camera = NeuralCamera::square(32).unwrap();
    // Off centre, so that a dropped principal point would show.
    camera.intrinsics.cx = 14.0;
    camera.intrinsics.cy = 17.5;
    app.world_mut().spawn((
        camera,
        Name::new("above"),
        Transform::from_xyz(0.05, 0.36, 0.24).looking_at(Vec3::new(0.0, 0.06, 0.0), Vec3::Y),
    ));
    for _ in 0..20_000 {
        app.update();
        let world = app.world_mut();
        if world.query::<&NeuralFrame>().iter(world).count() == 1 {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    app.update();
    app.world().resource::<Recording>().flush().unwrap();

    // The scene: the object's box in the core's world.
    let world = app.world_mut();
    let (global, volume) = world
        .query::<(&GlobalTransform, &ObjectVolume)>()
        .get(world, object)
        .unwrap();
    let pose = coords::object_pose(global).unwrap();
    let half = coords::object_volume(&volume.0).bounding_half_extents();

    // The recording: depth, pinhole and camera pose.
    let path = "/world/cameras/above";
    let buffer: Vec<rerun::components::ImageBuffer> = last_batch(
        &rrd,
        &format!("{path}/depth"),
        rerun::DepthImage::descriptor_buffer(),
    );
    let bytes: &[u8] = &buffer[0].0.0;
    let depth: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let projection: Vec<rerun::components::PinholeProjection> =
        last_batch(&rrd, path, rerun::Pinhole::descriptor_image_from_camera());
    let m = projection[0].0.0; // column-major 3 × 3
    let (fx, fy, cx, cy) = (m[0], m[4], m[6], m[7]);
    assert_eq!((cx, cy), (14.0, 17.5), "the principal point is recorded");
    let translation: Vec<rerun::components::Translation3D> =
        last_batch(&rrd, path, rerun::Transform3D::descriptor_translation());
    let rotation: Vec<rerun::components::RotationQuat> =
        last_batch(&rrd, path, rerun::Transform3D::descriptor_quaternion());
    let eye = Vec3::from_array(translation[0].0.0);
    let q = rotation[0].0.0;
    let turn = Quat::from_xyzw(q[0], q[1], q[2], q[3]);

    assert_eq!(depth.len(), 32 * 32);
    let (mut checked, mut off_axis, mut worst) = (0, 0, 0.0f32);
    for (i, &z) in depth.iter().enumerate() {
        if z <= 0.0 {
            continue;
        }
        let (u, v) = ((i % 32) as f32 + 0.5, (i / 32) as f32 + 0.5);
        // rerun's image plane is right-down-forward; the camera was logged right-up-back.
        let rdf = Vec3::new((u - cx) / fx * z, (v - cy) / fy * z, z);
        let at = eye + turn * Vec3::new(rdf.x, -rdf.y, -rdf.z);
        // Distance from the box's surface (outside positive, inside negative).
        let local = pose.inverse().transform_point(at).abs() - half;
        let outside = local.max(Vec3::ZERO).length();
        let surface = if outside > 0.0 {
            outside
        } else {
            -local.max_element()
        };
        worst = worst.max(surface);
        checked += 1;
        if Vec2::new((u - cx) / fx, (v - cy) / fy).length() > 0.2 {
            off_axis += 1;
        }
    }
    assert!(checked > 500, "{checked} pixels see the box");
    assert!(off_axis > 100, "{off_axis} pixels 11° or more off the axis");
    // Within the raymarcher's sample spacing (64 samples through a box of 10–30 cm).
    assert!(
        worst < 0.006,
        "a depth point {worst} m from the box's surface"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
