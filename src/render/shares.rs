//! Where each chord of the beam matters: per cell of the meridional half-plane, the probability with
//! which the beam connection evaluates chord `k`.
//!
//! The cost of finding the rays of chord `k` through a point grows like `k` (its grid has `16 (k + 1)`
//! cells and it has up to `k + 2` rays), while its light falls like `F^k`: in a thin sphere with `K = 15`
//! the chords `k >= 1` carry about 1% of the light and 95% of the cost. But not everywhere: the first
//! chord leaves a shadow zone near the back rim that only reflected chords light. So the evaluation
//! probability is local: with `S_k(cell)` the mean irradiance of chord `k` over a cell (sampled at its
//! corners and centre at setup) and `S(cell)` the sum over the chords,
//!
//! ```text
//! q_k(cell) = clamp(S_k / (SHARE S), FLOOR, 1),
//! ```
//!
//! and a chord evaluated with probability `q_k` is weighted by `1 / q_k` (Russian roulette: unbiased for
//! any `q_k > 0`). A chord that carries at least [`SHARE`] of a cell's light is always evaluated, and so is
//! every chord in cells where its irradiance has peaks that five samples cannot see: cells crossed by a
//! fold caustic of the chord (its number of rays changes across the cell), cells on the light axis, and
//! cells on the surface, as long as it carries a share [`PEAKS`] of the cell's light. Measured at R = 1 mm
//! (`examples/render_tune.rs`), the roulette without these exceptions multiplied the worst fireflies of
//! the single-scattering image three times. The floor [`FLOOR`] bounds the weights elsewhere.

use super::beam::Beam;
use glam::DVec3;

/// A chord carrying at least this share of a cell's mean beam irradiance is always evaluated.
pub const SHARE: f64 = 0.05;

/// The smallest evaluation probability of a chord (so its weight is at most 20).
pub const FLOOR: f64 = 0.05;

/// The exceptions for peaks (folds, axis, surface) apply to chords carrying at least this share of a
/// cell's light: the high chords of a thin sphere (`K` up to 40) have folds almost everywhere but carry
/// `~F^k` of the light, and evaluating all of them everywhere made a render at `sigma_t R = 0.1` five
/// times slower.
pub const PEAKS: f64 = 1e-3;

/// Cells along `u` (`[0, R]`); twice as many along `z` (`[-R, R]`).
const CELLS: usize = 32;

/// The evaluation probabilities `q_k` per cell.
#[derive(Debug, Clone)]
pub struct ChordShares {
    center: DVec3,
    light: DVec3,
    radius: f64,
    chords: usize,
    /// `q_k` for cell `(i, j)` at `(j * CELLS + i) * chords + k`.
    q: Vec<f32>,
}

impl ChordShares {
    /// The probabilities for the kept chords of `beam` (of the sphere `center`, `radius`, light `light`).
    pub fn new(beam: &Beam, center: DVec3, radius: f64, light: DVec3) -> Self {
        let chords = beam.truncation().k + 1;
        let (nu, nz) = (CELLS, 2 * CELLS);
        let (e_u, _) = super::phase::orthonormal_basis(light);
        // Per chord at a point of the half-plane: the number of rays and their irradiance (None outside
        // the sphere).
        let sample = |u: f64, z: f64| -> Option<Vec<(usize, f64)>> {
            let y = center + u * e_u + z * light;
            if (y - center).length() >= radius {
                return None;
            }
            let m = beam.meridional(y)?;
            Some(
                (0..chords)
                    .map(|k| {
                        let mut acc = (0, 0.0);
                        beam.for_each_ray(&m, k, |r| acc = (acc.0 + 1, acc.1 + r.irradiance));
                        acc
                    })
                    .collect(),
            )
        };
        let (du, dz) = (radius / nu as f64, 2.0 * radius / nz as f64);
        // 1. The corners of the cells (shared) and their centres.
        let corners: Vec<Option<Vec<(usize, f64)>>> = (0..=nz)
            .flat_map(|j| (0..=nu).map(move |i| (i, j)))
            .map(|(i, j)| sample(i as f64 * du, -radius + j as f64 * dz))
            .collect();
        let mut q = Vec::with_capacity(nu * nz * chords);
        for j in 0..nz {
            for i in 0..nu {
                let centre = sample((i as f64 + 0.5) * du, -radius + (j as f64 + 0.5) * dz);
                let at = |a: usize, b: usize| &corners[(j + b) * (nu + 1) + i + a];
                let points = [at(0, 0), at(1, 0), at(0, 1), at(1, 1), &centre];
                let inside: Vec<&Vec<(usize, f64)>> =
                    points.iter().filter_map(|p| p.as_ref()).collect();
                // 2. Cells on the axis (E ~ 1/u for the reflected chords), on the surface, or crossed by
                //    a fold caustic (the number of rays changes across it) evaluate every chord: there
                //    the sampled mean says nothing about the peaks, which the roulette's weights would
                //    multiply into fireflies.
                let whole = i == 0 || inside.len() < points.len();
                let total: f64 = inside.iter().flat_map(|p| p.iter().map(|c| c.1)).sum();
                q.extend((0..chords).map(|k| {
                    let mean: f64 = inside.iter().map(|p| p[k].1).sum();
                    let fold = inside.windows(2).any(|w| w[0][k].0 != w[1][k].0);
                    if (whole || fold) && mean >= PEAKS * total {
                        return 1.0f32;
                    }
                    // 3. Elsewhere the probability follows the chord's share of the cell's light.
                    let share = if total > 0.0 {
                        mean / (SHARE * total)
                    } else {
                        0.0
                    };
                    share.clamp(FLOOR, 1.0) as f32
                }));
            }
        }
        Self {
            center,
            light,
            radius,
            chords,
            q,
        }
    }

    /// The evaluation probabilities of the chords `0..=K` at the interior point `y`.
    #[inline]
    pub fn at(&self, y: DVec3) -> &[f32] {
        let r = y - self.center;
        let z = r.dot(self.light);
        // |z| <= |r|; the clamp only guards rounding.
        let u = (r.length_squared() - z * z).max(0.0).sqrt();
        // The cell of the point, clamped to the grid (a point on the surface can round outside).
        let i = ((u / self.radius * CELLS as f64) as usize).min(CELLS - 1);
        let j = (((z / self.radius + 1.0) * CELLS as f64).max(0.0) as usize).min(2 * CELLS - 1);
        let start = (j * CELLS + i) * self.chords;
        &self.q[start..start + self.chords]
    }
}
