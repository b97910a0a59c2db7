//! How much an image says about each coefficient: the Fisher information of the image for a given
//! pixel noise, the Cramer-Rao bounds on `sigma_a` and `sigma_s`, their correlation and the conditioning
//! of the problem, as functions of the sphere's radius (curvature `1/R`).
//!
//! For independent Gaussian pixel noise of standard deviation `sigma_n`, the Fisher information of the
//! parameters `theta` is `I = J^T J / sigma_n^2`, with `J` the Jacobian of the sphere pixels' values with
//! respect to `theta` (exact, from the dual-number forward model). Any unbiased estimator has
//! `cov >= I^-1`, and the least-squares fit attains it asymptotically. The bounds are reported for
//! `theta = (sigma_a, sigma_s)` and, scale-free, for `(ln sigma_a, ln sigma_s)`, whose standard deviations
//! are relative errors and whose condition number is dimensionless.

use crate::forward::{BssrdfImage, ForwardError, ImageModel, IntegratorConfig};
use crate::material::{Material, MaterialError};
use crate::models::ModelKind;
use crate::scene::{Scene, SceneError};
use nalgebra::Matrix2;

/// A sensitivity analysis that cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensitivityError {
    /// The material is invalid.
    #[error(transparent)]
    Material(#[from] MaterialError),
    /// A scene is invalid (a radius <= 0, say).
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The forward model cannot be built.
    #[error(transparent)]
    Forward(#[from] ForwardError),
    /// The noise level is not a positive number.
    #[error("the noise must be a positive fraction of the image maximum, not {0}")]
    Noise(f64),
}

/// The information an image carries about the coefficients, at one radius and for one model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sensitivity {
    /// The model.
    pub model: ModelKind,
    /// The sphere's radius (mm).
    pub radius: f64,
    /// The curvature `1/R` (mm^-1).
    pub curvature: f64,
    /// `sigma_a` at which the Jacobian is taken (mm^-1).
    pub sigma_a: f64,
    /// `sigma_s` at which the Jacobian is taken (mm^-1).
    pub sigma_s: f64,
    /// The pixel noise, as a standard deviation.
    pub noise: f64,
    /// The largest pixel value of the image.
    pub image_max: f64,
    /// The number of sphere pixels.
    pub pixels: usize,
    /// The Fisher information for `(sigma_a, sigma_s)`, row-major (mm^2).
    pub fisher: [f64; 4],
    /// The Cramer-Rao lower bound on the standard deviation of `sigma_a` (mm^-1).
    pub crb_sigma_a: f64,
    /// The Cramer-Rao lower bound on the standard deviation of `sigma_s` (mm^-1).
    pub crb_sigma_s: f64,
    /// The bounds relative to the coefficients: the standard deviations of `ln sigma_a`, `ln sigma_s`.
    pub relative_crb: [f64; 2],
    /// The correlation of the two estimates at the bound.
    pub correlation: f64,
    /// The condition number of the Fisher information in log space (largest over smallest eigenvalue).
    pub condition_number: f64,
}

/// The sensitivity of the image of `scene` to `material`'s coefficients under the `model`, for a pixel
/// noise of `noise_fraction` times the image maximum.
pub fn analyse(
    scene: &Scene,
    model: ModelKind,
    material: &Material,
    noise_fraction: f64,
    integrator: IntegratorConfig,
) -> Result<Sensitivity, SensitivityError> {
    if !(noise_fraction.is_finite() && noise_fraction > 0.0) {
        return Err(SensitivityError::Noise(noise_fraction));
    }
    let image = BssrdfImage::new(scene, model, integrator, material)?;
    Ok(analyse_model(&image, model, material, noise_fraction))
}

/// The sensitivity of the image predicted by any forward model (its exact Jacobian at `material`) for a
/// pixel noise of `noise_fraction` times the image maximum; `model` labels the result.
pub fn analyse_model<F: ImageModel>(
    forward: &F,
    model: ModelKind,
    material: &Material,
    noise_fraction: f64,
) -> Sensitivity {
    let (values, jacobian) = forward.value_and_jacobian(material);
    let mask = forward.scene().sphere_mask();
    let image_max = (0..values.len())
        .filter(|&k| mask[k])
        .fold(0.0f64, |m, k| m.max(values[k]));
    let noise = noise_fraction * image_max;
    // 1. J^T J over the sphere pixels, for (sigma_a, sigma_s).
    let mut jtj = Matrix2::zeros();
    let mut pixels = 0;
    for k in (0..values.len()).filter(|&k| mask[k]) {
        let j = jacobian[k];
        for a in 0..2 {
            for b in 0..2 {
                jtj[(a, b)] += j[a] * j[b];
            }
        }
        pixels += 1;
    }
    let fisher = jtj / (noise * noise);
    // 2. The bounds: the inverse of the Fisher information (infinite where it is singular).
    let (crb, correlation) = match fisher.try_inverse() {
        Some(cov) => {
            let (va, vs) = (cov[(0, 0)].max(0.0), cov[(1, 1)].max(0.0));
            ([va.sqrt(), vs.sqrt()], cov[(0, 1)] / (va * vs).sqrt())
        }
        None => ([f64::INFINITY; 2], f64::NAN),
    };
    // 3. Log space: I_log = D I D with D = diag(sigma).
    let d = Matrix2::new(material.sigma_a, 0.0, 0.0, material.sigma_s);
    let fisher_log = d * fisher * d;
    let eigen = fisher_log.symmetric_eigenvalues();
    let (lo, hi) = (eigen.min(), eigen.max());
    Sensitivity {
        model,
        radius: forward.scene().sphere.radius,
        curvature: 1.0 / forward.scene().sphere.radius,
        sigma_a: material.sigma_a,
        sigma_s: material.sigma_s,
        noise,
        image_max,
        pixels,
        fisher: [
            fisher[(0, 0)],
            fisher[(0, 1)],
            fisher[(1, 0)],
            fisher[(1, 1)],
        ],
        crb_sigma_a: crb[0],
        crb_sigma_s: crb[1],
        relative_crb: [crb[0] / material.sigma_a, crb[1] / material.sigma_s],
        correlation,
        condition_number: if lo > 0.0 { hi / lo } else { f64::INFINITY },
    }
}

/// [`analyse`] for every radius and model, on the paper's default scene of each radius.
pub fn curvature_sweep(
    radii: &[f64],
    models: &[ModelKind],
    sigma: [f64; 2],
    noise_fraction: f64,
    integrator: IntegratorConfig,
) -> Result<Vec<Sensitivity>, SensitivityError> {
    let mut out = Vec::new();
    for &radius in radii {
        let scene = Scene::paper_default(radius)?;
        let material = Material::new(sigma[0], sigma[1], scene.g, scene.eta)?;
        for &model in models {
            out.push(analyse(
                &scene,
                model,
                &material,
                noise_fraction,
                integrator,
            )?);
        }
    }
    Ok(out)
}
