//! Applications on the nerfgrasp Bevy plugins, apart from the plugins themselves (as brush
//! keeps its apps apart from its libraries): the scene-script runner ([`script`]), the ECS
//! halves of the benchmarks ([`bench`]) and, with feature `viewer`, a windowed viewer
//! ([`viewer`]). The `nerfgrasp` command line is built on them; everything here uses only the
//! plugin crate's public API.

pub mod bench;
pub mod script;
#[cfg(feature = "viewer")]
pub mod viewer;
