//! Dense layers on a block of samples held feature-major (one row per feature, samples along
//! the row), so that every elementwise step vectorises over samples and a register tile keeps
//! the FMA units busy: 8 outputs × 2 vectors of samples (16 accumulators) with AVX-512's 32
//! registers, 4 × 2 with AVX2's 16 (8 × 2 spilled there: half the speed). The tile shape is a
//! const parameter; 16 × 1 with embedded broadcasts measured no faster on AVX-512.

use super::simd::Simd;

/// Layer widths must be multiples of this (the smaller tile height).
pub const TILE_OUTPUTS: usize = 8;

/// Block sizes must be a multiple of this many samples.
pub const BLOCK_MULTIPLE: usize = 32;

/// One register tile of `dense`: outputs `n0..n0+R`, samples `i0..i0+V·lanes`.
///
/// # Safety
/// Offsets must lie inside the slices `dense` checked; the CPU must support `S`.
// Raw pointers and strides of one tile: a struct would only rename them.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn dense_tile<S: Simd, const R: usize, const V: usize>(
    a: *const f32,
    w: *const f32,
    out: *mut f32,
    k_in: usize,
    n_out: usize,
    b: usize,
    n0: usize,
    i0: usize,
    relu: bool,
) {
    let lanes = S::LANES;
    unsafe {
        let zero = S::splat(0.0);
        let mut acc = [[zero; V]; R];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, x) in row.iter_mut().enumerate() {
                *x = S::load(out.add((n0 + r) * b + i0 + v * lanes));
            }
        }
        for k in 0..k_in {
            let ak = a.add(k * b + i0);
            let mut av = [zero; V];
            for (v, x) in av.iter_mut().enumerate() {
                *x = S::load(ak.add(v * lanes));
            }
            let wk = w.add(k * n_out + n0);
            for (r, row) in acc.iter_mut().enumerate() {
                let wv = S::splat(*wk.add(r));
                for (x, &a) in row.iter_mut().zip(&av) {
                    *x = S::mul_add(wv, a, *x);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &x) in row.iter().enumerate() {
                S::store(
                    out.add((n0 + r) * b + i0 + v * lanes),
                    if relu { S::max(x, zero) } else { x },
                );
            }
        }
    }
}

#[inline(always)]
fn dense_tiled<S: Simd, const R: usize, const V: usize>(
    a: &[f32],
    w: &[f32],
    out: &mut [f32],
    k_in: usize,
    n_out: usize,
    b: usize,
    relu: bool,
) {
    let step = V * S::LANES;
    assert!(a.len() >= k_in * b && w.len() >= k_in * n_out && out.len() >= n_out * b);
    assert!(n_out.is_multiple_of(TILE_OUTPUTS) && b.is_multiple_of(step));
    let (a, w, out) = (a.as_ptr(), w.as_ptr(), out.as_mut_ptr());
    // Samples outermost: one column slice of `a` stays in L1 while every output group streams
    // its weights past it.
    for i0 in (0..b).step_by(step) {
        let mut n0 = 0;
        while n0 < n_out {
            // SAFETY: n0 + R ≤ n_out (or n0 + 8 ≤ n_out below), i0 + step ≤ b, by the asserts.
            unsafe {
                if n0 + R <= n_out {
                    dense_tile::<S, R, V>(a, w, out, k_in, n_out, b, n0, i0, relu);
                    n0 += R;
                } else {
                    dense_tile::<S, TILE_OUTPUTS, V>(a, w, out, k_in, n_out, b, n0, i0, relu);
                    n0 += TILE_OUTPUTS;
                }
            }
        }
    }
}

/// `out[n][i] = act(out[n][i] + Σₖ w[k][n] · a[k][i])`.
///
/// `a` is `k_in × b`, `w` is `k_in × n_out` (inputs × outputs, row-major), `out` is `n_out × b`
/// and already holds the bias. `n_out` must be a multiple of [`TILE_OUTPUTS`] and `b` of
/// [`BLOCK_MULTIPLE`].
#[inline(always)]
pub fn dense<S: Simd>(
    a: &[f32],
    w: &[f32],
    out: &mut [f32],
    k_in: usize,
    n_out: usize,
    b: usize,
    relu: bool,
) {
    // 8 × 2 accumulators with their two loads and a broadcast take 19 registers: AVX-512 has 32,
    // AVX2 16, where that tile spills; 4 × 2 (11) does not.
    if S::REGISTERS >= 32 {
        dense_tiled::<S, 8, 2>(a, w, out, k_in, n_out, b, relu)
    } else {
        dense_tiled::<S, 4, 2>(a, w, out, k_in, n_out, b, relu)
    }
}

/// The same product for layers too narrow to tile (the 1- and 3-output heads); no activation.
#[inline(always)]
pub fn dense_narrow(a: &[f32], w: &[f32], out: &mut [f32], k_in: usize, n_out: usize, b: usize) {
    for n in 0..n_out {
        let row = &mut out[n * b..(n + 1) * b];
        for k in 0..k_in {
            let wk = w[k * n_out + n];
            let ak = &a[k * b..(k + 1) * b];
            for (o, &x) in row.iter_mut().zip(ak) {
                *o += wk * x;
            }
        }
    }
}

