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
//! longer moves (relative 1e-9, or 1e-8 predicted from the rate at which the moves shrink; at most
//! [`FitOptions::max_phases`] phases). Each solve is confined to a
//! box of a factor 4.5 around its reference, within which the sample set stays accurate; a solve that
//! ends on a face of the box is re-centred there and continued. The final estimate is then
//! the optimum of an objective whose sample set is matched to it. Every evaluation of every phase is
//! counted.
//!
//! **Several images.** The solvers see a problem only through [`LeastSquares`], which [`FitProblem`]
//! (one image) and [`JointProblem`] (several images of one material, residuals stacked) implement;
//! [`fit_joint`] fits one `(sigma_a, sigma_s)` per channel to several observations with the same
//! solvers, re-centring (or, for the path model, re-recording of every image) and report, plus each
//! observation's share.

pub mod describe;
mod joint;
mod lm;
mod observation;
mod path;
mod problem;
mod solvers;
mod statistics;

pub use joint::{JointObservation, JointProblem, ObservationFit, fit_joint};
pub use lm::{
    LmOutcome, LmPoint, LmSettings, LmTermination, levenberg_marquardt, levenberg_marquardt_model,
};
pub use observation::{Observation, ObservedChannel};
pub use path::{PathFitDetails, PathFitOptions, PathStart, SETTLED_ESS};
pub use problem::{AnyModel, FitProblem, LeastSquares, Objective};

use crate::forward::{BssrdfImage, ForwardError, ImageModel, IntegratorConfig};
use crate::material::{Material, MaterialError};
use crate::models::ModelKind;
use crate::scene::Scene;
use nalgebra::{DMatrix, DVector};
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
    /// The path model cannot be recorded (the renderer refuses the scene, or the record does not fit in
    /// memory).
    #[error("path model: {0}")]
    Path(String),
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

/// The forward model of a fit, chosen by name on the command line: an analytic BSSRDF through the image
/// integral, or the path tracer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FitModel {
    /// The directional dipole (Frisvad et al. 2014).
    Directional,
    /// The classic dipole (Jensen et al. 2001).
    Dipole,
    /// The path tracer's own paths, reweighted ([`crate::path_model`]): no model error.
    Path,
}

impl FitModel {
    /// Every forward model.
    pub const ALL: [FitModel; 3] = [FitModel::Directional, FitModel::Dipole, FitModel::Path];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            FitModel::Directional => ModelKind::Directional.name(),
            FitModel::Dipole => ModelKind::Dipole.name(),
            FitModel::Path => "path",
        }
    }

    /// The BSSRDF model, if it is one.
    pub fn bssrdf(self) -> Option<ModelKind> {
        match self {
            FitModel::Directional => Some(ModelKind::Directional),
            FitModel::Dipole => Some(ModelKind::Dipole),
            FitModel::Path => None,
        }
    }
}

impl From<ModelKind> for FitModel {
    fn from(kind: ModelKind) -> Self {
        match kind {
            ModelKind::Directional => FitModel::Directional,
            ModelKind::Dipole => FitModel::Dipole,
        }
    }
}

