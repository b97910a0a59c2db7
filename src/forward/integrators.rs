//! The sample sets of the three integrators of the image integral: `mc`, `qmc` and `quadrature`.
//!
//! Every integrator works in coordinates centred on the pixel's point of emergence `x_o`: a point of
//! incidence is `n_i = cos(theta) n_o + sin(theta) (cos(phi) t1 + sin(phi) t2)` on the sphere, at the
//! geodesic angle `theta` from `x_o` and the azimuth `phi`, with `dA = R^2 sin(theta) dtheta dphi`. Along
//! every azimuth the lit part of the sphere (`n_i . w_L > 0`) is one interval of `theta` with an end at 0
//! or at `pi`, found in closed form, so only the lit cap is ever sampled.
//!
//! The radial coordinate is mapped by [`RadialMap`], a two-scale map that puts the nodes (quadrature) or
//! the samples (mc, qmc) where the diffusion profile is: uniformly within about one mean free path of
//! `x_o`, logarithmically out to a few diffusion lengths `1 / sigma_tr`, and with a `1/theta^2` density
//! beyond. Its two scales come from a *reference material* fixed when the sample set is built, never from
//! the coefficients being evaluated: every sample set is independent of `sigma` (common random numbers),
//! so that the estimate is a smooth, deterministic function of `(sigma_a, sigma_s)` with exact derivatives.
//!
//! Each sample carries its weight `E T12 (n_i . w_L) dA / pdf`; the pixel value is then
//! `T21 sum_k weight_k S_d(x_i,k; x_o)`.

use crate::fresnel;
use crate::lanes::{Kernel, Lanes, Task, enter};
use crate::material::Coefficients;
use crate::models::refracted_direction;
use crate::numerics::gauss_legendre_on;
use crate::rng;
use crate::scalar::{Real, Vector};
use crate::scene::{Scene, Sphere, SurfaceView};
use glam::DVec3;
use rand::RngExt;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// The integrator of the image integral.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntegratorKind {
    /// The paper's estimator: independent random points (seeded), importance-sampled around `x_o`.
    Mc,
    /// Randomised quasi-Monte Carlo: the R2 low-discrepancy sequence with a random shift per pixel and
    /// batch, importance-sampled around `x_o`.
    Qmc,
    /// A deterministic product rule: the midpoint rule in azimuth and Gauss-Legendre in the mapped radial
    /// coordinate, split at the front-lit/back-lit switch of the directional dipole.
    Quadrature,
}

impl IntegratorKind {
    /// The default number of samples per pixel of a fixed rule (docs/benchmarks.md): the quadrature's
    /// fixed rule (its default is the error control), 1024 for qmc, 4096 for mc.
    pub fn default_samples(self) -> usize {
        match self {
            IntegratorKind::Quadrature => 256,
            IntegratorKind::Qmc => 1024,
            IntegratorKind::Mc => 4096,
        }
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            IntegratorKind::Mc => "mc",
            IntegratorKind::Qmc => "qmc",
            IntegratorKind::Quadrature => "quadrature",
        }
    }
}

impl std::fmt::Display for IntegratorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for IntegratorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mc" => Ok(IntegratorKind::Mc),
            "qmc" => Ok(IntegratorKind::Qmc),
            "quadrature" => Ok(IntegratorKind::Quadrature),
            other => Err(format!(
                "unknown integrator `{other}`: expected `mc`, `qmc` or `quadrature`"
            )),
        }
    }
}

/// One point of incidence of a pixel's integral.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The outward normal `n_i` at the point (the point is `center + R n_i`).
    pub ni: DVec3,
    /// `E T12 (n_i . w_L) dA / pdf`, divided by the number of samples for the Monte Carlo integrators.
    pub weight: f64,
}

/// The two-scale radial map `theta(v)` with density `1 / ((theta + a)(theta + b))` in `theta`:
/// `v = ln((theta + a) / (theta + b))`, `dtheta/dv = (theta + a)(theta + b) / (b - a)`.
///
/// `a` is the core scale (about one reduced mean free path, in radians of the sphere) and `b > a` the
/// tail scale (a few diffusion lengths `1 / sigma_tr`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialMap {
    /// Core scale (radians).
    pub a: f64,
    /// Tail scale (radians), `> a`.
    pub b: f64,
}

/// The core scale of the radial map, in reduced mean free paths `1 / sigma_t'`.
const CORE_MEAN_FREE_PATHS: f64 = 0.5;
/// The tail scale of the radial map, in diffusion lengths `1 / sigma_tr`.
const TAIL_DIFFUSION_LENGTHS: f64 = 2.0;

impl RadialMap {
    /// The map that follows the profile of the reference material on a sphere of radius `radius`.
    pub fn for_profile(reference: &Coefficients, radius: f64) -> Self {
        let a = CORE_MEAN_FREE_PATHS / reference.sigma_t_p / radius;
        // sigma_tr = 0 (no absorption): the profile has no exponential tail; the map is then
        // logarithmic out to pi. The tail scale is kept at least 2 a so that b - a is well conditioned.
        let tail = if reference.sigma_tr > 0.0 {
            TAIL_DIFFUSION_LENGTHS / reference.sigma_tr / radius
        } else {
            f64::INFINITY
        };
        let b = tail.clamp(2.0 * a, 1e3 * PI.max(a));
        Self { a, b }
    }

    /// `v(theta)`.
    #[inline]
    pub fn v(&self, theta: f64) -> f64 {
        ((theta + self.a) / (theta + self.b)).ln()
    }

