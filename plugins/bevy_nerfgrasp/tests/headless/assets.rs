//! The model and the gripper as Bevy assets: the embedded default, requests that wait for
//! it, an app's own asset folder (a model and a `package://` mesh gripper read through the
//! asset reader), and failed loads as the core's typed errors.

use bevy::asset::AssetPlugin;
use nerfgrasp::Error;
use nerfgrasp::grasp::gripper::Gripper;
use nerfgrasp::train::model::{LATENTS_FILE, RECORD_FILE};

use super::gripper::{franka_spec, write_hand};
use super::*;

#[test]
fn requests_made_before_the_embedded_model_has_loaded_wait_for_it() {
    let mut app = app_with(NerfgraspAssets::default());
    // Nothing is read in `Plugin::build`: the model is still loading.
    assert!(app.world().resource::<NerfgraspModel>().is_loading());
    assert!(!is_idle(app.world()));
    let (object, _) = spawn_scene(&mut app, Vec::new());
    app.world_mut().write_message(ProposeGrasps::default());
    pump(&mut app, |app| {
        !seen::<GraspsProposed>(app).is_empty() || !seen::<NerfgraspError>(app).is_empty()
    });
    assert!(
        seen::<NerfgraspError>(&app).is_empty(),
        "{:?}",
        seen::<NerfgraspError>(&app)
    );
    let best = &seen::<GraspsProposed>(&app)[0].best;
    assert!(!best.is_empty() && best.iter().all(|(e, _)| *e == object));
    // The shipped model, the same as the core's compiled-in copy.
    let NerfgraspModel::Ready(loaded) = app.world().resource::<NerfgraspModel>() else {
        panic!("the model is not ready");
    };
    assert_eq!(
        *loaded.model,
        nerfgrasp::train::model::Model::shipped(None).unwrap()
    );
    assert!((loaded.gripper.max_opening() - 0.08).abs() < 1e-6);
}

/// The project's other hands come from the embedded source too: by opening, or by their
/// checkout path where no such file is (this test runs in the plugin's folder, which has none).
#[test]
fn the_shipped_hands_load_embedded_by_opening_or_by_their_checkout_path() {
    for (assets, opening) in [
        (
            NerfgraspAssets::default().with_shipped_gripper(14).unwrap(),
            0.14,
        ),
        (
            NerfgraspAssets::default().with_gripper_file(
                std::path::Path::new("assets/grippers/parallel_jaw_6cm.urdf"),
                nerfgrasp::grasp::gripper::GripperSpec::default(),
            ),
            0.06,
        ),
    ] {
        let mut app = app_with(assets);
        pump(&mut app, |app| {
            !app.world().resource::<NerfgraspModel>().is_loading()
        });
        let NerfgraspModel::Ready(loaded) = app.world().resource::<NerfgraspModel>() else {
            panic!("not loaded: {:?}", seen::<NerfgraspError>(&app));
        };
        assert!((loaded.gripper.max_opening() - opening).abs() < 1e-6);
    }
    let e = NerfgraspAssets::default()
        .with_shipped_gripper(7)
        .unwrap_err();
    assert!(e.to_string().contains("8, 6 or 14"), "{e}");
}

