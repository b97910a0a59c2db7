//! The quadrature's error control (issue 15): over a sparse grid of materials, radii, views and both
//! models, every sphere pixel meets the tolerance against a rule of 4 times its points, and the
//! estimate of the error bounds the achieved error for at least 99% of the pixel values and gradients
//! (the full grid is `cargo run --release --example error_control`, docs/limits.md).

use crate::common;

use common::error_grid::{Case, check_case, ordinary_sparse_cases};

use sssfit::forward::{DEFAULT_TOLERANCE, IntegratorConfig};

/// What the sparse grid found at a tolerance, over the cases of ordinary optical radius
/// (`sigma_t' R` in 0.01 to 1000; the optically tiny and huge spheres reach the largest rule and their
/// estimate states the miss).
#[derive(Debug, Default)]
struct GridResult {
    /// Sphere pixels of the ordinary cases.
    pixels: usize,
    /// Pixels whose estimate is within the tolerance but whose achieved error is not.
    false_claims: usize,
    /// Pixels of the ordinary cases whose estimate is not within the tolerance.
    stated_misses: usize,
    /// The worst achieved error of a pixel claimed within the tolerance, in units of the tolerance
    /// (gradients divided by `gradient_factor`).
    worst_claimed: f64,
    /// Pixel quantities (3 per pixel) whose estimate is at least the achieved error, and all of them.
    bounded: (usize, usize),
    /// The cases with false claims.
    failures: Vec<String>,
}

fn grid(config: IntegratorConfig) -> GridResult {
    let tolerance = config.tolerance.expect("a tolerance");
    let mut g = GridResult::default();
    for case in ordinary_sparse_cases() {
        let r = check_case(&case, config, 8);
        g.pixels += r.checked / 3;
        g.false_claims += r.false_claims;
        g.stated_misses += r.stated_misses;
        g.worst_claimed = g.worst_claimed.max(r.worst_claimed / tolerance);
        g.bounded.0 += r.bounded;
        g.bounded.1 += r.checked;
        if r.false_claims > 0 {
            g.failures.push(format!("{case:?}: {r:?}"));
        }
    }
    g
}

/// The goal: every pixel within the tolerance (no false claims, no stated misses) and the
/// estimate bounding the achieved error in at least 99% of the pixel values and gradients, with the
/// default integrator (the error control at 1e-3: value within 1e-3, gradients 1e-2) and at 1e-4. Measured on 2026-12-18: no false claims and no stated misses at
/// either; the worst claimed pixel at 0.78 (1e-3) and 0.72 (1e-4) of the tolerance; the estimate
/// bounds 99.4% (1e-3) and 99.6% (1e-4). Before the pieces were subdivided and the estimate made more
/// cautious, 4 and 18 false claims (up to 1.17 and 11.7 times the tolerance), 97.0% and 95.9%.
#[test]
fn every_pixel_meets_the_tolerance() {
    let default = IntegratorConfig::default();
    assert_eq!(default.tolerance, Some(DEFAULT_TOLERANCE));
    assert_eq!(DEFAULT_TOLERANCE, 1e-3);
    assert_eq!(default.gradient_factor, 10.0);
    for config in [default, IntegratorConfig::with_tolerance(1e-4)] {
        let tolerance = config.tolerance.unwrap();
        let g = grid(config);
        let share = g.bounded.0 as f64 / g.bounded.1 as f64;
        assert!(g.pixels > 500, "{g:?}");
        assert!(
            g.false_claims == 0 && g.stated_misses == 0 && share >= 0.99,
            "{tolerance:e}: {g:#?}"
        );
    }
}

/// The fixed rule stays the fixed rule: `--samples` keeps its meaning, and its estimate is reported too.
#[test]
fn a_fixed_rule_is_not_refined_and_has_an_estimate() {
    let case = Case {
        sigma: [0.3, 2.5],
        radius: 40.0,
        view: 0,
        model: sssfit::models::BssrdfKind::Directional,
    };
    let config = IntegratorConfig::of(sssfit::forward::IntegratorKind::Quadrature, 256);
    let r = check_case(&case, config, 8);
    assert_eq!(r.rule_points, (256, 256.0, 256));
    // The fixed rule misses 1e-3 somewhere here (issue 15), and its estimate says so.
    assert!(r.worst_estimate > 1e-3, "{r:?}");
}
