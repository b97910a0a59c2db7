//! Fitting `(sigma_a, sigma_s)` to an observed image: the least-squares problem of the paper's Eq. 6
//! with the exact Jacobian of the dual-number forward model, and three solvers.
//!
//! The problem ([`FitProblem`]) is separate from the solvers, as in argmin: it gives the residuals
//! `r_k = sqrt(w_k) (L_pred,k - L_obs,k)` over the fitted pixels and their Jacobian with respect to the
//! parameters `p = (ln sigma_a, ln sigma_s)` (log space: the coefficients stay positive and the steps
//! are scale-free), and it is public so that a caller can use its own solver or loss. The Jacobian always
//! comes from the 2-gradient dual evaluation of the forward model, never from finite differences.
//!
//! | method | solver | uses |
//! |---|---|---|
//! | `lm` | Levenberg-Marquardt (src/fit/lm.rs) | residuals and Jacobian |
//! | `lbfgs` | argmin's L-BFGS with More-Thuente line search | cost and exact gradient `2 J^T r` |
//! | `nelder-mead` | argmin's Nelder-Mead, the paper's method | cost only |
//!
//! **Common random numbers, re-centred.** The forward model's sample set follows a fixed reference
//! material (docs/forward-model.md), so that within one solve the objective is a smooth deterministic
//! function. A fit starts with the initial guess as the reference; when the solver stops, the forward
//! model is rebuilt around the estimate and the solver is run again from it, until the estimate no
//! longer moves (relative 1e-9, at most [`FitOptions::max_phases`] phases). Each solve is confined to a
//! box of a factor 4.5 around its reference, within which the sample set stays accurate; a solve that
//! ends on a face of the box is re-centred there and continued. The final estimate is then
//! the optimum of an objective whose sample set is matched to it. Every evaluation of every phase is
//! counted.

mod lm;
mod observation;
mod solvers;

pub use lm::{LmOutcome, LmSettings, LmTermination, levenberg_marquardt};
pub use observation::{Observation, ObservedChannel};

use crate::forward::{ForwardError, ForwardModel, IntegratorConfig};
use crate::image::Image;
use crate::material::{Material, MaterialError};
use crate::models::{ClassicDipole, DirectionalDipole, ModelKind};
use crate::scalar::{Grad2, Scalar, grad2_parts};
use crate::scene::Scene;
use nalgebra::{DMatrix, DVector, Matrix2};
use std::time::Instant;

/// A fit that cannot be set up or that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The observation cannot be used (missing file, wrong size, no fitted pixels, non-finite values).
    #[error("observation: {0}")]
    Observation(String),
    /// The forward model cannot be built.
    #[error(transparent)]
    Forward(#[from] ForwardError),
    /// The initial guess is not a valid material.
    #[error("initial guess: {0}")]
    Init(MaterialError),
    /// A setting is out of range.
    #[error("invalid fit setting: {0}")]
    Setting(String),
    /// The fit left the physical range or produced non-finite values.
    #[error("the fit of channel {channel} diverged: {reason}")]
    Diverged {
        /// The channel.
        channel: String,
        /// What happened.
        reason: String,
    },
}

/// The solver of a fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Levenberg-Marquardt with the exact Jacobian.
    Lm,
    /// L-BFGS (argmin) with the exact gradient and a More-Thuente line search.
    Lbfgs,
    /// Nelder-Mead (argmin) on cost values alone: the paper's method, the baseline.
    NelderMead,
}

impl Method {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Lm => "lm",
            Method::Lbfgs => "lbfgs",
            Method::NelderMead => "nelder-mead",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lm" => Ok(Method::Lm),
            "lbfgs" => Ok(Method::Lbfgs),
            "nelder-mead" => Ok(Method::NelderMead),
            other => Err(format!(
                "unknown method `{other}`: expected `lm`, `lbfgs` or `nelder-mead`"
            )),
        }
    }
}

/// The default initial guess `(sigma_a, sigma_s)` (mm^-1): in the middle, in log space, of the range of
/// the paper's materials (sigma_a 1e-3 to 0.1, sigma_s 0.1 to 3), from which lm converges over that
/// range (tests/fit.rs).
pub const DEFAULT_INIT: [f64; 2] = [0.01, 0.5];

/// The lower and upper limits of both coefficients during a fit (mm^-1). Reaching the lower limit of
/// either is reported as a boundary solution (the data prefer no absorption, or no scattering: the
/// paper's own fits report 0.0000 for some radii); reaching the upper limit is a divergence.
pub const SIGMA_RANGE: (f64, f64) = (1e-9, 1e6);

