//! Every estimate with an interval: the quadratic one from its standard error where the cost is
//! quadratic about the optimum, and a profile-likelihood (likelihood-ratio) interval or a one-sided
//! bound where it is not (docs/fitting.md, "Intervals").
//!
//! | case | interval | level |
//! |---|---|---|
//! | inside, `se(ln sigma) <= QUADRATIC_LIMIT` | `sigma exp(+- z se)`, `z = 1.96` | 95%, two-sided |
//! | inside, no standard error or a wide one | `{t : P(t) - P(t0) <= 3.84 s^2}` | 95%, likelihood ratio |
//! | at its lower limit | `[limit, t]` with `P(t) - P(t0) = 2.71 s^2` | 95%, one-sided upper bound |
//! | the other at its limit | the quadratic one, conditional on the other | 95% |
//!
//! `P(t)` is the profile of the cost: its minimum over the other coefficient (and every free exposure
//! and offset, which the problem profiles already) with coefficient `k` held at `ln sigma_k = t`;
//! `s^2` is the residual variance of the plain squared residuals (for a Monte Carlo model these include
//! its own noise, so that the threshold does too). For a Monte Carlo model each coefficient's
//! thresholds are also multiplied by a factor, `(A M A)_kk / (s^2 A_kk)` (at least 1), the sandwich's
//! variance over the one the cost's curvature implies (docs/fitting.md, "Intervals"): the profile runs
//! along one record, whose noise moves the whole valley of the cost and not the rise along it. A side
//! that reaches the range's limit ([`super::SIGMA_RANGE`]), or the edge of the region where the model is trusted, without the cost
//! rising that far is open: the interval is then a bound on the other side.

use super::joint::JointProblem;
use super::problem::{LeastSquares, ln_bounds};
use crate::image_model::ImageModel;

/// The coefficients' names, in the order of the fit's parameters.
pub const NAMES: [&str; 2] = ["sigma_a", "sigma_s"];

/// The widest standard error of `ln sigma` at which the quadratic interval is reported alone: at
/// 0.25 its 95% interval spans a factor `exp(2 x 1.96 x 0.25) = 2.7`, over which the cost of an image
/// is no longer quadratic in `ln sigma` (its curvature changes by tens of percent); above it the
/// profile-likelihood interval is computed too, and reported.
pub const QUADRATIC_LIMIT: f64 = 0.25;

/// The quantile of the standard normal distribution of a two-sided 95% interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// The 95% quantile of the chi-square distribution with one degree of freedom (`Z95^2`): the rise of
/// the profile cost, in units of `s^2`, at the ends of a two-sided 95% likelihood-ratio interval.
pub const CHI2_95: f64 = Z95 * Z95;

/// The 90% quantile of the chi-square distribution with one degree of freedom (`1.645^2`): the rise
/// at a one-sided 95% bound.
pub const CHI2_90: f64 = 2.705_543_454_095_404;

/// How close (in units of `s^2`) to its threshold the profile cost at an interval's end is: the
/// thresholds are 2.71 and 3.84 `s^2`, and where the profile is quadratic an error of `0.01 s^2`
/// moves the end by `0.01 / (2 x 1.96)` standard errors, 0.13% of the half-width.
const END_TOL: f64 = 1e-2;

/// How far (in units of `s^2`) the profile cost is minimised over the other coefficient: a tenth of
/// [`END_TOL`].
const MINIMUM_TOL: f64 = 1e-3;

/// What kind of interval an estimate has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IntervalKind {
    /// `sigma exp(+- 1.96 se(ln sigma))` from the standard error.
    Quadratic,
    /// The profile-likelihood interval (`lower` or `upper` absent where that side is open).
    Profile,
    /// A one-sided upper bound of a coefficient at its lower limit (`lower` absent).
    UpperBound,
}

/// The 95% interval of one coefficient (mm^-1), and what kind it is.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Interval {
    /// The kind.
    pub kind: IntervalKind,
    /// The coverage it claims (0.95).
    pub level: f64,
    /// Its lower end (mm^-1); absent where the interval is open below (it reaches the range's limit).
    pub lower: Option<f64>,
    /// Its upper end (mm^-1); absent where it is open above (the range's limit, or the edge of the
    /// region where the model is trusted).
    pub upper: Option<f64>,
    /// Why the interval is not the quadratic one, or what it is conditional on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Interval {
    /// The interval in words: `in [a, b]`, `below b`, `above a`.
    pub fn text(&self, digits: usize) -> String {
        let level = format!("{:.0}%", self.level * 100.0);
        match (self.lower, self.upper) {
            (Some(a), Some(b)) => format!("{level} in [{a:.digits$e}, {b:.digits$e}]"),
            (None, Some(b)) => format!("{level} below {b:.digits$e}"),
            (Some(a), None) => format!("{level} above {a:.digits$e}"),
            (None, None) => format!("{level} anywhere in the range"),
        }
    }
}

