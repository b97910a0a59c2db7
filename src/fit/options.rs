//! The settings of a fit, each checked here, and the errors of a fit.

use crate::forward::{ForwardError, IntegratorConfig};
use crate::material::{Material, MaterialError};
use crate::setting::{Front, Key, Message, SettingError};
use std::time::Duration;

/// The default initial guess `(sigma_a, sigma_s)` (mm^-1): in the middle, in log space, of the range of
/// the paper's materials (sigma_a 1e-3 to 0.1, sigma_s 0.1 to 3), from which lm converges over that
/// range (tests/fit.rs).
pub const DEFAULT_INIT: [f64; 2] = [0.01, 0.5];

/// The extra starts of a multistart fit (`--multistart`): the four corners of the paper's range
/// (sigma_a 1e-3 to 0.1, sigma_s 0.1 to 3).
pub const CORNERS: [[f64; 2]; 4] = [[0.001, 0.1], [0.001, 3.0], [0.1, 0.1], [0.1, 3.0]];

/// The lower and upper limits of both coefficients during a fit (mm^-1). Reaching the lower limit of
/// either is reported as a boundary solution (the data prefer no absorption, or no scattering: the
/// paper's own fits report 0.0000 for some radii); reaching the upper limit is a divergence.
pub const SIGMA_RANGE: (f64, f64) = (1e-9, 1e6);

/// A fit that cannot be set up or that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The observation cannot be used (missing file, wrong size, no fitted pixels, non-finite values).
    #[error("observation: {}", .0.message(Front::Cli))]
    Observation(ObservationError),
    /// The forward model cannot be built.
    #[error(transparent)]
    Forward(#[from] ForwardError),
    /// The initial guess is not a valid material.
    #[error("initial guess: {0}")]
    Init(MaterialError),
    /// A setting is out of range.
    #[error("invalid fit setting: {0}")]
    Setting(SettingError),
    /// The path model cannot be recorded (the renderer refuses the scene, or the record does not fit in
    /// memory, or the time limit left too few samples).
    #[error("path model: {}", .0.message(Front::Cli))]
    Path(PathError),
    /// The fit left the physical range or produced non-finite values.
    #[error("the fit of channel {channel} diverged: {reason}")]
    Diverged {
        /// The channel.
        channel: String,
        /// What happened.
        reason: String,
    },
}

impl Message for FitError {
    fn message(&self, front: Front) -> String {
        match self {
            FitError::Observation(e) => format!("observation: {}", e.message(front)),
            FitError::Setting(e) => format!("invalid fit setting: {}", e.message(front)),
            FitError::Path(e) => format!("path model: {}", e.message(front)),
            other => other.to_string(),
        }
    }
}

impl From<ObservationError> for FitError {
    fn from(e: ObservationError) -> Self {
        FitError::Observation(e)
    }
}

impl From<SettingError> for FitError {
    fn from(e: SettingError) -> Self {
        FitError::Setting(e)
    }
}

impl From<PathError> for FitError {
    fn from(e: PathError) -> Self {
        FitError::Path(e)
    }
}

/// An observation that cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.message(Front::Cli))]
pub enum ObservationError {
    /// Sphere pixels with a non-finite value or standard error, and no leave to leave them out.
    NonFinite {
        /// The observation (its file, or `observed`).
        what: String,
        /// How many.
        count: usize,
        /// The first one's row and column.
        first: (usize, usize),
    },
    /// A file that cannot be read as radiance, in the words of each front end (a PNG or TIFF not
    /// declared linear names the setting that reads it).
    Unreadable {
        /// The message for the command line.
        cli: String,
        /// The message for Python.
        python: String,
    },
    /// Anything else, in words (the image's size, its channels, no pixel to fit).
    Other(String),
}

impl Message for ObservationError {
    fn message(&self, front: Front) -> String {
        match self {
            ObservationError::NonFinite { what, count, first } => format!(
                "{what} has {count} sphere pixels with a non-finite value or standard error (the first at row {}, column {}); pass {} to leave them out",
                first.0,
                first.1,
                Key("ignore_nonfinite").flag(front)
            ),
            ObservationError::Unreadable { cli, python } => match front {
                Front::Cli => cli.clone(),
                Front::Python => python.clone(),
            },
            ObservationError::Other(m) => m.clone(),
        }
    }
}

/// A path model that cannot be recorded, or a record the time limit left too small.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.message(Front::Cli))]
pub enum PathError {
    /// The renderer refuses the scene, or the record does not fit in memory (in words).
    Record(String),
    /// The time limit stopped a record with fewer samples in each batch than the model's standard
    /// errors need.
    TooFewSamples {
        /// The observation, in a joint fit.
        observation: Option<String>,
        /// The time limit (s).
        limit: f64,
        /// Samples per pixel planned.
        planned: u64,
        /// Samples per pixel made.
        held: u64,
        /// Batches.
        batches: u64,
        /// Samples needed in each batch.
        needed: u64,
    },
}

