//! Records a nerfgrasp Bevy app to a rerun `.rrd` file: every neural object's box and pose,
//! every neural camera's pose, full pinhole, render and depth (along the optical axis, as rerun
//! reads depth images), the images latents are fitted from, grasp proposals with their scores,
//! fits and executed grasps as plotted scalars (`metrics/...`) and a text log, errors in the
//! log. All in the core's Z-up world (`world/...`), one `frame` tick per app update; a pick and
//! place's samples on a `sim_time` duration timeline. What leaves the app (objects, the
//! gripper after a run, a bin taken down) is cleared from the recording.
//!
//! ```no_run
//! use bevy::prelude::*;
//! use bevy_nerfgrasp::NerfgraspPlugin;
//! use bevy_nerfgrasp_rerun::RerunRecordingPlugin;
//!
//! App::new()
//!     .add_plugins((MinimalPlugins, TransformPlugin, NerfgraspPlugin::default()))
//!     .add_plugins(RerunRecordingPlugin::to_file("out/recording.rrd"))
//!     .run();
//! ```
//!
//! rerun uses another glam than Bevy, so everything crosses as plain arrays.

#![warn(missing_docs)]

mod paths;

use std::collections::HashMap;
use std::path::PathBuf;

use bevy::prelude::*;
use bevy_nerfgrasp::coords::{body_pose, camera_pose, object_pose, object_volume};
use bevy_nerfgrasp::physics::{BinWall, GripperLink};
use bevy_nerfgrasp::{
    FitLatents, GraspExecuted, GraspsProposed, LatentsFitted, NerfgraspError, NerfgraspSystems,
    NeuralCamera, NeuralFrame, NeuralObject, ObjectVolume,
};
use nerfgrasp::Error;
use nerfgrasp::pose::Pose;
use rerun::RecordingStream;

pub use paths::{camera_path, object_path};

/// Writes the recording to `path`.
pub struct RerunRecordingPlugin {
    /// The `.rrd` file written.
    pub path: PathBuf,
}

impl RerunRecordingPlugin {
    /// Record to the `.rrd` file at `path`.
    pub fn to_file(path: impl Into<PathBuf>) -> Self {
        RerunRecordingPlugin { path: path.into() }
    }
}

/// The open recording (none when the file could not be created: that was reported as a
/// `NerfgraspError` and the app runs on unrecorded).
#[derive(Resource)]
pub struct Recording {
    stream: Option<RecordingStream>,
    frame: i64,
    /// Entity paths of the objects logged so far, to clear them when they go.
    objects: HashMap<Entity, String>,
}

impl Recording {
    /// Write out everything logged so far.
    pub fn flush(&self) -> Result<(), String> {
        match &self.stream {
            Some(stream) => stream.flush_blocking().map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }
}

/// Systems that record, after the plugin's work has landed.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub struct RecordSystems;

impl Plugin for RerunRecordingPlugin {
    fn build(&self, app: &mut App) {
        let opened = open(&self.path);
        let error = opened.as_ref().err().cloned();
        app.insert_resource(Recording {
            stream: opened.ok(),
            frame: 0,
            objects: HashMap::new(),
        })
        .configure_sets(PostUpdate, RecordSystems.after(NerfgraspSystems::Finish))
        .add_systems(
            PostUpdate,
            (
                tick,
                record_objects,
                record_cameras,
                record_fit_inputs,
                record_grasps,
                record_gripper_links,
                record_bin,
                record_events,
            )
                .chain()
                .in_set(RecordSystems),
        );
        if let Some(message) = error {
            app.add_systems(Startup, move |mut errors: MessageWriter<NerfgraspError>| {
                errors.write(NerfgraspError {
                    request: "open rerun recording",
                    error: message.clone(),
                });
            });
        }
    }
}

/// Open the recording; an error names the file.
fn open(path: &std::path::Path) -> nerfgrasp::Result<RecordingStream> {
    let failed = |e: &dyn std::fmt::Display| Error::invalid("", e.to_string()).in_file(path);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let stream = rerun::RecordingStreamBuilder::new("nerfgrasp")
        .save(path)
        .map_err(|e| failed(&e))?;
    stream
        .log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
        .map_err(|e| failed(&e))?;
    Ok(stream)
}

fn transform(pose: &Pose) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(
        pose.translation().to_array(),
        rerun::Quaternion::from_xyzw(pose.rotation().to_array()),
    )
}

/// Log, dropping the error: a recording must never stop the simulation it records.
fn log(stream: &RecordingStream, path: &str, what: &impl rerun::AsComponents) {
    if let Err(e) = stream.log(path, what) {
        eprintln!("rerun: {path}: {e}");
    }
}

fn tick(mut recording: ResMut<Recording>) {
    recording.frame += 1;
    if let Some(stream) = &recording.stream {
        stream.set_time_sequence("frame", recording.frame);
    }
}

type ChangedObjects<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static NeuralObject,
        &'static GlobalTransform,
        &'static ObjectVolume,
    ),
    Or<(Changed<GlobalTransform>, Changed<ObjectVolume>)>,
>;

