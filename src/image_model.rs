//! The one interface between a model of the image and what uses it (the fits, the sensitivity
//! analysis, Python): the predicted value of every pixel of the image as a function of the material,
//! over any scalar, with its Jacobian and, for a Monte Carlo model, its own noise; and the reference
//! material around which the model is built and trusted.
//!
//! | implementation | what it predicts | trusted |
//! |---|---|---|
//! | `forward::BssrdfImage` | the image integral of an analytic BSSRDF (directional or classic dipole) over a sample set built for a reference material | within a factor `e^1.5` of the reference in each coefficient |
//! | `path_model::PathModel` | the renderer's own paths, recorded at a reference material and reweighted to any other | where the effective sample size of the reweighted paths stays high |
//!
//! Every model is a deterministic function of the coefficients between two rebuilds (the sample set or
//! the recorded paths are fixed), so a solver sees a smooth objective with an exact Jacobian. The
//! models are named on the command line and in Python by [`ModelKind`].

use crate::material::Material;
use crate::models::BssrdfKind;
use crate::scalar::{Grad2, Single, grad2_parts};
use crate::scene::Scene;
use nalgebra::DMatrix;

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

    /// For a Monte Carlo model, the covariance of `sum_k c_k L_k`, the estimates of the pixels
    /// `pixels[k]` (image indices) of `evaluation` (this model's, with its noise) weighted by the rows
    /// `coefficients[k]` (one column per parameter), from the model's own noise: how the model's noise
    /// moves a fit's gradient (`c_k = w_k dr_k/dp`). Pixels whose estimates share samples (the mirror
    /// copies of one computed pixel) are correlated. `None` (the default) for a deterministic model.
    fn noise_covariance(
        &self,
        evaluation: &Evaluation,
        pixels: &[usize],
        coefficients: &DMatrix<f64>,
    ) -> Option<DMatrix<f64>> {
        let _ = (evaluation, pixels, coefficients);
        None
    }
}

/// The models of the image, chosen by name on the command line and in Python: an analytic BSSRDF
/// through the image integral, or the path tracer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// The directional dipole (Frisvad et al. 2014).
    Directional,
    /// The classic dipole (Jensen et al. 2001).
    Dipole,
    /// The path tracer's own paths, reweighted (`crate::path_model`): no model error.
    Path,
}

impl ModelKind {
    /// Every model.
    pub const ALL: [ModelKind; 3] = [ModelKind::Directional, ModelKind::Dipole, ModelKind::Path];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Directional => BssrdfKind::Directional.name(),
            ModelKind::Dipole => BssrdfKind::Dipole.name(),
            ModelKind::Path => "path",
        }
    }

    /// The BSSRDF model, if it is one.
    pub fn bssrdf(self) -> Option<BssrdfKind> {
        match self {
            ModelKind::Directional => Some(BssrdfKind::Directional),
            ModelKind::Dipole => Some(BssrdfKind::Dipole),
            ModelKind::Path => None,
        }
    }
}

impl From<BssrdfKind> for ModelKind {
    fn from(kind: BssrdfKind) -> Self {
        match kind {
            BssrdfKind::Directional => ModelKind::Directional,
            BssrdfKind::Dipole => ModelKind::Dipole,
        }
    }
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "path" => Ok(ModelKind::Path),
            other => other
                .parse::<BssrdfKind>()
                .map(ModelKind::from)
                .map_err(|_| {
                    format!("unknown model `{other}`: expected `directional`, `dipole` or `path`")
                }),
        }
    }
}
