//! The recording is written, reads back as rerun data, and holds the expected entity paths.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bevy::prelude::*;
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
            paths: ModelPaths {
                model: model_dir(&dir),
                ..ModelPaths::default()
            },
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
            && app.world().resource::<InFlight>().is_idle()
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
            paths: ModelPaths {
                model: model_dir(&dir),
                ..ModelPaths::default()
            },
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
        errors[0].message.contains("blocked"),
        "{}",
        errors[0].message
    );
    let _ = std::fs::remove_dir_all(&dir);
}
