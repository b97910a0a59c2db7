//! The recorded paths of one pixel evaluated at any material: the reweighted image value, its exact
//! derivatives, its standard error from the batches and the effective sample size of the weights.
//!
//! For a record made at `(sigma_a0, sigma_s0)`, at `(sigma_a, sigma_s)` each contribution becomes
//!
//! ```text
//! c = c0 exp(x),   x = n ln(sigma_s / sigma_s0) - (sigma_t - sigma_t0) l,
//! L = sum c / N,   dL/dsigma_a = -sum l c / N,   dL/dsigma_s = (sum n c / sigma_s - sum l c) / N
//! ```
//!
//! (`N` samples per pixel), computed in log weights: the largest exponent of the pixel, `x_max`, is
//! found from each group's shortest and longest `l` (the exponent is linear in `l`) and taken out, so
//! that no `exp` overflows or underflows wholesale however far the material is from the reference; the
//! pixel's sums are scaled back by `exp(x_max)` at the end.

use super::record::PixelRecord;
use crate::scalar::Single;

/// The shift of the reweighting exponent from the reference: `x = n ln_ratio - delta_sigma_t l`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    /// `ln(sigma_s / sigma_s0)`.
    pub ln_ratio: f64,
    /// `sigma_t - sigma_t0` (mm^-1).
    pub delta_sigma_t: f64,
}

impl Shift {
    /// The exponent of a group's contributions at length `l`.
    #[inline]
    fn exponent(&self, n: u32, l: f64) -> f64 {
        f64::from(n) * self.ln_ratio - self.delta_sigma_t * l
    }

