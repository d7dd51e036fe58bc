//! `nerfgrasp scene run`: every shipped script at reduced size on the shipped model, a saved
//! scene that loads back to the same image, and malformed scripts reported where they break.

use std::path::Path;

use super::common::*;

/// The reduced size every shipped script runs at here.
// The grid stays the default 32³: the shipped filter keeps no proposal of a 2-epoch fit at 16³
// to 24³ with the Φ on 160 shoes, and one at 32³.
const QUICK: [&str; 6] = [
    "--image-size",
    // LPIPS needs at least 32².
    "32",
    "--epochs",
    "2",
    "--trials",
    "2",
];

fn run_script(dir: &Scratch, script: &Path, out: &str) -> String {
    let script = script.to_str().unwrap();
    let mut args = vec!["scene", "run", script, "--out", out];
    args.extend(QUICK);
    ok(nerfgrasp(&dir.0, &args))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).expect("valid JSON")
}

/// The files a summary says were written exist and decode as what their names say.
fn check_outputs(out: &Path) -> serde_json::Value {
    let summary = json(&out.join("summary.json"));
    let mut files = 0;
    for step in summary["steps"].as_array().unwrap() {
        for file in step["files"].as_array().unwrap() {
            let path = out.join(file.as_str().unwrap());
            let bytes =
                std::fs::read(&path).unwrap_or_else(|_| panic!("{} missing", path.display()));
            match path.extension().and_then(|e| e.to_str()) {
                Some("png") => {
                    let image = image::open(&path).expect("a valid PNG");
                    assert_eq!(
                        (image.width(), image.height()),
                        (32, 32),
                        "{}",
                        path.display()
                    );
                }
                Some("json") => {
                    serde_json::from_slice::<serde_json::Value>(&bytes).expect("valid JSON");
                }
                Some("obj") => assert!(
                    String::from_utf8_lossy(&bytes).contains("\nf "),
                    "{}",
                    path.display()
                ),
                Some("ply") => assert!(bytes.starts_with(b"ply\n"), "{}", path.display()),
                other => panic!("unexpected output {other:?}"),
            }
            files += 1;
        }
    }
    assert!(files > 0);
    let rrd = std::fs::metadata(out.join("recording.rrd")).expect("a recording");
    assert!(rrd.len() > 1000, "recording of {} bytes", rrd.len());
    summary
}

fn step<'a>(summary: &'a serde_json::Value, command: &str) -> Vec<&'a serde_json::Value> {
    summary["steps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["command"] == command)
        .collect()
}

#[test]
fn every_shipped_script_runs_and_its_outputs_are_valid() {
    let dir = Scratch::new("scenes");
    let scenes = repo().join("scenes");
    let mut ran = 0;
    for entry in std::fs::read_dir(&scenes).unwrap() {
        let script = entry.unwrap().path();
        if script.extension().and_then(|e| e.to_str()) != Some("ron") {
            continue;
        }
        let name = script.file_stem().unwrap().to_str().unwrap().to_string();
        let stdout = run_script(&dir, &script, &name);
        assert!(stdout.contains("commands in"), "{stdout}");
        let summary = check_outputs(&dir.path(&name));
        // Every score is a real comparison with the truth.
        for s in step(&summary, "Score") {
            let psnr = s["metrics"]["psnr"].as_f64().unwrap();
            assert!(psnr.is_finite() && psnr > 5.0, "{name}: PSNR {psnr}");
        }
        for s in step(&summary, "ExecuteGrasp") {
            assert!(s["grasp"]["held"].is_boolean(), "{name}: {s}");
            assert!(s["grasp"]["rank"].is_u64(), "{name}: {s}");
        }
        ran += 1;
    }
    assert_eq!(ran, 3, "scene_editing, pick_and_place and appearance_swap");
}

#[test]
fn a_saved_scene_loads_back_and_renders_the_same_image() {
    let dir = Scratch::new("scene-save");
    dir.write(
        "save.ron",
        r#"(
    image_size: 24,
    objects: [
        (name: "a", from: Shoe(seed: 1000, index: 0), at: Some((position: (0.0, -0.08, 0.06), yaw: 30.0))),
        (name: "b", from: Shoe(seed: 1000, index: 1)),
    ],
    cameras: [Orbit(name: "cam", azimuth: 20.0, elevation: 35.0, distance: 0.9)],
    commands: [
        Photograph(camera: "cam", file: "photo.png"),
        Fit(camera: "cam", objects: ["a", "b"], epochs: Some(2)),
        Move(object: "b", to: (0.05, 0.12, 0.06)),
        Render(camera: "cam", rgb: "before.png"),
        Save(file: "scene.json"),
    ],
)"#,
    );
    dir.write(
        "load.ron",
        r#"(
    image_size: 24,
    objects: [
        (name: "a", from: Saved(path: "first/scene.json", object: "a")),
        (name: "b", from: Saved(path: "first/scene.json", object: "b")),
    ],
    cameras: [Orbit(name: "cam", azimuth: 20.0, elevation: 35.0, distance: 0.9)],
    commands: [Render(camera: "cam", rgb: "after.png")],
)"#,
    );
    ok(nerfgrasp(&dir.0, &words("scene run save.ron --out first")));
    ok(nerfgrasp(&dir.0, &words("scene run load.ron --out second")));
    let before = read_rgb(&dir.path("first/before.png"));
    let after = read_rgb(&dir.path("second/after.png"));
    assert_eq!(before, after);
    // And it is a picture of something: not all background.
    assert!(before.pixels().any(|p| p.0 != [255, 255, 255]));
}

