//! The least-squares problem of one channel, over any forward model ([`ImageModel`]).

use crate::forward::{BssrdfImage, ForwardModel, ImageModel};
use crate::image::Image;
use crate::material::Material;
use crate::models::ModelKind;
use crate::path_model::PathModel;
use crate::scalar::Scalar;
use crate::scene::Scene;

/// The forward models a fit can use, behind one type: the image integral of a BSSRDF model, and the
/// renderer's reweighted paths.
#[derive(Debug, Clone)]
pub enum AnyModel {
    /// The directional or the classic dipole, through the image integral.
    Bssrdf(BssrdfImage),
    /// The path tracer's paths, recorded at a reference and reweighted ([`crate::path_model`]).
    Path(PathModel),
}

/// `match` over the variants of [`AnyModel`], binding the model to `$m`.
macro_rules! each_model {
    ($self:expr, $m:ident => $body:expr) => {
        match $self {
            AnyModel::Bssrdf($m) => $body,
            AnyModel::Path($m) => $body,
        }
    };
}

impl ImageModel for AnyModel {
    fn scene(&self) -> &Scene {
        each_model!(self, m => m.scene())
    }

    fn name(&self) -> &'static str {
        each_model!(self, m => m.name())
    }

    fn evaluate<T: Scalar>(&self, material: &Material<T>) -> Vec<T> {
        each_model!(self, m => m.evaluate(material))
    }

    fn value_and_jacobian(&self, material: &Material) -> (Vec<f64>, Vec<[f64; 2]>) {
        each_model!(self, m => m.value_and_jacobian(material))
    }

    fn reference(&self) -> &Material {
        each_model!(self, m => m.reference())
    }

    fn trust_box(&self) -> [f64; 2] {
        each_model!(self, m => m.trust_box())
    }

    fn trusts(&self, material: &Material) -> bool {
        each_model!(self, m => m.trusts(material))
    }
}

/// The least-squares problem of one channel: residuals `sqrt(w_k) (L_pred,k(p) - L_obs,k)` over the
/// fitted pixels, as functions of `p = (ln sigma_a, ln sigma_s)` (or of any material a caller builds),
/// with the forward model `M`.
#[derive(Debug, Clone)]
pub struct FitProblem<M: ImageModel = AnyModel> {
    model: M,
    eta: f64,
    g: f64,
    /// Row-major indices of the fitted pixels.
    pixels: Vec<usize>,
    /// The observed values of the fitted pixels.
    observed: Vec<f64>,
    /// `sqrt(w_k)` of the fitted pixels.
    sqrt_weights: Vec<f64>,
}

impl FitProblem<AnyModel> {
    /// The problem of fitting the BSSRDF `model` to the observed `values` (row-major, every pixel) at
    /// `pixels`, with `sqrt_weights` per fitted pixel, using the image integral `forward` (whose scene
    /// gives `eta` and `g`, and whose reference material its trust).
    pub fn new(
        forward: ForwardModel,
        model: ModelKind,
        pixels: Vec<usize>,
        values: &[f64],
        sqrt_weights: Vec<f64>,
    ) -> Self {
        let reference = *forward.reference();
        FitProblem::with_model(
            AnyModel::Bssrdf(BssrdfImage::from_forward(forward, model, &reference)),
            pixels,
            values,
            sqrt_weights,
        )
    }
}

impl<M: ImageModel> FitProblem<M> {
    /// The problem of fitting the forward model `model` to the observed `values` (row-major, every
    /// pixel) at `pixels`, with `sqrt_weights` per fitted pixel.
    pub fn with_model(
        model: M,
        pixels: Vec<usize>,
        values: &[f64],
        sqrt_weights: Vec<f64>,
    ) -> Self {
        let observed = pixels.iter().map(|&k| values[k]).collect();
        let (eta, g) = (model.scene().eta, model.scene().g);
        Self {
            model,
            eta,
            g,
            pixels,
            observed,
            sqrt_weights,
        }
    }

    /// The forward model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The forward model, to re-centre it (a new sample set or new recorded paths).
    pub fn model_mut(&mut self) -> &mut M {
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
    pub fn residuals_of<T: Scalar>(&self, material: &Material<T>) -> Vec<T> {
        let image = self.model.evaluate(material);
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&k, &obs), &w)| (image[k] - obs) * w)
            .collect()
    }

    /// The material of the scene with the coefficients `(sigma_a, sigma_s)`.
    pub fn material<T: Scalar>(&self, sigma_a: T, sigma_s: T) -> Material<T> {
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
        let (values, jacobian) = self.model.value_and_jacobian(&material);
        let sigma = [material.sigma_a, material.sigma_s];
        self.pixels
            .iter()
            .zip(&self.observed)
            .zip(&self.sqrt_weights)
            .map(|((&k, &obs), &w)| {
                let j = jacobian[k];
                (
                    (values[k] - obs) * w,
                    [j[0] * sigma[0] * w, j[1] * sigma[1] * w],
                )
            })
            .unzip()
    }

    /// `sum r^2` at `p`.
    pub fn cost(&self, p: [f64; 2]) -> f64 {
        self.residuals(p).iter().map(|r| r * r).sum()
    }

    /// The predicted image at `(sigma_a, sigma_s)`.
    pub fn prediction(&self, sigma: [f64; 2]) -> Image {
        let scene = self.model.scene();
        Image {
            width: scene.camera.width,
            height: scene.camera.height,
            values: self.model.evaluate(&self.material(sigma[0], sigma[1])),
            mask: scene.sphere_mask(),
        }
    }
}
