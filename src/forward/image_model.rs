//! The one interface between a forward model and what uses it (the fits, the sensitivity analysis):
//! the predicted value of every pixel of the image as a function of the material, over any scalar, with
//! its Jacobian, and the reference material around which the model is built and trusted.
//!
//! | implementation | what it predicts | trusted |
//! |---|---|---|
//! | [`BssrdfImage`] | the image integral of an analytic BSSRDF (directional or classic dipole) over a sample set built for a reference material | within a factor `e^1.5` of the reference in each coefficient |
//! | `path_model::PathModel` | the renderer's own paths, recorded at a reference material and reweighted to any other | where the effective sample size of the reweighted paths stays high |
//!
//! Every model is a deterministic function of the coefficients between two re-centrings (the sample
//! set or the recorded paths are fixed), so a solver sees a smooth objective with an exact Jacobian.

use super::{ForwardError, ForwardModel, IntegratorConfig};
use crate::material::Material;
use crate::models::{ClassicDipole, DirectionalDipole, ModelKind};
use crate::scalar::{Grad2, Single, grad2_parts};
use crate::scene::Scene;

/// The Monte Carlo noise of one pixel of a forward model's estimate: its variance, and its covariance
/// with the estimates of `dL/dsigma_a` and `dL/dsigma_s` made from the same samples.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PixelNoise {
    /// The variance of the value's estimate.
    pub variance: f64,
    /// The covariances of the value's estimate with the derivatives' estimates.
    pub covariance: [f64; 2],
    /// The covariances of the derivatives' estimates: `(a, a)`, `(a, s)`, `(s, s)`.
    pub jacobian_covariance: [f64; 3],
}

/// The value of every pixel, its derivatives with respect to `(sigma_a, sigma_s)`, and, for a Monte
/// Carlo model, every pixel's noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The values (row-major; background 0).
    pub values: Vec<f64>,
    /// `(dL/dsigma_a, dL/dsigma_s)` of every pixel.
    pub jacobian: Vec<[f64; 2]>,
    /// The noise of every pixel's estimate (`None` for a deterministic model).
    pub noise: Option<Vec<PixelNoise>>,
}

/// A forward model of the image of one scene.
pub trait ImageModel: Send + Sync {
    /// The scene whose image is predicted.
    fn scene(&self) -> &Scene;

    /// The model's name (`directional`, `dipole`, `path`), as on the command line.
    fn name(&self) -> &'static str;

    /// The value of every image pixel (row-major; background pixels 0) for `material`, over any scalar:
    /// `f64` for values, a dual number for derivatives with respect to whatever the caller seeded.
    fn evaluate<T: Single>(&self, material: &Material<T>) -> Vec<T>;

    /// The value of every pixel and its derivatives with respect to `(sigma_a, sigma_s)`. The default is
    /// one evaluation over a 2-gradient dual number; a model with a faster exact form overrides it.
    fn value_and_jacobian(&self, material: &Material) -> (Vec<f64>, Vec<[f64; 2]>) {
        let values: Vec<Grad2> = self.evaluate(&crate::derivatives::seed_sigma(material));
        (
            values.iter().map(|v| v.re).collect(),
            values.iter().map(grad2_parts).collect(),
        )
    }

    /// The values, the Jacobian and, for a Monte Carlo model, the noise of every pixel (the default:
    /// [`ImageModel::value_and_jacobian`], no noise).
    fn evaluation(&self, material: &Material) -> Evaluation {
        let (values, jacobian) = self.value_and_jacobian(material);
        Evaluation {
            values,
            jacobian,
            noise: None,
        }
    }

    /// The values and, for a Monte Carlo model, the variance of every pixel's estimate (the default:
    /// [`ImageModel::evaluate`] in f64, no variance).
    fn values_and_variance(&self, material: &Material) -> (Vec<f64>, Option<Vec<f64>>) {
        (self.evaluate(material), None)
    }

