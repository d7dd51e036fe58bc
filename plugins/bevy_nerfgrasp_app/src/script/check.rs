//! Checks a script before any work starts: every command names objects and cameras that exist
//! at that point of the session (objects come and go with `Duplicate` and `Remove`), commands
//! that need true shapes get objects that have them, `Fit` has a photograph to fit, cameras can
//! be placed, and every file name stays inside the output folder and is written once, over
//! neither the script nor the recording. Errors point at the offending name in the file.

use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};

use super::format::{Command, ExportKind, PlaceSpec, Script, Source};

/// Files every run writes into the output folder besides the commands' own.
pub const SUMMARY_FILES: [&str; 2] = ["summary.json", "summary.md"];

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
        Command::ClearTable {
            camera, objects, ..
        } => std::iter::once(Camera(camera.as_str()))
            .chain(
                objects
                    .iter()
                    .map(|o| TrueObject(o, "is picked from the table in physics")),
            )
            .collect(),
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

fn ref_name<'a>(r: &Ref<'a>) -> &'a str {
    match *r {
        Ref::Object(n) | Ref::TrueObject(n, _) | Ref::Camera(n) => n,
    }
}

/// The file names a command writes, relative to the output folder, in the order of its fields.
fn output_names(command: &Command) -> Vec<&str> {
    match command {
        Command::Photograph { file, .. }
        | Command::Export { file, .. }
        | Command::Save { file } => {
            vec![file.as_str()]
        }
        Command::Render { rgb, depth, .. } => std::iter::once(rgb.as_str())
            .chain(depth.as_deref())
            .collect(),
        Command::Score { truth, .. } => truth.as_deref().into_iter().collect(),
        Command::ProposeGrasps { file, .. } => file.as_deref().into_iter().collect(),
        // A folder of photographs.
        Command::ClearTable { photos, .. } => photos.as_deref().into_iter().collect(),
        _ => vec![],
    }
}

/// A file name as a script gives it, as a path inside the output folder: absolute paths and
/// `..` would write outside it.
fn relative_output(name: &str) -> Result<PathBuf, String> {
    let mut file = PathBuf::new();
    for component in Path::new(name).components() {
        match component {
            Component::Normal(part) => file.push(part),
            Component::CurDir => {}
            Component::ParentDir => {
                return Err(format!(
                    "\"{name}\": `..` would leave the output folder (file names are relative to --out)"
                ));
            }
            Component::RootDir | Component::Prefix(_) => {
                return Err(format!(
                    "\"{name}\" is an absolute path: file names are relative to --out"
                ));
            }
        }
    }
    if file.as_os_str().is_empty() {
        return Err(format!("\"{name}\" names no file"));
    }
    Ok(file)
}

/// One file name a command writes, with where it is written in the script.
struct Output<'a> {
    index: usize,
    command: &'a Command,
    name: &'a str,
    /// Which quoted occurrence of `name` in the commands it is, for [`locate`].
    n: usize,
    /// The files it stands for, inside the output folder (voxels have a `.json` beside them).
    files: Result<Vec<PathBuf>, String>,
}

fn outputs(script: &Script) -> Vec<Output<'_>> {
    let mut seen: Vec<&str> = Vec::new();
    let mut list = Vec::new();
    for (index, command) in script.commands.iter().enumerate() {
        seen.extend(refs(command).iter().map(ref_name));
        for name in output_names(command) {
            let n = seen.iter().filter(|s| **s == name).count();
            seen.push(name);
            let files = relative_output(name).map(|file| match command {
                Command::Export {
                    kind: ExportKind::Voxels { .. },
                    ..
                } => {
                    let info = file.with_extension("json");
                    vec![file, info]
                }
                _ => vec![file],
            });
            list.push(Output {
                index,
                command,
                name,
                n,
                files,
            });
        }
        if let Command::Duplicate { name, .. } = command {
            seen.push(name);
        }
    }
    list
}

/// `path` made absolute, component by component: symlinks resolved where it exists, `.` and
/// `..` applied as `create_dir_all` and the write would where it does not yet. Two spellings of
/// one file then compare equal.
fn resolve(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut resolved = PathBuf::new();
    for component in absolute.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                resolved.pop();
            }
            other => {
                resolved.push(other);
                if let Ok(real) = resolved.canonicalize() {
                    resolved = real;
                }
            }
        }
    }
    resolved
}

