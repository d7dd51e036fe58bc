//! Fitting latents: `FitLatents` requests become fits on the `AsyncComputeTaskPool` (the core's
//! `train::fit`), and finished fits write the objects' `Latent` and a `LatentsFitted`.

use bevy::prelude::*;
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::train::fit::{FitConfig, FitMode, FitView, fit};

use crate::coords::{object_pose, object_volume};
use crate::model::{NerfgraspModel, held_requests};
use crate::render::NeuralCamera;
use crate::snapshot::{ObjectQuery, core_camera, latent_or_mean, not_a, object_field};
use crate::tasks::{TaskList, none_in};
use crate::{FitLatents, Latent, LatentsFitted, NerfgraspError, NerfgraspSystems};

/// A finished fit: the message and the codes, in its objects' order.
type Fitted = Result<(LatentsFitted, Vec<Vec<f32>>), NerfgraspError>;

/// Fits latents on request. [`crate::NerfgraspPlugin`] adds it.
pub struct FittingPlugin;

impl Plugin for FittingPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TaskList<Fitted>>()
            .add_message::<FitLatents>()
            .add_message::<LatentsFitted>()
            .add_systems(
                PostUpdate,
                (
                    start_fits.in_set(NerfgraspSystems::Start),
                    finish_fits.in_set(NerfgraspSystems::Finish),
                ),
            );
    }
}

/// No fit in flight.
pub(crate) fn is_idle(world: &World) -> bool {
    none_in::<Fitted>(world)
}

fn failed(error: nerfgrasp::Error) -> Fitted {
    Err(NerfgraspError {
        request: "fit latents",
        error,
    })
}

fn start_fits(
    mut requests: MessageReader<FitLatents>,
    mut held: Local<Vec<FitLatents>>,
    objects: ObjectQuery,
    cameras: Query<(&NeuralCamera, &GlobalTransform)>,
    model: Res<NerfgraspModel>,
    mut tasks: ResMut<TaskList<Fitted>>,
) {
    for request in held_requests(&mut requests, &mut held, &model) {
        let prepared = (|| {
            let loaded = model.get()?.clone();
            let mut volumes = Vec::new();
            let mut start = Vec::new();
            for &entity in &request.objects {
                let (_, object, global, volume, latent) = objects
                    .get(entity)
                    .map_err(|_| not_a("neural object", entity))?;
                let pose = object_pose(global).map_err(|e| e.within(&object_field(object)))?;
                volumes.push(PlacedVolume::new(pose, object_volume(&volume.0)));
                start.push(latent_or_mean(latent, &loaded));
            }
            let mut views = Vec::new();
            for image in &request.images {
                let (camera, global) = cameras
                    .get(image.camera)
                    .map_err(|_| not_a("neural camera", image.camera))?;
                views.push(FitView {
                    camera: core_camera(camera, global)?,
                    image: image.image.clone(),
                    mask: image.mask.clone(),
                });
            }
            Ok::<_, nerfgrasp::Error>((loaded, volumes, start, views))
        })();
        tasks.spawn(move || {
            let (loaded, volumes, start, views) = match prepared {
                Ok(p) => p,
                Err(error) => return failed(error),
            };
            let config = FitConfig {
                mode: FitMode::Latent,
                epochs: request.epochs,
                lr_latent: request.lr.unwrap_or(FitConfig::default().lr_latent),
                ..FitConfig::default()
            };
            let outcome = match fit(&loaded.model, &volumes, &start, &views, &config, &|_, _| {
                true
            }) {
                Ok(outcome) => outcome,
                Err(e) => return failed(e),
            };
            Ok((
                LatentsFitted {
                    objects: request.objects,
                    psnr: outcome.psnr.last().copied().unwrap_or(f64::NAN),
                },
                outcome.latents,
            ))
        });
    }
}

/// Finished fits: the codes into the objects' `Latent`s, and the message.
fn finish_fits(
    mut tasks: ResMut<TaskList<Fitted>>,
    mut latents: Query<&mut Latent>,
    mut fitted: MessageWriter<LatentsFitted>,
    mut errors: MessageWriter<NerfgraspError>,
) {
    for done in tasks.finished() {
        match done {
            Ok((message, codes)) => {
                for (&entity, code) in message.objects.iter().zip(codes) {
                    if let Ok(mut latent) = latents.get_mut(entity) {
                        latent.0 = code;
                    }
                }
                fitted.write(message);
            }
            Err(error) => {
                errors.write(error);
            }
        }
    }
}
