//! `pretrain`, `fit` and `eval views` from the command line, on a tiny generated dataset.

use super::common::*;

fn tiny_dataset(dir: &Scratch) {
    let args = [
        "dataset",
        "shoes",
        "--out",
        "ds",
        "--objects",
        "4",
        "--test",
        "1",
        "--views",
        "8",
        "--size",
        "32",
        "--spp",
        "1",
        "--cell",
        "0.008",
    ];
    ok(nerfgrasp(&dir.0, &args));
}

fn test_object(dir: &Scratch) -> String {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ds/dataset.json")).unwrap())
            .unwrap();
    manifest["split"]["test"][0].as_str().unwrap().to_string()
}

#[test]
fn pretrain_fit_render_and_evaluate() {
    let dir = Scratch::new("learning");
    tiny_dataset(&dir);
    let pretrain = [
        "pretrain",
        "--dataset",
        "ds",
        "--out",
        "m",
        "--steps",
        "12",
        "--rays",
        "128",
        "--images",
        "4",
        "--samples",
        "16",
        "--checkpoint-every",
        "6",
        "--no-grasps",
    ];
    let out = ok(nerfgrasp(&dir.0, &pretrain));
    assert!(out.contains("3 training objects"), "{out}");
    for f in [
        "m/decoders.safetensors",
        "m/latents.safetensors",
        "m/model.json",
        "m/checkpoint.safetensors",
        "m/train_log.jsonl",
    ] {
        assert!(dir.path(f).exists(), "{f} missing");
    }
    let log = std::fs::read_to_string(dir.path("m/train_log.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(log.lines().last().unwrap()).unwrap();
    assert_eq!(last["step"], 12, "{log}");

    // One-shot fit of the test object from its view 2, then render the fitted scene.
    let object = format!("ds/objects/{}", test_object(&dir));
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "fit",
            "--model",
            "m",
            "--object",
            &object,
            "--frame",
            "2",
            "--epochs",
            "3",
            "--samples",
            "16",
            "--out",
            "fitted.json",
        ],
    ));
    assert!(out.contains("PSNR on the input pixels"), "{out}");
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("fitted.json")).unwrap()).unwrap();
    assert_eq!(scene["objects"][0]["latent"].as_array().unwrap().len(), 64);
    let transforms = format!("{object}/transforms.json");
    ok(nerfgrasp(
        &dir.0,
        &[
            "render",
            "--scene",
            "fitted.json",
            "--transforms",
            &transforms,
            "--frame",
            "5",
            "--weights",
            "m/decoders.safetensors",
            "--out",
            "novel.png",
        ],
    ));
    assert_eq!(read_rgb(&dir.path("novel.png")).dimensions(), (32, 32));

    // The evaluation protocol at toy size; a rerun reuses the finished objects.
    let eval = [
        "eval",
        "views",
        "--model",
        "m",
        "--dataset",
        "ds",
        "--out",
        "ev",
        "--candidates",
        "2",
        "--held-out",
        "3",
        "--screen-epochs",
        "1",
        "--screen-views",
        "1",
        "--epochs",
        "2",
        "--few-view",
        "1,2",
        "--max-scenes",
        "0",
    ];
    let first = ok(nerfgrasp(&dir.0, &eval));
    for row in [
        "| PSNR ↑ |",
        "| SSIM ↑ |",
        "| LPIPS ↓ |",
        "no fit (mean latent)",
        "| 2 |",
    ] {
        assert!(first.contains(row), "{row} missing from {first}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ev/views.json")).unwrap()).unwrap();
    assert_eq!(report["objects"].as_array().unwrap().len(), 1);
    assert!(report["table"]["latent"]["psnr"].as_f64().unwrap() > 5.0);
    // LPIPS is a number wherever its weights are (and CI must have them).
    let lpips = report["table"]["latent"]["lpips"].as_f64();
    if nerfgrasp::metrics::lpips::Lpips::find().is_some() {
        assert!(lpips.is_some_and(|l| l.is_finite() && l >= 0.0), "{report}");
    } else {
        nerfgrasp::prerequisite::missing("eval views' LPIPS", "no LPIPS weights");
    }
    let cached = dir.path(&format!("ev/objects/{}.json", test_object(&dir)));
    assert!(cached.exists());
    assert_eq!(ok(nerfgrasp(&dir.0, &eval)), first);

    eval_grasps_with_diagnostics(&dir);
    eval_pick_in_a_falling_scene(&dir);
}

