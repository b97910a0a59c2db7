//! `sin`/`cos` and `e^x - 1` on lanes, branch-free: argument reduction and Taylor polynomials, within
//! 2 ulp of libm over the arguments the quadrature's radial nodes use.
//!
//! libm's `sincos` and `expm1` are called one value at a time; placing the radial nodes of a sample set
//! (a polar angle `theta` in `[0, pi]` and its mapped coordinate `v < 0` per node) called them more than
//! a million times per build, 14% of a Levenberg-Marquardt fit (docs/benchmarks.md). These are
//! sequences of whole-lane operations that vectorise, as [`super::exp`] is:
//!
//! **`sin_cos`**
//! 1. **Reduction** (Cody and Waite): `x = k pi/2 + r`, `k` the integer nearest `x 2/pi` (from the
//!    rounding of `x 2/pi + 1.5 2^52`, as in `exp`), `|r| <= pi/4` up to rounding. `pi/2` is split into
//!    three parts (fdlibm's `pio2_1`, `pio2_2`, `pio2_2t`): the first two have 33 significant bits, so
//!    that `k pio2_1` and `k pio2_2` are exact for `|k| < 2^20`, and `r` is accurate to about
//!    `1e-37` absolute, also next to a multiple of `pi/2`.
//! 2. **Polynomials**: Taylor to `r^17` for `sin r` and `r^18` for `cos r` (the truncations are below
//!    `r^19/19! = 8e-20` and `r^20/20! = 3e-21` at `|r| = pi/4`); `cos r = (1 - r^2/2) + ...` with the
//!    rounding error of `1 - r^2/2` recovered (fdlibm's `__kernel_cos`).
//! 3. **Quadrant**: `k mod 4` from the low bits of the rounded sum swaps the two and sets their signs.
//!
//! Valid for `|x| < 2^19 pi/2` (the reduction's exactness; the quadrature's angles are in `[0, pi]`).
//!
//! **`exp_m1`**: for `|x| < ln 2 / 2`, `x + x^2/2 + x^3 q(x)` with `exp`'s Taylor polynomial `q`
//! (truncation below `x^14/14!`, `1.4e-17` relative); elsewhere `e^x - 1` from [`super::exp_lanes`],
//! where the subtraction loses at most a factor of 3.4 (`1 - e^-0.35 = 0.29`).
//!
//! No step uses a fused multiply-add, so every instruction set computes the same bits. Tested against
//! libm (`tests/lanes.rs`).

use super::exp::{Q, exp_lanes};
use super::real::Lanes;
use crate::scalar::Real;

/// The first 33 bits of `pi/2` (fdlibm's `pio2_1`).
const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
/// The next 33 bits (`pio2_2`).
const PIO2_2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
/// `pi/2 - PIO2_1 - PIO2_2` (`pio2_2t`).
const PIO2_2T: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);
/// `1.5 2^52` (see [`super::exp`]).
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// `(-1)^k / (2k+3)!` for `k = 7, 6, ..., 0`, highest first: `sin r = r - r^3 s(r^2)`.
const SIN: [f64; 8] = [
    -1.0 / 355_687_428_096_000.0,
    1.0 / 1_307_674_368_000.0,
    -1.0 / 6_227_020_800.0,
    1.0 / 39_916_800.0,
    -1.0 / 362_880.0,
    1.0 / 5_040.0,
    -1.0 / 120.0,
    1.0 / 6.0,
];

/// `(-1)^k / (2k+4)!` for `k = 7, 6, ..., 0`: `cos r = 1 - r^2/2 + r^4 c(r^2)`, highest first.
const COS: [f64; 8] = [
    -1.0 / 6_402_373_705_728_000.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 479_001_600.0,
    -1.0 / 3_628_800.0,
    1.0 / 40_320.0,
    -1.0 / 720.0,
    1.0 / 24.0,
];

