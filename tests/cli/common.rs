//! Running the binary in a scratch folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A scratch folder under the system temp dir, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("nerfgrasp-cli-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The repository root (where `scenes/` lives).
pub fn repo() -> &'static Path {
    // This test belongs to the CLI package in src/cli.
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Run `nerfgrasp args...` in `dir`, with the checkout's LPIPS weights (the binary looks for
/// them from its working directory up, and `dir` is a scratch folder elsewhere).
pub fn nerfgrasp(dir: &Path, args: &[&str]) -> Output {
    use nerfgrasp::metrics::lpips::{Lpips, WEIGHTS_VARIABLE};
    Command::new(env!("CARGO_BIN_EXE_nerfgrasp"))
        .args(args)
        .env(WEIGHTS_VARIABLE, Lpips::default_path())
        .current_dir(dir)
        .output()
        .expect("the binary runs")
}

/// Assert success and return stdout.
pub fn ok(output: Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "command failed: {stderr}");
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Assert a clean failure (an error message, exit code 1, no panic) and return stderr.
pub fn fails(output: Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(
        output.status.code(),
        Some(1),
        "expected exit code 1; stderr: {stderr}"
    );
    assert!(
        !stderr.contains("panicked"),
        "panicked instead of an error: {stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    stderr
}

/// Assert a command-line usage error (clap's exit code 2, no panic) and return stderr.
pub fn fails_usage(output: Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(
        output.status.code(),
        Some(2),
        "expected a usage error; stderr: {stderr}"
    );
    assert!(
        !stderr.contains("panicked") && stderr.starts_with("error: "),
        "{stderr}"
    );
    stderr
}

/// Decode a PNG written by the binary.
pub fn read_rgb(path: &Path) -> image::RgbImage {
    image::open(path).expect("a valid PNG").to_rgb8()
}

/// A command line's words (no quoting: for arguments without spaces).
pub fn words(line: &'static str) -> Vec<&'static str> {
    line.split_whitespace().collect()
}
