//! The error control over the full grid of issue 15, for docs/limits.md: sigma_a 1e-3 to 1, sigma_s
//! 0.01 to 10 mm^-1, radii 0.1 to 1000 mm, three views, both models, at the default tolerance and at
//! 1e-4; every sphere pixel of a 12 x 12 image against the rule of 4 times its points. Per radius and
//! tolerance: the pixels, those whose estimate claims the tolerance but miss it (false claims), those
//! whose estimate states a miss (the largest rule reached), the worst achieved error of a claimed pixel
//! (in units of the tolerance; gradients divided by 10), the share of values and gradients whose
//! estimate bounds the achieved error, and the mean points per pixel.
//!
//! `cargo run --release --example error_control` runs the whole grid; `-- --radii 0.1,1` and
//! `-- --tolerances 1e-3` restrict it to some radii (mm) and tolerances (each row's wall time goes to
//! stderr, with the worst claimed pixel's achieved errors and estimates). The sparse subset is in
//! `cargo test`, tests/error_control.rs; `-- --sparse` prints its table (the cases of ordinary optical
//! radius, 8 x 8 pixels, as the test counts them) instead of the full grid's.

#[path = "../tests/common/error_grid.rs"]
#[allow(dead_code)]
mod error_grid;

use error_grid::{CaseResult, check_case, full_cases, ordinary_sparse_cases};
use sssfit::forward::{DEFAULT_TOLERANCE, IntegratorConfig};
use std::time::Instant;

/// The comma-separated numbers after `flag`, or `default` without the flag.
fn list_arg(flag: &str, default: &[f64]) -> Vec<f64> {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == flag) {
        None => default.to_vec(),
        Some(i) => args
            .get(i + 1)
            .unwrap_or_else(|| panic!("{flag} needs a comma-separated list"))
            .split(',')
            .map(|x| x.trim().parse().unwrap_or_else(|_| panic!("{flag}: {x}?")))
            .collect(),
    }
}

/// Three numbers in scientific notation.
fn sci3(x: [f64; 3]) -> String {
    format!("{:.1e}, {:.1e}, {:.1e}", x[0], x[1], x[2])
}

/// The counts of a row of the tables, over its cases.
#[derive(Default)]
struct Tally {
    pixels: usize,
    false_claims: usize,
    misses: usize,
    /// The worst achieved error of a claimed pixel, in units of the tolerance.
    worst: f64,
    bounded: usize,
    checked: usize,
    /// The points of every pixel's rule, summed.
    points: f64,
}

impl Tally {
    /// Count the case `r` at `tolerance`; whether its worst claimed pixel is the row's worst so far.
    fn add(&mut self, r: &CaseResult, tolerance: f64) -> bool {
        let pixels = r.checked / 3;
        self.pixels += pixels;
        self.false_claims += r.false_claims;
        self.misses += r.stated_misses;
        self.bounded += r.bounded;
        self.checked += r.checked;
        self.points += r.rule_points.1 * pixels as f64;
        let worse = r.worst_claimed / tolerance > self.worst;
        if worse {
            self.worst = r.worst_claimed / tolerance;
        }
        worse
    }

    /// The share of values and gradients whose estimate bounds the achieved error (%).
    fn bounded_percent(&self) -> f64 {
        100.0 * self.bounded as f64 / self.checked as f64
    }

    /// The mean points per pixel.
    fn mean_points(&self) -> f64 {
        self.points / self.pixels as f64
    }
}

fn main() {
    let radii = list_arg("--radii", &[0.1, 1.0, 10.0, 100.0, 1000.0]);
    let tolerances = list_arg("--tolerances", &[DEFAULT_TOLERANCE, 1e-4]);
    let sparse = std::env::args().any(|a| a == "--sparse");
    if sparse {
        sparse_table(&tolerances);
        return;
    }
    let grid = full_cases();
    for r in &radii {
        assert!(
            grid.iter().any(|c| c.radius == *r),
            "--radii: {r} mm is not a radius of the grid (0.1, 1, 10, 100, 1000)"
        );
    }
    println!(
        "| tolerance | R (mm) | pixels | false claims | stated misses | worst claimed (x tol) | estimate bounds | mean points/px |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for &tolerance in &tolerances {
        let config = IntegratorConfig::with_tolerance(tolerance);
        for &radius in &radii {
            let start = Instant::now();
            let mut t = Tally::default();
            let (mut worst_case, mut worst_detail) = (String::new(), String::new());
            for case in grid.iter().filter(|c| c.radius == radius) {
                let r = check_case(case, config, 12);
                if t.add(&r, tolerance) {
                    worst_case = format!("{:?} view {} {}", case.sigma, case.view, case.model);
                    let (achieved, estimate) = r.worst_claimed_pixel;
                    worst_detail = format!(
                        "{worst_case}: its pixel's achieved errors (L, dL/dsigma_a, dL/dsigma_s) {}, estimates {}; {} false claims in the case",
                        sci3(achieved),
                        sci3(estimate),
                        r.false_claims
                    );
                }
            }
            println!(
                "| {tolerance:e} | {radius} | {} | {} | {} | {:.2} ({worst_case}) | {:.1}% | {:.0} |",
                t.pixels,
                t.false_claims,
                t.misses,
                t.worst,
                t.bounded_percent(),
                t.mean_points()
            );
            eprintln!(
                "tolerance {tolerance:e}, R = {radius} mm: {:.0} s; the worst claimed case {worst_detail}",
                start.elapsed().as_secs_f64()
            );
        }
    }
}

/// The sparse grid of tests/error_control.rs, counted as the test counts it: the cases of ordinary
/// optical radius (`sigma_t' R` in 0.01 to 1000), 8 x 8 pixels, one row per tolerance.
fn sparse_table(tolerances: &[f64]) {
    println!(
        "| tolerance | pixels (ordinary cases) | false claims | worst claimed (x tol) | estimate bounds | stated misses | mean points/px |"
    );
    println!("|---|---|---|---|---|---|---|");
    for &tolerance in tolerances {
        let config = IntegratorConfig::with_tolerance(tolerance);
        let mut t = Tally::default();
        for case in ordinary_sparse_cases() {
            t.add(&check_case(&case, config, 8), tolerance);
        }
        println!(
            "| {tolerance:e} | {} | {} | {:.2} | {:.1}% ({} of {}) | {} | {:.0} |",
            t.pixels,
            t.false_claims,
            t.worst,
            t.bounded_percent(),
            t.bounded,
            t.checked,
            t.misses,
            t.mean_points()
        );
    }
}
