//! The unscattered light of a directional light inside the sphere: the refracted beam and its internal
//! reflections, and the beam rays that pass through any interior point.
//!
//! Every beam ray stays in one meridional plane (the plane through the light axis `c + t l` and the ray),
//! because the normal of a sphere lies in the plane of incidence. A ray is labelled by its signed angle of
//! incidence `theta` in `(-pi/2, pi/2)` (impact parameter `b = R sin theta`; `theta > 0` enters on the
//! side of the axis of the point considered). In the meridional coordinates of a point `y`,
//! `z = (y - c) . l` and `u = |(y - c) - z l|`, chord `k` (after `k` internal reflections; `k = 0` is the
//! refracted ray) of the ray `theta` passes through `y` where
//!
//! ```text
//! h_k(theta) = u sin(psi_k) + z cos(psi_k) - R sin(theta_t) = 0,
//! psi_k = theta + (k + 1/2)(pi - 2 theta_t),      sin(theta_t) = sin(theta) / eta.
//! ```
//!
//! The roots are found on a precomputed grid of `theta` per chord ([`Beam`]), with a rigorous bound on
//! `h_k''` that proves cells free of roots and splits the others, then refined by safeguarded Newton. At
//! a root the beam's irradiance on a plane perpendicular to its direction `d_k` is
//!
//! ```text
//! E_k = E0 (1 - F) F^k exp(-sigma_t s) R^2 |sin theta| cos theta / (u |h_k'(theta)|),
//! s   = (2k + 1) R cos(theta_t) + u cos(psi_k) - z sin(psi_k)       (the path length from entry),
//! d_k = cos(psi_k) e_u - sin(psi_k) l,
//! ```
//!
//! with `F` the unpolarised Fresnel reflectance at the angle of incidence (every internal reflection of a
//! beam ray happens at the same internal angle, and has the same reflectance). The refraction at entry is
//! accounted for by the Jacobian: the beam side carries no `eta^2` factor. `docs/renderer.md` derives all of
//! this; the index-matched sphere (`eta = 1`) has the closed form `E = E0 exp(-sigma_t s)`,
//! `s = sqrt(R^2 - u^2) - z`, along `d = -l`.
//!
//! Chords `k > K` are dropped; [`Truncation`] chooses `K` from the fraction `D_K` of the beam's
//! interaction power that they carry.

use crate::fresnel;
use crate::numerics::gauss_legendre_on;
use glam::DVec3;
use std::f64::consts::FRAC_PI_2;

/// The grid stops this far from grazing incidence (`|theta| = pi/2`), where `1 - F` and the ray
/// density vanish: the roots it leaves out carry no light.
const GRAZING_MARGIN: f64 = 1e-9;

/// Grid cells of chord `k`: `G_k = 16 (k + 1)` (the number of extrema of `h_k` grows like `k`). The
/// isolation below is rigorous for any grid (it splits every cell it cannot prove free of roots), so the
/// grid only sets the speed: 16 was 10-20% faster than the design note's 32, and 8 no faster.
const CELLS_PER_ORDER: usize = 16;

/// Sub-samples per grid cell when the bound on `|h''|` is tabulated (the maximum of a smooth function
/// over the cell, to within a fraction of a per cent; [`BOUND_SAFETY`] covers the rest).
const BOUND_SAMPLES: usize = 8;

/// Safety factor on the sampled maximum of the second-derivative bound.
const BOUND_SAFETY: f64 = 1.25;

/// Roots are refined to `|delta theta| < 1e-13` (design note, section 6).
const THETA_TOLERANCE: f64 = 1e-13;

/// Deepest subdivision of a grid cell (width `pi / (16 (k+1) 2^40)`, about 2e-13): below it a cell
/// without a sign change holds at most a double root, which carries no measurable light.
const MAX_DEPTH: u32 = 40;

/// Points closer than `1e-12 R` to the light axis are skipped: a set of measure zero, where the
/// meridional plane is undefined.
const AXIS_EPSILON: f64 = 1e-12;

/// The largest number of internal reflections the truncation rule may choose.
pub const MAX_CHORDS: usize = 200;

/// Threshold of the truncation rule: the dropped fraction of the beam's interaction power.
pub const DROPPED_THRESHOLD: f64 = 1e-7;

/// The smallest `K` the rule chooses for a dielectric boundary: per pixel the dropped share is 10 to 100
/// times `D_K` (design note, section 7), and the first three reflected chords light the first chord's
/// shadow zone near the back rim.
pub const MIN_CHORDS: usize = 3;

/// The number `K` of internal reflections of the beam that are kept, and the fraction `D_K` of the beam's
/// interaction power (the source of all scattered light) carried by the chords `k > K` that are dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truncation {
    /// The last chord kept.
    pub k: usize,
    /// The dropped fraction `D_K`.
    pub dropped: f64,
}

