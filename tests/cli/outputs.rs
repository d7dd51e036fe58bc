//! `grasp`, `export`, `grasps calibrate-filter` and `eval grasps` from the command line, on a
//! tiny generated, annotated dataset and a briefly trained model; and commands with several
//! outputs writing all of them or none.

use super::common::*;

fn json(dir: &Scratch, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.path(name)).unwrap()).unwrap()
}

/// A 3-shoe dataset (one test shoe) with grasp labels, a model trained a few steps on it, and
/// the test shoe fitted from one view (`fitted.json`). Returns the test object's folder.
fn fitted_scene(dir: &Scratch) -> String {
    let dataset = words(
        "dataset shoes --out ds --objects 3 --test 1 --views 4 --size 32 --spp 1 --cell 0.008",
    );
    ok(nerfgrasp(&dir.0, &dataset));
    let annotate = words("grasps annotate --dataset ds --candidates 8 --trials 2");
    ok(nerfgrasp(&dir.0, &annotate));
    let pretrain =
        words("pretrain --dataset ds --out m --steps 4 --rays 128 --images 2 --samples 16");
    ok(nerfgrasp(&dir.0, &pretrain));
    let manifest = json(dir, "ds/dataset.json");
    let object = format!(
        "ds/objects/{}",
        manifest["split"]["test"][0].as_str().unwrap()
    );
    let fit = [
        "fit",
        "--model",
        "m",
        "--object",
        &object,
        "--epochs",
        "2",
        "--samples",
        "16",
        "--out",
        "fitted.json",
    ];
    ok(nerfgrasp(&dir.0, &fit));
    object
}

