//! Scripted scene-editing sessions: a RON script names objects (generated, from a dataset, or
//! saved), cameras, and commands (drop, photograph, fit, move, duplicate, swap latents, render,
//! score against the truth, export, propose and execute grasps, clear the table, save). `run_file` checks the
//! whole script first (names, numbers, and file names against the output folder, the script
//! and the recording), then runs it headless through the plugin.

mod check;
mod format;
mod runner;
mod session;

use std::path::Path;

use bevy::prelude::App;

pub use check::{SUMMARY_FILES, check, check_outputs};
pub use format::{
    BinSpec, CameraSpec, Command, ExportKind, GripperChoice, MAX_PROPOSALS, ObjectSpec, Overrides,
    PlaceSpec, Placement, RehearsalSize, Script, Source,
};
pub use runner::{Clearing, GraspOutcome, Pick, Step, Summary, run};
pub use session::{Session, TrueShape};

/// Read, check and run the script at `path`, writing its outputs into `out`. `plugins` may add
/// more plugins to the session's app (a recorder, say) before the first command; `recording`
/// is the file such a recorder writes, which no output may overwrite.
pub fn run_file(
    path: &Path,
    overrides: &Overrides,
    out: &Path,
    recording: Option<&Path>,
    plugins: impl FnOnce(&mut App),
    on_step: &dyn Fn(usize, usize, &str),
) -> nerfgrasp::Result<Summary> {
    let bytes = nerfgrasp::io::read(path)?;
    run_text(
        path,
        &String::from_utf8_lossy(&bytes),
        overrides,
        out,
        recording,
        plugins,
        on_step,
    )
}

/// The same for a script's text; `path` names it in errors and anchors its relative inputs.
/// Everything is checked before anything runs: the script, where its files would go, and the
/// overrides.
pub fn run_text(
    path: &Path,
    text: &str,
    overrides: &Overrides,
    out: &Path,
    recording: Option<&Path>,
    plugins: impl FnOnce(&mut App),
    on_step: &dyn Fn(usize, usize, &str),
) -> nerfgrasp::Result<Summary> {
    let script = Script::parse(path, text)?;
    check(path, text, &script)?;
    check_outputs(path, text, &script, out, recording)?;
    overrides.validate()?;
    run(path, &script, overrides, out, plugins, on_step)
}
