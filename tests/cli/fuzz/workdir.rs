//! The files cases are made of: a scratch folder per kind, and the folder of failures, where
//! each input stays until its case has passed.

use std::path::{Path, PathBuf};

/// Where a case's input waits until the case passes.
pub fn failures_dir() -> PathBuf {
    std::env::temp_dir().join("nerfgrasp-fuzz-failures")
}

/// A kind's scratch folder under the per-process one; removed on drop, with the per-process
/// folder once the last kind is done.
pub struct WorkDir(pub PathBuf);

impl WorkDir {
    pub fn new(kind: &str) -> Self {
        let dir = std::env::temp_dir()
            .join(format!("nerfgrasp-fuzz-{}", std::process::id()))
            .join(kind);
        let _ = std::fs::remove_dir_all(&dir);
        create_dir(&dir);
        WorkDir(dir)
    }

    pub fn write(&self, file: &str, bytes: &[u8]) -> PathBuf {
        let path = self.0.join(file);
        if let Some(parent) = path.parent() {
            create_dir(parent);
        }
        std::fs::write(&path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        path
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
        if let Some(parent) = self.0.parent() {
            // Fails while another kind still has its folder there.
            let _ = std::fs::remove_dir(parent);
        }
    }
}

/// `create_dir_all`, tried again should another kind remove the per-process folder between
/// its steps.
pub fn create_dir(dir: &Path) {
    let mut result = std::fs::create_dir_all(dir);
    for _ in 0..3 {
        if result.is_ok() {
            return;
        }
        result = std::fs::create_dir_all(dir);
    }
    result.unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
}
