//! Joint fits: one `(sigma_a, sigma_s)` fitted to several images of the same material at once (spheres
//! of different radii, other views, other light directions), each image with its own scene and forward
//! model.
//!
//! The residuals of the members are stacked, each weighted as in its own fit (`1 / stderr` where the
//! observation has standard errors), so that the cost, its gradient and its Gauss-Newton matrix are the
//! sums of the members' (Eq. 6 summed over the images):
//!
//! ```text
//! cost(p) = sum over images i of sum over fitted pixels k of image i of  w_ik (L_pred,ik(p) - L_obs,ik)^2
//! ```
//!
//! [`JointProblem`] implements the solvers' interface ([`LeastSquares`]), so every solver runs on it as
//! on one image; the re-centring of the sample sets moves every member's reference to the joint estimate.

use super::problem::{FitProblem, LeastSquares, Objective};
use super::statistics::{Statistics, covariance_at, e_prime_of};
use super::{
    AnyModel, Bounds, ChannelFit, FitError, FitModel, FitOptions, FitReport, Observation,
    ObservationInfo, ObservedChannel, controlled_phases, ln_bounds, observation_weights,
    phases_fit,
};
use crate::forward::{BssrdfImage, ImageModel};
use crate::material::Material;
use crate::models::ModelKind;
use crate::scalar::Single;
use crate::scene::Scene;
use nalgebra::Matrix2;
use std::time::Instant;

/// The least-squares problem of one channel over several images of one material: the members'
/// residuals stacked (see the module documentation).
#[derive(Debug, Clone)]
pub struct JointProblem<M: ImageModel = super::AnyModel> {
    members: Vec<FitProblem<M>>,
    names: Vec<String>,
}

impl<M: ImageModel> JointProblem<M> {
    /// The joint problem of `members`, named `names` in messages and reports (one name per member).
    /// Every member must describe the same material: the same `eta` and `g` in its scene.
    pub fn new(members: Vec<FitProblem<M>>, names: Vec<String>) -> Result<Self, FitError> {
        if members.is_empty() {
            return Err(FitError::Observation(
                "a joint fit needs at least one observation".to_string(),
            ));
        }
        if names.len() != members.len() {
            return Err(FitError::Setting(format!(
                "{} names for {} observations",
                names.len(),
                members.len()
            )));
        }
        let first = members[0].model().scene();
        for (m, name) in members.iter().zip(&names).skip(1) {
            let s = m.model().scene();
            if s.eta != first.eta || s.g != first.g {
                return Err(FitError::Observation(format!(
                    "observation `{name}`: its scene has eta = {}, g = {} but observation `{}`'s has eta = {}, g = {}; a joint fit measures one material",
                    s.eta, s.g, names[0], first.eta, first.g
                )));
            }
        }
        Ok(Self { members, names })
    }

    /// The members, in order.
    pub fn members(&self) -> &[FitProblem<M>] {
        &self.members
    }

    /// The members, to re-centre their forward models.
    pub fn members_mut(&mut self) -> &mut [FitProblem<M>] {
        &mut self.members
    }

    /// The members' names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The number of residuals (over all members).
    pub fn len(&self) -> usize {
        self.members.iter().map(FitProblem::len).sum()
    }

    /// Whether there are no residuals.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The material with the coefficients `(sigma_a, sigma_s)` (the members share `eta` and `g`).
    pub fn material<T: Single>(&self, sigma_a: T, sigma_s: T) -> Material<T> {
        self.members[0].material(sigma_a, sigma_s)
    }

    /// The material at `p = (ln sigma_a, ln sigma_s)`.
    pub fn material_at(&self, p: [f64; 2]) -> Material {
        self.members[0].material_at(p)
    }

    /// The stacked residuals for any material over any scalar (members in order).
    pub fn residuals_of<T: Single>(&self, material: &Material<T>) -> Vec<T> {
        self.members
            .iter()
            .flat_map(|m| m.residuals_of(material))
            .collect()
    }

    /// The stacked residuals at `p` and their Jacobian with respect to `p`, each member's from its own
    /// forward model.
    pub fn residuals_and_jacobian(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>) {
        let mut r = Vec::with_capacity(self.len());
        let mut j = Vec::with_capacity(self.len());
        for m in &self.members {
            let (rm, jm) = m.residuals_and_jacobian(p);
            r.extend(rm);
            j.extend(jm);
        }
        (r, j)
    }

    /// The cost at `p`: the sum of the members' costs.
    pub fn cost(&self, p: [f64; 2]) -> f64 {
        self.members.iter().map(|m| m.cost(p)).sum()
    }