impl std::fmt::Display for FitModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for FitModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "path" => Ok(FitModel::Path),
            other => other.parse::<ModelKind>().map(FitModel::from).map_err(|_| {
                format!("unknown model `{other}`: expected `directional`, `dipole` or `path`")
            }),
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
    /// The settings of the path model (`FitModel::Path` only).
    pub path: PathFitOptions,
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
            path: PathFitOptions::default(),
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
    /// space); with `sigma_s` at its lower limit, conditional on it (`sqrt(s^2 / (J_a^T J_a))`).
    /// Infinite where undefined (at its lower limit, or `J^T J` singular): `null` in the JSON
    /// ([`ChannelFit::stderr`] gives `None`).
    pub stderr_sigma_a: f64,
    /// Standard error of `sigma_s` (mm^-1), as `stderr_sigma_a`.
    pub stderr_sigma_s: f64,
    /// Correlation of the two estimates; NaN where undefined (a coefficient at its lower limit, or
    /// `J^T J` singular): `null` in the JSON ([`ChannelFit::correlation()`] gives `None`).
    pub correlation: f64,
    /// Whether `sigma_a`, `sigma_s` ended at the lower limit of their range ([`SIGMA_RANGE`]).
    pub at_lower_limit: [bool; 2],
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
    /// What a fit with the path model adds: its start, records, paths and the shares of the standard
    /// errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<PathFitDetails>,
    /// A joint fit only: each observation's share of the fit, at the joint estimate (its own `E'` and
    /// residual summary); empty (and absent from the JSON) for a fit of one image.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub observations: Vec<ObservationFit>,
    /// The quadrature's worst estimated relative error over the image at the optimum, `[value,
    /// gradients]` (estimated again there, [`crate::forward::ForwardModel::error_estimate`]), under a
    /// tolerance; absent for a fixed rule, mc, qmc and the path model. For a joint fit the worst over
    /// all its images.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimated_error: Option<[f64; 2]>,
}

/// The fit report: its top level has `model`, `method` and `channels`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitReport {
    /// The model.
    pub model: FitModel,
    /// The solver.
    pub method: Method,
    /// The integrator of the forward model and its samples per pixel.
    pub integrator: String,
    /// Samples per pixel (of the fixed rule; the largest of the error control's under a tolerance).
    pub samples: usize,
    /// The quadrature's relative tolerance per pixel (value; the gradients `gradient_factor` times it),
    /// `None` for a fixed rule, mc, qmc and the path model.
    pub tolerance: Option<f64>,
    /// Whether the residuals were weighted by `1 / stderr^2`.
    pub weighted: bool,
    /// One object per fitted channel.
    pub channels: Vec<ChannelFit>,
    /// A joint fit only: the observations, in order (name and scene radius); empty (absent from the
    /// JSON) for a fit of one image.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub observations: Vec<ObservationInfo>,
    /// Total wall time (s).
    pub wall_seconds: f64,
}

/// One observation of a joint fit, as the report lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObservationInfo {
    /// The observation's name (its file, or the manifest's `name`).
    pub name: String,
    /// The radius of its sphere (mm).
    pub radius: f64,
    /// Its fitted pixels.
    pub pixels: usize,
    /// Whether its residuals were weighted by `1 / stderr^2`.
    pub weighted: bool,
}

/// One solve of one phase.
pub(crate) struct Solve {
    pub(crate) p: [f64; 2],
    pub(crate) iterations: usize,
    pub(crate) residual_evaluations: usize,
    pub(crate) jacobian_evaluations: usize,
    pub(crate) termination: String,
    pub(crate) converged: bool,
    /// The solve stopped because its trial points left the region where the model is trusted.
    pub(crate) left_trust: bool,
    /// Levenberg-Marquardt's damping at the end (`None` for the other solvers).
    pub(crate) damping: Option<f64>,
}

/// How a solve starts: in the first phase of a fit, or in a later one, which continues the minimisation
/// on a re-centred model from the estimate of the phase before.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Start {
    /// The first phase (Nelder-Mead starts with a larger simplex there).
    pub(crate) first: bool,
    /// Levenberg-Marquardt's damping at the end of the phase before, where it starts again (at most
    /// the cold start's): the phases minimise nearly the same cost from nearly its minimum, where the
    /// cold start's damping would cut each Gauss-Newton step to about 1e-3 of its length and cost two
    /// or three evaluations per phase (measured: 5 and 3 evaluations in the second and third phases of
    /// the R = 1 mm dipole fit of `cargo bench --bench fit`).
    pub(crate) damping: Option<f64>,
}

/// The limits of `ln sigma`.
pub(crate) fn ln_bounds() -> (f64, f64) {
    (SIGMA_RANGE.0.ln(), SIGMA_RANGE.1.ln())
}

