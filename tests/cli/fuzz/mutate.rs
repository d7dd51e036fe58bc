//! Mutating a seed: one to three rounds, each by its format's mutator, and what every mutator
//! shares: the format-blind mutations, choices read from `Unstructured` (so that the same
//! bytes always make the same input), and byte splicing.

use std::ops::Range;

use arbitrary::Unstructured;

use super::kinds::{Format, Seed};
use super::{png, safetensors, stl, text};

/// What a choice read from `Unstructured` returns.
pub type ArbResult<T> = arbitrary::Result<T>;

/// Most bytes one mutation may add (duplications and nesting are cut to fit).
pub const MAX_GROWTH: usize = 2 << 20;

/// An index below `n` (0 where `n` is 0 or 1).
pub fn below(u: &mut Unstructured, n: usize) -> ArbResult<usize> {
    if n <= 1 {
        Ok(0)
    } else {
        u.int_in_range(0..=n - 1)
    }
}

/// One of `choices`, which must not be empty.
pub fn pick<'b, T>(u: &mut Unstructured, choices: &'b [T]) -> ArbResult<&'b T> {
    Ok(&choices[below(u, choices.len())?])
}

pub fn random_bytes(u: &mut Unstructured, n: usize) -> Vec<u8> {
    (0..n).map(|_| u.arbitrary::<u8>().unwrap_or(0)).collect()
}

/// `src` with `range` replaced by `with`.
pub fn splice(src: &[u8], range: Range<usize>, with: &[u8]) -> Vec<u8> {
    [&src[..range.start], with, &src[range.end..]].concat()
}

/// Where `needle` first stands in `haystack`, at `from` or after.
pub fn find(haystack: &[u8], needle: &[u8], from: usize) -> Option<usize> {
    if needle.is_empty() || from >= haystack.len() {
        return None;
    }
    haystack[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .map(|i| i + from)
}

/// `piece` repeated `times`, fewer where that would pass [`MAX_GROWTH`].
pub fn repeat_capped(piece: &[u8], times: usize) -> Vec<u8> {
    piece.repeat(times.min(MAX_GROWTH / piece.len().max(1)).max(1))
}

/// One to three mutations of a seed, each on the result of the last.
pub fn mutate(seed: &Seed, u: &mut Unstructured) -> Vec<u8> {
    let rounds = u.int_in_range(1..=3u8).unwrap_or(1);
    let mut bytes = seed.bytes.clone();
    for _ in 0..rounds {
        let next = match seed.format {
            Format::Text(flavor) => text::mutate(&bytes, flavor, u),
            Format::Png => png::mutate(&bytes, u),
            Format::Tensors => safetensors::mutate(&bytes, u),
            Format::BinaryStl => stl::mutate(&bytes, u),
        };
        match next {
            Ok(next) => bytes = next,
            Err(_) => break,
        }
        if bytes.len() > MAX_GROWTH {
            break;
        }
    }
    bytes
}

/// Format-blind: truncation, byte flips, inserted bytes.
pub fn generic(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    match u.int_in_range(0..=2u8)? {
        0 => truncate(src, u),
        1 => flip_bytes(src, u),
        _ => insert_random(src, u),
    }
}

pub fn truncate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let at = below(u, src.len())?;
    Ok(src[..at].to_vec())
}

pub fn flip_bytes(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let mut bytes = src.to_vec();
    if bytes.is_empty() {
        bytes.push(u.arbitrary()?);
        return Ok(bytes);
    }
    for _ in 0..u.int_in_range(1..=8u8)? {
        let i = below(u, bytes.len())?;
        if u.arbitrary::<bool>()? {
            bytes[i] ^= 1u8 << u.int_in_range(0..=7u8)?;
        } else {
            bytes[i] = u.arbitrary()?;
        }
    }
    Ok(bytes)
}

pub fn insert_random(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let at = below(u, src.len() + 1)?;
    let n = u.int_in_range(1..=64usize)?;
    let bytes = random_bytes(u, n);
    Ok(splice(src, at..at, &bytes))
}