/// The settings of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// The solver.
    pub method: Method,
    /// The initial guess `(sigma_a, sigma_s)` (mm^-1).
    pub init: [f64; 2],
    /// Additional starting points: the best of all is kept.
    pub extra_starts: Vec<[f64; 2]>,
    /// The forward model's integrator.
    pub integrator: IntegratorConfig,
    /// Iteration limit of each solve.
    pub max_iterations: usize,
    /// Re-centring phases of the forward model's sample set (at least 1).
    pub max_phases: usize,
    /// Leave out sphere pixels with a non-finite observation instead of refusing the observation.
    pub ignore_nonfinite: bool,
    /// Weight the residuals by `1 / stderr^2` when the observation has standard errors (the default);
    /// `false` fits the plain squared error of the paper's Eq. 6.
    pub weighted: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            method: Method::Lm,
            init: DEFAULT_INIT,
            extra_starts: Vec::new(),
            integrator: IntegratorConfig::default(),
            max_iterations: 200,
            max_phases: 20,
            ignore_nonfinite: false,
            weighted: true,
        }
    }
}

/// The least-squares problem of one channel: residuals `sqrt(w_k) (L_pred,k(p) - L_obs,k)` over the
/// fitted pixels, as functions of `p = (ln sigma_a, ln sigma_s)` (or of any material a caller builds).
#[derive(Clone)]
pub struct FitProblem {
    forward: ForwardModel,
    model: ModelKind,
    eta: f64,
    g: f64,
    /// Row-major indices of the fitted pixels.
    pixels: Vec<usize>,
    /// The observed values of the fitted pixels.
    observed: Vec<f64>,
    /// `sqrt(w_k)` of the fitted pixels.
    sqrt_weights: Vec<f64>,
}

impl std::fmt::Debug for FitProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FitProblem")
            .field("model", &self.model)
            .field("forward", &self.forward)
            .field("residuals", &self.pixels.len())
            .finish_non_exhaustive()
    }
}

impl FitProblem {
    /// The problem of fitting `model` to the observed `values` (row-major, every pixel) at `pixels`, with
    /// `sqrt_weights` per fitted pixel, using `forward` (whose scene gives `eta` and `g`).
    pub fn new(
        forward: ForwardModel,
        model: ModelKind,
        pixels: Vec<usize>,
        values: &[f64],
        sqrt_weights: Vec<f64>,
    ) -> Self {
        let observed = pixels.iter().map(|&k| values[k]).collect();
        let (eta, g) = (forward.scene().eta, forward.scene().g);
        Self {
            forward,
            model,
            eta,
            g,
            pixels,
            observed,
            sqrt_weights,
        }
    }

    /// The forward model.
    pub fn forward(&self) -> &ForwardModel {
        &self.forward
    }

    /// Replace the forward model (for example one re-centred on a new reference material).
    pub fn set_forward(&mut self, forward: ForwardModel) {
        self.forward = forward;
    }

    /// The number of residuals.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// Whether there are no residuals.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// The observed values of the fitted pixels.
    pub fn observed(&self) -> &[f64] {
        &self.observed
    }

    /// The fitted pixels (row-major indices).
    pub fn pixels(&self) -> &[usize] {
        &self.pixels
    }

    /// The residuals for any material over any scalar: the generic core, through which a caller's own
    /// parameterisation (and its derivatives) flows.
    pub fn residuals_of<T: Scalar>(&self, material: &Material<T>) -> Vec<T> {
        let c = material.coefficients();
        let image = match self.model {
            ModelKind::Directional => self.forward.evaluate(&DirectionalDipole, &c),
            ModelKind::Dipole => self.forward.evaluate(&ClassicDipole, &c),
        };
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&k, &obs), &w)| (image[k] - obs) * w)
            .collect()
    }

    fn material<T: Scalar>(&self, sigma_a: T, sigma_s: T) -> Material<T> {
        Material {
            sigma_a,
            sigma_s,
            g: self.g,
            eta: self.eta,
        }
    }

    /// The residuals at `p = (ln sigma_a, ln sigma_s)` (f64 only).
    pub fn residuals(&self, p: [f64; 2]) -> Vec<f64> {
        self.residuals_of(&self.material(p[0].exp(), p[1].exp()))
    }

    /// The residuals at `p = (ln sigma_a, ln sigma_s)` and their Jacobian with respect to `p` (one row
    /// of two derivatives per residual), from one dual-number evaluation.
    pub fn residuals_and_jacobian(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>) {
        let m = crate::derivatives::seed_log_sigma(&self.material(p[0].exp(), p[1].exp()));
        let r: Vec<Grad2> = self.residuals_of(&m);
        (
            r.iter().map(|x| x.re).collect(),
            r.iter().map(grad2_parts).collect(),
        )
    }

    /// `sum r^2` at `p`.
    pub fn cost(&self, p: [f64; 2]) -> f64 {
        self.residuals(p).iter().map(|r| r * r).sum()
    }

    /// The predicted image at `(sigma_a, sigma_s)`.
    pub fn prediction(&self, sigma: [f64; 2]) -> Image {
        let m = self.material(sigma[0], sigma[1]);
        match self.model {
            ModelKind::Directional => self.forward.image(&DirectionalDipole, &m),
            ModelKind::Dipole => self.forward.image(&ClassicDipole, &m),
        }
    }
}

