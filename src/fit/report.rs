//! What a fit reports: per channel its estimates, standard errors, counts and why it ended
//! ([`ChannelFit`], [`Termination`]), and the report of all channels ([`FitReport`]).

use super::lm::LmTermination;
use super::options::Method;
use crate::image_model::ModelKind;
use serde::ser::SerializeMap;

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
    /// The 95% interval of `sigma_a` and of `sigma_s` (mm^-1): the quadratic one from the standard
    /// error, or where the cost is not quadratic (no standard error, a wide one, a coefficient at its
    /// lower limit) a profile-likelihood interval or a one-sided bound, with the reason
    /// ([`super::interval`]).
    pub intervals: [super::interval::Interval; 2],
    /// Whether `sigma_a`, `sigma_s` ended at the lower limit of their range ([`crate::fit::SIGMA_RANGE`]).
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
    /// Why the fit ended: its last solve's own stop, and how the rebuilds of the model ended (in the
    /// JSON, `termination` in words and `end` as a tag).
    #[serde(flatten)]
    pub termination: Termination,
    /// Whether the fit converged (a boundary solution at `sigma_a -> 0` counts as converged):
    /// [`Termination::converged`].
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
    /// gradients]`, under a tolerance: the estimate where the rules' levels were chosen if that is
    /// within 2e-4 of the optimum in `ln sigma` (the usual end of a fit), else estimated again there
    /// ([`crate::forward::ImageIntegral::error_estimate`]); absent for a fixed rule, mc, qmc and the
    /// path model. For a joint fit the worst over all its images.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimated_error: Option<[f64; 2]>,
    /// The estimated exposure (image units per unit of the model's radiance) where one exposure
    /// applies to every observation (one image, or a shared one; for one with known ratios, the
    /// factor of the ratios); absent where it is known, or one per observation (then in
    /// `observations`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure: Option<f64>,
    /// Its standard error (`null` where undefined).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stderr_exposure: Option<f64>,
    /// The estimated offset (black level, image units), as `exposure`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Its standard error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stderr_offset: Option<f64>,
    /// The noise model of every observation weighted by one (those without standard errors), in
    /// order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub noise: Vec<NoiseFit>,
    /// The covariance of every estimated parameter.
    pub covariance: Covariance,
}

/// The noise model of one observation: `var = a s + b` for a predicted signal `s` above the black
/// level, estimated from the residuals or given.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NoiseFit {
    /// The observation.
    pub observation: String,
    /// `estimated` or `given`.
    pub model: &'static str,
    /// The shot noise's variance per unit of signal.
    pub a: f64,
    /// The read noise's variance.
    pub b: f64,
    /// How many times the weights were made again from the prediction at the estimate until they
    /// settled.
    pub reweightings: usize,
}

/// The covariance of the estimated parameters: `sigma_a` and `sigma_s` (mm^-1), then the estimated
/// exposures and offsets, in the units of the report (`null` where undefined).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Covariance {
    /// The parameters, in order: `sigma_a`, `sigma_s`, then `exposure` or `exposure[name]` and
    /// `offset` or `offset[name]` for every estimated one.
    pub parameters: Vec<String>,
    /// The covariance matrix, row by row.
    pub matrix: Vec<Vec<f64>>,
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
    /// Samples per pixel (of the fixed rule; the largest of the error control's under a tolerance).
    pub samples: usize,
    /// The quadrature's relative tolerance per pixel (value; the gradients `gradient_factor` times it),
    /// `None` for a fixed rule, mc, qmc and the path model.
    pub tolerance: Option<f64>,
    /// Whether the residuals were weighted by `1 / stderr^2`.
    pub weighted: bool,
    /// Where the weights of the observations with standard errors came from: `pooled` from each
    /// pixel's neighbours (itself left out), or each pixel's `observed` own.
    pub weighting: super::options::Weighting,
    /// One object per fitted channel.
    pub channels: Vec<ChannelFit>,
    /// A joint fit only: the observations, in order (name and scene radius); empty (absent from the
    /// JSON) for a fit of one image.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub observations: Vec<ObservationInfo>,
    /// Total wall time (s).
    pub wall_seconds: f64,
}

/// One observation of a fit, as the report lists it: its pixels, those left out and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObservationInfo {
    /// The observation's name (its file, or the manifest's `name`).
    pub name: String,
    /// The radius of its sphere (mm; a mesh's: the radius about its origin within which it lies).
    pub radius: f64,
    /// Its fitted pixels.
    pub pixels: usize,
    /// How many of them are background pixels (off the sphere, fitted to measure a free offset).
    pub background: usize,
    /// The pixels left out, by reason (outside the mask, saturated, not finite).
    pub left_out: super::LeftOut,
    /// Whether its residuals were weighted by `1 / stderr^2`.
    pub weighted: bool,
}