impl Message for PathError {
    fn message(&self, front: Front) -> String {
        match self {
            PathError::Record(m) => m.clone(),
            PathError::TooFewSamples {
                observation,
                limit,
                planned,
                held,
                batches,
                needed,
            } => format!(
                "{}the time limit ({limit} s) stopped a record of {planned} samples per pixel after {held} ({} in each of {batches} batches): the model's standard errors need at least {needed} in each batch; raise {}, or lower {}",
                observation
                    .as_ref()
                    .map_or_else(String::new, |o| format!("observation `{o}`: ")),
                held / batches,
                Key("time_limit").name(front),
                Key("batches").name(front)
            ),
        }
    }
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
    /// Where the weights of an observation with standard errors come from (its pixels' own, or
    /// pooled from their neighbours: the default).
    pub weighting: Weighting,
    /// The settings of the path model (`ModelKind::Path` only).
    pub path: PathFitOptions,
    /// The exposure: the factor between the model's radiance and the image (fixed, by default 1, or
    /// estimated with the coefficients).
    pub exposure: Exposure,
    /// The black level added to every pixel (fixed, by default 0, or estimated).
    pub offset: Offset,
    /// The pixels' weights where the observation has no standard errors ([`NoiseModel`]).
    pub noise: NoiseModel,
}

/// The exposure of a fit: the image is `k L` of the model's radiance `L` (plus the offset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exposure {
    /// `k` known: 1 for a calibrated camera (or a render), times each observation's known ratio in a
    /// joint fit.
    Fixed(f64),
    /// `k` estimated with the coefficients, per channel: in a joint fit one per observation, or one
    /// times each observation's known ratio where the observations give ratios.
    Free,
    /// One `k` estimated for every observation of a joint fit (the same camera settings and lamp),
    /// times each observation's known ratio where it gives one.
    Shared,
}

impl Default for Exposure {
    fn default() -> Self {
        Exposure::Fixed(1.0)
    }
}

impl std::str::FromStr for Exposure {
    type Err = SettingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "free" => Ok(Exposure::Free),
            "shared" => Ok(Exposure::Shared),
            other => match other.parse::<f64>() {
                Ok(k) if k.is_finite() && k > 0.0 => Ok(Exposure::Fixed(k)),
                Ok(k) => Err(SettingError::new(
                    Key("exposure"),
                    k,
                    "must be a positive number, `free` or `shared`",
                )),
                Err(_) => Err(SettingError::new(
                    Key("exposure"),
                    other,
                    "expected a positive number, `free` or `shared`",
                )),
            },
        }
    }
}

/// The offset of a fit: a black level added to every pixel of the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Offset {
    /// Known: 0 for a render or a black-corrected photograph.
    Fixed(f64),
    /// Estimated, per channel and per observation: the background pixels (off the sphere) are fitted
    /// too, and measure it.
    Free,
    /// One estimated for every observation of a joint fit.
    Shared,
}

impl Default for Offset {
    fn default() -> Self {
        Offset::Fixed(0.0)
    }
}

impl Offset {
    /// Whether it is estimated (and the background pixels are fitted).
    pub fn is_estimated(self) -> bool {
        !matches!(self, Offset::Fixed(_))
    }
}

impl std::str::FromStr for Offset {
    type Err = SettingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "free" => Ok(Offset::Free),
            "shared" => Ok(Offset::Shared),
            other => match other.parse::<f64>() {
                Ok(b) if b.is_finite() => Ok(Offset::Fixed(b)),
                _ => Err(SettingError::new(
                    Key("offset"),
                    other,
                    "expected a finite number, `free` or `shared`",
                )),
            },
        }
    }
}

/// Where the weights of an observation with standard errors come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Weighting {
    /// `1 / var` with `var` pooled from the pixel's neighbours, itself left out (the default): the
    /// weight does not depend on the pixel's own noise draw. Weights from a pixel's own estimated
    /// standard error correlate with its value (a render's bright outlier has a large spread too) and
    /// bias the fit: measured 1% in sigma_s on renders (docs/fitting.md).
    #[default]
    Pooled,
    /// `1 / stderr^2` of the pixel itself.
    Observed,
}

impl std::str::FromStr for Weighting {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pooled" => Ok(Weighting::Pooled),
            "observed" => Ok(Weighting::Observed),
            other => Err(format!(
                "unknown weighting `{other}`: expected `pooled` or `observed`"
            )),
        }
    }
}