/// A box in parameter space: `(lower, upper)` for `(ln sigma_a, ln sigma_s)`.
pub type Bounds = ([f64; 2], [f64; 2]);

/// The box in which a solve around the model's reference may move: the model's trust box, within the
/// physical range.
pub(crate) fn trust_bounds<M: ImageModel>(model: &M) -> Bounds {
    let (lo, hi) = ln_bounds();
    let reference = model.reference();
    let centre = [reference.sigma_a.ln(), reference.sigma_s.ln()];
    let half = model.trust_box();
    (
        [(centre[0] - half[0]).max(lo), (centre[1] - half[1]).max(lo)],
        [(centre[0] + half[0]).min(hi), (centre[1] + half[1]).min(hi)],
    )
}

/// Whether `p` lies on a face of `bounds` that is not a face of the physical range (a solve that ends
/// there wants to go further than the model is trusted).
pub(crate) fn on_trust_face(p: [f64; 2], bounds: &Bounds) -> bool {
    let (lo, hi) = ln_bounds();
    (0..2).any(|i| {
        (p[i] <= bounds.0[i] + 1e-12 && bounds.0[i] > lo)
            || (p[i] >= bounds.1[i] - 1e-12 && bounds.1[i] < hi)
    })
}

/// Run one solver from `p0` on a fixed problem, within `bounds`; `scale` normalises the cost for the
/// argmin solvers, and `start` says which phase this is ([`Start`]). Levenberg-Marquardt also rejects
/// trial points where the model is not trusted ([`ImageModel::trusts`]).
pub(crate) fn solve<P: LeastSquares>(
    problem: &P,
    method: Method,
    p0: [f64; 2],
    scale: f64,
    start: Start,
    bounds: Bounds,
    max_iterations: usize,
) -> Result<Solve, String> {
    match method {
        Method::Lm => {
            let cold = LmSettings::default().initial_damping;
            let settings = LmSettings {
                max_iterations,
                x_tol: problem.step_tolerance(),
                initial_damping: start.damping.map_or(cold, |d| d.min(cold)),
                ..LmSettings::default()
            };
            let out = levenberg_marquardt_model(&p0, &bounds.0, &bounds.1, &settings, |p| {
                let p = [p[0], p[1]];
                let o = problem.objective_at(p);
                if !problem.trusts_at(p) || !o.is_finite() {
                    return None;
                }
                Some(LmPoint {
                    cost: o.cost,
                    gradient: DVector::from_column_slice(&o.gradient),
                    normal: DMatrix::from_fn(2, 2, |i, k| o.normal[(i, k)]),
                })
            })
            .ok_or("the residuals at the starting point are not finite")?;
            Ok(Solve {
                p: [out.params[0], out.params[1]],
                iterations: out.iterations,
                residual_evaluations: out.evaluations,
                jacobian_evaluations: out.evaluations,
                termination: format!("{:?}", out.termination),
                converged: out.termination.converged(),
                left_trust: out.termination == LmTermination::Infeasible,
                damping: Some(out.damping),
            })
        }
        Method::Lbfgs => solvers::lbfgs(problem, p0, scale, bounds, max_iterations),
        Method::NelderMead => {
            let size = if start.first { 0.5 } else { 0.05 };
            solvers::nelder_mead(problem, p0, scale, size, bounds, max_iterations)
        }
    }
}

/// The counts of a sequence of solves.
#[derive(Debug, Clone, Default)]
pub(crate) struct Counts {
    pub(crate) iterations: usize,
    pub(crate) residual_evaluations: usize,
    pub(crate) jacobian_evaluations: usize,
    pub(crate) phases: usize,
}

impl Counts {
    fn add(&mut self, s: &Solve) {
        self.phases += 1;
        self.iterations += s.iterations;
        self.residual_evaluations += s.residual_evaluations;
        self.jacobian_evaluations += s.jacobian_evaluations;
    }