/// One observation's share of a joint fit, at the joint estimate (the report's
/// `channels[i].observations`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObservationFit {
    /// The observation's name.
    pub name: String,
    /// Its fitted pixels.
    pub pixels: usize,
    /// Its share of the cost, `sum_k w_k (L_pred,k - L_obs,k)^2` over its pixels.
    pub cost: f64,
    /// `cost / (N - 2)` over its own pixels: about 1 where its standard errors describe its residuals.
    pub residual_variance: f64,
    /// The paper's Eq. 7 over its pixels.
    pub e_prime: f64,
    /// The mean signed residual relative to its brightest pixel, `(1/N) sum_k (L_pred,k - L_obs,k) /
    /// max_k L_obs,k`: positive where the model predicts this image too bright.
    pub mean_relative_residual: f64,
    /// The largest relative residual, `max_k |L_pred,k - L_obs,k| / max_k L_obs,k`.
    pub max_relative_residual: f64,
    /// Its estimated exposure, where estimated.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure: Option<f64>,
    /// Its standard error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stderr_exposure: Option<f64>,
    /// Its estimated offset, where estimated.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Its standard error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stderr_offset: Option<f64>,
}

/// What a path fit adds to the report of a channel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PathFitDetails {
    /// Where the fit started, `(sigma_a, sigma_s)` (mm^-1).
    pub start: [f64; 2],
    /// What the start was: `directional-dipole fit` or `initial guess`.
    pub start_from: String,
    /// Samples per pixel of every record made, in order.
    pub records: Vec<u64>,
    /// Camera paths traced by all records.
    pub paths: u64,
    /// Wall time of the records (s).
    pub record_seconds: f64,
    /// Wall time of the start (the dipole fit; s).
    pub start_seconds: f64,
    /// Contributions in the last record, and the memory it takes (bytes).
    pub contributions: u64,
    /// Memory of the last record (bytes).
    pub record_bytes: usize,
    /// The share of the standard errors due to the forward model's own noise: standard errors of
    /// `sigma_a`, `sigma_s` from the last record's batches alone (mm^-1).
    pub model_stderr: [f64; 2],
    /// The share due to the observation's noise alone (mm^-1).
    pub observation_stderr: [f64; 2],
    /// Samples per pixel of every snapshot made after the records (the model's noise then is the last
    /// snapshot's).
    pub snapshots: Vec<u64>,
    /// The target: the largest share of each coefficient's variance the model's noise may have
    /// (`--model-noise-share`).
    pub model_noise_share: f64,
    /// The share of each coefficient's variance due to the model's noise, `model^2 / (model^2 +
    /// observation^2)` of the two standard errors above.
    pub variance_share: [f64; 2],
    /// Why the share may be above the target: the time limit allowed no snapshot, or a smaller one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub snapshot_note: Option<String>,
    /// The relative effective sample size at the estimate (1 at the last record's reference).
    pub relative_ess: f64,
    /// The last record's reference and the estimate, their distance in standard errors (the larger of
    /// the two coefficients).
    pub last_step_in_stderr: f64,
    /// Whether the time limit stopped the fit.
    pub time_limited: bool,
}

/// Why one solve stopped: the solver's own reason.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverStop {
    /// Levenberg-Marquardt's.
    Lm(LmTermination),
    /// argmin's (L-BFGS, Nelder-Mead).
    Argmin(ArgminStop),
    /// L-BFGS's line search gave up (argmin's `stop`) where the gradient was at rounding level, below
    /// 1e-8 of the cost scale (`gradient`, relative to it): accepted as convergence.
    RoundingGradient {
        /// argmin's reason.
        stop: ArgminStop,
        /// The gradient relative to the cost scale.
        gradient: f64,
    },
}

impl SolverStop {
    /// Whether the stop means convergence.
    pub fn converged(&self) -> bool {
        match self {
            SolverStop::Lm(t) => t.converged(),
            SolverStop::Argmin(s) => *s == ArgminStop::SolverConverged,
            SolverStop::RoundingGradient { .. } => true,
        }
    }
}

impl std::fmt::Display for SolverStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SolverStop::Lm(t) => write!(f, "{t:?}"),
            SolverStop::Argmin(s) => write!(f, "{s}"),
            SolverStop::RoundingGradient { stop, gradient } => {
                write!(f, "{stop} (gradient {gradient:.1e} of the cost scale)")
            }
        }
    }
}

