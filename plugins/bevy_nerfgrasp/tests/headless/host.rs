//! The plugin in an app that already simulates something with bevy_rapier: its own
//! `RapierPhysicsPlugin`, its own timestep and its own bodies.

use bevy_nerfgrasp::physics::{GraspContext, TrialPhysics, spawn_workload};
use bevy_rapier3d::prelude::{
    Collider, DefaultRapierContext, NoUserData, RapierPhysicsPlugin, RigidBody, TimestepMode,
    Velocity,
};
use nerfgrasp::bench::PlaceWorkload;

use super::*;

/// The host's own step: 60 Hz in two substeps, not the plugin's 240 Hz.
const HOST_STEP: TimestepMode = TimestepMode::Fixed {
    dt: 1.0 / 60.0,
    substeps: 2,
};

/// A host app: bevy_rapier with its default context at the host's timestep, and the plugin
/// added after it when `plugin` says so.
fn host_app(plugin: Option<(PathBuf, PhysicsWorld)>) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        RapierPhysicsPlugin::<NoUserData>::default(),
    ))
    .insert_resource(HOST_STEP);
    if let Some((model, physics)) = plugin {
        app.add_plugins(NerfgraspPlugin {
            assets: NerfgraspAssets::default().with_model_folder(&model),
            physics,
        });
        watch::<GraspExecuted>(&mut app);
        watch::<NerfgraspError>(&mut app);
    }
    app
}

/// The host's bodies: a floor, a ball dropped on it, a box sliding along it, and a box standing
/// where the plugin's shoe stands (in one shared world they would push each other apart).
fn spawn_host_bodies(app: &mut App) -> Vec<Entity> {
    let world = app.world_mut();
    world.spawn((
        Collider::cuboid(2.0, 0.1, 2.0),
        Transform::from_xyz(0.0, -0.1, 0.0),
    ));
    vec![
        world
            .spawn((
                RigidBody::Dynamic,
                Collider::ball(0.05),
                Transform::from_xyz(0.6, 0.5, 0.0),
            ))
            .id(),
        world
            .spawn((
                RigidBody::Dynamic,
                Collider::cuboid(0.05, 0.05, 0.05),
                Velocity::linear(Vec3::new(0.0, 0.0, 1.5)),
                Transform::from_xyz(-0.6, 0.05, -0.5),
            ))
            .id(),
        world
            .spawn((
                RigidBody::Dynamic,
                Collider::cuboid(0.04, 0.04, 0.04),
                Transform::from_xyz(0.0, 0.04, 0.0),
            ))
            .id(),
    ]
}

fn poses(app: &App, bodies: &[Entity]) -> Vec<Transform> {
    bodies
        .iter()
        .map(|&b| *app.world().get::<Transform>(b).unwrap())
        .collect()
}

#[test]
fn an_app_with_its_own_rapier_picks_and_places_a_shoe_and_its_bodies_step_as_without_the_plugin() {
    let workload = PlaceWorkload::new().unwrap();
    let mut app = host_app(Some((model_dir("host"), PhysicsWorld::Own)));
    let host_bodies = spawn_host_bodies(&mut app);
    let request = spawn_workload(&mut app, &workload).unwrap();
    let shoe = request.object;
    app.update();
    app.world_mut().write_message(request);
    let mut with_plugin = vec![poses(&app, &host_bodies)];
    pump(&mut app, |app| {
        with_plugin.push(poses(app, &host_bodies));
        !seen::<GraspExecuted>(app).is_empty() || !seen::<NerfgraspError>(app).is_empty()
    });
    assert!(
        seen::<NerfgraspError>(&app).is_empty(),
        "{:?}",
        seen::<NerfgraspError>(&app)
    );
    let done = seen::<GraspExecuted>(&app);
    let placed = done[0].placed.as_ref().expect("a pick and place ran");
    assert!(placed.held && placed.placed, "{:?}", placed.distance);
    // The shoe stands at the workload's spot (core (x, y) is Bevy (x, −y)).
    let nerfgrasp::grasp::pick_place::Place::Spot([x, y]) = workload.place else {
        unreachable!("the workload places on a spot")
    };
    let at = app.world().get::<Transform>(shoe).unwrap().translation;
    assert!(
        Vec2::new(at.x - x, at.z + y).length() < 0.05,
        "shoe at {at}, spot ({x}, {y})"
    );

    // The host's world is the host's: one default context, the plugin's apart from it, and
    // the host's timestep as it set it.
    let world = app.world_mut();
    let defaults: Vec<Entity> = world
        .query_filtered::<Entity, With<DefaultRapierContext>>()
        .iter(world)
        .collect();
    let ours: Vec<Entity> = world
        .query_filtered::<Entity, With<GraspContext>>()
        .iter(world)
        .collect();
    assert_eq!((defaults.len(), ours.len()), (1, 1));
    assert_ne!(defaults[0], ours[0]);
    assert_eq!(*app.world().resource::<TimestepMode>(), HOST_STEP);

    // And its bodies moved exactly, bit for bit, as in the same app without the plugin.
    let mut alone = host_app(None);
    let bodies = spawn_host_bodies(&mut alone);
    alone.update();
    let mut without_plugin = vec![poses(&alone, &bodies)];
    for _ in 1..with_plugin.len() {
        alone.update();
        without_plugin.push(poses(&alone, &bodies));
    }
    assert!(
        with_plugin.len() > 200,
        "{} frames: a pick and place was expected to take longer",
        with_plugin.len()
    );
    for (frame, (a, b)) in with_plugin.iter().zip(&without_plugin).enumerate() {
        assert_eq!(a, b, "frame {frame}");
    }
    // The host's bodies did move: the ball fell, the box slid.
    let (first, last) = (&with_plugin[0], with_plugin.last().unwrap());
    assert!(last[0].translation.y < first[0].translation.y - 0.3);
    assert!(last[1].translation.z > first[1].translation.z + 0.1);
}

