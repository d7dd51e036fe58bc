//! Commands that look at the scene or write it out: photographs of the truth, fits from them,
//! neural renders, scores against the truth, 3D exports and saved scenes.

use std::path::Path;

use bevy::prelude::*;
use nerfgrasp::eval::{RenderedView, Scorer, TruthView, ViewPair};
use nerfgrasp::field::cpu::CpuDecoder;
use nerfgrasp::occupancy::{DensityGrid, SURFACE_DENSITY};
use nerfgrasp::raytrace::PlacedVolume;
use nerfgrasp::render::image::DEPTH_MIN_OPACITY;
use nerfgrasp::train::data::TargetImage;
use nerfgrasp::train::fit::FitConfig;
use nerfgrasp::{Error, Result};

use super::super::format::ExportKind;
use super::super::session::{Photograph, input_path, over_white};
use super::{PHOTO_SPP, Runner, Step, step};
use bevy_nerfgrasp::CameraImage;

impl Runner {
    pub(super) fn take_photograph(&mut self, camera: &str, file: &str) -> Result<Step> {
        let entity = self.names.camera(camera)?;
        let (objects, width, height) = self.shoot(entity, Some(&self.out.join(file)))?;
        Ok(step(
            format!("{camera}: {objects} objects, {width}×{height}"),
            vec![file.into()],
        ))
    }

    /// Photograph the true objects and the table from `camera`, save it at `path` (if any)
    /// and keep it as the camera's latest, which `Fit` fits; the number of objects
    /// photographed, and the image's width and height.
    pub(super) fn shoot(
        &mut self,
        camera: Entity,
        path: Option<&Path>,
    ) -> Result<(usize, u32, u32)> {
        let (image, objects) = self.session.photograph(camera, true, PHOTO_SPP)?;
        let rgba = image.rgba8();
        if let Some(path) = path {
            save_rgba(path, image.width, image.height, &rgba)?;
        }
        let photograph = Photograph {
            image: TargetImage {
                width: image.width,
                height: image.height,
                rgba,
            },
            objects: image
                .instance
                .iter()
                .map(|&k| {
                    (k as usize)
                        .checked_sub(1)
                        .and_then(|i| objects.get(i).copied())
                })
                .collect(),
        };
        self.session.photographs.retain(|(c, _)| *c != camera);
        self.session.photographs.push((camera, photograph));
        Ok((objects.len(), image.width, image.height))
    }

    pub(super) fn fit(
        &mut self,
        camera: &str,
        objects: &[String],
        image: Option<&Path>,
        epochs: Option<usize>,
    ) -> Result<Step> {
        let camera_entity = self.names.camera(camera)?;
        let entities: Vec<Entity> = objects
            .iter()
            .map(|o| self.names.object(o))
            .collect::<Result<_>>()?;
        let epochs = self
            .overrides
            .epochs
            .or(epochs)
            .unwrap_or(FitConfig::default().epochs);
        let psnr = match image {
            Some(file) => {
                let file = input_path(&self.script_dir, file);
                let target = TargetImage::load(&file)?;
                target.check_camera(&self.session.camera(camera_entity)?, &file)?;
                self.session.fit(
                    entities,
                    vec![CameraImage {
                        camera: camera_entity,
                        image: target,
                        mask: None,
                    }],
                    epochs,
                    None,
                )?
            }
            None => self.fit_photographed(camera_entity, entities, epochs, None)?,
        };
        Ok(step(
            format!(
                "{} objects from {camera}, {epochs} epochs: PSNR {psnr:.2} dB on their pixels",
                objects.len()
            ),
            vec![],
        ))
    }

    /// Fit `objects` from the camera's latest photograph, masked to their pixels, at latent
    /// learning rate `lr` (`None`: the default fit's); the PSNR.
    pub(super) fn fit_photographed(
        &mut self,
        camera: Entity,
        objects: Vec<Entity>,
        epochs: usize,
        lr: Option<f32>,
    ) -> Result<f64> {
        let (_, photo) = self
            .session
            .photographs
            .iter()
            .find(|(c, _)| *c == camera)
            .ok_or_else(|| {
                let name = self.names.camera_name(camera);
                Error::invalid("camera", format!("\"{name}\" has no photograph"))
            })?;
        // Pixels of the fitted objects are 1..=n, in the request's order; the rest 0.
        let mask = photo
            .objects
            .iter()
            .map(|o| {
                o.and_then(|e| objects.iter().position(|&x| x == e))
                    .map_or(0, |k| k as u8 + 1)
            })
            .collect();
        let image = photo.image.clone();
        self.session.fit(
            objects,
            vec![CameraImage {
                camera,
                image,
                mask: Some(mask),
            }],
            epochs,
            lr,
        )
    }