/// argmin's reasons for stopping (its `TerminationStatus`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArgminStop {
    /// The solver's own convergence test.
    SolverConverged,
    /// The iteration limit.
    MaxIterations,
    /// A target cost.
    TargetCostReached,
    /// An interrupt.
    Interrupt,
    /// A timeout.
    Timeout,
    /// The solver gave up, with its reason.
    SolverExit(String),
    /// The solver had not stopped.
    NotTerminated,
}

impl std::fmt::Display for ArgminStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ArgminStop::SolverExit(reason) => write!(f, "SolverExit({reason:?})"),
            other => write!(f, "{other:?}"),
        }
    }
}

/// The largest distance in `ln sigma` between two estimates that the re-centrings alternate between
/// for the fit to count as converged: 1e-4, a hundredth of a percent, far inside the standard errors
/// of any measured image (a percent of noise on 10^4 pixels gives about 1e-3 in a coefficient). Only
/// an image with noise shows it: the quadrature's error control (at its default relative tolerance of
/// 1e-3) refines the sample set differently around two estimates 3e-6 apart, each of which moves the
/// estimate to the other (a photograph at R = 10 mm, 2026-12-23), where a noise-free self-fit's moves
/// contract.
pub(crate) const ALTERNATION: f64 = 1e-4;

/// How the phases of a fit ended: the model rebuilt around the estimate no longer moved it, or a limit.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// Settled: the re-centred sample set no longer moves the estimate (the dipoles), or a record of
    /// the full sample count represents the estimate well (the path model).
    Settled,
    /// The limit of re-centrings, the estimate still moving by `last_move` in `ln sigma`.
    NotSettled {
        /// The last re-centring's move.
        last_move: f64,
    },
    /// The re-centrings alternate between two sample sets (the quadrature's error control refines
    /// differently around two nearby estimates, each of which moves the estimate to the other): the
    /// estimate is determined to `amplitude` in `ln sigma`, the distance between the two.
    Alternating {
        /// The distance between the two estimates.
        amplitude: f64,
    },
    /// A coefficient at its lower limit (`[sigma_a, sigma_s]`).
    AtLowerLimit([bool; 2]),
    /// The path model's time limit.
    TimeLimit(TimeLimit),
    /// The path model's limit of records, not settled.
    RecordLimit,
}

/// How the time limit ended a path fit.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeLimit {
    /// It stopped the last records with fewer samples than planned.
    Cut(Vec<Cut>),
    /// It had passed when the last solve ended.
    Passed,
    /// The next records, of `spp` samples per pixel, would have ended past it.
    NextPast {
        /// Their samples per pixel.
        spp: u64,
    },
}

/// A record the time limit stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct Cut {
    /// The observation, in a joint fit.
    pub observation: Option<String>,
    /// Samples per pixel made.
    pub held: u64,
    /// Samples per pixel planned.
    pub planned: u64,
    /// Batches.
    pub batches: u64,
}

impl std::fmt::Display for Cut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(o) = &self.observation {
            write!(f, "`{o}`: ")?;
        }
        write!(
            f,
            "{} of {} spp ({} in each of {} batches)",
            self.held,
            self.planned,
            self.held / self.batches,
            self.batches
        )
    }
}

/// The records of a path fit, for its termination: samples per pixel of each (the fewest over the
/// images), the number of images, and the (smallest) relative effective sample size at the estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Records {
    /// Samples per pixel of every record, in order.
    pub spp: Vec<u64>,
    /// Samples per pixel of every snapshot after the records, in order.
    pub snapshots: Vec<u64>,
    /// Images, one record each.
    pub images: usize,
    /// The relative effective sample size at the estimate (the smallest over the images).
    pub ess: f64,
}

/// Why a fit ended: its last solve's own stop, how its phases ended, and for the path model its records.
#[derive(Debug, Clone, PartialEq)]
pub struct Termination {
    /// Why the last solve stopped.
    pub solver: SolverStop,
    /// How the phases ended.
    pub end: End,
    /// The path model's records.
    pub records: Option<Records>,
}

impl Termination {
    /// Whether this is convergence: a coefficient at its lower limit, or settled with the last solve
    /// converged, or (the dipoles) the last re-centring moved the estimate by less than 1e-6, or the
    /// re-centrings alternate between two estimates closer than `ALTERNATION`.
    pub fn converged(&self) -> bool {
        match &self.end {
            End::AtLowerLimit(_) => true,
            End::Settled => self.solver.converged(),
            End::NotSettled { last_move } => self.solver.converged() && *last_move < 1e-6,
            End::Alternating { amplitude } => self.solver.converged() && *amplitude < ALTERNATION,
            End::TimeLimit(_) | End::RecordLimit => false,
        }
    }