/// Horner's rule over `coefficients` (highest first) at `z`, without fused multiply-adds.
#[inline(always)]
fn horner<const W: usize>(coefficients: &[f64], z: Lanes<W>) -> Lanes<W> {
    let mut p = Lanes::splat(coefficients[0]);
    for &c in &coefficients[1..] {
        p = p * z + c;
    }
    p
}

/// `(sin x, cos x)` in every lane (the algorithm of the module documentation).
#[inline(always)]
pub fn sin_cos_lanes<const W: usize>(x: Lanes<W>) -> (Lanes<W>, Lanes<W>) {
    // 1. Reduction: x = k pi/2 + r.
    let t = x * std::f64::consts::FRAC_2_PI + SHIFT;
    let k = t - SHIFT;
    let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_2T;
    // 2. The polynomials at r. The sign of the first SIN coefficient is folded in: r - r^3 (1/6 - ...).
    let z = r * r;
    let sin_r = r - r * z * horner(&SIN, z);
    let hz = z * 0.5;
    let w = -hz + 1.0;
    let cos_r = w + (((-w + 1.0) - hz) + z * z * horner(&COS, z));
    // 3. The quadrant k mod 4: odd swaps sin and cos; sin is negative in 2 and 3, cos in 1 and 2.
    let (t_bits, shift_bits) = (t.to_bits(), SHIFT.to_bits());
    let mut swap = [0u64; W];
    let mut sin_sign = [0u64; W];
    let mut cos_sign = [0u64; W];
    for i in 0..W {
        let q = t_bits[i].wrapping_sub(shift_bits) & 3;
        swap[i] = (q & 1).wrapping_neg();
        sin_sign[i] = (q >> 1) << 63;
        cos_sign[i] = ((q ^ (q >> 1)) & 1) << 63;
    }
    let swap = super::LaneMask(swap);
    let (s, c) = (swap.choose(cos_r, sin_r), swap.choose(sin_r, cos_r));
    let (s_bits, c_bits) = (s.to_bits(), c.to_bits());
    let mut s_out = [0u64; W];
    let mut c_out = [0u64; W];
    for i in 0..W {
        s_out[i] = s_bits[i] ^ sin_sign[i];
        c_out[i] = c_bits[i] ^ cos_sign[i];
    }
    (Lanes::from_bits(s_out), Lanes::from_bits(c_out))
}

/// Below this magnitude `e^x - 1` is its Taylor polynomial (`ln 2 / 2`).
const EXPM1_TAYLOR: f64 = 0.346_573_590_279_972_6;

/// `e^x - 1` in every lane (the algorithm of the module documentation).
#[inline(always)]
pub fn exp_m1_lanes<const W: usize>(x: Lanes<W>) -> Lanes<W> {
    exp_and_exp_m1_lanes(x).1
}

/// `(e^x, e^x - 1)` in every lane, one `exp` for both.
#[inline(always)]
pub fn exp_and_exp_m1_lanes<const W: usize>(x: Lanes<W>) -> (Lanes<W>, Lanes<W>) {
    let q = horner(&Q, x);
    let x2 = x * x;
    let taylor = x + (x2 * 0.5 + x2 * x * q);
    let e = exp_lanes(x);
    let small = x.abs_lt(EXPM1_TAYLOR);
    (e, small.choose(taylor, e - 1.0))
}

impl<const W: usize> Lanes<W> {
    /// The lanes where `|self| < bound`.
    #[inline(always)]
    fn abs_lt(self, bound: f64) -> super::LaneMask<W> {
        self.lt(bound) & self.gt(-bound)
    }
}

/// The same `(sin x, cos x)` for one value (for tests; the scalar path uses libm).
pub fn sin_cos(x: f64) -> (f64, f64) {
    let (s, c) = sin_cos_lanes(Lanes([x]));
    (s.0[0], c.0[0])
}

/// The same `e^x - 1` for one value (for tests; the scalar path uses libm).
pub fn exp_m1(x: f64) -> f64 {
    exp_m1_lanes(Lanes([x])).0[0]
}
