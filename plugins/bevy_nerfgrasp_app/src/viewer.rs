//! A windowed viewer (feature `viewer`): the neural objects through the GPU pass, composited by
//! depth into a lit 3D scene with the table, the bin's walls and the gripper's links while a
//! pick and place runs. Drag with the left button to orbit, scroll to zoom.
//!
//! The window is square and fixed in size: the neural camera's image is the window's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use bevy::input::mouse::{AccumulatedMouseMotion, AccumulatedMouseScroll};
use bevy::prelude::*;
use bevy::render::render_resource::PipelineCache;
use bevy::render::{Render, RenderApp, RenderSystems};
use bevy::window::{WindowPlugin, WindowResolution};
use bevy_rapier3d::prelude::Collider;

use bevy_nerfgrasp::NeuralCamera;
use bevy_nerfgrasp::gpu::{GpuNeuralCamera, NerfgraspGpuPlugin};
use bevy_nerfgrasp::physics::{BinWall, GripperCollider};

/// The X11 display the window would open on, or why there is none. Winit panics when built
/// without one, so ask this first.
pub fn display() -> Result<String, String> {
    match std::env::var("DISPLAY") {
        Ok(display) if !display.is_empty() => Ok(display),
        _ => Err("no X11 display to open a window on: DISPLAY is not set (try xvfb-run)".into()),
    }
}

/// Bevy's default plugins with one square window of `size` pixels titled `title`. Pipelines
/// compile in the frame that asks for them, once their shaders have loaded (see
/// [`PipelinesReady`]).
pub fn window_plugins(title: &str, size: u32) -> bevy::app::PluginGroupBuilder {
    DefaultPlugins
        .set(WindowPlugin {
            primary_window: Some(Window {
                title: title.to_string(),
                resolution: WindowResolution::new(size, size),
                resizable: false,
                ..default()
            }),
            ..default()
        })
        .set(bevy::render::RenderPlugin {
            synchronous_pipeline_compilation: true,
            ..default()
        })
}

/// The viewer's camera, table, light and meshes for the physics world's entities. Add it after
/// [`window_plugins`] and [`bevy_nerfgrasp::NerfgraspPlugin`]; it adds the GPU pass.
pub struct NerfgraspViewerPlugin {
    /// The window's (and the neural camera's) width and height, pixels.
    pub size: u32,
    /// Where the camera looks and from how far, Bevy's world frame.
    pub target: Vec3,
    /// Distance of the camera from `target`, metres.
    pub distance: f32,
}

/// An orbiting view: yaw and pitch about `target`, radians.
#[derive(Component, Clone, Copy, Debug)]
pub struct OrbitView {
    /// The point the camera looks at, Bevy's world frame.
    pub target: Vec3,
    /// Turn about the vertical (Bevy's Y), radians.
    pub yaw: f32,
    /// Elevation above the horizontal, radians.
    pub pitch: f32,
    /// Distance from `target`, metres.
    pub distance: f32,
}

impl OrbitView {
    /// The camera's transform: at `distance` from `target` in the yaw and pitch's direction,
    /// looking at it with Y up.
    pub fn transform(&self) -> Transform {
        let dir = Vec3::new(
            self.pitch.cos() * self.yaw.sin(),
            self.pitch.sin(),
            self.pitch.cos() * self.yaw.cos(),
        );
        Transform::from_translation(self.target + dir * self.distance)
            .looking_at(self.target, Vec3::Y)
    }
}

/// Whether the last frame rendered had every pipeline it asked for. Shaders load as assets,
/// so the first frames can lack the table or the neural objects: wait for this before taking a
/// screenshot.
#[derive(Resource, Clone, Default)]
pub struct PipelinesReady(Arc<AtomicBool>);

impl PipelinesReady {
    /// Whether the last frame rendered had every pipeline it asked for.
    pub fn get(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// After the frame is drawn: did any pipeline still wait (for its shaders)?
fn note_pipelines_ready(cache: Res<PipelineCache>, ready: Res<PipelinesReady>) {
    let waiting = cache.waiting_pipelines().next().is_some();
    ready.0.store(!waiting, Ordering::Relaxed);
}

/// Materials the viewer draws with.
#[derive(Resource)]
struct Palette {
    bin: Handle<StandardMaterial>,
    gripper: Handle<StandardMaterial>,
}

impl Plugin for NerfgraspViewerPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<NerfgraspGpuPlugin>() {
            app.add_plugins(NerfgraspGpuPlugin);
        }
        let (size, view) = (
            self.size,
            OrbitView {
                target: self.target,
                yaw: 0.6,
                pitch: 0.6,
                distance: self.distance,
            },
        );
        app.add_systems(
            Startup,
            move |mut commands: Commands,
                  mut meshes: ResMut<Assets<Mesh>>,
                  mut materials: ResMut<Assets<StandardMaterial>>| {
                setup(&mut commands, &mut meshes, &mut materials, size, view);
            },
        )
        .add_systems(Update, (orbit, show_bin_walls, show_gripper));
        let ready = PipelinesReady::default();
        app.insert_resource(ready.clone());
        if let Some(render_app) = app.get_sub_app_mut(RenderApp) {
            render_app
                .insert_resource(ready)
                .add_systems(Render, note_pipelines_ready.in_set(RenderSystems::Cleanup));
        }
    }
}

