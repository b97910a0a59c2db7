//! The phase function of the medium: Henyey-Greenstein with mean cosine `g` (isotropic for `g = 0`).
//!
//! Angles are measured between directions of propagation: `cos = d_in . d_out`, so that `g > 0` scatters
//! forward. The function is symmetric, so a camera path (which runs against the light) samples it the
//! same way.

use glam::DVec3;
use std::f64::consts::{FRAC_1_PI, TAU};

/// The Henyey-Greenstein phase function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phase {
    g: f64,
}

impl Phase {
    /// The phase function of mean cosine `g`, `|g| < 1` (validated by the scene).
    pub fn new(g: f64) -> Self {
        Self { g }
    }

    /// The mean cosine `g`.
    pub fn g(&self) -> f64 {
        self.g
    }

    /// `p(cos) = (1 - g^2) / (4 pi (1 + g^2 - 2 g cos)^(3/2))` (sr^-1); `1/(4 pi)` for `g = 0`.
    #[inline]
    pub fn eval(&self, cos: f64) -> f64 {
        let g = self.g;
        if g == 0.0 {
            return 0.25 * FRAC_1_PI;
        }
        let denom = 1.0 + g * g - 2.0 * g * cos;
        0.25 * FRAC_1_PI * (1.0 - g * g) / (denom * denom.sqrt())
    }

    /// The cosine of a direction sampled with density `p`, from a uniform `xi` in `[0, 1)`.
    ///
    /// Inverting the CDF gives `cos = (1 + g^2 - ((1 - g^2)/(1 - g + 2 g xi))^2) / (2 g)`, which cancels
    /// badly for small `g`. With `t = 1 - g + 2 g xi` and `v = (1 - g - 2 xi)/t` the same value is
    /// `cos = g (1 - v^2)/2 - v`, exact for all `g` (`2 xi - 1` at `g = 0`).
    #[inline]
    pub fn sample_cos(&self, xi: f64) -> f64 {
        let g = self.g;
        let t = 1.0 - g + 2.0 * g * xi;
        let v = (1.0 - g - 2.0 * xi) / t;
        // Rounding can put the cosine a hair outside [-1, 1].
        (0.5 * g * (1.0 - v * v) - v).clamp(-1.0, 1.0)
    }

    /// A direction sampled with density `p(d . d')` about the unit direction `d`, from two uniform numbers.
    #[inline]
    pub fn sample(&self, d: DVec3, xi1: f64, xi2: f64) -> DVec3 {
        let cos = self.sample_cos(xi1);
        // |cos| <= 1 (clamped above); the clamp only guards rounding.
        let sin = (1.0 - cos * cos).max(0.0).sqrt();
        let (sin_phi, cos_phi) = (TAU * xi2).sin_cos();
        let (e1, e2) = orthonormal_basis(d);
        cos * d + sin * (cos_phi * e1 + sin_phi * e2)
    }
}

/// Two unit vectors that complete the unit vector `n` to a right-handed orthonormal basis (Duff et al.
/// 2017, "Building an orthonormal basis, revisited"; branch-free and continuous except at `n.z = 0`'s
/// sign flip).
#[inline]
pub fn orthonormal_basis(n: DVec3) -> (DVec3, DVec3) {
    let sign = 1.0f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        DVec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::gauss_legendre_on;

    #[test]
    fn the_phase_function_is_normalised_and_has_mean_cosine_g() {
        for g in [0.0, 0.3, -0.7, 0.9] {
            let p = Phase::new(g);
            let (mut norm, mut mean) = (0.0, 0.0);
            for (c, w) in gauss_legendre_on(400, -1.0, 1.0) {
                norm += w * TAU * p.eval(c);
                mean += w * TAU * p.eval(c) * c;
            }
            assert!((norm - 1.0).abs() < 1e-6, "g {g}: norm {norm}");
            assert!((mean - g).abs() < 1e-6, "g {g}: mean {mean}");
        }
    }

    #[test]
    fn sampling_inverts_the_cdf() {
        // The CDF at the sampled cosine equals xi: integrate p from -1 to cos(xi).
        for g in [0.0, 1e-9, 0.5, -0.8] {
            let p = Phase::new(g);
            for xi in [0.0, 0.1, 0.5, 0.77, 0.999] {
                let c = p.sample_cos(xi);
                let cdf: f64 = gauss_legendre_on(200, -1.0, c)
                    .iter()
                    .map(|(x, w)| w * TAU * p.eval(*x))
                    .sum();
                assert!((cdf - xi).abs() < 1e-7, "g {g} xi {xi}: cdf {cdf}");
            }
        }
    }

    #[test]
    fn the_basis_is_orthonormal() {
        for n in [
            DVec3::Z,
            -DVec3::Z,
            DVec3::new(0.3, -0.4, 0.866).normalize(),
            DVec3::X,
        ] {
            let (a, b) = orthonormal_basis(n);
            for (x, y) in [(a, b), (a, n), (b, n)] {
                assert!(x.dot(y).abs() < 1e-15);
            }
            for x in [a, b] {
                assert!((x.length() - 1.0).abs() < 1e-15);
            }
            assert!((a.cross(b) - n).length() < 1e-15);
        }
    }
}
