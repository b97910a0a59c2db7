//! What a fit reports at its optimum: the cost, the residual variance, the standard errors and the
//! correlation of the estimates, each observation's share, and the paper's error `E'`.
//!
//! For a deterministic model (the dipoles) the covariance of `p = (ln sigma_a, ln sigma_s)` is the
//! Gauss-Newton one, `s^2 (J^T J)^-1` with `s^2 = cost / (N - 2)`. For a Monte Carlo model (the path
//! model) it includes the model's own noise: to first order the estimate moves by `(J^T J)^-1 J^T
//! (delta r)` for a perturbation `delta r` of the weighted residuals, whose covariance is the
//! observation's (its `stderr` channel, or the residuals' spread less the model's share) plus the
//! model's ([`ImageModel::noise_covariance`]), so the covariance is the sandwich `A (M_obs + M_model) A`
//! with `A` the inverse of the expected normal matrix `J^T J - cov(J)`, and its two shares are reported.

use super::joint::JointProblem;
use super::problem::{FitProblem, LeastSquares, Response, ln_bounds};
use super::report::ObservationFit;
use crate::image_model::ImageModel;
use nalgebra::{DMatrix, Matrix2};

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

/// The statistics of any least-squares problem at `p` but `E'` (left NaN): the cost, `s^2` and the
/// covariance `s^2 (J^T J)^-1` of the stacked residuals.
pub(crate) fn covariance_at<P: LeastSquares>(problem: &P, p: [f64; 2], lower: f64) -> Statistics {
    let (r, j) = problem.residuals_and_jacobian_at(p);
    let n = r.len();
    let cost: f64 = r.iter().map(|x| x * x).sum();
    let parameters = 2 + problem.linear_parameters();
    let residual_variance = cost / (n as f64 - parameters as f64).max(1.0);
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

/// The covariance of a Monte Carlo model's estimate in log space: the standard errors and correlation,
/// and the two shares of the standard errors.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Noise {
    /// The statistics with the total standard errors and correlation.
    pub stats: Statistics,
    /// Standard errors of `ln sigma` from the model's noise alone.
    pub model: [f64; 2],
    /// From the observation's noise alone.
    pub observation: [f64; 2],
    /// The factor on each coefficient's profile-likelihood threshold ([`profile_scale`]).
    pub profile_scale: [f64; 2],
}

/// Everything a fit reports at its optimum.
#[derive(Debug, Clone)]
pub(crate) struct Optimum {
    /// The statistics: for a Monte Carlo model with the sandwich's standard errors.
    pub stats: Statistics,
    /// The free linear parameters (exposures, offsets) at the optimum, with their covariance and the
    /// coefficients' cross terms: the covariance of `(ln sigma_a, ln sigma_s, alpha)`.
    pub linear: Option<(Vec<f64>, DMatrix<f64>)>,
    /// The two shares of the standard errors of `ln sigma` (model, observation), for a Monte Carlo
    /// model.
    pub shares: Option<([f64; 2], [f64; 2])>,
    /// The factor on each coefficient's profile-likelihood threshold ([`profile_scale`]): 1 for a
    /// deterministic model.
    pub profile_scale: [f64; 2],
    /// Each observation's share of the fit.
    pub observations: Vec<ObservationFit>,
}

/// The statistics of `problem` at `p` (module documentation), each observation's share, and `E'` over
/// all pixels (each image's residuals relative to its own brightest pixel, as in Eq. 7).
pub(crate) fn at_optimum<M: ImageModel>(problem: &JointProblem<M>, p: [f64; 2]) -> Optimum {
    let mut stats = covariance_at(problem, p, ln_bounds().0);
    let observations: Vec<ObservationFit> = problem
        .members()
        .iter()
        .zip(problem.names())
        .map(|(m, name)| observation_fit(m, name, p))
        .collect();
    stats.e_prime = match observations.as_slice() {
        [one] => one.e_prime,
        all => all.iter().map(|s| s.e_prime * s.pixels as f64).sum::<f64>() / stats.pixels as f64,
    };
    let noise = noise_at(problem, p, &stats);
    let shares = noise.as_ref().map(|n| (n.model, n.observation));
    let profile_scale = noise.as_ref().map_or([1.0; 2], |n| n.profile_scale);
    if let Some(n) = noise {
        stats.se_log = n.stats.se_log;
        stats.correlation = n.stats.correlation;
    }
    let linear = linear_covariance(problem, p, &stats);
    Optimum {
        stats,
        linear,
        shares,
        profile_scale,
        observations,
    }
}