impl Truncation {
    /// The rule of the design note (section 7): `K = max(3, smallest K with D_K < 1e-7)` for a dielectric
    /// boundary, `K = 0` for an index-matched one (`eta = 1`: no reflected chords exist). `optical_radius`
    /// is `sigma_t R`. Capped at [`MAX_CHORDS`]; `dropped` then says what is left.
    pub fn choose(eta: f64, optical_radius: f64) -> Truncation {
        let fractions = DroppedFractions::new(eta, optical_radius);
        if eta == 1.0 {
            return Truncation { k: 0, dropped: 0.0 };
        }
        let mut k = MIN_CHORDS;
        while k < MAX_CHORDS && fractions.at(k) >= DROPPED_THRESHOLD {
            k += 1;
        }
        Truncation {
            k,
            dropped: fractions.at(k),
        }
    }
}

/// `D_K` for a boundary of relative index `eta` and a sphere of optical radius `sigma_t R`:
///
/// ```text
/// D_K = int (1-F) (F a)^(K+1) (1-a)/(1-F a) sin th cos th dth / int (1-F) (1-a)/(1-F a) sin th cos th dth,
/// a(theta) = exp(-sigma_t 2R cos(theta_t)).
/// ```
pub fn dropped_fraction(eta: f64, optical_radius: f64, k: usize) -> f64 {
    DroppedFractions::new(eta, optical_radius).at(k)
}

/// The quadrature of `D_K`, tabulated once for all `K`.
struct DroppedFractions {
    /// Per node: `w (1-F)(1-a)/(1-F a)` (the weight of the total) and `F a`.
    nodes: Vec<(f64, f64)>,
    total: f64,
}

impl DroppedFractions {
    fn new(eta: f64, optical_radius: f64) -> Self {
        // 1. Integrate over x = cos(theta) in [0, 1], where sin th cos th dth = x dx. The integrand is
        //    concentrated near grazing (x -> 0, F -> 1) for large K, so the panels are graded toward 0.
        let mut edges = vec![0.0];
        edges.extend((-12..0).map(|e| 10f64.powi(e)));
        edges.extend((2..=10).map(|i| i as f64 / 10.0));
        let mut nodes = Vec::new();
        let mut total = 0.0;
        for pair in edges.windows(2) {
            for (x, w) in gauss_legendre_on(24, pair[0], pair[1]) {
                // 2. Fresnel at the external angle and the chord's transmittance a.
                let f = fresnel::reflectance_external(eta, x);
                let cos_t = (1.0 - (1.0 - x * x) / (eta * eta)).sqrt();
                let optical_chord = optical_radius * 2.0 * cos_t;
                let a = (-optical_chord).exp();
                let one_minus_a = -(-optical_chord).exp_m1();
                // 3. The power absorbed or scattered from all chords, per unit entry measure.
                let weight = w * x * (1.0 - f) * one_minus_a / (1.0 - f * a);
                total += weight;
                nodes.push((weight, f * a));
            }
        }
        Self { nodes, total }
    }

    fn at(&self, k: usize) -> f64 {
        if self.total <= 0.0 {
            return 0.0;
        }
        let kept_exponent = i32::try_from(k + 1).unwrap_or(i32::MAX);
        let dropped: f64 = self
            .nodes
            .iter()
            .map(|(w, fa)| w * fa.powi(kept_exponent))
            .sum();
        dropped / self.total
    }
}

/// A point `y` in the coordinates of its meridional plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Meridional {
    /// Height along the light axis, `z = (y - c) . l` (positive toward the light).
    pub z: f64,
    /// Distance from the light axis, `u > 0`.
    pub u: f64,
    /// Unit vector from the axis toward `y`, perpendicular to `l`.
    pub e_u: DVec3,
    /// Distance from the centre, `|y - c|`.
    pub rho: f64,
}

/// One beam ray through a point: its chord, direction, irradiance and path length from entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamRay {
    /// The chord `k` (number of internal reflections before reaching the point).
    pub k: usize,
    /// The signed angle of incidence `theta` of the ray (radians).
    pub theta: f64,
    /// Unit direction of travel `d_k` at the point.
    pub direction: DVec3,
    /// Irradiance on a plane perpendicular to `direction`, `E_k`.
    pub irradiance: f64,
    /// Path length inside the sphere from the entry point, `s`.
    pub path_length: f64,
}

/// A point of the beam sampled with a density proportional to the beam's fluence ([`Beam::sample_point`]):
/// the beam ray through it, and the density of the sample per unit volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamPoint {
    /// The point, inside the sphere.
    pub position: DVec3,
    /// The beam ray that was sampled: its chord, angle of incidence, direction of travel, irradiance at
    /// the point and path length from entry.
    pub ray: BeamRay,
    /// The density of this point per unit volume, by way of this ray ([`Beam::point_density`]).
    pub density: f64,
}