    /// Add the counts of an earlier sequence of solves.
    fn include(&mut self, earlier: &Counts) {
        self.phases += earlier.phases;
        self.iterations += earlier.iterations;
        self.residual_evaluations += earlier.residual_evaluations;
        self.jacobian_evaluations += earlier.jacobian_evaluations;
    }
}

/// How the re-centring phases of a fit ended.
struct Phases {
    p: [f64; 2],
    counts: Counts,
    last: Solve,
    settled: bool,
    last_move: f64,
}

/// The problem of one channel with the BSSRDF `model`, its image integral built around `init`.
fn bssrdf_problem(
    scene: &Scene,
    model: ModelKind,
    observation: &Observation,
    channel: &ObservedChannel,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<FitProblem, FitError> {
    let reference = Material::new(init[0], init[1], scene.g, scene.eta).map_err(FitError::Init)?;
    let image = BssrdfImage::new(scene, model, options.integrator, &reference)?;
    Ok(FitProblem::with_model(
        AnyModel::Bssrdf(image),
        observation.pixels.clone(),
        &channel.values,
        observation_weights(observation, options),
    ))
}

/// `sqrt(w_k)` of the fitted pixels: from the standard errors if the fit is weighted, else 1.
pub(crate) fn observation_weights(observation: &Observation, options: &FitOptions) -> Vec<f64> {
    if options.weighted {
        observation.sqrt_weights()
    } else {
        vec![1.0; observation.pixels.len()]
    }
}

/// A problem whose BSSRDF image integrals can be rebuilt around a new reference material: one image
/// ([`FitProblem`]) or several ([`JointProblem`], every member moved to the same reference).
pub(crate) trait Recentre: LeastSquares {
    /// The material at `p = (ln sigma_a, ln sigma_s)`.
    fn material_of(&self, p: [f64; 2]) -> Material;
    /// Rebuild the sample sets around `reference`.
    fn recentre(&mut self, reference: &Material) -> Result<(), FitError>;
    /// The quadrature's worst estimated relative error `[value, gradients]` at `p` over every image of
    /// the problem ([`crate::forward::ForwardModel::error_estimate`]); `None` for mc and qmc.
    fn error_at(&self, p: [f64; 2]) -> Option<[f64; 2]>;
}

impl Recentre for FitProblem {
    fn material_of(&self, p: [f64; 2]) -> Material {
        self.material_at(p)
    }

    fn recentre(&mut self, reference: &Material) -> Result<(), FitError> {
        match self.model_mut() {
            AnyModel::Bssrdf(image) => Ok(image.recentre(reference)?),
            AnyModel::Path(_) => unreachable!("the phases of a BSSRDF fit"),
        }
    }

    fn error_at(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let AnyModel::Bssrdf(image) = self.model() else {
            return None;
        };
        let e = image.error_estimate(&self.material_at(p))?;
        Some([e.worst_value(), e.worst_gradient()])
    }
}

impl Recentre for JointProblem {
    fn material_of(&self, p: [f64; 2]) -> Material {
        self.material_at(p)
    }

    fn recentre(&mut self, reference: &Material) -> Result<(), FitError> {
        self.members_mut()
            .iter_mut()
            .try_for_each(|m| m.recentre(reference))
    }

    /// The worst over the members' images (`None` if any member has no estimate).
    fn error_at(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        self.members().iter().try_fold([0.0f64; 2], |worst, m| {
            let e = m.error_at(p)?;
            Some([worst[0].max(e[0]), worst[1].max(e[1])])
        })
    }
}

/// Whether the re-centrings have settled after one that moved the estimate by `moved` (in `ln sigma`),
/// the one before by `previous` (infinite after the first re-centring).
///
/// Settled when the move is below 1e-9, or when the re-centrings contract (each move at most a tenth of
/// the one before, the rate `c = moved / previous`) and the distance to their fixed point that the rate
/// predicts, `moved c / (1 - c)`, is below 1e-8, a hundredth of the accuracy of a self-fit. Measured on
/// the fit benchmark (2026-12-17): the moves fall by about 1e-3 per re-centring (5e-1, 2e-3, 2e-6 at
/// R = 1 mm), so the second rule saves the last re-centring, whose solve did not move the estimate at all
/// (0.2 of 1.4 s at R = 1 mm).
fn settles(moved: f64, previous: f64) -> bool {
    let c = moved / previous;
    moved < 1e-9 || (previous.is_finite() && c <= 0.1 && moved * c / (1.0 - c) < 1e-8)
}

/// The re-centring phases of a BSSRDF fit from `p` (log space): solve within the trust box of the
/// current sample set; when the solve ends on a face of the box, or (after the first phase) the
/// re-centred sample set still moves the estimate, rebuild the sample set at the estimate and go on.
fn bssrdf_phases<P: Recentre>(
    problem: &mut P,
    options: &FitOptions,
    mut p: [f64; 2],
    diverged: &impl Fn(String) -> FitError,
) -> Result<Phases, FitError> {
    // The cost at the start normalises the argmin solvers' cost (their tolerances are absolute);
    // Levenberg-Marquardt's tests are relative, and it does not evaluate it. Its evaluation counts.
    let normalised = options.method != Method::Lm;
    let scale = if normalised {
        problem.cost_at(p).max(f64::MIN_POSITIVE)
    } else {
        1.0
    };
    let hi = ln_bounds().1;
    let mut counts = Counts {
        residual_evaluations: usize::from(normalised),
        ..Counts::default()
    };
    let mut last: Option<Solve> = None;
    let (mut still_moving, mut settled, mut last_move) = (false, false, 0.0);
    // The move of the phase before the last (for the contraction of the re-centrings).
    let mut previous_move = f64::INFINITY;
    let mut damping = None;
    for phase in 0..options.max_phases.max(1) {
        if phase > 0 {
            let m = problem.material_of(p);
            Material::new(m.sigma_a, m.sigma_s, m.g, m.eta).map_err(|e| diverged(e.to_string()))?;
            problem.recentre(&m)?;
        }
        // 1. Solve within the trust box around the reference (and the physical range).
        let reference = problem.reference_at();
        let bounds = problem.trust_bounds();
        let s = solve(
            &*problem,
            options.method,
            p,
            scale,
            Start {
                first: phase == 0,
                damping,
            },
            bounds,
            options.max_iterations,
        )
        .map_err(diverged)?;
        counts.add(&s);
        p = s.p;
        damping = s.damping;
        // 2. Done when the estimate is inside the box and (after the first phase) the re-centred sample
        //    set no longer moves it; otherwise re-centre on the estimate.
        let on_face = on_trust_face(p, &bounds);
        let moved = (p[0] - reference[0]).abs().max((p[1] - reference[1]).abs());
        last = Some(s);
        still_moving = on_face || moved > 1e-6;
        last_move = moved;
        if !on_face && phase > 0 && settles(moved, previous_move) {
            settled = true;
            break;
        }
        if phase > 0 {
            previous_move = moved;
        }
        if p[1] >= hi - 1e-12 || p[0] >= hi - 1e-12 {
            break;
        }
    }
    check_range(p, diverged)?;
    if !settled && still_moving {
        return Err(diverged(format!(
            "after {} re-centrings the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 was still moving (by {last_move:.1e} in ln sigma in the last one)",
            counts.phases,
            p[0].exp(),
            p[1].exp()
        )));
    }
    Ok(Phases {
        p,
        counts,
        last: last.expect("at least one phase"),
        settled,
        last_move,
    })
}

/// An estimate that is not finite or reached the upper limit is a divergence.
pub(crate) fn check_range(
    p: [f64; 2],
    diverged: &impl Fn(String) -> FitError,
) -> Result<(), FitError> {
    let hi = ln_bounds().1;
    if p.iter().any(|x| !x.is_finite()) || p[0] >= hi - 1e-12 || p[1] >= hi - 1e-12 {
        return Err(diverged(format!(
            "the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 left the range [{:e}, {:e}]",
            p[0].exp(),
            p[1].exp(),
            SIGMA_RANGE.0,
            SIGMA_RANGE.1
        )));
    }
    Ok(())
}

/// The report of one channel from the statistics at its optimum, before its termination, convergence
/// and time are filled in.
pub(crate) fn channel_fit(
    name: &str,
    p: [f64; 2],
    stats: &statistics::Statistics,
    counts: &Counts,
    init: [f64; 2],
) -> ChannelFit {
    let sigma = [p[0].exp(), p[1].exp()];
    ChannelFit {
        name: name.to_string(),
        sigma_a: sigma[0],
        sigma_s: sigma[1],
        stderr_sigma_a: sigma[0] * stats.se_log[0],
        stderr_sigma_s: sigma[1] * stats.se_log[1],
        correlation: stats.correlation,
        at_lower_limit: stats.at_lower,
        cost: stats.cost,
        residual_variance: stats.residual_variance,
        e_prime: stats.e_prime,
        pixels: stats.pixels,
        iterations: counts.iterations,
        residual_evaluations: counts.residual_evaluations,
        jacobian_evaluations: counts.jacobian_evaluations,
        phases: counts.phases,
        wall_seconds: 0.0,
        termination: String::new(),
        converged: false,
        init,
        path: None,
        observations: Vec::new(),
        estimated_error: None,
    }
}

/// The re-centring phases of a BSSRDF fit from `init` (mm^-1), then the error control at the optimum:
/// the phases that ended there and the quadrature's worst estimated error there (`None` without a
/// tolerance), for one image ([`FitProblem`]) or several ([`JointProblem`]).
fn controlled_phases<P: Recentre>(
    problem: &mut P,
    options: &FitOptions,
    init: [f64; 2],
    diverged: &impl Fn(String) -> FitError,
) -> Result<(Phases, Option<[f64; 2]>), FitError> {
    let phases = bssrdf_phases(problem, options, [init[0].ln(), init[1].ln()], diverged)?;
    error_controlled(problem, options, phases, diverged)
}

/// The error control at the optimum of `phases`, under a tolerance (with a fixed rule the user chose
/// the rule, and the estimate would cost the rules of N/2 and N/4 points with gradients, 25-35% of an
/// lm fit: `predict --error-map` gives it): the error is estimated again at the optimum, the worst over
/// the problem's images; if it misses the tolerance (the last sample set was chosen at another
/// reference), the sample sets are re-centred on the optimum, where the rules are chosen for it, the
/// phases run again from there, and the error is estimated at their optimum. Returns the phases that
/// ended at the optimum (their counts include the first phases') and the estimate there.
fn error_controlled<P: Recentre>(
    problem: &mut P,
    options: &FitOptions,
    phases: Phases,
    diverged: &impl Fn(String) -> FitError,
) -> Result<(Phases, Option<[f64; 2]>), FitError> {
    let Some(tolerance) = options.integrator.adaptive_tolerance() else {
        return Ok((phases, None));
    };
    let estimate = problem.error_at(phases.p);
    let misses = |e: [f64; 2]| e[0].max(e[1] / options.integrator.gradient_factor) > tolerance;
    if !estimate.is_some_and(misses) {
        return Ok((phases, estimate));
    }
    let optimum = problem.material_of(phases.p);
    problem.recentre(&optimum)?;
    let mut again = bssrdf_phases(problem, options, phases.p, diverged)?;
    again.counts.include(&phases.counts);
    let estimate = problem.error_at(again.p);
    Ok((again, estimate))
}

/// Fit one channel with a BSSRDF model from one start: the re-centring phases and the error control at
/// the optimum, then the statistics there.
fn fit_from(
    scene: &Scene,
    model: ModelKind,
    observation: &Observation,
    channel: &ObservedChannel,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, FitProblem), FitError> {
    let start = Instant::now();
    let mut problem = bssrdf_problem(scene, model, observation, channel, options, init)?;
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.name.clone(),
        reason,
    };
    let (phases, estimate) = controlled_phases(&mut problem, options, init, &diverged)?;
    let stats = statistics::at_optimum(&problem, phases.p, ln_bounds().0);
    let mut fit = phases_fit(&channel.name, &phases, &stats, init);
    fit.estimated_error = estimate;
    fit.wall_seconds = start.elapsed().as_secs_f64();
    Ok((fit, problem))
}

