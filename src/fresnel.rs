//! Fresnel reflectance and transmittance of a smooth dielectric boundary, and the moments of the
//! reflectance that set the boundary conditions of the diffusion models.
//!
//! Conventions (`docs/models.md`): `eta = n_inside / n_outside`. Light crossing the boundary is
//! unpolarised; the reflectance is the mean of the s- and p-polarised ones. The BSSRDF models always
//! evaluate the transmittances with the *external* angle, as light entering the material
//! ([`transmittance_external`]); this is reciprocal with the internal evaluation at the refracted angle,
//! so no total-internal-reflection branch is reached that way.
//!
//! The moments `C_n(eta) = integral_0^1 F_r(mu) mu^n dmu` of the reflectance seen from inside are the
//! polynomial fits of d'Eon and Irving (2011), used by Frisvad et al. (2014) and by every public
//! implementation of the directional dipole; the reference values of the models are computed with them.

use crate::scalar::Real;

/// Unpolarised Fresnel reflectance for light in a medium of index `n1` that strikes a medium of index
/// `n2` with `cos_1 = cos theta_1` (the cosine with the normal on the side of `n1`), for one cosine
/// (`f64`) or for lanes of them.
///
/// Total internal reflection (`n1 > n2` beyond the critical angle) gives 1. `cos_1` is clamped to
/// `[0, 1]`: a cosine a rounding error above 1 is 1, and a direction at or below the tangent plane is
/// grazing, where the reflectance is 1. An index-matched boundary (`n1 == n2`) reflects nothing.
#[inline(always)]
pub fn reflectance<R: Real>(cos_1: R, n1: f64, n2: f64) -> R {
    if n1 == n2 {
        return R::from(0.0);
    }
    // Clamp: a unit-vector dot product can exceed 1 by rounding; cosines <= 0 are grazing.
    let c1 = cos_1.clamp(0.0, 1.0);
    // 1. Snell's law: sin^2 theta_2 = (n1/n2)^2 (1 - c1^2).
    let ratio = n1 / n2;
    let sin2_t = (-(c1 * c1) + 1.0) * (ratio * ratio);
    // Total internal reflection where sin^2 theta_2 >= 1 (also the exactly grazing case c1 = 0 when
    // n1 > n2); there the radicand is clamped at 0 so that the unused side stays finite.
    let total = sin2_t.ge(1.0);
    let c2 = (-sin2_t + 1.0).max(0.0).sqrt();
    // 2. The two polarisations; at c1 = 0 (n1 < n2) both ratios are exactly -1 or 1.
    let r_s = (c1 * n1 - c2 * n2) / (c1 * n1 + c2 * n2);
    let r_p = (c1 * n2 - c2 * n1) / (c1 * n2 + c2 * n1);
    R::select(total, R::from(1.0), (r_s * r_s + r_p * r_p) * 0.5)
}

/// Reflectance for light arriving from outside (index 1) onto a material of relative index `eta`,
/// at the external cosine `cos_theta`.
#[inline(always)]
pub fn reflectance_external<R: Real>(eta: f64, cos_theta: R) -> R {
    reflectance(cos_theta, 1.0, eta)
}

/// Reflectance for light inside a material of relative index `eta` that strikes the boundary toward
/// the outside, at the internal cosine `cos_theta`; 1 under total internal reflection.
#[inline(always)]
pub fn reflectance_internal<R: Real>(eta: f64, cos_theta: R) -> R {
    reflectance(cos_theta, eta, 1.0)
}