#[test]
fn a_bin_stands_in_the_photographs_and_takes_a_placed_object() {
    let dir = Scratch::new("scene-bin");
    dir.write(
        "bin.ron",
        r#"(
    image_size: 32,
    objects: [(name: "a", from: Shoe(seed: 1000, index: 0), at: Some((position: (0.0, 0.0, 0.06), yaw: 0.0)))],
    bin: Some((centre: (0.0, 0.3), inner_size: (0.4, 0.2))),
    cameras: [LookAt(name: "top", eye: (0.0, -0.4, 1.1), target: (0.0, 0.15, 0.0))],
    commands: [
        Photograph(camera: "top", file: "with_bin.png"),
        ProposeGrasps(top_k: 3, min_separation: 0.03),
        ExecuteGrasp(place: Some(Bin), attempts: 3, trials: 0),
    ],
)"#,
    );
    // A 32³ grid: on coarser ones the shipped model's filter can keep no proposal of this
    // unfitted shoe (none at 24³ with the filter calibrated on physics-2 labels, none at 16³
    // with the one before), and the step would have nothing to execute.
    ok(nerfgrasp(
        &dir.0,
        &words("scene run bin.ron --out out --epochs 1 --grid 32"),
    ));
    // The bin's blue walls are in the photograph, beside the shoe.
    let photo = read_rgb(&dir.path("out/with_bin.png"));
    assert!(
        photo.pixels().any(|p| p.0[2] > p.0[0] + 40),
        "no bin in the photograph"
    );
    let summary = json(&dir.path("out/summary.json"));
    let executed = &summary["steps"][2];
    assert!(executed["grasp"]["placed"].is_boolean(), "{executed}");
    // Placing into a bin the script does not have is refused before any work.
    dir.write(
        "nobin.ron",
        "(\n    objects: [(name: \"a\", from: Shoe(seed: 1, index: 0))],\n    commands: [\n        ProposeGrasps(),\n        ExecuteGrasp(place: Some(Bin)),\n    ],\n)",
    );
    let stderr = fails(nerfgrasp(&dir.0, &words("scene run nobin.ron --out out2")));
    assert!(stderr.contains("the script has none"), "{stderr}");
    assert!(!dir.path("out2").exists());
}

#[test]
fn malformed_scripts_are_reported_at_their_line_and_column() {
    let dir = Scratch::new("scene-bad");
    // A misspelt command on line 5, column 9.
    dir.write(
        "typo.ron",
        "(\n    objects: [(name: \"a\", from: Shoe(seed: 1, index: 0))],\n    cameras: [Orbit(name: \"cam\", azimuth: 0.0, elevation: 30.0, distance: 0.9)],\n    commands: [\n        Rendr(camera: \"cam\", rgb: \"x.png\"),\n    ],\n)",
    );
    let stderr = fails(nerfgrasp(&dir.0, &words("scene run typo.ron --out out")));
    assert!(stderr.contains("typo.ron:5:9:"), "{stderr}");
    assert!(stderr.contains("Rendr"), "{stderr}");
    // An unknown object on line 6, column 24, after an output that would have been written:
    // nothing runs, so nothing is written.
    dir.write(
        "unknown.ron",
        "(\n    objects: [(name: \"a\", from: Shoe(seed: 1, index: 0))],\n    cameras: [Orbit(name: \"cam\", azimuth: 0.0, elevation: 30.0, distance: 0.9)],\n    commands: [\n        Render(camera: \"cam\", rgb: \"x.png\"),\n        Remove(object: \"ghost\"),\n    ],\n)",
    );
    let stderr = fails(nerfgrasp(&dir.0, &words("scene run unknown.ron --out out")));
    assert!(
        stderr.contains("unknown.ron:6:24: commands[1]: Remove"),
        "{stderr}"
    );
    assert!(stderr.contains("no object named \"ghost\""), "{stderr}");
    assert!(!dir.path("out/x.png").exists());
    // A failure while running keeps what was already written, and names the command.
    dir.write(
        "late.ron",
        "(\n    objects: [(name: \"a\", from: Shoe(seed: 1, index: 0))],\n    cameras: [Orbit(name: \"cam\", azimuth: 0.0, elevation: 30.0, distance: 0.9)],\n    commands: [\n        Render(camera: \"cam\", rgb: \"x.png\"),\n        Export(kind: Mesh(resolution: 8), file: \"mesh.stl\"),\n    ],\n)",
    );
    let stderr = fails(nerfgrasp(
        &dir.0,
        &words("scene run late.ron --out out --image-size 16"),
    ));
    assert!(stderr.contains("commands[1] (Export)"), "{stderr}");
    assert!(stderr.contains(".obj or .ply"), "{stderr}");
    assert!(dir.path("out/x.png").exists());
}
