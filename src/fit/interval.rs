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
//! its own noise, so that the threshold does too). A side that reaches the range's limit
//! ([`super::SIGMA_RANGE`]), or the edge of the region where the model is trusted, without the cost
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
/// sigma` are `se_log` (infinite where undefined) and whose coefficients at their lower limit are
/// `at_lower` (the module documentation's table).
pub(crate) fn intervals<M: ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    se_log: [f64; 2],
    at_lower: [bool; 2],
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
        if at_lower[k] {
            let upper = profile.end(k, 1.0, CHI2_90);
            return Interval {
                kind: IntervalKind::UpperBound,
                level: 0.95,
                lower: None,
                upper: upper.value(),
                note: Some(format!("{} at its lower limit{}", names[k], upper.note())),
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
        let (lower, upper) = (profile.end(k, -1.0, CHI2_95), profile.end(k, 1.0, CHI2_95));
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
            note: Some(format!("{why}{}{}", lower.note(), upper.note())),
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

    /// What an interval's note says of this side.
    fn note(self) -> String {
        match self {
            Side::Untrusted(t) => format!(
                "; open beyond {:.3e}, where the record is no longer trusted (a record there would tell)",
                t.exp()
            ),
            _ => String::new(),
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
        let (mut inside, mut u) = (self.p[k], self.p[1 - k]);
        let mut step = 0.05;
        let outside = loop {
            let t = (inside + direction * step).clamp(lo, hi);
            let Some((cost, at)) = self.at(k, t, u) else {
                return Side::Untrusted(inside);
            };
            if cost >= target {
                break t;
            }
            if t == limit {
                return Side::Open;
            }
            (inside, u) = (t, at);
            step *= 2.0;
        };
        // 2. Bisection to 1e-4 in ln sigma (0.01% of the coefficient).
        let (mut a, mut b) = (inside, outside);
        while (b - a).abs() > 1e-4 {
            let m = 0.5 * (a + b);
            match self.at(k, m, u) {
                Some((cost, at)) if cost < target => (a, u) = (m, at),
                _ => b = m,
            }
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
            let mut step = -o.gradient[1 - k] / curvature;
            let mut moved = false;
            for _ in 0..20 {
                let next = (u + step).clamp(lo, hi);
                let c = self.problem.cost_at(point(next));
                if c < cost && trusted(point(next)) {
                    (u, cost, moved) = (next, c, true);
                    break;
                }
                step *= 0.5;
            }
            if !moved || step.abs() < 1e-7 {
                break;
            }
        }
        Some((cost, u))
    }
}
