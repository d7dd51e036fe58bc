//! `nerfgrasp grasps ...` from the command line.

use super::common::*;

#[test]
fn annotate_verify_and_show_on_a_tiny_dataset() {
    let dir = Scratch::new("grasps");
    ok(nerfgrasp(
        &dir.0,
        &[
            "dataset",
            "shoes",
            "--out",
            "ds",
            "--objects",
            "2",
            "--test",
            "1",
            "--views",
            "1",
            "--size",
            "8",
            "--spp",
            "1",
            "--cell",
            "0.008",
        ],
    ));
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "annotate",
            "--dataset",
            "ds",
            "--candidates",
            "4",
            "--trials",
            "2",
        ],
    ));
    assert!(out.contains("score histogram"), "{out}");
    let table = ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "sensitivity",
            "--dataset",
            "ds",
            "--objects",
            "1",
            "--grasps",
            "2",
            "--trials",
            "1",
            "--out",
            "sensitivity.md",
        ],
    ));
    for row in [
        "| defaults |",
        "| finger force (N) | 10.0000 |",
        "| friction | 2.0000 |",
    ] {
        assert!(table.contains(row), "{row} missing from {table}");
    }
    assert_eq!(
        std::fs::read_to_string(dir.path("sensitivity.md")).unwrap(),
        table
    );
    let object = "ds/objects/shoe_0000";
    let grasps = format!("{object}/grasps.json");
    assert!(dir.path(&grasps).exists());
    ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "verify",
            "--object",
            object,
            "--grasps",
            &grasps,
            "--trials",
            "2",
            "--out",
            "scored.json",
        ],
    ));
    let scored: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(dir.path("scored.json")).unwrap()).unwrap();
    assert!(
        !scored.is_empty()
            && scored.iter().all(|g| g["score"]
                .as_f64()
                .is_some_and(|s| (0.0..=1.0).contains(&s)))
    );
    ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "show",
            "--object",
            object,
            "--grasps",
            &grasps,
            "--out",
            "grasp.png",
            "--size",
            "48",
        ],
    ));
    assert_eq!(read_rgb(&dir.path("grasp.png")).dimensions(), (96, 48));
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "grasps", "show", "--object", object, "--grasps", &grasps, "--index", "99", "--out",
            "x.png",
        ],
    ));
    assert!(err.contains("grasp 99"), "{err}");
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "annotate",
            "--dataset",
            "ds",
            "--gripper",
            "missing.urdf",
        ],
    ));
    assert!(err.contains("missing.urdf"), "{err}");
    let err = fails_usage(nerfgrasp(
        &dir.0,
        &["grasps", "annotate", "--dataset", "ds", "--shard", "3/2"],
    ));
    assert!(err.contains("--shard") && err.contains("3/2"), "{err}");
}
