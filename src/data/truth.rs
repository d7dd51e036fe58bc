//! An object's true shape, where a simulation has one: its mesh for the ground-truth renderer
//! and its convex parts for physics. Scene scripts use it to photograph a scene, drop objects
//! onto the table, score neural renders against the truth and execute grasps on real shapes.

use std::path::Path;
use std::sync::Arc;

use rapier3d::prelude::SharedShape;

use crate::camera::Camera;
use crate::data::dataset::{centre_and_box, load_object, object_dir, shoe_params};
use crate::data::groundtruth::{Ground, GtImage, GtScene, Instance, Lighting};
use crate::data::shoes::{SHOE_CELL, Shoe};
use crate::error::Result;
use crate::grasp::pick_place::Bin;
use crate::mesh::TriMesh;
use crate::physics::collider::{ConvexParts, Decomposition};
use crate::pose::Pose;
use crate::scene::Volume;

/// A true object in its own frame (Z-up, centred on its bounding box).
#[derive(Clone)]
pub struct TrueObject {
    /// The mesh in the object frame, metres.
    pub mesh: Arc<TriMesh>,
    /// The bounding box with the datasets' margin: the volume its neural field fills.
    pub volume: Volume,
    /// For the ray tracer (the mesh at the origin).
    pub instance: Instance,
    /// Collider for drops and grasp trials.
    pub shape: SharedShape,
}

impl TrueObject {
    /// Shoe `index` of the procedural generator's `seed`: the same shoe `dataset shoes --seed`
    /// writes as `shoe_<index>`.
    pub fn generated_shoe(seed: u64, index: usize) -> Result<Self> {
        let mut mesh = Shoe::new(shoe_params(seed, index)).mesh(SHOE_CELL);
        let (volume, _) = centre_and_box(&mut mesh)?;
        let parts = ConvexParts::decompose(&mesh, Decomposition::default())?;
        Ok(Self::new(mesh, volume, parts.shape()?))
    }

    /// Object `id` of a dataset, with its recorded volume (convex parts cached beside it).
    pub fn from_dataset(dataset: &Path, id: &str) -> Result<Self> {
        let (record, mesh) = load_object(dataset, id)?;
        let parts = ConvexParts::cached(&object_dir(dataset, id), &mesh, Decomposition::default())?;
        Ok(Self::new(mesh, record.volume, parts.shape()?))
    }

    /// A box of one colour: its volume is the box itself and its collider is exact, so the
    /// scenes and tests built from boxes have nothing between truth and physics.
    pub fn cuboid(half_extents: glam::Vec3, color: [f32; 3]) -> Result<Self> {
        let volume = Volume::cuboid(half_extents)?;
        let mut mesh = crate::mesh::cuboid(half_extents);
        mesh.colors = Some(vec![color; mesh.positions.len()]);
        let shape = SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z);
        Ok(Self::new(mesh, volume, shape))
    }

    fn new(mesh: TriMesh, volume: Volume, shape: SharedShape) -> Self {
        let mesh = Arc::new(mesh);
        TrueObject {
            instance: Instance::new(mesh.clone(), Pose::IDENTITY),
            mesh,
            volume,
            shape,
        }
    }
}

/// A bin's walls as ray-tracer instances, standing on the table `z = table`.
pub fn bin_instances(bin: &Bin, table: f32) -> Vec<Instance> {
    bin.walls(table)
        .into_iter()
        .map(|(pose, half)| {
            let mut wall = crate::mesh::cuboid(half);
            wall.colors = Some(vec![BIN_COLOR; wall.positions.len()]);
            Instance::new(Arc::new(wall), pose)
        })
        .collect()
}

/// A plastic-crate blue.
pub const BIN_COLOR: [f32; 3] = [0.2, 0.35, 0.6];

/// Ray-trace true objects at their poses, then `scenery` (a bin's walls, say), with an
/// optional table that receives shadows: what a camera in the simulation sees. Instance `k`
/// of the image is `objects[k - 1]` for `k` up to `objects.len()`, then the scenery.
pub fn photograph(
    objects: &[(&TrueObject, Pose)],
    scenery: &[Instance],
    ground: Option<Ground>,
    camera: &Camera,
    spp: u32,
) -> GtImage {
    GtScene {
        instances: objects
            .iter()
            .map(|(o, pose)| o.instance.placed(*pose))
            .chain(scenery.iter().cloned())
            .collect(),
        ground,
        lighting: Lighting::default(),
    }
    .render(camera, spp)
}
