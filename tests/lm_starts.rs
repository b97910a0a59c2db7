//! Levenberg-Marquardt from far starts (issue 32): self-fits of the paper's scene with a 7.3 mm sphere
//! recovered to 1e-6 in at most 25 iterations over all phases, from (0.2, 2.0), from the corners of the
//! paper's range and from 3 times beyond them, both dipoles, with the fixed rule of 256 points (the
//! observation's own rule) and with the default integrator (the error control, whose rules at the
//! optimum are chosen within 1e-4 of it, `fit::recentre`); and Nelder-Mead at least 10 times dearer from
//! the far start. A 32 x 32 image keeps it quick; `examples/lm_starts.rs` gives the table at 128 x 128
//! (docs/benchmarks.md).

use crate::common::small_scene;
use sssfit::fit::{CORNERS, ChannelFit, FitOptions, Method, Observation, fit};
use sssfit::forward::{BssrdfImage, IntegratorConfig, IntegratorKind};
use sssfit::image::ExrImage;
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::models::BssrdfKind;
use sssfit::scene::Scene;

/// The truth of the self-fits (mm^-1).
const TRUTH: [f64; 2] = [0.023, 0.71];

/// The bound on lm's iterations, over all phases.
const MAX_ITERATIONS: usize = 25;

/// The model's own prediction at the truth with `integrator`, stored in f32 (as in an EXR).
fn observation(scene: &Scene, model: BssrdfKind, integrator: IntegratorConfig) -> Observation {
    let m = Material::new(TRUTH[0], TRUTH[1], scene.g, scene.eta).unwrap();
    let image = BssrdfImage::new(scene, model, integrator, &m).unwrap();
    let v: Vec<f32> = image.evaluate(&m).iter().map(|&x| x as f32).collect();
    let exr = ExrImage::grey(scene.camera.width, scene.camera.height, v, None);
    Observation::from_exr(&exr, "prediction", scene, false).unwrap()
}

/// (0.2, 2.0), the paper's corners, and the corners 3 times further out in both coefficients.
fn starts() -> Vec<[f64; 2]> {
    let beyond = CORNERS.map(|c| {
        let out = |x: f64, low: bool| if low { x / 3.0 } else { x * 3.0 };
        [out(c[0], c[0] < 0.01), out(c[1], c[1] < 0.5)]
    });
    std::iter::once([0.2, 2.0])
        .chain(CORNERS)
        .chain(beyond)
        .collect()
}

fn run(
    scene: &Scene,
    model: BssrdfKind,
    obs: &Observation,
    method: Method,
    init: [f64; 2],
    integrator: IntegratorConfig,
) -> ChannelFit {
    let options = FitOptions {
        method,
        init,
        integrator,
        ..FitOptions::default()
    };
    fit(scene, model, obs, &options).unwrap().0.channels[0].clone()
}

fn relative_error(c: &ChannelFit) -> f64 {
    ((c.sigma_a - TRUTH[0]) / TRUTH[0])
        .abs()
        .max(((c.sigma_s - TRUTH[1]) / TRUTH[1]).abs())
}

#[test]
fn lm_recovers_self_fits_from_far_starts_in_few_iterations() {
    let scene = small_scene(7.3, 32);
    let fixed = IntegratorConfig::of(IntegratorKind::Quadrature, 256);
    for integrator in [fixed, IntegratorConfig::default()] {
        for model in BssrdfKind::ALL {
            let obs = observation(&scene, model, integrator);
            for init in starts() {
                let c = run(&scene, model, &obs, Method::Lm, init, integrator);
                let err = relative_error(&c);
                let rule = integrator.describe();
                println!(
                    "{rule}: {model} from {init:?}: error {err:.1e}, {} iterations, {} evaluations, {} phases, {}",
                    c.iterations, c.residual_evaluations, c.phases, c.termination
                );
                assert!(c.converged, "{rule}: {model} from {init:?}: {c:?}");
                assert!(
                    err < 1e-6,
                    "{rule}: {model} from {init:?}: relative error {err:.2e}"
                );
                assert!(
                    c.iterations <= MAX_ITERATIONS,
                    "{rule}: {model} from {init:?}: {} iterations in {} phases",
                    c.iterations,
                    c.phases
                );
            }
        }
    }
}

#[test]
fn nelder_mead_needs_ten_times_lm_evaluations_from_a_far_start() {
    let scene = small_scene(7.3, 32);
    let model = BssrdfKind::Directional;
    let integrator = IntegratorConfig::default();
    let obs = observation(&scene, model, integrator);
    let lm = run(&scene, model, &obs, Method::Lm, [0.2, 2.0], integrator);
    let nm = run(
        &scene,
        model,
        &obs,
        Method::NelderMead,
        [0.2, 2.0],
        integrator,
    );
    println!(
        "lm {} evaluations, Nelder-Mead {} (error {:.1e})",
        lm.residual_evaluations,
        nm.residual_evaluations,
        relative_error(&nm)
    );
    assert!(relative_error(&nm) < 1e-4, "{nm:?}");
    assert!(
        nm.residual_evaluations >= 10 * lm.residual_evaluations,
        "Nelder-Mead {} against lm's {}",
        nm.residual_evaluations,
        lm.residual_evaluations
    );
}