#[test]
fn a_model_and_a_mesh_gripper_in_the_apps_own_asset_folder_load_through_the_asset_server() {
    // An asset folder as an app serves one: a model folder and a hand package beside it.
    let urdf = write_hand("asset-folder");
    let root = urdf.ancestors().nth(3).unwrap().to_path_buf();
    let models = root.join("models/mine");
    std::fs::create_dir_all(&models).unwrap();
    for entry in std::fs::read_dir(model_dir("asset-folder-model")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, models.join(path.file_name().unwrap())).unwrap();
    }
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        TransformPlugin,
        AssetPlugin {
            file_path: root.display().to_string(),
            ..default()
        },
        NerfgraspPlugin {
            assets: NerfgraspAssets {
                model: "models/mine/model.json".into(),
                gripper: "franka_description/urdf/hand.urdf".into(),
                gripper_spec: franka_spec(),
            },
            ..default()
        },
    ));
    wait_for_model(&mut app).unwrap();
    let NerfgraspModel::Ready(loaded) = app.world().resource::<NerfgraspModel>() else {
        panic!("the model is not ready");
    };
    // The same gripper as the core reads from disk: its `package://` meshes were found
    // through the asset reader, and their hulls are the collision shapes.
    let from_disk = Gripper::load_with(&urdf, franka_spec()).unwrap();
    assert_eq!(loaded.gripper.fingers, from_disk.fingers);
    assert_eq!(loaded.gripper.shapes.len(), 3);
    let volume = |g: &Gripper| g.shapes.iter().map(|s| s.mesh.volume()).sum::<f32>();
    assert!((volume(&loaded.gripper) - volume(&from_disk)).abs() < 1e-9);
    assert_eq!(loaded.gripper.link_meshes().unwrap().len(), 3);
    let on_disk = nerfgrasp::train::model::Model::load(&models, None).unwrap();
    assert_eq!(*loaded.model, on_disk);
}

/// The first error the app reports, once the model has failed.
fn load_error(assets: NerfgraspAssets) -> (App, NerfgraspError) {
    let mut app = app_with(assets);
    pump(&mut app, |app| !seen::<NerfgraspError>(app).is_empty());
    let error = seen::<NerfgraspError>(&app)[0].clone();
    (app, error)
}

#[test]
fn a_broken_model_is_the_cores_typed_error_naming_the_file_and_requests_get_it_too() {
    let dir = model_dir("truncated-latents");
    let latents = std::fs::read(dir.join(LATENTS_FILE)).unwrap();
    std::fs::write(dir.join(LATENTS_FILE), &latents[..latents.len() / 2]).unwrap();
    let (mut app, error) = load_error(NerfgraspAssets::default().with_model_folder(&dir));
    assert_eq!(error.request, "load model");
    let Error::Weights { path, message } = &error.error else {
        panic!("not a weights error: {error}");
    };
    assert!(
        path.ends_with(LATENTS_FILE) && path.starts_with("nerfgrasp-file://"),
        "{path:?}"
    );
    assert!(message.contains("truncated"), "{message}");
    // A request after the failure is answered with the same error; the app runs on.
    let (object, camera) = spawn_scene(&mut app, Vec::new());
    app.world_mut().write_message(FitLatents {
        objects: vec![object],
        images: vec![CameraImage {
            camera,
            image: TargetImage {
                width: SIZE,
                height: SIZE,
                rgba: vec![[255; 4]; (SIZE * SIZE) as usize],
            },
            mask: None,
        }],
        epochs: 1,
        lr: None,
    });
    pump(&mut app, |app| seen::<NerfgraspError>(app).len() >= 2);
    let second = &seen::<NerfgraspError>(&app)[1];
    assert_eq!(second.request, "fit latents");
    assert_eq!(second.error.to_string(), error.error.to_string());
}

#[test]
fn an_oversized_record_and_a_missing_folder_are_refused_with_the_file_named() {
    let dir = model_dir("oversized-record");
    std::fs::write(dir.join(RECORD_FILE), vec![b' '; 2 << 20]).unwrap();
    let (_, error) = load_error(NerfgraspAssets::default().with_model_folder(&dir));
    let text = error.error.to_string();
    assert!(
        text.contains("model.json") && text.contains("more than 1048576 bytes"),
        "{text}"
    );
    let missing = std::env::temp_dir().join("bevy-nerfgrasp-no-such-model-folder");
    let (_, error) = load_error(NerfgraspAssets::default().with_model_folder(&missing));
    let text = error.error.to_string();
    assert!(text.contains("no-such-model-folder/model.json"), "{text}");
}
