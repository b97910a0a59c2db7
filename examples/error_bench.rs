//! The quadrature's error control against the fixed rules, for docs/benchmarks.md: at R = 1, 10 and
//! 100 mm (the default 128 x 128 scene, the paper's material sigma_a = 0.01, sigma_s = 0.3 mm^-1, the
//! directional dipole), every fixed rule of 64 to 4096 points per pixel and every tolerance of 1e-2 to
//! 1e-6: the points per pixel (mean and largest), the time to build the forward model and of one
//! prediction with both gradient images, the worst estimated error, and the worst error of a pixel and
//! the relative L2 errors of the image and the worse gradient image against a converged quadrature
//! (16384 points per pixel).
//!
//! `cargo run --release --example error_bench` (about five minutes on 2 cores) prints the table and
//! draws it (worst pixel error against time) to `docs/figures/error_control_vs_time.png`;
//! `-- --plot-from TABLE.md` draws the plot of a table printed before.

use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind, relative_errors};
use sssfit::image::Image;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, DirectionalDipole};
use sssfit::plot::{LinePlot, Series, write_line_plot};
use sssfit::progress::Progress;
use sssfit::scene::Scene;
use std::time::Instant;

/// The worst per-pixel relative error of `(L, dL/dsigma_a, dL/dsigma_s)` against a reference: value and
/// the worse gradient.
fn worst_pixel(
    got: &(Image, [Image; 2]),
    want: &(Image, [Image; 2]),
    sigma: [f64; 2],
) -> (f64, f64) {
    let triple =
        |p: &(Image, [Image; 2]), k: usize| [p.0.values[k], p.1[0].values[k], p.1[1].values[k]];
    let mut worst = (0.0f64, 0.0f64);
    for k in 0..got.0.values.len() {
        if got.0.mask[k] {
            let e = relative_errors(triple(got, k), triple(want, k), sigma);
            worst = (worst.0.max(e[0]), worst.1.max(e[1]).max(e[2]));
        }
    }
    worst
}

/// One row of the table: radius, rule, prediction time, worst pixel (value, gradient).
struct Row {
    radius: f64,
    fixed: bool,
    seconds: f64,
    worst: (f64, f64),
}

/// The rows of a printed table.
fn parse(table: &str) -> Vec<Row> {
    table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| R "))
        .filter_map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            let pair = |c: &str| {
                let mut it = c.split(',').map(|x| x.trim().parse::<f64>());
                Some((it.next()?.ok()?, it.next()?.ok()?))
            };
            Some(Row {
                radius: cells[1].parse().ok()?,
                fixed: cells[2].starts_with("fixed"),
                seconds: cells[5].parse().ok()?,
                worst: pair(cells[7])?,
            })
        })
        .collect()
}

/// Worst pixel error of the value and of the gradients against the time of a prediction: fixed rules
/// solid, tolerances dashed, one colour per radius.
fn plot(rows: &[Row]) {
    let mut plots = [
        LinePlot::new(
            "Worst pixel error of the value against time (128 x 128, with gradients)",
            "wall time of one prediction with gradients (s)",
            "worst relative error of a pixel's value",
        ),
        LinePlot::new(
            "Worst pixel error of the gradients against time",
            "wall time of one prediction with gradients (s)",
            "worst relative error of a pixel's gradient",
        ),
    ];
    for (ri, radius) in [1.0, 10.0, 100.0].into_iter().enumerate() {
        for fixed in [true, false] {
            let points = |g: bool| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|r| r.radius == radius && r.fixed == fixed)
                    .map(|r| (r.seconds, if g { r.worst.1 } else { r.worst.0 }))
                    .collect()
            };
            let label = format!(
                "{}, R = {radius} mm",
                if fixed { "fixed rules" } else { "tolerances" }
            );
            for (g, p) in plots.iter_mut().enumerate() {
                let mut series = Series::new(label.clone(), points(g == 1), ri);
                series.dashed = !fixed;
                p.series.push(series);
            }
        }
    }
    let path = std::path::Path::new("docs/figures/error_control_vs_time.png");
    let mut both = plots[0].clone();
    both.log_x = true;
    both.log_y = true;
    write_line_plot(path, &both).unwrap();
    let mut g = plots[1].clone();
    g.log_x = true;
    g.log_y = true;
    write_line_plot(
        &path.with_file_name("error_control_gradients_vs_time.png"),
        &g,
    )
    .unwrap();
    eprintln!("wrote {} and its gradient twin", path.display());
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--plot-from") {
        let table = std::fs::read_to_string(&args[i + 1]).unwrap();
        plot(&parse(&table));
        return;
    }
    let mut table = String::new();
    let m = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
    let sigma = [m.sigma_a, m.sigma_s];
    println!(
        "| R (mm) | rule | points/px mean (max) | build (s) | image+grad (s) | estimated worst (value, gradient) | worst pixel (value, gradient) | image L2 err | gradient L2 err |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for radius in [1.0, 10.0, 100.0] {
        let scene = Scene::paper_default(radius).unwrap();
        let reference = ImageIntegral::new(
            &scene,
            IntegratorConfig::of(IntegratorKind::Quadrature, 16384),
            &m,
        )
        .unwrap()
        .image_and_jacobian(&DirectionalDipole, &m);
        let mut rules: Vec<(String, IntegratorConfig)> = [64, 128, 256, 512, 1024, 2048, 4096]
            .into_iter()
            .map(|n| {
                (
                    format!("fixed {n}"),
                    IntegratorConfig::of(IntegratorKind::Quadrature, n),
                )
            })
            .collect();
        for t in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
            rules.push((
                format!("tolerance {t:e}"),
                IntegratorConfig::with_tolerance(t),
            ));
        }
        for (name, config) in rules {
            let start = Instant::now();
            let fm = ImageIntegral::build_for(
                &scene,
                config,
                &m,
                Progress::hidden(),
                &[BssrdfKind::Directional],
            )
            .unwrap();
            let build = start.elapsed().as_secs_f64();
            // The best of three predictions (the machine is shared).
            let mut predict = f64::INFINITY;
            let mut got = None;
            for _ in 0..3 {
                let start = Instant::now();
                got = Some(fm.image_and_jacobian(&DirectionalDipole, &m));
                predict = predict.min(start.elapsed().as_secs_f64());
            }
            let got = got.unwrap();
            let estimate = fm.error_estimate(&DirectionalDipole, &m).unwrap();
            let (mean_points, max_points) = {
                let (_, mean, max) = fm.rule_points_summary();
                (mean, max)
            };
            let worst = worst_pixel(&got, &reference, sigma);
            let l2 = (
                got.0.relative_l2(&reference.0),
                got.1[0]
                    .relative_l2(&reference.1[0])
                    .max(got.1[1].relative_l2(&reference.1[1])),
            );
            let row = format!(
                "| {radius} | {name} | {mean_points:.0} ({max_points}) | {build:.3} | {predict:.3} | {:.1e}, {:.1e} | {:.1e}, {:.1e} | {:.2e} | {:.2e} |",
                estimate.worst_value(),
                estimate.worst_gradient(),
                worst.0,
                worst.1,
                l2.0,
                l2.1
            );
            println!("{row}");
            table += &row;
            table.push('\n');
        }
    }
    plot(&parse(&table));
}
