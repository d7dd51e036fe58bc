//! What training and fitting consume: target images, the pixels of a view whose rays cross the
//! objects' volumes, and batches of rays with their samples placed.

use std::collections::{HashMap, VecDeque};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use crate::camera::{Camera, Frame, Rays, Transforms};
use crate::data::dataset::{ObjectRecord, object_dir};
use crate::error::{Error, Result};
use crate::field::cpu::backward::TrainRays;
use crate::grasp::Grasp;
use crate::grasp::annotate::GraspFile;
use crate::raymarch::Placement;
use crate::raymarch::sample_range;
use crate::raytrace::PlacedVolume;
use crate::render::rounds::{self, MarchedRays, MarchedSamples, gather};
use crate::render::{PlacedSamples, place_samples};
use crate::rng::Rng;

/// An RGBA image, 8 bits per channel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixels, row-major from the top row; alpha not premultiplied.
    pub rgba: Vec<[u8; 4]>,
}

/// An instance mask PNG (0 = no object, k = object k), checked against its camera.
pub fn load_mask(path: &Path, camera: &Camera) -> Result<Vec<u8>> {
    let image = crate::io::open_image(path)?.to_luma8();
    let k = camera.intrinsics;
    if image.dimensions() != (k.width, k.height) {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: format!(
                "mask is {}×{} but its camera is {}×{}",
                image.width(),
                image.height(),
                k.width,
                k.height
            ),
        });
    }
    Ok(image.into_raw())
}

impl TargetImage {
    /// Load a PNG (RGB images count as fully opaque).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        // The header's size is checked against the image caps before decoding.
        let image = crate::io::open_image(path)?.to_rgba8();
        Ok(TargetImage {
            width: image.width(),
            height: image.height(),
            rgba: image.pixels().map(|p| p.0).collect(),
        })
    }

    /// Refuse an image whose size is not the camera's.
    pub fn check_camera(&self, camera: &Camera, path: &Path) -> Result<()> {
        let k = camera.intrinsics;
        if (self.width, self.height) != (k.width, k.height) {
            return Err(Error::Image {
                path: path.to_path_buf(),
                message: format!(
                    "image is {}×{} but its camera is {}×{}",
                    self.width, self.height, k.width, k.height
                ),
            });
        }
        Ok(())
    }

    /// Colour of pixel `i` composited over `background`.
    pub fn over(&self, i: usize, background: [f32; 3]) -> [f32; 3] {
        let p = self.rgba[i];
        let a = p[3] as f32 / 255.0;
        std::array::from_fn(|k| p[k] as f32 / 255.0 * a + background[k] * (1.0 - a))
    }
}