/// The grid of chord `k`: per node the coefficients of `h = u S + z C - Q` and `h' = u A - z B - P`, per
/// cell the bound `|h''| <= rho M_rho + M_0`.
#[derive(Debug, Clone)]
struct ChordTable {
    /// The first node, the spacing of the nodes.
    start: f64,
    step: f64,
    theta: Vec<f64>,
    nodes: Vec<Node>,
    cell_bound: Vec<(f64, f64)>,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    s: f64,
    c: f64,
    q: f64,
    a: f64,
    b: f64,
    p: f64,
}

/// The chord quantities at one `theta` that do not depend on the point.
#[derive(Debug, Clone, Copy)]
struct ChordPoint {
    theta: f64,
    sin_theta: f64,
    cos_theta: f64,
    sin_t: f64,
    cos_t: f64,
    /// `theta_t' = cos(theta) / (eta cos(theta_t))`.
    dtheta_t: f64,
    sin_psi: f64,
    cos_psi: f64,
    /// `psi_k' = 1 - (2k + 1) theta_t'`.
    dpsi: f64,
}

impl ChordPoint {
    /// Section 3 of the design note: refraction, the chord's angle `psi_k` and the derivatives.
    ///
    /// `psi_k = theta + (2k + 1) alpha` with `alpha = pi/2 - theta_t`, whose cosine and sine are
    /// `sin(theta_t)` and `cos(theta_t)`: so `exp(i psi_k) = exp(i theta) (sin theta_t + i cos theta_t)^(2k+1)`,
    /// one `sin_cos` and a square root instead of an arc sine and a second `sin_cos`.
    #[inline]
    fn new(theta: f64, eta: f64, k: usize) -> Self {
        let (sin_theta, cos_theta) = theta.sin_cos();
        let sin_t = sin_theta / eta;
        // |sin_t| <= 1/eta <= 1: the square root's argument is >= 0 (>= 1 - 1/eta^2 for eta >= 1).
        let cos_t = (1.0 - sin_t * sin_t).sqrt();
        let (cos_alpha_n, sin_alpha_n) = complex_power((sin_t, cos_t), 2 * k + 1);
        let cos_psi = cos_theta * cos_alpha_n - sin_theta * sin_alpha_n;
        let sin_psi = sin_theta * cos_alpha_n + cos_theta * sin_alpha_n;
        let order = k as f64 + 0.5;
        let dtheta_t = cos_theta / (eta * cos_t);
        Self {
            theta,
            sin_theta,
            cos_theta,
            sin_t,
            cos_t,
            dtheta_t,
            sin_psi,
            cos_psi,
            dpsi: 1.0 - 2.0 * order * dtheta_t,
        }
    }

    #[inline]
    fn h(&self, radius: f64, u: f64, z: f64) -> f64 {
        u * self.sin_psi + z * self.cos_psi - radius * self.sin_t
    }

    #[inline]
    fn dh(&self, radius: f64, u: f64, z: f64) -> f64 {
        (u * self.cos_psi - z * self.sin_psi) * self.dpsi - radius * self.cos_t * self.dtheta_t
    }

    /// `(sqrt(psi''^2 + psi'^4), |Q''|)` with `Q = R sin(theta_t)`: `|h''| <= rho` times the first plus
    /// the second (Cauchy-Schwarz on `u S'' + z C''`, where `S''^2 + C''^2 = psi''^2 + psi'^4`).
    fn second_derivative_bound(&self, radius: f64, eta: f64, k: usize) -> (f64, f64) {
        // theta_t'' = (cos theta sin theta_t theta_t' - sin theta cos theta_t) / (eta cos^2 theta_t).
        let d2theta_t = (self.cos_theta * self.sin_t * self.dtheta_t - self.sin_theta * self.cos_t)
            / (eta * self.cos_t * self.cos_t);
        let d2psi = -(2.0 * k as f64 + 1.0) * d2theta_t;
        let d2q = radius * (self.cos_t * d2theta_t - self.sin_t * self.dtheta_t * self.dtheta_t);
        ((d2psi * d2psi + self.dpsi.powi(4)).sqrt(), d2q.abs())
    }
}

/// The unscattered light of a directional light inside the sphere (see the module documentation).
#[derive(Debug, Clone)]
pub struct Beam {
    center: DVec3,
    radius: f64,
    /// `l`: unit vector toward the light.
    light: DVec3,
    irradiance: f64,
    eta: f64,
    sigma_t: f64,
    truncation: Truncation,
    tables: Vec<ChordTable>,
}

