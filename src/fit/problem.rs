//! The least-squares problem of one channel of one image, over any forward model ([`ImageModel`]), and
//! the solvers' view of a problem ([`LeastSquares`]): the objective in `p = (ln sigma_a, ln sigma_s)`
//! and the box in which the model is trusted.

use super::options::SIGMA_RANGE;
use crate::image::Image;
use crate::image_model::{Evaluation, ImageModel};
use crate::material::Material;
use crate::scalar::Single;
use nalgebra::Matrix2;
use std::sync::{Arc, Mutex};

/// A box in parameter space: `(lower, upper)` for `(ln sigma_a, ln sigma_s)`.
pub type Bounds = ([f64; 2], [f64; 2]);

/// The limits of `ln sigma` ([`SIGMA_RANGE`]).
pub(crate) fn ln_bounds() -> (f64, f64) {
    (SIGMA_RANGE.0.ln(), SIGMA_RANGE.1.ln())
}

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

/// The objective of a fit at one point, with its Gauss-Newton model.
///
/// For a deterministic forward model it is the weighted squared error `sum r^2`, with half gradient
/// `J^T r` and normal matrix `J^T J`. For a Monte Carlo model (the path model), whose value `L` and
/// Jacobian in a pixel come from the same samples, the squared error would be biased: its expectation is
/// `(E L - y)^2 + var L`, and the estimates of `L` and of its derivatives are correlated, which pulls the
/// minimum by an amount proportional to the variance (measured: 16% in sigma_s with 64 samples per
/// pixel, 0.5% with 1024). So the cost is `sum w ((L - y)^2 - var L)`, with `var L` and the covariances
/// `cov(L, dL/dsigma)` from the batches: an unbiased estimate of the expected squared error at every
/// point, whose minimum is unbiased to second order in the noise. Its normal matrix is likewise that of
/// the expected model, `J^T J - cov(J)`, which keeps Gauss-Newton's fast convergence.
#[derive(Debug, Clone, PartialEq)]
pub struct Objective {
    /// The cost.
    pub cost: f64,
    /// Half its gradient with respect to `(ln sigma_a, ln sigma_s)`.
    pub gradient: [f64; 2],
    /// The normal matrix in log space: `J^T J`, less the Jacobian's own noise `cov(J)` for a Monte Carlo
    /// model where that stays positive definite.
    pub normal: Matrix2<f64>,
    /// For a Monte Carlo model, `J^T J - cov(J)`, the normal matrix of the expected model (it need not be
    /// positive definite: where it is not, the noise hides the curvature of the cost); `None` otherwise.
    pub expected_normal: Option<Matrix2<f64>>,
    /// The weighted residuals `sqrt(w) (L - y)`.
    pub residuals: Vec<f64>,
    /// Their Jacobian with respect to `(ln sigma_a, ln sigma_s)`.
    pub jacobian: Vec<[f64; 2]>,
}

impl Objective {
    /// Whether every number of the objective is finite.
    pub fn is_finite(&self) -> bool {
        self.cost.is_finite()
            && self.gradient.iter().all(|g| g.is_finite())
            && self.normal.iter().all(|x| x.is_finite())
    }
}

/// The least-squares problem of one channel: residuals `sqrt(w_k) (L_pred,k(p) - L_obs,k)` over the
/// fitted pixels, as functions of `p = (ln sigma_a, ln sigma_s)` (or of any material a caller builds),
/// with the forward model `M`.
#[derive(Debug, Clone)]
pub struct FitProblem<M: ImageModel> {
    model: M,
    eta: f64,
    g: f64,
    /// Row-major indices of the fitted pixels.
    pixels: Vec<usize>,
    /// The observed values of the fitted pixels.
    observed: Vec<f64>,
    /// `sqrt(w_k)` of the fitted pixels.
    sqrt_weights: Vec<f64>,
    /// The standard errors of the observed values of the fitted pixels, where the observation has them:
    /// the observation's share of the estimate's covariance for a Monte Carlo model.
    observed_stderr: Option<Vec<f64>>,
    /// The camera's response: the image is `exposure L + offset` of the model's `L`.
    response: Response,
    /// The last evaluation of [`FitProblem::objective`].
    last: LastEvaluation,
}

/// The last evaluation with derivatives, and its material. A solver's last trial point is, as a rule,
/// its estimate, and the statistics there need the same values and Jacobian again (a residual and a
/// Jacobian pass, 4% of a Levenberg-Marquardt fit at R = 1 mm): they take them from here. Emptied when
/// the forward model is borrowed mutably ([`FitProblem::model_mut`], a re-centring).
#[derive(Debug, Default)]
struct LastEvaluation(Mutex<Option<(Material, Arc<Evaluation>)>>);

