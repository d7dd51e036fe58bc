//! The plugin in an app that already simulates something with bevy_rapier: the host's own
//! `RapierPhysicsPlugin`, at its own 60 Hz timestep, with a ball bouncing on its floor. The
//! plugin adds no second physics plugin; its pick and place of a shoe runs in a rapier context
//! of its own at the grasp trials' 240 Hz (`PhysicsWorld::Own`, the default), and the host's
//! ball bounces exactly as it would without it.
//!
//! `cargo run --release -p bevy_nerfgrasp --example host_rapier`

use bevy::prelude::*;
use bevy_nerfgrasp::physics::spawn_workload;
use bevy_nerfgrasp::{GraspExecuted, NerfgraspError, NerfgraspPlugin, PhysicsWorld};
use bevy_rapier3d::prelude::*;
use nerfgrasp::bench::PlaceWorkload;

/// The host's ball.
#[derive(Component)]
struct Ball;

fn main() -> AppExit {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        RapierPhysicsPlugin::<NoUserData>::default(),
    ))
    .insert_resource(TimestepMode::Fixed {
        dt: 1.0 / 60.0,
        substeps: 1,
    })
    // After the host's physics plugin, so that it sees it and adds none.
    .add_plugins(NerfgraspPlugin {
        physics: PhysicsWorld::Own,
        ..default()
    })
    .add_systems(Update, (watch_the_ball, finish));
    app.world_mut().spawn((
        Collider::cuboid(2.0, 0.1, 2.0),
        Transform::from_xyz(0.0, -0.1, 0.0),
    ));
    app.world_mut().spawn((
        Ball,
        RigidBody::Dynamic,
        Collider::ball(0.05),
        Restitution::coefficient(0.8),
        Transform::from_xyz(0.6, 0.5, 0.0),
    ));
    // A generated shoe standing on the table (beside another), and a grasp that holds it.
    let request = PlaceWorkload::new()
        .map_err(|e| e.to_string())
        .and_then(|workload| spawn_workload(&mut app, &workload));
    match request {
        Ok(request) => {
            app.world_mut().write_message(request);
        }
        Err(e) => {
            eprintln!("{e}");
            return AppExit::error();
        }
    }
    app.run()
}

fn watch_the_ball(ball: Query<&Transform, With<Ball>>, mut frame: Local<u32>) {
    *frame += 1;
    if (*frame).is_multiple_of(120)
        && let Ok(at) = ball.single()
    {
        println!(
            "frame {}: the host's ball is {:.3} m up",
            *frame, at.translation.y
        );
    }
}

fn finish(
    mut executed: MessageReader<GraspExecuted>,
    mut errors: MessageReader<NerfgraspError>,
    mut exit: MessageWriter<AppExit>,
) {
    for e in errors.read() {
        eprintln!("{e}");
        exit.write(AppExit::error());
    }
    for e in executed.read() {
        let placed = e.placed.as_ref().is_some_and(|p| p.placed);
        println!("the shoe was carried: {}, placed: {placed}", e.held);
        exit.write(AppExit::Success);
    }
}
