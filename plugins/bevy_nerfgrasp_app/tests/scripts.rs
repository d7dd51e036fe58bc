//! Scene scripts run headless through the plugin: a pile of analytic boxes cleared into the
//! bin by `ClearTable`, deterministically.

use std::path::PathBuf;

use nerfgrasp::field::FieldConfig;
use nerfgrasp::train::model::{Model, ModelRecord};

/// A model whose density is the same high value everywhere (its density head a constant), so
/// that every object's fitted shape is its box: boxes in a scene are then boxes to the
/// renderer, the filter and the proposals alike, whatever the latents.
fn box_filling_model(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bevy-nerfgrasp-{tag}-{}", std::process::id()));
    let mut model = Model::fresh(FieldConfig::default(), 3).unwrap();
    model.params.density.weight.fill(0.0);
    model.params.density.bias.fill(2000.0);
    model
        .save(&dir, &ModelRecord::untrained(3, "test"))
        .unwrap();
    dir
}

/// Three boxes dropped into a pile (one on another, one beside) and cleared into the bin by the
/// `ClearTable` command: what each pick did, without its timings.
fn clear_three_boxes(
    model: &std::path::Path,
    out: &std::path::Path,
) -> (usize, Vec<(String, bool, bool)>) {
    let script = format!(
        r#"(
    model: Some("{}"),
    image_size: 32,
    bin: Some((centre: (0.0, -0.35), inner_size: (0.24, 0.2))),
    objects: [
        (name: "left", from: Cuboid(half_extents: (0.03, 0.02, 0.02), color: (0.8, 0.2, 0.2)), at: Some((position: (0.0, -0.05, 0.021), yaw: 0.0))),
        (name: "right", from: Cuboid(half_extents: (0.03, 0.02, 0.02), color: (0.2, 0.7, 0.2)), at: Some((position: (0.0, 0.05, 0.021), yaw: 0.0))),
        (name: "top", from: Cuboid(half_extents: (0.025, 0.018, 0.018), color: (0.2, 0.3, 0.8)), at: Some((position: (0.0, -0.05, 0.06), yaw: 20.0))),
    ],
    cameras: [Orbit(name: "input", azimuth: -60.0, elevation: 50.0, distance: 0.6)],
    commands: [
        Drop(),
        Photograph(camera: "input", file: "input.png"),
        Fit(camera: "input", objects: ["left", "right", "top"], epochs: Some(2)),
        ClearTable(camera: "input", epochs: 2, photos: Some("photos"), rehearse: true),
    ],
)"#,
        model.display()
    );
    let summary = bevy_nerfgrasp_app::script::run_text(
        &out.join("clear.ron"),
        &script,
        &bevy_nerfgrasp_app::script::Overrides::default(),
        out,
        None,
        |_| {},
        &|_, _, _| {},
    )
    .unwrap();
    let clearing = summary.steps[3].clearing.clone().expect("a clearing");
    assert_eq!(clearing.present, 3);
    // A photograph after every pick that left something on the table, listed as written.
    let photos = &summary.steps[3].files;
    assert_eq!(
        photos.len(),
        clearing
            .picks
            .iter()
            .filter(|p| p.refit_psnr.is_some())
            .count()
    );
    for file in photos {
        assert!(out.join(file).is_file(), "{file}");
    }
    let picks = clearing
        .picks
        .iter()
        .map(|p| (p.object.clone().unwrap_or_default(), p.held, p.placed))
        .collect();
    (clearing.cleared, picks)
}

#[test]
fn a_scripted_pile_of_three_boxes_is_cleared_into_the_bin_deterministically() {
    let model = box_filling_model("clear");
    let out = std::env::temp_dir().join(format!("bevy-nerfgrasp-clear-out-{}", std::process::id()));
    let (cleared, picks) = clear_three_boxes(&model, &out.join("a"));
    assert_eq!(cleared, 3, "{picks:?}");
    // Most picks carry their box into the bin.
    assert!(picks.iter().filter(|p| p.2).count() >= 2, "{picks:?}");
    assert_eq!(clear_three_boxes(&model, &out.join("b")), (cleared, picks));
}