impl LastEvaluation {
    /// The evaluation at exactly `material`, if it is the last one.
    fn at(&self, material: &Material) -> Option<Arc<Evaluation>> {
        let last = self.0.lock().unwrap_or_else(|e| e.into_inner());
        last.as_ref()
            .filter(|(m, _)| m == material)
            .map(|(_, e)| Arc::clone(e))
    }

    fn keep(&self, material: &Material, evaluation: &Arc<Evaluation>) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) =
            Some((*material, Arc::clone(evaluation)));
    }

    fn clear(&mut self) {
        *self.0.get_mut().unwrap_or_else(|e| e.into_inner()) = None;
    }
}

impl Clone for LastEvaluation {
    fn clone(&self) -> Self {
        Self(Mutex::new(
            self.0.lock().unwrap_or_else(|e| e.into_inner()).clone(),
        ))
    }
}

impl<M: ImageModel> FitProblem<M> {
    /// The problem of fitting the forward model `model` to the observed `values` (row-major, every
    /// pixel) at `pixels`, with `sqrt_weights` per fitted pixel.
    pub fn new(model: M, pixels: Vec<usize>, values: &[f64], sqrt_weights: Vec<f64>) -> Self {
        let observed = pixels.iter().map(|&k| values[k]).collect();
        let (eta, g) = (model.scene().eta, model.scene().g);
        Self {
            model,
            eta,
            g,
            pixels,
            observed,
            sqrt_weights,
            observed_stderr: None,
            response: Response::IDENTITY,
            last: LastEvaluation::default(),
        }
    }

    /// The problem with the standard errors `stderr` of the observation (row-major, every pixel).
    pub fn with_stderr(mut self, stderr: &[f64]) -> Self {
        self.observed_stderr = Some(self.pixels.iter().map(|&k| stderr[k]).collect());
        self
    }

    /// The standard errors of the observed values of the fitted pixels, where the observation has them.
    pub fn observed_stderr(&self) -> Option<&[f64]> {
        self.observed_stderr.as_deref()
    }

    /// The camera's response of the image: `exposure L + offset`.
    pub fn response(&self) -> Response {
        self.response
    }

    /// Set the camera's response (a fit with a free exposure or offset sets its estimate).
    pub fn set_response(&mut self, response: Response) {
        self.response = response;
    }

    /// Set `sqrt(w_k)` of the fitted pixels (a noise model's weights, from the prediction).
    pub fn set_sqrt_weights(&mut self, sqrt_weights: Vec<f64>) {
        self.sqrt_weights = sqrt_weights;
    }

