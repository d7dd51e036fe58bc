//! Bounds on the command line's sizes. Every flag that sizes an allocation or a run (image
//! sides, samples per ray, grids, trials, candidates) is checked against the library's
//! documented cap as it is parsed, so that the error names the flag and the range.

use clap::builder::RangedU64ValueParser;

/// A count flag in `min..=max`; clap's error names the flag and the range.
pub fn count(min: usize, max: usize) -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::new().range(min as u64..=max as u64)
}

/// A square image's side, within [`MAX_IMAGE_SIDE`](nerfgrasp::camera::MAX_IMAGE_SIDE) and,
/// squared, [`MAX_IMAGE_PIXELS`](nerfgrasp::camera::MAX_IMAGE_PIXELS).
pub fn image_side(text: &str) -> Result<u32, String> {
    let side: u32 = text
        .parse()
        .map_err(|e| format!("not a whole number of pixels: {e}"))?;
    nerfgrasp::camera::check_image_size(side, side)?;
    Ok(side)
}

/// Antialiasing samples per pixel, within
/// [`MAX_SPP`](nerfgrasp::data::groundtruth::MAX_SPP).
pub fn spp(text: &str) -> Result<u32, String> {
    let spp: u32 = text
        .parse()
        .map_err(|e| format!("not a whole number of samples: {e}"))?;
    let max = nerfgrasp::data::groundtruth::MAX_SPP;
    if (1..=max).contains(&spp) {
        Ok(spp)
    } else {
        Err(format!("{spp} is not in 1..={max}"))
    }
}

/// A fraction in 0..=1 (a score threshold).
pub fn fraction(text: &str) -> Result<f32, String> {
    let value: f32 = text.parse().map_err(|e| format!("not a number: {e}"))?;
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(format!("{value} is not in 0..=1"))
    }
}

/// A finite number > 0 (a learning rate).
pub fn positive(text: &str) -> Result<f32, String> {
    let value: f32 = text.parse().map_err(|e| format!("not a number: {e}"))?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!("{value} is not a finite number > 0"))
    }
}