/// The rectangle of pixels that can see `volumes` (their box corners projected), or the
/// whole image when a corner is behind the camera.
pub fn pixel_rectangle(camera: &Camera, volumes: &[PlacedVolume]) -> (u32, u32, u32, u32) {
    let k = camera.intrinsics;
    let to_camera = camera.camera_to_world.inverse();
    let (mut x0, mut y0, mut x1, mut y1) = (
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    );
    for v in volumes {
        let h = v.volume.bounding_half_extents();
        let to_world = v.world_to_object.inverse();
        for c in 0..8 {
            let corner = Vec3::new(
                if c & 1 == 0 { -h.x } else { h.x },
                if c & 2 == 0 { -h.y } else { h.y },
                if c & 4 == 0 { -h.z } else { h.z },
            );
            let p = to_camera.transform_point(to_world.transform_point(corner));
            if p.z >= -1e-4 {
                return (0, 0, k.width, k.height);
            }
            let (x, y) = (k.fx * p.x / -p.z + k.cx, -k.fy * p.y / -p.z + k.cy);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    let clamp = |v: f32, hi: u32| (v.max(0.0) as u32).min(hi);
    (
        clamp(x0.floor(), k.width),
        clamp(y0.floor(), k.height),
        clamp(x1.ceil() + 1.0, k.width),
        clamp(y1.ceil() + 1.0, k.height),
    )
}

/// Pixels (row-major indices) whose rays hit any of `volumes`.
pub fn pixels_hitting(camera: &Camera, volumes: &[PlacedVolume]) -> Vec<usize> {
    let (x0, y0, x1, y1) = pixel_rectangle(camera, volumes);
    let w = camera.intrinsics.width as usize;
    let mut out = Vec::new();
    for y in y0..y1 {
        for x in x0..x1 {
            let (o, d) = camera.pixel_ray(x, y);
            if volumes.iter().any(|v| v.intersect(o, d).is_some()) {
                out.push(y as usize * w + x as usize);
            }
        }
    }
    out
}

/// A batch of rays with samples placed in their objects' frames, and a target and background
/// colour per ray; `volume` holds latent indices.
#[derive(Clone, Debug, Default)]
pub struct RayBatch {
    /// Samples per ray of a full ray (the most after [`RayBatch::retain`]).
    pub samples_per_ray: usize,
    /// Where each ray's samples start once some were left out ([`RayBatch::retain`]), with
    /// the end as the last entry; `None` while every ray has `samples_per_ray`.
    pub starts: Option<Vec<usize>>,
    /// Latent index of each sample.
    pub volume: Vec<u32>,
    /// Each sample's position in its object frame, metres.
    pub position: Vec<Vec3>,
    /// Each sample's unit view direction in its object frame.
    pub direction: Vec<Vec3>,
    /// Each sample's depth along its ray, metres.
    pub t: Vec<f32>,
    /// Each sample's stratum width along its ray, metres.
    pub delta: Vec<f32>,
    /// Target colour of each ray, RGB in [0, 1].
    pub target: Vec<[f32; 3]>,
    /// Background colour of each ray, RGB in [0, 1].
    pub background: Vec<[f32; 3]>,
}

impl RayBatch {
    /// The number of rays.
    pub fn num_rays(&self) -> usize {
        self.target.len()
    }

    /// The sample range of ray `r`.
    pub fn ray(&self, r: usize) -> Range<usize> {
        sample_range(self.starts.as_deref(), self.samples_per_ray, r)
    }

    /// An empty batch of rays with `samples_per_ray` samples each.
    pub fn new(samples_per_ray: usize) -> Self {
        RayBatch {
            samples_per_ray,
            ..Default::default()
        }
    }

    /// An empty batch with room for `rays` full rays, so that filling it does not grow (and
    /// copy) its arrays a step at a time.
    pub fn with_capacity(samples_per_ray: usize, rays: usize) -> Self {
        let samples = samples_per_ray.saturating_mul(rays);
        RayBatch {
            samples_per_ray,
            starts: None,
            volume: Vec::with_capacity(samples),
            position: Vec::with_capacity(samples),
            direction: Vec::with_capacity(samples),
            t: Vec::with_capacity(samples),
            delta: Vec::with_capacity(samples),
            target: Vec::with_capacity(rays),
            background: Vec::with_capacity(rays),
        }
    }

    /// Add `rays` against `volumes` (volume `i` uses latent `latent_of[i]`); rays that miss
    /// every volume are dropped with their targets.
    pub fn push(
        &mut self,
        rays: &Rays,
        targets: &[[f32; 3]],
        backgrounds: &[[f32; 3]],
        volumes: &[PlacedVolume],
        latent_of: &[u32],
        placement: &mut Placement,
    ) {
        let placed = place_samples(rays, volumes, self.samples_per_ray, placement);
        self.push_placed(placed, targets, backgrounds, latent_of);
    }

    /// Add rays already placed ([`place_samples`] with this batch's samples per ray) with the
    /// targets and backgrounds of the rays they were placed from.
    pub fn push_placed(
        &mut self,
        placed: PlacedSamples,
        targets: &[[f32; 3]],
        backgrounds: &[[f32; 3]],
        latent_of: &[u32],
    ) {
        debug_assert!(self.starts.is_none(), "push onto a retained batch");
        self.volume
            .extend(placed.samples.volume.iter().map(|&v| latent_of[v as usize]));
        self.position.extend(placed.positions);
        self.direction.extend(placed.directions);
        self.t.extend(placed.samples.t);
        self.delta.extend(placed.samples.delta);
        self.target.extend(placed.rays.iter().map(|&r| targets[r]));
        self.background
            .extend(placed.rays.iter().map(|&r| backgrounds[r]));
    }

    /// The batch with only the samples `keep` marks (one flag per sample), every ray kept (a
    /// ray left with no sample shows its background).
    pub fn retain(&self, keep: &[bool]) -> RayBatch {
        let rays = (0..self.num_rays()).map(|r| self.ray(r));
        let (kept, starts) = rounds::kept_samples(rays, keep);
        RayBatch {
            samples_per_ray: self.samples_per_ray,
            starts: Some(starts),
            volume: gather(&self.volume, &kept),
            position: gather(&self.position, &kept),
            direction: gather(&self.direction, &kept),
            t: gather(&self.t, &kept),
            delta: gather(&self.delta, &kept),
            target: self.target.clone(),
            background: self.background.clone(),
        }
    }

    /// The batch as the CPU kernel's backward pass takes it.
    pub fn train_rays(&self) -> TrainRays<'_> {
        TrainRays {
            samples_per_ray: self.samples_per_ray,
            starts: self.starts.as_deref(),
            volume: &self.volume,
            position: &self.position,
            direction: &self.direction,
            t: &self.t,
            delta: &self.delta,
            target: &self.target,
            background: &self.background,
        }
    }
}

impl MarchedRays for RayBatch {
    fn sample_ranges(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        (0..self.num_rays()).map(|r| self.ray(r))
    }

    fn samples(&self) -> MarchedSamples<'_> {
        MarchedSamples {
            volume: &self.volume,
            position: &self.position,
            delta: &self.delta,
        }
    }
}

