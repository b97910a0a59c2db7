//! The full stress suite: both models and the forward model over the whole parameter space, and fits
//! from 100 seeded random starts at radii 1, 10 and 100 mm for every method. Prints the tables of
//! docs/limits.md and writes them to `target/bench/stress.md`.
//!
//! `cargo run --release --example stress`

#[allow(dead_code)] // the bounded grid is for the tests
#[path = "../tests/common/stress.rs"]
mod stress;

use sssfit::fit::Method;
use sssfit::models::BssrdfKind;
use std::fmt::Write as _;
use std::time::Instant;
use stress::{Grid, bssrdf_findings, forward_findings, robustness};

fn main() {
    let start = Instant::now();
    let grid = Grid::full();
    let mut out = String::new();
    writeln!(out, "Grid: sigma_a {:?} mm^-1; sigma_s {:?} mm^-1; radius {:?} mm; eta {:?}; incidence {:?} deg; separation {:?} rad (three azimuths each).\n", grid.sigma_a, grid.sigma_s, grid.radii, grid.eta, grid.incidence, grid.separation).unwrap();
    writeln!(out, "| model | queries | NaN, inf or negative | derivatives checked | worst FD disagreement | at | skipped (clamp) |").unwrap();
    writeln!(out, "|---|---|---|---|---|---|---|").unwrap();
    for model in BssrdfKind::ALL {
        let f = bssrdf_findings(&grid, model);
        writeln!(
            out,
            "| {model} | {} | {} | {} | {:.1e} | {} | {} |",
            f.evaluated, f.bad, f.fd_checked, f.fd_worst, f.fd_worst_at, f.fd_skipped_clamp
        )
        .unwrap();
        if let Some(b) = f.first_bad {
            writeln!(out, "\nFIRST BAD VALUE: {b}\n").unwrap();
        }
    }
    let (cases, bad, first) = forward_findings(&grid, 8);
    writeln!(out, "\nForward model (8 x 8 images, both models, every radius and material): {cases} images, {bad} bad pixels{}.\n", first.map_or(String::new(), |f| format!(" (first: {f})"))).unwrap();
    writeln!(
        out,
        "| R (mm) | method | reached the optimum | reported a failure | silent failure |"
    )
    .unwrap();
    writeln!(out, "|---|---|---|---|---|").unwrap();
    for radius in [1.0, 10.0, 100.0] {
        for method in [Method::Lm, Method::Lbfgs, Method::NelderMead] {
            let r = robustness(radius, 32, method, [0.01, 0.3], 100, 2026);
            writeln!(
                out,
                "| {radius} | {method} | {}% | {}% | {}% |",
                r.success, r.reported_failure, r.silent_failure
            )
            .unwrap();
            println!("R {radius} {method}: {r:?}");
        }
    }
    writeln!(out, "\n(100 starts log-uniform over three decades of each coefficient around the truth sigma_a = 0.01, sigma_s = 0.3 mm^-1; 32 x 32 images; the observation is the forward model's own prediction.) Total time {:.0} s.", start.elapsed().as_secs_f64()).unwrap();
    println!("\n{out}");
    std::fs::create_dir_all("target/bench").unwrap();
    std::fs::write("target/bench/stress.md", out).unwrap();
}