/// The result of the fit of one channel (the object of the report's `channels` array).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChannelFit {
    /// The channel (`R,G,B` when the three were equal and fitted once).
    pub name: String,
    /// Estimated `sigma_a` (mm^-1).
    pub sigma_a: f64,
    /// Estimated `sigma_s` (mm^-1).
    pub sigma_s: f64,
    /// Standard error of `sigma_a` (mm^-1), from `s^2 (J^T J)^-1` at the optimum (delta method from log
    /// space).
    pub stderr_sigma_a: f64,
    /// Standard error of `sigma_s` (mm^-1).
    pub stderr_sigma_s: f64,
    /// Correlation of the two estimates.
    pub correlation: f64,
    /// Final cost `sum_k w_k (L_obs,k - L_pred,k)^2` (the paper's Eq. 6, weighted if the observation has
    /// standard errors).
    pub cost: f64,
    /// The residual variance `s^2 = cost / (N - 2)`.
    pub residual_variance: f64,
    /// The paper's normalised error `E' = (1/N) sum_k |L_obs,k - L_pred,k| / max_k L_obs,k` (Eq. 7).
    pub e_prime: f64,
    /// Number of fitted pixels `N`.
    pub pixels: usize,
    /// Solver iterations, over all phases.
    pub iterations: usize,
    /// Evaluations of the residuals (images), over all phases.
    pub residual_evaluations: usize,
    /// Evaluations of the Jacobian (images with gradients), over all phases.
    pub jacobian_evaluations: usize,
    /// Re-centring phases of the forward model.
    pub phases: usize,
    /// Wall time of this channel's fit (s), including the forward model's setup.
    pub wall_seconds: f64,
    /// Why the last solve stopped.
    pub termination: String,
    /// Whether the solver converged (a boundary solution at `sigma_a -> 0` counts as converged).
    pub converged: bool,
    /// The initial guess that gave this result.
    pub init: [f64; 2],
}

/// The fit report: its top level has `model`, `method` and `channels`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitReport {
    /// The model.
    pub model: ModelKind,
    /// The solver.
    pub method: Method,
    /// The integrator of the forward model and its samples per pixel.
    pub integrator: String,
    /// Samples per pixel.
    pub samples: usize,
    /// Whether the residuals were weighted by `1 / stderr^2`.
    pub weighted: bool,
    /// One object per fitted channel.
    pub channels: Vec<ChannelFit>,
    /// Total wall time (s).
    pub wall_seconds: f64,
}

/// One solve of one phase.
struct Solve {
    p: [f64; 2],
    iterations: usize,
    residual_evaluations: usize,
    jacobian_evaluations: usize,
    termination: String,
    converged: bool,
}

fn ln_bounds() -> (f64, f64) {
    (SIGMA_RANGE.0.ln(), SIGMA_RANGE.1.ln())
}

/// A box in parameter space: `(lower, upper)` for `(ln sigma_a, ln sigma_s)`.
pub(crate) type Bounds = ([f64; 2], [f64; 2]);

