//! `nerfgrasp dataset ...` from the command line.

use super::common::*;

#[test]
fn shoes_then_falling_scenes_then_a_contact_sheet() {
    let dir = Scratch::new("dataset");
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "shoes",
            "--out",
            "ds",
            "--objects",
            "6",
            "--views",
            "2",
            "--size",
            "24",
            "--spp",
            "1",
            "--cell",
            "0.008",
        ],
    ));
    assert!(
        out.contains("5 train / 1 test") || out.contains("train /"),
        "{out}"
    );
    // Re-running the finished job does nothing new and succeeds.
    ok(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "shoes",
            "--out",
            "ds",
            "--objects",
            "6",
            "--views",
            "2",
            "--size",
            "24",
            "--spp",
            "1",
            "--cell",
            "0.008",
        ],
    ));
    // Other settings into the same folder are refused.
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "shoes",
            "--out",
            "ds",
            "--objects",
            "7",
            "--views",
            "2",
            "--size",
            "24",
            "--spp",
            "1",
            "--cell",
            "0.008",
        ],
    ));
    assert!(err.contains("other settings"), "{err}");
    ok(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "falling",
            "--dataset",
            "ds",
            "--scenes",
            "1",
            "--views",
            "2",
            "--size",
            "24",
            "--spp",
            "1",
        ],
    ));
    for f in [
        "ds/scenes/scene_0000/scene.json",
        "ds/scenes/scene_0000/transforms.json",
        "ds/scenes/scene_0000/masks/0001.png",
    ] {
        assert!(dir.path(f).exists(), "{f} missing");
    }
    ok(nerfgrasp(
        &dir.0,
        &["dataset", "sheet", "--dataset", "ds", "--out", "sheet.png"],
    ));
    assert!(read_rgb(&dir.path("sheet.png")).width() >= 24);
}

#[test]
fn importing_an_empty_folder_is_a_clear_error() {
    let dir = Scratch::new("import-empty");
    std::fs::create_dir_all(dir.path("models")).unwrap();
    let err = fails(nerfgrasp(
        &dir.0,
        &["dataset", "meshes", "--input", "models", "--out", "ds"],
    ));
    assert!(err.contains("no .obj or .urdf files"), "{err}");
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "falling",
            "--dataset",
            "nowhere",
            "--scenes",
            "1",
        ],
    ));
    assert!(err.contains("nowhere"), "{err}");
}