    /// The objective at `p`: costs, gradients and normal matrices summed, residuals and Jacobians
    /// stacked. The normal matrix of the expected model (Monte Carlo members) sums each member's
    /// expected matrix, or its plain one for a deterministic member.
    pub fn objective(&self, p: [f64; 2]) -> Objective {
        let mut o = Objective {
            cost: 0.0,
            gradient: [0.0; 2],
            normal: Matrix2::zeros(),
            expected_normal: None,
            residuals: Vec::with_capacity(self.len()),
            jacobian: Vec::with_capacity(self.len()),
        };
        let mut expected = Matrix2::zeros();
        for m in &self.members {
            let om = m.objective(p);
            o.cost += om.cost;
            o.gradient[0] += om.gradient[0];
            o.gradient[1] += om.gradient[1];
            o.normal += om.normal;
            if om.expected_normal.is_some() {
                o.expected_normal = Some(Matrix2::zeros());
            }
            expected += om.expected_normal.unwrap_or(om.normal);
            o.residuals.extend(om.residuals);
            o.jacobian.extend(om.jacobian);
        }
        if o.expected_normal.is_some() {
            o.expected_normal = Some(expected);
        }
        o
    }
}

impl<M: ImageModel> LeastSquares for JointProblem<M> {
    fn residual_count(&self) -> usize {
        self.len()
    }

    fn objective_at(&self, p: [f64; 2]) -> Objective {
        self.objective(p)
    }

    fn cost_at(&self, p: [f64; 2]) -> f64 {
        self.cost(p)
    }

    fn residuals_and_jacobian_at(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>) {
        self.residuals_and_jacobian(p)
    }

    /// Trusted where every member's model is.
    fn trusts_at(&self, p: [f64; 2]) -> bool {
        self.members.iter().all(|m| m.trusts_at(p))
    }

    /// The smallest of the members' tolerances.
    fn step_tolerance(&self) -> f64 {
        self.members
            .iter()
            .map(LeastSquares::step_tolerance)
            .fold(f64::INFINITY, f64::min)
    }

    /// The intersection of the members' boxes.
    fn trust_bounds(&self) -> Bounds {
        let mut b = self.members[0].trust_bounds();
        for m in &self.members[1..] {
            let bm = m.trust_bounds();
            for i in 0..2 {
                b.0[i] = b.0[i].max(bm.0[i]);
                b.1[i] = b.1[i].min(bm.1[i]);
            }
        }
        b
    }

    /// The first member's (the re-centring keeps them equal).
    fn reference_at(&self) -> [f64; 2] {
        self.members[0].reference_at()
    }
}

/// One observation of a joint fit: its name (for messages and the report), its scene and its image.
#[derive(Debug, Clone)]
pub struct JointObservation {
    /// The name: the observation's file, or the manifest's `name`.
    pub name: String,
    /// The scene of the observation (its sphere, camera and light; the material's `eta` and `g` must be
    /// the same in every observation).
    pub scene: Scene,
    /// The observed image.
    pub observation: Observation,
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
}

/// The share of `member` (named `name`) at `p`.
pub(super) fn observation_fit<M: ImageModel>(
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
    }
}

/// The channels of a joint fit: the one shared channel when every observation has one of the same
/// name (`R,G,B` for grey images), otherwise `R`, `G` and `B`, which every observation must have (a
/// grey observation's `R,G,B` gives all three).
fn joint_channels(observations: &[JointObservation]) -> Result<Vec<String>, FitError> {
    let names =
        |o: &Observation| -> Vec<String> { o.channels.iter().map(|c| c.name.clone()).collect() };
    let first = &observations[0];
    if observations.iter().all(|o| {
        o.observation.channels.len() == 1 && names(&o.observation) == names(&first.observation)
    }) {
        return Ok(names(&first.observation));
    }
    let rgb = ["R", "G", "B"];
    for o in observations {
        if let Some(missing) = rgb.iter().find(|n| channel_of(&o.observation, n).is_none()) {
            let other = observations
                .iter()
                .find(|x| channel_of(&x.observation, missing).is_some())
                .unwrap_or(first);
            return Err(FitError::Observation(format!(
                "observation `{}` has the channels {} but observation `{}` has {}: a joint fit needs the same channels (one radiance channel, or R, G and B) in every observation",
                o.name,
                names(&o.observation).join(" "),
                other.name,
                names(&other.observation).join(" "),
            )));
        }
    }
    Ok(rgb.iter().map(|n| n.to_string()).collect())
}

/// The channel `name` of an observation (`R`, `G` and `B` are all in a merged `R,G,B`).
pub(super) fn channel_of<'a>(o: &'a Observation, name: &str) -> Option<&'a ObservedChannel> {
    o.channels
        .iter()
        .find(|c| c.name == name || (c.name == "R,G,B" && matches!(name, "R" | "G" | "B")))
}

/// Check that the observations describe one material (the same `eta` and `g` in every scene).
fn check_material(observations: &[JointObservation]) -> Result<(), FitError> {
    let first = &observations[0];
    for o in &observations[1..] {
        if o.scene.eta != first.scene.eta || o.scene.g != first.scene.g {
            return Err(FitError::Observation(format!(
                "observation `{}`: its scene has eta = {}, g = {} but observation `{}`'s has eta = {}, g = {}; a joint fit measures one material",
                o.name, o.scene.eta, o.scene.g, first.name, first.scene.eta, first.scene.g
            )));
        }
    }
    Ok(())
}