    /// The forward model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The forward model, to re-centre it (a new sample set or new recorded paths).
    pub fn model_mut(&mut self) -> &mut M {
        self.last.clear();
        &mut self.model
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

    /// `sqrt(w_k)` of the fitted pixels.
    pub fn sqrt_weights(&self) -> &[f64] {
        &self.sqrt_weights
    }

    /// The residuals for any material over any scalar: the generic core, through which a caller's own
    /// parameterisation (and its derivatives) flows.
    pub fn residuals_of<T: Single>(&self, material: &Material<T>) -> Vec<T> {
        let image = self.model.evaluate(material);
        let Response { exposure, offset } = self.response;
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&k, &obs), &w)| (image[k] * exposure + offset - obs) * w)
            .collect()
    }

    /// The material of the scene with the coefficients `(sigma_a, sigma_s)`.
    pub fn material<T: Single>(&self, sigma_a: T, sigma_s: T) -> Material<T> {
        Material {
            sigma_a,
            sigma_s,
            g: self.g,
            eta: self.eta,
        }
    }

    /// The material at `p = (ln sigma_a, ln sigma_s)`.
    pub fn material_at(&self, p: [f64; 2]) -> Material {
        self.material(p[0].exp(), p[1].exp())
    }

    /// The residuals at `p = (ln sigma_a, ln sigma_s)` (f64 only).
    pub fn residuals(&self, p: [f64; 2]) -> Vec<f64> {
        self.residuals_of(&self.material_at(p))
    }

    /// The residuals at `p = (ln sigma_a, ln sigma_s)` and their Jacobian with respect to `p` (one row
    /// of two derivatives per residual): the model's exact Jacobian with respect to `sigma`, times
    /// `d sigma / d ln sigma = sigma`.
    pub fn residuals_and_jacobian(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>) {
        let material = self.material_at(p);
        let (values, jacobian) = match self.last.at(&material) {
            Some(e) => (e.values.clone(), e.jacobian.clone()),
            None => self.model.value_and_jacobian(&material),
        };
        let sigma = [material.sigma_a, material.sigma_s];
        let Response {
            exposure: k,
            offset: b,
        } = self.response;
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&i, &obs), &w)| {
                let j = jacobian[i];
                (
                    (k * values[i] + b - obs) * w,
                    [k * j[0] * sigma[0] * w, k * j[1] * sigma[1] * w],
                )
            })
            .unzip()
    }

    /// The weighted residuals of the model values of `evaluation` for the camera's `response`.
    pub(crate) fn residuals_with(&self, evaluation: &Evaluation, response: Response) -> Vec<f64> {
        let Response {
            exposure: k,
            offset: b,
        } = response;
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&i, &obs), &w)| (k * evaluation.values[i] + b - obs) * w)
            .collect()
    }

    /// The cost at `p` ([`Objective::cost`]): `sum r^2`, less the model's own variance for a Monte Carlo
    /// model.
    pub fn cost(&self, p: [f64; 2]) -> f64 {
        let (values, variance) = self.model.values_and_variance(&self.material_at(p));
        self.cost_of(&values, variance.as_deref(), self.response)
    }

    /// The cost of the predicted `values` (every pixel) with the model's `variance`, for the camera's
    /// `response`.
    pub(crate) fn cost_of(
        &self,
        values: &[f64],
        variance: Option<&[f64]>,
        response: Response,
    ) -> f64 {
        let Response {
            exposure: k,
            offset: b,
        } = response;
        let kk = k * k;
        let mut cost = 0.0;
        for ((&i, &obs), &w) in self
            .pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
        {
            let r = (k * values[i] + b - obs) * w;
            cost += r * r - variance.map_or(0.0, |v| w * w * kk * v[i]);
        }
        cost
    }

    /// The objective at `p = (ln sigma_a, ln sigma_s)` with its Gauss-Newton model ([`Objective`]).
    pub fn objective(&self, p: [f64; 2]) -> Objective {
        let material = self.material_at(p);
        let e = self.evaluation(&material);
        let (o, noise_normal) = self.objective_parts(&e, &material, self.response);
        choose_normal(o, noise_normal, e.noise.is_some())
    }

    /// The objective of the evaluation `e` at `material` for the camera's `response`, its normal matrix
    /// the plain `J^T J` (`expected_normal` empty), and the Jacobian's own noise `cov(J)` apart.
    pub(crate) fn objective_parts(
        &self,
        e: &Evaluation,
        material: &Material,
        response: Response,
    ) -> (Objective, Matrix2<f64>) {
        let sigma = [material.sigma_a, material.sigma_s];
        let Response {
            exposure: kx,
            offset: bx,
        } = response;
        let kk = kx * kx;
        let mut o = Objective {
            cost: 0.0,
            gradient: [0.0; 2],
            normal: Matrix2::zeros(),
            expected_normal: None,
            residuals: Vec::with_capacity(self.pixels.len()),
            jacobian: Vec::with_capacity(self.pixels.len()),
        };
        // E[J^T J] = (E J)^T (E J) + cov(J): the noise's share of the normal matrix.
        let mut noise_normal = Matrix2::zeros();
        for ((&k, &obs), &w) in self
            .pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
        {
            let r = (kx * e.values[k] + bx - obs) * w;
            let j = [
                kx * e.jacobian[k][0] * sigma[0] * w,
                kx * e.jacobian[k][1] * sigma[1] * w,
            ];
            o.cost += r * r;
            for a in 0..2 {
                o.gradient[a] += j[a] * r;
                for b in 0..2 {
                    o.normal[(a, b)] += j[a] * j[b];
                }
            }
            if let Some(noise) = &e.noise {
                // E[(L - y)^2] = (E L - y)^2 + var L: subtract the estimate's own variance, and from
                // the gradient its covariance with the derivatives' estimates (log space).
                let n = noise[k];
                o.cost -= w * w * kk * n.variance;
                o.gradient[0] -= w * w * kk * n.covariance[0] * sigma[0];
                o.gradient[1] -= w * w * kk * n.covariance[1] * sigma[1];
                let [aa, as_, ss] = n.jacobian_covariance;
                noise_normal += Matrix2::new(
                    aa * sigma[0] * sigma[0],
                    as_ * sigma[0] * sigma[1],
                    as_ * sigma[0] * sigma[1],
                    ss * sigma[1] * sigma[1],
                ) * (w * w * kk);
            }
            o.residuals.push(r);
            o.jacobian.push(j);
        }
        (o, noise_normal)
    }

    /// The model's evaluation at `material` with its derivatives and noise: the last one, where it was
    /// at `material`, else a new one, kept as the last.
    pub fn evaluation(&self, material: &Material) -> Arc<Evaluation> {
        self.last.at(material).unwrap_or_else(|| {
            let e = Arc::new(self.model.evaluation(material));
            self.last.keep(material, &e);
            e
        })
    }

    /// The predicted values of every pixel at `p = (ln sigma_a, ln sigma_s)` (row-major): those of
    /// the last evaluation where it was at `p` (the values of the dual pass, equal to the f64 pass's
    /// to rounding), else an f64 evaluation.
    pub(crate) fn values_at(&self, p: [f64; 2]) -> Vec<f64> {
        let material = self.material_at(p);
        let values = match self.last.at(&material) {
            Some(e) => e.values.clone(),
            None => self.model.evaluate(&material),
        };
        self.response.apply(values)
    }

    /// The predicted image at `(sigma_a, sigma_s)`.
    pub fn prediction(&self, sigma: [f64; 2]) -> Image {
        let scene = self.model.scene();
        Image {
            width: scene.camera.width,
            height: scene.camera.height,
            values: self
                .response
                .apply(self.model.evaluate(&self.material(sigma[0], sigma[1]))),
            mask: scene.object_mask(),
        }
    }
}

