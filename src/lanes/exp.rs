//! `e^x` on lanes, branch-free: argument reduction and a polynomial, within 1 ulp of libm.
//!
//! libm's `exp` is called one value at a time, and it was 10% of the forward model's time when the model
//! was evaluated one sample at a time (docs/benchmarks.md); on lanes it would be called once per lane.
//! This one is a sequence of whole-lane operations that vectorise:
//!
//! 1. **Reduction** (Cody and Waite): `x = k ln 2 + r` with `k` the integer nearest `x / ln 2`, so that
//!    `|r| <= ln 2 / 2`. `k` comes from the rounding of `x log2(e) + 1.5 2^52` (no conversion to an
//!    integer type), and `ln 2 = LN2_HI + LN2_LO` with `LN2_HI` short enough that `k LN2_HI` and
//!    `x - k LN2_HI` are exact (fdlibm's constants); `r` is kept as `r + c`, `c` the rounding error of
//!    the last subtraction.
//! 2. **Polynomial**: `e^r = 1 + r + r^2/2 + r^3 q(r)`, `q` the Taylor polynomial of degree 10
//!    (`1/3! + r/4! + ... + r^10/13!`; the truncation is below `r^14/14! = 4.3e-18` relative). The
//!    large terms are summed with an exact `1 + r` (Fast2Sum: the error `(1 - (1 + r)) + r` is exact
//!    since `|r| < 1`), and every small term is added to the error before the one final rounding:
//!    about 0.55 ulp from the exact value, where libm's is about 0.5.
//! 3. **Scaling** by `2^k = 2^k1 2^k2`, `k1 = round(k / 2)`, each factor built from its exponent bits:
//!    both factors are normal numbers for every `k` of the clamped range, the first product is exact and
//!    the second rounds once, also where the result is subnormal (below `e^-708`), overflows to
//!    infinity (above `e^709.78`) or underflows to 0 (below `e^-745.13`).
//!
//! Arguments are clamped to `[-746, 710]` first (beyond, the result is 0 or infinity anyway); NaN stays
//! NaN. No step uses a fused multiply-add, so every instruction set computes the same bits. The
//! agreement is tested against libm over the whole range and against 50-digit values from mpmath
//! (`tests/lanes.rs`, table `tests/data/exp_mpmath.txt`, written by `crosscheck/sssfit_xc/exp_table.py`).

use super::real::Lanes;
use crate::scalar::Real;

/// `ln 2` rounded to 32 significant bits, so that `k LN2_HI` is exact for `|k| < 2^21` (fdlibm).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// `ln 2 - LN2_HI` (fdlibm).
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 2^52`: adding it to a number of magnitude below `2^51` rounds that number to an integer, which
/// is then the low bits of the sum.
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Below this, `e^x` rounds to 0 (`e^-745.14` is below half the smallest subnormal).
const X_MIN: f64 = -746.0;
/// Above this, `e^x` overflows (`e^709.79` exceeds the largest f64).
const X_MAX: f64 = 710.0;
/// `1/k!` for `k = 13, 12, ..., 3`: the coefficients of `q(r)`, highest first, for Horner's rule.
pub(super) const Q: [f64; 11] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
];

/// `e^x` in every lane (the algorithm of the module documentation).
#[inline(always)]
pub fn exp_lanes<const W: usize>(x: Lanes<W>) -> Lanes<W> {
    // 1. Reduction: x = k ln 2 + r + c.
    let x = x.clamp(X_MIN, X_MAX);
    let t = x * std::f64::consts::LOG2_E + SHIFT;
    let k = t - SHIFT;
    let hi = x - k * LN2_HI;
    let lo = k * LN2_LO;
    let r = hi - lo;
    let c = (hi - r) - lo;
    // 2. e^(r + c) = (1 + r) + (error of 1 + r) + (c + r^2/2 + r^3 q(r)), one final rounding.
    let mut q = Lanes::splat(Q[0]);
    for &coefficient in &Q[1..] {
        q = q.mul_add(r, Lanes::splat(coefficient));
    }
    let r2 = r * r;
    let small = r2 * 0.5 + r2 * r * q;
    let one_plus_r = r + 1.0;
    let error = (1.0 - one_plus_r) + r;
    let y = one_plus_r + (error + (c + small));
    // 3. Scaling by 2^k1 2^k2, the exponents from the low bits of t and t1 (integers k and k1).
    let t1 = k * 0.5 + SHIFT;
    let (t_bits, t1_bits, shift_bits) = (t.to_bits(), t1.to_bits(), SHIFT.to_bits());
    let mut scale1 = [0; W];
    let mut scale2 = [0; W];
    for i in 0..W {
        let k_int = t_bits[i].wrapping_sub(shift_bits);
        let k1_int = t1_bits[i].wrapping_sub(shift_bits);
        let k2_int = k_int.wrapping_sub(k1_int);
        scale1[i] = k1_int.wrapping_add(1023) << 52;
        scale2[i] = k2_int.wrapping_add(1023) << 52;
    }
    y * Lanes::from_bits(scale1) * Lanes::from_bits(scale2)
}

/// The same `e^x` for one value (for tests and comparisons; the models' scalar path uses libm).
pub fn exp(x: f64) -> f64 {
    exp_lanes(Lanes([x])).0[0]
}
