//! The plugin's system sets: a leaf, so that every sub-plugin can put its systems in them.

use bevy::prelude::*;

/// The plugin's systems, in `PostUpdate` after transform propagation, so that requests see
/// this frame's poses: requests start work, then finished work lands.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum NerfgraspSystems {
    /// Settle the model's loading.
    Load,
    /// Read requests and start tasks.
    Start,
    /// Collect finished tasks into components and messages.
    Finish,
}