/// `eval pick` on one falling scene of two tiny shoes, at rest under the trials' physics: the
/// three rankings computed and executed in clutter trials, every grasp with its clutter score,
/// and a rerun read from the cache.
fn eval_pick_in_a_falling_scene(dir: &Scratch) {
    let falling = [
        "dataset",
        "falling",
        "--dataset",
        "ds",
        "--scenes",
        "1",
        "--min-objects",
        "2",
        "--max-objects",
        "2",
        "--views",
        "2",
        "--size",
        "32",
        "--spp",
        "1",
    ];
    ok(nerfgrasp(&dir.0, &falling));
    let args = [
        "eval",
        "pick",
        "--model",
        "m",
        "--dataset",
        "ds",
        "--out",
        "ep",
        "--trials",
        "2",
        "--epochs",
        "2",
        "--rehearse-proposals",
        "2",
        "--rehearse-trials",
        "2",
        "--rehearse-extra",
        "0",
    ];
    let out = ok(nerfgrasp(&dir.0, &args));
    for row in [
        "Grasps in clutter on 1 falling scenes (2 shoes)",
        "| surface candidates ranked by Φ, filtered |",
        "| the same, rehearsed on each fitted shape alone |",
        "| the same, then the best rehearsed among the fitted neighbours",
        "The scenes at rest under the trials' physics: 0 of the 2 shoes move",
        "| scene_0000 | 2 |",
    ] {
        assert!(out.contains(row), "{row} missing from {out}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ep/pick.json")).unwrap()).unwrap();
    let rows = report["scenes"][0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3, "{report}");
    for row in rows {
        let n = row["executed"]["grasps"].as_array().unwrap().len();
        assert!(n <= 5);
        assert_eq!(row["clutter"].as_array().unwrap().len(), n);
        assert_eq!(row["picked"].as_array().unwrap().len(), n);
        for picked in row["picked"].as_array().unwrap() {
            assert!(picked.as_u64().unwrap() < 2);
        }
    }
    assert!(dir.path("ep/fits/scenes/scene_0000.json").exists());
    assert_eq!(ok(nerfgrasp(&dir.0, &args)), out, "a rerun reads the cache");

    // Fitted from both of the scene's views; a third is refused before anything is fitted.
    let two_views = |views: &'static str, out: &'static str| {
        let mut a = args.to_vec();
        a[7] = out;
        a.extend(["--views", views]);
        nerfgrasp(&dir.0, &a)
    };
    let both = ok(two_views("2", "ep2"));
    assert!(
        both.contains("jointly from views 0 to 1 with instance masks"),
        "{both}"
    );
    let message = fails(two_views("3", "ep3"));
    assert!(
        message.contains("views") && message.contains("3 input views"),
        "{message}"
    );

    // Clearing the same table, from the same first fit.
    let clear = [
        "eval",
        "clear",
        "--model",
        "m",
        "--dataset",
        "ds",
        "--out",
        "ep",
        "--epochs",
        "2",
        "--refit-epochs",
        "1",
        "--rehearse",
        "--rehearse-proposals",
        "2",
        "--rehearse-trials",
        "2",
        "--rehearse-extra",
        "0",
        "--look-closer",
        "--latent-bound",
        "1",
    ];
    let out = ok(nerfgrasp(&dir.0, &clear));
    assert!(out.contains("| scene_0000 | 2 |"), "{out}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ep/clear.json")).unwrap()).unwrap();
    let scene = &report["scenes"][0];
    let picks = scene["picks"].as_array().unwrap();
    let cleared = scene["cleared"].as_u64().unwrap();
    assert!(!picks.is_empty() && picks.len() <= 4, "{report}");
    let placed = picks.iter().filter(|p| p["placed"] == true).count() as u64;
    assert_eq!(placed, cleared, "{report}");

    eval_ceiling_on_the_true_shoes(dir);
}

