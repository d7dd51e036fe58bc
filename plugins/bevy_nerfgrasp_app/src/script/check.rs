//! Checks a script before any work starts: every command names objects and cameras that exist
//! at that point of the session (objects come and go with `Duplicate` and `Remove`), commands
//! that need true shapes get objects that have them, `Fit` has a photograph to fit, cameras can
//! be placed, and every file name stays inside the output folder and is written once, over
//! neither the script nor the recording. Errors point at the offending name in the file.

use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};

use super::format::{Command, ExportKind, PlaceSpec, Script, Source};
use nerfgrasp::io::{Outside, inside_folder};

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
    inside_folder(name).map_err(|outside| match outside {
        Outside::Parent => format!(
            "\"{name}\": `..` would leave the output folder (file names are relative to --out)"
        ),
        Outside::Absolute => {
            format!("\"{name}\" is an absolute path: file names are relative to --out")
        }
        Outside::Empty => format!("\"{name}\" names no file"),
    })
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

/// How often each quoted name has appeared so far in the commands, to point [`locate`] at the
/// right occurrence: counted in a map, as a scan of all earlier names made long scripts
/// quadratic.
#[derive(Default)]
struct Occurrences<'a>(HashMap<&'a str, usize>);

impl<'a> Occurrences<'a> {
    /// Count one more `name`, returning how many came before it.
    fn next(&mut self, name: &'a str) -> usize {
        let count = self.0.entry(name).or_default();
        *count += 1;
        *count - 1
    }

    /// How many `name`s have been counted.
    fn count(&self, name: &str) -> usize {
        self.0.get(name).copied().unwrap_or(0)
    }
}

