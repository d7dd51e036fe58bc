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
    // Two shards of the same job into another folder write the same files.
    let settings = [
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
    ];
    for shard in ["0/2", "1/2"] {
        let mut args = vec!["dataset", "shoes", "--out", "sharded", "--shard", shard];
        args.extend(settings);
        let out = ok(nerfgrasp(&dir.0, &args));
        assert!(
            out.contains(&format!("shard {shard}: 3 of the shoes")),
            "{out}"
        );
    }
    assert_eq!(files(&dir.path("ds")), files(&dir.path("sharded")));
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

/// Every file under `root` (relative path → bytes), the job locks left out.
fn files(root: &std::path::Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if !p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(".nerfgrasp"))
            {
                let bytes = std::fs::read(&p).unwrap();
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), bytes);
            }
        }
    }
    out
}