/// `eval ceiling` on the same falling scene: every shoe's candidates on its true mesh, each
/// with a clutter score, how it lies, the table's rows, and a rerun read from the cache.
fn eval_ceiling_on_the_true_shoes(dir: &Scratch) {
    let args = [
        "eval",
        "ceiling",
        "--dataset",
        "ds",
        "--out",
        "ec",
        "--candidates",
        "3",
        "--trials",
        "2",
    ];
    let out = ok(nerfgrasp(&dir.0, &args));
    for row in [
        "The hand's ceiling on 1 falling scenes",
        "| **all** | 2 |",
        "| scene_0000 |",
    ] {
        assert!(out.contains(row), "{row} missing from {out}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("ec/ceiling.json")).unwrap())
            .unwrap();
    let shoes = report["scenes"][0]["shoes"].as_array().unwrap();
    assert_eq!(shoes.len(), 2, "{report}");
    for shoe in shoes {
        let scores = shoe["scores"].as_array().unwrap();
        assert_eq!(scores.len() as u64, shoe["candidates"].as_u64().unwrap());
        assert!(scores.len() <= 3);
        for s in scores {
            let s = s.as_f64().unwrap();
            assert!((0.0..=1.0).contains(&s), "{report}");
        }
        assert!(shoe["lies"].is_string(), "{report}");
    }
    assert_eq!(ok(nerfgrasp(&dir.0, &args)), out, "a rerun reads the cache");
    let mut bad = args.to_vec();
    bad[7] = "0";
    let err = fails_usage(nerfgrasp(&dir.0, &bad));
    assert!(err.contains("--candidates"), "{err}");
}

/// `eval grasps --diagnose` on the tiny model: five distinct grasps, every diagnostic row
/// computed, and rows that differ where their inputs do.
fn eval_grasps_with_diagnostics(dir: &Scratch) {
    ok(nerfgrasp(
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
    let args = [
        "eval",
        "grasps",
        "--model",
        "m",
        "--dataset",
        "ds",
        "--out",
        "eg",
        "--trials",
        "2",
        "--epochs",
        "2",
        "--resolution",
        "8",
        "--diagnose",
    ];
    let out = ok(nerfgrasp(&dir.0, &args));
    for row in [
        "Label ceiling",
        "| test, 1 view |",
        "| test, 4 views |",
        "| train, pre-trained latents (head ceiling) |",
        "| train, 1 view (fit cost) |",
        "| refined with the field's geometry, then filtered |",
        "at least 3 cm apart",
        "Collider: its hulls stand up to",
    ] {
        assert!(out.contains(row), "{row} missing from {out}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("eg/grasps.json")).unwrap())
            .unwrap();
    let position = |g: &serde_json::Value| -> Vec<f64> {
        g["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    for ranking in ["filtered", "unfiltered", "refined"] {
        let executed = &report["objects"][0][ranking];
        let grasps = executed["grasps"].as_array().unwrap();
        assert!(!grasps.is_empty() || ranking != "unfiltered", "{report}");
        for (i, a) in grasps.iter().enumerate() {
            for b in &grasps[i + 1..] {
                let d: f64 = position(a)
                    .iter()
                    .zip(position(b))
                    .map(|(x, y)| (x - y).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(d >= 0.03 - 1e-6, "{ranking}: two grasps {d} m apart");
            }
        }
        let n = grasps.len();
        assert_eq!(executed["starts_in_object"].as_array().unwrap().len(), n);
        assert_eq!(executed["starts_in_fitted"].as_array().unwrap().len(), n);
    }
    let ceiling = report["label_ceiling"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&ceiling));
    let rows = report["diagnostics"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let psnr = |row: usize| rows[row]["objects"][0]["fit_psnr"].as_f64();
    // One view and four give different fits; the pre-trained latents are not fitted at all.
    assert!(
        psnr(0).is_some() && psnr(1).is_some() && psnr(0) != psnr(1),
        "{report}"
    );
    assert_eq!(psnr(2), None, "{report}");
    assert!(psnr(3).is_some());
    assert_eq!(
        rows[2]["objects"].as_array().unwrap().len(),
        3,
        "the training objects"
    );
    assert_eq!(rows[0]["objects"], report["objects"]);

    retrained_head_reuses_the_fits(dir, &args);
}

/// A model that differs only in its grasp head (`grasps train`) is evaluated again into the
/// same folder: the fits are reused as they were, the grasps are not (they are another model's).
fn retrained_head_reuses_the_fits(dir: &Scratch, args: &[&str]) {
    let id = test_object(dir);
    let fit = dir.path(&format!("eg/fits/objects/{id}.json"));
    let object = dir.path(&format!("eg/objects/{id}.json"));
    let modified = |p: &std::path::Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let (fit_bytes, fit_time, object_bytes) = (
        std::fs::read(&fit).unwrap(),
        modified(&fit),
        std::fs::read(&object).unwrap(),
    );
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "grasps",
            "train",
            "--model",
            "m",
            "--dataset",
            "ds",
            "--out",
            "m2",
            "--steps",
            "3",
            "--validation-objects",
            "0",
        ],
    ));
    assert!(out.contains("wrote m2"), "{out}");
    assert_eq!(
        std::fs::read(dir.path("m/latents.safetensors")).unwrap(),
        std::fs::read(dir.path("m2/latents.safetensors")).unwrap()
    );
    let args: Vec<&str> = args
        .iter()
        .map(|&a| if a == "m" { "m2" } else { a })
        .collect();
    ok(nerfgrasp(&dir.0, &args));
    assert_eq!(std::fs::read(&fit).unwrap(), fit_bytes);
    assert_eq!(modified(&fit), fit_time, "the fit was redone");
    // The contact sheet reuses the same fits: one row of two views, truth and fit each.
    let out = ok(nerfgrasp(
        &dir.0,
        &[
            "eval",
            "sheet",
            "--model",
            "m2",
            "--dataset",
            "ds",
            "--fits",
            "eg",
            "--views",
            "1,2",
            "--epochs",
            "2",
            "--out",
            "sheet.png",
        ],
    ));
    assert!(out.contains("wrote sheet.png"), "{out}");
    let sheet = image::open(dir.path("sheet.png")).unwrap();
    assert_eq!((sheet.width(), sheet.height()), (4 * 132 + 4, 132 + 4));
    assert_eq!(modified(&fit), fit_time, "the sheet redid the fit");
    assert_ne!(
        std::fs::read(&object).unwrap(),
        object_bytes,
        "the other model's grasps were reused"
    );
}

#[test]
fn bad_learning_inputs_are_clear_errors() {
    let dir = Scratch::new("learning-bad");
    tiny_dataset(&dir);
    ok(nerfgrasp(
        &dir.0,
        &[
            "pretrain",
            "--dataset",
            "ds",
            "--out",
            "m",
            "--steps",
            "2",
            "--rays",
            "64",
            "--images",
            "2",
            "--samples",
            "8",
            "--no-grasps",
        ],
    ));
    let object = format!("ds/objects/{}", test_object(&dir));
    let view = |k: &str| format!("{object}/images/000{k}.png");
    let camera = |size: u32| {
        let json = format!(
            r#"{{"w": {size}, "h": {size}, "fl_x": 30.0, "fl_y": 30.0, "cx": 12.0, "cy": 12.0,
                "transform_matrix": [[1, 0, 0, 0], [0, 0, -1, -1], [0, 1, 0, 0], [0, 0, 0, 1]]}}"#
        );
        dir.write(&format!("camera{size}.json"), &json)
            .display()
            .to_string()
    };
    let (camera, camera32) = (camera(24), camera(32));
    let object_box = dir.write("box.json", r#"{"pose": {"translation": [0, 0, 0], "rotation": [0, 0, 0, 1]}, "volume": {"sphere": {"radius": 0.2}}}"#);
    let object_box = object_box.display().to_string();
    // An image whose size is not its camera's.
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "fit",
            "--model",
            "m",
            "--image",
            &view("0"),
            "--camera",
            &camera,
            "--object-box",
            &object_box,
            "--out",
            "f.json",
        ],
    ));
    assert!(err.contains("32×32") && err.contains("24×24"), "{err}");
    // A mask that does not exist.
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "fit",
            "--model",
            "m",
            "--image",
            &view("0"),
            "--camera",
            &camera32,
            "--mask",
            "nope.png",
            "--object-box",
            &object_box,
            "--out",
            "f.json",
        ],
    ));
    assert!(err.contains("nope.png"), "{err}");
    // A model folder that is not one, and a frame the object does not have.
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "fit", "--model", "ds", "--object", &object, "--out", "f.json",
        ],
    ));
    assert!(err.contains("decoders.safetensors"), "{err}");
    let err = fails(nerfgrasp(
        &dir.0,
        &[
            "fit", "--model", "m", "--object", &object, "--frame", "99", "--out", "f.json",
        ],
    ));
    assert!(
        err.contains("transforms.json") && err.contains("99"),
        "{err}"
    );
    assert!(!dir.path("f.json").exists());
}
