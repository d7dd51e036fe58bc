//! The GPU path on a real adapter (Mesa lavapipe in CI): the render-graph pass against the CPU
//! path, skipping empty space and stopping opaque rays against the dense pass, a moved object
//! on the next frame, a still scene not marched again, and the composite into Bevy's 3D scene
//! by depth.
//! Where no adapter exists each test says so and returns, except under CI (`NERFGRASP_CI`), where
//! that is a failure.

use bevy::asset::RenderAssetUsages;
use bevy::camera::RenderTarget;
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::RenderApp;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat, TextureUsages};
use bevy::render::view::Msaa;
use bevy_nerfgrasp::gpu::{
    GpuNeuralCamera, GpuSkipping, MarchedFrames, NerfgraspGpuPlugin, adapter,
    headless_render_plugins, read_frame, read_image,
};
use bevy_nerfgrasp::*;
use nerfgrasp::render::RenderedImage;

/// A rendering app, or `None` (with the reason printed) where there is no adapter.
fn gpu_app(test: &str) -> Option<App> {
    match adapter() {
        Ok(name) => eprintln!("{test}: rendering on {name}"),
        Err(reason) => {
            nerfgrasp::prerequisite::missing(test, &reason);
            return None;
        }
    }
    let mut app = App::new();
    app.add_plugins((
        headless_render_plugins(),
        NerfgraspPlugin::default(),
        NerfgraspGpuPlugin,
    ));
    app.finish();
    app.cleanup();
    wait_for_model(&mut app).expect("the shipped model loads");
    Some(app)
}

/// Three shoes of the shipped model's training set, side by side and one turned, on the table.
fn spawn_shoes(app: &mut App) -> Vec<Entity> {
    let latents = {
        let model = app.world().resource::<NerfgraspModel>();
        let table = &model.get().expect("shipped model").model.latents;
        (0..3)
            .map(|i| table.codes[i * table.dim..(i + 1) * table.dim].to_vec())
            .collect::<Vec<_>>()
    };
    let places = [
        Transform::from_xyz(-0.12, 0.06, 0.1),
        Transform::from_xyz(0.1, 0.06, -0.05).with_rotation(Quat::from_rotation_y(0.9)),
        Transform::from_xyz(0.05, 0.06, 0.18),
    ];
    latents
        .into_iter()
        .zip(places)
        .enumerate()
        .map(|(i, (latent, place))| {
            app.world_mut()
                .spawn((
                    NeuralObject {
                        name: format!("shoe{i}"),
                    },
                    Latent(latent),
                    place,
                ))
                .id()
        })
        .collect()
}

/// `camera` on the GPU path, where [`camera_transform`] puts it.
fn spawn_gpu_camera(app: &mut App, camera: NeuralCamera) -> Entity {
    app.world_mut()
        .spawn((camera, GpuNeuralCamera, camera_transform()))
        .id()
}

fn camera_transform() -> Transform {
    Transform::from_xyz(0.45, 0.45, 0.75).looking_at(Vec3::new(0.0, 0.05, 0.05), Vec3::Y)
}

/// The CPU path's frame of `camera` (waits for its task).
fn cpu_frame(app: &mut App, camera: Entity) -> RenderedImage {
    for _ in 0..20_000 {
        app.update();
        if let Some(frame) = app.world().get::<NeuralFrame>(camera)
            && bevy_nerfgrasp::is_idle(app.world())
        {
            return frame.0.clone();
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    panic!("the CPU render never finished");
}

/// Largest per-channel difference in 8-bit steps, and how many pixels the objects cover.
fn compare(gpu: &RenderedImage, cpu: &RenderedImage) -> (f32, usize) {
    assert_eq!((gpu.width, gpu.height), (cpu.width, cpu.height));
    let worst = gpu
        .rgb
        .iter()
        .zip(&cpu.rgb)
        .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs() * 255.0))
        .fold(0.0, f32::max);
    let covered = cpu.opacity.iter().filter(|&&a| a > 0.5).count();
    (worst, covered)
}

