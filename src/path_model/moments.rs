//! A snapshot of the renderer's paths: per batch, the moments of their contributions at the reference,
//! from which the image and its derivatives follow to second order in the coefficients. It stores
//! nothing per path (48 bytes per pixel and batch), so it can hold any number of samples; it is the
//! last step of a path fit, where the record's own noise would otherwise dominate the intervals
//! (docs/fitting.md, "As narrow as the data allow").
//!
//! With `u = ln(sigma_s / sigma_s0)` and `v = sigma_t - sigma_t0` every contribution is
//! `c = c0 exp(x)`, `x = n u - l v` ([`super::record`]), so, to second order in `x`,
//!
//! ```text
//! sum c = S_0 + u S_n - v S_l + (u^2 S_nn - 2 u v S_nl + v^2 S_ll) / 2,
//! ```
//!
//! with `S_f = sum f c0` over the batch's contributions. The error is of third order in `x`; the
//! snapshot is trusted where the spread of `x` over a pixel's contributions stays small
//! ([`SNAPSHOT_SPREAD`]), which is what a record's effective sample size measures too: for the
//! spread `var_c x` the relative effective sample size is about `exp(-var_c x)`.

use super::record::Moments;
use super::reweight::{Reweighted, Shift, batch_spread};
use crate::scalar::Single;

/// The largest spread `var_c x` of the exponent over a pixel's contributions at which a snapshot is
/// trusted: an rms exponent of 0.14 about its mean, where the third-order term is about
/// `0.14^3 / 6 = 5e-4` of a contribution and, its sign changing with `x`, far less of the pixel's sum
/// (tested against the record of the same paths in `tests/path_model.rs`). A record at this spread
/// keeps about 98% of its effective samples.
pub const SNAPSHOT_SPREAD: f64 = 0.02;

/// The second-order sum of one batch at `(u, v)`, and its derivatives in `u` and `v`.
#[inline]
fn batch_sum(m: &Moments, u: f64, v: f64) -> [f64; 3] {
    let [s0, sn, sl, snn, snl, sll] = m.0;
    [
        s0 + u * sn - v * sl + 0.5 * (u * u * snn - 2.0 * u * v * snl + v * v * sll),
        sn + u * snn - v * snl,
        -sl - u * snl + v * sll,
    ]
}

/// One pixel of a snapshot (its batches' moments) at the shift `shift` (with `sigma_s` the new
/// scattering coefficient), for `spp` samples: the value, the derivatives, their noise from the
/// batches, and as `ess` the relative effective sample size a record of the same paths would have,
/// `exp(-var_c x)` to second order (1 at the reference, 0 without contributions).
pub fn evaluate(batches: &[Moments], shift: &Shift, sigma_s: f64, spp: u64) -> Reweighted {
    let (u, v) = (shift.ln_ratio, shift.delta_sigma_t);
    let b = batches.len() as f64;
    // 1. Per batch: L, dL/dsigma_a = d/dv, dL/dsigma_s = d/du / sigma_s + d/dv, in sums.
    let per: Vec<[f64; 3]> = batches
        .iter()
        .map(|m| {
            let [s, du, dv] = batch_sum(m, u, v);
            [s, dv, du / sigma_s + dv]
        })
        .collect();
    let total = per
        .iter()
        .fold([0.0; 3], |t, x| [t[0] + x[0], t[1] + x[1], t[2] + x[2]]);
    let (var, cov, jcov) = batch_spread(&per);
    // A batch's sum is of spp / b samples: its mean is the sum times b / spp; the variance of the
    // mean over the batches is the spread over b (b - 1).
    let n = spp as f64;
    let unit = (b / n).powi(2) / (b * (b - 1.0));
    Reweighted {
        value: total[0] / n,
        jacobian: [total[1] / n, total[2] / n],
        variance: unit * var,
        covariance: cov.map(|c| unit * c),
        jacobian_covariance: jcov.map(|c| unit * c),
        ess: relative_ess(batches, u, v),
    }
}

/// `exp(-var_c x)` over all the batches' contributions at `(u, v)`, from the moments at the reference
/// (1 at the reference; 0 without contributions).
fn relative_ess(batches: &[Moments], u: f64, v: f64) -> f64 {
    let s = batches.iter().fold([0.0; 6], |mut t, m| {
        t.iter_mut().zip(m.0).for_each(|(a, b)| *a += b);
        t
    });
    if s[0] <= 0.0 {
        return 0.0;
    }
    let mean = (u * s[1] - v * s[2]) / s[0];
    let square = (u * u * s[3] - 2.0 * u * v * s[4] + v * v * s[5]) / s[0];
    // A variance is at least 0; the clamp only guards rounding.
    (-(square - mean * mean).max(0.0)).exp()
}

/// One pixel of a snapshot over any scalar: the same second-order sum as [`evaluate`], with `u` and
/// `v` in `T`.
pub fn evaluate_scalar<T: Single>(batches: &[Moments], u: T, v: T, spp: u64) -> T {
    let s = batches.iter().fold([0.0; 6], |mut t, m| {
        t.iter_mut().zip(m.0).for_each(|(a, b)| *a += b);
        t
    });
    let quadratic = u * u * s[3] - u * v * (2.0 * s[4]) + v * v * s[5];
    (u * s[1] - v * s[2] + quadratic * 0.5 + s[0]) * (1.0 / spp as f64)
}