/// The factor on the profile-likelihood threshold of a coefficient of a Monte Carlo model: the
/// sandwich's variance `sandwich` over the one the cost's curvature implies with the residual
/// variance, `curvature = s^2 (E^-1)_kk` (`E` the expected normal matrix), at least 1.
///
/// The profile of the cost moves along one record, whose noise is the same at every point: its rise
/// measures the observation's information (and the model's noise as if it were independent between
/// pixels), not how far the record's own noise moves the whole valley of the cost. The sandwich
/// does ([`sandwich`]). For a scalar parameter the likelihood-ratio statistic scaled by `V_curvature /
/// V_sandwich` is again chi-square with one degree of freedom to first order (the adjustment of
/// Chandler and Bate 2007 for a misspecified likelihood), so the threshold `3.84 s^2` becomes `3.84
/// s^2` times this factor, and where the cost is quadratic the interval is the sandwich's. Measured: a
/// free-exposure path fit of a 24 x 24 photograph (R = 5 mm, sigma_a 0.02, 1024 samples per pixel)
/// reported `0.034 +- 0.029` with the profile interval `[0.0247, 0.0461]`, which excluded the truth,
/// and the fit's seed alone moved the estimate from 0.0013 to 0.036 (six seeds). At least 1: the
/// threshold with the residual variance stays the floor. Where `E` is not positive definite (no
/// standard error) the ratio of the coefficient alone is used, `(M_kk / E_kk^2) / (s^2 / E_kk)`; 1
/// where that is undefined too (a coefficient at its limit, `E_kk <= 0`).
pub(crate) fn profile_scale(sandwich: f64, curvature: f64) -> f64 {
    if sandwich.is_finite() && curvature.is_finite() && curvature > 0.0 {
        (sandwich / curvature).max(1.0)
    } else {
        1.0
    }
}

/// [`profile_scale`] of each coefficient alone: its meat `M_kk` (both shares) over `s^2 E_kk`.
fn diagonal_scale(stats: &Statistics, expected: Matrix2<f64>, meat: Matrix2<f64>) -> [f64; 2] {
    [0, 1].map(|k| match expected[(k, k)] > 0.0 && !stats.at_lower[k] {
        true => profile_scale(meat[(k, k)], stats.residual_variance * expected[(k, k)]),
        false => 1.0,
    })
}

