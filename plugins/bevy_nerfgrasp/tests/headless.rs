//! Headless ECS tests: neural objects spawned as entities, rendered, fitted, grasped and the
//! grasps executed, all through messages, with `MinimalPlugins` and no window or GPU.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use bevy::prelude::*;
use bevy_nerfgrasp::*;
use glam::Mat3;
use nerfgrasp::camera::Camera;
use nerfgrasp::field::FieldConfig;
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::grasp::Grasp;
use nerfgrasp::pose::Pose;
use nerfgrasp::render::{RenderOptions, render_image};
use nerfgrasp::scene::{NeuralObject as CoreObject, Scene, Volume};
use nerfgrasp::train::data::TargetImage;
use nerfgrasp::train::model::{Model, ModelRecord};

/// A freshly initialised model in a temporary folder (decoders with structure, untrained).
fn model_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bevy-nerfgrasp-{tag}-{}", std::process::id()));
    let model = Model::fresh(FieldConfig::default(), 3).unwrap();
    model
        .save(&dir, &ModelRecord::untrained(3, "test"))
        .unwrap();
    dir
}

/// Everything written of message `M`, kept for the test to read.
#[derive(Resource)]
struct Seen<M>(Vec<M>);

fn collect<M: Message + Clone>(mut reader: MessageReader<M>, mut seen: ResMut<Seen<M>>) {
    seen.0.extend(reader.read().cloned());
}

fn app(model: PathBuf) -> App {
    app_with(NerfgraspAssets::default().with_model_folder(&model))
}

fn app_with(assets: NerfgraspAssets) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        NerfgraspPlugin {
            assets,
            ..default()
        },
    ));
    watch::<LatentsFitted>(&mut app);
    watch::<GraspsProposed>(&mut app);
    watch::<GraspExecuted>(&mut app);
    watch::<NerfgraspError>(&mut app);
    app
}

fn watch<M: Message + Clone>(app: &mut App) {
    app.insert_resource(Seen::<M>(Vec::new()))
        .add_systems(Last, collect::<M>);
}

fn seen<M: Message + Clone>(app: &App) -> Vec<M> {
    app.world().resource::<Seen<M>>().0.clone()
}

/// Update until `done` holds (work runs on other threads meanwhile).
fn pump(app: &mut App, mut done: impl FnMut(&mut App) -> bool) {
    for _ in 0..20_000 {
        app.update();
        if done(app) {
            return;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!("the plugin never finished");
}

fn idle(app: &mut App) -> bool {
    bevy_nerfgrasp::is_idle(app.world())
}

const SIZE: u32 = 24;

fn spawn_scene(app: &mut App, latent: Vec<f32>) -> (Entity, Entity) {
    let object = app
        .world_mut()
        .spawn((
            NeuralObject {
                name: "shoe".into(),
            },
            Transform::from_xyz(0.0, 0.06, 0.0),
            Latent(latent),
        ))
        .id();
    let camera = app
        .world_mut()
        .spawn((
            NeuralCamera::square(SIZE).unwrap(),
            Transform::from_xyz(0.0, 0.25, 0.8).looking_at(Vec3::new(0.0, 0.06, 0.0), Vec3::Y),
        ))
        .id();
    (object, camera)
}

/// The same scene built directly in the core's Z-up frame.
fn core_render(dir: &std::path::Path, latent: Vec<f32>, x: f32) -> Vec<[f32; 3]> {
    let model = Model::load(dir, None).unwrap();
    let scene = Scene::new(
        [1.0; 3],
        vec![
            CoreObject::new(
                "shoe",
                Pose::from_translation(Vec3::new(x, 0.0, 0.06)).unwrap(),
                Volume::Cuboid {
                    half_extents: Vec3::new(0.15, 0.06, 0.06),
                },
                latent,
            )
            .unwrap(),
        ],
    )
    .unwrap();
    let camera = Camera::look_at(
        NeuralCamera::square(SIZE).unwrap().intrinsics,
        Vec3::new(0.0, -0.8, 0.25),
        Vec3::new(0.0, 0.0, 0.06),
        Vec3::Z,
    )
    .unwrap();
    let decoder = CpuDecoder::new(&model.params);
    let field = decoder.for_scene(&scene).unwrap();
    render_image(&scene, &field, &camera, &RenderOptions::default(), &|_| {}).rgb
}

fn frame(app: &mut App, camera: Entity) -> Option<Vec<[f32; 3]>> {
    app.world()
        .get::<NeuralFrame>(camera)
        .map(|f| f.0.rgb.clone())
}

fn max_difference(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c] - q[c]).abs()))
        .fold(0.0, f32::max)
}

