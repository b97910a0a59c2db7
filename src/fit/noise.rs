//! The weights of an observation without standard errors: a sensor's noise, shot plus read noise,
//!
//! ```text
//! var_k = a s_k + b,        s_k = k L_k   (the predicted signal above the black level)
//! ```
//!
//! with `s_k` from the *prediction*: weights from the observation's own values are correlated with its
//! noise and bias the fit. `a` and `b` are given, or estimated from the residuals at the estimate:
//! `E[e_k^2] = var_k`, a least-squares line of the squared residuals against the signal weighted by
//! `1 / var_k^2` (a squared Gaussian residual has variance `2 var_k^2`), the degrees of freedom the
//! parameters take restored by `N / (N - p)`. The fit is then made again with the new weights, and so
//! on until the weights settle (iteratively reweighted least squares).
//!
//! For a Monte Carlo model the residuals hold its own noise too (`k^2 var L_k`): the weights are those
//! of the residuals' whole variance (per pixel the model's variance is itself a noisy estimate, and
//! subtracting it pixel by pixel can leave nothing, which would give a pixel an unbounded weight), and
//! the sensor's noise reported is the whole less a line of the model's share.

use super::problem::{FitProblem, Response};
use crate::image_model::{Evaluation, ImageModel};

/// The smallest variance of a pixel, relative to the median of the image's: a pixel predicted
/// black with no read noise would otherwise get an infinite weight.
const VARIANCE_FLOOR: f64 = 1e-6;

/// The relative noise (root mean square residual over the mean signal) below which an image is taken
/// as noise-free and its weights are left as they are. No photograph is this quiet: shot noise alone
/// is `1 / sqrt(electrons)` relative, so 1e-4 needs 1e8 photo-electrons in every pixel (a thousand
/// exposures of a full well of 1e5, averaged). Below it the residuals are the forward model's own
/// numerical error (the quadrature's under the error control at 1e-3: 1e-5 to 1e-4 relative, docs/
/// benchmarks.md), which grows with the signal as no sensor's noise does: a noise model fitted to it
/// changed the weights by 7% to 24% at every reweighting and moved a self-fit by two of its standard
/// errors each time, up to the driver's limit of 12 ("Error-controlled fits at the same final
/// accuracy"). An image this quiet is fitted with the weights it has (equal ones, without standard
/// errors), still without bias, and its standard errors still come from its residuals.
pub(crate) const NOISE_FREE: f64 = 1e-4;

/// The weights have settled when no pixel's relative weight (its share of the mean) moves by more
/// than this.
pub(crate) const SETTLED: f64 = 1e-3;

/// A noise model estimated from the residuals: the weights' `(a, b)`, of the residuals' whole variance
/// (the observation's and a Monte Carlo model's own), and the sensor's, that less the model's share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Estimate {
    /// `(a, b)` of the residuals' variance: the weights are `1 / (a s + b)`.
    pub(crate) total: (f64, f64),
    /// `(a, b)` of the observation's own noise (the model's share subtracted, at least 0).
    pub(crate) sensor: (f64, f64),
    /// The root mean square residual over the mean predicted signal.
    pub(crate) relative: f64,
}

/// The weighted least squares line `y = a s + b` of the points `(s, y)` with weights `u`, `a >= 0` (a
/// negative slope is no signal dependence: the line through the weighted mean).
fn line(points: impl Iterator<Item = (f64, f64, f64)>) -> (f64, f64) {
    let mut sums = [0.0f64; 5];
    for (s, y, u) in points {
        sums[0] += u;
        sums[1] += u * s;
        sums[2] += u * s * s;
        sums[3] += u * y;
        sums[4] += u * s * y;
    }
    if sums[0] <= 0.0 {
        return (0.0, 0.0);
    }
    let det = sums[0] * sums[2] - sums[1] * sums[1];
    let a = if det > 0.0 {
        (sums[0] * sums[4] - sums[1] * sums[3]) / det
    } else {
        0.0
    };
    if a <= 0.0 {
        return (0.0, sums[3] / sums[0]);
    }
    (a, (sums[3] - a * sums[1]) / sums[0])
}

