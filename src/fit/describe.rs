//! A fit's estimates in words, each with an interval or a bound (`super::interval`): a coefficient
//! at its lower limit has a one-sided bound, the other's standard error is conditional on it, and
//! where the cost is not quadratic the interval is the profile likelihood's. No report or table
//! prints `inf` or `NaN`; the JSON has `null` there, and the interval's note says why.
//!
//! | case | estimate | correlation |
//! |---|---|---|
//! | inside | `1.234567e-2 +- 1.00e-4` | `correlation -0.123` |
//! | at its lower limit | `1.000000e-9 (at the lower limit; 95% below 3.20e-4)` | `no correlation: sigma_a at its lower limit` |
//! | the other at its limit | `3.000000e-1 +- 2.00e-3 (conditional on sigma_a at its limit)` | (as above) |
//! | a wide standard error | `1.234567e-2 +- 8.00e-3 (95% in [4.10e-3, 2.90e-2], profile likelihood)` | `correlation -0.123` |
//! | no standard error | `1.234567e-2 (95% in [4.10e-3, 2.90e-2], profile likelihood; no standard error)` | `no correlation: the data do not determine it` |

use super::interval::IntervalKind;
use super::report::ChannelFit;

pub use super::interval::NAMES;

/// `text(x)`, or `words` where `x` is not finite (so that no report prints `inf` or `NaN`).
pub fn finite_or(x: f64, words: &str, text: impl FnOnce(f64) -> String) -> String {
    if x.is_finite() {
        text(x)
    } else {
        words.to_string()
    }
}

/// `x` in scientific notation with `digits` decimals, or `none` where it is not finite.
pub fn sci_or_none(x: f64, digits: usize) -> String {
    finite_or(x, "none", |x| format!("{x:.digits$e}"))
}

/// `x` with `digits` decimals, or `none` where it is not finite.
pub fn fixed_or_none(x: f64, digits: usize) -> String {
    finite_or(x, "none", |x| format!("{x:.digits$}"))
}

impl ChannelFit {
    /// The standard errors of `(sigma_a, sigma_s)` (mm^-1), `None` where undefined.
    pub fn stderr(&self) -> [Option<f64>; 2] {
        [self.stderr_sigma_a, self.stderr_sigma_s].map(|se| se.is_finite().then_some(se))
    }

    /// The correlation of the estimates, `None` where undefined.
    pub fn correlation(&self) -> Option<f64> {
        self.correlation.is_finite().then_some(self.correlation)
    }

    /// Coefficient `k` (0: `sigma_a`, 1: `sigma_s`) with its standard error, `digits` and `se_digits`
    /// decimals, or in words why there is none (the module's table).
    pub fn estimate_text(&self, k: usize, digits: usize, se_digits: usize) -> String {
        let value = [self.sigma_a, self.sigma_s][k];
        let other = 1 - k;
        let interval = &self.intervals[k];
        let profile = || interval.text(se_digits);
        match (self.stderr()[k], interval.kind) {
            (_, IntervalKind::UpperBound) => {
                format!("{value:.digits$e} (at the lower limit; {})", profile())
            }
            (Some(se), _) if self.at_lower_limit[other] => format!(
                "{value:.digits$e} +- {se:.se_digits$e} (conditional on {} at its limit)",
                NAMES[other]
            ),
            (Some(se), IntervalKind::Quadratic) => {
                format!("{value:.digits$e} +- {se:.se_digits$e}")
            }
            (Some(se), IntervalKind::Profile) => format!(
                "{value:.digits$e} +- {se:.se_digits$e} ({}, profile likelihood)",
                profile()
            ),
            (None, _) => format!(
                "{value:.digits$e} ({}, profile likelihood; no standard error)",
                profile()
            ),
        }
    }

    /// The correlation of the estimates with `digits` decimals, or in words why there is none.
    pub fn correlation_text(&self, digits: usize) -> String {
        match (self.correlation(), self.at_lower_limit) {
            (_, [true, true]) => "no correlation: sigma_a and sigma_s at their lower limits".into(),
            (_, [true, false]) => "no correlation: sigma_a at its lower limit".into(),
            (_, [false, true]) => "no correlation: sigma_s at its lower limit".into(),
            (Some(r), _) => format!("correlation {r:+.digits$}"),
            (None, _) => "no correlation: the data do not determine it".into(),
        }
    }
}