/// One register tile of `outer`: input rows `k0..k0+R`, output columns `n0..n0+V·lanes`.
///
/// # Safety
/// As for `dense_tile`.
#[inline(always)]
unsafe fn outer_tile<S: Simd, const R: usize, const V: usize>(
    x: *const f32,
    d_t: *const f32,
    dw: *mut f32,
    n_out: usize,
    b: usize,
    k0: usize,
    n0: usize,
) {
    let lanes = S::LANES;
    unsafe {
        let zero = S::splat(0.0);
        let mut acc = [[zero; V]; R];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, a) in row.iter_mut().enumerate() {
                *a = S::load(dw.add((k0 + r) * n_out + n0 + v * lanes));
            }
        }
        for i in 0..b {
            let di = d_t.add(i * n_out + n0);
            let mut dv = [zero; V];
            for (v, a) in dv.iter_mut().enumerate() {
                *a = S::load(di.add(v * lanes));
            }
            for (r, row) in acc.iter_mut().enumerate() {
                let xv = S::splat(*x.add((k0 + r) * b + i));
                for (a, &d) in row.iter_mut().zip(&dv) {
                    *a = S::mul_add(xv, d, *a);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &a) in row.iter().enumerate() {
                S::store(dw.add((k0 + r) * n_out + n0 + v * lanes), a);
            }
        }
    }
}

#[inline(always)]
fn outer_tiled<S: Simd, const R: usize, const V: usize>(
    x: &[f32],
    d_t: &[f32],
    dw: &mut [f32],
    k_in: usize,
    n_out: usize,
    b: usize,
) {
    let step = V * S::LANES;
    assert!(x.len() >= k_in * b && d_t.len() >= b * n_out && dw.len() >= k_in * n_out);
    assert!(n_out.is_multiple_of(step));
    let (xp, dp, wp) = (x.as_ptr(), d_t.as_ptr(), dw.as_mut_ptr());
    // Output columns outermost: one strip of `d_t` stays in L1 while the input rows stream past.
    for n0 in (0..n_out).step_by(step) {
        let mut k0 = 0;
        // SAFETY: k0 + R ≤ k_in (or + 8, or + 1) and n0 + step ≤ n_out, by the asserts.
        unsafe {
            while k0 + R <= k_in {
                outer_tile::<S, R, V>(xp, dp, wp, n_out, b, k0, n0);
                k0 += R;
            }
            while k0 + TILE_OUTPUTS <= k_in {
                outer_tile::<S, TILE_OUTPUTS, V>(xp, dp, wp, n_out, b, k0, n0);
                k0 += TILE_OUTPUTS;
            }
            while k0 < k_in {
                outer_tile::<S, 1, V>(xp, dp, wp, n_out, b, k0, n0);
                k0 += 1;
            }
        }
    }
}

/// Weight-gradient accumulation `dw[k][n] += Σᵢ x[k][i] · d[n][i]` over a block of `b` samples.
///
/// `x` is `k_in × b` (feature-major), `d_t` is the deltas sample-major (`b × n_out`, see
/// [`transpose_block`]), `dw` is `k_in × n_out`. `n_out` must be a multiple of two vectors;
/// any `k_in` works.
#[inline(always)]
pub fn outer<S: Simd>(x: &[f32], d_t: &[f32], dw: &mut [f32], k_in: usize, n_out: usize, b: usize) {
    // The register budget as in `dense`.
    if S::REGISTERS >= 32 {
        outer_tiled::<S, 8, 2>(x, d_t, dw, k_in, n_out, b)
    } else {
        outer_tiled::<S, 4, 2>(x, d_t, dw, k_in, n_out, b)
    }
}

/// Σ x, in 16 running partial sums so that it vectorises (a plain `sum()` must add in order).
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let chunks = x.chunks_exact(16);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for k in 0..16 {
            acc[k] += c[k];
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Σ xᵢ yᵢ, vectorised like [`sum`].
#[inline(always)]
pub fn dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let whole = n / 16 * 16;
    for (a, b) in x[..whole].chunks_exact(16).zip(y[..whole].chunks_exact(16)) {
        for k in 0..16 {
            acc[k] += a[k] * b[k];
        }
    }
    let rest: f32 = x[whole..].iter().zip(&y[whole..]).map(|(a, b)| a * b).sum();
    acc.iter().sum::<f32>() + rest
}

/// `outer` for outputs too few to vectorise (the 1-, 3- and 7-wide heads): dot products.
#[inline(always)]
pub fn outer_narrow(x: &[f32], d: &[f32], dw: &mut [f32], k_in: usize, n_out: usize, b: usize) {
    for k in 0..k_in {
        let xk = &x[k * b..(k + 1) * b];
        for n in 0..n_out {
            dw[k * n_out + n] += dot(xk, &d[n * b..(n + 1) * b]);
        }
    }
}

/// A feature-major block (`rows × b`) as sample-major (`b × rows`), in 16 × 16 tiles so that
/// both sides stay in L1 (a plain strided copy cost a sixth of a training step).
#[inline(always)]
pub fn transpose_block(block: &[f32], rows: usize, b: usize, out: &mut [f32]) {
    const TILE: usize = 16;
    assert!(block.len() >= rows * b && out.len() >= rows * b);
    for r0 in (0..rows).step_by(TILE) {
        let r1 = (r0 + TILE).min(rows);
        for i0 in (0..b).step_by(TILE) {
            let i1 = (i0 + TILE).min(b);
            for r in r0..r1 {
                let src = &block[r * b + i0..r * b + i1];
                for (k, &v) in src.iter().enumerate() {
                    out[(i0 + k) * rows + r] = v;
                }
            }
        }
    }
}

/// Sums of each row of a feature-major block (bias gradients).
#[inline(always)]
pub fn row_sums(block: &[f32], rows: usize, b: usize, out: &mut [f32]) {
    for (r, o) in out.iter_mut().enumerate().take(rows) {
        *o += sum(&block[r * b..(r + 1) * b]);
    }
}
