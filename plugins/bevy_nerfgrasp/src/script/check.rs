//! Checks a script before any work starts: every command names objects and cameras that exist
//! at that point of the session (objects come and go with `Duplicate` and `Remove`), commands
//! that need true shapes get objects that have them, and `Fit` has a photograph to fit.
//! Errors point at the offending name in the file.

use std::collections::HashSet;
use std::path::Path;

use super::format::{Command, ExportKind, PlaceSpec, Script, Source};

/// A name a command refers to, and what it must be.
enum Ref<'a> {
    Object(&'a str),
    /// An object that must have a true shape, for `why`.
    TrueObject(&'a str, &'static str),
    Camera(&'a str),
}

fn refs(command: &Command) -> Vec<Ref<'_>> {
    use Ref::*;
    match command {
        Command::Drop { objects } => objects
            .iter()
            .map(|o| TrueObject(o, "is dropped in physics"))
            .collect(),
        Command::Photograph { camera, .. } | Command::Score { camera, .. } => vec![Camera(camera)],
        Command::Fit {
            camera, objects, ..
        } => std::iter::once(Camera(camera.as_str()))
            .chain(objects.iter().map(|o| Object(o)))
            .collect(),
        Command::Move { object, .. }
        | Command::Rotate { object, .. }
        | Command::PlaceOnTable { object, .. }
        | Command::Duplicate { object, .. }
        | Command::Remove { object } => vec![Object(object)],
        Command::SwapLatents { a, b } => vec![Object(a), Object(b)],
        Command::Render { camera, .. } => vec![Camera(camera)],
        Command::Export {
            kind: ExportKind::Points { camera },
            ..
        } => vec![Camera(camera)],
        Command::Export { .. }
        | Command::ProposeGrasps { .. }
        | Command::ExecuteGrasp { .. }
        | Command::Save { .. } => vec![],
    }
}