/// A training object of a dataset: its views and grasp labels.
#[derive(Clone, Debug)]
pub struct TrainObject {
    /// The object's id.
    pub id: String,
    /// The object's folder (`objects/<id>`).
    pub dir: PathBuf,
    /// Its `object.json`.
    pub record: ObjectRecord,
    /// Its views, from `transforms.json`.
    pub frames: Vec<Frame>,
    /// Its grasp labels, object frame (empty when not loaded).
    pub grasps: Vec<Grasp>,
}

impl TrainObject {
    /// Load an object's views, and its grasp labels when `grasps` is set (then they must exist).
    pub fn load(dataset: &Path, id: &str, grasps: bool) -> Result<Self> {
        let dir = object_dir(dataset, id);
        let record: ObjectRecord = crate::io::load_json(dir.join("object.json"))?;
        let frames = Transforms::load(dir.join("transforms.json"))?.frames;
        let grasps = if grasps {
            let path = dir.join("grasps.json");
            if !path.exists() {
                return Err(Error::invalid(
                    "grasps.json",
                    format!(
                        "{} is missing: label the dataset first (`nerfgrasp grasps annotate`), or train without grasps",
                        path.display()
                    ),
                ));
            }
            let file = GraspFile::load(&path)?;
            if !file.settings.current_physics() {
                return Err(Error::invalid(
                    "settings.physics",
                    format!(
                        "was simulated in physics {}, this build's is {}: label it again (`nerfgrasp grasps annotate`)",
                        file.settings.physics,
                        crate::physics::PHYSICS_VERSION
                    ),
                )
                .in_file(&path));
            }
            file.grasps
        } else {
            Vec::new()
        };
        Ok(TrainObject {
            id: id.to_string(),
            dir,
            record,
            frames,
            grasps,
        })
    }

    /// The object's volume at the origin (the dataset's views are in its frame).
    pub fn placed(&self) -> PlacedVolume {
        PlacedVolume::new(crate::pose::Pose::IDENTITY, self.record.volume)
    }
}

