//! Neural renders for cameras: an entity with `NeuralCamera` gets a `NeuralFrame` (colour,
//! depth and opacity of every neural object, over white), rendered again whenever the camera
//! or any object moves or changes. This is the CPU path: the core renderer, run on the
//! `AsyncComputeTaskPool`. With `shadows` the objects shadow each other, a table and the bin's
//! walls, which are drawn too.

use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use nerfgrasp::camera::Intrinsics;
use nerfgrasp::render::RenderedImage;
use nerfgrasp::render::scenery::SolidBox;

use crate::coords::body_pose;
use crate::physics::BinWall;
use crate::reflect_core::IntrinsicsReflect;

/// A camera whose view of the neural objects is rendered. Its pose is its `Transform`
/// (looking down its −Z, as Bevy's cameras do).
#[derive(Component, Clone, Copy, Debug, Reflect)]
#[reflect(Component, Debug)]
#[require(Transform)]
pub struct NeuralCamera {
    /// The pinhole model, in pixels.
    #[reflect(remote = IntrinsicsReflect)]
    pub intrinsics: Intrinsics,
    /// Samples per ray.
    pub samples_per_ray: usize,
    /// Shadows between the neural objects and on a table, with this light.
    pub shadows: Option<CameraShadows>,
}

/// A directional light and, optionally, a table that receives the objects' shadows (Bevy's
/// world frame).
#[derive(Clone, Copy, Debug, PartialEq, Reflect)]
#[reflect(Debug, PartialEq)]
pub struct CameraShadows {
    /// Unit vector toward the light.
    pub to_light: Vec3,
    /// Share of the light that reaches shadowed surfaces.
    pub ambient: f32,
    /// The table's height (world Y) and colour.
    pub table: Option<(f32, [f32; 3])>,
}

impl Default for CameraShadows {
    /// The datasets' light (as the ground-truth renderer lights them) and the table at y = 0.
    fn default() -> Self {
        let light = nerfgrasp::data::groundtruth::Lighting::default();
        CameraShadows {
            to_light: crate::coords::from_core_point(light.to_light),
            ambient: light.ambient,
            table: Some((0.0, nerfgrasp::data::falling::GROUND_COLOR)),
        }
    }
}

impl CameraShadows {
    /// The same in the core's frame.
    pub(crate) fn to_core(self) -> nerfgrasp::render::shadow::Shadows {
        use nerfgrasp::data::groundtruth::{Ground, Lighting};
        nerfgrasp::render::shadow::Shadows {
            lighting: Lighting {
                to_light: crate::coords::to_core_point(self.to_light).normalize(),
                ambient: self.ambient,
            },
            ground: self.table.map(|(height, color)| Ground { height, color }),
        }
    }
}

impl NeuralCamera {
    /// A square camera of `size` pixels and the datasets' horizontal field of view.
    pub fn square(size: u32) -> nerfgrasp::Result<Self> {
        Ok(NeuralCamera {
            intrinsics: Intrinsics::from_fov_x(size, size, 0.6911)?,
            samples_per_ray: 64,
            shadows: None,
        })
    }
}

/// The latest render of a `NeuralCamera`.
#[derive(Component, Clone, Debug)]
pub struct NeuralFrame(pub RenderedImage);

/// The solid scenery that CPU renders with shadows draw beside the neural objects: the bin's
/// walls. (The GPU path composites them as Bevy meshes.)
#[derive(SystemParam)]
pub(crate) struct Scenery<'w, 's> {
    walls: Query<'w, 's, (Ref<'static, GlobalTransform>, &'static BinWall)>,
    removed: RemovedComponents<'w, 's, BinWall>,
}

impl Scenery<'_, '_> {
    /// Whether a wall went up, moved or came down since the last call.
    pub(crate) fn changed(&mut self) -> bool {
        let removed = self.removed.read().count() > 0;
        removed || self.walls.iter().any(|(global, _)| global.is_changed())
    }

    /// The walls as the core's boxes, in its frame.
    pub(crate) fn boxes(&self) -> nerfgrasp::Result<Vec<SolidBox>> {
        self.walls
            .iter()
            .map(|(global, wall)| {
                let (_, rotation, translation) = global.to_scale_rotation_translation();
                Ok(SolidBox {
                    pose: body_pose(rotation, translation)?,
                    half_extents: wall.half_extents,
                    color: nerfgrasp::data::truth::BIN_COLOR,
                })
            })
            .collect()
    }
}