/// The report of a channel from the re-centring phases that ended at its optimum and the statistics
/// there: why it stopped, and whether that is convergence (the last solve converged and the re-centred
/// sample set no longer moved the estimate, or a coefficient is at its lower limit).
fn phases_fit(
    name: &str,
    phases: &Phases,
    stats: &statistics::Statistics,
    init: [f64; 2],
) -> ChannelFit {
    let mut fit = channel_fit(name, phases.p, stats, &phases.counts, init);
    let boundary = statistics::boundary_termination(stats.at_lower);
    let termination = boundary.map_or_else(|| phases.last.termination.clone(), str::to_string);
    fit.termination = if phases.settled || boundary.is_some() {
        termination
    } else {
        format!(
            "{termination}; re-centring not settled (last move {:.1e})",
            phases.last_move
        )
    };
    fit.converged = (phases.last.converged || boundary.is_some())
        && (phases.settled || boundary.is_some() || phases.last_move < 1e-6);
    fit
}

/// Fit every channel of an observation with the forward model `model` (a [`ModelKind`] or
/// [`FitModel::Path`]); returns the report and, per channel, the problem at the optimum (for
/// predictions and further analysis).
pub fn fit(
    scene: &Scene,
    model: impl Into<FitModel>,
    observation: &Observation,
    options: &FitOptions,
) -> Result<(FitReport, Vec<FitProblem>), FitError> {
    let model = model.into();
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
            let attempt = match model.bssrdf() {
                Some(kind) => fit_from(scene, kind, observation, channel, options, init),
                None => path::fit_path_from(scene, observation, channel, options, init),
            };
            match attempt {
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
            integrator: match model {
                FitModel::Path => "path".to_string(),
                _ => options.integrator.kind.name().to_string(),
            },
            samples: match model {
                FitModel::Path => options.path.spp as usize,
                _ if options.integrator.adaptive_tolerance().is_some() => {
                    options.integrator.max_samples
                }
                _ => options.integrator.samples,
            },
            tolerance: match model {
                FitModel::Path => None,
                _ => options.integrator.adaptive_tolerance(),
            },
            weighted: options.weighted && observation.stderr.is_some(),
            channels,
            observations: Vec::new(),
            wall_seconds: start.elapsed().as_secs_f64(),
        },
        problems,
    ))
}

#[cfg(test)]
mod tests {
    use super::settles;

    #[test]
    fn re_centrings_settle_on_a_small_move_or_a_fast_contraction() {
        // A move below 1e-9 settles at once.
        assert!(settles(5e-10, f64::INFINITY));
        assert!(!settles(2e-9, f64::INFINITY));
        // R = 1 mm of the fit benchmark: 1.9e-3 then 2.0e-6, a rate of 1e-3: 2e-9 left.
        assert!(settles(2.043e-6, 1.925e-3));
        // A slow contraction (0.5) is not extrapolated, however small the move.
        assert!(!settles(2e-8, 4e-8));
        // A fast one with too much left (1e-6 predicted) goes on.
        assert!(!settles(1e-4, 1e-2));
        // A move that grew is never settled by the rate.
        assert!(!settles(1e-7, 1e-8));
    }
}