impl Beam {
    /// The beam of a directional light of irradiance `irradiance` from the direction `light` (unit,
    /// toward the light) in a sphere of centre `center`, radius `radius`, relative index `eta >= 1` and
    /// extinction `sigma_t > 0`, with `K` chosen by [`Truncation::choose`].
    pub fn new(
        center: DVec3,
        radius: f64,
        light: DVec3,
        irradiance: f64,
        eta: f64,
        sigma_t: f64,
    ) -> Self {
        let truncation = Truncation::choose(eta, sigma_t * radius);
        Self::with_truncation(center, radius, light, irradiance, eta, sigma_t, truncation)
    }

    /// The same beam with a given truncation (for tests and studies of `K`).
    pub fn with_truncation(
        center: DVec3,
        radius: f64,
        light: DVec3,
        irradiance: f64,
        eta: f64,
        sigma_t: f64,
        truncation: Truncation,
    ) -> Self {
        debug_assert!(eta >= 1.0, "the beam geometry assumes eta >= 1");
        let tables = if eta == 1.0 {
            Vec::new()
        } else {
            (0..=truncation.k)
                .map(|k| ChordTable::new(radius, eta, k))
                .collect()
        };
        Self {
            center,
            radius,
            light,
            irradiance,
            eta,
            sigma_t,
            truncation,
            tables,
        }
    }

    /// The truncation: chords `0..=K` are kept.
    pub fn truncation(&self) -> Truncation {
        self.truncation
    }

    /// The extinction coefficient `sigma_t`.
    pub fn sigma_t(&self) -> f64 {
        self.sigma_t
    }

    /// The shortest possible chord length, `2 R cos(theta_c)` (0 for `eta = 1`).
    pub fn shortest_chord(&self) -> f64 {
        2.0 * self.radius * (1.0 - 1.0 / (self.eta * self.eta)).sqrt()
    }

    /// The meridional coordinates of `y`, or `None` on the light axis (`u < 1e-12 R`).
    #[inline]
    pub fn meridional(&self, y: DVec3) -> Option<Meridional> {
        let r = y - self.center;
        let z = r.dot(self.light);
        let w = r - z * self.light;
        let u = w.length();
        if u < AXIS_EPSILON * self.radius {
            return None;
        }
        Some(Meridional {
            z,
            u,
            e_u: w / u,
            rho: r.length(),
        })
    }

    /// A lower bound on the path length from entry of chord `k` to the point `m`: `k` chords of at least
    /// `2 R cos(theta_c)` each, plus the distance from `m` to the lit hemisphere (`k = 0`) or to the
    /// surface (`k >= 1`).
    #[inline]
    pub fn shortest_path(&self, m: &Meridional, k: usize) -> f64 {
        // The point is inside, so R - rho >= 0 up to rounding; a rounding error below 0 means 0.
        let to_surface = (self.radius - m.rho).max(0.0);
        if k == 0 {
            if m.z >= 0.0 {
                to_surface
            } else {
                // Nearest point of the closed lit hemisphere: on its rim circle.
                ((self.radius - m.u).powi(2) + m.z * m.z).sqrt()
            }
        } else {
            k as f64 * self.shortest_chord() + to_surface
        }
    }

    /// Call `f` with every ray of chord `k <= K` through the interior point `m` (nothing for `k > K`).
    pub fn for_each_ray(&self, m: &Meridional, k: usize, mut f: impl FnMut(BeamRay)) {
        if k > self.truncation.k {
            return;
        }
        if self.eta == 1.0 {
            // 1. Index-matched: the straight beam, sin(theta) = u / R, s = sqrt(R^2 - u^2) - z.
            // A point a rounding error outside the sphere (u > R, or s < 0 at the lit surface) is on its
            // surface: the three clamps below only guard rounding.
            let depth = (self.radius * self.radius - m.u * m.u).max(0.0).sqrt();
            let s = (depth - m.z).max(0.0);
            f(BeamRay {
                k: 0,
                theta: (m.u / self.radius).min(1.0).asin(),
                direction: -self.light,
                irradiance: self.irradiance * (-self.sigma_t * s).exp(),
                path_length: s,
            });
            return;
        }
        let table = &self.tables[k];
        let (u, z) = (m.u, m.z);
        // 2. Only rays with R |sin theta_t| <= rho can pass through the point (the chord's distance from
        //    the centre), so only |theta| <= asin(eta rho / R) is scanned.
        let cells = table.cell_bound.len();
        // For rho >= R / eta every theta can reach the point (the cap at 1); the cell range is clamped to
        // the grid, whose ends stop short of grazing incidence.
        let theta_max = (self.eta * m.rho / self.radius).min(1.0).asin();
        let first = ((-theta_max - table.start) / table.step).floor().max(0.0) as usize;
        let last = (((theta_max - table.start) / table.step).ceil().max(0.0) as usize).min(cells);
        // 3. Brackets on the grid: h and h' at the nodes, two multiply-adds each. A cell whose ends have
        //    the same sign is free of roots if |h| >= |h(end)| - |h'(end)| w/2 - max|h''| w^2/8 > 0 from
        //    the nearer end; the others go to the careful isolation.
        let half = 0.5 * table.step;
        let value = |n: &Node| (u * n.s + z * n.c - n.q, u * n.a - z * n.b - n.p);
        let mut left = value(&table.nodes[first]);
        for cell in first..last {
            let right = value(&table.nodes[cell + 1]);
            let (m_rho, m_0) = table.cell_bound[cell];
            let bound = m.rho * m_rho + m_0;
            let clear = (left.0.abs() - left.1.abs() * half)
                .min(right.0.abs() - right.1.abs() * half)
                - 0.5 * bound * half * half;
            if (left.0 < 0.0) != (right.0 < 0.0) || clear <= 0.0 {
                // 4. Isolate the roots in the cell (pair detection by the bound on h''), refine them.
                let cell_ends = [
                    (table.theta[cell], left.0, left.1),
                    (table.theta[cell + 1], right.0, right.1),
                ];
                self.isolate(k, m, cell_ends, bound, 0, &mut f);
            }
            left = right;
        }
    }