fn latent(seed: u32) -> Vec<f32> {
    (0..64)
        .map(|i| ((i as f32 * 0.37 + seed as f32).sin()) * 0.8)
        .collect()
}

#[test]
fn a_camera_renders_what_the_core_renders_and_follows_a_moved_object() {
    let dir = model_dir("render");
    let mut app = app(dir.clone());
    let (object, camera) = spawn_scene(&mut app, latent(1));
    pump(&mut app, |app| frame(app, camera).is_some());
    let first = frame(&mut app, camera).unwrap();
    let core = core_render(&dir, latent(1), 0.0);
    assert!(
        max_difference(&first, &core) < 1e-3,
        "Y-up and Z-up views differ"
    );

    // Move the object 5 cm along Bevy's X (the core's X): the next render follows it.
    app.world_mut()
        .get_mut::<Transform>(object)
        .unwrap()
        .translation
        .x = 0.05;
    pump(&mut app, |app| {
        idle(app) && frame(app, camera).is_some_and(|f| max_difference(&f, &first) > 1e-3)
    });
    let moved = frame(&mut app, camera).unwrap();
    assert!(max_difference(&moved, &core_render(&dir, latent(1), 0.05)) < 1e-3);
    assert!(seen::<NerfgraspError>(&app).is_empty());
}

#[test]
fn fitting_from_a_camera_image_recovers_the_latent_that_made_it() {
    let dir = model_dir("fit");
    let mut app = app(dir.clone());
    let (object, camera) = spawn_scene(&mut app, Vec::new());
    let target = core_render(&dir, latent(2), 0.0);
    let image = TargetImage {
        width: SIZE,
        height: SIZE,
        rgba: target
            .iter()
            .map(|p| {
                let [r, g, b] = p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8);
                [r, g, b, 255]
            })
            .collect(),
    };
    app.world_mut().write_message(FitLatents {
        objects: vec![object],
        images: vec![CameraImage {
            camera,
            image,
            mask: None,
        }],
        epochs: 40,
        lr: None,
    });
    pump(&mut app, |app| !seen::<LatentsFitted>(app).is_empty());
    let fitted = app.world().get::<Latent>(object).unwrap().0.clone();
    assert_eq!(fitted.len(), 64);
    let before = max_difference(&core_render(&dir, vec![0.0; 64], 0.0), &target);
    let after = max_difference(&core_render(&dir, fitted, 0.0), &target);
    assert!(
        after < before,
        "fitting made the view worse: {before} → {after}"
    );
    assert!(seen::<LatentsFitted>(&app)[0].psnr.is_finite());
}

#[test]
fn proposals_are_ranked_follow_the_object_and_are_deterministic() {
    let dir = model_dir("propose");
    let mut app = app(dir);
    let (object, _) = spawn_scene(&mut app, latent(3));
    let request = ProposeGrasps {
        top_k: 4,
        filter: false,
        ..ProposeGrasps::default()
    };
    app.world_mut().write_message(request.clone());
    pump(&mut app, |app| seen::<GraspsProposed>(app).len() == 1);
    let first = app.world().get::<GraspProposals>(object).unwrap().0.clone();
    assert_eq!(first.len(), 4);
    assert!(first.windows(2).all(|w| w[0].score >= w[1].score));

    app.world_mut()
        .get_mut::<Transform>(object)
        .unwrap()
        .translation
        .x += 0.5;
    app.world_mut().write_message(request);
    pump(&mut app, |app| seen::<GraspsProposed>(app).len() == 2);
    let moved = app.world().get::<GraspProposals>(object).unwrap().0.clone();
    for (a, b) in first.iter().zip(&moved) {
        let shift = b.transform.translation - a.transform.translation;
        assert!(shift.abs_diff_eq(Vec3::new(0.5, 0.0, 0.0), 1e-4), "{shift}");
        assert_eq!(a.score, b.score);
    }
}

/// A top-down grasp (core frame) at `centre`: closing along X, approaching down −Z.
fn top_down(centre: Vec3) -> Grasp {
    Grasp {
        position: centre,
        rotation: Mat3::from_cols(Vec3::X, -Vec3::Y, -Vec3::Z),
        width: 0.08,
        score: 0.0,
    }
}