#[test]
fn a_host_world_stepped_as_the_trials_need_runs_the_pick_and_place_with_its_own_bodies() {
    let trial = TrialPhysics::new();
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        RapierPhysicsPlugin::<NoUserData>::default()
            .with_custom_initialization(trial.initialization()),
    ))
    .insert_resource(trial.timestep())
    .add_plugins(NerfgraspPlugin {
        assets: NerfgraspAssets::default().with_model_folder(&model_dir("host-shared")),
        physics: PhysicsWorld::Host,
    });
    watch::<GraspExecuted>(&mut app);
    watch::<NerfgraspError>(&mut app);
    let cube = spawn_cube(&mut app, "cube", Vec3::new(0.0, 0.025, 0.0));
    app.update();
    pick_and_place_cube(&mut app, cube, Vec3::new(0.0, 0.0, 0.03), None);
    pump(&mut app, |app| {
        !seen::<GraspExecuted>(app).is_empty() || !seen::<NerfgraspError>(app).is_empty()
    });
    assert!(
        seen::<NerfgraspError>(&app).is_empty(),
        "{:?}",
        seen::<NerfgraspError>(&app)
    );
    let placed = seen::<GraspExecuted>(&app)[0].placed.clone().unwrap();
    assert!(placed.held && placed.placed, "{:?}", placed.distance);
    // The cube is a body of the host's world: a small box the host drops on it comes to rest
    // on its top, 5 cm up, not on the table (a ball would roll off a cube left a little
    // tilted).
    let world = app.world_mut();
    let default = world
        .query_filtered::<Entity, With<DefaultRapierContext>>()
        .single(world)
        .unwrap();
    let link = world.get::<bevy_rapier3d::prelude::RapierContextEntityLink>(cube);
    assert_eq!(link.map(|l| l.0), Some(default));
    let at = world.get::<Transform>(cube).unwrap().translation;
    let dropped = world
        .spawn((
            RigidBody::Dynamic,
            Collider::cuboid(0.01, 0.01, 0.01),
            Transform::from_translation(at + Vec3::Y * 0.1),
        ))
        .id();
    for _ in 0..480 {
        app.update();
    }
    let rest = app.world().get::<Transform>(dropped).unwrap().translation;
    assert!(
        (rest.y - (at.y + 0.025 + 0.01)).abs() < 0.006 && (rest - at).xz().length() < 0.025,
        "box at {rest}, cube at {at}"
    );
}

#[test]
fn the_host_world_stepped_otherwise_than_a_pick_and_place_needs_is_an_error_that_says_how() {
    let mut app = host_app(Some((model_dir("host-mismatch"), PhysicsWorld::Host)));
    let cube = spawn_cube(&mut app, "cube", Vec3::new(0.0, 0.025, 0.0));
    app.update();
    pick_and_place_cube(&mut app, cube, Vec3::new(0.0, 0.0, 0.03), None);
    pump(&mut app, |app| !seen::<NerfgraspError>(app).is_empty());
    let error = &seen::<NerfgraspError>(&app)[0];
    assert_eq!(error.request, "execute grasp");
    for needed in ["TimestepMode::Fixed", "dt: 0.004166", "PhysicsWorld::Own"] {
        assert!(
            error.error.to_string().contains(needed),
            "{}",
            error.error.to_string()
        );
    }
    assert!(seen::<GraspExecuted>(&app).is_empty());
    // The host's context is marked as the plugin's, and no second one was made.
    let world = app.world_mut();
    let contexts = world
        .query_filtered::<(), (With<DefaultRapierContext>, With<GraspContext>)>()
        .iter(world)
        .count();
    assert_eq!(contexts, 1);
}
