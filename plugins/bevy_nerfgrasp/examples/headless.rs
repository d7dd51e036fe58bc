//! The plugin in a headless app, the paper's chain through messages: a shoe stands on the
//! table (the dataset generator's, which the physics simulates); one photograph of it (ray
//! traced) fits its latent code; grasps are proposed on the fitted neural shoe; the best is
//! executed in physics and the shoe carried 20 cm along the table.
//!
//! `cargo run --release -p bevy_nerfgrasp --example headless`

use std::sync::Arc;

use bevy::prelude::*;
use bevy_nerfgrasp::coords::{camera_pose, object_frame_to_core, object_pose, volume_from_core};
use bevy_nerfgrasp::{
    CameraImage, ExecuteGrasp, FitLatents, GraspExecuted, GraspsProposed, LatentsFitted,
    NerfgraspError, NerfgraspPlugin, NeuralCamera, NeuralObject, ObjectVolume, PlaceTarget,
    ProposeGrasps, SimulationMesh,
};
use nerfgrasp::camera::Camera;
use nerfgrasp::data::truth::{TrueObject, photograph};
use nerfgrasp::grasp::planner::{ProposalMethod, SURFACE_CANDIDATES};
use nerfgrasp::train::data::TargetImage;

fn main() -> AppExit {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, TransformPlugin, NerfgraspPlugin::default()))
        .add_systems(Update, (propose_when_fitted, carry_the_best, finish));
    if let Err(e) = setup(&mut app) {
        eprintln!("{e}");
        return AppExit::error();
    }
    app.run()
}

/// The shoe, the camera, and a fit from the camera's photograph of the shoe.
fn setup(app: &mut App) -> nerfgrasp::Result<()> {
    let shoe = TrueObject::generated_shoe(0, 3)?;
    let height = -shoe.mesh.bounds().map_or(0.0, |(lo, _)| lo.z);
    let at = Transform::from_xyz(0.0, height, 0.0);
    // The core's objects are Z-up, Bevy's Y-up.
    let mut mesh = shoe.mesh.as_ref().clone();
    mesh.transform(&object_frame_to_core()?.inverse(), Vec3::ONE);
    let object = app
        .world_mut()
        .spawn((
            NeuralObject {
                name: "shoe".into(),
            },
            at,
            ObjectVolume(volume_from_core(&shoe.volume)),
            SimulationMesh(Arc::new(mesh)),
        ))
        .id();
    let lens = NeuralCamera::square(128)?;
    let view = Transform::from_xyz(0.3, 0.45, 0.55).looking_at(Vec3::new(0.0, 0.05, 0.0), Vec3::Y);
    let camera = app.world_mut().spawn((lens, view)).id();

    let seen_from = Camera::new(lens.intrinsics, camera_pose(&GlobalTransform::from(view))?);
    let shot = photograph(
        &[(&shoe, object_pose(&GlobalTransform::from(at))?)],
        &[],
        None,
        &seen_from,
        4,
    );
    println!("photographed the shoe, {}×{}", shot.width, shot.height);
    app.world_mut().write_message(FitLatents {
        objects: vec![object],
        images: vec![CameraImage {
            camera,
            image: TargetImage {
                width: shot.width,
                height: shot.height,
                rgba: shot.rgba8(),
            },
            // Instance 1 is the shoe.
            mask: Some(shot.instance.iter().map(|&k| u8::from(k == 1)).collect()),
        }],
        epochs: 100,
        lr: None,
    });
    Ok(())
}

fn propose_when_fitted(
    mut fitted: MessageReader<LatentsFitted>,
    mut propose: MessageWriter<ProposeGrasps>,
) {
    for f in fitted.read() {
        println!(
            "fitted the latent: {:.1} dB PSNR over the shoe's pixels",
            f.psnr
        );
        // Antipodal candidates on the fitted surface, ranked by the grasp head, none below the
        // table: the ranking measured best on unseen shoes (`eval grasps`).
        propose.write(ProposeGrasps {
            ground: Some(0.0),
            method: ProposalMethod::Surface {
                candidates: SURFACE_CANDIDATES,
            },
            ..default()
        });
    }
}

/// Execute the best proposal as a pick and place onto a spot 20 cm along the table.
fn carry_the_best(
    mut proposed: MessageReader<GraspsProposed>,
    mut execute: MessageWriter<ExecuteGrasp>,
    mut exit: MessageWriter<AppExit>,
) {
    for message in proposed.read() {
        let Some((object, best)) = message.best.first() else {
            eprintln!("no grasp proposed");
            exit.write(AppExit::error());
            continue;
        };
        println!(
            "{} grasps proposed; the best's predicted success {:.2}",
            message.best.len(),
            best.score
        );
        execute.write(ExecuteGrasp {
            object: *object,
            grasp: best.core,
            trials: 20,
            place: Some(PlaceTarget {
                at: Vec3::new(0.2, 0.0, 0.0),
                bin: None,
            }),
        });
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
        println!(
            "held in the trial: {}; held in {:.0} % of 20 perturbed trials; carried and placed: {placed}",
            e.held,
            100.0 * e.score.unwrap_or(0.0)
        );
        exit.write(AppExit::Success);
    }
}