    /// The share `Z(theta)` of the power entering at the angle of incidence `theta` that interacts (is
    /// absorbed or scattered) on the kept chords `0..=K`:
    /// `(1 - F)(1 - a)(1 - (F a)^(K+1)) / (1 - F a)`, `a = exp(-sigma_t 2 R cos(theta_t))`.
    fn interacting(&self, f: f64, a: f64) -> f64 {
        let fa = f * a;
        let kept = i32::try_from(self.truncation.k + 1).unwrap_or(i32::MAX);
        (1.0 - f) * (1.0 - a) * (1.0 - fa.powi(kept)) / (1.0 - fa)
    }

    /// The volume density at a point of the beam ray `ray` through it with which [`Beam::sample_point`]
    /// samples that point by way of that ray: `sigma_t E_ray / (pi R^2 E0 Z(theta))`, proportional to the
    /// ray's irradiance there (so that a score divided by it carries no caustic's spike). 0 at
    /// `eta = 1` (no samples are made there).
    pub fn point_density(&self, ray: &BeamRay) -> f64 {
        if self.eta == 1.0 {
            return 0.0;
        }
        let cos_theta = ray.theta.cos();
        let (f, a) = self.fresnel_and_chord_transmittance(cos_theta);
        let z = self.interacting(f, a);
        if z <= 0.0 {
            return 0.0;
        }
        self.sigma_t * ray.irradiance
            / (std::f64::consts::PI * self.radius * self.radius * self.irradiance * z)
    }

    /// `(F, a)` at the incidence cosine `cos_theta`: the reflectance and a chord's transmittance
    /// `exp(-sigma_t 2 R cos(theta_t))`.
    fn fresnel_and_chord_transmittance(&self, cos_theta: f64) -> (f64, f64) {
        let f = fresnel::reflectance_external(self.eta, cos_theta);
        let sin2_t = (1.0 - cos_theta * cos_theta) / (self.eta * self.eta);
        // sin^2(theta_t) <= 1 / eta^2 < 1 for eta > 1; the clamp only guards rounding.
        let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
        (f, (-self.sigma_t * 2.0 * self.radius * cos_t).exp())
    }

