//! What differs between the forward models in a fit: how a model is built for each observation, where
//! the fit starts, and when and how the models are rebuilt around a new estimate, with the model's own
//! rule for when the fit has settled.
//!
//! | rule | model | a rebuild | settled when |
//! |---|---|---|---|
//! | [`Recentring`](super::recentre::Recentring) | [`BssrdfImage`](crate::forward::BssrdfImage) | the sample sets re-centred on the estimate | a re-centring no longer moves the estimate (relative 1e-9, or 1e-8 predicted from the rate at which the moves shrink) |
//! | [`Recording`](super::record::Recording) | [`PathModel`](crate::path_model::PathModel) | the paths recorded again at the estimate, with 4 times the samples once settled | a record of the full count is as good at the estimate as at its reference |
//!
//! The one fit driver (`super::driver`) runs phases of solve and rebuild over a typed joint problem
//! ([`JointProblem`]); a fit of one image is the joint fit of one.

use super::joint::{JointObservation, JointProblem};
use super::options::{FitError, FitOptions};
use super::problem::Bounds;
use super::report::{ChannelFit, End, Solve};
use super::statistics::Optimum;
use crate::image_model::{ImageModel, ModelKind};
use crate::material::Material;

/// What the driver knows after the solve of a phase.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Phase<'a> {
    /// The phase, from 0 (the first after a rebuild at the start, or at the optimum).
    pub(crate) index: usize,
    /// Its solve.
    pub(crate) solve: &'a Solve,
    /// The reference of the models it solved on, `(ln sigma_a, ln sigma_s)`.
    pub(crate) reference: [f64; 2],
    /// The box it was confined to.
    pub(crate) bounds: Bounds,
}

/// What a rule says after a phase.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Next {
    /// The phases have settled: the estimate is the fit's.
    Settled,
    /// Rebuild the models around the estimate and solve again.
    Rebuild,
    /// Stop with this end (a limit: the estimate so far is reported, not converged unless the end
    /// says so).
    Stop(End),
    /// The fit diverged, for this reason.
    Diverged(String),
}

/// What a rule says at the optimum of the phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AtOptimum {
    /// The fit is done.
    Done,
    /// The models were rebuilt at the optimum: run the phases again from it.
    Again,
}

/// A forward model's rule in a fit (module documentation). A rule holds the state of one fit of one
/// channel from one start: the driver makes a new one for each.
pub(crate) trait Rebuild {
    /// The forward model.
    type Model: ImageModel + Clone;

    /// Whether Levenberg-Marquardt's damping carries from one phase to the next (it starts at the
    /// damping the phase before ended with, at most the cold start's).
    const CARRY_DAMPING: bool;

    /// The model's name.
    fn kind(&self) -> ModelKind;

    /// The report's `integrator`, `samples` and `tolerance` for `options`.
    fn describe(&self, options: &FitOptions) -> (String, usize, Option<f64>);

    /// Check the model's settings, before any work.
    fn check(&self, options: &FitOptions) -> Result<(), FitError>;

    /// When every solve must end (a fit with a time limit); `None` by default.
    fn deadline(&self, _options: &FitOptions) -> Option<std::time::Instant> {
        None
    }

    /// Where the fit of channel `channel` from `init` (mm^-1) starts its phases (mm^-1).
    fn start(
        &mut self,
        observations: &[JointObservation],
        channel: &str,
        options: &FitOptions,
        init: [f64; 2],
    ) -> Result<[f64; 2], FitError>;

    /// The models of every observation, built around `reference`.
    fn build(
        &mut self,
        observations: &[JointObservation],
        reference: &Material,
        options: &FitOptions,
    ) -> Result<Vec<Self::Model>, FitError>;

    /// After the solve of `phase`, whose estimate is `p`: settled, rebuild, stop or diverged.
    fn next(
        &mut self,
        problem: &JointProblem<Self::Model>,
        phase: Phase,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Result<Next, FitError>;

    /// Rebuild every model of `problem` around `reference` (the estimate).
    fn rebuild(
        &mut self,
        problem: &mut JointProblem<Self::Model>,
        reference: &Material,
        options: &FitOptions,
    ) -> Result<(), FitError>;

    /// At the optimum `p` of the phases: done, or (after rebuilding the models there) again.
    fn at_optimum(
        &mut self,
        problem: &mut JointProblem<Self::Model>,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Result<AtOptimum, FitError>;

    /// The model's part of the report of the fit that ended at `p` with `optimum` (its statistics).
    fn report(
        &self,
        problem: &JointProblem<Self::Model>,
        p: [f64; 2],
        optimum: &Optimum,
        fit: &mut ChannelFit,
    );
}