fn setup(
    commands: &mut Commands,
    meshes: &mut Assets<Mesh>,
    materials: &mut Assets<StandardMaterial>,
    size: u32,
    view: OrbitView,
) {
    let Ok(neural) = NeuralCamera::square(size) else {
        return;
    };
    commands.spawn((
        Camera3d::default(),
        neural.projection(),
        Camera {
            clear_color: ClearColorConfig::Custom(Color::WHITE),
            ..default()
        },
        Msaa::Off,
        // The neural colours are composited as they are; tone mapping would change them.
        bevy::core_pipeline::tonemapping::Tonemapping::None,
        neural,
        GpuNeuralCamera,
        view,
        view.transform(),
    ));
    commands.spawn((
        DirectionalLight {
            illuminance: 8000.0,
            shadow_maps_enabled: true,
            ..default()
        },
        Transform::from_xyz(0.5, 1.5, 0.8).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    commands.spawn((
        Name::new("table"),
        Mesh3d(meshes.add(Cuboid::new(2.0, 0.02, 2.0))),
        // The photographs' table and bin colours.
        MeshMaterial3d(materials.add(Color::srgb_from_array(
            nerfgrasp::data::falling::GROUND_COLOR,
        ))),
        Transform::from_xyz(0.0, -0.01, 0.0),
    ));
    commands.insert_resource(Palette {
        bin: materials.add(Color::srgb_from_array(nerfgrasp::data::truth::BIN_COLOR)),
        gripper: materials.add(Color::srgb(0.25, 0.25, 0.28)),
    });
}

/// Left drag orbits, the wheel zooms.
fn orbit(
    buttons: Res<ButtonInput<MouseButton>>,
    motion: Res<AccumulatedMouseMotion>,
    scroll: Res<AccumulatedMouseScroll>,
    mut views: Query<(&mut OrbitView, &mut Transform)>,
) {
    for (mut view, mut transform) in &mut views {
        if buttons.pressed(MouseButton::Left) {
            view.yaw -= motion.delta.x * 0.005;
            view.pitch = (view.pitch + motion.delta.y * 0.005).clamp(0.05, 1.5);
        }
        view.distance = (view.distance * (1.0 - 0.1 * scroll.delta.y)).clamp(0.2, 10.0);
        let next = view.transform();
        if *transform != next {
            *transform = next;
        }
    }
}

fn show_bin_walls(
    mut commands: Commands,
    walls: Query<(Entity, &BinWall), Added<BinWall>>,
    palette: Option<Res<Palette>>,
    mut meshes: ResMut<Assets<Mesh>>,
) {
    let Some(palette) = palette else {
        return;
    };
    for (entity, wall) in &walls {
        let size = wall.half_extents * 2.0;
        commands.entity(entity).insert((
            Mesh3d(meshes.add(Cuboid::new(size.x, size.y, size.z))),
            MeshMaterial3d(palette.bin.clone()),
        ));
    }
}

/// Each gripper collider as the box around its shape (the project's grippers are boxes).
fn show_gripper(
    mut commands: Commands,
    colliders: Query<(Entity, &Collider, &ChildOf), Added<GripperCollider>>,
    palette: Option<Res<Palette>>,
    mut meshes: ResMut<Assets<Mesh>>,
) {
    let Some(palette) = palette else {
        return;
    };
    for (entity, collider, link) in &colliders {
        commands.entity(link.parent()).insert(Visibility::default());
        commands.entity(entity).insert(Visibility::default());
        let aabb = collider.raw.compute_local_aabb();
        let (size, centre) = (aabb.maxs - aabb.mins, (aabb.maxs + aabb.mins) / 2.0);
        let mesh = meshes.add(Cuboid::new(size.x, size.y, size.z));
        commands.entity(entity).with_children(|parent| {
            parent.spawn((
                Mesh3d(mesh),
                MeshMaterial3d(palette.gripper.clone()),
                Transform::from_translation(centre),
            ));
        });
    }
}
