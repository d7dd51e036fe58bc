//! PNG: header fields, chunk lengths, chunks and image data, with CRCs recomputed so that the
//! decoder gets past them.

use std::ops::Range;

use arbitrary::Unstructured;

use super::mutate::{
    ArbResult, below, flip_bytes, generic, insert_random, pick, random_bytes, repeat_capped,
    splice, truncate,
};

/// Widths and heights: none, tiny, either side of the caps (8192 a side, 4096² pixels), and
/// past what memory holds.
const SIDES: &[u32] = &[
    0,
    1,
    2,
    255,
    4096,
    4097,
    8191,
    8192,
    8193,
    16_384,
    65_535,
    65_536,
    100_000,
    1 << 24,
    0x7fff_ffff,
    0x8000_0000,
    u32::MAX,
];

/// CRC-32 as PNG chunks use it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A chunk of the file, where it stands.
#[derive(Clone, Copy)]
struct Chunk {
    /// Offset of its length field.
    at: usize,
    len: usize,
    kind: [u8; 4],
}

impl Chunk {
    fn data(&self) -> Range<usize> {
        self.at + 8..self.at + 8 + self.len
    }

    fn end(&self) -> usize {
        self.at + 12 + self.len
    }
}

fn chunks(b: &[u8]) -> Vec<Chunk> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 12 <= b.len() {
        let len = u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
        if at + 12 + len > b.len() {
            break;
        }
        let kind = [b[at + 4], b[at + 5], b[at + 6], b[at + 7]];
        out.push(Chunk { at, len, kind });
        at += 12 + len;
    }
    out
}

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let body = [kind.as_slice(), data].concat();
    [
        (data.len() as u32).to_be_bytes().as_slice(),
        &body,
        &crc32(&body).to_be_bytes(),
    ]
    .concat()
}

fn refresh_crc(b: &mut [u8], c: Chunk) {
    let crc = crc32(&b[c.at + 4..c.at + 8 + c.len]);
    b[c.at + 8 + c.len..c.end()].copy_from_slice(&crc.to_be_bytes());
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + u32::from(x)) % 65_521;
        b = (b + a) % 65_521;
    }
    (b << 16) | a
}

/// A valid zlib stream of stored blocks holding `data`.
fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = if data.is_empty() {
        vec![&[]]
    } else {
        data.chunks(65_535).collect()
    };
    for (i, block) in blocks.iter().enumerate() {
        out.push(u8::from(i + 1 == blocks.len()));
        let n = block.len() as u16;
        out.extend(n.to_le_bytes());
        out.extend((!n).to_le_bytes());
        out.extend_from_slice(block);
    }
    out.extend(adler32(data).to_be_bytes());
    out
}

pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let cs = chunks(src);
    let ihdr = cs
        .first()
        .copied()
        .filter(|c| &c.kind == b"IHDR" && c.len >= 13);
    let idats: Vec<Chunk> = cs.iter().copied().filter(|c| &c.kind == b"IDAT").collect();
    let mut b = src.to_vec();
    let out: Option<Vec<u8>> = match u.int_in_range(0..=13u8)? {
        // The 59-byte file that claims 100000²: width and height, CRC recomputed.
        0..=2 => match ihdr {
            Some(c) => {
                let d = c.data().start;
                let (w, h) = (*pick(u, SIDES)?, *pick(u, SIDES)?);
                match below(u, 3)? {
                    0 => b[d..d + 4].copy_from_slice(&w.to_be_bytes()),
                    1 => b[d + 4..d + 8].copy_from_slice(&h.to_be_bytes()),
                    _ => {
                        b[d..d + 4].copy_from_slice(&w.to_be_bytes());
                        b[d + 4..d + 8].copy_from_slice(&h.to_be_bytes());
                    }
                }
                refresh_crc(&mut b, c);
                Some(b)
            }
            None => None,
        },
        // Bit depth, colour type, compression, filter, interlace.
        3 => match ihdr {
            Some(c) => {
                let field = below(u, 5)?;
                let values: &[u8] = match field {
                    0 => &[0, 1, 2, 3, 4, 8, 16, 32, 255],
                    1 => &[0, 1, 2, 3, 4, 5, 6, 7, 255],
                    4 => &[0, 1, 2, 255],
                    _ => &[0, 1, 255],
                };
                b[c.data().start + 8 + field] = *pick(u, values)?;
                refresh_crc(&mut b, c);
                Some(b)
            }
            None => None,
        },
        // A chunk's length field (not covered by its CRC).
        4 => {
            if cs.is_empty() {
                None
            } else {
                let c = *pick(u, &cs)?;
                let len = c.len as u32;
                let values = [
                    0,
                    1,
                    len.wrapping_sub(1),
                    len.wrapping_add(1),
                    0x7fff_ffff,
                    0x8000_0000,
                    u32::MAX,
                    1 << 24,
                    1 << 30,
                ];
                b[c.at..c.at + 4].copy_from_slice(&pick(u, &values)?.to_be_bytes());
                Some(b)
            }
        }
        // Corrupt compressed data, CRC recomputed.
        5 => {
            if idats.is_empty() {
                None
            } else {
                let c = *pick(u, &idats)?;
                if c.len > 0 {
                    for _ in 0..u.int_in_range(1..=4u8)? {
                        let i = c.data().start + below(u, c.len)?;
                        b[i] = u.arbitrary()?;
                    }
                }
                refresh_crc(&mut b, c);
                Some(b)
            }
        }
        // A chunk dropped (IHDR, IDAT, IEND...).
        6 => {
            if cs.is_empty() {
                None
            } else {
                let c = *pick(u, &cs)?;
                Some(splice(src, c.at..c.end(), b""))
            }
        }
        // A chunk repeated.
        7 => {
            if cs.is_empty() {
                None
            } else {
                let c = *pick(u, &cs)?;
                let times = *pick(u, &[1usize, 2, 100, 10_000])?;
                let piece = repeat_capped(&src[c.at..c.end()], times);
                Some(splice(src, c.end()..c.end(), &piece))
            }
        }
        // A chunk put in after IHDR or before the last chunk.
        8 | 9 => {
            let extra = extra_chunk(u)?;
            let at = match (ihdr, cs.last()) {
                (Some(h), Some(last)) => {
                    if u.arbitrary::<bool>()? {
                        h.end()
                    } else {
                        last.at
                    }
                }
                _ => 8.min(src.len()),
            };
            Some(splice(src, at..at, &extra))
        }
        // The image data replaced by a valid zlib stream of too little, too much or
        // badly filtered data.
        10 => {
            if idats.is_empty() {
                None
            } else {
                let n = *pick(u, &[0usize, 1, 2, 17, 64, 1000, 100_000])?;
                let data = random_bytes(u, n);
                let first = idats[0];
                let mut out = src[..first.at].to_vec();
                out.extend(chunk(b"IDAT", &zlib_stored(&data)));
                let mut at = first.at;
                for c in cs.iter().filter(|c| c.at >= first.at) {
                    if &c.kind != b"IDAT" {
                        out.extend_from_slice(&src[c.at..c.end()]);
                    }
                    at = c.end();
                }
                out.extend_from_slice(&src[at..]);
                Some(out)
            }
        }
        11 => Some(truncate(src, u)?),
        12 => Some(flip_bytes(src, u)?),
        _ => Some(insert_random(src, u)?),
    };
    match out {
        Some(out) => Ok(out),
        None => generic(src, u),
    }
}

