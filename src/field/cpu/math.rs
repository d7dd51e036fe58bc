//! Branch-free f32 elementary functions that the compiler can vectorise inside the kernel's
//! loops (libm calls cannot be). Accurate to a few ulp over the ranges the decoder uses; the
//! tests compare them with the standard library.

/// `eˣ`, relative error below 2e-7; saturates to 0 below −87 and to ~1.6e38 above 88.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in a part exact in f32 and the rest (Cody–Waite).
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E).round_ties_even();
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Taylor series of eʳ on |r| ≤ ln2/2, through r⁷.
    let p = 1.0 / 5040.0;
    let p = p * r + 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    let p = p * r + 1.0;
    let p = p * r + 1.0;
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    p * scale
}

/// `ln(1 + y)` for `y ∈ [0, 1]`, via `2·atanh(y / (2 + y))`, which has no cancellation near 0.
#[inline(always)]
fn ln_1p_unit(y: f32) -> f32 {
    let s = y / (2.0 + y);
    let s2 = s * s;
    // 2·(s + s³/3 + … + s¹³/13); s ≤ 1/3 so the next term is below 1e-8.
    let p = 2.0 / 13.0;
    let p = p * s2 + 2.0 / 11.0;
    let p = p * s2 + 2.0 / 9.0;
    let p = p * s2 + 2.0 / 7.0;
    let p = p * s2 + 2.0 / 5.0;
    let p = p * s2 + 2.0 / 3.0;
    let p = p * s2 + 2.0;
    p * s
}

/// `ln(1 + eˣ)`, computed as `max(x, 0) + ln(1 + e^{−|x|})` so it never overflows.
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln_1p_unit(exp(-x.abs()))
}

/// `1 / (1 + e^{−x})`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `(sin πx, cos πx)`: exact range reduction to `r = x − round(x)`, then series in `πr`.
#[inline(always)]
pub fn sin_cos_pi(x: f32) -> (f32, f32) {
    let n = x.round_ties_even();
    let r = x - n;
    let a = std::f32::consts::PI * r;
    let a2 = a * a;
    // sin a = a(1 − a²/3! + … − a¹⁰/11!), cos a = 1 − a²/2! + … + a¹²/12!, |a| ≤ π/2.
    let s = -1.0 / 39_916_800.0;
    let s = s * a2 + 1.0 / 362_880.0;
    let s = s * a2 - 1.0 / 5040.0;
    let s = s * a2 + 1.0 / 120.0;
    let s = s * a2 - 1.0 / 6.0;
    let s = s * a2 + 1.0;
    let sin = s * a;
    let c = 1.0 / 479_001_600.0;
    let c = c * a2 - 1.0 / 3_628_800.0;
    let c = c * a2 + 1.0 / 40_320.0;
    let c = c * a2 - 1.0 / 720.0;
    let c = c * a2 + 1.0 / 24.0;
    let c = c * a2 - 0.5;
    let cos = c * a2 + 1.0;
    // sin(π(n + r)) = (−1)ⁿ sin(πr), likewise cos: flip both signs when n is odd.
    let flip = ((n as i32 as u32) & 1) << 31;
    (
        f32::from_bits(sin.to_bits() ^ flip),
        f32::from_bits(cos.to_bits() ^ flip),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(lo: f32, hi: f32, n: usize) -> impl Iterator<Item = f32> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f32 / n as f32)
    }

    #[test]
    fn exp_matches_std() {
        for x in grid(-80.0, 80.0, 100_000) {
            let (a, b) = (exp(x), (x as f64).exp());
            assert!(
                ((a as f64 - b) / b).abs() < 3e-7,
                "exp({x}) = {a}, want {b}"
            );
        }
        assert_eq!(exp(-200.0), exp(-87.0));
        assert!(exp(200.0).is_finite());
    }

    #[test]
    fn softplus_and_sigmoid_match_std() {
        for x in grid(-30.0, 30.0, 100_000) {
            let xd = x as f64;
            let want = xd.max(0.0) + (-xd.abs()).exp().ln_1p();
            let got = softplus(x) as f64;
            assert!(
                (got - want).abs() <= 2e-7 * want.max(1e-30).max(1.0)
                    || ((got - want) / want).abs() < 1e-6,
                "softplus({x}) = {got}, want {want}"
            );
            let sig = 1.0 / (1.0 + (-xd).exp());
            assert!((sigmoid(x) as f64 - sig).abs() < 2e-7, "sigmoid({x})");
        }
        assert_eq!(softplus(1000.0), 1000.0);
        assert!(softplus(-1000.0) >= 0.0);
    }

    #[test]
    fn sin_cos_pi_matches_std() {
        for x in grid(-40.0, 40.0, 200_000) {
            let (s, c) = sin_cos_pi(x);
            let (ws, wc) = (std::f64::consts::PI * x as f64).sin_cos();
            assert!(
                (s as f64 - ws).abs() < 4e-7 && (c as f64 - wc).abs() < 4e-7,
                "sincos_pi({x}) = {s}, {c}; want {ws}, {wc}"
            );
        }
    }
}