/// A decoded view and the pixels that see its object.
pub struct CachedView {
    /// The decoded image.
    pub image: TargetImage,
    /// Row-major indices of the pixels whose rays meet the object's volume.
    pub pixels: Vec<usize>,
}

/// Decoded views, the oldest dropped first once `capacity` are held.
pub struct ViewCache {
    capacity: usize,
    map: HashMap<(usize, usize), Arc<CachedView>>,
    order: VecDeque<(usize, usize)>,
}

/// Memory the view cache of a pre-training run may hold: 2 GiB, every view of a dataset of
/// 200 objects at 50 views of 128² (about 1.3 GB at the most).
pub const VIEW_CACHE_BYTES: usize = 2 << 30;

impl ViewCache {
    /// An empty cache of at most `capacity` views.
    pub fn new(capacity: usize) -> Self {
        ViewCache {
            capacity,
            map: HashMap::new(),
            order: VecDeque::new(),
        }
    }

    /// An empty cache of as many of `objects`' views as fit [`VIEW_CACHE_BYTES`], each costed
    /// at the largest view's worst case (RGBA and every pixel's index).
    pub fn for_objects(objects: &[TrainObject]) -> Self {
        let largest = objects
            .iter()
            .flat_map(|o| &o.frames)
            .map(|f| f.camera.intrinsics.width as usize * f.camera.intrinsics.height as usize)
            .max()
            .unwrap_or(1);
        let per_view = largest
            .saturating_mul(4 + std::mem::size_of::<usize>())
            .max(1);
        Self::new((VIEW_CACHE_BYTES / per_view).max(1))
    }

    /// How many views it keeps.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Load `views` (object, view) that are not yet cached, in parallel, keeping them in the
    /// given order as far as the capacity allows; the first failure is returned.
    pub fn preload(&mut self, objects: &[TrainObject], views: &[(usize, usize)]) -> Result<()> {
        // Each missing view once, though a step may draw one twice.
        let mut missing: Vec<(usize, usize)> = Vec::new();
        for key in views {
            if !self.map.contains_key(key) && !missing.contains(key) {
                missing.push(*key);
            }
        }
        let loaded: Vec<CachedView> = missing
            .par_iter()
            .map(|&(object, view)| load_view(objects, object, view))
            .collect::<Result<_>>()?;
        for (key, view) in missing.into_iter().zip(loaded) {
            self.insert(key, Arc::new(view));
        }
        Ok(())
    }

    /// View `view` of object `object`, loaded and checked against its camera if not cached.
    pub fn get(
        &mut self,
        objects: &[TrainObject],
        object: usize,
        view: usize,
    ) -> Result<Arc<CachedView>> {
        if let Some(v) = self.map.get(&(object, view)) {
            return Ok(v.clone());
        }
        let cached = Arc::new(load_view(objects, object, view)?);
        self.insert((object, view), cached.clone());
        Ok(cached)
    }

    fn insert(&mut self, key: (usize, usize), view: Arc<CachedView>) {
        if self.map.len() >= self.capacity
            && let Some(old) = self.order.pop_front()
        {
            self.map.remove(&old);
        }
        self.map.insert(key, view);
        self.order.push_back(key);
    }
}

/// View `view` of object `object` decoded, checked against its camera, with the pixels that
/// see the object.
fn load_view(objects: &[TrainObject], object: usize, view: usize) -> Result<CachedView> {
    let o = &objects[object];
    let frame = &o.frames[view];
    let path = Transforms::image_path(&o.dir, &frame.file_path);
    let image = TargetImage::load(&path)?;
    image.check_camera(&frame.camera, &path)?;
    let pixels = pixels_hitting(&frame.camera, &[o.placed()]);
    Ok(CachedView { image, pixels })
}

/// The background of a training ray.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// White, as the dataset's images are shown: an object may then be see-through where it
    /// is white or pale at no cost, and its renders on a table show the table through it.
    #[default]
    White,
    /// A uniformly random colour per ray (instant-ngp's trick): any transparency over an
    /// object's pixels, or opacity beside it, costs error, so the density learns the silhouette
    /// and surfaces turn opaque, which also lets a render stop at them.
    Random,
}