#[test]
fn executing_a_grasp_on_a_box_holds_it_and_one_beside_it_does_not() {
    let dir = model_dir("execute");
    let mut app = app(dir);
    let mesh = Arc::new(nerfgrasp::mesh::cuboid(Vec3::splat(0.025)));
    let cube = app
        .world_mut()
        .spawn((
            NeuralObject {
                name: "cube".into(),
            },
            ObjectVolume(Volume::Cuboid {
                half_extents: Vec3::splat(0.03),
            }),
            Transform::from_xyz(0.2, 0.3, -0.1),
            SimulationMesh(mesh),
        ))
        .id();
    app.update();
    // Bevy (0.2, 0.3, −0.1) is the core's (0.2, 0.1, 0.3).
    let centre = Vec3::new(0.2, 0.1, 0.3);
    let beside = centre + Vec3::new(0.0, 0.2, 0.0);
    for (k, (grasp, holds)) in [(top_down(centre), true), (top_down(beside), false)]
        .into_iter()
        .enumerate()
    {
        app.world_mut().write_message(ExecuteGrasp {
            object: cube,
            grasp,
            trials: 0,
            place: None,
        });
        pump(&mut app, |app| seen::<GraspExecuted>(app).len() == k + 1);
        let outcome = &seen::<GraspExecuted>(&app)[k];
        assert_eq!((outcome.object, outcome.held), (cube, holds), "{outcome:?}");
    }
    assert!(seen::<NerfgraspError>(&app).is_empty());
}

/// A 5 cm cube with its true shape, centred at `at` (Bevy's world).
fn spawn_cube(app: &mut App, name: &str, at: Vec3) -> Entity {
    let mesh = Arc::new(nerfgrasp::mesh::cuboid(Vec3::splat(0.025)));
    app.world_mut()
        .spawn((
            NeuralObject { name: name.into() },
            Transform::from_translation(at),
            SimulationMesh(mesh),
        ))
        .id()
}

/// Where the pick-and-place tests put the cube down: Bevy (0.2, 0, −0.1) on the table, the
/// core's (0.2, 0.1, 0).
const PLACE_AT: Vec3 = Vec3::new(0.2, 0.0, -0.1);

/// Ask for `cube` to be picked from above at `at` and put down at [`PLACE_AT`], in `bin`.
fn pick_and_place_cube(app: &mut App, cube: Entity, at: Vec3, bin: Option<BinWalls>) {
    app.world_mut().write_message(ExecuteGrasp {
        object: cube,
        grasp: top_down(at),
        trials: 0,
        place: Some(PlaceTarget { at: PLACE_AT, bin }),
    });
}

/// How many entities pass the filter `F`.
fn count<F: bevy::ecs::query::QueryFilter>(app: &mut App) -> usize {
    let world = app.world_mut();
    world.query_filtered::<(), F>().iter(world).count()
}

#[test]
fn a_box_on_the_table_is_picked_and_placed_and_its_entity_moves_there() {
    let dir = model_dir("place");
    let mut app = app(dir);
    // A 5 cm cube resting on the table (Bevy y = 0) at the origin, and a neighbour.
    let cube = spawn_cube(&mut app, "cube", Vec3::new(0.0, 0.025, 0.0));
    let other = spawn_cube(&mut app, "other", Vec3::new(-0.15, 0.025, 0.0));
    app.update();
    for (k, (at, places)) in [
        (Vec3::new(0.0, 0.0, 0.03), true),
        (Vec3::new(0.0, 0.1, 0.03), false),
    ]
    .into_iter()
    .enumerate()
    {
        pick_and_place_cube(&mut app, cube, at, None);
        pump(&mut app, |app| seen::<GraspExecuted>(app).len() == k + 1);
        app.update();
        let outcome = seen::<GraspExecuted>(&app)[k].clone();
        let placed = outcome.placed.expect("a pick and place was asked for");
        assert_eq!(placed.placed, places, "{:?}", placed.distance);
        let now = app.world().get::<Transform>(cube).unwrap().translation;
        if places {
            assert!(placed.held);
            assert!(
                (now - Vec3::new(0.2, 0.025, -0.1)).length() < 0.05,
                "cube at {now}"
            );
            assert!(!placed.trajectory.is_empty());
        } else {
            // Missed: the cube stays where the first run put it.
            assert!(
                (now - Vec3::new(0.2, 0.025, -0.1)).length() < 0.05,
                "cube at {now}"
            );
        }
    }
    let neighbour = app.world().get::<Transform>(other).unwrap().translation;
    assert!(
        (neighbour - Vec3::new(-0.15, 0.025, 0.0)).length() < 0.01,
        "{neighbour}"
    );
    assert!(seen::<NerfgraspError>(&app).is_empty());
}

