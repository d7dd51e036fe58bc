//! Applications on the nerfgrasp Bevy plugins, apart from the plugins themselves (as brush
//! keeps its apps apart from its libraries): the scene-script runner ([`script`]), the ECS
//! halves of the benchmarks ([`mod@bench`]) and, with feature `viewer`, a windowed viewer
//! (module `viewer`). The `nerfgrasp` command line is built on them; everything here uses only the
//! plugin crate's public API.

#![warn(missing_docs)]

pub mod bench;
pub mod script;
#[cfg(feature = "viewer")]
pub mod viewer;
