//! `nerfgrasp view` (feature `viewer`): a real X11 window under Xvfb, through the GPU pass.
//! The three-box scene against the same window with no objects: the boxes are what differ.

use std::path::Path;
use std::process::{Command, Output};
use std::sync::Mutex;

use super::common::*;

/// Why the window cannot be opened here, if it cannot: no Xvfb or no GPU adapter.
fn cannot_open_a_window() -> Option<String> {
    let xvfb = Command::new("xvfb-run").arg("--help").output();
    if xvfb.is_err() {
        return Some("no xvfb-run (Debian's `xvfb`, which .ci/run installs)".into());
    }
    bevy_nerfgrasp::gpu::adapter().err()
}

/// `xvfb-run nerfgrasp ARGS` in `dir`, on an X display of its own. One at a time: two
/// `xvfb-run -a` started together can pick the same display number. The X authority file
/// lives in `dir`: in a temporary folder of its own, xvfb-run once failed to remove that
/// folder and exited 5 over the command's own exit code.
fn in_xvfb(dir: &Path, args: &[&str]) -> Output {
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 320x240x24", "-f"])
        .arg(dir.join(".Xauthority"))
        .arg(env!("CARGO_BIN_EXE_nerfgrasp"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("xvfb-run runs")
}

/// `nerfgrasp view SCENE --size 64 --frames 3 --screenshot PNG` in a window, and the PNG.
fn view(dir: &Path, scene: &Path, png: &str) -> image::RgbImage {
    let scene = scene.to_str().unwrap();
    let args = [
        "view",
        scene,
        "--size",
        "64",
        "--frames",
        "3",
        "--screenshot",
        png,
    ];
    ok(in_xvfb(dir, &args));
    read_rgb(&dir.join(png))
}

#[test]
fn the_viewer_window_shows_the_neural_objects() {
    if let Some(why) = cannot_open_a_window() {
        nerfgrasp::prerequisite::missing("viewer window", &why);
        return;
    }
    let dir = Scratch::new("view");
    let empty = dir.write("empty.json", r#"{"background": [1, 1, 1], "objects": []}"#);
    let boxes = view(&dir.0, &repo().join("scenes/three_boxes.json"), "boxes.png");
    let table = view(&dir.0, &empty, "empty.png");
    assert_eq!(boxes.dimensions(), (64, 64), "the window's size");
    assert_eq!(table.dimensions(), (64, 64));

    let changed: Vec<(u32, u32)> = boxes
        .enumerate_pixels()
        .filter(|&(x, y, p)| {
            let q = table.get_pixel(x, y);
            (0..3).any(|c| p[c].abs_diff(q[c]) > 24)
        })
        .map(|(x, y, _)| (x, y))
        .collect();
    // The boxes cover a good part of the view, around its centre, where the camera looks.
    let share = changed.len() as f32 / (64.0 * 64.0);
    assert!(
        (0.05..0.8).contains(&share),
        "{share} of the window changed"
    );
    let (cx, cy) = changed.iter().fold((0.0, 0.0), |(sx, sy), &(x, y)| {
        (sx + x as f32, sy + y as f32)
    });
    let n = changed.len() as f32;
    let centre = (cx / n - 32.0).hypot(cy / n - 32.0);
    assert!(
        centre < 16.0,
        "the boxes' pixels centre {centre} px from the window's"
    );
}

#[test]
fn viewing_a_missing_scene_is_a_clear_error() {
    let dir = Scratch::new("view-missing");
    let stderr = fails(nerfgrasp(&dir.0, &words("view nowhere.json --frames 1")));
    assert!(stderr.contains("nowhere.json"), "{stderr}");
}

#[test]
fn no_display_or_no_model_is_a_clear_error_not_a_panic() {
    let dir = Scratch::new("view-no-window");
    let scene = repo().join("scenes/three_boxes.json");
    // Without a display (and whatever the adapter), the error says what is missing.
    let output = Command::new(env!("CARGO_BIN_EXE_nerfgrasp"))
        .arg("view")
        .arg(&scene)
        .args(["--frames", "1"])
        .env_remove("DISPLAY")
        .current_dir(&dir.0)
        .output()
        .unwrap();
    let stderr = fails(output);
    assert!(
        stderr.contains("DISPLAY") || stderr.contains("adapter"),
        "{stderr}"
    );

    if let Some(why) = cannot_open_a_window() {
        nerfgrasp::prerequisite::missing("viewer with a missing model", &why);
        return;
    }
    let scene = scene.to_str().unwrap();
    let args = ["view", scene, "--model", "no_model_here", "--frames", "1"];
    let output = in_xvfb(&dir.0, &args);
    let stderr = fails(output);
    assert!(stderr.contains("no_model_here"), "{stderr}");
}
