//! NeRF's sinusoidal positional encoding: `[x, sin(2⁰πx) … sin(2^{L−1}πx), cos(…)]` per input,
//! laid out like the PyTorch reference (`[x, sin(xf).flatten(), cos(xf).flatten()]`, with the
//! frequency index varying fastest within each axis).

use glam::Vec3;

/// Number of features for `frequencies` bands of a 3-vector.
pub fn encoded_len(frequencies: usize) -> usize {
    3 + 6 * frequencies
}

/// Index of `sin(2^l π x_axis)` in the encoding; the cosine is `3·L` further on.
pub fn sin_index(frequencies: usize, axis: usize, l: usize) -> usize {
    3 + axis * frequencies + l
}

/// Encode `x` into `out` (length [`encoded_len`]).
pub fn encode(x: Vec3, frequencies: usize, out: &mut [f32]) {
    let l_count = frequencies;
    out[..3].copy_from_slice(&x.to_array());
    for axis in 0..3 {
        for l in 0..l_count {
            let (s, c) = (std::f32::consts::PI * (x[axis] * (1u32 << l) as f32)).sin_cos();
            let i = sin_index(l_count, axis, l);
            out[i] = s;
            out[i + 3 * l_count] = c;
        }
    }
}

/// Encode many points into a row-major (points × features) matrix.
pub fn encode_all(points: &[Vec3], frequencies: usize) -> Vec<f32> {
    let n = encoded_len(frequencies);
    let mut out = vec![0.0; points.len() * n];
    for (p, row) in points.iter().zip(out.chunks_exact_mut(n)) {
        encode(*p, frequencies, row);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_reference() {
        let mut out = vec![0.0; encoded_len(2)];
        encode(Vec3::new(0.25, 0.5, -0.125), 2, &mut out);
        assert_eq!(out.len(), 15);
        assert_eq!(&out[..3], &[0.25, 0.5, -0.125]);
        let pi = std::f32::consts::PI;
        // sin block: x at f0, f1; y at f0, f1; z at f0, f1; then the cos block.
        let expect_sin = [
            (pi * 0.25).sin(),
            (pi * 0.5).sin(),
            (pi * 0.5).sin(),
            (pi * 1.0).sin(),
            (pi * -0.125).sin(),
            (pi * -0.25).sin(),
        ];
        for (a, b) in out[3..9].iter().zip(expect_sin) {
            assert!((a - b).abs() < 1e-6);
        }
        assert!((out[9] - (pi * 0.25).cos()).abs() < 1e-6);
        assert!((out[14] - (pi * -0.25).cos()).abs() < 1e-6);
    }
}