/// A side for a header chunk, from [`SIDES`].
fn side(u: &mut Unstructured) -> ArbResult<[u8; 4]> {
    Ok(pick(u, SIDES)?.to_be_bytes())
}

/// Up to 64 random bytes.
fn junk(u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    let n = below(u, 65)?;
    Ok(random_bytes(u, n))
}

/// A chunk the seed does not have: animation control with huge frames, a palette of the
/// wrong size, compressed text or a colour profile of junk, a second IHDR, an unknown
/// critical chunk...
fn extra_chunk(u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    Ok(match u.int_in_range(0..=11u8)? {
        0 => {
            let frames = *pick(u, &[0u32, 1, 2, u32::MAX])?;
            chunk(b"acTL", &[frames.to_be_bytes(), [0; 4]].concat())
        }
        1 => {
            let (w, h) = (side(u)?, side(u)?);
            let offset = pick(u, &[0u32, 1, u32::MAX])?.to_be_bytes();
            let tail = [
                0,
                1,
                0,
                1,
                *pick(u, &[0u8, 1, 2, 3, 255])?,
                *pick(u, &[0u8, 1, 2])?,
            ];
            chunk(
                b"fcTL",
                &[&[0u8; 4][..], &w, &h, &offset, &offset, &tail].concat(),
            )
        }
        2 => {
            let entries = *pick(u, &[0usize, 1, 2, 256, 257])?;
            chunk(b"PLTE", &random_bytes(u, entries * 3))
        }
        3 => {
            let n = *pick(u, &[0usize, 1, 6, 256, 300])?;
            chunk(b"tRNS", &random_bytes(u, n))
        }
        4 => chunk(
            b"gAMA",
            &pick(u, &[0u32, 1, 45_455, u32::MAX])?.to_be_bytes(),
        ),
        5 => chunk(b"iCCP", &[b"icc\0\0".as_slice(), &junk(u)?].concat()),
        6 => chunk(b"zTXt", &[b"Comment\0\0".as_slice(), &junk(u)?].concat()),
        7 => chunk(
            b"iTXt",
            &[b"Comment\0\x01\0\0\0".as_slice(), &junk(u)?].concat(),
        ),
        8 => {
            let n = *pick(u, &[0usize, 1000, 70_000])?;
            chunk(
                b"tEXt",
                &[b"Comment\0".as_slice(), &b"a".repeat(n)].concat(),
            )
        }
        9 => {
            let (w, h) = (side(u)?, side(u)?);
            chunk(b"IHDR", &[&w[..], &h, &[8u8, 6, 0, 0, 0]].concat())
        }
        10 => chunk(b"IDAT", &junk(u)?),
        _ => chunk(
            if u.arbitrary::<bool>()? {
                b"FUZZ"
            } else {
                b"fuZz"
            },
            &junk(u)?,
        ),
    })
}
