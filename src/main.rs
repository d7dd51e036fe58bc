//! The `nerfgrasp` command line. With no arguments it runs the main job on the embedded default.

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// burn allocates a fresh buffer per tensor op; mimalloc reuses freed ones instead of returning
/// them to the OS, which removes most page-fault time from training and fitting.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