    /// A point of the kept chords sampled with a density proportional to the beam's interaction rate
    /// from four uniform numbers: the point of entry uniform over the sphere's disk seen from the light,
    /// the chord `k <= K` with probability proportional to `(F a)^k`, and the distance along it from the
    /// exponential `sigma_t exp(-sigma_t t)` truncated to the chord. `None` at `eta = 1`, or where the
    /// ray carries no light (grazing incidence, a point on a fold).
    pub fn sample_point(&self, xi: [f64; 4]) -> Option<BeamPoint> {
        if self.eta == 1.0 {
            return None;
        }
        let (radius, eta, sigma_t) = (self.radius, self.eta, self.sigma_t);
        // 1. The point of entry: impact parameter b = R sin(theta) uniform over the disk.
        let sin_theta = xi[0].sqrt();
        let cos_theta = (1.0 - sin_theta * sin_theta).sqrt();
        let (sin_phi, cos_phi) = (2.0 * std::f64::consts::PI * xi[1]).sin_cos();
        let (f, a) = self.fresnel_and_chord_transmittance(cos_theta);
        if f >= 1.0 || a >= 1.0 {
            return None;
        }
        // 2. The chord: P(k) proportional to (F a)^k for k <= K, by inversion of the truncated
        //    geometric distribution.
        let fa = f * a;
        let kept = (self.truncation.k + 1) as f64;
        let tail = 1.0 - xi[2] * (1.0 - fa.powf(kept));
        let k = if fa > 0.0 {
            ((tail.ln() / fa.ln()).floor() as usize).min(self.truncation.k)
        } else {
            0
        };
        // 3. The distance into chord k, from the exponential truncated to the chord's length.
        let theta = sin_theta.asin();
        let p = ChordPoint::new(theta, eta, k);
        let chord = 2.0 * radius * p.cos_t;
        let t = (-(-xi[3] * (-(-sigma_t * chord).exp_m1())).ln_1p() / sigma_t).min(chord);
        let s = k as f64 * chord + t;
        // 4. The point in its meridional plane (e, l): the chord's foot R sin(theta_t) (sin psi, cos psi)
        //    plus the signed distance along d_k = (cos psi, -sin psi) from it.
        let tau = t - 0.5 * chord;
        let u = radius * p.sin_t * p.sin_psi + tau * p.cos_psi;
        let z = radius * p.sin_t * p.cos_psi - tau * p.sin_psi;
        let (e1, e2) = self.light.any_orthonormal_pair();
        let e = cos_phi * e1 + sin_phi * e2;
        let dh = p.dh(radius, u, z).abs();
        if dh == 0.0 || !dh.is_finite() || u == 0.0 {
            return None;
        }
        // 5. The ray's irradiance there (the tube of rays, as in Beam::ray) and the density.
        let power = (1.0 - f) * f.powi(k as i32) * (-sigma_t * s).exp();
        let jacobian = radius * radius * sin_theta * cos_theta / (u.abs() * dh);
        let ray = BeamRay {
            k,
            theta,
            direction: p.cos_psi * e - p.sin_psi * self.light,
            irradiance: self.irradiance * power * jacobian,
            path_length: s,
        };
        let density = self.point_density(&ray);
        (density > 0.0 && density.is_finite()).then_some(BeamPoint {
            position: self.center + u * e + z * self.light,
            ray,
            density,
        })
    }

    /// Every ray of every kept chord through `y` (for tests and diagnostics; allocates).
    pub fn rays_through(&self, y: DVec3) -> Vec<BeamRay> {
        let mut rays = Vec::new();
        if let Some(m) = self.meridional(y) {
            for k in 0..=self.truncation.k {
                self.for_each_ray(&m, k, |r| rays.push(r));
            }
        }
        rays
    }

    /// The roots of `h_k` in the cell `[a, b]` (ends `(theta, h, h')`), given `|h''| <= bound` there.
    fn isolate(
        &self,
        k: usize,
        m: &Meridional,
        ends: [(f64, f64, f64); 2],
        bound: f64,
        depth: u32,
        f: &mut impl FnMut(BeamRay),
    ) {
        let [(a, ha, da), (b, hb, db)] = ends;
        let width = b - a;
        if (ha < 0.0) != (hb < 0.0) {
            // A sign change. If h' keeps one sign over the cell, the root is unique: the lower bound of
            // s h' (s the sign of h' at the ends) from the two tangent cones, at their crossing.
            let s = if da < 0.0 { -1.0 } else { 1.0 };
            let monotone = da * db > 0.0 && cone_minimum(s * da, s * db, bound, width) > 0.0;
            if monotone || depth >= MAX_DEPTH {
                if let Some(ray) = self.refine(k, m, (a, ha, da), (b, hb, db)) {
                    f(ray);
                }
                return;
            }
        } else {
            // No sign change: the cell is free of roots if the lower bound of |h| over it is positive.
            let s = if ha < 0.0 { -1.0 } else { 1.0 };
            if parabola_minimum(s * ha, s * da, s * hb, s * db, bound, width) > 0.0
                || depth >= MAX_DEPTH
            {
                return;
            }
        }
        // Split the cell at its midpoint and look again.
        let mid = 0.5 * (a + b);
        let p = ChordPoint::new(mid, self.eta, k);
        let middle = (mid, p.h(self.radius, m.u, m.z), p.dh(self.radius, m.u, m.z));
        self.isolate(k, m, [ends[0], middle], bound, depth + 1, f);
        self.isolate(k, m, [middle, ends[1]], bound, depth + 1, f);
    }

    /// Refine a bracket `[a, b]` (ends `(theta, h, h')`, `h(a) h(b) <= 0`) by Newton's method
    /// safeguarded with bisection, and evaluate the ray there (section 4 of the design note).
    fn refine(
        &self,
        k: usize,
        m: &Meridional,
        (mut a, mut ha, da): (f64, f64, f64),
        (mut b, hb, db): (f64, f64, f64),
    ) -> Option<BeamRay> {
        let (radius, eta, u, z) = (self.radius, self.eta, m.u, m.z);
        // 1. Start at the root of the cubic Hermite interpolant of the ends (a few Newton steps on the
        //    polynomial, from the secant point): within ~w^4 of the root, so one or two steps on h remain.
        let mut theta = hermite_root(a, ha, da, b, hb, db);
        let mut p = ChordPoint::new(theta, eta, k);
        for _ in 0..100 {
            let h = p.h(radius, u, z);
            if h == 0.0 {
                break;
            }
            // 2. Keep the bracket around the root.
            if (h < 0.0) == (ha < 0.0) {
                (a, ha) = (theta, h);
            } else {
                b = theta;
            }
            // 3. Newton step, or bisection when it would leave the bracket.
            let dh = p.dh(radius, u, z);
            let mut next = theta - h / dh;
            if !(next > a && next < b) {
                next = 0.5 * (a + b);
            }
            let step = (next - theta).abs();
            if step < THETA_TOLERANCE {
                // The current point is within the tolerance of the root: evaluate the ray there.
                break;
            }
            theta = next;
            p = ChordPoint::new(theta, eta, k);
            if b - a < THETA_TOLERANCE {
                break;
            }
        }
        self.ray(k, m, &p)
    }

