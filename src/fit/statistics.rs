//! What a fit reports at its optimum: the cost, the residual variance, the standard errors and the
//! correlation of the estimates (from the Gauss-Newton covariance), and the paper's error `E'`.

use super::problem::{FitProblem, LeastSquares};
use crate::forward::ImageModel;
use nalgebra::Matrix2;

/// The statistics of a fit at its optimum `p = (ln sigma_a, ln sigma_s)`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Statistics {
    /// `sum r^2`.
    pub cost: f64,
    /// `s^2 = cost / (N - 2)`.
    pub residual_variance: f64,
    /// The standard errors of `ln sigma_a`, `ln sigma_s` (infinite where undefined: at a lower limit, or
    /// both where `J^T J` is singular). With one coefficient at its limit, the other's is conditional on
    /// it ([`conditional_stderr`]).
    pub se_log: [f64; 2],
    /// The correlation of the two estimates (NaN where undefined: at a limit, or `J^T J` singular).
    pub correlation: f64,
    /// Whether each coefficient is at its lower limit.
    pub at_lower: [bool; 2],
    /// The paper's Eq. 7.
    pub e_prime: f64,
    /// `J^T J` of the weighted residuals in log space.
    pub jtj: Matrix2<f64>,
    /// The number of fitted pixels.
    pub pixels: usize,
}

/// `J^T J` of rows of two derivatives.
pub(crate) fn normal_matrix(j: &[[f64; 2]]) -> Matrix2<f64> {
    let mut jtj = Matrix2::zeros();
    for row in j {
        for a in 0..2 {
            for b in 0..2 {
                jtj[(a, b)] += row[a] * row[b];
            }
        }
    }
    jtj
}

/// Standard deviations and correlation of a 2 x 2 covariance.
pub(crate) fn spread(cov: &Matrix2<f64>) -> ([f64; 2], f64) {
    // A covariance has non-negative diagonal entries; the clamps only guard rounding.
    let (va, vs) = (cov[(0, 0)].max(0.0), cov[(1, 1)].max(0.0));
    ([va.sqrt(), vs.sqrt()], cov[(0, 1)] / (va * vs).sqrt())
}

/// The standard error of one free coefficient with the other held fixed (at its limit):
/// `sqrt(s^2 / (J_f^T J_f))`, from the 1 x 1 block of `J^T J` of the free coefficient alone, in the units
/// of `J` (log space here). Infinite where the residuals do not depend on it.
pub(crate) fn conditional_stderr(jtj_free: f64, residual_variance: f64) -> f64 {
    if jtj_free > 0.0 {
        (residual_variance / jtj_free).sqrt()
    } else {
        f64::INFINITY
    }
}

/// The statistics of `problem` at `p`, whose lower limit in `ln sigma` is `lower`: `s^2 (J^T J)^-1`
/// in log space (no standard error for a coefficient at its lower limit, where the cost has no curvature
/// across the limit; the other's conditional on it; none where `J^T J` is singular), and `E' = (1/N) sum_k |L_obs,k - L_pred,k| / max_k L_obs,k` (unweighted).
pub(crate) fn at_optimum<M: ImageModel>(
    problem: &FitProblem<M>,
    p: [f64; 2],
    lower: f64,
) -> Statistics {
    let mut stats = covariance_at(problem, p, lower);
    stats.e_prime = e_prime(problem, p);
    stats
}

/// The paper's Eq. 7 for one image at `p`: `(1/N) sum_k |L_obs,k - L_pred,k| / max_k L_obs,k`.
pub(crate) fn e_prime<M: ImageModel>(problem: &FitProblem<M>, p: [f64; 2]) -> f64 {
    e_prime_of(problem, &problem.values_at(p))
}

/// [`e_prime`] of the predicted values `prediction` (every pixel, row-major).
pub(crate) fn e_prime_of<M: ImageModel>(problem: &FitProblem<M>, prediction: &[f64]) -> f64 {
    let obs_max = problem.observed().iter().fold(0.0f64, |m, v| m.max(*v));
    problem
        .pixels()
        .iter()
        .zip(problem.observed())
        .map(|(&k, &o)| (o - prediction[k]).abs())
        .sum::<f64>()
        / problem.len() as f64
        / obs_max
}

/// The statistics of any least-squares problem at `p` but `E'` (left NaN): the cost, `s^2` and the
/// covariance `s^2 (J^T J)^-1` of the stacked residuals.
pub(crate) fn covariance_at<P: LeastSquares>(problem: &P, p: [f64; 2], lower: f64) -> Statistics {
    let (r, j) = problem.residuals_and_jacobian_at(p);
    let n = r.len();
    let cost: f64 = r.iter().map(|x| x * x).sum();
    let residual_variance = cost / (n as f64 - 2.0).max(1.0);
    let jtj = normal_matrix(&j);
    let at_lower = [p[0] <= lower + 1e-12, p[1] <= lower + 1e-12];
    let (se_log, correlation) = match (jtj.try_inverse(), at_lower) {
        (Some(cov), [false, false]) => spread(&(cov * residual_variance)),
        (_, [false, false] | [true, true]) => ([f64::INFINITY; 2], f64::NAN),
        (_, [bound_a, _]) => {
            let free = usize::from(bound_a);
            let mut se = [f64::INFINITY; 2];
            se[free] = conditional_stderr(jtj[(free, free)], residual_variance);
            (se, f64::NAN)
        }
    };
    Statistics {
        cost,
        residual_variance,
        se_log,
        correlation,
        at_lower,
        e_prime: f64::NAN,
        jtj,
        pixels: n,
    }
}

/// The termination in words for a solution at a lower limit (`None` inside).
pub(crate) fn boundary_termination(at_lower: [bool; 2]) -> Option<&'static str> {
    match at_lower {
        [true, true] => Some("sigma_a and sigma_s at their lower limit"),
        [true, false] => Some("sigma_a at its lower limit"),
        [false, true] => Some("sigma_s at its lower limit"),
        [false, false] => None,
    }
}