    /// `theta(v)`, the inverse of [`RadialMap::v`], of one value or of lanes.
    #[inline(always)]
    pub fn theta<R: Real>(&self, v: R) -> R {
        // theta = (b e^v - a) / (1 - e^v), with 1 - e^v = -expm1(v) > 0 (v < 0 since b > a). Clamp:
        // rounding can give a value a hair below 0 at the start of the range.
        let (e, e_m1) = v.exp_and_exp_m1();
        ((e * self.b - self.a) / -e_m1).max(0.0)
    }

    /// `dtheta/dv` at `theta`, of one value or of lanes.
    #[inline(always)]
    pub fn jacobian<R: Real>(&self, theta: R) -> R {
        (theta + self.a) * (theta + self.b) / (self.b - self.a)
    }
}

/// The geometry of one computed pixel: its view, the frame at `x_o` and the Fresnel factor `T21`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelGeometry {
    /// Row-major index of the pixel in the image.
    pub index: usize,
    /// What the pixel's centre ray sees.
    pub view: SurfaceView,
    /// `T21 = 1 - F_r(n_o . w_o)`.
    pub t21: f64,
    /// First tangent at `x_o`.
    pub t1: DVec3,
    /// Second tangent at `x_o`.
    pub t2: DVec3,
}

impl PixelGeometry {
    /// The geometry of a pixel view.
    pub fn new(index: usize, view: SurfaceView, eta: f64) -> Self {
        let (t1, t2) = view.no.any_orthonormal_pair();
        Self {
            index,
            view,
            t21: fresnel::transmittance_external(eta, view.no.dot(view.wo)),
            t1,
            t2,
        }
    }

    /// The unit tangent at `x_o` toward the azimuth `phi`.
    #[inline]
    fn tangent(&self, phi: f64) -> DVec3 {
        let (s, c) = phi.sin_cos();
        c * self.t1 + s * self.t2
    }
}

/// What the integrators need of the scene and the settings, shared by every pixel.
#[derive(Debug, Clone)]
pub struct SamplingContext {
    /// The sphere's centre (mm).
    pub center: DVec3,
    /// The sphere's radius (mm).
    pub radius: f64,
    /// Unit vector toward the light.
    pub w_l: DVec3,
    /// Irradiance of the light.
    pub irradiance: f64,
    /// Relative index of refraction.
    pub eta: f64,
    /// The radial map.
    pub map: RadialMap,
    /// Integrate only the lit cap (the default); otherwise the whole sphere, with the unlit part zero.
    pub lit_cap_only: bool,
    /// Split the quadrature at the directional dipole's front-lit/back-lit switch.
    pub split_at_switch: bool,
    /// How the radial nodes are placed: one at a time, or in lanes ([`crate::forward::IntegratorConfig::kernel`]).
    pub kernel: Kernel,
    /// Split every piece of a lit interval into parts that grow with the rule (`subdivided`): set
    /// under error control, whose levels must keep refining every piece; the fixed rules keep their
    /// pieces (and their values).
    pub subdivide_pieces: bool,
}

/// One azimuth of a pixel's quadrature: its tangent direction, its weight and the pieces of its lit
/// interval (the ends and the switch points between, in increasing order; empty when nothing is lit).
/// Independent of the material.
#[derive(Debug, Clone, PartialEq)]
pub struct Azimuth {
    /// The unit tangent at `x_o` along the azimuth.
    pub t: DVec3,
    /// The azimuth's quadrature weight (radians).
    pub d_phi: f64,
    /// The edges of the pieces of the lit interval (polar angles from `n_o`, radians).
    pub edges: Vec<f64>,
}

impl SamplingContext {
    /// The context of a scene with a directional light, whose body is `sphere`.
    pub fn new(
        scene: &Scene,
        sphere: &Sphere,
        w_l: DVec3,
        irradiance: f64,
        map: RadialMap,
    ) -> Self {
        Self {
            center: sphere.center,
            radius: sphere.radius,
            w_l,
            irradiance,
            eta: scene.eta,
            map,
            lit_cap_only: true,
            split_at_switch: true,
            kernel: Kernel::best(),
            subdivide_pieces: false,
        }
    }

    /// The lit interval `[theta_lo, theta_hi]` along the tangent `t` (empty when `lo >= hi`).
    ///
    /// `n_i . w_L = A cos(theta) + B sin(theta)` with `A = n_o . w_L`, `B = t . w_L` has one root in
    /// `[0, pi)`; the lit side is the one that contains `theta = 0` when `A > 0`, `theta = pi` when
    /// `A < 0`.
    fn lit_interval(&self, no: DVec3, t: DVec3) -> (f64, f64) {
        if !self.lit_cap_only {
            return (0.0, PI);
        }
        let (a, b) = (no.dot(self.w_l), t.dot(self.w_l));
        if a >= 0.0 {
            (0.0, a.atan2(-b))
        } else {
            ((-a).atan2(b), PI)
        }
    }

    /// The point and normal at `(theta, phi)` and the sample weight for the area density `pdf_area`
    /// (per unit of `theta phi`, i.e. the weight is `E T12 cos R^2 sin(theta) / pdf`).
    #[inline]
    fn sample(&self, px: &PixelGeometry, t: DVec3, theta: f64, density: f64) -> Sample {
        let (s, c) = theta.sin_cos();
        // Normalised: rounding in the rotation would otherwise accumulate off the unit sphere.
        let ni = (c * px.view.no + s * t).normalize();
        // Clamp: the unlit part (only reached when integrating the whole sphere) contributes 0.
        let cos_i = ni.dot(self.w_l).max(0.0);
        let t12 = fresnel::transmittance_external(self.eta, cos_i);
        let weight = self.irradiance * t12 * cos_i * self.radius * self.radius * s / density;
        Sample { ni, weight }
    }