    /// Whether the path model's time limit ended the fit.
    pub fn time_limited(&self) -> bool {
        matches!(self.end, End::TimeLimit(_))
    }

    /// The tag of the end in the JSON.
    pub fn tag(&self) -> &'static str {
        match self.end {
            End::Settled => "settled",
            End::NotSettled { .. } => "not_settled",
            End::Alternating { .. } => "alternating",
            End::AtLowerLimit(_) => "at_lower_limit",
            End::TimeLimit(_) => "time_limit",
            End::RecordLimit => "record_limit",
        }
    }

    /// What ended the path model's records, in words.
    fn records_end(&self, several: bool) -> String {
        match &self.end {
            End::Settled => "settled".into(),
            End::TimeLimit(TimeLimit::Cut(cuts)) if several => format!(
                "time limit reached: the last records hold fewer samples than planned ({})",
                cuts.iter()
                    .map(Cut::to_string)
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
            End::TimeLimit(TimeLimit::Cut(cuts)) => format!(
                "time limit reached: the last record holds {}",
                cuts.iter()
                    .map(Cut::to_string)
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
            End::TimeLimit(TimeLimit::Passed) => "time limit reached".into(),
            End::TimeLimit(TimeLimit::NextPast { spp }) => format!(
                "time limit reached (the next record{}, of {spp} spp, would end past it)",
                if several { "s" } else { "" }
            ),
            End::RecordLimit => "record limit reached, not settled".into(),
            End::NotSettled { last_move } => format!("not settled (last move {last_move:.1e})"),
            End::Alternating { amplitude } => {
                format!("alternating between two estimates {amplitude:.1e} apart")
            }
            End::AtLowerLimit(_) => String::new(),
        }
    }
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let solver = &self.solver;
        match (&self.end, &self.records) {
            (End::AtLowerLimit(at), _) => f.write_str(match at {
                [true, true] => "sigma_a and sigma_s at their lower limit",
                [true, false] => "sigma_a at its lower limit",
                _ => "sigma_s at its lower limit",
            }),
            (End::Settled, None) => write!(f, "{solver}"),
            (End::NotSettled { last_move }, None) => write!(
                f,
                "{solver}; re-centring not settled (last move {last_move:.1e})"
            ),
            (End::Alternating { amplitude }, None) => write!(
                f,
                "{solver}; re-centrings alternating between two estimates {amplitude:.1e} apart in ln sigma"
            ),
            (_, records) => {
                let empty = Records {
                    spp: Vec::new(),
                    snapshots: Vec::new(),
                    images: 1,
                    ess: f64::NAN,
                };
                let r = records.as_ref().unwrap_or(&empty);
                let several = r.images > 1;
                let list = r
                    .spp
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ");
                let snapshots = match r.snapshots.as_slice() {
                    [] => String::new(),
                    [one] => format!(" and a snapshot of {one} spp"),
                    all => format!(
                        " and {} snapshots ({} spp)",
                        all.len(),
                        all.iter()
                            .map(u64::to_string)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                };
                write!(
                    f,
                    "{solver}; {} after {} records{} ({list} spp){snapshots}, {}relative ESS {:.3} at the estimate",
                    self.records_end(several),
                    r.spp.len(),
                    if several { " of every image" } else { "" },
                    if several { "smallest " } else { "" },
                    r.ess
                )
            }
        }
    }
}

/// In the JSON, two keys: `termination` (words) and `end` (a tag).
impl serde::Serialize for Termination {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(2))?;
        map.serialize_entry("termination", &self.to_string())?;
        map.serialize_entry("end", self.tag())?;
        map.end()
    }
}

/// One solve of one phase: where it ended, what it cost, and why it stopped.
#[derive(Debug, Clone)]
pub(crate) struct Solve {
    pub(crate) p: [f64; 2],
    pub(crate) iterations: usize,
    pub(crate) residual_evaluations: usize,
    pub(crate) jacobian_evaluations: usize,
    pub(crate) stop: SolverStop,
    /// The solve stopped because its trial points left the region where the model is trusted.
    pub(crate) left_trust: bool,
    /// Levenberg-Marquardt's damping at the end (`None` for the other solvers).
    pub(crate) damping: Option<f64>,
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
    /// Add one solve (a phase).
    pub(crate) fn add(&mut self, s: &Solve) {
        self.phases += 1;
        self.iterations += s.iterations;
        self.residual_evaluations += s.residual_evaluations;
        self.jacobian_evaluations += s.jacobian_evaluations;
    }
}
