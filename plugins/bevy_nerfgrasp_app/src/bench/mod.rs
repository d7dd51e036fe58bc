//! The ECS halves of `nerfgrasp bench`: the render-graph pass (`bench gpu`) and a pick and
//! place stepped by Bevy's schedule (`bench place`). The core's halves are in
//! `nerfgrasp::bench`.

pub mod gpu;
pub mod physics;