/// How the pixels of an observation without standard errors are weighted: by the variance of a
/// sensor's noise, shot plus read noise, `var = a s + b` with `s` the *predicted* signal above the
/// black level (weights from the observation itself are correlated with it and bias the fit).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum NoiseModel {
    /// `a` and `b` estimated from the residuals, the fit reweighted until they settle (iteratively
    /// reweighted least squares): the default.
    #[default]
    Estimated,
    /// `a` and `b` given.
    Given {
        /// The shot noise's variance per unit of signal.
        a: f64,
        /// The read noise's variance.
        b: f64,
    },
}

impl std::str::FromStr for NoiseModel {
    type Err = SettingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "estimate" || s == "estimated" {
            return Ok(NoiseModel::Estimated);
        }
        let bad = || {
            SettingError::new(
                Key("noise"),
                s,
                "expected `estimate` or `A,B` (var = A signal + B, both >= 0, B > 0)",
            )
        };
        let parts: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        match parts.as_slice() {
            [a, b] if a.is_finite() && *a >= 0.0 && b.is_finite() && *b > 0.0 => {
                Ok(NoiseModel::Given { a: *a, b: *b })
            }
            _ => Err(bad()),
        }
    }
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
            weighting: Weighting::default(),
            path: PathFitOptions::default(),
            exposure: Exposure::default(),
            offset: Offset::default(),
            noise: NoiseModel::default(),
        }
    }
}

impl FitOptions {
    /// Every start: the initial guess, then the extra starts.
    pub fn starts(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        std::iter::once(self.init).chain(self.extra_starts.iter().copied())
    }

    /// Check that every start is a valid material of the scene's `g` and `eta`.
    pub fn check_starts(&self, g: f64, eta: f64) -> Result<(), FitError> {
        for s in self.starts() {
            Material::new(s[0], s[1], g, eta).map_err(FitError::Init)?;
        }
        Ok(())
    }
}

/// How a path fit starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathStart {
    /// From the directional-dipole fit of the same image (the initial guess where it does not apply).
    Directional,
    /// From the initial guess.
    Init,
}

impl std::str::FromStr for PathStart {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "directional" => Ok(PathStart::Directional),
            "init" => Ok(PathStart::Init),
            other => Err(format!(
                "unknown start `{other}`: expected `directional` or `init`"
            )),
        }
    }
}

/// The settings of a fit with the path model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathFitOptions {
    /// Samples per pixel of the final record.
    pub spp: u64,
    /// Batches of every record (the model's standard errors come from their spread).
    pub batches: u64,
    /// The seed of the records' random streams (mixed, so that a record never repeats the streams of a
    /// `sssfit render` with the same seed).
    pub seed: u64,
    /// Stop recording and re-recording after this much time from the fit's start: a record stops at it
    /// (its batches then hold fewer samples), and a record that would end past it is not started (the
    /// fit then reports that it did not converge).
    pub time_limit: Option<Duration>,
    /// The most memory one record may take (bytes).
    pub max_bytes: usize,
    /// Where the fit starts.
    pub start: PathStart,
    /// The most records one fit makes.
    pub max_records: usize,
    /// Show the records' progress on stderr.
    pub show_progress: bool,
    /// The largest share of each coefficient's variance that the model's own noise may have: once
    /// the records of `spp` samples have settled, a snapshot with the samples that bring the share
    /// there (within the time limit, at most 64 times `spp`); 1 makes none.
    pub model_noise_share: f64,
}

impl Default for PathFitOptions {
    fn default() -> Self {
        Self {
            spp: 1024,
            batches: 16,
            seed: 1,
            time_limit: None,
            max_bytes: 2 << 30,
            start: PathStart::Directional,
            max_records: 12,
            show_progress: false,
            model_noise_share: 0.5,
        }
    }
}

impl PathFitOptions {
    /// Check every setting: at least 2 batches, the samples a positive multiple of them, at least one
    /// record, and some memory.
    pub fn validate(&self) -> Result<(), SettingError> {
        if self.batches < 2 || self.spp == 0 || !self.spp.is_multiple_of(self.batches) {
            return Err(SettingError::new(
                Key("spp"),
                self.spp,
                format!(
                    "must be a positive multiple of the batches ({}), of which there must be at least 2",
                    self.batches
                ),
            ));
        }
        if self.max_records == 0 {
            return Err(SettingError::new(
                Key("max_records"),
                0,
                "at least one record is needed",
            ));
        }
        if !(self.model_noise_share > 0.0 && self.model_noise_share <= 1.0) {
            return Err(SettingError::new(
                Key("model_noise_share"),
                self.model_noise_share,
                "must be in (0, 1]: the largest share of each coefficient's variance the model's own noise may have",
            ));
        }
        if self.max_bytes == 0 {
            return Err(SettingError::new(
                Key("max_memory"),
                0,
                "must be a positive number of GB",
            ));
        }
        Ok(())
    }
}