/// The camera's response of an image: the observed value of a pixel whose model value is `L` is
/// `exposure L + offset` (the camera's gain times the lamp's irradiance, and the black level).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Response {
    /// The exposure `k`.
    pub exposure: f64,
    /// The offset (black level) `b`.
    pub offset: f64,
}

impl Response {
    /// `k = 1`, `b = 0`: an image in the model's own units (a calibrated camera, or a render).
    pub const IDENTITY: Response = Response {
        exposure: 1.0,
        offset: 0.0,
    };

    /// The image of the model's `values` (every pixel, background included).
    pub fn apply(self, mut values: Vec<f64>) -> Vec<f64> {
        if self != Response::IDENTITY {
            for v in &mut values {
                *v = self.exposure * *v + self.offset;
            }
        }
        values
    }
}

/// The objective `o` (its normal matrix the plain `J^T J`) of a Monte Carlo model (`noisy`) with the
/// normal matrix of the expected model, `J^T J - cov(J)`, where that stays positive definite (with few
/// samples the noise's share can exceed the signal's; the plain `J^T J` is then the safer model), and
/// that matrix as `expected_normal` in any case; a deterministic model's as it is.
pub(crate) fn choose_normal(
    mut o: Objective,
    noise_normal: Matrix2<f64>,
    noisy: bool,
) -> Objective {
    if noisy {
        let corrected = o.normal - noise_normal;
        if corrected[(0, 0)] > 0.0 && corrected.determinant() > 0.0 {
            o.normal = corrected;
        }
        o.expected_normal = Some(corrected);
    }
    o
}

/// A least-squares problem in `p = (ln sigma_a, ln sigma_s)` as the solvers see it: the objective with
/// its Gauss-Newton model, the cost alone, the residuals and their Jacobian, and the region where the
/// forward model (or models) may be trusted. [`FitProblem`] (one image) and [`JointProblem`](super::joint::JointProblem) (several
/// images of one material) implement it, and every solver (`lm`, `lbfgs`, `nelder-mead`) runs on
/// either.
pub trait LeastSquares: Sync {
    /// The number of residuals.
    fn residual_count(&self) -> usize;
    /// The objective at `p` with its Gauss-Newton model ([`Objective`]).
    fn objective_at(&self, p: [f64; 2]) -> Objective;
    /// The cost at `p` ([`Objective::cost`]).
    fn cost_at(&self, p: [f64; 2]) -> f64;
    /// The residuals at `p` and their Jacobian with respect to `p`.
    fn residuals_and_jacobian_at(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>);
    /// Whether the forward model may be trusted at `p`.
    fn trusts_at(&self, p: [f64; 2]) -> bool;
    /// The relative step in `ln sigma` below which a solver may stop ([`ImageModel::step_tolerance`]).
    fn step_tolerance(&self) -> f64;
    /// The box around the reference in which a solve may move: the model's trust box within the
    /// physical range.
    fn trust_bounds(&self) -> Bounds;
    /// The reference material of the forward model, `(ln sigma_a, ln sigma_s)`.
    fn reference_at(&self) -> [f64; 2];
    /// The number of linear parameters profiled out of every evaluation (free exposures and offsets):
    /// they take degrees of freedom from the residual variance.
    fn linear_parameters(&self) -> usize {
        0
    }
}

impl<M: ImageModel> LeastSquares for FitProblem<M> {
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

    fn trusts_at(&self, p: [f64; 2]) -> bool {
        self.model.trusts(&self.material_at(p))
    }

    fn step_tolerance(&self) -> f64 {
        self.model.step_tolerance()
    }

    fn trust_bounds(&self) -> Bounds {
        trust_bounds(&self.model)
    }

    fn reference_at(&self) -> [f64; 2] {
        let r = self.model.reference();
        [r.sigma_a.ln(), r.sigma_s.ln()]
    }
}