    /// `n_o . w12(n_i)` at `theta` along `t` (of one angle or lanes of them): its sign is that of
    /// `-mu0`, the front-lit/back-lit switch of the directional dipole.
    #[inline(always)]
    fn switch_function<R: Real>(&self, no: R::Vec3, t: R::Vec3, theta: R) -> R {
        let (s, c) = theta.sin_cos();
        let ni = no * c + t * s;
        no.dot(refracted_direction(ni, R::Vec3::splat(self.w_l), self.eta))
    }

    /// The part of `[lo, hi]` where the switch function can change sign: `|theta - pi/2| <= theta_c`.
    ///
    /// The refracted direction `w12` lies within the critical angle `theta_c = asin(1 / eta)` of `-n_i`
    /// (Snell's law, `eta > 1`; for `eta <= 1` any angle up to `pi/2`), and `-n_i` is at the angle
    /// `pi - theta` from `n_o`, so the angle between `n_o` and `w12` is within `theta_c` of
    /// `pi - theta`: `n_o . w12 < 0` wherever `theta < pi/2 - theta_c` and `> 0` wherever
    /// `theta > pi/2 + theta_c`. Empty (`lo >= hi`) when the window misses the interval.
    fn switch_window(&self, lo: f64, hi: f64) -> (f64, f64) {
        let theta_c = if self.eta > 1.0 {
            (1.0 / self.eta).asin()
        } else {
            FRAC_PI_2
        };
        // Widened by 1e-9 rad: the rounding of the switch function near the window's edges is far
        // below the margin that makes its sign certain there (|n_o . w12| ~ the distance in angle).
        let margin = 1e-9;
        (
            lo.max(FRAC_PI_2 - theta_c - margin),
            hi.min(FRAC_PI_2 + theta_c + margin),
        )
    }

    /// The switch function on a grid of [`SWITCH_GRID`] equal cells of `[lo, hi]` (the window of
    /// [`SamplingContext::switch_window`]): `(theta_k, g_k)` for `k = 0..=SWITCH_GRID`, `R::LANES`
    /// points at a time.
    #[inline(always)]
    fn switch_grid<R: Real>(
        &self,
        px: &PixelGeometry,
        t: DVec3,
        lo: f64,
        hi: f64,
    ) -> [(f64, f64); SWITCH_GRID + 1] {
        let (no, tv) = (R::Vec3::splat(px.view.no), R::Vec3::splat(t));
        let step = (hi - lo) / SWITCH_GRID as f64;
        let mut grid = [(0.0, 0.0); SWITCH_GRID + 1];
        for start in (0..=SWITCH_GRID).step_by(R::LANES) {
            let k = |i: usize| (start + i).min(SWITCH_GRID);
            // The last point is the end itself (not lo + SWITCH_GRID * step, which may round past it).
            let theta = R::from_lanes(|i| {
                if k(i) == SWITCH_GRID {
                    hi
                } else {
                    lo + step * k(i) as f64
                }
            });
            let g = self.switch_function(no, tv, theta);
            for i in 0..R::LANES.min(SWITCH_GRID + 1 - start) {
                grid[start + i] = (theta.at(i), g.at(i));
            }
        }
        grid
    }

    /// The breakpoints of the front-lit/back-lit switch in `(lo, hi)` along `t`, in increasing order,
    /// within the window where they can be ([`SamplingContext::switch_window`]): from their closed
    /// form for `eta > 1` ([`SamplingContext::switch_points_closed`]), else by the search of
    /// [`SamplingContext::switch_points_grid`].
    #[inline(always)]
    fn switch_points<R: Real>(&self, px: &PixelGeometry, t: DVec3, lo: f64, hi: f64) -> Vec<f64> {
        let (w_lo, w_hi) = self.switch_window(lo, hi);
        if w_lo >= w_hi {
            return Vec::new();
        }
        if self.eta > 1.0 {
            return self.switch_points_closed(px, t, (lo, hi), (w_lo, w_hi));
        }
        self.switch_points_grid::<R>(px, t, w_lo, w_hi)
    }

    /// The switch points in the window `[lo, hi]` by a search: the sign changes on the grid of
    /// [`SamplingContext::switch_grid`], each refined by [`SamplingContext::switch_root`] (for
    /// `eta <= 1`, where total internal reflection clamps `cos_t` and the closed form does not hold).
    #[inline(always)]
    fn switch_points_grid<R: Real>(
        &self,
        px: &PixelGeometry,
        t: DVec3,
        lo: f64,
        hi: f64,
    ) -> Vec<f64> {
        let grid = self.switch_grid::<R>(px, t, lo, hi);
        grid.windows(2)
            .filter(|w| (w[0].1 > 0.0) != (w[1].1 > 0.0))
            .map(|w| self.switch_root(px, t, w[0], w[1]))
            .collect()
    }

