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

use super::observation::{Observation, ObservedChannel};
use super::options::{FitError, ObservationError, Weighting};
use super::photometry::{Photometry, Profiled, profiled, profiled_cost, profiled_objective};
use super::problem::{Bounds, FitProblem, LeastSquares, Objective, Response};
use crate::image_model::ImageModel;
use crate::material::Material;
use crate::scalar::Single;
use crate::scene::Scene;
use nalgebra::Matrix2;

/// The least-squares problem of one channel over several images of one material: the members'
/// residuals stacked (see the module documentation).
#[derive(Debug, Clone)]
pub struct JointProblem<M: ImageModel> {
    members: Vec<FitProblem<M>>,
    names: Vec<String>,
    /// The camera's response of every member: known, or profiled out (`super::photometry`).
    photometry: Photometry,
}

impl<M: ImageModel> JointProblem<M> {
    /// The joint problem of `members`, named `names` in messages and reports (one name per member).
    /// Every member must describe the same material: the same `eta` and `g` in its scene.
    pub fn new(members: Vec<FitProblem<M>>, names: Vec<String>) -> Result<Self, FitError> {
        if members.is_empty() {
            return Err(FitError::Observation(ObservationError::Other(
                "a joint fit needs at least one observation".to_string(),
            )));
        }
        if names.len() != members.len() {
            return Err(FitError::Observation(ObservationError::Other(format!(
                "{} names for {} observations",
                names.len(),
                members.len()
            ))));
        }
        let first = members[0].model().scene();
        for (m, name) in members.iter().zip(&names).skip(1) {
            let s = m.model().scene();
            if s.eta != first.eta || s.g != first.g {
                return Err(FitError::Observation(ObservationError::Other(format!(
                    "observation `{name}`: its scene has eta = {}, g = {} but observation `{}`'s has eta = {}, g = {}; a joint fit measures one material",
                    s.eta, s.g, names[0], first.eta, first.g
                ))));
            }
        }
        let photometry = Photometry::identity(members.len());
        Ok(Self {
            members,
            names,
            photometry,
        })
    }

    /// The problem with the camera's response `photometry` (one entry per member): the known responses
    /// are the members' own, the free ones profiled out of every evaluation.
    pub fn with_photometry(mut self, photometry: Photometry) -> Self {
        let neutral = photometry.neutral();
        for (i, m) in self.members.iter_mut().enumerate() {
            m.set_response(photometry.response(i, &neutral));
        }
        self.photometry = photometry;
        self
    }

    /// The camera's response of every member.
    pub fn photometry(&self) -> &Photometry {
        &self.photometry
    }

    /// Whether the response has free parameters (profiled out).
    fn profiles(&self) -> bool {
        self.photometry.count() > 0
    }

    /// The profiled evaluation at `p` (`None` without free responses, or where they cannot be solved).
    pub(crate) fn profiled_at(&self, p: [f64; 2]) -> Option<Profiled> {
        if self.profiles() {
            profiled(&self.members, &self.photometry, p)
        } else {
            None
        }
    }

    /// Every member's response at `p`: the known ones, or the free ones at their optimum for `p`.
    pub fn responses_at(&self, p: [f64; 2]) -> Vec<Response> {
        match self.profiled_at(p) {
            Some(x) => x.responses,
            None => self.members.iter().map(FitProblem::response).collect(),
        }
    }

    /// Set every member's response to its value at `p` (the end of a fit: predictions, shares and
    /// statistics of each member are then those of the estimate).
    pub fn settle_responses(&mut self, p: [f64; 2]) {
        let responses = self.responses_at(p);
        for (m, r) in self.members.iter_mut().zip(responses) {
            m.set_response(r);
        }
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
        if self.profiles() {
            let o = profiled_objective(&self.members, &self.photometry, p);
            return (o.residuals, o.jacobian);
        }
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
        if self.profiles() {
            return profiled_cost(&self.members, &self.photometry, p);
        }
        self.members.iter().map(|m| m.cost(p)).sum()
    }

    /// The objective at `p`: costs, gradients and normal matrices summed, residuals and Jacobians
    /// stacked. The normal matrix of the expected model (Monte Carlo members) sums each member's
    /// expected matrix, or its plain one for a deterministic member.
    pub fn objective(&self, p: [f64; 2]) -> Objective {
        if self.profiles() {
            return profiled_objective(&self.members, &self.photometry, p);
        }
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

    fn linear_parameters(&self) -> usize {
        self.photometry.count()
    }
}

/// One observation of a joint fit: its name (for messages and the report), its scene and its image.
/// A fit of one image is the joint fit of one.
#[derive(Debug, Clone)]
pub struct JointObservation {
    /// The name: the observation's file, or the manifest's `name`.
    pub name: String,
    /// The scene of the observation (its sphere, camera and light; the material's `eta` and `g` must be
    /// the same in every observation).
    pub scene: Scene,
    /// The observed image.
    pub observation: Observation,
    /// Its exposure relative to the others' (a manifest's `exposure`: bracketed shots), if known: a
    /// free exposure is then one for every observation, times this ratio.
    pub exposure: Option<f64>,
}

/// The channels of a joint fit: the one shared channel when every observation has one of the same
/// name (`R,G,B` for grey images), otherwise `R`, `G` and `B`, which every observation must have (a
/// grey observation's `R,G,B` gives all three).
pub(super) fn joint_channels(observations: &[JointObservation]) -> Result<Vec<String>, FitError> {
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
            return Err(FitError::Observation(ObservationError::Other(format!(
                "observation `{}` has the channels {} but observation `{}` has {}: a joint fit needs the same channels (one radiance channel, or R, G and B) in every observation",
                o.name,
                names(&o.observation).join(" "),
                other.name,
                names(&other.observation).join(" "),
            ))));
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
pub(super) fn check_material(observations: &[JointObservation]) -> Result<(), FitError> {
    let first = &observations[0];
    for o in &observations[1..] {
        if o.scene.eta != first.scene.eta || o.scene.g != first.scene.g {
            return Err(FitError::Observation(ObservationError::Other(format!(
                "observation `{}`: its scene has eta = {}, g = {} but observation `{}`'s has eta = {}, g = {}; a joint fit measures one material",
                o.name, o.scene.eta, o.scene.g, first.name, first.scene.eta, first.scene.g
            ))));
        }
    }
    Ok(())
}

impl JointObservation {
    /// The observation `observation` of `scene`, named `name`.
    pub fn new(name: impl Into<String>, scene: Scene, observation: Observation) -> Self {
        Self {
            name: name.into(),
            scene,
            observation,
            exposure: None,
        }
    }

    /// The problem of fitting channel `channel` (which the observation has: [`joint_channels`]) with
    /// the forward model `model`: the residuals weighted by `weighting` (none where `None`) where the
    /// observation has standard errors, and those standard errors kept for the covariance.
    pub(super) fn problem<M: ImageModel>(
        &self,
        channel: &str,
        model: M,
        weighting: Option<Weighting>,
    ) -> Result<FitProblem<M>, FitError> {
        let o = &self.observation;
        let Some(values) = channel_of(o, channel).map(|c| &c.values) else {
            return Err(FitError::Observation(ObservationError::Other(format!(
                "observation `{}` has no channel {channel}",
                self.name
            ))));
        };
        let weights = match weighting {
            Some(w) => o.sqrt_weights(w),
            None => vec![1.0; o.pixels.len()],
        };
        let problem = FitProblem::new(model, o.pixels.clone(), values, weights);
        Ok(match &o.stderr {
            Some(se) => problem.with_stderr(se),
            None => problem,
        })
    }
}