/// The joint problem of channel `channel` with the BSSRDF `kind`: every member's image integral built
/// around `init` (mm^-1).
fn joint_problem(
    observations: &[JointObservation],
    kind: ModelKind,
    channel: &str,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<JointProblem, FitError> {
    let scene = &observations[0].scene;
    let reference = Material::new(init[0], init[1], scene.g, scene.eta).map_err(FitError::Init)?;
    let mut members = Vec::with_capacity(observations.len());
    for o in observations {
        let values =
            channel_of(&o.observation, channel).expect("joint_channels checked every channel");
        let image = BssrdfImage::new(&o.scene, kind, options.integrator, &reference)?;
        members.push(FitProblem::with_model(
            AnyModel::Bssrdf(image),
            o.observation.pixels.clone(),
            &values.values,
            observation_weights(&o.observation, options),
        ));
    }
    let names = observations.iter().map(|o| o.name.clone()).collect();
    JointProblem::new(members, names)
}

/// The joint statistics at `p`: the covariance of the stacked residuals, and E' over all pixels (each
/// image's residuals relative to its own brightest pixel, as in Eq. 7); and each observation's share.
fn joint_statistics<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
) -> (Statistics, Vec<ObservationFit>) {
    let mut stats = covariance_at(problem, p, ln_bounds().0);
    let shares: Vec<ObservationFit> = problem
        .members()
        .iter()
        .zip(problem.names())
        .map(|(m, name)| observation_fit(m, name, p))
        .collect();
    stats.e_prime = shares
        .iter()
        .map(|s| s.e_prime * s.pixels as f64)
        .sum::<f64>()
        / stats.pixels as f64;
    (stats, shares)
}

/// The joint fit of channel `channel` with the BSSRDF `kind` from one start: the re-centring phases on
/// the joint problem and the error control at the optimum (the worst over every image), then the
/// statistics of the stacked residuals there.
pub(super) fn joint_fit_from(
    observations: &[JointObservation],
    kind: ModelKind,
    channel: &str,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, JointProblem), FitError> {
    let start = Instant::now();
    let mut problem = joint_problem(observations, kind, channel, options, init)?;
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.to_string(),
        reason,
    };
    let (phases, estimate) = controlled_phases(&mut problem, options, init, &diverged)?;
    let (stats, shares) = joint_statistics(&problem, phases.p);
    let mut fit = phases_fit(channel, &phases, &stats, init);
    fit.observations = shares;
    fit.estimated_error = estimate;
    fit.wall_seconds = start.elapsed().as_secs_f64();
    Ok((fit, problem))
}

/// Fit one `(sigma_a, sigma_s)` per channel to several observations of one material at once, with the
/// forward model `model`: a BSSRDF model, or the path model with one record per observation
/// (src/fit/path/joint.rs); docs/fitting.md, "Joint fits". Returns the report (with each observation's
/// share in every channel) and, per channel, the joint problem at the optimum.
pub fn fit_joint(
    observations: &[JointObservation],
    model: impl Into<FitModel>,
    options: &FitOptions,
) -> Result<(FitReport, Vec<JointProblem>), FitError> {
    let model = model.into();
    let start = Instant::now();
    let Some(first) = observations.first() else {
        return Err(FitError::Observation(
            "a joint fit needs at least one observation".to_string(),
        ));
    };
    // 1. Every input before any work: one material, the same channels, valid starts.
    check_material(observations)?;
    let channels = joint_channels(observations)?;
    for s in std::iter::once(&options.init).chain(&options.extra_starts) {
        Material::new(s[0], s[1], first.scene.g, first.scene.eta).map_err(FitError::Init)?;
    }
    // 2. Every channel from every start, the lowest cost kept.
    let mut fits = Vec::new();
    let mut problems = Vec::new();
    for channel in &channels {
        let mut best: Option<(ChannelFit, JointProblem)> = None;
        let mut first_error = None;
        for &init in std::iter::once(&options.init).chain(&options.extra_starts) {
            let attempt = match model.bssrdf() {
                Some(kind) => joint_fit_from(observations, kind, channel, options, init),
                None => {
                    super::path::joint::fit_path_joint_from(observations, channel, options, init)
                }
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
        fits.push(fit);
        problems.push(problem);
    }
    let weighted = |o: &JointObservation| options.weighted && o.observation.stderr.is_some();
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
            weighted: observations.iter().any(weighted),
            channels: fits,
            observations: observations
                .iter()
                .map(|o| ObservationInfo {
                    name: o.name.clone(),
                    radius: o.scene.sphere.radius,
                    pixels: o.observation.pixels.len(),
                    weighted: weighted(o),
                })
                .collect(),
            wall_seconds: start.elapsed().as_secs_f64(),
        },
        problems,
    ))
}