fn parity(shadows: Option<CameraShadows>, test: &str) {
    let Some(mut app) = gpu_app(test) else {
        return;
    };
    spawn_shoes(&mut app);
    let mut camera = NeuralCamera::square(64).unwrap();
    camera.shadows = shadows;
    let gpu = spawn_gpu_camera(&mut app, camera);
    let cpu = app.world_mut().spawn((camera, camera_transform())).id();
    let cpu_image = cpu_frame(&mut app, cpu);
    app.update();
    let gpu_image = read_frame(&app, gpu).unwrap();
    let (worst, covered) = compare(&gpu_image, &cpu_image);
    let dir = std::env::temp_dir();
    let name = test.replace(' ', "_");
    gpu_image
        .save_rgb(dir.join(format!("nerfgrasp-{name}-gpu.png")))
        .unwrap();
    cpu_image
        .save_rgb(dir.join(format!("nerfgrasp-{name}-cpu.png")))
        .unwrap();
    eprintln!("{test}: images in {}", dir.display());
    eprintln!("{test}: largest difference {worst:.3}/255 over {covered} object pixels");
    assert!(covered > 300, "the shoes cover only {covered} pixels");
    assert!(worst <= 2.0, "GPU and CPU differ by {worst}/255");
    let depth_gap = gpu_image
        .depth
        .iter()
        .zip(&cpu_image.depth)
        .zip(&cpu_image.opacity)
        .filter(|(_, a)| **a > 0.5)
        .map(|((g, c), _)| (g - c).abs())
        .fold(0.0, f32::max);
    assert!(depth_gap < 1e-3, "depths differ by {depth_gap} m");
}

#[test]
fn gpu_and_cpu_paths_agree_on_three_objects() {
    parity(None, "parity");
}

#[test]
fn gpu_and_cpu_paths_cast_the_same_shadows() {
    parity(Some(CameraShadows::default()), "shadow parity");
}

#[test]
fn the_gpu_render_follows_a_moved_object_on_the_next_frame() {
    let Some(mut app) = gpu_app("moved object") else {
        return;
    };
    let shoes = spawn_shoes(&mut app);
    let camera = NeuralCamera::square(48).unwrap();
    let gpu = spawn_gpu_camera(&mut app, camera);
    let cpu = app.world_mut().spawn((camera, camera_transform())).id();
    cpu_frame(&mut app, cpu);
    app.update();
    let before = read_frame(&app, gpu).unwrap();
    // Move one shoe; the next frame must show it where it now is.
    app.world_mut()
        .get_mut::<Transform>(shoes[0])
        .unwrap()
        .translation
        .x += 0.08;
    app.update();
    let after = read_frame(&app, gpu).unwrap();
    let moved_cpu = cpu_frame(&mut app, cpu);
    let (worst, _) = compare(&after, &moved_cpu);
    let (change, _) = compare(&before, &after);
    assert!(change > 30.0, "the frame did not change ({change}/255)");
    assert!(
        worst <= 2.0,
        "the next frame is not the moved scene: {worst}/255"
    );
}

/// Camera frames the pass has marched so far.
fn marched(app: &App) -> u64 {
    app.get_sub_app(RenderApp)
        .expect("a render app")
        .world()
        .resource::<MarchedFrames>()
        .0
}

#[test]
fn a_still_scene_is_not_marched_again_but_a_moved_object_or_camera_is() {
    let Some(mut app) = gpu_app("still scene") else {
        return;
    };
    let shoes = spawn_shoes(&mut app);
    let camera = NeuralCamera::square(32).unwrap();
    let gpu = spawn_gpu_camera(&mut app, camera);
    // The first frames compile the pass's pipelines.
    for _ in 0..3 {
        app.update();
    }
    let first = read_frame(&app, gpu).unwrap();
    let count = marched(&app);
    assert!(count >= 1 && first.opacity.iter().any(|&a| a > 0.5));
    for _ in 0..3 {
        app.update();
    }
    assert_eq!(marched(&app), count, "a still scene was marched again");
    assert_eq!(
        read_frame(&app, gpu).unwrap().rgb,
        first.rgb,
        "its image stays"
    );
    app.world_mut()
        .get_mut::<Transform>(shoes[0])
        .unwrap()
        .translation
        .x += 0.05;
    app.update();
    assert_eq!(marched(&app), count + 1, "a moved object is marched");
    app.world_mut()
        .get_mut::<Transform>(gpu)
        .unwrap()
        .translation
        .y += 0.05;
    app.update();
    assert_eq!(marched(&app), count + 2, "so is a moved camera");
    assert_ne!(read_frame(&app, gpu).unwrap().rgb, first.rgb);
}