/// Whether `a` and `b` are one file: the same resolved path, or (where both exist) the same
/// inode, as hard links are.
fn same_file(a: &Path, b: &Path) -> bool {
    if resolve(a) == resolve(b) {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    false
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
        // A camera looking straight down its up axis, or at its own eye, cannot be placed.
        super::session::camera_spec_pose(camera).map_err(|e| e.in_file(path))?;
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
            Command::ClearTable { .. } if script.bin.is_none() => {
                return Err(nerfgrasp::Error::invalid(
                    format!("commands[{index}]"),
                    "ClearTable: clears the table into the bin, and the script has none: add bin: Some((centre: (x, y), inner_size: (l, w)))",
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
    // Every file stays inside the output folder and is written once.
    let mut written: Vec<(PathBuf, String)> = SUMMARY_FILES
        .iter()
        .map(|f| (PathBuf::from(f), "the run itself (its summary)".to_string()))
        .collect();
    for output in outputs(script) {
        let fail =
            |message: String| error(output.name, output.n, output.index, output.command, message);
        for file in output.files.clone().map_err(fail)? {
            // A folder of outputs (`ClearTable`'s photographs) clashes with anything in it.
            if let Some((f, by)) = written
                .iter()
                .find(|(f, _)| f.starts_with(&file) || file.starts_with(f))
            {
                let what = if *f == file {
                    format!("{} is also written by {by}", file.display())
                } else {
                    format!("{} and {} (by {by}) overlap", file.display(), f.display())
                };
                return Err(fail(format!("{what}: a run writes each file once")));
            }
            written.push((
                file,
                format!("commands[{}] ({})", output.index, output.command.name()),
            ));
        }
    }
    Ok(())
}

/// Check, against the file system, that no file a run of `script` writes into `out` (the
/// commands' outputs and the summary) would overwrite the script itself or the `recording`
/// the caller's plugins write, and that the recording is not the script. Different spellings
/// of one file (relative, through `..` or symlinks, hard links) count as the same file.
pub fn check_outputs(
    path: &Path,
    text: &str,
    script: &Script,
    out: &Path,
    recording: Option<&Path>,
) -> nerfgrasp::Result<()> {
    if let Some(rrd) = recording
        && same_file(rrd, path)
    {
        return Err(nerfgrasp::Error::invalid(
            "--rrd",
            format!(
                "the recording {} is the script itself: it would be overwritten",
                rrd.display()
            ),
        )
        .in_file(path));
    }
    // A target is the file, or a folder of outputs that holds it.
    let hit = |target: &Path, file: &Path| {
        same_file(target, file) || resolve(file).starts_with(resolve(target))
    };
    let clash = |target: &Path| {
        if hit(target, path) {
            Some("the script itself".to_string())
        } else {
            recording
                .filter(|rrd| hit(target, rrd))
                .map(|rrd| format!("the recording ({})", rrd.display()))
        }
    };
    for name in SUMMARY_FILES {
        let target = out.join(name);
        if let Some(what) = clash(&target) {
            return Err(nerfgrasp::Error::invalid(
                "--out",
                format!(
                    "the run writes its summary to {}, which would overwrite {what}",
                    target.display()
                ),
            )
            .in_file(path));
        }
    }
    for output in outputs(script) {
        // check() refuses names outside the output folder.
        let Ok(files) = &output.files else { continue };
        for file in files {
            let target = out.join(file);
            if let Some(what) = clash(&target) {
                let (line, column) = locate(text, output.name, output.n);
                return Err(nerfgrasp::Error::Parse {
                    path: path.to_path_buf(),
                    line,
                    column,
                    field: format!("commands[{}]", output.index),
                    message: format!(
                        "{}: writes {}, which would overwrite {what}",
                        output.command.name(),
                        target.display()
                    ),
                });
            }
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

    /// File names are relative to --out: absolute paths, `..`, and a second write of one file
    /// (the summary's included) are refused at check time, at the name.
    #[test]
    fn file_names_stay_in_the_output_folder_and_are_written_once() {
        let with = |commands: &str| check_text(&format!("{HEAD}{commands}    ],\n)"));
        with("        Photograph(camera: \"cam\", file: \"in/p.png\"),\n").unwrap();
        // Line 5, column 41: the opening quote of the file name.
        let e = with("        Photograph(camera: \"cam\", file: \"/etc/p.png\"),\n").unwrap_err();
        assert!(e.starts_with("t.ron:5:41: commands[0]: Photograph:"), "{e}");
        assert!(e.contains("absolute"), "{e}");
        let e = with("        Save(file: \"a/../../s.json\"),\n").unwrap_err();
        assert!(e.starts_with("t.ron:5:") && e.contains("`..`"), "{e}");
        let e = with("        Save(file: \"\"),\n").unwrap_err();
        assert!(e.contains("names no file"), "{e}");
        let e = with(
            "        Photograph(camera: \"cam\", file: \"p.png\"),\n        Render(camera: \"cam\", rgb: \"r.png\", depth: Some(\"./p.png\")),\n",
        )
        .unwrap_err();
        assert!(
            e.starts_with("t.ron:6:")
                && e.contains("commands[1]")
                && e.contains("commands[0] (Photograph)"),
            "{e}"
        );
        let e = with("        Save(file: \"summary.json\"),\n").unwrap_err();
        assert!(e.contains("its summary"), "{e}");
        // Voxels write a .json beside their .npy: "v.json" would be written twice.
        let e =
            with("        Export(kind: Voxels(resolution: 8), file: \"v.json\"),\n").unwrap_err();
        assert!(e.contains("v.json is also written by commands[0]"), "{e}");
    }

    #[test]
    fn a_clearing_needs_a_bin_true_shapes_and_a_folder_of_its_own() {
        let binned = HEAD.replace(
            "    cameras:",
            "    bin: Some((centre: (0.0, -0.5), inner_size: (0.3, 0.2))),\n    cameras:",
        );
        let with = |head: &str, commands: &str| check_text(&format!("{head}{commands}    ],\n)"));
        let clear = "        ClearTable(camera: \"cam\", photos: Some(\"photos\")),\n";
        with(&binned, clear).unwrap();
        let e = with(HEAD, clear).unwrap_err();
        assert!(e.contains("ClearTable") && e.contains("has none"), "{e}");
        // Its photographs' folder holds no other output, nor lies inside one.
        let e = with(
            &binned,
            &format!("{clear}        Save(file: \"photos/scene.json\"),\n"),
        )
        .unwrap_err();
        assert!(e.contains("commands[1]") && e.contains("overlap"), "{e}");
        let e = with(
            &binned,
            "        Save(file: \"photos\"),\n        ClearTable(camera: \"cam\", photos: Some(\"photos/x\")),\n",
        )
        .unwrap_err();
        assert!(e.contains("overlap"), "{e}");
        // Objects it clears must have true shapes.
        let saved = binned.replace(
            "(name: \"b\", from: Shoe(seed: 1, index: 1))",
            "(name: \"b\", from: Saved(path: \"s.json\", object: \"b\"))",
        );
        let e = with(
            &saved,
            "        ClearTable(camera: \"cam\", objects: [\"a\", \"b\"]),\n",
        )
        .unwrap_err();
        assert!(e.contains("no true shape"), "{e}");
    }

    /// A script could once overwrite itself or its own recording; both are refused before
    /// anything runs, however the paths are spelled.
    #[test]
    fn outputs_may_not_overwrite_the_script_or_the_recording() {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-check-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let script_path = dir.join("s.ron");
        let script_text = |file: &str| {
            format!("{HEAD}        Photograph(camera: \"cam\", file: \"{file}\"),\n    ],\n)")
        };
        let run = |file: &str, out: &Path, rrd: Option<&Path>| {
            let text = script_text(file);
            std::fs::write(&script_path, &text).unwrap();
            let script = Script::parse(&script_path, &text).unwrap();
            check(&script_path, &text, &script).unwrap();
            check_outputs(&script_path, &text, &script, out, rrd).map_err(|e| e.to_string())
        };
        let rrd = dir.join("recording.rrd");
        run("p.png", &dir, Some(rrd.as_path())).unwrap();
        let e = run("s.ron", &dir, Some(rrd.as_path())).unwrap_err();
        assert!(e.contains(":5:") && e.contains("the script itself"), "{e}");
        // Through `sub/..`, an output folder that does not exist yet.
        let e = run("s.ron", &dir.join("sub/.."), None).unwrap_err();
        assert!(e.contains("the script itself"), "{e}");
        let e = run("recording.rrd", &dir, Some(rrd.as_path())).unwrap_err();
        assert!(e.contains(":5:") && e.contains("the recording"), "{e}");
        let e = run("p.png", &dir, Some(script_path.as_path())).unwrap_err();
        assert!(
            e.contains("--rrd") && e.contains("the script itself"),
            "{e}"
        );
        let e = run("p.png", &dir, Some(dir.join("summary.md").as_path())).unwrap_err();
        assert!(e.contains("--out") && e.contains("summary"), "{e}");
        #[cfg(unix)]
        {
            let link = dir.join("link");
            let _ = std::fs::remove_file(&link);
            std::os::unix::fs::symlink(&dir, &link).unwrap();
            let e = run("s.ron", &link, None).unwrap_err();
            assert!(e.contains("the script itself"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Camera placements are checked with the names: one looking straight down its up axis
    /// cannot be placed.
    #[test]
    fn a_camera_that_cannot_be_placed_is_refused() {
        let text = HEAD.replace("eye: (0.5, 0.0, 0.4)", "eye: (0.0, 0.0, 0.4)")
            + "        Photograph(camera: \"cam\", file: \"p.png\"),\n    ],\n)";
        let e = check_text(&text).unwrap_err();
        assert!(e.contains("t.ron") && e.contains("cameras.cam"), "{e}");
    }
}