    /// The beam ray of chord `k` at the root `p` of `h_k`: `E_k`, `s` and `d_k`.
    fn ray(&self, k: usize, m: &Meridional, p: &ChordPoint) -> Option<BeamRay> {
        let (radius, u, z) = (self.radius, m.u, m.z);
        let dh = p.dh(radius, u, z).abs();
        // A root exactly on a fold caustic (h = h' = 0) has infinite irradiance on a set of measure 0.
        if dh == 0.0 || !dh.is_finite() {
            return None;
        }
        // 1. Fresnel at entry; every internal reflection has the same reflectance.
        let f = fresnel::reflectance_external(self.eta, p.cos_theta);
        // 2. The path length from the entry point: k + 1/2 chords plus the position along chord k.
        let s = (2.0 * k as f64 + 1.0) * radius * p.cos_t + u * p.cos_psi - z * p.sin_psi;
        // 3. The Jacobian: power of the tube of rays over its cross-section at the point.
        let power = (1.0 - f) * f.powi(k as i32) * (-self.sigma_t * s).exp();
        let jacobian = radius * radius * p.sin_theta.abs() * p.cos_theta / (u * dh);
        Some(BeamRay {
            k,
            theta: p.theta,
            direction: p.cos_psi * m.e_u - p.sin_psi * self.light,
            irradiance: self.irradiance * power * jacobian,
            path_length: s,
        })
    }
}

impl ChordTable {
    fn new(radius: f64, eta: f64, k: usize) -> Self {
        let cells = CELLS_PER_ORDER * (k + 1);
        let (lo, hi) = (-FRAC_PI_2 + GRAZING_MARGIN, FRAC_PI_2 - GRAZING_MARGIN);
        let node_theta = |g: usize| lo + (hi - lo) * g as f64 / cells as f64;
        let theta: Vec<f64> = (0..=cells).map(node_theta).collect();
        let step = (hi - lo) / cells as f64;
        // 1. Per node: h = u S + z C - Q, h' = u (C psi') - z (S psi') - R cos(theta_t) theta_t'.
        let nodes = theta
            .iter()
            .map(|&t| {
                let p = ChordPoint::new(t, eta, k);
                Node {
                    s: p.sin_psi,
                    c: p.cos_psi,
                    q: radius * p.sin_t,
                    a: p.cos_psi * p.dpsi,
                    b: p.sin_psi * p.dpsi,
                    p: radius * p.cos_t * p.dtheta_t,
                }
            })
            .collect();
        // 2. Per cell: the largest second-derivative bound over sub-samples, with a safety factor.
        let cell_bound = (0..cells)
            .map(|cell| {
                let (a, b) = (theta[cell], theta[cell + 1]);
                let (mut m_rho, mut m_0) = (0.0f64, 0.0f64);
                for j in 0..=BOUND_SAMPLES {
                    let t = a + (b - a) * j as f64 / BOUND_SAMPLES as f64;
                    let (r, q) = ChordPoint::new(t, eta, k).second_derivative_bound(radius, eta, k);
                    m_rho = m_rho.max(r);
                    m_0 = m_0.max(q);
                }
                (BOUND_SAFETY * m_rho, BOUND_SAFETY * m_0)
            })
            .collect();
        Self {
            start: lo,
            step,
            theta,
            nodes,
            cell_bound,
        }
    }
}

/// `(re, im)^n` for a complex number of modulus 1, by binary exponentiation.
#[inline]
fn complex_power(z: (f64, f64), mut n: usize) -> (f64, f64) {
    let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    let (mut result, mut base) = ((1.0, 0.0), z);
    while n > 0 {
        if n & 1 == 1 {
            result = mul(result, base);
        }
        base = mul(base, base);
        n >>= 1;
    }
    result
}