    /// The switch points for `eta > 1` from their closed form, each refined by a secant step in a
    /// bracket of two nanoradians around it.
    ///
    /// With `A = n_o . w_L`, `B = t . w_L`, `c = n_i . w_L = A cos(theta) + B sin(theta)` and
    /// `w12 = -w_L / eta - n_i (cos_t - c / eta)`, `cos_t = sqrt(1 - (1 - c^2) / eta^2)`, the switch
    /// function `n_o . w12` vanishes where `c cos(theta) - A = eta cos(theta) cos_t`; squared, that is
    ///
    /// ```text
    /// (2 A^2 + eta^2 - 1) cos(2 theta) + 2 A B sin(2 theta) = 1 - eta^2,
    /// ```
    ///
    /// whose solutions are `2 theta = atan2(Q, P) +- acos(S / hypot(P, Q))`: at most two in `[0, pi)`.
    /// Those that solve the square but not the equation (the other sign of the root) are dropped, and
    /// so is a root the switch function does not change sign across (a tangency, or two roots closer
    /// than the bracket: neither splits the integrand). The grid search this replaces evaluated the
    /// switch function at 17 points of the window and about 8 more per root, a sixth of a build under
    /// error control; this evaluates it twice per root, and the roots are the same to rounding
    /// (tested against the search and a bisection).
    fn switch_points_closed(
        &self,
        px: &PixelGeometry,
        t: DVec3,
        (lo, hi): (f64, f64),
        (w_lo, w_hi): (f64, f64),
    ) -> Vec<f64> {
        let no = px.view.no;
        let (a, b) = (no.dot(self.w_l), t.dot(self.w_l));
        let eta2 = self.eta * self.eta;
        let (p, q, s) = (2.0 * a * a + eta2 - 1.0, 2.0 * a * b, 1.0 - eta2);
        let r = p.hypot(q);
        // No root where the sinusoid's amplitude is below |S| (P = 2 A^2 + eta^2 - 1 > 0 for eta > 1,
        // so r > 0 unless the geometry is not finite).
        if r.is_nan() || s.abs() > r {
            return Vec::new();
        }
        let (alpha, beta) = (q.atan2(p), (s / r).clamp(-1.0, 1.0).acos());
        let mut candidates = [0.5 * (alpha + beta), 0.5 * (alpha - beta)].map(|x| x.rem_euclid(PI));
        candidates.sort_by(f64::total_cmp);
        let f = |theta: f64| self.switch_function::<f64>(no, t, theta);
        let mut out = Vec::with_capacity(2);
        for theta in candidates {
            if !(w_lo..=w_hi).contains(&theta) {
                continue;
            }
            // The root of the square that is not one of the equation: `c cos - A = -eta cos cos_t`.
            let (sin, cos) = theta.sin_cos();
            let c = a * cos + b * sin;
            let lhs = c * cos - a;
            let rhs = self.eta * cos * (1.0 - (1.0 - c * c) / eta2).max(0.0).sqrt();
            if (lhs - rhs).abs() > (lhs + rhs).abs() {
                continue;
            }
            // A bracket with a sign change: the closed form is accurate to rounding except near a
            // tangency (where acos is ill-conditioned), so the bracket widens until it finds one. In
            // the narrowest the switch function is linear to far below its rounding, and one secant
            // step is the root; a wider one is refined by the regula falsi.
            for delta in [1e-9, 1e-6, 1e-3] {
                let (x0, x1) = ((theta - delta).max(lo), (theta + delta).min(hi));
                let (f0, f1) = (f(x0), f(x1));
                if (f0 > 0.0) != (f1 > 0.0) {
                    let secant = (x0 * f1 - x1 * f0) / (f1 - f0);
                    let root = if delta == 1e-9 && secant > x0 && secant < x1 {
                        secant
                    } else {
                        self.switch_root(px, t, (x0, f0), (x1, f1))
                    };
                    // Both candidates can find the same root only where the bracket has widened.
                    if out.last().is_none_or(|&last: &f64| root - last > delta) {
                        out.push(root);
                    }
                    break;
                }
            }
        }
        out
    }

    /// The switch point in a cell `(a, b)` of the grid where the switch function changes sign (`f_a`,
    /// `f_b` its values at the ends), to the resolution of f64: the Illinois variant of regula falsi,
    /// which converges superlinearly on the smooth switch function (about 6 to 10 evaluations where a
    /// bisection needs 60; the search for the switch points was most of the cost of building a sample
    /// set), with a bisection step wherever the secant point falls outside the bracket.
    fn switch_root(&self, px: &PixelGeometry, t: DVec3, lo: (f64, f64), hi: (f64, f64)) -> f64 {
        let ((mut a, mut f_a), (mut b, mut f_b)) = (lo, hi);
        // Which end was kept by the last step (+1: a, -1: b), for the Illinois halving.
        let mut kept = 0;
        // At most 100 steps: the bisection fallback alone halves the bracket to f64 resolution in 60.
        for _ in 0..100 {
            if b - a <= 4.0 * f64::EPSILON * a.abs().max(b.abs()) {
                break;
            }
            let secant = (a * f_b - b * f_a) / (f_b - f_a);
            // Safeguard: rounding (or an end value of exactly 0) can put the secant point on or outside
            // the bracket; bisect there.
            let m = if secant > a && secant < b {
                secant
            } else {
                0.5 * (a + b)
            };
            let f_m = self.switch_function::<f64>(px.view.no, t, m);
            if (f_m > 0.0) == (f_b > 0.0) {
                (b, f_b) = (m, f_m);
                if kept == 1 {
                    f_a *= 0.5;
                }
                kept = 1;
            } else {
                (a, f_a) = (m, f_m);
                if kept == -1 {
                    f_b *= 0.5;
                }
                kept = -1;
            }
        }
        0.5 * (a + b)
    }

    /// The quadrature samples of a pixel: about `n_phi` azimuths times `n_theta` radial nodes
    /// ([`SamplingContext::azimuths`], then [`SamplingContext::radial_quadrature`] on each).
    pub fn quadrature(
        &self,
        px: &PixelGeometry,
        n_phi: usize,
        n_theta: usize,
        rules: &GaussRules,
        out: &mut Vec<Sample>,
    ) {
        let azimuths = self.azimuths(px, n_phi, rules);
        self.radial_quadrature(px, &azimuths, n_theta, rules, out);
    }

