//! How far the reference material of a fit's sample set may be from the estimate: the error of a
//! self-consistent fit whose sample set stays at a reference off the truth by a factor `1 + offset` in
//! both coefficients (so in `sigma_tr`), for the rule of re-centring in `src/fit` (docs/fitting.md).
//!
//! ```text
//! cargo run --release --example recentre_bias [-- --size N --samples N] [--build-only]
//! ```
//!
//! `--build-only` prints only the time to build the forward model and to re-centre one (built at
//! (0.01, 0.5) mm^-1) on the truth, best of 5, at each radius.
//!
//! For R = 1, 10, 100 mm and both models: the observation is the forward model's own prediction at the
//! truth (sigma_a = 0.01, sigma_s = 0.3 mm^-1; sample set at the truth; stored in f32, as in an EXR),
//! and one Levenberg-Marquardt solve (no re-centring) is run from the reference with the sample set
//! fixed at it. Prints the relative error of the estimate against the truth per offset, and the time to
//! build a forward model.

use sssfit::fit::{FitProblem, LmPoint, LmSettings, Observation, levenberg_marquardt_model};
use sssfit::forward::{BssrdfImage, ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::image::ExrImage;
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;
use std::time::Instant;

fn main() {
    let mut size = 128;
    let mut samples = 256;
    let mut build_only = false;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().expect("a value").parse().expect("a number");
        match a.as_str() {
            "--size" => size = value(),
            "--samples" => samples = value(),
            "--build-only" => build_only = true,
            other => panic!("unknown argument {other}"),
        }
    }
    let truth = [0.01, 0.3];
    let offsets = [
        0.0, 1e-3, -1e-3, 1e-2, -1e-2, 0.05, -0.05, 0.1, -0.1, 0.2, -0.2,
    ];
    let config = IntegratorConfig::of(IntegratorKind::Quadrature, samples);
    if build_only {
        for radius in [1.0, 10.0, 100.0] {
            let mut scene = Scene::paper_default(radius).unwrap();
            scene.camera.width = size;
            scene.camera.height = size;
            let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
            let best = (0..5)
                .map(|_| {
                    let start = Instant::now();
                    std::hint::black_box(ImageIntegral::new(&scene, config, &m).unwrap());
                    start.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min);
            let start_guess = Material::new(0.01, 0.5, scene.g, scene.eta).unwrap();
            let first = ImageIntegral::new(&scene, config, &start_guess).unwrap();
            let recentre = (0..5)
                .map(|_| {
                    let start = Instant::now();
                    std::hint::black_box(first.recentred(&m).unwrap());
                    start.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min);
            println!("R {radius}: build {best:.4} s, re-centre {recentre:.4} s");
        }
        return;
    }
    println!("{size} x {size}, quadrature {samples}/px; relative error of the estimate per offset");
    print!("| R | model | build (s) |");
    for o in offsets {
        print!(" {o:+} |");
    }
    println!();
    for radius in [1.0, 10.0, 100.0] {
        let mut scene = Scene::paper_default(radius).unwrap();
        scene.camera.width = size;
        scene.camera.height = size;
        let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
        let start = Instant::now();
        let fm = ImageIntegral::new(&scene, config, &m).unwrap();
        let build = start.elapsed().as_secs_f64();
        for model in BssrdfKind::ALL {
            let image = match model {
                BssrdfKind::Directional => fm.image(&DirectionalDipole, &m),
                BssrdfKind::Dipole => fm.image(&ClassicDipole, &m),
            };
            let v: Vec<f32> = image.values.iter().map(|&x| x as f32).collect();
            let exr = ExrImage::grey(size, size, v, None);
            let obs = Observation::from_exr(&exr, "prediction", &scene, false).unwrap();
            print!("| {radius} | {model} | {build:.3} |");
            for offset in offsets {
                let f = 1.0 + offset;
                let reference =
                    Material::new(truth[0] * f, truth[1] * f, scene.g, scene.eta).unwrap();
                let image = BssrdfImage::new(&scene, model, config, &reference).unwrap();
                let problem = FitProblem::new(
                    image,
                    obs.pixels.clone(),
                    &obs.channels[0].values,
                    vec![1.0; obs.pixels.len()],
                );
                let p0 = [reference.sigma_a.ln(), reference.sigma_s.ln()];
                let settings = LmSettings {
                    x_tol: problem.model().step_tolerance(),
                    ..LmSettings::default()
                };
                let lo = [p0[0] - 1.5, p0[1] - 1.5];
                let hi = [p0[0] + 1.5, p0[1] + 1.5];
                let out = levenberg_marquardt_model(&p0, &lo, &hi, &settings, |p| {
                    let o = problem.objective([p[0], p[1]]);
                    o.is_finite().then(|| LmPoint {
                        cost: o.cost,
                        gradient: nalgebra::DVector::from_column_slice(&o.gradient),
                        normal: nalgebra::DMatrix::from_fn(2, 2, |i, k| o.normal[(i, k)]),
                    })
                })
                .unwrap();
                let est = [out.params[0].exp(), out.params[1].exp()];
                let err = ((est[0] - truth[0]) / truth[0])
                    .abs()
                    .max(((est[1] - truth[1]) / truth[1]).abs());
                print!(" {err:.1e} |");
            }
            println!();
        }
    }
}
