//! End-to-end tests of the `nerfgrasp` binary: what a user types, what lands on disk, and how
//! bad input is reported. One test binary; the modules group the commands.

mod cli {
    pub mod common;
    mod dataset;
    mod grasps;
    mod learning;
    mod outputs;
    mod render;
    mod scenes;
    #[cfg(feature = "viewer")]
    mod view;
}