/// A root in `[a, b]` of the cubic Hermite interpolant of `(h, h')` at the ends, where `h(a) h(b) <= 0`:
/// Newton's method on the polynomial from the secant point, kept inside the bracket.
#[inline]
fn hermite_root(a: f64, ha: f64, da: f64, b: f64, hb: f64, db: f64) -> f64 {
    let w = b - a;
    if ha == hb {
        return 0.5 * (a + b);
    }
    // p(t) = h00 ha + h10 w da + h01 hb + h11 w db on t in [0, 1].
    let (ma, mb) = (w * da, w * db);
    let poly = |t: f64| {
        let t2 = t * t;
        let t3 = t2 * t;
        let value = (2.0 * t3 - 3.0 * t2 + 1.0) * ha
            + (t3 - 2.0 * t2 + t) * ma
            + (-2.0 * t3 + 3.0 * t2) * hb
            + (t3 - t2) * mb;
        let slope = (6.0 * t2 - 6.0 * t) * ha
            + (3.0 * t2 - 4.0 * t + 1.0) * ma
            + (-6.0 * t2 + 6.0 * t) * hb
            + (3.0 * t2 - 2.0 * t) * mb;
        (value, slope)
    };
    let mut t = ha / (ha - hb);
    for _ in 0..4 {
        let (v, s) = poly(t);
        if s == 0.0 {
            break;
        }
        // Stay inside the bracket: a step outside it means the cubic is a poor model there.
        let next = t - v / s;
        if !(0.0..=1.0).contains(&next) {
            break;
        }
        t = next;
    }
    a + t * w
}

/// A lower bound on `g` over `[0, w]` from `g(t) >= g0 - m t` and `g(t) >= g1 - m (w - t)`, where
/// `g0 = g(0)`, `g1 = g(w)` and `m` bounds `|g'|` (here `g = s h'` and `m` bounds `|h''|`).
#[inline]
fn cone_minimum(g0: f64, g1: f64, m: f64, w: f64) -> f64 {
    // The two cones cross where g0 - m t = g1 - m (w - t); the minimum of their maximum is there, or at
    // the nearer end of the cell.
    if m <= 0.0 {
        return g0.min(g1);
    }
    let t = ((g0 - g1 + m * w) / (2.0 * m)).clamp(0.0, w);
    (g0 - m * t).max(g1 - m * (w - t))
}

/// A lower bound on `h >= 0` at the ends over `[0, w]`, from the two concave parabolas
/// `h0 + d0 t - m t^2/2` and `h1 - d1 (w - t) - m (w - t)^2/2` (both below `h` when `|h''| <= m`),
/// split where their tangent lines cross.
#[inline]
fn parabola_minimum(h0: f64, d0: f64, h1: f64, d1: f64, m: f64, w: f64) -> f64 {
    let split = if d0 != d1 {
        ((h1 - d1 * w - h0) / (d0 - d1)).clamp(0.0, w)
    } else {
        0.5 * w
    };
    let left = h0 + d0 * split - 0.5 * m * split * split;
    let r = w - split;
    let right = h1 - d1 * r - 0.5 * m * r * r;
    // Each parabola is concave, so its minimum over its part is at an end of that part.
    h0.min(h1).min(left).min(right)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_closed_forms_of_psi_match_the_chord_construction() {
        // phi_j = theta + j (pi - 2 theta_t); chord k's normal angle is the mean of phi_k and phi_k+1.
        for &(theta, eta) in &[(0.3, 1.33), (-1.2, 1.5), (1.5, 1.1)] {
            for k in 0..4 {
                let p = ChordPoint::new(theta, eta, k);
                let theta_t = (theta.sin() / eta).asin();
                let step = PI - 2.0 * theta_t;
                let phi_k = theta + k as f64 * step;
                let phi_next = phi_k + step;
                let mid = 0.5 * (phi_k + phi_next);
                assert!((p.sin_psi - mid.sin()).abs() < 1e-14);
                assert!((p.cos_psi - mid.cos()).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn the_lower_bounds_hold_for_parabolas() {
        // h(t) = (t - 0.4)^2 - 0.01 on [0, 1]: roots at 0.3 and 0.5, |h''| = 2.
        let h = |t: f64| (t - 0.4) * (t - 0.4) - 0.01;
        let d = |t: f64| 2.0 * (t - 0.4);
        assert!(parabola_minimum(h(0.0), d(0.0), h(1.0), d(1.0), 2.0, 1.0) <= -0.01);
        // Shifted up by 0.02 it has no root, and a tight bound proves it on a small enough cell.
        let g = |t: f64| h(t) + 0.02;
        assert!(parabola_minimum(g(0.35), d(0.35), g(0.45), d(0.45), 2.0, 0.1) > 0.0);
        // h' = 2 (t - 0.4) is positive on [0.5, 0.6] and the cone bound shows it.
        assert!(cone_minimum(d(0.5), d(0.6), 2.0, 0.1) > 0.0);
        assert!(cone_minimum(d(0.3), d(0.5), 2.0, 0.2) <= 0.0);
    }
}