/// Unpolarised Fresnel transmittance `1 - F_r` from a medium of index `n1` into `n2` at `cos_1` (as in
/// [`reflectance`]), in the closed form of the two polarisations' transmittances:
///
/// ```text
/// T = (T_s + T_p) / 2 = 2 n1 n2 c1 c2 (1 / B^2 + 1 / E^2),   B = n1 c1 + n2 c2,   E = n2 c1 + n1 c2
/// ```
///
/// with `c2 = cos theta_2` by Snell's law. It is returned as its numerator and denominator,
/// `(2 n1 n2 c1 c2 (B^2 + E^2), (B E)^2)`, so that a product of transmittances costs one division
/// ([`transmittance_pair_external`]). Unlike `1 - F_r` it has no cancellation where `F_r` is near 1, and
/// it is exactly 0 at grazing incidence and under total internal reflection (the numerator has the
/// factors `c1` and `c2`; the denominator is then 1).
#[inline(always)]
fn transmittance_fraction<R: Real>(cos_1: R, n1: f64, n2: f64) -> (R, R) {
    // Clamp: a unit-vector dot product can exceed 1 by rounding; cosines <= 0 are grazing.
    let c1 = cos_1.clamp(0.0, 1.0);
    // 1. Snell's law, with the operations of `reflectance` and of the directional dipole's
    //    `refracted_direction`, so that where the latter is inlined with T12 the compiler computes the
    //    square root once. Clamp: beyond the critical angle the radicand is negative and nothing is
    //    transmitted (c2 = 0).
    let ratio = n1 / n2;
    let sin2_t = (-(c1 * c1) + 1.0) * (ratio * ratio);
    let c2 = (-sin2_t + 1.0).max(0.0).sqrt();
    // 2. The two polarisations' denominators.
    let b = c1 * n1 + c2 * n2;
    let e = c1 * n2 + c2 * n1;
    let numerator = c1 * c2 * (2.0 * n1 * n2) * (b * b + e * e);
    let be = b * e;
    // Where nothing is transmitted (c1 = 0 or c2 = 0) the numerator is 0; the denominator is set to 1
    // there so that it stays finite (it is 0 when both cosines are).
    let none = numerator.le(0.0);
    (numerator, R::select(none, R::from(1.0), be * be))
}

/// Transmittance `1 - F_r` from a medium of index `n1` into `n2` at `cos_1` (see [`reflectance`]), in the
/// closed form of `transmittance_fraction`: 0 at grazing incidence and under total internal reflection,
/// 1 at an index-matched boundary.
#[inline(always)]
pub fn transmittance<R: Real>(cos_1: R, n1: f64, n2: f64) -> R {
    if n1 == n2 {
        return R::from(1.0);
    }
    let (numerator, denominator) = transmittance_fraction(cos_1, n1, n2);
    numerator / denominator
}

/// Transmittance `1 - F_r` for light entering from outside at the external cosine `cos_theta`: the
/// `T12` and `T21` of the BSSRDF models.
#[inline(always)]
pub fn transmittance_external<R: Real>(eta: f64, cos_theta: R) -> R {
    transmittance(cos_theta, 1.0, eta)
}

/// The product `T(cos_a) T(cos_b)` of two transmittances for light entering from outside (the
/// `T12 T21` of the BSSRDF models), with one division where the two apart take two.
#[inline(always)]
pub fn transmittance_pair_external<R: Real>(eta: f64, cos_a: R, cos_b: R) -> R {
    if eta == 1.0 {
        return R::from(1.0);
    }
    let (num_a, den_a) = transmittance_fraction(cos_a, 1.0, eta);
    let (num_b, den_b) = transmittance_fraction(cos_b, 1.0, eta);
    (num_a * num_b) / (den_a * den_b)
}

/// Transmittance `1 - F_r` for light leaving the material at the internal cosine `cos_theta`; 0 under
/// total internal reflection.
#[inline(always)]
pub fn transmittance_internal<R: Real>(eta: f64, cos_theta: R) -> R {
    transmittance(cos_theta, eta, 1.0)
}

/// `2 C1(eta)`: the hemispherical (diffuse) reflectance of the boundary seen from inside a medium of
/// relative index `eta`, by the polynomial fits of d'Eon and Irving (2011).
///
/// For `eta > 1` it is the internal diffuse reflectance (about 0.473 at 1.33, total internal reflection
/// included); `two_c1(1/eta)` is the diffuse reflectance for light arriving from outside (about 0.066).
/// The branch `eta > 1` is used above 1 and the branch `eta < 1` up to and including 1, as in the
/// authors' reference program: at `eta = 1` this gives 0.0002, close to the exact 0 (the other fit gives
/// 0.0043).
pub fn two_c1<R: Real>(eta: R) -> R {
    R::select(
        eta.le(1.0),
        horner(
            eta,
            &[0.919317, -3.4793, 6.75335, -7.80989, 4.98554, -1.36881],
        ),
        horner(
            eta,
            &[-9.23372, 22.2272, -20.9292, 10.2291, -2.54396, 0.254913],
        ),
    )
}