    /// The azimuths of a pixel's quadrature and the pieces of their lit intervals, which do not depend on
    /// the material (only their radial nodes do, through the radial map).
    ///
    /// Azimuth: Gauss-Legendre on the two halves split at the directions along the terminator seen from
    /// `x_o` (`t . w_L = 0`): near the terminator the lit interval of an azimuth jumps from nearly
    /// nothing to nearly everything across them, which a periodic rule would resolve only slowly.
    /// The lit interval is split at the switch points of the directional dipole (from their closed
    /// form for `eta > 1`; for `eta <= 1` found on a grid of the window where they can be, with this
    /// context's [`Kernel`]: the grid's points one at a time or in lanes, the same to rounding), and
    /// under error control
    /// ([`SamplingContext::subdivide_pieces`]) every piece into `ceil(n_phi / 8)` equal parts
    /// (`subdivided`), so that every piece gets more radial nodes at every level.
    pub fn azimuths(&self, px: &PixelGeometry, n_phi: usize, rules: &GaussRules) -> Vec<Azimuth> {
        let task = AzimuthTask {
            ctx: self,
            px,
            n_phi,
            rules,
        };
        match self.kernel {
            Kernel::Scalar => task.find::<f64>(),
            Kernel::Lanes(isa) => {
                crate::with_width!(isa.width(), W => enter(isa, Wide::<W, _>(task)))
            }
        }
    }

    /// [`SamplingContext::azimuths`], the switch function's grid on `R`.
    #[inline(always)]
    fn azimuths_in<R: Real>(
        &self,
        px: &PixelGeometry,
        n_phi: usize,
        rules: &GaussRules,
    ) -> Vec<Azimuth> {
        // The azimuth of the light's projection on the tangent plane (0 when the light is along n_o).
        let phi0 = self.w_l.dot(px.t2).atan2(self.w_l.dot(px.t1));
        // The azimuths split evenly between the half toward the light and the half away from it (an
        // uneven split by the distance to the terminator was measured to be worse).
        let n_near = n_phi.div_ceil(2);
        let n_far = (n_phi - n_near).max(1);
        let mut out = Vec::with_capacity(n_near + n_far);
        for (center, n) in [(phi0, n_near), (phi0 + PI, n_far)] {
            for &(x, wx) in rules.rule(n.clamp(1, rules.max())) {
                let phi = center + 0.5 * PI * x;
                let t = px.tangent(phi);
                let d_phi = 0.5 * PI * wx;
                let (lo, hi) = self.lit_interval(px.view.no, t);
                let mut edges = Vec::new();
                if hi > lo {
                    edges.push(lo);
                    if self.split_at_switch {
                        edges.extend(self.switch_points::<R>(px, t, lo, hi));
                    }
                    edges.push(hi);
                    if self.subdivide_pieces {
                        edges = subdivided(&edges, n_phi.div_ceil(PIECE_DIVISOR));
                    }
                }
                out.push(Azimuth { t, d_phi, edges });
            }
        }
        out
    }

    /// The radial nodes of the azimuths of one pixel: Gauss-Legendre in the mapped coordinate of every
    /// piece of each azimuth's lit interval, with this context's [`Kernel`] (one node at a time, or
    /// [`Real::LANES`] nodes at once on lanes; the same nodes and weights to rounding).
    pub fn radial_quadrature(
        &self,
        px: &PixelGeometry,
        azimuths: &[Azimuth],
        n_theta: usize,
        rules: &GaussRules,
        out: &mut Vec<Sample>,
    ) {
        let nodes = RadialNodes {
            ctx: self,
            px,
            azimuths,
            n_theta,
            rules,
            out,
        };
        match self.kernel {
            Kernel::Scalar => nodes.place::<f64>(),
            Kernel::Lanes(isa) => {
                crate::with_width!(isa.width(), W => enter(isa, Wide::<W, _>(nodes)))
            }
        }
    }