/// A `Camera3d` rendering to an image, Bevy's scene drawn in it, and the neural objects
/// composited by depth: a grey table under the shoes and a red wall in front of one of them.
#[test]
fn the_composite_hides_what_is_behind_bevy_geometry_and_shows_what_is_in_front() {
    let Some(mut app) = gpu_app("composite") else {
        return;
    };
    spawn_shoes(&mut app);
    let size = 64;
    let neural = NeuralCamera::square(size).unwrap();
    let target = {
        let mut image = Image::new_uninit(
            Extent3d {
                width: size,
                height: size,
                depth_or_array_layers: 1,
            },
            TextureDimension::D2,
            TextureFormat::Rgba8UnormSrgb,
            RenderAssetUsages::RENDER_WORLD,
        );
        image.texture_descriptor.usage |=
            TextureUsages::RENDER_ATTACHMENT | TextureUsages::COPY_SRC;
        app.world_mut().resource_mut::<Assets<Image>>().add(image)
    };
    let world = app.world_mut();
    let unlit = |world: &mut World, color: Color| {
        world
            .resource_mut::<Assets<StandardMaterial>>()
            .add(StandardMaterial {
                base_color: color,
                unlit: true,
                ..default()
            })
    };
    let (grey, red) = (
        unlit(world, Color::srgb(0.5, 0.5, 0.5)),
        unlit(world, Color::srgb(1.0, 0.0, 0.0)),
    );
    let table = world
        .resource_mut::<Assets<Mesh>>()
        .add(Cuboid::new(2.0, 0.02, 2.0));
    let wall = world
        .resource_mut::<Assets<Mesh>>()
        .add(Cuboid::new(0.08, 0.3, 0.01));
    world.spawn((
        Mesh3d(table),
        MeshMaterial3d(grey),
        Transform::from_xyz(0.0, -0.01, 0.0),
    ));
    // Between the camera and the first shoe, upright and facing the camera.
    let eye = camera_transform().translation;
    let shoe = Vec3::new(-0.12, 0.06, 0.1);
    let wall_at = shoe + (eye - shoe) * 0.35;
    world.spawn((
        Mesh3d(wall),
        MeshMaterial3d(red),
        Transform::from_translation(wall_at).looking_at(eye.with_y(wall_at.y), Vec3::Y),
    ));
    let camera = world
        .spawn((
            Camera3d::default(),
            neural.projection(),
            RenderTarget::Image(target.clone().into()),
            Camera {
                clear_color: ClearColorConfig::Custom(Color::WHITE),
                ..default()
            },
            Tonemapping::None,
            DebandDither::Disabled,
            Msaa::Off,
            neural,
            GpuNeuralCamera,
            camera_transform(),
        ))
        .id();
    for _ in 0..3 {
        app.update();
    }
    let frame = read_frame(&app, camera).unwrap();
    let (w, h, bytes) = read_image(&app, &target).unwrap();
    assert_eq!((w, h), (size, size));
    let pixel = |i: usize| [bytes[4 * i], bytes[4 * i + 1], bytes[4 * i + 2]];
    let is_red = |p: [u8; 3]| p[0] > 200 && p[1] < 40 && p[2] < 40;
    let is_grey = |p: [u8; 3]| p.iter().all(|&c| (120..=136).contains(&c));
    let mut shown = 0;
    let mut hidden = 0;
    for i in 0..(size * size) as usize {
        let p = pixel(i);
        if frame.opacity[i] > 0.99 {
            if is_red(p) {
                hidden += 1;
            } else {
                // A shoe pixel in front of the table: the neural colour, not grey.
                let want = frame.rgb[i].map(|c| (c * 255.0).round());
                let got = p.map(f32::from);
                if (0..3).all(|k| (want[k] - got[k]).abs() <= 3.0) {
                    shown += 1;
                }
            }
        } else if frame.opacity[i] < 0.01 {
            assert!(
                is_red(p) || is_grey(p) || p == [255, 255, 255],
                "pixel {i} without a shoe shows {p:?}"
            );
        }
    }
    eprintln!("composite: {shown} shoe pixels shown, {hidden} hidden behind the wall");
    assert!(
        shown > 200,
        "only {shown} shoe pixels show their neural colour"
    );
    assert!(hidden > 10, "the wall hides only {hidden} shoe pixels");
    let mut png = Vec::new();
    for i in 0..(size * size) as usize {
        png.extend_from_slice(&pixel(i));
    }
    let path = std::env::temp_dir().join("nerfgrasp-composite.png");
    image::save_buffer(&path, &png, size, size, image::ColorType::Rgb8).unwrap();
    eprintln!("composite: written to {}", path.display());
}