fn record_objects(
    mut recording: ResMut<Recording>,
    objects: ChangedObjects,
    mut removed: RemovedComponents<NeuralObject>,
) {
    let Recording {
        stream: Some(stream),
        objects: known,
        ..
    } = &mut *recording
    else {
        return;
    };
    for entity in removed.read() {
        if let Some(path) = known.remove(&entity) {
            log(stream, &path, &rerun::Clear::recursive());
        }
    }
    for (entity, object, global, volume) in &objects {
        let Ok(pose) = object_pose(global) else {
            continue;
        };
        let path = object_path(&object.name, entity);
        let half = object_volume(&volume.0).bounding_half_extents();
        log(stream, &path, &transform(&pose));
        log(
            stream,
            &format!("{path}/box"),
            &rerun::Boxes3D::from_half_sizes([half.to_array()]).with_labels([object.name.clone()]),
        );
        known.insert(entity, path);
    }
}

/// The gripper's links while a pick and place runs, every physics step, as it moves; cleared
/// when the run takes the gripper away.
fn record_gripper_links(
    recording: Res<Recording>,
    links: Query<(&GripperLink, &GlobalTransform), Changed<GlobalTransform>>,
    mut gone: RemovedComponents<GripperLink>,
) {
    let Some(stream) = &recording.stream else {
        return;
    };
    if gone.read().count() > 0 {
        log(stream, "world/gripper/links", &rerun::Clear::recursive());
    }
    for (link, global) in &links {
        let (_, rotation, translation) = global.to_scale_rotation_translation();
        if let Ok(pose) = body_pose(rotation, translation) {
            log(
                stream,
                &format!("world/gripper/links/{}", paths::part(&link.name)),
                &transform(&pose),
            );
        }
    }
}

/// The bin's walls, when a pick and place puts them up; an earlier bin's are cleared first.
fn record_bin(
    recording: Res<Recording>,
    walls: Query<(&BinWall, &GlobalTransform), Added<BinWall>>,
    mut gone: RemovedComponents<BinWall>,
) {
    let Some(stream) = &recording.stream else {
        return;
    };
    if gone.read().count() > 0 {
        log(stream, "world/bin", &rerun::Clear::recursive());
    }
    for (k, (wall, global)) in walls.iter().enumerate() {
        let (_, rotation, translation) = global.to_scale_rotation_translation();
        if let Ok(pose) = body_pose(rotation, translation) {
            let path = format!("world/bin/wall_{k}");
            log(stream, &path, &transform(&pose));
            log(
                stream,
                &format!("{path}/box"),
                &rerun::Boxes3D::from_half_sizes([wall.half_extents.to_array()]),
            );
        }
    }
}

/// Cameras with a new render.
type RenderedCameras<'w, 's> = Query<
    'w,
    's,
    (
        Entity,
        &'static NeuralCamera,
        &'static GlobalTransform,
        &'static NeuralFrame,
        Option<&'static Name>,
    ),
    Changed<NeuralFrame>,
>;