    pub(super) fn render(
        &mut self,
        camera: &str,
        rgb: &str,
        depth: Option<&str>,
        shadows: bool,
    ) -> Result<Step> {
        let shadows = shadows.then(bevy_nerfgrasp::CameraShadows::default);
        let image = self.session.render(self.names.camera(camera)?, shadows)?;
        // The colour and depth of one view, or neither.
        let mut outputs = nerfgrasp::io::OutputSet::new();
        let path = self.out.join(rgb);
        outputs.write_bytes(&path, &image.rgb_png(&path)?)?;
        let mut files = vec![rgb.to_string()];
        if let Some(depth) = depth {
            let path = self.out.join(depth);
            outputs.write_bytes(&path, &image.depth_png(&path)?)?;
            files.push(depth.to_string());
        }
        outputs.commit()?;
        Ok(step(
            format!("{camera}: {}×{}", image.width, image.height),
            files,
        ))
    }

    pub(super) fn score(&mut self, camera: &str, truth_file: Option<&str>) -> Result<Step> {
        let entity = self.names.camera(camera)?;
        let render = self.session.render(entity, None)?;
        let (photo, _) = self.session.photograph(entity, false, PHOTO_SPP)?;
        let truth = over_white(&photo);
        let mut files = Vec::new();
        if let Some(file) = truth_file {
            truth.save(self.out.join(file))?;
            files.push(file.to_string());
        }
        if self.scorer.is_none() {
            self.scorer = Some(Scorer::new()?);
        }
        let pair = ViewPair {
            rendered: RenderedView {
                image: nerfgrasp::metrics::RgbImage::new(render.width, render.height, render.rgb),
                opacity: render.opacity,
            },
            truth: TruthView {
                object: photo.rgba.iter().map(|p| p[3] >= 0.5).collect(),
                image: truth,
            },
        };
        let metrics = self.scorer.as_ref().expect("made above").score(&[pair])?;
        let lpips = metrics
            .lpips
            .map_or("n/a (no LPIPS weights)".into(), |l| format!("{l:.3}"));
        let mut done = step(
            format!(
                "{camera}: PSNR {:.2} dB, SSIM {:.3}, LPIPS {lpips}",
                metrics.psnr, metrics.ssim
            ),
            files,
        );
        done.metrics = Some(metrics);
        Ok(done)
    }

    pub(super) fn export(&mut self, kind: &ExportKind, file: &str) -> Result<Step> {
        let path = self.out.join(file);
        if matches!(kind, ExportKind::Mesh { .. }) {
            nerfgrasp::export::check_mesh_path(&path)?;
        }
        let (_, scene) = self.session.scene()?;
        let model = self
            .session
            .app
            .world()
            .resource::<bevy_nerfgrasp::NerfgraspModel>()
            .get()?
            .model
            .clone();
        let decoder = CpuDecoder::new(&model.params);
        let field = decoder.for_scene(&scene)?;
        let grid = |resolution: usize| {
            let resolution = self
                .overrides
                .grasp_grid
                .map_or(resolution, |r| r.min(resolution));
            DensityGrid::sample(&PlacedVolume::of_scene(&scene), &field, resolution)
        };
        let detail = match kind {
            ExportKind::Mesh { resolution } => {
                let mesh = grid(*resolution)?.mesh(SURFACE_DENSITY);
                nerfgrasp::export::save_mesh(&path, &mesh)?;
                format!(
                    "{} vertices, {} triangles",
                    mesh.positions.len(),
                    mesh.triangles.len()
                )
            }
            ExportKind::Voxels { resolution } => {
                let info =
                    nerfgrasp::export::save_voxels(&path, &grid(*resolution)?, SURFACE_DENSITY)?;
                format!("{:?} voxels of {:.1} mm", info.shape, info.spacing * 1000.0)
            }
            ExportKind::Points { camera } => {
                let entity = self.names.camera(camera)?;
                let image = self.session.render(entity, None)?;
                let points = nerfgrasp::export::points_from_depth(
                    &self.session.camera(entity)?,
                    &image,
                    DEPTH_MIN_OPACITY,
                );
                nerfgrasp::export::save_ply_points(&path, &points)?;
                format!("{} points seen from {camera}", points.len())
            }
        };
        Ok(step(detail, vec![file.into()]))
    }

    pub(super) fn save(&mut self, file: &str) -> Result<Step> {
        let (_, scene) = self.session.scene()?;
        scene.save(self.out.join(file))?;
        Ok(step(
            format!("{} objects", scene.objects.len()),
            vec![file.to_string()],
        ))
    }
}

/// An RGBA8 image as PNG, atomically.
fn save_rgba(path: &Path, width: u32, height: u32, rgba: &[[u8; 4]]) -> Result<()> {
    let rgb: Vec<[f32; 3]> = rgba
        .iter()
        .map(|p| std::array::from_fn(|k| p[k] as f32 / 255.0))
        .collect();
    nerfgrasp::metrics::RgbImage::new(width, height, rgb).save(path)
}