    /// The pieces of an azimuth's lit interval, in the radial map's coordinate: nodes in proportion to
    /// the mapped length of each piece, at least 2 per piece.
    fn pieces<'a>(
        &'a self,
        azimuth: &'a Azimuth,
        n_theta: usize,
        rules: &'a GaussRules,
    ) -> impl Iterator<Item = Piece> + 'a {
        let edges = &azimuth.edges;
        // The map starts at the near end of the lit interval: at x_o when it is lit, at the terminator
        // when x_o is in shadow (the profile peaks just inside the lit cap then).
        let origin = edges.first().copied().unwrap_or(0.0);
        let v = move |theta: f64| self.map.v(theta - origin);
        let v_total = match (edges.first(), edges.last()) {
            (Some(&lo), Some(&hi)) => v(hi) - v(lo),
            _ => 0.0,
        };
        edges.windows(2).map(move |w| {
            let (v0, v1) = (v(w[0]), v(w[1]));
            let n = ((n_theta as f64 * (v1 - v0) / v_total).round() as usize).clamp(2, rules.max());
            Piece {
                origin,
                half: 0.5 * (v1 - v0),
                mid: 0.5 * (v1 + v0),
                n,
            }
        })
    }

    /// The sample at the radial node `x` (Gauss weight `wx`) of `piece` along the tangent `t`, for `R`
    /// one node or lanes of nodes: `theta = origin + theta(mid + half x)` by the radial map
    /// ([`RadialMap::theta`]), density `1 / (d_phi half wx dtheta/dv)` per unit of `theta phi`, and the
    /// point and weight of [`SamplingContext::sample`].
    #[inline(always)]
    fn radial_node<R: Real>(
        &self,
        no: R::Vec3,
        t: R::Vec3,
        piece: &Piece,
        d_phi: f64,
        (x, wx): (R, R),
    ) -> (R::Vec3, R) {
        // 1. The map: u = theta(v) and dtheta/dv.
        let u = self.map.theta(x * piece.half + piece.mid);
        let density = (wx * (d_phi * piece.half) * self.map.jacobian(u)).recip();
        // 2. The point n_i, normalised (rounding in the rotation would accumulate off the sphere).
        let (s, c) = (u + piece.origin).sin_cos();
        let ni = no * c + t * s;
        let ni = ni * ni.length().recip();
        // 3. The weight E T12 cos R^2 sin(theta) / density. Clamp: the unlit part (only reached when
        //    integrating the whole sphere) contributes 0.
        let cos_i = ni.dot(R::Vec3::splat(self.w_l)).max(0.0);
        let t12 = fresnel::transmittance_external(self.eta, cos_i);
        let weight = t12 * self.irradiance * cos_i * self.radius * self.radius * s / density;
        (ni, weight)
    }
    /// One importance sample at the unit-square point `(u1, u2)`: `phi = 2 pi u1`, and `theta` with the
    /// map's density restricted to the lit interval of that azimuth. `scale` divides the weight (the
    /// number of samples of the estimate).
    fn importance(&self, px: &PixelGeometry, u1: f64, u2: f64, scale: f64) -> Sample {
        let phi = TAU * u1;
        let t = px.tangent(phi);
        let (lo, hi) = self.lit_interval(px.view.no, t);
        if hi <= lo {
            return Sample {
                ni: px.view.no,
                weight: 0.0,
            };
        }
        // The map starts at the near end of the lit interval, as for the quadrature.
        let (v0, v1) = (self.map.v(0.0), self.map.v(hi - lo));
        let u = self.map.theta(v0 + u2 * (v1 - v0)).clamp(0.0, hi - lo);
        let theta = lo + u;
        // pdf in (theta, phi): 1/(2 pi) * 1/((v1 - v0) dtheta/dv).
        let density = scale / (TAU * (v1 - v0) * self.map.jacobian(u));
        self.sample(px, t, theta, density)
    }

    /// `n` independent random samples of pixel `px` from the stream `(seed, pixel index)`.
    pub fn monte_carlo(&self, px: &PixelGeometry, n: usize, seed: u64, out: &mut Vec<Sample>) {
        let mut rng = rng::stream(seed, px.index as u64);
        for _ in 0..n {
            let (u1, u2): (f64, f64) = (rng.random(), rng.random());
            out.push(self.importance(px, u1, u2, n as f64));
        }
    }

    /// `batches` randomly shifted copies of the first `n / batches` points of the R2 sequence (Roberts
    /// 2018), each shift from the stream `(seed, pixel index, batch)`.
    pub fn quasi_monte_carlo(
        &self,
        px: &PixelGeometry,
        n: usize,
        batches: usize,
        seed: u64,
        out: &mut Vec<Sample>,
    ) {
        // The plastic number, the R2 sequence's generator: alpha = (1/p, 1/p^2).
        const P: f64 = 1.324_717_957_244_746;
        const ALPHA: (f64, f64) = (1.0 / P, 1.0 / (P * P));
        let per_batch = n / batches;
        for b in 0..batches {
            let mut rng = rng::stream2(seed, px.index as u64, b as u64);
            let (s1, s2): (f64, f64) = (rng.random(), rng.random());
            for j in 0..per_batch {
                let u1 = (s1 + ALPHA.0 * j as f64).fract();
                let u2 = (s2 + ALPHA.1 * j as f64).fract();
                out.push(self.importance(px, u1, u2, (per_batch * batches) as f64));
            }
        }
    }
}

/// Every piece of an azimuth's lit interval is split into `ceil(n_phi / PIECE_DIVISOR)` equal parts
/// ([`subdivided`]): 2 from 9 azimuths (the rule of 128 points) on, 16 at 128 azimuths (16384 points).
const PIECE_DIVISOR: usize = 8;

/// `edges` (the ends and switch points of a lit interval, increasing) with every piece split into `m`
/// equal parts in `theta`.
///
/// The radial nodes of a piece are in proportion to its share of the mapped length, at least 2: a
/// short piece (next to a switch point near an end, or far out where the map is compressed) keeps 2
/// nodes over many levels of the error control while the other pieces get the new ones, so successive
/// rules agree in it while it is unresolved (measured: the front-lit piece between the terminator and
/// the switch point of a back-lit sphere of `sigma_t' R = 0.011`, with the peak of `S_d` at the
/// switch, had 2 nodes in every rule from 128 to 4096 points per pixel, whose values agreed to 1e-3
/// while all were off by 42%). Split into `m` parts that grow with the level (2 at 128 or 256 points,
/// 16 at 16384), every piece gets at least `2 m` nodes, so the levels keep refining it. The parts
/// are equal in `theta`, not in the mapped coordinate, so that the pieces stay independent of the
/// material. Used under error control only ([`SamplingContext::subdivide_pieces`]): the fixed rules keep
/// their pieces and their values.
fn subdivided(edges: &[f64], m: usize) -> Vec<f64> {
    if m <= 1 {
        return edges.to_vec();
    }
    let mut out = Vec::with_capacity((edges.len() - 1) * m + 1);
    for w in edges.windows(2) {
        let (a, b) = (w[0], w[1]);
        out.extend((0..m).map(|k| a + (b - a) * k as f64 / m as f64));
    }
    out.extend(edges.last());
    out
}

/// The cells of the grid on which the switch points are searched, per lit interval: equal cells of
/// the window where they can be ([`SamplingContext::switch_window`]), at most `2 theta_c / 16` wide
/// (0.11 rad at eta = 1.33). The grid was 24 cells of the radial map over the whole lit interval,
/// which put most of them near `x_o`, where no switch can be (at R = 10 mm about 7 cells fell in the
/// window, at R = 100 mm about 2); both grids find every sign change of the test's 10496 azimuths
/// (`the_switch_points_match_a_bisection`), and the search costs two thirds of the evaluations.
const SWITCH_GRID: usize = 16;

