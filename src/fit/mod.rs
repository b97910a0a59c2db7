//! Fitting `(sigma_a, sigma_s)` to observed images: the least-squares problem of the paper's Eq. 6
//! with the exact Jacobian of the forward model, three solvers, and one driver for every model, one
//! image or several.
//!
//! The problem ([`FitProblem`], one image; [`JointProblem`], several images of one material, residuals
//! stacked) is separate from the solvers, as in argmin: it gives the residuals
//! `r_k = sqrt(w_k) (L_pred,k - L_obs,k)` over the fitted pixels and their Jacobian with respect to the
//! parameters `p = (ln sigma_a, ln sigma_s)` (log space: the coefficients stay positive and the steps
//! are scale-free), and it is public so that a caller can use its own solver or loss. The Jacobian
//! always comes from the forward model's exact derivatives, never from finite differences.
//!
//! | method | solver | uses |
//! |---|---|---|
//! | `lm` | Levenberg-Marquardt (src/fit/lm.rs) | residuals and Jacobian |
//! | `lbfgs` | argmin's L-BFGS with More-Thuente line search | cost and exact gradient `2 J^T r` |
//! | `nelder-mead` | argmin's Nelder-Mead, the paper's method | cost only |
//!
//! **One driver** (`driver.rs`): for every channel and start, phases of solve and rebuild over a typed
//! joint problem, until the model's own rule (`Rebuild`) says the estimate has settled; a fit of one
//! image is the joint fit of one. The rules: the dipoles re-centre their sample sets on the estimate
//! (`Recentring`, with the error control at the optimum), the path model records its paths again
//! there (`Recording`). The statistics at the optimum include a Monte Carlo model's own noise.
//!
//! | file | what |
//! |---|---|
//! | `options.rs` | the settings ([`FitOptions`], [`PathFitOptions`]) and the errors |
//! | `observation.rs` | the observed image: channels, fitted pixels, weights |
//! | `problem.rs`, `joint.rs` | the problem of one image and of several |
//! | `lm.rs`, `solvers.rs`, `solve.rs` | Levenberg-Marquardt, argmin's solvers, one solve |
//! | `statistics.rs` | standard errors (with a Monte Carlo model's noise), shares, `E'` |
//! | `interval.rs` | every estimate's interval: quadratic, profile likelihood, or a one-sided bound |
//! | `rebuild.rs`, `recentre.rs`, `record.rs` | the models' rules |
//! | `driver.rs` | the one driver |
//! | `report.rs`, `describe.rs` | the report, terminations as types, estimates in words |

pub mod describe;
mod driver;
pub mod interval;
mod joint;
mod lm;
mod noise;
mod observation;
mod options;
mod photometry;
mod problem;
mod rebuild;
mod recentre;
mod record;
mod report;
mod solve;
mod solvers;
mod statistics;

pub use driver::Fitted;
pub use joint::{JointObservation, JointProblem};
pub use lm::{
    LmOutcome, LmPoint, LmSettings, LmTermination, levenberg_marquardt, levenberg_marquardt_model,
};
pub use observation::{LeftOut, Mask, Observation, ObservedChannel, POOL_RADIUS, Selection};
pub use options::{
    CORNERS, DEFAULT_INIT, Exposure, FitError, FitOptions, Method, NoiseModel, ObservationError,
    Offset, PathError, PathFitOptions, PathStart, SIGMA_RANGE, Weighting,
};
pub use photometry::Photometry;
pub use problem::{Bounds, FitProblem, LeastSquares, Objective, Response};
pub use record::{
    FIRST_RECORD_FRACTION, MIN_BATCH_SAMPLES, RECORD_SHARE, SETTLED_ESS, SETTLED_STEP,
    START_SAMPLES,
};
pub use report::{
    ArgminStop, ChannelFit, Cut, End, FitReport, ObservationFit, ObservationInfo, PathFitDetails,
    Records, SolverStop, Termination, TimeLimit,
};