/// The plugin reported the load error naming `missing`, then refused `request` with an error
/// of its own; frames keep ticking after.
fn load_error_then_request_error(app: &mut App, missing: &str, request: &str) {
    pump(app, |app| seen::<NerfgraspError>(app).len() >= 2);
    let errors = seen::<NerfgraspError>(app);
    assert!(errors[0].request.starts_with("load "), "{errors:?}");
    assert!(errors[0].error.to_string().contains(missing), "{errors:?}");
    assert_eq!(errors[1].request, request);
    for _ in 0..5 {
        app.update();
    }
}

#[test]
fn a_missing_model_is_an_error_message_and_the_app_runs_on() {
    let mut app = app(PathBuf::from("/nonexistent/model"));
    let (object, _) = spawn_scene(&mut app, Vec::new());
    app.update();
    app.world_mut().write_message(ProposeGrasps::default());
    load_error_then_request_error(&mut app, "/nonexistent/model", "propose grasps");
    assert!(app.world().get::<GraspProposals>(object).is_none());
}

/// A 5 cm cube on the table at the origin, picked from above and put in a bin 22 cm away;
/// returns the outcome, the most gripper links and joints seen at once, and the cube's entity.
fn cube_into_bin(app: &mut App) -> (Placed, usize, usize, Entity) {
    let cube = spawn_cube(app, "cube", Vec3::new(0.0, 0.025, 0.0));
    app.update();
    let bin = BinWalls {
        inner_half: Vec2::splat(0.06),
        height: 0.05,
        thickness: 0.01,
    };
    pick_and_place_cube(app, cube, Vec3::new(0.0, 0.0, 0.03), Some(bin));
    let (mut links, mut joints) = (0, 0);
    for _ in 0..20_000 {
        app.update();
        links = links.max(count::<With<physics::GripperLink>>(app));
        joints = joints.max(count::<(
            With<physics::GripperLink>,
            With<bevy_rapier3d::prelude::ImpulseJoint>,
        )>(app));
        if !seen::<GraspExecuted>(app).is_empty() {
            break;
        }
        if links == 0 {
            // The trial before the run is on the task pool: let it work.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    app.update();
    let outcome = seen::<GraspExecuted>(app).pop().unwrap_or_else(|| {
        panic!(
            "the pick and place did not finish: {:?}",
            seen::<NerfgraspError>(app)
        )
    });
    (
        outcome.placed.expect("a pick and place"),
        links,
        joints,
        cube,
    )
}

#[test]
fn a_pick_and_place_runs_in_bevy_rapier_with_the_urdf_gripper_as_entities() {
    let dir = model_dir("bin");
    let mut app = app(dir.clone());
    let (placed, links, joints, cube) = cube_into_bin(&mut app);
    assert!(
        seen::<NerfgraspError>(&app).is_empty(),
        "{:?}",
        seen::<NerfgraspError>(&app)
    );
    assert!(placed.held && placed.placed, "{placed:?}");
    // Inside the bin's walls, on the table.
    let at = app.world().get::<Transform>(cube).unwrap().translation;
    assert!(
        (at.x - 0.2).abs() < 0.06 && (at.z + 0.1).abs() < 0.06 && at.y < 0.04,
        "cube at {at}"
    );
    // The gripper was spawned from its URDF: a body per link, a joint per URDF joint; it is
    // gone once the run is over, and the bin's four walls stay.
    let gripper = nerfgrasp::grasp::gripper::Gripper::load(
        nerfgrasp::grasp::gripper::project_gripper_path(8),
    )
    .unwrap();
    assert_eq!(links, gripper.robot.links.len());
    assert_eq!(joints, gripper.robot.joints.len());
    assert_eq!(count::<With<physics::GripperLink>>(&mut app), 0);
    assert_eq!(count::<With<physics::BinWall>>(&mut app), 4);
    assert!(idle(&mut app));
    assert_cameras_with_shadows_draw_the_walls(&mut app);
    // Deterministic: a second app does exactly the same.
    let (again, ..) = cube_into_bin(&mut self::app(dir));
    assert_eq!(placed, again);

    // The core's batch run of the same scene (its own rapier world, Z-up) ends alike.
    use nerfgrasp::grasp::pick_place::{Bin, PickPlaceConfig, Place, pick_and_place};
    let mut mesh = nerfgrasp::mesh::cuboid(Vec3::splat(0.025));
    mesh.transform(&coords::object_frame_to_core().unwrap(), Vec3::ONE);
    let parts = nerfgrasp::physics::collider::ConvexParts::decompose(
        &mesh,
        nerfgrasp::physics::collider::Decomposition::Vhacd { resolution: 64 },
    )
    .unwrap();
    let object = nerfgrasp::grasp::trial::GraspObject::new(parts.shape().unwrap());
    let core = pick_and_place(
        &gripper,
        &[(
            object,
            Pose::from_translation(Vec3::new(0.0, 0.0, 0.025)).unwrap(),
        )],
        0,
        &top_down(Vec3::new(0.0, 0.0, 0.03)),
        &Place::Bin(Bin {
            centre: [0.2, 0.1],
            inner_half: [0.06, 0.06],
            wall_height: 0.05,
            wall_thickness: 0.01,
        }),
        0.0,
        &PickPlaceConfig::default(),
    )
    .unwrap();
    assert!(core.placed);
    assert_eq!(core.trajectory.len(), placed.trajectory.len());
    // Alike to within a couple of centimetres. On the way down the pads brush the cube's top
    // edges (a finger is pushed off its open stop) and drag it into the soft table contact,
    // 11 mm deep in the core's world and 2 mm in bevy_rapier's (measured), so the two part
    // from there on: 16 mm apart in the bin since the motions were eased.
    let core_at = coords::from_core_point(core.final_object.translation());
    assert!((core_at - at).length() < 0.025, "core {core_at}, Bevy {at}");
}

/// Two cameras above the bin: the one with shadows draws its walls (the bin's blue, in
/// whatever light), the one without does not.
fn assert_cameras_with_shadows_draw_the_walls(app: &mut App) {
    let view = Transform::from_xyz(0.2, 0.5, 0.2).looking_at(PLACE_AT, Vec3::Y);
    let mut lit = NeuralCamera::square(SIZE).unwrap();
    lit.shadows = Some(CameraShadows::default());
    let plain = NeuralCamera::square(SIZE).unwrap();
    let cameras = [lit, plain].map(|camera| app.world_mut().spawn((camera, view)).id());
    pump(app, |app| cameras.iter().all(|&c| frame(app, c).is_some()));
    let blue = Vec3::from(nerfgrasp::data::truth::BIN_COLOR).normalize();
    let mut wall_pixels = |camera| {
        let rgb = frame(app, camera).unwrap();
        rgb.iter()
            .filter(|p| Vec3::from(**p).normalize().dot(blue) > 0.999)
            .count()
    };
    let with = wall_pixels(cameras[0]);
    let without = wall_pixels(cameras[1]);
    assert!(
        with > 20 && without == 0,
        "{with} wall pixels with shadows, {without} without"
    );
}

#[test]
fn a_missing_gripper_urdf_is_an_error_message_and_the_app_runs_on() {
    let mut app = app_with(
        NerfgraspAssets::default()
            .with_model_folder(&model_dir("no-urdf"))
            .with_gripper_file(Path::new("/nonexistent/gripper.urdf"), default()),
    );
    let cube = spawn_cube(&mut app, "cube", Vec3::new(0.0, 0.025, 0.0));
    app.update();
    pick_and_place_cube(&mut app, cube, Vec3::new(0.0, 0.0, 0.03), None);
    load_error_then_request_error(&mut app, "/nonexistent/gripper.urdf", "execute grasp");
    // Nothing was spawned into physics.
    assert_eq!(count::<With<physics::GripperLink>>(&mut app), 0);
    assert!(seen::<GraspExecuted>(&app).is_empty());
}

#[path = "headless/assets.rs"]
mod assets;
#[path = "headless/gripper.rs"]
mod gripper;
#[path = "headless/host.rs"]
mod host;
#[path = "headless/reflect.rs"]
mod reflect;