/// A finite number ≥ 0 (a density threshold).
pub fn non_negative(text: &str) -> Result<f32, String> {
    let value: f32 = text.parse().map_err(|e| format!("not a number: {e}"))?;
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(format!("{value} is not a finite number ≥ 0"))
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    fn parse(args: &[&str]) -> Result<crate::Cli, String> {
        crate::Cli::try_parse_from(std::iter::once("nerfgrasp").chain(args.iter().copied()))
            .map_err(|e| e.to_string())
    }

    /// Unbounded sizes on the command line once reached allocations that exhausted memory or
    /// loops that never ended; each is refused as it is parsed, naming the flag.
    #[test]
    fn sizes_past_the_caps_are_refused_naming_the_flag() {
        let scene = ["--scene", "s.json", "--out", "o"];
        let cases: Vec<(Vec<&str>, &str)> = vec![
            (vec!["dataset", "shoes", "--size", "100000"], "--size"),
            (vec!["dataset", "shoes", "--size", "0"], "--size"),
            // Within the side cap, past the pixel cap.
            (vec!["dataset", "falling", "--size", "8192"], "--size"),
            (vec!["grasps", "show", "--size", "4294967295"], "--size"),
            (vec!["bench", "render", "--size", "9000"], "--size"),
            (vec!["bench", "fit", "--size", "9000"], "--size"),
            (vec!["bench", "groundtruth", "--size", "9000"], "--size"),
            (vec!["bench", "gpu", "--size", "9000"], "--size"),
            (
                vec!["bench", "render", "--occupancy-resolution", "0"],
                "--occupancy-resolution",
            ),
            (
                vec!["bench", "render", "--occupancy-resolution", "100000"],
                "--occupancy-resolution",
            ),
            (
                vec!["bench", "fit", "--occupancy-threshold=-1"],
                "--occupancy-threshold",
            ),
            (
                vec!["bench", "fit", "--occupancy-threshold", "NaN"],
                "--occupancy-threshold",
            ),
            (
                vec!["bench", "render", "--termination", "2"],
                "--termination",
            ),
            (vec!["bench", "fit", "--sparse-lr", "0"], "--sparse-lr"),
            (vec!["bench", "fit", "--sparse-lr", "inf"], "--sparse-lr"),
            (
                [
                    &["render", "--camera", "c.json"][..],
                    &scene[..],
                    &["--samples", "1000000"][..],
                ]
                .concat(),
                "--samples",
            ),
            (
                [
                    &["export", "depth", "--camera", "c.json"][..],
                    &scene[..],
                    &["--samples", "0"][..],
                ]
                .concat(),
                "--samples",
            ),
            (vec!["fit", "--samples", "99999999999"], "--samples"),
            (vec!["fit", "--epochs", "99999999999"], "--epochs"),
            (
                vec!["eval", "clear", "--model", "m", "--refit-epochs", "0"],
                "--refit-epochs",
            ),
            (
                vec!["eval", "clear", "--model", "m", "--clearance=-0.01"],
                "--clearance",
            ),
            (
                vec!["eval", "clear", "--model", "m", "--clearance", "NaN"],
                "--clearance",
            ),
            (vec!["pretrain", "--samples", "2000"], "--samples"),
            (
                [
                    &["export", "voxels"][..],
                    &scene[..],
                    &["--resolution", "100000"][..],
                ]
                .concat(),
                "--resolution",
            ),
            (
                [
                    &["export", "mesh"][..],
                    &scene[..],
                    &["--resolution", "1"][..],
                ]
                .concat(),
                "--resolution",
            ),
            (
                [&["grasp"][..], &scene[..], &["--resolution", "100000"][..]].concat(),
                "--resolution",
            ),
            (
                vec!["bench", "grasp", "--resolution", "100000"],
                "--resolution",
            ),
            (
                vec!["scene", "run", "s.ron", "--image-size", "100000"],
                "--image-size",
            ),
            (vec!["scene", "run", "s.ron", "--grid", "100000"], "--grid"),
            (
                vec!["scene", "run", "s.ron", "--trials", "100000000"],
                "--trials",
            ),
            (vec!["demo", "--image-size", "8192"], "--image-size"),
            (
                vec!["grasps", "annotate", "--trials", "100000000"],
                "--trials",
            ),
            (
                vec!["grasps", "annotate", "--candidates", "100000000"],
                "--candidates",
            ),
            (vec!["grasps", "verify", "--trials", "0"], "--trials"),
            (
                vec!["bench", "physics", "--trials", "100000000"],
                "--trials",
            ),
            (
                [
                    &["grasp"][..],
                    &scene[..],
                    &["--rehearse-extra", "100000"][..],
                ]
                .concat(),
                "--rehearse-extra",
            ),
            (
                [
                    &["grasp"][..],
                    &scene[..],
                    &["--rehearse-min-score", "1.5"][..],
                ]
                .concat(),
                "--rehearse-min-score",
            ),
            (
                vec![
                    "eval",
                    "grasps",
                    "--model",
                    "m",
                    "--rehearse-min-score",
                    "nan",
                ],
                "--rehearse-min-score",
            ),
        ];
        for (args, flag) in cases {
            let e = parse(&args).map(|_| ()).unwrap_err();
            assert!(
                e.contains("invalid value") && e.contains(flag),
                "{args:?}: {e}"
            );
        }
    }

    #[test]
    fn sizes_within_the_caps_parse() {
        let cases: [&[&str]; 4] = [
            &["dataset", "shoes", "--size", "4096"],
            &[
                "scene",
                "run",
                "s.ron",
                "--image-size",
                "64",
                "--grid",
                "16",
                "--trials",
                "5",
            ],
            &[
                "grasps",
                "annotate",
                "--trials",
                "50",
                "--candidates",
                "200",
            ],
            &["bench", "physics", "--trials", "1000"],
        ];
        for args in cases {
            parse(args).unwrap();
        }
    }
}