/// Run one solver from `p0` on a fixed problem, within `bounds`; `scale` normalises the cost for the
/// argmin solvers, and `first` marks the first phase (Nelder-Mead starts with a larger simplex there).
fn solve(
    problem: &FitProblem,
    method: Method,
    p0: [f64; 2],
    scale: f64,
    first: bool,
    bounds: Bounds,
    max_iterations: usize,
) -> Result<Solve, String> {
    match method {
        Method::Lm => {
            let settings = LmSettings {
                max_iterations,
                ..LmSettings::default()
            };
            let out = levenberg_marquardt(&p0, &bounds.0, &bounds.1, &settings, |p| {
                let (r, j) = problem.residuals_and_jacobian([p[0], p[1]]);
                if r.iter().chain(j.iter().flatten()).any(|x| !x.is_finite()) {
                    return None;
                }
                let jm = DMatrix::from_fn(r.len(), 2, |i, k| j[i][k]);
                Some((DVector::from_vec(r), jm))
            })
            .ok_or("the residuals at the starting point are not finite")?;
            Ok(Solve {
                p: [out.params[0], out.params[1]],
                iterations: out.iterations,
                residual_evaluations: out.evaluations,
                jacobian_evaluations: out.evaluations,
                termination: format!("{:?}", out.termination),
                converged: out.termination.converged(),
            })
        }
        Method::Lbfgs => solvers::lbfgs(problem, p0, scale, bounds, max_iterations),
        Method::NelderMead => {
            let size = if first { 0.5 } else { 0.05 };
            solvers::nelder_mead(problem, p0, scale, size, bounds, max_iterations)
        }
    }
}

/// The half-width of the trust box of one phase, in `ln sigma`: within a factor `e^1.5 = 4.5` of the
/// reference material, the forward model's sample set stays accurate (docs/fitting.md).
const PHASE_BOX: f64 = 1.5;

/// Fit one channel from one start, with the re-centring phases.
fn fit_from(
    scene: &Scene,
    model: ModelKind,
    observation: &Observation,
    channel: &ObservedChannel,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, FitProblem), FitError> {
    let start = Instant::now();
    let material = |s: [f64; 2]| Material::new(s[0], s[1], scene.g, scene.eta);
    let reference = material(init).map_err(FitError::Init)?;
    let forward = ForwardModel::new(scene, options.integrator, &reference)?;
    let mut problem = FitProblem::new(
        forward,
        model,
        observation.pixels.clone(),
        &channel.values,
        if options.weighted {
            observation.sqrt_weights()
        } else {
            vec![1.0; observation.pixels.len()]
        },
    );
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.name.clone(),
        reason,
    };
    let mut p = [init[0].ln(), init[1].ln()];
    let mut reference = p;
    let scale = problem.cost(p).max(f64::MIN_POSITIVE);
    let (lo, hi) = ln_bounds();
    // The evaluation of the cost scale counts.
    let (mut iterations, mut residual_evaluations, mut jacobian_evaluations, mut phases) =
        (0, 1, 0, 0);
    let mut last: Option<Solve> = None;
    let (mut still_moving, mut settled, mut last_move) = (false, false, 0.0);
    for phase in 0..options.max_phases.max(1) {
        if phase > 0 {
            reference = p;
            let m = material([p[0].exp(), p[1].exp()]).map_err(|e| diverged(e.to_string()))?;
            problem.set_forward(ForwardModel::new(scene, options.integrator, &m)?);
        }
        // 1. Solve within the trust box around the reference (and the physical range).
        let bounds = (
            [
                (reference[0] - PHASE_BOX).max(lo),
                (reference[1] - PHASE_BOX).max(lo),
            ],
            [
                (reference[0] + PHASE_BOX).min(hi),
                (reference[1] + PHASE_BOX).min(hi),
            ],
        );
        let s = solve(
            &problem,
            options.method,
            p,
            scale,
            phase == 0,
            bounds,
            options.max_iterations,
        )
        .map_err(diverged)?;
        phases += 1;
        iterations += s.iterations;
        residual_evaluations += s.residual_evaluations;
        jacobian_evaluations += s.jacobian_evaluations;
        p = s.p;
        // 2. Done when the estimate is inside the box and (after the first phase) the re-centred sample
        //    set no longer moves it; otherwise re-centre on the estimate.
        let on_face = (0..2).any(|i| {
            (p[i] <= bounds.0[i] + 1e-12 && bounds.0[i] > lo)
                || (p[i] >= bounds.1[i] - 1e-12 && bounds.1[i] < hi)
        });
        let moved = (p[0] - reference[0]).abs().max((p[1] - reference[1]).abs());
        last = Some(s);
        still_moving = on_face || moved > 1e-6;
        last_move = moved;
        if !on_face && phase > 0 && moved < 1e-9 {
            settled = true;
            break;
        }
        if p[1] >= hi - 1e-12 || p[0] >= hi - 1e-12 {
            break;
        }
    }
    if p.iter().any(|x| !x.is_finite()) || p[0] >= hi - 1e-12 || p[1] >= hi - 1e-12 {
        return Err(diverged(format!(
            "the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 left the range [{:e}, {:e}]",
            p[0].exp(),
            p[1].exp(),
            SIGMA_RANGE.0,
            SIGMA_RANGE.1
        )));
    }
    if !settled && still_moving {
        return Err(diverged(format!(
            "after {phases} re-centrings the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 was still moving (by {last_move:.1e} in ln sigma in the last one)",
            p[0].exp(),
            p[1].exp()
        )));
    }
    let last = last.expect("at least one phase");
    // Statistics at the optimum: s^2 (J^T J)^-1 in log space, then the delta method.
    let (r, j) = problem.residuals_and_jacobian(p);
    let n = r.len();
    let cost: f64 = r.iter().map(|x| x * x).sum();
    let s2 = cost / (n as f64 - 2.0).max(1.0);
    let mut jtj = Matrix2::zeros();
    for row in &j {
        for a in 0..2 {
            for b in 0..2 {
                jtj[(a, b)] += row[a] * row[b];
            }
        }
    }
    let at_lower = [p[0] <= lo + 1e-12, p[1] <= lo + 1e-12];
    let at_boundary = at_lower[0] || at_lower[1];
    let (se_log, correlation) = match jtj.try_inverse() {
        Some(cov) if !at_boundary => {
            let cov = cov * s2;
            let (va, vs) = (cov[(0, 0)].max(0.0), cov[(1, 1)].max(0.0));
            ([va.sqrt(), vs.sqrt()], cov[(0, 1)] / (va * vs).sqrt())
        }
        // Singular (or at a boundary, where the cost has no curvature): no finite standard error.
        _ => ([f64::INFINITY, f64::INFINITY], f64::NAN),
    };
    let sigma = [p[0].exp(), p[1].exp()];
    let prediction = problem.prediction(sigma);
    let obs_max = problem.observed().iter().fold(0.0f64, |m, v| m.max(*v));
    let e_prime = problem
        .pixels()
        .iter()
        .zip(problem.observed())
        .map(|(&k, &o)| (o - prediction.values[k]).abs())
        .sum::<f64>()
        / n as f64
        / obs_max;
    let termination = if at_boundary {
        match at_lower {
            [true, true] => "sigma_a and sigma_s at their lower limit".to_string(),
            [true, false] => "sigma_a at its lower limit".to_string(),
            _ => "sigma_s at its lower limit".to_string(),
        }
    } else {
        last.termination.clone()
    };
    Ok((
        ChannelFit {
            name: channel.name.clone(),
            sigma_a: sigma[0],
            sigma_s: sigma[1],
            stderr_sigma_a: sigma[0] * se_log[0],
            stderr_sigma_s: sigma[1] * se_log[1],
            correlation,
            cost,
            residual_variance: s2,
            e_prime,
            pixels: n,
            iterations,
            residual_evaluations,
            jacobian_evaluations,
            phases,
            wall_seconds: start.elapsed().as_secs_f64(),
            termination: if settled || at_boundary {
                termination
            } else {
                format!("{termination}; re-centring not settled (last move {last_move:.1e})")
            },
            converged: (last.converged || at_boundary)
                && (settled || at_boundary || last_move < 1e-6),
            init,
        },
        problem,
    ))
}