use crate::forward::BssrdfImage;
use crate::image::Image;
use crate::image_model::{ImageModel, ModelKind};
use crate::models::BssrdfKind;
use crate::path_model::PathModel;
use crate::scene::Scene;
use recentre::Recentring;
use record::Recording;

/// The images predicted at a fit's estimates, made when asked for: per observation, per channel.
pub struct Predictions(Box<dyn Predict>);

impl std::fmt::Debug for Predictions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Predictions")
    }
}

/// What [`Predictions`] holds: the problems at the estimates.
trait Predict: Send + Sync {
    fn images(&self, observation: usize) -> Vec<Image>;
    fn observations(&self) -> usize;
}

impl<M: ImageModel + 'static> Predict for Fitted<M> {
    fn images(&self, observation: usize) -> Vec<Image> {
        self.problems
            .iter()
            .zip(&self.report.channels)
            .map(|(p, c)| p.members()[observation].prediction([c.sigma_a, c.sigma_s]))
            .collect()
    }

    fn observations(&self) -> usize {
        self.problems.first().map_or(0, |p| p.members().len())
    }
}

impl Predictions {
    /// The predicted image of every channel of observation `observation` (in the fit's order) at its
    /// estimate.
    pub fn of(&self, observation: usize) -> Vec<Image> {
        self.0.images(observation)
    }

    /// Every observation's predicted images, in order.
    pub fn all(&self) -> Vec<Vec<Image>> {
        (0..self.0.observations())
            .map(|k| self.0.images(k))
            .collect()
    }
}

impl<M: ImageModel + 'static> Fitted<M> {
    /// The report and the predictions.
    pub fn into_parts(self) -> (FitReport, Predictions) {
        (self.report.clone(), Predictions(Box::new(self)))
    }
}

/// Fit one `(sigma_a, sigma_s)` per channel to the image integral of the BSSRDF `kind` of several
/// observations of one material (or one), re-centring the sample sets on the estimate: the report
/// and, per channel, the joint problem at the optimum.
pub fn fit_bssrdf(
    observations: &[JointObservation],
    kind: BssrdfKind,
    options: &FitOptions,
) -> Result<Fitted<BssrdfImage>, FitError> {
    driver::fit_all(|| Recentring::new(kind), observations, options)
}

/// Fit one `(sigma_a, sigma_s)` per channel with the path model to several observations of one
/// material (or one), one record per observation, recorded again at the estimate until settled.
pub fn fit_path(
    observations: &[JointObservation],
    options: &FitOptions,
) -> Result<Fitted<PathModel>, FitError> {
    driver::fit_all(|| Recording::new(options), observations, options)
}

/// Fit one `(sigma_a, sigma_s)` per channel to several observations of one material at once, with
/// the forward model `model`: a BSSRDF model, or the path model with one record per observation;
/// docs/fitting.md, "Joint fits". Returns the report (with each observation's share in every channel)
/// and the predicted images.
pub fn fit_joint(
    observations: &[JointObservation],
    model: impl Into<ModelKind>,
    options: &FitOptions,
) -> Result<(FitReport, Predictions), FitError> {
    Ok(match model.into().bssrdf() {
        Some(kind) => fit_bssrdf(observations, kind, options)?.into_parts(),
        None => fit_path(observations, options)?.into_parts(),
    })
}

/// Fit every channel of one observation of `scene` with the forward model `model` (a [`BssrdfKind`]
/// or [`ModelKind::Path`]): the joint fit of one image. Returns the report and the predicted images.
pub fn fit(
    scene: &Scene,
    model: impl Into<ModelKind>,
    observation: &Observation,
    options: &FitOptions,
) -> Result<(FitReport, Predictions), FitError> {
    let one = JointObservation::new("observation", scene.clone(), observation.clone());
    fit_joint(&[one], model, options)
}
