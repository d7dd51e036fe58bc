//! Scripted scene-editing sessions: a RON script names objects (generated, from a dataset, or
//! saved), cameras, and commands (drop, photograph, fit, move, duplicate, swap latents, render,
//! score against the truth, export, propose and execute grasps, save). `run_file` checks the
//! whole script first, then runs it headless through the plugin.

mod check;
mod format;
mod runner;
mod session;

use std::path::Path;

use bevy::prelude::App;

pub use check::check;
pub use format::{
    BinSpec, CameraSpec, Command, ExportKind, ObjectSpec, Overrides, PlaceSpec, Placement, Script,
    Source,
};
pub use runner::{GraspOutcome, Step, Summary, run};
pub use session::{Session, TrueShape};

/// Read, check and run the script at `path`, writing its outputs into `out`. `plugins` may add
/// more plugins to the session's app (a recorder, say) before the first command.
pub fn run_file(
    path: &Path,
    overrides: &Overrides,
    out: &Path,
    plugins: impl FnOnce(&mut App),
    on_step: &dyn Fn(usize, usize, &str),
) -> nerfgrasp::Result<Summary> {
    let bytes = nerfgrasp::io::read(path)?;
    run_text(
        path,
        &String::from_utf8_lossy(&bytes),
        overrides,
        out,
        plugins,
        on_step,
    )
}

/// The same for a script's text; `path` names it in errors and anchors its relative inputs.
pub fn run_text(
    path: &Path,
    text: &str,
    overrides: &Overrides,
    out: &Path,
    plugins: impl FnOnce(&mut App),
    on_step: &dyn Fn(usize, usize, &str),
) -> nerfgrasp::Result<Summary> {
    let script = Script::parse(path, text)?;
    check(path, text, &script)?;
    run(path, &script, overrides, out, plugins, on_step)
}