/// The interval of each coefficient at the optimum `p` of `problem`, whose standard errors of `ln
/// sigma` are `se_log` (infinite where undefined), whose coefficients at their lower limit are
/// `at_lower`, and whose profile thresholds are multiplied by `scale` (the module documentation).
pub(crate) fn intervals<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    se_log: [f64; 2],
    at_lower: [bool; 2],
    scale: [f64; 2],
) -> [Interval; 2] {
    let names = NAMES;
    let (r, _) = problem.residuals_and_jacobian_at(p);
    let parameters = 2 + problem.linear_parameters();
    let plain: f64 = r.iter().map(|x| x * x).sum();
    let s2 = plain / (r.len() as f64 - parameters as f64).max(1.0);
    // A Monte Carlo model (the path model) is valid only where its record is trusted; a deterministic
    // one is a function everywhere (its trust is its sample set's accuracy near the reference).
    let monte_carlo = problem.objective_at(p).expected_normal.is_some();
    let profile = Profile {
        problem,
        p,
        cost: problem.cost_at(p),
        s2,
        monte_carlo,
    };
    [0, 1].map(|k| {
        let se = se_log[k];
        let other = 1 - k;
        let scaled = match scale[k] > 1.0 {
            true => format!(
                "; its threshold {:.2} times the residual variance's for the model's own noise",
                scale[k]
            ),
            false => String::new(),
        };
        if at_lower[k] {
            let upper = profile.end(k, 1.0, CHI2_90 * scale[k]);
            return Interval {
                kind: IntervalKind::UpperBound,
                level: 0.95,
                lower: None,
                upper: upper.value(),
                note: Some(format!(
                    "{} at its lower limit{}{scaled}",
                    names[k],
                    upper.note("above")
                )),
            };
        }
        let quadratic = Interval {
            kind: IntervalKind::Quadratic,
            level: 0.95,
            lower: Some((p[k] - Z95 * se).exp()),
            upper: Some((p[k] + Z95 * se).exp()),
            note: at_lower[other]
                .then(|| format!("conditional on {} at its limit", names[other])),
        };
        if se.is_finite() && (se <= QUADRATIC_LIMIT || at_lower[other]) {
            return quadratic;
        }
        let rise = CHI2_95 * scale[k];
        let (lower, upper) = (profile.end(k, -1.0, rise), profile.end(k, 1.0, rise));
        let why = match se.is_finite() {
            true => format!(
                "the standard error of ln {} is {se:.2}: the cost is not quadratic over its interval",
                names[k]
            ),
            false => "no standard error: the curvature of the cost does not determine it".into(),
        };
        Interval {
            kind: IntervalKind::Profile,
            level: 0.95,
            lower: lower.value(),
            upper: upper.value(),
            note: Some(format!("{why}{}{scaled}", Side::notes(lower, upper))),
        }
    })
}

/// Where one side of a profile-likelihood interval ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Side {
    /// Where the profile cost reaches the threshold, `ln sigma`.
    At(f64),
    /// At the range's limit, below the threshold: the side is open.
    Open,
    /// At the edge of the region where the Monte Carlo model is trusted, below the threshold, at
    /// `ln sigma`: open as far as this model knows.
    Untrusted(f64),
}

impl Side {
    /// The end (mm^-1), `None` where open.
    fn value(self) -> Option<f64> {
        match self {
            Side::At(t) => Some(t.exp()),
            _ => None,
        }
    }

    /// What an interval's note says of this side, `below` or `above` the estimate.
    fn note(self, side: &str) -> String {
        match self {
            Side::Untrusted(t) => format!(
                "; open {side} {:.3e}, where the record is no longer trusted (a record there would tell)",
                t.exp()
            ),
            _ => String::new(),
        }
    }

    /// What an interval's note says of its two sides: one sentence where both end untrusted at the
    /// same point (the estimate itself at the edge of the trusted region).
    fn notes(lower: Side, upper: Side) -> String {
        match (lower, upper) {
            (Side::Untrusted(a), Side::Untrusted(b)) if a == b => format!(
                "; open on both sides of {:.3e}, the edge of the region where the record is trusted (a record there would tell)",
                a.exp()
            ),
            _ => format!("{}{}", lower.note("below"), upper.note("above")),
        }
    }
}