impl Background {
    /// The colour of one ray's background.
    pub fn draw(self, rng: &mut Rng) -> [f32; 3] {
        match self {
            Background::White => [1.0; 3],
            Background::Random => [rng.next_f32(), rng.next_f32(), rng.next_f32()],
        }
    }
}

/// `count` pixels drawn with replacement from `pixels`, with their rays, a background for each
/// and their target colours over it.
pub fn sample_pixels(
    camera: &Camera,
    view: &CachedView,
    count: usize,
    background: Background,
    rng: &mut Rng,
) -> (Rays, Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let chosen: Vec<usize> = (0..count)
        .map(|_| view.pixels[rng.below(view.pixels.len())])
        .collect();
    let rays = camera.rays_for_pixels(chosen.iter().copied());
    let backgrounds: Vec<[f32; 3]> = chosen.iter().map(|_| background.draw(rng)).collect();
    let targets = chosen
        .iter()
        .zip(&backgrounds)
        .map(|(&i, &b)| view.image.over(i, b))
        .collect();
    (rays, targets, backgrounds)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{FieldQuery, RadianceField};
    use crate::render::occupancy_grid::density_at;
    use crate::render::rounds::TERMINATION_ROUND;

    /// σ rising along x and different for each volume, so rays end at different depths.
    struct Ramp;

    impl RadianceField for Ramp {
        fn query(&self, query: &FieldQuery, sigma: &mut [f32], rgb: &mut [[f32; 3]]) {
            for (k, p) in query.position.iter().enumerate() {
                sigma[k] = (p.x * 40.0 * (1.0 + query.volume[k] as f32)).max(0.0);
                rgb[k] = [0.5; 3];
            }
        }
    }

    /// Rounds leave out exactly what one pass over every kept sample does, on rays that end
    /// in the first round, in a later one and never, with samples already left out between.
    #[test]
    fn termination_in_rounds_matches_one_pass() {
        let samples = 3 * TERMINATION_ROUND + 5;
        let mut batch = RayBatch::new(samples);
        let mut rng = Rng::new(3);
        for ray in 0..40 {
            for s in 0..samples {
                batch.volume.push((ray % 3) as u32);
                let x = s as f32 / samples as f32 * (ray as f32 / 10.0) - 0.3;
                batch.position.push(Vec3::new(x, 0.0, 0.0));
                batch.direction.push(Vec3::X);
                batch.t.push(s as f32 * 0.01);
                batch.delta.push(0.01);
            }
            batch.target.push([0.0; 3]);
            batch.background.push([1.0; 3]);
        }
        let occupied: Vec<bool> = (0..batch.volume.len())
            .map(|_| rng.uniform(0.0, 1.0) > 0.3)
            .collect();
        for termination in [1e-3, 0.1, 0.9] {
            let mut rounds = occupied.clone();
            let decoded = batch.terminate(&mut rounds, &Ramp, termination);
            let sigma = density_at(&Ramp, &batch.volume, &batch.position);
            let mut one_pass = occupied.clone();
            for r in 0..batch.num_rays() {
                let mut transmittance = 1.0f32;
                for i in batch.ray(r).filter(|&i| occupied[i]) {
                    if transmittance < termination {
                        one_pass[i] = false;
                    } else {
                        transmittance *= (-sigma[i] * batch.delta[i]).exp();
                    }
                }
            }
            assert_eq!(rounds, one_pass, "termination {termination}");
            let left = rounds.iter().filter(|&&k| k).count();
            let occupied = occupied.iter().filter(|&&k| k).count();
            assert!(left < occupied, "nothing ended at {termination}");
            // No more than a round past each ray's end is decoded, and less than everything.
            assert!(decoded < occupied, "{decoded} of {occupied} decoded");
            assert!(decoded <= left + batch.num_rays() * TERMINATION_ROUND);
        }
    }
}
