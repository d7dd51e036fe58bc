//! Dense layers on a block of samples held feature-major (one row per feature, samples along
//! the row), so that every elementwise step vectorises over samples and a register tile of
//! 8 outputs × 2 vectors of samples keeps the FMA units busy.

use super::simd::Simd;

/// Outputs per register tile; layer widths must be multiples of it.
pub const TILE_OUTPUTS: usize = 8;

/// Block sizes must be a multiple of this many samples (two vectors of the widest lanes).
pub const BLOCK_MULTIPLE: usize = 32;

/// `out[n][i] = act(out[n][i] + Σₖ w[k][n] · a[k][i])`.
///
/// `a` is `k_in × b`, `w` is `k_in × n_out` (inputs × outputs, row-major), `out` is `n_out × b`
/// and already holds the bias. `n_out` must be a multiple of [`TILE_OUTPUTS`] and `b` of
/// `2 · S::LANES`.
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
    let lanes = S::LANES;
    assert!(a.len() >= k_in * b && w.len() >= k_in * n_out && out.len() >= n_out * b);
    assert!(n_out.is_multiple_of(TILE_OUTPUTS) && b.is_multiple_of(2 * lanes));
    // SAFETY: the asserts above bound every pointer offset below: rows n0..n0+8 < n_out,
    // columns i0..i0+2·lanes ≤ b, k < k_in. Instruction-set support is the caller's dispatch.
    unsafe {
        let zero = S::splat(0.0);
        let a_ptr = a.as_ptr();
        let w_ptr = w.as_ptr();
        let out_ptr = out.as_mut_ptr();
        // Samples outermost: one column slice of `a` (k_in × 2 vectors) stays in L1 while every
        // output group streams its weights past it.
        for i0 in (0..b).step_by(2 * lanes) {
            for n0 in (0..n_out).step_by(TILE_OUTPUTS) {
                let mut acc = [[zero; 2]; TILE_OUTPUTS];
                for (r, row) in acc.iter_mut().enumerate() {
                    let o = out_ptr.add((n0 + r) * b + i0);
                    row[0] = S::load(o);
                    row[1] = S::load(o.add(lanes));
                }
                for k in 0..k_in {
                    let ak = a_ptr.add(k * b + i0);
                    let a0 = S::load(ak);
                    let a1 = S::load(ak.add(lanes));
                    let wk = w_ptr.add(k * n_out + n0);
                    for (r, row) in acc.iter_mut().enumerate() {
                        let wv = S::splat(*wk.add(r));
                        row[0] = S::mul_add(wv, a0, row[0]);
                        row[1] = S::mul_add(wv, a1, row[1]);
                    }
                }
                for (r, row) in acc.iter().enumerate() {
                    let o = out_ptr.add((n0 + r) * b + i0);
                    let (v0, v1) = if relu {
                        (S::max(row[0], zero), S::max(row[1], zero))
                    } else {
                        (row[0], row[1])
                    };
                    S::store(o, v0);
                    S::store(o.add(lanes), v1);
                }
            }
        }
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

/// Weight-gradient accumulation `dw[k][n] += Σᵢ x[k][i] · d[n][i]` over a block of `b` samples.
///
/// `x` is `k_in × b` (feature-major), `d_t` is the deltas sample-major (`b × n_out`, see
/// [`transpose_block`]), `dw` is `k_in × n_out`. `n_out` must be a multiple of `2 · S::LANES`;
/// any `k_in` works.
#[inline(always)]
pub fn outer<S: Simd>(x: &[f32], d_t: &[f32], dw: &mut [f32], k_in: usize, n_out: usize, b: usize) {
    let lanes = S::LANES;
    assert!(x.len() >= k_in * b && d_t.len() >= b * n_out && dw.len() >= k_in * n_out);
    assert!(n_out.is_multiple_of(2 * lanes));
    // SAFETY: offsets stay below k_in·b, b·n_out and k_in·n_out by the asserts and loop bounds.
    unsafe {
        let x_ptr = x.as_ptr();
        let d_ptr = d_t.as_ptr();
        let w_ptr = dw.as_mut_ptr();
        let zero = S::splat(0.0);
        let mut k0 = 0;
        while k0 < k_in {
            let rows = TILE_OUTPUTS.min(k_in - k0);
            for n0 in (0..n_out).step_by(2 * lanes) {
                let mut acc = [[zero; 2]; TILE_OUTPUTS];
                for (r, row) in acc.iter_mut().enumerate().take(rows) {
                    let o = w_ptr.add((k0 + r) * n_out + n0);
                    row[0] = S::load(o);
                    row[1] = S::load(o.add(lanes));
                }
                for i in 0..b {
                    let di = d_ptr.add(i * n_out + n0);
                    let d0 = S::load(di);
                    let d1 = S::load(di.add(lanes));
                    for (r, row) in acc.iter_mut().enumerate().take(rows) {
                        let xv = S::splat(*x_ptr.add((k0 + r) * b + i));
                        row[0] = S::mul_add(xv, d0, row[0]);
                        row[1] = S::mul_add(xv, d1, row[1]);
                    }
                }
                for (r, row) in acc.iter().enumerate().take(rows) {
                    let o = w_ptr.add((k0 + r) * n_out + n0);
                    S::store(o, row[0]);
                    S::store(o.add(lanes), row[1]);
                }
            }
            k0 += rows;
        }
    }
}

/// `outer` for outputs too few to vectorise (the 1- and 3-wide heads): plain dot products.
#[inline(always)]
pub fn outer_narrow(x: &[f32], d: &[f32], dw: &mut [f32], k_in: usize, n_out: usize, b: usize) {
    for k in 0..k_in {
        let xk = &x[k * b..(k + 1) * b];
        for n in 0..n_out {
            let dn = &d[n * b..(n + 1) * b];
            dw[k * n_out + n] += xk.iter().zip(dn).map(|(a, c)| a * c).sum::<f32>();
        }
    }
}

/// A feature-major block (`rows × b`) as sample-major (`b × rows`).
#[inline(always)]
pub fn transpose_block(block: &[f32], rows: usize, b: usize, out: &mut [f32]) {
    for r in 0..rows {
        for i in 0..b {
            out[i * rows + r] = block[r * b + i];
        }
    }
}

/// Sums of each row of a feature-major block (bias gradients).
#[inline(always)]
pub fn row_sums(block: &[f32], rows: usize, b: usize, out: &mut [f32]) {
    for (r, o) in out.iter_mut().enumerate().take(rows) {
        *o += block[r * b..(r + 1) * b].iter().sum::<f32>();
    }
}