/// The covariance of `(ln sigma_a, ln sigma_s, alpha)` with the free linear parameters `alpha` at
/// `p`: for a deterministic model `s^2` times the inverse of the whole Gauss-Newton matrix; for a
/// Monte Carlo model the whole sandwich `A^-1 (M_obs + M_model) A^-1` (as the coefficients' own, in
/// every parameter); its block of the coefficients that of `stats`. A coefficient at its lower limit
/// is held there (no curvature across the limit): the others' covariance is conditional on it, and
/// it has none. Every entry NaN where the coefficients have no standard errors, or the matrix is not
/// positive definite. `None` without free linear parameters.
fn linear_covariance<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    stats: &Statistics,
) -> Option<(Vec<f64>, DMatrix<f64>)> {
    let profiled = problem.profiled_at(p)?;
    let m = profiled.blocks.2.nrows();
    let free: Vec<usize> = (0..m + 2)
        .filter(|&i| i >= 2 || !stats.at_lower[i])
        .collect();
    let assemble = |(n, c, h): &(Matrix2<f64>, DMatrix<f64>, DMatrix<f64>)| {
        let mut full = DMatrix::zeros(m + 2, m + 2);
        full.view_mut((0, 0), (2, 2)).copy_from(n);
        full.view_mut((0, 2), (2, m)).copy_from(c);
        full.view_mut((2, 0), (m, 2)).copy_from(&c.transpose());
        full.view_mut((2, 2), (m, m)).copy_from(h);
        DMatrix::from_fn(free.len(), free.len(), |a, b| full[(free[a], free[b])])
    };
    let nan = || DMatrix::from_element(free.len(), free.len(), f64::NAN);
    // Only a positive definite matrix is the curvature of a minimum: an indefinite one (the model's
    // noise correction larger than the data's curvature in some direction) has an inverse whose
    // diagonal may look like variances but describes nothing. Then no parameter has a standard
    // error, as the coefficients have none (their marginal spread is in every other's).
    let inverse = |a: DMatrix<f64>| a.cholesky().map(|c| c.inverse());
    let determined = stats
        .se_log
        .iter()
        .zip(stats.at_lower)
        .all(|(s, lower)| lower || s.is_finite());
    let reduced = match &profiled.expected_blocks {
        _ if !determined => nan(),
        None => inverse(assemble(&profiled.blocks))
            .map_or_else(nan, |inverse| inverse * stats.residual_variance),
        Some(expected) => {
            let meat = full_meats(problem, p, &profiled, &free);
            inverse(assemble(expected)).map_or_else(nan, |a| &a * meat * &a)
        }
    };
    let mut cov = DMatrix::from_element(m + 2, m + 2, f64::NAN);
    for (a, &i) in free.iter().enumerate() {
        for (b, &j) in free.iter().enumerate() {
            cov[(i, j)] = reduced[(a, b)];
        }
    }
    // The coefficients' own block: the statistics' (the sandwich, for a Monte Carlo model).
    if !stats.at_lower.contains(&true) {
        let [sa, ss] = stats.se_log;
        cov[(0, 0)] = sa * sa;
        cov[(1, 1)] = ss * ss;
        cov[(0, 1)] = stats.correlation * sa * ss;
        cov[(1, 0)] = cov[(0, 1)];
    }
    Some((profiled.alpha.iter().copied().collect(), cov))
}

/// The meat `M_obs + M_model` of the whole sandwich in the parameters `free` (indices into `(theta,
/// alpha)`): every member's observation share (its standard errors, or its residuals' spread less the
/// model's share) and its model's own noise, over the rows of the whole Jacobian.
fn full_meats<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    profiled: &super::photometry::Profiled,
    free: &[usize],
) -> DMatrix<f64> {
    let material = problem.material_at(p);
    let n = free.len();
    let mut meat = DMatrix::zeros(n, n);
    let mut first = 0;
    for (member, response) in problem.members().iter().zip(&profiled.responses) {
        let rows = &profiled.rows[first..first + member.len()];
        let residuals = &profiled.objective.residuals[first..first + member.len()];
        first += member.len();
        let sw = member.sqrt_weights();
        let e = member.evaluation(&material);
        let k = response.exposure;
        // 1. The observation's share: its standard errors (with its weights), or the residuals'
        //    spread less the model's expected share.
        let model_cost: f64 = member
            .pixels()
            .iter()
            .zip(sw)
            .map(|(&i, &s)| s * s * k * k * e.noise.as_ref().map_or(0.0, |noise| noise[i].variance))
            .sum();
        let cost: f64 = residuals.iter().map(|r| r * r).sum();
        let s2 = ((cost - model_cost) / (member.len() as f64 - 2.0).max(1.0)).max(0.0);
        for (r, row) in rows.iter().enumerate() {
            let v = match member.observed_stderr() {
                Some(se) => sw[r] * sw[r] * se[r] * se[r],
                None => s2,
            };
            for a in 0..n {
                for b in 0..n {
                    meat[(a, b)] += v * row[free[a]] * row[free[b]];
                }
            }
        }
        // 2. The model's: the gradient's coefficients per unit of its value (the image is k L).
        let coefficients = DMatrix::from_fn(rows.len(), n, |r, a| k * sw[r] * rows[r][free[a]]);
        if let Some(mm) = member
            .model()
            .noise_covariance(&e, member.pixels(), &coefficients)
        {
            meat += mm;
        }
    }
    meat
}

