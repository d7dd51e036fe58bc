//! `bench place`, in the ECS: the core's [`PlaceWorkload`] as entities in a headless app,
//! stepped by Bevy's schedule through bevy_rapier3d, one physics step per frame.

use std::time::Instant;

use bevy::prelude::*;
use bevy_nerfgrasp::physics::{PickPlaceRun, spawn_workload};
use bevy_nerfgrasp::{GraspExecuted, NerfgraspAssets, NerfgraspError, NerfgraspPlugin};
use nerfgrasp::bench::PlaceWorkload;
use serde::Serialize;

/// Figures of the ECS half of `bench place`.
#[derive(Clone, Debug, Serialize)]
pub struct EcsPlaceBench {
    /// `single_threaded` or `multi_threaded` schedules.
    pub executor: &'static str,
    /// Frames the run took, each one physics step.
    pub frames: usize,
    /// Simulated seconds: the frames times the trial time step.
    pub simulated_s: f64,
    /// Wall seconds of those frames (`App::update`, every system included).
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// Whether the gripper still held the shoe at the end of the carry.
    pub carried: bool,
    /// Whether the shoe came to rest at the place.
    pub placed: bool,
}

/// Run the workload's pick and place in a headless app, its schedules on one thread or on
/// Bevy's multi-threaded executor.
pub fn place(
    workload: &PlaceWorkload,
    assets: NerfgraspAssets,
    single_threaded: bool,
) -> Result<EcsPlaceBench, String> {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        NerfgraspPlugin {
            assets,
            ..default()
        },
    ));
    if single_threaded {
        bevy_nerfgrasp::single_threaded_schedules(&mut app);
    }
    let request = spawn_workload(&mut app, workload)?;
    app.update();
    app.world_mut().write_message(request);
    let mut executed = app
        .world()
        .resource::<Messages<GraspExecuted>>()
        .get_cursor();
    let mut errors = app
        .world()
        .resource::<Messages<NerfgraspError>>()
        .get_cursor();
    let (mut frames, mut wall_s) = (0usize, 0.0f64);
    for _ in 0..100_000 {
        let world = app.world_mut();
        let running = world.query::<&PickPlaceRun>().iter(world).next().is_some();
        let start = Instant::now();
        app.update();
        if running {
            frames += 1;
            wall_s += start.elapsed().as_secs_f64();
        }
        let world = app.world();
        if let Some(error) = errors
            .read(world.resource::<Messages<NerfgraspError>>())
            .next()
        {
            return Err(error.to_string());
        }
        if let Some(done) = executed
            .read(world.resource::<Messages<GraspExecuted>>())
            .next()
        {
            let placed = done.placed.as_ref().ok_or("no pick and place ran")?;
            let simulated_s = frames as f64
                * nerfgrasp::grasp::pick_place::PickPlaceConfig::default()
                    .trial
                    .dt as f64;
            return Ok(EcsPlaceBench {
                executor: if single_threaded {
                    "single_threaded"
                } else {
                    "multi_threaded"
                },
                frames,
                simulated_s,
                wall_s,
                realtime_factor: simulated_s / wall_s.max(1e-9),
                carried: placed.held,
                placed: placed.placed,
            });
        }
        if !running && frames == 0 {
            // The trials run on the task pool first.
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
    Err("the pick and place never finished".into())
}