/// Fit every channel of an observation; returns the report and, per channel, the problem at the
/// optimum (for predictions and further analysis).
pub fn fit(
    scene: &Scene,
    model: ModelKind,
    observation: &Observation,
    options: &FitOptions,
) -> Result<(FitReport, Vec<FitProblem>), FitError> {
    let start = Instant::now();
    for s in std::iter::once(&options.init).chain(&options.extra_starts) {
        Material::new(s[0], s[1], scene.g, scene.eta).map_err(FitError::Init)?;
    }
    let mut channels = Vec::new();
    let mut problems = Vec::new();
    for channel in &observation.channels {
        let mut best: Option<(ChannelFit, FitProblem)> = None;
        let mut first_error = None;
        for &init in std::iter::once(&options.init).chain(&options.extra_starts) {
            match fit_from(scene, model, observation, channel, options, init) {
                Ok(f) => {
                    if best.as_ref().is_none_or(|b| f.0.cost < b.0.cost) {
                        best = Some(f);
                    }
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        let (fit, problem) = match (best, first_error) {
            (Some(b), _) => b,
            (None, Some(e)) => return Err(e),
            (None, None) => unreachable!("at least one start"),
        };
        channels.push(fit);
        problems.push(problem);
    }
    Ok((
        FitReport {
            model,
            method: options.method,
            integrator: options.integrator.kind.name().to_string(),
            samples: options.integrator.samples,
            weighted: options.weighted && observation.stderr.is_some(),
            channels,
            wall_seconds: start.elapsed().as_secs_f64(),
        },
        problems,
    ))
}
