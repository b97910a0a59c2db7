//! The classic dipole of Jensen, Marschner, Levoy and Hanrahan (SIGGRAPH 2001).

use super::{BssrdfModel, Query};
use crate::material::Coefficients;
use crate::scalar::{Real, Scalar, Vector};
use std::f64::consts::PI;

/// The classic dipole BSSRDF (Jensen et al. 2001) with Jensen's `1/pi` normalisation:
/// `S = T12 R_d(|x_o - x_i|) / pi T21`.
///
/// | parameter | unit | default | meaning |
/// |---|---|---|---|
/// | `sigma_a` | mm^-1 | - | absorption coefficient |
/// | `sigma_s` | mm^-1 | - | scattering coefficient |
/// | `g` | - | 0 | mean cosine of the phase function (enters through `sigma_s' = sigma_s (1 - g)`) |
/// | `eta` | - | 1.33 | relative index of refraction, inside / outside (through Jensen's `F_dr` fit) |
///
/// A point source one reduced mean free path below the surface (`z_r = 1 / sigma_t'`) and a negative
/// virtual source at `z_v = z_r + 4 A_J D` above it, with `A_J = (1 + F_dr)/(1 - F_dr)`:
///
/// ```text
/// R_d(r) = alpha'/(4 pi) [ z_r (1 + sigma_tr d_r) exp(-sigma_tr d_r) / d_r^3
///                        + z_v (1 + sigma_tr d_v) exp(-sigma_tr d_v) / d_v^3 ],
/// d_r = sqrt(r^2 + z_r^2),  d_v = sqrt(r^2 + z_v^2),
/// ```
///
/// with `r` the Euclidean chord between the points, also on curved surfaces. `R_d` is positive and
/// finite everywhere (`d_r >= z_r > 0`), so no clamp is needed. This is the multiple-scattering term
/// only; Jensen's separate single-scattering term is not part of the model here. The
/// `1 / (4 C_phi(1/eta))` normalisation of d'Eon (2012) and pbrt-v3 is *not* applied (multiply by
/// 1.070558 at eta = 1.33 to get it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClassicDipole;

impl ClassicDipole {
    /// The diffuse reflectance profile `R_d(r)` (mm^-2) at the distance `r` (mm).
    #[inline(always)]
    pub fn r_d<T: Scalar>(c: &Coefficients<T>, r: T::Real) -> T {
        let r2 = r * r;
        let real = Self::source(c, c.z_r, r2);
        let virtual_source = Self::source(c, c.z_v, r2);
        (real + virtual_source) * c.alpha_p * (0.25 / PI)
    }

    /// One source of `R_d` at the height `z` and the squared distance `r^2` along the surface:
    /// `z (1 + sigma_tr d) exp(-sigma_tr d) / d^3`, `d = sqrt(z^2 + r^2)`. A function, not a closure,
    /// so that it is always inlined (into the lane kernels' instruction sets too).
    #[inline(always)]
    fn source<T: Scalar>(c: &Coefficients<T>, z: T, r2: T::Real) -> T {
        // The distance with its reciprocal: one square root and one division.
        let (d, inv_d) = (z * z + r2).sqrt_and_recip();
        let sigma_tr_d = c.sigma_tr * d;
        z * (sigma_tr_d + 1.0) * (-sigma_tr_d).exp() * inv_d * inv_d * inv_d
    }

    /// The closed-form total diffuse reflectance of the plane, `integral of R_d dA =
    /// (alpha'/2) (1 + exp(-(4/3) A_J sqrt(3 (1 - alpha')))) exp(-sqrt(3 (1 - alpha')))`.
    pub fn total_diffuse_reflectance<T: Scalar>(c: &Coefficients<T>) -> T {
        let one_minus_alpha = -c.alpha_p + 1.0;
        // At alpha' = 1 (sigma_a = 0) the square root has an infinite derivative: the value is 0 there,
        // and it is given a zero derivative so that no 0 * inf = NaN reaches the other derivatives.
        let root = T::select(
            one_minus_alpha.value().gt(0.0),
            (one_minus_alpha * 3.0).sqrt(),
            T::from(0.0),
        );
        c.alpha_p * 0.5 * ((root * (-4.0 / 3.0 * c.a_j)).exp() + 1.0) * (-root).exp()
    }
}

impl BssrdfModel for ClassicDipole {
    /// The distance `r = |x_o - x_i|` (mm).
    type Geometry<R: Real> = R;
    const OWN: Option<super::Own> = Some(super::Own(super::BssrdfKind::Dipole));

    super::own_lane_kernels!();

    fn name(&self) -> &'static str {
        "dipole"
    }

    /// `r = |x_o - x_i|`.
    #[inline(always)]
    fn geometry<R: Real>(&self, _eta: f64, q: &Query<R>) -> R {
        (q.xo - q.xi).length()
    }

    /// `S_d = R_d(r) / pi`.
    #[inline(always)]
    fn sd_at<T: Scalar>(&self, c: &Coefficients<T>, r: &T::Real) -> T {
        Self::r_d(c, *r) * (1.0 / PI)
    }
}