fn scores(output: &serde_json::Value) -> Vec<f64> {
    output["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["score"].as_f64().unwrap())
        .collect()
}

#[test]
fn grasps_exports_calibration_and_evaluation() {
    let dir = Scratch::new("outputs");
    let object = fitted_scene(&dir);

    // Unfiltered: exactly the top K of the grid (the paper's method), best first, on object 0.
    let grasp = words(
        "grasp --model m --scene fitted.json --method grid --top-k 3 --resolution 8 --no-filter --out raw.json",
    );
    ok(nerfgrasp(&dir.0, &grasp));
    let raw = json(&dir, "raw.json");
    let s = scores(&raw);
    assert_eq!(s.len(), 3);
    assert!(s.windows(2).all(|w| w[0] >= w[1]), "{s:?}");
    assert_eq!(raw["objects"], serde_json::json!([0, 0, 0]));
    assert!(raw["filter"].is_null());

    // Filtered, with a picture of each kept grasp on the reconstructed mesh.
    let filtered = words(
        "grasp --model m --scene fitted.json --method grid --top-k 2 --resolution 8 --t-open 1e9 --t-closed=-1 --out kept.json --picture kept.png",
    );
    ok(nerfgrasp(&dir.0, &filtered));
    let kept = json(&dir, "kept.json");
    assert_eq!(kept["filter"]["t_open"], 1e9);
    let verdicts = kept["filter_verdicts"].as_array().unwrap();
    assert_eq!(verdicts.len(), 2);
    assert!(verdicts.iter().all(|v| v["keep"] == true));
    assert_eq!(read_rgb(&dir.path("kept.png")).dimensions(), (512, 256));

    // Moving the object moves its grasps by the same translation.
    let mut moved: serde_json::Value = json(&dir, "fitted.json");
    let t = &mut moved["objects"][0]["pose"]["translation"];
    let x = t[0].as_f64().unwrap();
    t[0] = (x + 0.5).into();
    dir.write("moved.json", &moved.to_string());
    let mut again = grasp.clone();
    again[4] = "moved.json";
    again[13] = "raw_moved.json";
    ok(nerfgrasp(&dir.0, &again));
    let shifted = json(&dir, "raw_moved.json");
    for (a, b) in raw["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .zip(shifted["grasps"].as_array().unwrap())
    {
        let (pa, pb) = (&a["position"], &b["position"]);
        assert!((pb[0].as_f64().unwrap() - pa[0].as_f64().unwrap() - 0.5).abs() < 1e-4);
        assert!((pb[1].as_f64().unwrap() - pa[1].as_f64().unwrap()).abs() < 1e-4);
    }

    // 3D outputs.
    let export = |what: &str, out: &str, extra: &[&str]| {
        let mut args = vec![
            "export",
            what,
            "--model",
            "m",
            "--scene",
            "fitted.json",
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        ok(nerfgrasp(&dir.0, &args))
    };
    let low = ["--resolution", "16", "--threshold", "0.5"];
    export("mesh", "mesh.obj", &low);
    export("mesh", "mesh.ply", &low);
    assert!(
        std::fs::read(dir.path("mesh.ply"))
            .unwrap()
            .starts_with(b"ply\n")
    );
    export("voxels", "vox.npy", &low);
    let info = json(&dir, "vox.json");
    let shape: Vec<u64> = info["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let npy = std::fs::read(dir.path("vox.npy")).unwrap();
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    assert_eq!(
        npy.len() - 10 - header_len,
        shape.iter().product::<u64>() as usize
    );
    let transforms = format!("{object}/transforms.json");
    let view = [
        "--transforms",
        transforms.as_str(),
        "--frame",
        "1",
        "--samples",
        "16",
    ];
    export("depth", "depth.png", &view);
    assert_eq!(
        image::open(dir.path("depth.png"))
            .unwrap()
            .to_luma16()
            .dimensions(),
        (32, 32)
    );
    let out = export("points", "points.ply", &view);
    assert!(out.contains("points"), "{out}");

    // Filter thresholds from the training objects' good labels.
    let calibrate = words("grasps calibrate-filter --model m --dataset ds --objects 2");
    let out = ok(nerfgrasp(&dir.0, &calibrate));
    assert!(out.contains("T_open"), "{out}");
    let calibration = json(&dir, "m/filter.json");
    assert!(calibration["grasps"].as_u64().unwrap() > 0);
    assert!(calibration["config"]["t_open"].as_f64().unwrap() >= 0.0);

    // The grasp evaluation at toy size; a rerun reuses the finished object.
    let eval =
        words("eval grasps --model m --dataset ds --out ev --epochs 1 --resolution 8 --trials 2");
    let first = ok(nerfgrasp(&dir.0, &eval));
    for row in [
        "| collision-filtered |",
        "| unfiltered (ablation) |",
        "top-5 success",
    ] {
        assert!(first.contains(row), "{row} missing from {first}");
    }
    let report = json(&dir, "ev/grasps.json");
    assert_eq!(report["objects"].as_array().unwrap().len(), 1);
    let unfiltered = &report["objects"][0]["unfiltered"]["physics_scores"];
    assert_eq!(unfiltered.as_array().unwrap().len(), 5);
    assert_eq!(ok(nerfgrasp(&dir.0, &eval)), first);

    // The main job on this test's model at toy size: one image of shoes on a table to an
    // executed grasp, through the plugins.
    let demo = words("demo --model m --out out --image-size 32 --epochs 1 --trials 2 --grid 8");
    let out = ok(nerfgrasp(&dir.0, &demo));
    assert!(out.contains("ExecuteGrasp"), "{out}");
    assert_eq!(read_rgb(&dir.path("out/input.png")).dimensions(), (32, 32));
    let scene = json(&dir, "out/fitted_scene.json");
    assert_eq!(scene["objects"].as_array().unwrap().len(), 5);
    // Then the pile is cleared, pick after pick, and the summary says how.
    let summary = json(&dir, "out/summary.json");
    let clearing = summary["steps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["command"] == "ClearTable")
        .map(|s| &s["clearing"])
        .expect("a ClearTable step");
    assert_eq!(clearing["present"], 5, "{clearing}");
    assert!(
        !clearing["picks"].as_array().unwrap().is_empty(),
        "{clearing}"
    );

    // Bad inputs: a clear error naming what is wrong.
    let mut short = json(&dir, "fitted.json");
    short["objects"][0]["latent"] = serde_json::json!([0.0, 1.0]);
    dir.write("short.json", &short.to_string());
    let cases: [(&[&str], &[&str]); 4] = [
        (
            &[
                "export",
                "mesh",
                "--scene",
                "fitted.json",
                "--out",
                "mesh.stl",
            ],
            &["mesh.stl", ".obj or .ply"],
        ),
        (
            &[
                "export",
                "voxels",
                "--scene",
                "fitted.json",
                "--out",
                "v.npy",
                "--threshold=-1",
            ],
            &["--threshold"],
        ),
        (
            &["grasp", "--scene", "short.json", "--out", "g.json"],
            &["short.json", "latent"],
        ),
        (
            &[
                "grasp",
                "--scene",
                "fitted.json",
                "--top-k",
                "0",
                "--out",
                "g.json",
            ],
            &["top_k"],
        ),
    ];
    for (args, needles) in cases {
        let mut args = args.to_vec();
        args.extend(["--model", "m"]);
        let err = fails(nerfgrasp(&dir.0, &args));
        assert!(needles.iter().all(|n| err.contains(n)), "{args:?}: {err}");
    }
    assert!(!dir.path("g.json").exists(), "no output on failure");
}

/// The files in `dir`, sorted (a leftover `*.tmp-<pid>` would show here).
fn listing(dir: &Scratch) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `render --out --depth` writes both PNGs or neither: a depth that cannot be written leaves
/// no colour image, an older colour image stays as it was, and no temporary is left.
#[test]
fn render_writes_its_colour_and_depth_or_neither() {
    let dir = Scratch::new("all-or-nothing");
    let scene = repo().join("scenes/three_boxes.json").display().to_string();
    // The shipped camera at 16×16, so that each render is quick.
    dir.write(
        "cam.json",
        r#"{"w": 16, "h": 16, "camera_angle_x": 0.6911, "transform_matrix": [
            [0.7071068, -0.2832154, 0.6479113, 0.55],
            [0.7071068, 0.2832154, -0.6479113, -0.55],
            [-0.0, 0.916285, 0.400527, 0.4],
            [0.0, 0.0, 0.0, 1.0]]}"#,
    );
    dir.write("blocker", "a regular file where a folder would be");
    std::fs::create_dir(dir.path("folder")).unwrap();
    let render = |out: &str, depth: &str| {
        nerfgrasp(
            &dir.0,
            &[
                "render", "--scene", &scene, "--camera", "cam.json", "--field", "volumes", "--out",
                out, "--depth", depth,
            ],
        )
    };
    let before = listing(&dir);
    for (depth, needle) in [
        ("blocker/depth.png", "blocker"),
        ("folder", "a folder"),
        ("rgb.png", "named twice"),
    ] {
        let err = fails(render("rgb.png", depth));
        assert!(err.contains(needle), "--depth {depth}: {err}");
        assert_eq!(listing(&dir), before, "--depth {depth} left files behind");
    }

    // An older colour image is neither replaced nor removed.
    std::fs::write(dir.path("rgb.png"), b"older").unwrap();
    fails(render("rgb.png", "blocker/depth.png"));
    assert_eq!(std::fs::read(dir.path("rgb.png")).unwrap(), b"older");

    // Both land when both can be written.
    ok(render("rgb.png", "depth.png"));
    assert_eq!(read_rgb(&dir.path("rgb.png")).dimensions(), (16, 16));
    let depth = image::open(dir.path("depth.png")).unwrap().to_luma16();
    assert_eq!(depth.dimensions(), (16, 16));
    assert!(
        listing(&dir).iter().all(|name| !name.contains(".tmp-")),
        "{:?}",
        listing(&dir)
    );
}

/// `nerfgrasp … | head`: a command whose stdout is closed before it prints ends quietly, as Unix
/// tools do, not with a panic.
#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_the_command_without_a_panic() {
    use std::process::{Command, Stdio};
    let dir = Scratch::new("closed-stdout");
    let mut child = Command::new(env!("CARGO_BIN_EXE_nerfgrasp"))
        .args(["init-weights", "--out", "w.safetensors", "--seed", "1"])
        .current_dir(&dir.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The read end goes before the command has printed anything.
    drop(child.stdout.take());
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        dir.path("w.safetensors").exists(),
        "the file is still written"
    );
}