fn record_cameras(recording: Res<Recording>, cameras: RenderedCameras) {
    let Some(stream) = &recording.stream else {
        return;
    };
    for (entity, camera, global, frame, name) in &cameras {
        let Ok(pose) = camera_pose(global) else {
            continue;
        };
        let path = camera_path(name.map(Name::as_str), entity);
        let k = camera.intrinsics;
        log(stream, &path, &transform(&pose));
        // The core's cameras look down −Z with +Y up: rerun's RUB.
        // Column-major, principal point included (both conventions put pixel centres at +0.5).
        log(
            stream,
            &path,
            &rerun::Pinhole::new([[k.fx, 0.0, 0.0], [0.0, k.fy, 0.0], [k.cx, k.cy, 1.0]])
                .with_resolution([k.width as f32, k.height as f32])
                .with_camera_xyz(rerun::components::ViewCoordinates::RUB),
        );
        let image = &frame.0;
        log(
            stream,
            &format!("{path}/render"),
            &rerun::Image::from_rgb24(image.rgb8(), [image.width, image.height]),
        );
        // The core's depth runs along each ray; rerun's along the optical axis.
        let Some(axial) = image.axial_depth(&k) else {
            eprintln!("rerun: {path}: a render of another size than its camera");
            continue;
        };
        let depth: Vec<u8> = axial.iter().flat_map(|d| d.to_le_bytes()).collect();
        log(
            stream,
            &format!("{path}/depth"),
            &rerun::DepthImage::from_data_type_and_bytes(
                depth,
                [image.width, image.height],
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        );
    }
}

fn record_fit_inputs(
    recording: Res<Recording>,
    mut requests: MessageReader<FitLatents>,
    names: Query<Option<&Name>>,
) {
    let Some(stream) = &recording.stream else {
        return;
    };
    for request in requests.read() {
        for input in &request.images {
            let name = names.get(input.camera).ok().flatten();
            let path = camera_path(name.map(Name::as_str), input.camera);
            let bytes: Vec<u8> = input.image.rgba.iter().flatten().copied().collect();
            log(
                stream,
                &format!("{path}/input"),
                &rerun::Image::from_rgba32(bytes, [input.image.width, input.image.height]),
            );
        }
    }
}

fn record_grasps(recording: Res<Recording>, mut proposed: MessageReader<GraspsProposed>) {
    let Some(stream) = &recording.stream else {
        return;
    };
    for message in proposed.read() {
        let grasps = &message.best;
        // Each grasp as its tool centre, and an arrow back along its approach to where the
        // palm comes from.
        let centres: Vec<[f32; 3]> = grasps
            .iter()
            .map(|(_, g)| g.core.position.to_array())
            .collect();
        let labels: Vec<String> = grasps
            .iter()
            .enumerate()
            .map(|(k, (_, g))| format!("#{k} {:.2}", g.score))
            .collect();
        let approach: Vec<[f32; 3]> = grasps
            .iter()
            .map(|(_, g)| (g.core.rotation.z_axis * 0.08).to_array())
            .collect();
        let origins: Vec<[f32; 3]> = grasps
            .iter()
            .map(|(_, g)| (g.core.position - g.core.rotation.z_axis * 0.08).to_array())
            .collect();
        log(
            stream,
            "world/grasps",
            &rerun::Points3D::new(centres)
                .with_labels(labels)
                .with_radii([0.006]),
        );
        log(
            stream,
            "world/grasps/approach",
            &rerun::Arrows3D::from_vectors(approach).with_origins(origins),
        );
    }
}

/// A pick and place: the tool centre's and the object's paths, and the gripper's pose at every
/// sample on its own `sim_time` timeline (simulated seconds from the run's start).
fn record_trajectory(stream: &RecordingStream, object: &str, placed: &bevy_nerfgrasp::Placed) {
    // Objects turn on both sides between the frames; tools, as cameras, on the world side only.
    let tcp: Vec<Pose> = placed
        .trajectory
        .iter()
        .filter_map(|s| camera_pose(&GlobalTransform::from(s.tcp)).ok())
        .collect();
    let carried: Vec<Pose> = placed
        .trajectory
        .iter()
        .filter_map(|s| object_pose(&GlobalTransform::from(s.object)).ok())
        .collect();
    let strip = |poses: &[Pose]| -> Vec<[f32; 3]> {
        poses.iter().map(|p| p.translation().to_array()).collect()
    };
    log(
        stream,
        "world/gripper/path",
        &rerun::LineStrips3D::new([strip(&tcp)]),
    );
    log(
        stream,
        &format!("{}/path", object_path(object, Entity::PLACEHOLDER)),
        &rerun::LineStrips3D::new([strip(&carried)]),
    );
    for (sample, pose) in placed.trajectory.iter().zip(&tcp) {
        stream.set_duration_secs("sim_time", sample.time);
        // The tool frame as a pose, and its phase as a label on a marker at the tool centre.
        log(stream, "world/gripper", &transform(pose));
        log(
            stream,
            "world/gripper/tool",
            &rerun::Points3D::new([[0.0, 0.0, 0.0]])
                .with_radii([0.01])
                .with_labels([format!("{:?}", sample.phase)]),
        );
    }
    stream.disable_timeline("sim_time");
}

fn record_events(
    recording: Res<Recording>,
    mut fitted: MessageReader<LatentsFitted>,
    mut executed: MessageReader<GraspExecuted>,
    mut errors: MessageReader<NerfgraspError>,
    objects: Query<&NeuralObject>,
) {
    let Some(stream) = &recording.stream else {
        return;
    };
    let name = |e: Entity| {
        objects
            .get(e)
            .map_or_else(|_| e.to_string(), |o| o.name.clone())
    };
    for f in fitted.read() {
        log(stream, "metrics/fit_psnr", &rerun::Scalars::single(f.psnr));
        let names: Vec<String> = f.objects.iter().map(|&e| name(e)).collect();
        log(
            stream,
            "log/fit",
            &rerun::TextLog::new(format!(
                "fitted {}: PSNR {:.2} dB",
                names.join(", "),
                f.psnr
            )),
        );
    }
    for e in executed.read() {
        log(
            stream,
            "metrics/grasp_held",
            &rerun::Scalars::single(if e.held { 1.0 } else { 0.0 }),
        );
        if let Some(score) = e.score {
            log(
                stream,
                "metrics/grasp_score",
                &rerun::Scalars::single(score as f64),
            );
        }
        if let Some(placed) = &e.placed {
            log(
                stream,
                "metrics/placed",
                &rerun::Scalars::single(if placed.placed { 1.0 } else { 0.0 }),
            );
            record_trajectory(stream, &name(e.object), placed);
        }
        let score = e.score.map_or(String::new(), |s| {
            format!(", held in {:.0} % of perturbed trials", 100.0 * s)
        });
        log(
            stream,
            "log/grasp",
            &rerun::TextLog::new(format!(
                "grasp on {}: {}{score}",
                name(e.object),
                if e.held { "held" } else { "dropped" }
            )),
        );
    }
    for e in errors.read() {
        log(
            stream,
            "log/errors",
            &rerun::TextLog::new(e.to_string()).with_level(rerun::TextLogLevel::ERROR),
        );
    }
}
