//! The quadrature's error control against the fixed rules, for docs/benchmarks.md: at R = 1, 10 and
//! 100 mm (the default 128 x 128 scene, the paper's material sigma_a = 0.01, sigma_s = 0.3 mm^-1, the
//! directional dipole), every fixed rule of 64 to 4096 points per pixel and every tolerance of 1e-2 to
//! 1e-6: the points per pixel (mean and largest), the time to build the forward model and of one
//! prediction with both gradient images, the worst estimated error, and the worst error of a pixel and
//! the relative L2 errors of the image and the worse gradient image against a converged quadrature
//! (16384 points per pixel).
//!
//! `cargo run --release --example error_bench` (about five minutes on 2 cores).

use sssfit::forward::{ForwardModel, IntegratorConfig, IntegratorKind, relative_errors};
use sssfit::image::Image;
use sssfit::material::Material;
use sssfit::models::{DirectionalDipole, ModelKind};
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

fn main() {
    let m = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
    let sigma = [m.sigma_a, m.sigma_s];
    println!(
        "| R (mm) | rule | points/px mean (max) | build (s) | image+grad (s) | estimated worst (value, gradient) | worst pixel (value, gradient) | image L2 err | gradient L2 err |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for radius in [1.0, 10.0, 100.0] {
        let scene = Scene::paper_default(radius).unwrap();
        let reference = ForwardModel::new(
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
            let fm = ForwardModel::build_for(
                &scene,
                config,
                &m,
                Progress::hidden(),
                &[ModelKind::Directional],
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
            println!(
                "| {radius} | {name} | {mean_points:.0} ({max_points}) | {build:.3} | {predict:.3} | {:.1e}, {:.1e} | {:.1e}, {:.1e} | {:.2e} | {:.2e} |",
                estimate.worst_value(),
                estimate.worst_gradient(),
                worst.0,
                worst.1,
                l2.0,
                l2.1
            );
        }
    }
}