#[derive(Resource, Default)]
struct Errors(Vec<NerfgraspError>);

fn collect_errors(mut reader: MessageReader<NerfgraspError>, mut seen: ResMut<Errors>) {
    seen.0.extend(reader.read().cloned());
}

/// Exactly one `NerfgraspError` came, and it says `says`.
fn assert_one_error(app: &App, says: &str) {
    let errors = &app.world().resource::<Errors>().0;
    assert_eq!(errors.len(), 1, "{errors:?}");
    let message = errors[0].error.to_string();
    assert!(message.contains(says), "{message}");
}

#[test]
fn more_objects_than_the_pass_traces_is_an_error_message_and_the_app_runs_on() {
    let Some(mut app) = gpu_app("too many objects") else {
        return;
    };
    app.init_resource::<Errors>()
        .add_systems(Last, collect_errors);
    for i in 0..17 {
        app.world_mut().spawn((
            NeuralObject {
                name: format!("shoe{i}"),
            },
            Transform::from_xyz(i as f32 * 0.4, 0.06, 0.0),
        ));
    }
    app.world_mut().spawn((
        NeuralCamera::square(16).unwrap(),
        GpuNeuralCamera,
        camera_transform(),
    ));
    for _ in 0..3 {
        app.update();
    }
    assert_one_error(&app, "at most 16 objects, the scene has 17");
}

/// By default the pass skips empty space and stops rays once opaque; the dense pass (every
/// sample decoded) differs from it by no more than the two thresholds allow, and a termination
/// that is not a transmittance is an error message.
#[test]
fn skipping_and_termination_change_the_frame_by_less_than_their_thresholds() {
    let Some(mut app) = gpu_app("skipping") else {
        return;
    };
    app.init_resource::<Errors>()
        .add_systems(Last, collect_errors);
    spawn_shoes(&mut app);
    let gpu = spawn_gpu_camera(&mut app, NeuralCamera::square(48).unwrap());
    for _ in 0..3 {
        app.update();
    }
    let sparse = read_frame(&app, gpu).unwrap();
    let count = marched(&app);
    *app.world_mut().resource_mut::<GpuSkipping>() = GpuSkipping::DENSE;
    app.update();
    assert_eq!(marched(&app), count + 1, "new settings are marched");
    let dense = read_frame(&app, gpu).unwrap();
    let (worst, covered) = compare(&sparse, &dense);
    eprintln!("skipping: largest difference {worst:.3}/255 over {covered} object pixels");
    assert!(covered > 200, "the shoes cover only {covered} pixels");
    // Termination leaves out at most 1e-3 of a channel; the empty cells (σ below 0.01/m) less
    // than 0.3 %.
    let bound = 255.0 * (nerfgrasp::render::DEFAULT_TERMINATION + 3e-3);
    assert!(worst <= bound, "{worst}/255 past {bound}/255");
    assert!(worst > 0.0, "the default pass left nothing out");
    assert!(app.world().resource::<Errors>().0.is_empty());
    app.world_mut().resource_mut::<GpuSkipping>().termination = 1.5;
    app.update();
    assert_one_error(&app, "GpuSkipping.termination");
}
