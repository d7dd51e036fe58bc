//! `nerfgrasp render`, `init-weights` and the default main job.

use super::common::*;

fn scene() -> String {
    repo().join("scenes/three_boxes.json").display().to_string()
}

fn camera() -> String {
    repo()
        .join("scenes/three_boxes.camera.json")
        .display()
        .to_string()
}

#[test]
fn renders_three_boxes_with_the_nearer_box_in_front() {
    let dir = Scratch::new("volumes");
    ok(nerfgrasp(
        &dir.0,
        &[
            "render",
            "--scene",
            &scene(),
            "--camera",
            &camera(),
            "--field",
            "volumes",
            "--out",
            "rgb.png",
            "--depth",
            "depth.png",
        ],
    ));
    let rgb = read_rgb(&dir.path("rgb.png"));
    assert_eq!(rgb.dimensions(), (256, 256));
    // Corners show the white background; the middle shows the red long box.
    assert_eq!(rgb.get_pixel(2, 2).0, [255, 255, 255]);
    let centre = rgb.get_pixel(128, 128).0;
    assert!(
        centre[0] > 120 && centre[1] < 90 && centre[2] < 90,
        "centre {centre:?}"
    );
    // Depth is 16-bit millimetres, 0 on the background, about 0.7–1.1 m on the boxes.
    let depth = image::open(dir.path("depth.png")).unwrap().to_luma16();
    assert_eq!(depth.get_pixel(2, 2).0, [0]);
    let d = depth.get_pixel(128, 128).0[0];
    assert!((650..1100).contains(&d), "depth {d} mm");
}

/// The main job on the shipped model, at reduced size (the full default is
/// `cargo run --release`, benchmarked in the README).
#[test]
fn main_job_writes_its_outputs() {
    let dir = Scratch::new("demo");
    let stdout = ok(nerfgrasp(
        &dir.0,
        &words("demo --image-size 32 --epochs 3 --trials 4 --grid 8"),
    ));
    assert!(
        stdout.contains("Score") && stdout.contains("ExecuteGrasp"),
        "{stdout}"
    );
    for name in [
        "out/input.png",
        "out/novel_side.png",
        "out/novel_side_depth.png",
        "out/novel_side_truth.png",
        "out/fitted_scene.json",
        "out/grasps.json",
        "out/scene_mesh.obj",
        "out/side_points.ply",
        "out/summary.md",
        "out/summary.json",
        "out/recording.rrd",
    ] {
        assert!(dir.path(name).exists(), "{name} missing");
    }
    assert_eq!(
        read_rgb(&dir.path("out/novel_side.png")).dimensions(),
        (32, 32)
    );
}

#[test]
fn neural_render_from_a_transforms_frame() {
    let dir = Scratch::new("neural");
    ok(nerfgrasp(
        &dir.0,
        &["init-weights", "--out", "w.safetensors", "--seed", "3"],
    ));
    dir.write(
        "transforms.json",
        r#"{"camera_angle_x": 0.6911, "w": 24, "h": 16, "frames": [
            {"file_path": "a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,2],[0,0,0,1]]},
            {"file_path": "b.png", "transform_matrix": [[1,0,0,0],[0,0,-1,-0.7],[0,1,0,0.06],[0,0,0,1]]}]}"#,
    );
    ok(nerfgrasp(
        &dir.0,
        &[
            "render",
            "--scene",
            &scene(),
            "--transforms",
            "transforms.json",
            "--frame",
            "1",
            "--weights",
            "w.safetensors",
            "--out",
            "n.png",
        ],
    ));
    let rgb = read_rgb(&dir.path("n.png"));
    assert_eq!(rgb.dimensions(), (24, 16));
    // An untrained decoder still tints the pixels whose rays cross a volume.
    assert!(rgb.pixels().any(|p| p.0 != [255, 255, 255]));
    assert!(rgb.pixels().any(|p| p.0 == [255, 255, 255]));
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "render",
            "--scene",
            &scene(),
            "--transforms",
            "transforms.json",
            "--frame",
            "5",
            "--weights",
            "w.safetensors",
            "--out",
            "x.png",
        ],
    ));
    assert!(err.contains("frame 5") && err.contains("2 frames"), "{err}");
    assert!(!dir.path("x.png").exists());
}

#[test]
fn bad_inputs_are_clear_errors_and_write_nothing() {
    let dir = Scratch::new("bad");
    let render = |scene: &str, extra: &[&str]| {
        let mut args = vec![
            "render", "--scene", scene, "--camera", "cam.json", "--out", "out.png",
        ];
        args.extend_from_slice(extra);
        fails(nerfgrasp(&dir.0, &args))
    };
    std::fs::copy(camera(), dir.path("cam.json")).unwrap();

    dir.write(
        "malformed.json",
        "{\n  \"objects\": [\n    {\"pose\": }\n  ]\n}",
    );
    let err = render("malformed.json", &["--field", "volumes"]);
    assert!(err.contains("malformed.json:3:"), "{err}");

    dir.write("scaled.json", r#"{"objects": [{"pose": {"matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}, "volume": {"sphere": {"radius": 0.1}}, "latent": []}]}"#);
    let err = render("scaled.json", &["--field", "volumes"]);
    assert!(
        err.contains("objects[0].pose") && err.contains("orthonormal"),
        "{err}"
    );

    dir.write("huge.json", r#"{"objects": [{"pose": {"translation": [1e999, 0, 0]}, "volume": {"sphere": {"radius": 0.1}}, "latent": []}]}"#);
    let err = render("huge.json", &["--field", "volumes"]);
    assert!(err.contains("huge.json:1:"), "{err}");

    dir.write("zero.json", r#"{"objects": [{"pose": {"translation": [0, 0, 0]}, "volume": {"box": {"half_extents": [0.1, 0, 0.1]}}, "latent": []}]}"#);
    let err = render("zero.json", &["--field", "volumes"]);
    assert!(
        err.contains("objects[0].volume") && err.contains("positive"),
        "{err}"
    );

    // Weights: missing, truncated, and a latent size that does not match the decoder.
    let err = render(&scene(), &["--weights", "missing.safetensors"]);
    assert!(err.contains("missing.safetensors"), "{err}");
    ok(nerfgrasp(
        &dir.0,
        &["init-weights", "--out", "w.safetensors"],
    ));
    let bytes = std::fs::read(dir.path("w.safetensors")).unwrap();
    std::fs::write(dir.path("cut.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let err = render(&scene(), &["--weights", "cut.safetensors"]);
    assert!(
        err.contains("cut.safetensors") && err.contains("truncated"),
        "{err}"
    );
    dir.write("short.json", r#"{"objects": [{"pose": {"translation": [0, 0, 0]}, "volume": {"sphere": {"radius": 0.1}}, "latent": [0.5, 0.5]}]}"#);
    let err = render("short.json", &["--weights", "w.safetensors"]);
    assert!(
        err.contains("short.json")
            && err.contains("objects[0].latent")
            && err.contains("latent_dim = 64"),
        "{err}"
    );
    let err = render(&scene(), &[]);
    assert!(err.contains("--weights"), "{err}");

    assert!(!dir.path("out.png").exists(), "a failed render left a file");
}