/// The covariance with a Monte Carlo model's own noise at `p`, from the classic statistics `stats`
/// there: every image's two meats summed, and the joint expected normal matrix. `None` for a
/// deterministic model.
pub(crate) fn noise_at<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    stats: &Statistics,
) -> Option<Noise> {
    let (mut observation, mut model) = (Matrix2::zeros(), Matrix2::zeros());
    let (_, jacobian) = problem.residuals_and_jacobian(p);
    let responses = problem.responses_at(p);
    let mut first = 0;
    for (member, response) in problem.members().iter().zip(responses) {
        let rows = &jacobian[first..first + member.len()];
        first += member.len();
        let (mo, mm) = meats(member, p, rows, response)?;
        observation += mo;
        model += mm;
    }
    let expected = problem.objective(p).expected_normal.unwrap_or(stats.jtj);
    Some(sandwich(stats, expected, observation, model))
}

/// The two meats of one image at `p`, whose rows of the (projected) Jacobian of the joint problem are
/// `j` and whose camera's response is `response`: the covariance of `J^T W delta r` from the
/// observation's noise and from the model's (`None` for a deterministic model). Without standard
/// errors the observation's noise is the residuals' spread less the model's expected share.
fn meats<M: ImageModel>(
    member: &FitProblem<M>,
    p: [f64; 2],
    j: &[[f64; 2]],
    response: Response,
) -> Option<(Matrix2<f64>, Matrix2<f64>)> {
    let material = member.material_at(p);
    let evaluation = member.evaluation(&material);
    let sw = member.sqrt_weights();
    let k = response.exposure;
    // 1. The model's share, from the gradient's coefficients c_k = w_k dr_k/dp per unit of the
    //    model's value (the image is k L).
    let coefficients = DMatrix::from_fn(j.len(), 2, |r, a| k * sw[r] * j[r][a]);
    let meat = member
        .model()
        .noise_covariance(&evaluation, member.pixels(), &coefficients)?;
    let meat_model = Matrix2::new(meat[(0, 0)], meat[(0, 1)], meat[(1, 0)], meat[(1, 1)]);
    // 2. The observation's share: its standard errors, or the residuals' spread less the model's share.
    let meat_observation = match member.observed_stderr() {
        Some(se) => {
            let mut m = Matrix2::zeros();
            for ((row, &s), &e) in j.iter().zip(sw).zip(se) {
                let v = s * s * e * e;
                for a in 0..2 {
                    for b in 0..2 {
                        m[(a, b)] += v * row[a] * row[b];
                    }
                }
            }
            m
        }
        None => {
            let noise = evaluation.noise.as_deref().unwrap_or(&[]);
            let kk = k * k;
            let model_cost: f64 = member
                .pixels()
                .iter()
                .zip(sw)
                .map(|(&i, &s)| s * s * kk * noise.get(i).map_or(0.0, |n| n.variance))
                .sum();
            let r = member.residuals_with(&evaluation, response);
            let cost: f64 = r.iter().map(|x| x * x).sum();
            let n = (member.len() as f64 - 2.0).max(1.0);
            // The residual variance less the model's expected share; a variance is at least 0.
            let s2 = ((cost - model_cost) / n).max(0.0);
            normal_matrix(j) * s2
        }
    };
    Some((meat_observation, meat_model))
}

