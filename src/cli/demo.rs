//! The main job on the embedded default: what `cargo run --release` does with no arguments.
//! The shipped pick-and-place script (`scenes/pick_and_place.ron`, built into the binary), run
//! headless through the Bevy plugins: unseen shoes dropped on a table, one image, latents
//! fitted through the shipped model, novel views and depth scored against the truth, grasps
//! filtered across the scene, and the best one executed in physics; recorded for rerun.

use std::path::{Path, PathBuf};

use clap::Args;
use nerfgrasp::Result;

use super::scene::{SessionArgs, run_session};

/// The script the main job runs (the core crate embeds it: this package holds no copy).
pub const PICK_AND_PLACE: &str = nerfgrasp::MAIN_JOB_SCRIPT;

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Folder for the outputs.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    #[command(flatten)]
    session: SessionArgs,
}

impl Default for DemoArgs {
    fn default() -> Self {
        DemoArgs {
            out: "out".into(),
            session: SessionArgs::default(),
        }
    }
}

pub fn run(args: DemoArgs) -> Result<()> {
    super::lpips_weights::ensure();
    let label = Path::new("scenes/pick_and_place.ron (built in)");
    run_session(label, PICK_AND_PLACE, &args.out, &args.session)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// `cargo run --release` (no arguments) runs exactly what `nerfgrasp demo` runs.
    #[test]
    fn the_default_main_job_is_the_demo_with_its_defaults() {
        let cli = crate::Cli::parse_from(["nerfgrasp", "demo"]);
        let parsed = format!("{cli:?}");
        let default = format!("{:?}", DemoArgs::default());
        assert!(parsed.contains(&default), "{parsed} vs {default}");
    }

    #[test]
    fn the_built_in_script_is_the_shipped_one_and_checks() {
        let shipped = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../scenes/pick_and_place.ron"
        );
        assert_eq!(std::fs::read_to_string(shipped).unwrap(), PICK_AND_PLACE);
        let path = Path::new("pick_and_place.ron");
        let script = bevy_nerfgrasp_app::script::Script::parse(path, PICK_AND_PLACE).unwrap();
        bevy_nerfgrasp_app::script::check(path, PICK_AND_PLACE, &script).unwrap();
        // Its outputs stay clear of the default recording.
        let out = Path::new("out");
        let rrd = out.join("recording.rrd");
        bevy_nerfgrasp_app::script::check_outputs(
            path,
            PICK_AND_PLACE,
            &script,
            out,
            Some(rrd.as_path()),
        )
        .unwrap();
    }
}
