//! The fixed cases, replayed before the mutations: the files of `tests/fuzz_corpus/<kind>/`
//! (inputs that once failed) and the built-in regressions.

use std::path::PathBuf;

use super::kinds::{Flavor, Format, Kind};
use super::mutate::{find, splice};
use crate::cli::common::repo;

/// `tests/fuzz_corpus/`, a folder per kind.
pub fn root() -> PathBuf {
    repo().join("tests/fuzz_corpus")
}

/// The corpus files of a kind, by name.
pub fn files(kind: &str) -> Vec<(String, Vec<u8>)> {
    let Ok(entries) = std::fs::read_dir(root().join(kind)) else {
        return Vec::new();
    };
    let mut files: Vec<(String, Vec<u8>)> = entries
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            (!name.starts_with('.')).then(|| (name, std::fs::read(e.path()).unwrap()))
        })
        .collect();
    files.sort();
    files
}

/// Which of a kind's files a corpus file replaces: the seed file its name ends with
/// (`x.latents.safetensors` for a model's latents), else the first seed's.
pub fn target_for(kind: &Kind, name: &str) -> &'static str {
    kind.seeds
        .iter()
        .map(|s| s.file)
        .find(|file| {
            name.strip_suffix(file)
                .is_some_and(|rest| rest.ends_with('.'))
        })
        .unwrap_or(kind.seeds[0].file)
}

/// Inputs nested 100,000 deep, which once overflowed the stack in recursive parsers.
pub fn regressions(kind: &Kind) -> Vec<(&'static str, Vec<u8>)> {
    const DEEP: usize = 100_000;
    let seed: &[u8] = &kind.seeds[0].bytes;
    let nested = |open: &str, close: &str, inner: &[u8]| {
        [
            open.repeat(DEEP).as_bytes(),
            inner,
            close.repeat(DEEP).as_bytes(),
        ]
        .concat()
    };
    let after = |pattern: &[u8], piece: &[u8]| {
        let at = find(seed, pattern, 0).map_or(0, |i| i + pattern.len());
        splice(seed, at..at, piece)
    };
    match kind.seeds[0].format {
        Format::Text(Flavor::Json) => vec![
            ("nest-wrap-100000", nested("[", "]", seed)),
            (
                "nest-member-100000",
                after(
                    b"{",
                    &[b"\"nest\": ".as_slice(), &nested("[", "]", b""), b", "].concat(),
                ),
            ),
        ],
        Format::Text(Flavor::Ron) => vec![
            ("nest-wrap-100000", nested("(", ")", seed)),
            (
                "nest-open-100000",
                ["[".repeat(DEEP).as_bytes(), seed].concat(),
            ),
        ],
        Format::Text(Flavor::Xml) => {
            let robot = find(seed, b"<robot", 0).unwrap_or(0);
            let at = find(seed, b">", robot).map_or(0, |i| i + 1);
            vec![
                (
                    "nest-elements-100000",
                    splice(seed, at..at, &nested("<x>", "</x>", b"")),
                ),
                (
                    "nest-open-100000",
                    splice(seed, at..at, "<link>".repeat(DEEP).as_bytes()),
                ),
            ]
        }
        Format::Tensors => {
            let header = nested("[", "]", b"");
            let header = [b"{\"__metadata__\": ".as_slice(), &header, b"}"].concat();
            vec![(
                "nest-header-100000",
                [(header.len() as u64).to_le_bytes().as_slice(), &header].concat(),
            )]
        }
        _ => vec![],
    }
}
