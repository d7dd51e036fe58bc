//! Data: the procedural shoe category, mesh import, the ground-truth renderer, and the
//! datasets written from them.

pub mod dataset;
pub mod falling;
pub mod groundtruth;
pub mod import;
pub mod shoes;
pub mod truth;
pub mod views;
