//! Binary STL: the triangle count against the file's size, coordinates, an ASCII-looking
//! header.

use arbitrary::Unstructured;

use super::mutate::{ArbResult, below, generic, pick};

const VALUES: &[f32] = &[
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    f32::MIN,
    1.0e7,
    -1.0e7,
    1.0e6,
    1_000_001.0,
    f32::MIN_POSITIVE,
    -0.0,
    0.0,
    0.5,
];

fn set_count(b: &mut [u8], n: u32) {
    b[80..84].copy_from_slice(&n.to_le_bytes());
}

pub fn mutate(src: &[u8], u: &mut Unstructured) -> ArbResult<Vec<u8>> {
    if src.len() < 84 {
        return generic(src, u);
    }
    let mut b = src.to_vec();
    let count = u32::from_le_bytes([b[80], b[81], b[82], b[83]]);
    let in_file = (b.len() - 84) / 50;
    match u.int_in_range(0..=9u8)? {
        // A count that does not fit the file.
        0 | 1 => {
            let values = [
                0,
                1,
                count.wrapping_sub(1),
                count.wrapping_add(1),
                u32::MAX,
                0x7fff_ffff,
                10_000_001,
                1 << 24,
                in_file as u32 + 1,
            ];
            set_count(&mut b, *pick(u, &values)?);
        }
        // More or fewer triangles, the count following.
        2 => {
            let n = *pick(u, &[0usize, 1, 2, in_file * 2, 1000, 10_000])?;
            let triangles = b[84..84 + in_file * 50].to_vec();
            b.truncate(84);
            if in_file > 0 {
                for k in 0..n {
                    let t = (k % in_file) * 50;
                    b.extend_from_slice(&triangles[t..t + 50]);
                }
            }
            set_count(&mut b, if in_file > 0 { n as u32 } else { 0 });
        }
        // A normal or corner coordinate: NaN, infinite, past the coordinate cap.
        3..=5 => {
            if in_file > 0 {
                let at = 84 + below(u, in_file)? * 50 + below(u, 12)? * 4;
                b[at..at + 4].copy_from_slice(&pick(u, VALUES)?.to_le_bytes());
            }
        }
        // A header that starts like an ASCII STL.
        6 => b[..11].copy_from_slice(b"solid fuzz\n"),
        // The attribute byte count.
        7 => {
            if in_file > 0 {
                let at = 84 + below(u, in_file)? * 50 + 48;
                b[at..at + 2].copy_from_slice(&u16::MAX.to_le_bytes());
            }
        }
        _ => return generic(src, u),
    }
    Ok(b)
}