/// Where the `n`-th (0-based) quoted occurrence of `name` after the `commands` list starts,
/// as 1-based line and column; the start of the list when it cannot be found.
fn locate(text: &str, name: &str, n: usize) -> (usize, usize) {
    let start = text.find("commands").unwrap_or(0);
    let quoted = format!("\"{name}\"");
    let offset = text[start..]
        .match_indices(&quoted)
        .nth(n)
        .map_or(start, |(i, _)| start + i);
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Check `script` (read from `path`, whose text is `text`).
pub fn check(path: &Path, text: &str, script: &Script) -> nerfgrasp::Result<()> {
    let error = |name: &str, n: usize, index: usize, command: &Command, message: String| {
        let (line, column) = locate(text, name, n);
        nerfgrasp::Error::Parse {
            path: path.to_path_buf(),
            line,
            column,
            field: format!("commands[{index}]"),
            message: format!("{}: {message}", command.name()),
        }
    };
    let mut objects: Vec<(String, bool)> = Vec::new();
    for (i, spec) in script.objects.iter().enumerate() {
        if objects.iter().any(|(n, _)| *n == spec.name) {
            return Err(nerfgrasp::Error::invalid(
                format!("objects[{i}].name"),
                format!("\"{}\" is used twice", spec.name),
            )
            .in_file(path));
        }
        let has_truth = !matches!(spec.from, Source::Saved { .. });
        objects.push((spec.name.clone(), has_truth));
    }
    let mut cameras = HashSet::new();
    for (i, camera) in script.cameras.iter().enumerate() {
        if !cameras.insert(camera.name()) {
            return Err(nerfgrasp::Error::invalid(
                format!("cameras[{i}].name"),
                format!("\"{}\" is used twice", camera.name()),
            )
            .in_file(path));
        }
    }
    let mut photographed = HashSet::new();
    let mut proposed = false;
    // How often each quoted name was seen in earlier references, to point at the right one.
    let mut seen: Vec<String> = Vec::new();
    for (index, command) in script.commands.iter().enumerate() {
        let live = || {
            objects
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        for r in refs(command) {
            let name = match r {
                Ref::Object(n) | Ref::TrueObject(n, _) | Ref::Camera(n) => n,
            };
            let n = seen.iter().filter(|s| *s == name).count();
            seen.push(name.to_string());
            match r {
                Ref::Camera(c) if !cameras.contains(c) => {
                    let known: Vec<&str> = script.cameras.iter().map(|c| c.name()).collect();
                    return Err(error(
                        c,
                        n,
                        index,
                        command,
                        format!("no camera named \"{c}\" (cameras: {})", known.join(", ")),
                    ));
                }
                Ref::Object(o) | Ref::TrueObject(o, _) if !objects.iter().any(|(n, _)| n == o) => {
                    return Err(error(
                        o,
                        n,
                        index,
                        command,
                        format!(
                            "no object named \"{o}\" at this point (objects: {})",
                            live()
                        ),
                    ));
                }
                Ref::TrueObject(o, why) if !objects.iter().any(|(n, t)| n == o && *t) => {
                    return Err(error(
                        o,
                        n,
                        index,
                        command,
                        format!(
                            "\"{o}\" {why} but has no true shape (it was loaded from a saved latent)"
                        ),
                    ));
                }
                _ => {}
            }
        }
        match command {
            Command::Photograph { camera, .. } | Command::Score { camera, .. } => {
                if let Some((o, _)) = objects.iter().find(|(_, t)| !t) {
                    let n = seen.iter().filter(|s| *s == camera).count() - 1;
                    return Err(error(
                        camera,
                        n,
                        index,
                        command,
                        format!("ray-traces the true objects, but \"{o}\" has no true shape"),
                    ));
                }
                if matches!(command, Command::Photograph { .. }) {
                    photographed.insert(camera.as_str());
                }
            }
            Command::Fit {
                camera,
                image: None,
                ..
            } if !photographed.contains(camera.as_str()) => {
                let n = seen.iter().filter(|s| *s == camera).count() - 1;
                return Err(error(
                    camera,
                    n,
                    index,
                    command,
                    format!(
                        "fits from camera \"{camera}\"'s latest photograph, and there is none yet: add a Photograph before it or give an image"
                    ),
                ));
            }
            Command::Duplicate { object, name, .. } => {
                if objects.iter().any(|(n, _)| n == name) {
                    let n = seen.iter().filter(|s| *s == name).count();
                    return Err(error(
                        name,
                        n,
                        index,
                        command,
                        format!("an object named \"{name}\" already exists"),
                    ));
                }
                let truth = objects.iter().any(|(n, t)| n == object && *t);
                objects.push((name.clone(), truth));
                seen.push(name.clone());
            }
            Command::Remove { object } => objects.retain(|(n, _)| n != object),
            Command::ProposeGrasps { .. } => proposed = true,
            Command::ExecuteGrasp {
                place: Some(PlaceSpec::Bin),
                ..
            } if script.bin.is_none() => {
                return Err(nerfgrasp::Error::invalid(
                    format!("commands[{index}]"),
                    "ExecuteGrasp: places into the bin, and the script has none: add bin: Some((centre: (x, y), inner_size: (l, w)))",
                )
                .in_file(path));
            }
            Command::ExecuteGrasp { .. } if !proposed => {
                return Err(nerfgrasp::Error::invalid(
                    format!("commands[{index}]"),
                    "ExecuteGrasp: executes one of the latest proposals, and there are none yet: add a ProposeGrasps before it",
                )
                .in_file(path));
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_text(text: &str) -> Result<(), String> {
        let path = Path::new("t.ron");
        let script = Script::parse(path, text).map_err(|e| e.to_string())?;
        check(path, text, &script).map_err(|e| e.to_string())
    }

    const HEAD: &str = "(\n    objects: [(name: \"a\", from: Shoe(seed: 1, index: 0)), (name: \"b\", from: Shoe(seed: 1, index: 1))],\n    cameras: [LookAt(name: \"cam\", eye: (0.5, 0.0, 0.4), target: (0.0, 0.0, 0.0))],\n    commands: [\n";

    #[test]
    fn a_good_script_passes() {
        let text = format!(
            "{HEAD}        Photograph(camera: \"cam\", file: \"p.png\"),\n        Fit(camera: \"cam\", objects: [\"a\", \"b\"]),\n        Duplicate(object: \"a\", name: \"c\"),\n        Move(object: \"c\", to: (0.1, 0.0, 0.06)),\n    ],\n)"
        );
        check_text(&text).unwrap();
    }

    #[test]
    fn an_unknown_object_is_reported_where_it_is_named() {
        // Line 5 removes "b"; line 6 moves it: column 22 is its opening quote.
        let text = format!(
            "{HEAD}        Remove(object: \"b\"),\n        Move(object: \"b\", to: (0.0, 0.0, 0.0)),\n    ],\n)"
        );
        let message = check_text(&text).unwrap_err();
        assert!(message.starts_with("t.ron:6:22: commands[1]"), "{message}");
        assert!(message.contains("no object named \"b\""), "{message}");
        assert!(message.contains("objects: a"), "{message}");
    }

    #[test]
    fn an_unknown_camera_and_a_fit_without_photograph_are_refused() {
        let text = format!("{HEAD}        Render(camera: \"side\", rgb: \"r.png\"),\n    ],\n)");
        let message = check_text(&text).unwrap_err();
        assert!(message.starts_with("t.ron:5:24:"), "{message}");
        assert!(message.contains("no camera named \"side\""), "{message}");
        let text = format!("{HEAD}        Fit(camera: \"cam\", objects: [\"a\"]),\n    ],\n)");
        let message = check_text(&text).unwrap_err();
        assert!(message.contains("there is none yet"), "{message}");
        let text = format!("{HEAD}        ExecuteGrasp(rank: 0),\n    ],\n)");
        let message = check_text(&text).unwrap_err();
        assert!(
            message.contains("add a ProposeGrasps before it"),
            "{message}"
        );
    }
}