/// The sandwich of the free coefficient `free` alone, the other held at its lower limit:
/// `(M_obs + M_model)_ff / E_ff^2` with `E` the expected normal matrix (the 1 x 1 blocks), and its two
/// shares; none for the coefficient at the limit, and no correlation. None either where `E_ff` is not
/// positive (the noise hides the curvature).
fn conditional_sandwich(
    stats: &Statistics,
    free: usize,
    expected: Matrix2<f64>,
    [meat_observation, meat_model]: [Matrix2<f64>; 2],
) -> Noise {
    let e = expected[(free, free)];
    let se = |meat: f64| {
        let mut out = [f64::INFINITY; 2];
        if e > 0.0 {
            // A meat is a covariance: its diagonal is non-negative; the clamp only guards rounding.
            out[free] = meat.max(0.0).sqrt() / e;
        }
        out
    };
    let (mo, mm) = (meat_observation[(free, free)], meat_model[(free, free)]);
    let mut out = stats.clone();
    out.se_log = se(mo + mm);
    out.correlation = f64::NAN;
    Noise {
        stats: out,
        model: se(mm),
        observation: se(mo),
        profile_scale: diagonal_scale(stats, expected, meat_observation + meat_model),
    }
}

/// The covariance `A (M_obs + M_model) A` with `A` the inverse of the expected normal matrix, and its
/// two shares. Where that matrix is not positive definite the data cannot separate the coefficients at
/// this noise: no standard error.
fn sandwich(
    stats: &Statistics,
    expected: Matrix2<f64>,
    meat_observation: Matrix2<f64>,
    meat_model: Matrix2<f64>,
) -> Noise {
    if let [bound_a, bound_s] = stats.at_lower
        && bound_a != bound_s
    {
        return conditional_sandwich(
            stats,
            usize::from(bound_a),
            expected,
            [meat_observation, meat_model],
        );
    }
    let mut out = stats.clone();
    let definite = expected[(0, 0)] > 0.0 && expected.determinant() > 0.0;
    let Some(a) = expected
        .try_inverse()
        .filter(|_| definite && !stats.at_lower.contains(&true))
    else {
        out.se_log = [f64::INFINITY; 2];
        out.correlation = f64::NAN;
        return Noise {
            stats: out,
            model: [f64::INFINITY; 2],
            observation: [f64::INFINITY; 2],
            profile_scale: diagonal_scale(stats, expected, meat_observation + meat_model),
        };
    };
    let total = a * (meat_observation + meat_model) * a;
    let (se, correlation) = spread(&total);
    out.se_log = se;
    out.correlation = correlation;
    Noise {
        stats: out,
        model: spread(&(a * meat_model * a)).0,
        observation: spread(&(a * meat_observation * a)).0,
        profile_scale: [0, 1]
            .map(|k| profile_scale(total[(k, k)], stats.residual_variance * a[(k, k)])),
    }
}

/// The share of `member` (named `name`) at `p`.
fn observation_fit<M: ImageModel>(
    member: &FitProblem<M>,
    name: &str,
    p: [f64; 2],
) -> ObservationFit {
    // One evaluation for the residuals and the differences (the last one's, when it was at `p`).
    let prediction = member.values_at(p);
    let cost: f64 = member
        .pixels()
        .iter()
        .zip(member.observed())
        .zip(member.sqrt_weights())
        .map(|((&k, &o), &w)| ((prediction[k] - o) * w).powi(2))
        .sum();
    let n = member.len();
    let obs_max = member.observed().iter().fold(0.0f64, |m, v| m.max(*v));
    let diffs: Vec<f64> = member
        .pixels()
        .iter()
        .zip(member.observed())
        .map(|(&k, &o)| (prediction[k] - o) / obs_max)
        .collect();
    ObservationFit {
        name: name.to_string(),
        pixels: n,
        cost,
        residual_variance: cost / (n as f64 - 2.0).max(1.0),
        e_prime: e_prime_of(member, &prediction),
        mean_relative_residual: diffs.iter().sum::<f64>() / n as f64,
        max_relative_residual: diffs.iter().fold(0.0f64, |m, d| m.max(d.abs())),
        exposure: None,
        stderr_exposure: None,
        offset: None,
        stderr_offset: None,
    }
}