/// `3 C2(eta)`: three times the second moment of the internal reflectance, by the polynomial fits of
/// d'Eon and Irving (2011); about 0.3255 at eta = 1.33.
///
/// The branch `eta > 1` is a sum of terms of size 1e3 that cancel down to about 0.3: it is evaluated in
/// f64 by Horner's rule in `eta` and in `1/eta`, which keeps about 12 significant digits. The branch
/// `eta > 1` is used from 1 up (the authors' reference program has only that one), the branch `eta < 1`
/// below.
pub fn three_c2<R: Real>(eta: R) -> R {
    let u = eta.recip();
    R::select(
        eta.lt(1.0),
        horner(
            eta,
            &[0.828421, -2.62051, 3.36231, -1.95284, 0.236494, 0.145787],
        ),
        // (-1641.1 + eta h1(eta)) + u h2(u), in this order.
        eta * horner(eta, &[1213.67, -568.556, 164.798, -27.0181, 1.91826])
            + (-1641.1)
            + u * horner(u, &[1376.53, -656.175, 135.926]),
    )
}

/// The internal diffuse reflectance fit used by Jensen et al. (2001), after Groenhuis et al. (1983):
/// `F_dr(eta) = -1.440/eta^2 + 0.710/eta + 0.668 + 0.0636 eta` (0.472357 at 1.33).
pub fn f_dr_jensen(eta: f64) -> f64 {
    -1.440 / (eta * eta) + 0.710 / eta + 0.668 + 0.0636 * eta
}

/// `C_phi(eta) = (1 - 2 C1(eta)) / 4`, the fluence boundary constant of d'Eon's better dipole.
#[inline]
pub fn c_phi<R: Real>(eta: R) -> R {
    (-two_c1(eta) + 1.0) * 0.25
}

/// `C_E(eta) = (1 - 3 C2(eta)) / 2`, the flux boundary constant of d'Eon's better dipole.
#[inline]
pub fn c_e<R: Real>(eta: R) -> R {
    (-three_c2(eta) + 1.0) * 0.5
}

/// Evaluate `c[0] + c[1] x + c[2] x^2 + ...` by Horner's rule.
#[inline(always)]
fn horner<R: Real>(x: R, c: &[f64]) -> R {
    c.iter().rev().fold(R::from(0.0), |acc, &ci| acc * x + ci)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horner_matches_the_expanded_polynomial() {
        let x = 1.7;
        let expanded = 2.0 - 3.0 * x + 0.5 * x * x + 4.0 * x * x * x;
        assert!((horner(x, &[2.0, -3.0, 0.5, 4.0]) - expanded).abs() < 1e-13);
    }

    #[test]
    fn index_matched_boundary_is_invisible() {
        for c in [0.0, 0.3, 1.0] {
            assert_eq!(reflectance(c, 1.4, 1.4), 0.0);
            assert_eq!(transmittance(c, 1.4, 1.4), 1.0);
        }
    }

    /// The closed form of the transmittance is `1 - F_r` (within the roundings of both forms, a few
    /// units of 1e-16), both ways across the boundary, through total internal reflection; the pair is
    /// the product.
    #[test]
    fn the_closed_form_transmittance_is_one_minus_the_reflectance() {
        for eta in [0.5, 0.9, 1.0001, 1.33, 2.5] {
            for k in 0..=200 {
                let c = k as f64 / 200.0;
                for (n1, n2) in [(1.0, eta), (eta, 1.0)] {
                    let t = transmittance(c, n1, n2);
                    let one_minus_f = 1.0 - reflectance(c, n1, n2);
                    assert!(
                        (t - one_minus_f).abs() <= 2e-15,
                        "eta {eta}, n1 {n1}, cos {c}: {t} against {one_minus_f}"
                    );
                    assert!((0.0..=1.0).contains(&t));
                }
                let c_b = 1.0 - c * 0.7;
                let pair = transmittance_pair_external(eta, c, c_b);
                let product = transmittance_external(eta, c) * transmittance_external(eta, c_b);
                assert!(
                    (pair - product).abs() <= 1e-15 * product.max(1e-300),
                    "{pair} {product}"
                );
            }
            assert_eq!(transmittance(0.0, 1.0, eta), 0.0);
        }
    }
}