/// The profile of the cost of a problem about its optimum.
struct Profile<'a, P: LeastSquares> {
    problem: &'a P,
    /// The optimum, `(ln sigma_a, ln sigma_s)`.
    p: [f64; 2],
    /// The cost there.
    cost: f64,
    /// The residual variance of the plain squared residuals.
    s2: f64,
    /// Whether the model is a Monte Carlo one, valid only where it is trusted.
    monte_carlo: bool,
}

impl<P: LeastSquares> Profile<'_, P> {
    /// The end on side `direction` (+1 up, -1 down) of coefficient `k`'s interval: where the profile
    /// cost has risen by `rise s^2`, unless the range's limit or the model's trusted region comes
    /// first.
    fn end(&self, k: usize, direction: f64, rise: f64) -> Side {
        let target = self.cost + rise * self.s2;
        let (lo, hi) = ln_bounds();
        let limit = if direction > 0.0 { hi } else { lo };
        // 1. Steps that double from 0.05 in ln sigma until the cost passes the target: a bracket.
        let (mut inside, mut u, mut below) = (self.p[k], self.p[1 - k], self.cost);
        let mut step = 0.05;
        let (outside, above) = loop {
            let t = (inside + direction * step).clamp(lo, hi);
            let Some((cost, at)) = self.at(k, t, u) else {
                return Side::Untrusted(inside);
            };
            if cost >= target {
                break (t, cost);
            }
            if t == limit {
                return Side::Open;
            }
            (inside, u, below) = (t, at, cost);
            step *= 2.0;
        };
        // 2. False position with the Illinois modification (the profile is smooth: a handful of points
        //    instead of bisection's fourteen), bisection where the outer end is not trusted; until
        //    the cost is within END_TOL s^2 of the target, or the bracket within 1e-4 in ln sigma.
        let (mut a, mut b) = (inside, outside);
        let (mut fa, mut fb) = (below - target, Some(above - target));
        let mut kept = None;
        while (b - a).abs() > 1e-4 {
            let m = match fb {
                Some(fb) => a + (b - a) * (-fa / (fb - fa)).clamp(0.01, 0.99),
                None => 0.5 * (a + b),
            };
            let Some((cost, at)) = self.at(k, m, u) else {
                (b, fb) = (m, None);
                continue;
            };
            let f = cost - target;
            if f.abs() <= END_TOL * self.s2 {
                return Side::At(m);
            }
            // Illinois: the end kept twice in a row has its value halved, so that the next point
            // falls on its side and the bracket closes from both ends.
            let inner = f < 0.0;
            if inner {
                (a, fa, u) = (m, f, at);
                if kept == Some(true) {
                    fb = fb.map(|v| 0.5 * v);
                }
            } else {
                (b, fb) = (m, Some(f));
                if kept == Some(false) {
                    fa *= 0.5;
                }
            }
            kept = Some(inner);
        }
        Side::At(0.5 * (a + b))
    }

    /// The profile at `ln sigma_k = t`: the cost minimised over the other coefficient from `u`, and
    /// where; `None` where the model is not trusted there.
    fn at(&self, k: usize, t: f64, mut u: f64) -> Option<(f64, f64)> {
        let (lo, hi) = ln_bounds();
        let point = |u: f64| {
            let mut q = [0.0; 2];
            q[k] = t;
            q[1 - k] = u;
            q
        };
        let trusted = |q: [f64; 2]| !self.monte_carlo || self.problem.trusts_at(q);
        if !trusted(point(u)) {
            return None;
        }
        let mut cost = self.problem.cost_at(point(u));
        // Newton steps in the other coefficient, halved until the cost falls (at most 30 steps).
        for _ in 0..30 {
            let o = self.problem.objective_at(point(u));
            let curvature = o.normal[(1 - k, 1 - k)];
            // No curvature (or NaN): no Newton step; the cost there is the profile's.
            if curvature.is_nan() || curvature <= 0.0 {
                break;
            }
            // 1. The Newton step, and the decrease `(2 alpha - alpha^2) g^2 / c` that the quadratic
            //    model predicts for its fraction `alpha`: halved while that decrease is worth having.
            //    Below MINIMUM_TOL s^2 the profile is known well enough, and a Monte Carlo model's cost
            //    would only be chased into its noise (whose gradient is not the corrected one given):
            //    a path fit's intervals took 19 s so, twenty halvings at every Newton step.
            let g = o.gradient[1 - k];
            let full = g * g / curvature;
            let mut alpha = 1.0;
            let (mut moved, mut beyond) = (false, f64::INFINITY);
            while (2.0 * alpha - alpha * alpha) * full > MINIMUM_TOL * self.s2 {
                let next = (u - alpha * g / curvature).clamp(lo, hi);
                let c = self.problem.cost_at(point(next));
                if c < cost {
                    if trusted(point(next)) {
                        (u, cost, moved) = (next, c, true);
                        break;
                    }
                    beyond = beyond.min(c);
                }
                alpha *= 0.5;
            }
            // 2. A lower cost where the model is not trusted than the best where it is: the minimum
            //    lies beyond the trusted region, and the profile here is not known (the cost at the
            //    edge would only bound it from above, and make the interval too narrow).
            if beyond < cost - END_TOL * self.s2 {
                return None;
            }
            let step = alpha * g / curvature;
            if !moved || step.abs() < 1e-7 {
                break;
            }
        }
        Some((cost, u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::problem::{Bounds, Objective};
    use nalgebra::Matrix2;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Residuals `(e^p0 - 1) / w` and `(p1 - p0) / v`: the optimum at the origin with cost 0, and the
    /// profile of `p0` (where `p1 = p0` zeroes the second) `P(t) = (e^t - 1)^2 / w^2`, not quadratic.
    /// Trusted where `p < trust` (both); every evaluation counted.
    struct Skewed {
        w: f64,
        v: f64,
        trust: [f64; 2],
        evaluations: AtomicUsize,
    }

    impl Skewed {
        fn residuals(&self, p: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
            self.evaluations.fetch_add(1, Ordering::Relaxed);
            let e = p[0].exp();
            (
                [(e - 1.0) / self.w, (p[1] - p[0]) / self.v],
                [[e / self.w, 0.0], [-1.0 / self.v, 1.0 / self.v]],
            )
        }
    }

    impl LeastSquares for Skewed {
        fn residual_count(&self) -> usize {
            2
        }
        fn objective_at(&self, p: [f64; 2]) -> Objective {
            let (r, j) = self.residuals(p);
            let mut normal = Matrix2::zeros();
            let mut gradient = [0.0; 2];
            for i in 0..2 {
                for a in 0..2 {
                    gradient[a] += j[i][a] * r[i];
                    for b in 0..2 {
                        normal[(a, b)] += j[i][a] * j[i][b];
                    }
                }
            }
            Objective {
                cost: r.iter().map(|x| x * x).sum(),
                gradient,
                normal,
                expected_normal: None,
                residuals: r.to_vec(),
                jacobian: j.to_vec(),
            }
        }
        fn cost_at(&self, p: [f64; 2]) -> f64 {
            self.residuals(p).0.iter().map(|x| x * x).sum()
        }
        fn residuals_and_jacobian_at(&self, p: [f64; 2]) -> (Vec<f64>, Vec<[f64; 2]>) {
            let (r, j) = self.residuals(p);
            (r.to_vec(), j.to_vec())
        }
        fn trusts_at(&self, p: [f64; 2]) -> bool {
            p[0] < self.trust[0] && p[1] < self.trust[1]
        }
        fn step_tolerance(&self) -> f64 {
            1e-10
        }
        fn trust_bounds(&self) -> Bounds {
            ln_bounds_box()
        }
        fn reference_at(&self) -> [f64; 2] {
            [0.0; 2]
        }
    }

    fn ln_bounds_box() -> Bounds {
        let (lo, hi) = ln_bounds();
        ([lo; 2], [hi; 2])
    }

    fn profile(problem: &Skewed, monte_carlo: bool) -> Profile<'_, Skewed> {
        Profile {
            problem,
            p: [0.0; 2],
            cost: 0.0,
            s2: 1.0,
            monte_carlo,
        }
    }

    /// Check that both ends of `problem`'s interval of `p0` at the threshold `rise` are where its
    /// closed-form profile `(e^t - 1)^2 / w^2` reaches it, `e^t = 1 +- half`, to `END_TOL s^2` of the
    /// cost; the evaluations each side took.
    fn check_ends(problem: &Skewed, monte_carlo: bool, rise: f64, half: f64) -> Vec<usize> {
        let profile = profile(problem, monte_carlo);
        [(1.0, (1.0 + half).ln()), (-1.0, (1.0 - half).ln())]
            .map(|(direction, exact)| {
                problem.evaluations.store(0, Ordering::Relaxed);
                let Side::At(t) = profile.end(0, direction, rise) else {
                    panic!("side {direction} not found");
                };
                // END_TOL s^2 of the cost, through the profile's slope 2 (e^t - 1) e^t / w^2.
                let e = exact.exp();
                let slope = (2.0 * (e - 1.0) * e / (problem.w * problem.w)).abs();
                assert!(
                    (t - exact).abs() <= END_TOL / slope + 1e-9,
                    "{t} against {exact}"
                );
                problem.evaluations.load(Ordering::Relaxed)
            })
            .to_vec()
    }

    fn skewed(w: f64) -> Skewed {
        Skewed {
            w,
            v: 0.1,
            trust: [f64::INFINITY; 2],
            evaluations: AtomicUsize::new(0),
        }
    }

    #[test]
    fn the_ends_are_where_the_closed_form_profile_reaches_its_threshold_in_few_evaluations() {
        // (e^t - 1)^2 / w^2 = 3.84: e^t = 1 +- w sqrt(3.84).
        let problem = skewed(0.5);
        let evaluations = check_ends(&problem, false, CHI2_95, problem.w * CHI2_95.sqrt());
        // The bisection to 1e-4 with a Newton minimum at every point took hundreds.
        assert!(evaluations.iter().all(|&n| n <= 60), "{evaluations:?}");
    }

    #[test]
    fn a_scaled_threshold_moves_the_ends_to_where_the_profile_has_risen_by_its_multiple() {
        // A Monte Carlo model whose sandwich variance is 4 times the curvature's: the ends where
        // (e^t - 1)^2 / w^2 = 4 x 3.84, e^t = 1 +- 2 w sqrt(3.84), twice as far in e^t as unscaled.
        let problem = skewed(0.2);
        check_ends(
            &problem,
            true,
            4.0 * CHI2_95,
            2.0 * problem.w * CHI2_95.sqrt(),
        );
    }

    #[test]
    fn a_side_that_leaves_the_trusted_region_first_is_open_and_says_where() {
        let problem = Skewed {
            w: 0.5,
            v: 0.1,
            trust: [0.3, f64::INFINITY],
            evaluations: AtomicUsize::new(0),
        };
        // Deterministic models ignore the trust; a Monte Carlo one stops at its edge.
        assert!(matches!(
            profile(&problem, false).end(0, 1.0, CHI2_95),
            Side::At(_)
        ));
        match profile(&problem, true).end(0, 1.0, CHI2_95) {
            Side::Untrusted(t) => assert!(t < 0.3 && t > 0.1, "{t}"),
            other => panic!("{other:?}"),
        }
        // The other side is inside the trust and found as before.
        let exact = (1.0 - problem.w * CHI2_95.sqrt()).ln();
        let Side::At(t) = profile(&problem, true).end(0, -1.0, CHI2_95) else {
            panic!("the lower side")
        };
        let e = exact.exp();
        let slope = 2.0 * (1.0 - e) * e / (problem.w * problem.w);
        assert!((t - exact).abs() <= END_TOL / slope, "{t} against {exact}");
    }

    #[test]
    fn a_profile_whose_minimum_lies_beyond_the_trusted_region_is_not_known_there() {
        // The profile of p0 at t minimises over p1 at p1 = t, beyond p1 < 0.02 for every t >= 0.05:
        // held at the edge the cost would rise past the threshold at once (9 s^2 at t = 0.05), an
        // upper end 5% above the estimate where the profile's is 68%. The side is open instead.
        let problem = Skewed {
            w: 0.5,
            v: 0.1,
            trust: [f64::INFINITY, 0.02],
            evaluations: AtomicUsize::new(0),
        };
        match profile(&problem, true).end(0, 1.0, CHI2_95) {
            Side::Untrusted(t) => assert!(t < 0.05, "{t}"),
            other => panic!("{other:?}"),
        }
        // Below the estimate the minimum (p1 = t < 0) is trusted: the closed form.
        let exact = (1.0 - problem.w * CHI2_95.sqrt()).ln();
        let Side::At(t) = profile(&problem, true).end(0, -1.0, CHI2_95) else {
            panic!("the lower side")
        };
        let e = exact.exp();
        assert!(
            (t - exact).abs() <= END_TOL / (2.0 * (1.0 - e) * e / 0.25),
            "{t}"
        );
    }

    #[test]
    fn the_notes_name_the_side_and_say_it_once_where_both_end_at_the_estimate() {
        let (a, b) = (Side::Untrusted(-1.0), Side::Untrusted(0.5));
        let two = Side::notes(a, b);
        assert!(
            two.contains("open below 3.679e-1") && two.contains("open above 1.649e0"),
            "{two}"
        );
        let both = Side::notes(a, a);
        assert_eq!(both.matches("3.679e-1").count(), 1, "{both}");
        assert!(both.contains("open on both sides"), "{both}");
        assert_eq!(Side::notes(Side::At(0.0), Side::Open), "");
    }
}