    /// The relative step in `ln sigma` below which a solver may stop: the default 1e-10 is near the
    /// precision of a deterministic model; a Monte Carlo model, whose own noise is many orders larger,
    /// stops earlier.
    fn step_tolerance(&self) -> f64 {
        1e-10
    }

    /// The material the model is built around (its sample set, or its recorded paths).
    fn reference(&self) -> &Material;

    /// How far from the reference the model may be trusted, as the half-widths of a box in
    /// `(ln sigma_a, ln sigma_s)` around the reference. A model whose trust is not a box also answers
    /// [`ImageModel::trusts`].
    fn trust_box(&self) -> [f64; 2];

    /// Whether the model may be trusted at `material` (inside [`ImageModel::trust_box`], and any finer
    /// criterion of the model).
    fn trusts(&self, material: &Material) -> bool {
        let reference = self.reference();
        let half = self.trust_box();
        (material.sigma_a.ln() - reference.sigma_a.ln()).abs() <= half[0]
            && (material.sigma_s.ln() - reference.sigma_s.ln()).abs() <= half[1]
    }
}

/// The image of an analytic BSSRDF model: the image integral ([`ForwardModel`]) of the directional or
/// the classic dipole over a sample set built for a reference material.
#[derive(Debug, Clone)]
pub struct BssrdfImage {
    forward: ForwardModel,
    kind: ModelKind,
    reference: Material,
}

/// The half-width of the trust box of a BSSRDF image, in `ln sigma`: within a factor `e^1.5 = 4.5` of the
/// reference material the sample set stays accurate (docs/fitting.md).
pub const BSSRDF_TRUST: f64 = 1.5;

impl BssrdfImage {
    /// The image of `kind` for `scene`, with the sample set of `config` built for `reference`.
    pub fn new(
        scene: &Scene,
        kind: ModelKind,
        config: IntegratorConfig,
        reference: &Material,
    ) -> Result<Self, ForwardError> {
        Ok(Self::from_forward(
            ForwardModel::build_for(
                scene,
                config,
                reference,
                crate::progress::Progress::hidden(),
                &[kind],
            )?,
            kind,
            reference,
        ))
    }

    /// The image of `kind` over an existing forward model built for `reference`.
    pub fn from_forward(forward: ForwardModel, kind: ModelKind, reference: &Material) -> Self {
        Self {
            forward,
            kind,
            reference: *reference,
        }
    }

    /// The image integral and its sample set.
    pub fn forward(&self) -> &ForwardModel {
        &self.forward
    }

    /// The BSSRDF model.
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The quadrature's estimate of its relative error per pixel at `material`
    /// ([`ForwardModel::error_estimate`]; `None` for mc and qmc).
    pub fn error_estimate(&self, material: &Material) -> Option<super::ErrorEstimate> {
        match self.kind {
            ModelKind::Directional => self.forward.error_estimate(&DirectionalDipole, material),
            ModelKind::Dipole => self.forward.error_estimate(&ClassicDipole, material),
        }
    }

    /// Rebuild the sample set around a new reference material (same scene and integrator settings;
    /// the quadrature keeps what does not depend on the material, [`ForwardModel::recentred`]).
    pub fn recentre(&mut self, reference: &Material) -> Result<(), ForwardError> {
        self.forward.recentre(reference)?;
        self.reference = *reference;
        Ok(())
    }
}

impl ImageModel for BssrdfImage {
    fn scene(&self) -> &Scene {
        self.forward.scene()
    }

    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn evaluate<T: Single>(&self, material: &Material<T>) -> Vec<T> {
        let c = material.coefficients();
        match self.kind {
            ModelKind::Directional => self.forward.evaluate(&DirectionalDipole, &c),
            ModelKind::Dipole => self.forward.evaluate(&ClassicDipole, &c),
        }
    }

    fn reference(&self) -> &Material {
        &self.reference
    }

    fn trust_box(&self) -> [f64; 2] {
        [BSSRDF_TRUST; 2]
    }
}