/// The noise model of `member` estimated from its residuals at its evaluation `evaluation` with the
/// camera's `response`, the squared residuals scaled by `dof` (`N / (N - p)`): a line of the squared
/// residuals against the predicted signal, and one of the model's own variance (`k^2 var L`, which is in
/// the residuals too: the difference is the sensor's), both weighted by `1 / var^2` of the current
/// weights.
pub(crate) fn estimate<M: ImageModel>(
    member: &FitProblem<M>,
    evaluation: &Evaluation,
    response: Response,
    dof: f64,
) -> Estimate {
    let k = response.exposure;
    let current = variances(member, evaluation, response, None);
    let points: Vec<(f64, f64, f64, f64)> = member
        .pixels()
        .iter()
        .zip(member.observed())
        .zip(&current)
        .map(|((&i, &y), &v)| {
            let model = k * evaluation.values[i];
            let e = y - (model + response.offset);
            let own = evaluation
                .noise
                .as_ref()
                .map_or(0.0, |noise| k * k * noise[i].variance);
            (model.max(0.0), dof * e * e, own, 1.0 / (v * v))
        })
        .collect();
    let (a, b) = line(points.iter().map(|&(s, e2, _, u)| (s, e2, u)));
    let (am, bm) = line(points.iter().map(|&(s, _, own, u)| (s, own, u)));
    let mean_signal = {
        let (sum, weight) = points
            .iter()
            .fold((0.0, 0.0), |(t, w), &(s, _, _, u)| (t + u * s, w + u));
        if weight > 0.0 { sum / weight } else { 0.0 }
    };
    let count = points.len().max(1) as f64;
    let rms = (points.iter().map(|p| p.1).sum::<f64>() / count).sqrt();
    let signal = points.iter().map(|p| p.0).sum::<f64>() / count;
    // A read noise at least the floor's share of the typical variance (a noise-free image has none).
    let b = b.max(VARIANCE_FLOOR * (a * mean_signal + b.abs()).max(f64::MIN_POSITIVE));
    Estimate {
        total: (a, b),
        sensor: ((a - am).max(0.0), (b - bm).max(0.0)),
        relative: rms / signal.max(f64::MIN_POSITIVE),
    }
}

/// The variance of every fitted pixel of `member` by the noise model `(a, b)` (by default the
/// weights' own, `1 / sqrt(w)^2`), for the prediction of `evaluation` with `response`, floored at
/// [`VARIANCE_FLOOR`] of their median.
pub(crate) fn variances<M: ImageModel>(
    member: &FitProblem<M>,
    evaluation: &Evaluation,
    response: Response,
    model: Option<(f64, f64)>,
) -> Vec<f64> {
    let raw: Vec<f64> = match model {
        None => member
            .sqrt_weights()
            .iter()
            .map(|s| 1.0 / (s * s))
            .collect(),
        Some((a, b)) => member
            .pixels()
            .iter()
            .map(|&i| a * (response.exposure * evaluation.values[i]).max(0.0) + b)
            .collect(),
    };
    let mut sorted = raw.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(1.0);
    let floor = (VARIANCE_FLOOR * median).max(f64::MIN_POSITIVE);
    raw.into_iter().map(|v| v.max(floor)).collect()
}

/// The largest change of a pixel's relative weight (its weight over the mean weight) from `old` to
/// `new` (square roots of weights).
pub(crate) fn weight_change(old: &[f64], new: &[f64]) -> f64 {
    let mean = |w: &[f64]| w.iter().map(|s| s * s).sum::<f64>() / w.len().max(1) as f64;
    let (mo, mn) = (mean(old), mean(new));
    old.iter()
        .zip(new)
        .map(|(o, n)| ((n * n / mn) - (o * o / mo)).abs() / (o * o / mo).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}
