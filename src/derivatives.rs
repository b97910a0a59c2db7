//! Exact derivatives of anything computed from a material, with respect to `(sigma_a, sigma_s)` or to
//! `(ln sigma_a, ln sigma_s)`, in one evaluation over a 2-gradient dual number ([`Grad2`]).
//!
//! ```
//! use sssfit::{derivatives, material::Material, models::{BssrdfModel, DirectionalDipole, Query}};
//! let m = Material::new(0.01, 1.0, 0.0, 1.33)?;
//! let q = Query::plane_normal_incidence([1.0, 0.0, 0.0].into());
//! let s = derivatives::wrt_sigma(&m, |c| DirectionalDipole.s(c, &q));
//! let log = derivatives::wrt_log_sigma(&m, |c| DirectionalDipole.s(c, &q));
//! assert!((log.gradient[0] - 0.01 * s.gradient[0]).abs() < 1e-15);
//! # Ok::<(), sssfit::material::MaterialError>(())
//! ```

use crate::material::{Coefficients, Material};
use crate::scalar::{Grad2, grad2_parts};
use num_dual::Derivative;

/// A value and its gradient with respect to two variables (which two is said by the function that
/// made it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValueAndGradient {
    /// The value.
    pub value: f64,
    /// The two partial derivatives.
    pub gradient: [f64; 2],
}

impl From<Grad2> for ValueAndGradient {
    fn from(x: Grad2) -> Self {
        Self {
            value: x.re,
            gradient: grad2_parts(&x),
        }
    }
}

/// The material with `sigma_a` seeded as variable 0 and `sigma_s` as variable 1.
pub fn seed_sigma(material: &Material) -> Material<Grad2> {
    let seeded = |value: f64, index: usize| Grad2::from_re(value).derivative(index);
    Material {
        sigma_a: seeded(material.sigma_a, 0),
        sigma_s: seeded(material.sigma_s, 1),
        g: material.g,
        eta: material.eta,
    }
}

/// The material with `ln sigma_a` seeded as variable 0 and `ln sigma_s` as variable 1:
/// `d sigma / d ln sigma = sigma`.
pub fn seed_log_sigma(material: &Material) -> Material<Grad2> {
    let seeded = |value: f64, index: usize| {
        let mut e = nalgebra::SVector::<f64, 2>::zeros();
        e[index] = value;
        Grad2::new(value, Derivative::some(e))
    };
    Material {
        sigma_a: seeded(material.sigma_a, 0),
        sigma_s: seeded(material.sigma_s, 1),
        g: material.g,
        eta: material.eta,
    }
}

/// `f` and its derivatives with respect to `(sigma_a, sigma_s)`, in one evaluation.
pub fn wrt_sigma(
    material: &Material,
    f: impl FnOnce(&Coefficients<Grad2>) -> Grad2,
) -> ValueAndGradient {
    f(&seed_sigma(material).coefficients()).into()
}

/// `f` and its derivatives with respect to `(ln sigma_a, ln sigma_s)`, in one evaluation.
pub fn wrt_log_sigma(
    material: &Material,
    f: impl FnOnce(&Coefficients<Grad2>) -> Grad2,
) -> ValueAndGradient {
    f(&seed_log_sigma(material).coefficients()).into()
}