/// One piece of an azimuth's lit interval in the radial map's coordinate: `n` Gauss-Legendre nodes at
/// `v = mid + half x`, polar angles `origin + theta(v)`.
#[derive(Debug, Clone, Copy)]
struct Piece {
    origin: f64,
    mid: f64,
    half: f64,
    n: usize,
}

/// The radial nodes of a pixel's azimuths, to be placed one at a time or in lanes.
struct RadialNodes<'a> {
    ctx: &'a SamplingContext,
    px: &'a PixelGeometry,
    azimuths: &'a [Azimuth],
    n_theta: usize,
    rules: &'a GaussRules,
    out: &'a mut Vec<Sample>,
}

impl RadialNodes<'_> {
    /// Place every node, `R::LANES` at a time (the last chunk of a piece padded with weight 0).
    #[inline(always)]
    fn place<R: Real>(self) {
        let ctx = self.ctx;
        let no = R::Vec3::splat(self.px.view.no);
        for azimuth in self.azimuths {
            let t = R::Vec3::splat(azimuth.t);
            for piece in ctx.pieces(azimuth, self.n_theta, self.rules) {
                let rule = self.rules.rule(piece.n);
                for start in (0..rule.len()).step_by(R::LANES) {
                    let node = |i: usize| rule.get(start + i).copied().unwrap_or((0.0, 0.0));
                    let xw = (R::from_lanes(|i| node(i).0), R::from_lanes(|i| node(i).1));
                    let (ni, weight) = ctx.radial_node(no, t, &piece, azimuth.d_phi, xw);
                    for i in 0..R::LANES.min(rule.len() - start) {
                        self.out.push(Sample {
                            ni: ni.at(i),
                            weight: weight.at(i),
                        });
                    }
                }
            }
        }
    }
}

/// The azimuths of a pixel, to be found with the switch function's grid one point at a time or in
/// lanes.
struct AzimuthTask<'a> {
    ctx: &'a SamplingContext,
    px: &'a PixelGeometry,
    n_phi: usize,
    rules: &'a GaussRules,
}

impl AzimuthTask<'_> {
    #[inline(always)]
    fn find<R: Real>(self) -> Vec<Azimuth> {
        self.ctx.azimuths_in::<R>(self.px, self.n_phi, self.rules)
    }
}

/// Work of the sample-set builders on lanes of any width.
trait OnLanes {
    type Output;
    fn on<R: Real>(self) -> Self::Output;
}

impl OnLanes for RadialNodes<'_> {
    type Output = ();
    #[inline(always)]
    fn on<R: Real>(self) {
        self.place::<R>();
    }
}

impl OnLanes for AzimuthTask<'_> {
    type Output = Vec<Azimuth>;
    #[inline(always)]
    fn on<R: Real>(self) -> Vec<Azimuth> {
        self.find::<R>()
    }
}

/// Work on `W` lanes, compiled for the instruction set of that width.
struct Wide<const W: usize, J>(J);

impl<const W: usize, J: OnLanes> Task for Wide<W, J> {
    type Output = J::Output;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> J::Output {
        self.0.on::<Lanes<W>>()
    }
}

/// Gauss-Legendre rules on `[-1, 1]` for every size up to a maximum.
///
/// The rules are shared by every forward model of the process (the sizes below 1024): each is
/// computed once, when first used, since Newton's method on `P_n` costs `O(n^2)` per rule and a build
/// under error control asks for sizes up to about 360 (computing them all at every build was 10% of
/// its time, measured 2026-12-18). Larger rules (a rule of more than about 10^5 points per pixel) are
/// computed by the forward model that needs them.
#[derive(Debug, Clone)]
pub struct GaussRules {
    max: usize,
    /// The rules of `SHARED_RULES..=max` points, in order (empty unless `max >= SHARED_RULES`).
    larger: std::sync::Arc<Vec<Vec<(f64, f64)>>>,
}

/// The sizes below which [`GaussRules`] are computed once per process.
const SHARED_RULES: usize = 1024;

/// The rules of `0..SHARED_RULES` points, each computed on first use.
static RULES: [std::sync::OnceLock<Vec<(f64, f64)>>; SHARED_RULES] =
    [const { std::sync::OnceLock::new() }; SHARED_RULES];

/// The `n`-point Gauss-Legendre rule on `[-1, 1]` as `(node, weight)` pairs.
fn gauss_rule(n: usize) -> Vec<(f64, f64)> {
    gauss_legendre_on(n, -1.0, 1.0)
}

impl GaussRules {
    /// Rules of 1 to `max` points.
    pub fn new(max: usize) -> Self {
        let larger = (SHARED_RULES..=max).map(gauss_rule).collect();
        Self {
            max,
            larger: std::sync::Arc::new(larger),
        }
    }

    /// The largest rule.
    pub fn max(&self) -> usize {
        self.max
    }

