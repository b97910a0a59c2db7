//! The three solvers against each other: model evaluations and wall time of a fit on the default
//! 128 x 128 scene at radii 1, 10 and 100 mm, from the default initial guess, of an observation made by
//! the forward model at sigma_a = 0.01, sigma_s = 0.3 mm^-1 (stored in f32, as in an EXR file). Each fit
//! runs three times and the table gives the fastest wall time (after one untimed fit).
//!
//! `cargo bench --bench fit` prints the table of docs/benchmarks.md and writes it to
//! `target/bench/fit/table.md`.

use sssfit::fit::{FitOptions, Method, Observation, fit};
use sssfit::forward::{ImageIntegral, IntegratorConfig};
use sssfit::image::ExrImage;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;
use std::fmt::Write as _;

/// The observation of the forward model at `truth` (stored in f32, as in an EXR file).
fn observation(scene: &Scene, model: BssrdfKind, truth: [f64; 2]) -> Observation {
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let fm = ImageIntegral::new(scene, IntegratorConfig::default(), &m).unwrap();
    let image = match model {
        BssrdfKind::Directional => fm.image(&DirectionalDipole, &m),
        BssrdfKind::Dipole => fm.image(&ClassicDipole, &m),
    };
    let v: Vec<f32> = image.values.iter().map(|&x| x as f32).collect();
    let exr = ExrImage::grey(128, 128, v, None);
    Observation::from_exr(&exr, "prediction", scene, false).unwrap()
}

/// Runs of every fit; the table gives the fastest.
const REPEATS: usize = 3;

fn main() {
    let truth = [0.01, 0.3];
    // One fit first, untimed: the first fit of a process also pays the page faults of a cold heap
    // (about 0.1 s, measured), which would otherwise fall on the first row alone (lm's).
    {
        let scene = Scene::paper_default(1.0).unwrap();
        let obs = observation(&scene, BssrdfKind::Directional, truth);
        fit(
            &scene,
            BssrdfKind::Directional,
            &obs,
            &FitOptions::default(),
        )
        .unwrap();
    }
    let mut table = String::new();
    writeln!(table, "| R (mm) | model | method | residual evals | Jacobian evals | iterations | phases | wall (s) | relative error |").unwrap();
    writeln!(table, "|---|---|---|---|---|---|---|---|---|").unwrap();
    let mut ratios = String::new();
    for radius in [1.0, 10.0, 100.0] {
        let scene = Scene::paper_default(radius).unwrap();
        for model in BssrdfKind::ALL {
            let obs = observation(&scene, model, truth);
            let mut rows = Vec::new();
            for method in [Method::Lm, Method::Lbfgs, Method::NelderMead] {
                let options = FitOptions {
                    method,
                    ..FitOptions::default()
                };
                // The fastest of REPEATS runs (the fits are deterministic: the same counts and
                // estimate every time; a single wall time on the shared 2-core machine varied by up to
                // 30% between runs).
                let mut c = None::<sssfit::fit::ChannelFit>;
                for _ in 0..REPEATS {
                    let (report, _) = fit(&scene, model, &obs, &options).unwrap();
                    let run = report.channels[0].clone();
                    if c.as_ref().is_none_or(|b| run.wall_seconds < b.wall_seconds) {
                        c = Some(run);
                    }
                }
                let c = &c.unwrap();
                let err = ((c.sigma_a - truth[0]) / truth[0])
                    .abs()
                    .max(((c.sigma_s - truth[1]) / truth[1]).abs());
                writeln!(
                    table,
                    "| {radius} | {model} | {method} | {} | {} | {} | {} | {:.2} | {err:.1e} |",
                    c.residual_evaluations,
                    c.jacobian_evaluations,
                    c.iterations,
                    c.phases,
                    c.wall_seconds
                )
                .unwrap();
                println!(
                    "R {radius} {model} {method}: {} residual / {} Jacobian evaluations, {:.2} s, error {err:.1e}",
                    c.residual_evaluations, c.jacobian_evaluations, c.wall_seconds
                );
                rows.push((c.residual_evaluations, c.wall_seconds));
            }
            writeln!(
                ratios,
                "| {radius} | {model} | {:.1} | {:.1} | {:.1} | {:.1} |",
                rows[2].0 as f64 / rows[0].0 as f64,
                rows[2].1 / rows[0].1,
                rows[2].0 as f64 / rows[1].0 as f64,
                rows[2].1 / rows[1].1
            )
            .unwrap();
        }
    }
    let out = format!(
        "{table}\n| R (mm) | model | NM / lm evaluations | NM / lm wall time | NM / lbfgs evaluations | NM / lbfgs wall time |\n|---|---|---|---|---|---|\n{ratios}"
    );
    println!("\n{out}");
    std::fs::create_dir_all("target/bench/fit").unwrap();
    std::fs::write("target/bench/fit/table.md", out).unwrap();
}
