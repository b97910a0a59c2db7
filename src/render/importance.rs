//! An importance proxy for the weight window of the path tracer in optically thick spheres.
//!
//! After a scattering vertex at `y` a camera path's expected future score is proportional to the average
//! radiance arriving at `y`, that is (for the nearly isotropic directions after a few scatterings) to the
//! fluence `phi(y)`: the adjoint of the camera path is the light itself. The proxy is the fluence of the
//! diffusion approximation in an unbounded medium from sources under the lit hemisphere,
//!
//! ```text
//! phi(y) ~ int_{n . l > 0} (1 - F(n . l)) (n . l) exp(-sigma_tr r) / r dA,   r = sqrt(|y - x_s|^2 + l_s^2),
//! ```
//!
//! with the sources `x_s` one transport mean free path `l_s` below the surface (as the classic dipole's
//! real source; `l_s` also keeps the kernel finite), of the strength of the light that enters there. It is tabulated once on a grid of the meridional
//! half-plane (the beam is symmetric about the light axis) and interpolated bilinearly.
//!
//! Measured at R = 100 mm (sigma_a = 0.001, sigma_s = 0.3), the proxy's contrast between a lit and a dark
//! pixel is 2 to 5 times weaker than the image's; an image source for the boundary (the dipole's) made it
//! only slightly stronger, and a power 1.5 of the proxy lowered the dark pixels' variance per sample but
//! cost more than it saved. The fluence itself, estimated by a forward photon pass (1e5 photons, 0.2 s),
//! lowered the variance of the 10% worst bright pixels 1.4 times and the largest single samples 3 times,
//! but the extra splitting cost as much: no gain per unit time.
//!
//! The proxy steers only where paths are followed (Russian roulette and splitting with exact weights):
//! any positive function keeps the estimator unbiased; a good one lowers the variance per unit time.

use crate::numerics::gauss_legendre_on;
use glam::DVec3;
use std::f64::consts::{FRAC_PI_2, PI};

/// Grid cells along `u` (distance from the axis, `[0, R]`); `2x` as many along `z` (`[-R, R]`).
const CELLS: usize = 32;

/// Quadrature nodes over the polar angle of the lit hemisphere, and over the azimuth's half-turn.
const NODES: usize = 24;

/// The tabulated proxy `ln phi(u, z)`.
#[derive(Debug, Clone)]
pub struct Importance {
    center: DVec3,
    light: DVec3,
    radius: f64,
    /// `phi` at the nodes `(u_i, z_j)`, `i` fastest, `(CELLS + 1) x (2 CELLS + 1)`.
    phi: Vec<f64>,
}

impl Importance {
    /// The proxy for a sphere of centre `center`, radius `radius` and relative index `eta`, lit from the
    /// unit direction `light`, with the diffusion's `sigma_tr` and transport mean free path `1/sigma_t'`.
    pub fn new(
        center: DVec3,
        radius: f64,
        light: DVec3,
        sigma_tr: f64,
        transport_mean_free_path: f64,
        eta: f64,
    ) -> Self {
        // 1. Sources under the lit hemisphere, weighted by the transmitted irradiance (1 - F) n . l and the
        //    area element R^2 sin(alpha).
        // A transport mean free path beyond half the radius (thin spheres) is capped there, inside.
        let depth = transport_mean_free_path.min(0.5 * radius);
        let mut sources = Vec::with_capacity(NODES * NODES);
        for (alpha, wa) in gauss_legendre_on(NODES, 0.0, FRAC_PI_2) {
            let (sin_a, cos_a) = alpha.sin_cos();
            let transmitted = crate::fresnel::transmittance_external(eta, cos_a);
            for (chi, wc) in gauss_legendre_on(NODES, 0.0, PI) {
                // The point in the meridional frame (e_u, e_perp, l) of a point at azimuth 0.
                let n = DVec3::new(sin_a * chi.cos(), sin_a * chi.sin(), cos_a);
                let weight = 2.0 * wa * wc * radius * radius * sin_a * cos_a * transmitted;
                sources.push(((radius - depth) * n, weight));
            }
        }
        // 2. The fluence at every node of the (u, z) grid.
        let (nu, nz) = (CELLS + 1, 2 * CELLS + 1);
        let mut table = Vec::with_capacity(nu * nz);
        for j in 0..nz {
            let z = radius * (-1.0 + 2.0 * j as f64 / (nz - 1) as f64);
            for i in 0..nu {
                let u = radius * i as f64 / (nu - 1) as f64;
                let y = DVec3::new(u, 0.0, z);
                let phi: f64 = sources
                    .iter()
                    .map(|(x, w)| {
                        let r = ((y - *x).length_squared() + depth * depth).sqrt();
                        w * (-sigma_tr * r).exp() / r
                    })
                    .sum();
                // phi > 0 (a sum of positive terms); an underflow to 0 in a huge sphere is floored.
                table.push(phi.max(f64::MIN_POSITIVE));
            }
        }
        Self {
            center,
            light,
            radius,
            phi: table,
        }
    }

    /// The proxy `phi(y)` (relative units) at a point inside or on the sphere.
    #[inline]
    pub fn at(&self, y: DVec3) -> f64 {
        let r = y - self.center;
        let z = r.dot(self.light);
        // |z| <= |r|; the clamp only guards rounding.
        let u = (r.length_squared() - z * z).max(0.0).sqrt();
        // Fractional grid coordinates, clamped to the grid (a point on the surface can round outside).
        let (nu, nz) = (CELLS + 1, 2 * CELLS + 1);
        let fu = (u / self.radius * CELLS as f64).clamp(0.0, CELLS as f64);
        let fz = ((z / self.radius + 1.0) * CELLS as f64).clamp(0.0, (nz - 1) as f64);
        let (i, j) = ((fu as usize).min(nu - 2), (fz as usize).min(nz - 2));
        let (a, b) = (fu - i as f64, fz - j as f64);
        let at = |i: usize, j: usize| self.phi[j * nu + i];
        (1.0 - b) * ((1.0 - a) * at(i, j) + a * at(i + 1, j))
            + b * ((1.0 - a) * at(i, j + 1) + a * at(i + 1, j + 1))
    }
}