    /// The `n`-point rule.
    ///
    /// # Panics
    /// If `n > max`.
    pub fn rule(&self, n: usize) -> &[(f64, f64)] {
        assert!(
            n <= self.max,
            "a {n}-point rule of rules up to {}",
            self.max
        );
        match RULES.get(n) {
            Some(cell) => cell.get_or_init(|| gauss_rule(n)),
            None => &self.larger[n - SHARED_RULES],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;
    use crate::numerics::gauss_legendre;

    /// The shared rules and a forward model's own larger ones are the rules of `gauss_legendre`, on
    /// both sides of the size where the sharing ends, and every rule integrates 1 to 2.
    #[test]
    fn the_gauss_rules_are_gauss_legendre_on_both_sides_of_the_shared_sizes() {
        let rules = GaussRules::new(SHARED_RULES + 1);
        assert_eq!(rules.max(), SHARED_RULES + 1);
        for n in [
            1,
            2,
            7,
            64,
            SHARED_RULES - 1,
            SHARED_RULES,
            SHARED_RULES + 1,
        ] {
            let (x, w) = gauss_legendre(n);
            let expected: Vec<(f64, f64)> = x.into_iter().zip(w).collect();
            assert_eq!(rules.rule(n), expected.as_slice(), "{n} points");
            let total: f64 = rules.rule(n).iter().map(|(_, w)| w).sum();
            assert!(
                (total - 2.0).abs() < 1e-12,
                "{n} points: weights sum to {total}"
            );
        }
        // A second set of rules shares the first's (the same memory).
        let again = GaussRules::new(64);
        assert!(std::ptr::eq(again.rule(64), rules.rule(64)));
    }

    /// The switch points against a plain bisection to the resolution of f64 (60 halvings of the cell),
    /// over every pixel and 16 azimuths of the default scene at three radii: the same points to a few
    /// ulps, and the switch function changes sign across each; and as many as the sign changes on a
    /// grid of 4096 equal cells of the whole lit interval.
    #[test]
    fn the_switch_points_match_a_bisection() {
        let m = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
        let mut found = 0;
        for radius in [1.0, 10.0, 100.0] {
            let mut scene = crate::scene::Scene::paper_default(radius).unwrap();
            scene.camera.width = 32;
            scene.camera.height = 32;
            let (w_l, irradiance) = scene.directional_light().unwrap();
            let map = RadialMap::for_profile(&m.coefficients(), radius);
            let sphere = *scene.sphere("the test").unwrap();
            let ctx = SamplingContext::new(&scene, &sphere, w_l, irradiance, map);
            for index in 0..32 * 32 {
                let Some(view) = scene.pixel_view(index / 32, index % 32) else {
                    continue;
                };
                let px = PixelGeometry::new(index, view, scene.eta);
                for k in 0..16 {
                    let t = px.tangent(TAU * k as f64 / 16.0);
                    let (lo, hi) = ctx.lit_interval(px.view.no, t);
                    if hi <= lo {
                        continue;
                    }
                    let scalar = ctx.switch_points::<f64>(&px, t, lo, hi);
                    // Every sign change of the switch function over the whole lit interval, on a
                    // grid 256 times finer than the search's, is found (none outside the window).
                    let dense = 4096;
                    let sign = |k: usize| {
                        let theta = lo + (hi - lo) * k as f64 / dense as f64;
                        ctx.switch_function::<f64>(px.view.no, t, theta) > 0.0
                    };
                    let changes = (0..dense).filter(|&k| sign(k) != sign(k + 1)).count();
                    assert_eq!(
                        changes,
                        scalar.len(),
                        "R {radius} pixel {index} azimuth {k}: {scalar:?}"
                    );
                    // The search on a grid, one point at a time and on lanes, finds the same points
                    // as the closed form (to rounding).
                    let (w_lo, w_hi) = ctx.switch_window(lo, hi);
                    for searched in [
                        ctx.switch_points::<crate::lanes::Lanes<4>>(&px, t, lo, hi),
                        ctx.switch_points_grid::<f64>(&px, t, w_lo, w_hi),
                        ctx.switch_points_grid::<crate::lanes::Lanes<4>>(&px, t, w_lo, w_hi),
                    ] {
                        let searched = if w_lo < w_hi { searched } else { Vec::new() };
                        assert_eq!(scalar.len(), searched.len(), "{scalar:?} {searched:?}");
                        for (a, b) in scalar.iter().zip(&searched) {
                            assert!((a - b).abs() <= 1e-14, "{a} {b}");
                        }
                    }
                    for root in scalar {
                        // A bracket of the root, from the grid cell's side: bisect 60 times.
                        let f = |x: f64| ctx.switch_function::<f64>(px.view.no, t, x) > 0.0;
                        let width = 1e-6 * (hi - lo);
                        let (mut a, mut b) = ((root - width).max(lo), (root + width).min(hi));
                        assert_ne!(f(a), f(b), "R {radius} pixel {index} azimuth {k}");
                        let side = f(a);
                        for _ in 0..60 {
                            let mid = 0.5 * (a + b);
                            if f(mid) == side {
                                a = mid;
                            } else {
                                b = mid;
                            }
                        }
                        let bisected = 0.5 * (a + b);
                        assert!(
                            (root - bisected).abs() <= 1e-14 * root.abs().max(1e-3),
                            "R {radius} pixel {index} azimuth {k}: {root} vs {bisected}"
                        );
                        found += 1;
                    }
                }
            }
        }
        assert!(found > 100, "only {found} switch points");
    }

    #[test]
    fn the_radial_map_is_inverse_and_its_jacobian_is_exact() {
        let c = Material::new(0.01, 0.3, 0.0, 1.33).unwrap().coefficients();
        for radius in [1.0, 10.0, 100.0] {
            let map = RadialMap::for_profile(&c, radius);
            for theta in [0.0, 1e-6, 0.01, 0.3, 1.0, 3.0, PI] {
                let back = map.theta(map.v(theta));
                assert!(
                    (back - theta).abs() <= 1e-12 * theta.max(1e-3),
                    "{radius} {theta} {back}"
                );
                // A second-order forward difference: theta(v) is clamped at 0 below the start of the
                // range, which a central difference at small theta would cross.
                let h = 1e-6;
                let v = map.v(theta);
                let numeric = (-3.0 * map.theta(v) + 4.0 * map.theta(v + h)
                    - map.theta(v + 2.0 * h))
                    / (2.0 * h);
                let exact = map.jacobian(theta);
                assert!(
                    (numeric - exact).abs() < 1e-6 * exact,
                    "{radius} {theta}: {numeric} vs {exact}"
                );
            }
        }
    }
}