/// The paper's Eq. 7 of one image for the predicted values `prediction` (every pixel, row-major):
/// `(1/N) sum_k |L_obs,k - L_pred,k| / max_k L_obs,k`.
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The statistics of a made-up optimum with `sigma_a` at its lower limit.
    fn at_limit() -> Statistics {
        Statistics {
            cost: 1.0,
            residual_variance: 0.5,
            se_log: [f64::INFINITY, 0.1],
            correlation: f64::NAN,
            at_lower: [true, false],
            e_prime: 0.0,
            jtj: Matrix2::new(4.0, 1.0, 1.0, 2.0),
            pixels: 4,
        }
    }

    #[test]
    fn the_profile_scale_is_the_sandwichs_variance_over_the_curvatures_and_at_least_one() {
        // Inside the range: (A M A)_kk / (s^2 A_kk), with A = E^-1 and s^2 = 0.5.
        let mut stats = at_limit();
        stats.at_lower = [false, false];
        let expected = Matrix2::new(4.0, 1.0, 1.0, 2.0);
        let (obs, model) = (
            Matrix2::new(9.0, 5.0, 5.0, 3.0),
            Matrix2::new(7.0, 3.0, 3.0, 1.0),
        );
        let noise = sandwich(&stats, expected, obs, model);
        let a = expected.try_inverse().unwrap();
        let total = a * (obs + model) * a;
        for k in 0..2 {
            let ratio = total[(k, k)] / (0.5 * a[(k, k)]);
            assert!(ratio > 1.0);
            assert!(
                (noise.profile_scale[k] / ratio - 1.0).abs() < 1e-12,
                "{noise:?}"
            );
        }
        // A sandwich smaller than the curvature's variance leaves the threshold as it was.
        let small = sandwich(&stats, expected, obs * 1e-3, model * 1e-3);
        assert_eq!(small.profile_scale, [1.0; 2]);
        // Not positive definite: each coefficient alone, M_kk / (s^2 E_kk) where E_kk > 0.
        let flat = Matrix2::new(4.0, 1.0, 1.0, -0.5);
        let alone = sandwich(&stats, flat, obs, model);
        assert!(
            (alone.profile_scale[0] - 16.0 / (0.5 * 4.0)).abs() < 1e-12,
            "{alone:?}"
        );
        assert_eq!(alone.profile_scale[1], 1.0);
        // At a limit: the free coefficient alone, and 1 for the one at its limit.
        let limit = sandwich(&at_limit(), expected, obs, model);
        assert_eq!(limit.profile_scale, [1.0, 4.0 / (0.5 * 2.0)]);
    }

    #[test]
    fn the_conditional_sandwich_is_that_of_the_free_coefficient_alone() {
        // With E = [[4, 1], [1, 2]] the free sigma_s alone has curvature 2: its variance in log space
        // is (M_obs + M_model)_ss / 2^2 = (0.3 + 0.1) / 4, whatever the sigma_a rows hold.
        let expected = Matrix2::new(4.0, 1.0, 1.0, 2.0);
        let obs = Matrix2::new(9.0, 5.0, 5.0, 0.3);
        let model = Matrix2::new(7.0, 3.0, 3.0, 0.1);
        let noise = sandwich(&at_limit(), expected, obs, model);
        assert_eq!(noise.stats.se_log[0], f64::INFINITY);
        assert!((noise.stats.se_log[1] - (0.4f64 / 4.0).sqrt()).abs() < 1e-15);
        assert!((noise.observation[1] - 0.3f64.sqrt() / 2.0).abs() < 1e-15);
        assert!((noise.model[1] - 0.1f64.sqrt() / 2.0).abs() < 1e-15);
        assert!(noise.stats.correlation.is_nan());
        // A curvature hidden by the noise: no standard error at all.
        let flat = Matrix2::new(4.0, 1.0, 1.0, -0.5);
        assert_eq!(
            sandwich(&at_limit(), flat, obs, model).stats.se_log,
            [f64::INFINITY; 2]
        );
    }
}