    /// The largest exponent of a record (`-inf` without contributions).
    fn max_exponent(&self, record: &PixelRecord) -> f64 {
        record
            .ranges()
            .filter(|(_, r)| !r.is_empty())
            .map(|(g, _)| {
                // The exponent is linear in l: its maximum over the group is at an end.
                let l = if self.delta_sigma_t > 0.0 {
                    g.min_l
                } else {
                    g.max_l
                };
                self.exponent(g.n, f64::from(l))
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// One pixel's reweighted value, derivatives and statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Reweighted {
    /// The image value `L`.
    pub value: f64,
    /// `dL/dsigma_a`, `dL/dsigma_s`.
    pub jacobian: [f64; 2],
    /// The variance of `L` as an estimate (the spread of the batch means over the number of batches).
    pub variance: f64,
    /// The covariances of the estimate of `L` with those of `dL/dsigma_a` and `dL/dsigma_s` (from the
    /// same batches).
    pub covariance: [f64; 2],
    /// The covariances of the estimates of the derivatives: `(a, a)`, `(a, s)`, `(s, s)`.
    pub jacobian_covariance: [f64; 3],
    /// The effective sample size of the contributions, `(sum c)^2 / sum c^2` (0 without any).
    pub ess: f64,
}

/// The sums of squared deviations from their mean of the batches' `(L, dL/dsigma_a, dL/dsigma_s)`
/// (in any common unit): of `L`, of `L` with each derivative, and of the derivatives `(a, a)`, `(a,
/// s)`, `(s, s)`. A record's and a snapshot's noise alike (`super::moments`).
pub(crate) fn batch_spread(per: &[[f64; 3]]) -> (f64, [f64; 2], [f64; 3]) {
    let b = per.len() as f64;
    let mean = per
        .iter()
        .fold([0.0; 3], |t, x| [t[0] + x[0], t[1] + x[1], t[2] + x[2]])
        .map(|x| x / b);
    let (mut var, mut cov, mut jcov) = (0.0, [0.0; 2], [0.0; 3]);
    for x in per {
        let d = [x[0] - mean[0], x[1] - mean[1], x[2] - mean[2]];
        var += d[0] * d[0];
        cov[0] += d[0] * d[1];
        cov[1] += d[0] * d[2];
        jcov[0] += d[1] * d[1];
        jcov[1] += d[1] * d[2];
        jcov[2] += d[2] * d[2];
    }
    (var, cov, jcov)
}

/// Evaluate one pixel's record at the shift `shift` (with `sigma_s` the new scattering coefficient),
/// for `spp` samples in `batches` batches.
pub fn reweight(
    record: &PixelRecord,
    shift: &Shift,
    sigma_s: f64,
    spp: u64,
    batches: usize,
) -> Reweighted {
    let x_max = shift.max_exponent(record);
    if !x_max.is_finite() {
        return Reweighted::default();
    }
    // 1. Per batch, the sums of c, n c and l c (c relative to the pixel's scale and to exp(x_max)); and
    //    the sum of c^2 for the effective sample size.
    let mut sums = vec![[0.0f64; 3]; batches];
    let mut sum_c2 = 0.0;
    for (group, range) in record.ranges() {
        let base = f64::from(group.n) * shift.ln_ratio - x_max;
        let (mut c_sum, mut lc_sum) = (0.0, 0.0);
        for (&l, &w) in record.lengths[range.clone()]
            .iter()
            .zip(&record.weights[range])
        {
            let l = f64::from(l);
            let c = f64::from(w) * (base - shift.delta_sigma_t * l).exp();
            c_sum += c;
            lc_sum += l * c;
            sum_c2 += c * c;
        }
        let b = &mut sums[group.batch as usize];
        b[0] += c_sum;
        b[1] += f64::from(group.n) * c_sum;
        b[2] += lc_sum;
    }
    // 2. The pixel's value and derivatives; the batch means' spread.
    let factor = record.scale * x_max.exp();
    let total = sums
        .iter()
        .fold([0.0; 3], |t, b| [t[0] + b[0], t[1] + b[1], t[2] + b[2]]);
    let n = spp as f64;
    let b = batches as f64;
    // The batch means of L, dL/dsigma_a and dL/dsigma_s in units of factor / per_batch, and their mean.
    let of = |s: &[f64; 3]| [s[0], -s[2], s[1] / sigma_s - s[2]];
    let per: Vec<[f64; 3]> = sums.iter().map(of).collect();
    let (var, cov, jcov) = batch_spread(&per);
    // Of the mean over the batches: the spread over b (b - 1), in units of (factor / per_batch)^2.
    let unit = (factor * b / n).powi(2) / (b * (b - 1.0));
    Reweighted {
        value: factor * total[0] / n,
        jacobian: [
            -factor * total[2] / n,
            factor * (total[1] / sigma_s - total[2]) / n,
        ],
        variance: unit * var,
        covariance: cov.map(|c| unit * c),
        jacobian_covariance: jcov.map(|c| unit * c),
        ess: if sum_c2 > 0.0 {
            total[0] * total[0] / sum_c2
        } else {
            0.0
        },
    }
}

/// One pixel's reweighted value over any scalar (for derivatives of any order, or with respect to a
/// caller's own parameters): the same sum as [`reweight`], with the exponent in `T`.
pub fn reweight_scalar<T: Single>(
    record: &PixelRecord,
    ln_ratio: T,
    delta_sigma_t: T,
    spp: u64,
) -> T {
    let shift = Shift {
        ln_ratio: ln_ratio.value(),
        delta_sigma_t: delta_sigma_t.value(),
    };
    let x_max = shift.max_exponent(record);
    if !x_max.is_finite() {
        return T::from(0.0);
    }
    let mut total = T::from(0.0);
    for (group, range) in record.ranges() {
        let base = ln_ratio * f64::from(group.n) - x_max;
        for (&l, &w) in record.lengths[range.clone()]
            .iter()
            .zip(&record.weights[range])
        {
            total += (base - delta_sigma_t * f64::from(l)).exp() * f64::from(w);
        }
    }
    total * (record.scale * x_max.exp() / spp as f64)
}
