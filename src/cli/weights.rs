//! `nerfgrasp init-weights`: a freshly initialised decoder file.

use std::path::PathBuf;

use clap::Args;
use nerfgrasp::Result;
use nerfgrasp::field::{DecoderParams, FieldConfig, weights};

#[derive(Args, Debug)]
pub struct InitWeightsArgs {
    /// Where to write the weights file.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the initialisation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: InitWeightsArgs) -> Result<()> {
    let params = DecoderParams::init(FieldConfig::default(), args.seed)?;
    weights::save(&args.out, &params)?;
    println!(
        "wrote {} (radiance decoder {} parameters, grasp head {} more)",
        args.out.display(),
        params.radiance_params(),
        params.grasp_head_params()
    );
    Ok(())
}