fn outputs(script: &Script) -> Vec<Output<'_>> {
    let mut seen = Occurrences::default();
    let mut list = Vec::new();
    for (index, command) in script.commands.iter().enumerate() {
        for r in refs(command) {
            seen.next(ref_name(&r));
        }
        for name in output_names(command) {
            let n = seen.next(name);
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
            seen.next(name);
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

/// The objects alive at a point of the script, each with whether it has a true shape, looked
/// up by name: a list scanned for every reference made a script of many objects quadratic.
#[derive(Default)]
struct Live {
    /// Each object's place in the order it appeared and whether it has a true shape.
    objects: HashMap<String, (usize, bool)>,
    /// Objects added so far, removed ones included (the next one's place).
    added: usize,
    /// Live objects without a true shape.
    truthless: usize,
}

impl Live {
    /// Add `name`; false (and nothing added) when an object of that name is alive.
    fn add(&mut self, name: &str, truth: bool) -> bool {
        if self.objects.contains_key(name) {
            return false;
        }
        self.objects.insert(name.to_string(), (self.added, truth));
        self.added += 1;
        self.truthless += usize::from(!truth);
        true
    }

    /// Whether `name` is alive and, if it is, whether it has a true shape.
    fn truth(&self, name: &str) -> Option<bool> {
        self.objects.get(name).map(|&(_, truth)| truth)
    }

    fn remove(&mut self, name: &str) {
        if let Some((_, truth)) = self.objects.remove(name) {
            self.truthless -= usize::from(!truth);
        }
    }

    /// The first live object (in the order they appeared) without a true shape, if any.
    fn first_truthless(&self) -> Option<&str> {
        if self.truthless == 0 {
            return None;
        }
        self.in_order()
            .into_iter()
            .find_map(|(name, truth)| (!truth).then_some(name))
    }

    /// The live objects in the order they appeared (for an error message).
    fn in_order(&self) -> Vec<(&str, bool)> {
        let mut live: Vec<_> = self.objects.iter().collect();
        live.sort_by_key(|(_, (place, _))| *place);
        live.into_iter()
            .map(|(name, &(_, truth))| (name.as_str(), truth))
            .collect()
    }
}

/// The files a run writes and who writes each, for the check that every file is written once
/// and none lies inside another (a folder of outputs): each lookup walks the new file's folders,
/// where a scan of all earlier outputs made a script of many outputs quadratic.
#[derive(Default)]
struct Written {
    files: HashMap<PathBuf, String>,
    /// Each folder above a written file, with the first file written in it and who writes it.
    folders: HashMap<PathBuf, (PathBuf, String)>,
}

impl Written {
    /// An earlier file that `file` is, lies in, or holds, and who writes it.
    fn clash(&self, file: &Path) -> Option<(&Path, &str)> {
        if let Some((f, by)) = file.ancestors().find_map(|a| self.files.get_key_value(a)) {
            return Some((f, by));
        }
        self.folders
            .get(file)
            .map(|(f, by)| (f.as_path(), by.as_str()))
    }

    fn insert(&mut self, file: PathBuf, by: String) {
        for folder in file.ancestors().skip(1) {
            self.folders
                .entry(folder.to_path_buf())
                .or_insert_with(|| (file.clone(), by.clone()));
        }
        self.files.insert(file, by);
    }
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
    let mut objects = Live::default();
    for (i, spec) in script.objects.iter().enumerate() {
        let has_truth = !matches!(spec.from, Source::Saved { .. });
        if !objects.add(&spec.name, has_truth) {
            return Err(nerfgrasp::Error::invalid(
                format!("objects[{i}].name"),
                format!("\"{}\" is used twice", spec.name),
            )
            .in_file(path));
        }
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
    let mut seen = Occurrences::default();
    for (index, command) in script.commands.iter().enumerate() {
        let live = || {
            objects
                .in_order()
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        };
        for r in refs(command) {
            let n = seen.next(ref_name(&r));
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
                Ref::Object(o) | Ref::TrueObject(o, _) if objects.truth(o).is_none() => {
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
                Ref::TrueObject(o, why) if objects.truth(o) != Some(true) => {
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
                if let Some(o) = objects.first_truthless() {
                    let n = seen.count(camera).saturating_sub(1);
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
                let n = seen.count(camera).saturating_sub(1);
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
                let truth = objects.truth(object) == Some(true);
                if !objects.add(name, truth) {
                    let n = seen.count(name);
                    return Err(error(
                        name,
                        n,
                        index,
                        command,
                        format!("an object named \"{name}\" already exists"),
                    ));
                }
                seen.next(name);
            }
            Command::Remove { object } => objects.remove(object),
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
            Command::ClearTable {
                rehearse: false,
                rehearsal: Some(_),
                ..
            } => {
                return Err(nerfgrasp::Error::invalid(
                    format!("commands[{index}].rehearsal"),
                    "ClearTable: sizes a rehearsal that is off: add rehearse: true",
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
    let mut written = Written::default();
    for f in SUMMARY_FILES {
        written.insert(f.into(), "the run itself (its summary)".to_string());
    }
    for output in outputs(script) {
        let fail =
            |message: String| error(output.name, output.n, output.index, output.command, message);
        for file in output.files.clone().map_err(fail)? {
            // A folder of outputs (`ClearTable`'s photographs) clashes with anything in it.
            if let Some((f, by)) = written.clash(&file) {
                let what = if *f == file {
                    format!("{} is also written by {by}", file.display())
                } else {
                    format!("{} and {} (by {by}) overlap", file.display(), f.display())
                };
                return Err(fail(format!("{what}: a run writes each file once")));
            }
            written.insert(
                file,
                format!("commands[{}] ({})", output.index, output.command.name()),
            );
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

    /// Names are unique among the live objects, a removed name may be used again, a copy of a
    /// saved object has no true shape either, and a photograph needs every live object's.
    #[test]
    fn live_objects_keep_their_names_and_true_shapes() {
        let twice = HEAD.replace("(name: \"b\"", "(name: \"a\"");
        let e = check_text(&format!("{twice}    ],\n)")).unwrap_err();
        assert!(
            e.contains("objects[1].name") && e.contains("used twice"),
            "{e}"
        );
        let with = |head: &str, commands: &str| check_text(&format!("{head}{commands}    ],\n)"));
        // Line 6, column 38: the opening quote of the second copy's name.
        let e = with(
            HEAD,
            "        Duplicate(object: \"a\", name: \"c\"),\n        Duplicate(object: \"b\", name: \"c\"),\n",
        )
        .unwrap_err();
        assert!(e.starts_with("t.ron:6:38: commands[1]"), "{e}");
        assert!(e.contains("\"c\" already exists"), "{e}");
        with(
            HEAD,
            "        Remove(object: \"a\"),\n        Duplicate(object: \"b\", name: \"a\"),\n",
        )
        .unwrap();
        let saved = HEAD.replace(
            "(name: \"b\", from: Shoe(seed: 1, index: 1))",
            "(name: \"b\", from: Saved(path: \"s.json\", object: \"b\"))",
        );
        let photograph = "        Photograph(camera: \"cam\", file: \"p.png\"),\n";
        let e = with(&saved, photograph).unwrap_err();
        assert!(e.contains("\"b\" has no true shape"), "{e}");
        let e = with(
            &saved,
            &format!(
                "        Duplicate(object: \"b\", name: \"c\"),\n        Remove(object: \"b\"),\n{photograph}"
            ),
        )
        .unwrap_err();
        assert!(e.contains("\"c\" has no true shape"), "{e}");
        with(
            &saved,
            &format!(
                "        Duplicate(object: \"b\", name: \"c\"),\n        Remove(object: \"b\"),\n        Remove(object: \"c\"),\n{photograph}"
            ),
        )
        .unwrap();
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
        // A rehearsal's size needs the rehearsal on.
        let sized = "        ClearTable(camera: \"cam\", rehearsal: Some((trials: 8))),\n";
        let e = with(&binned, sized).unwrap_err();
        assert!(
            e.contains("commands[0].rehearsal") && e.contains("rehearse: true"),
            "{e}"
        );
        with(
            &binned,
            &sized.replace("camera: \"cam\",", "camera: \"cam\", rehearse: true,"),
        )
        .unwrap();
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
