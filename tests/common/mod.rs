//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod cli;
pub mod error_grid;
pub mod stress;

use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::image::{ExrImage, channel};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;

/// The paper's scene with a smaller image.
pub fn small_scene(radius: f64, size: usize) -> Scene {
    let mut scene = Scene::paper_default(radius).unwrap();
    scene.camera.width = size;
    scene.camera.height = size;
    scene
}

/// The integrator of the fit tests: the quadrature with 128 points per pixel.
pub fn integrator() -> IntegratorConfig {
    IntegratorConfig::of(IntegratorKind::Quadrature, 128)
}

/// The image predicted by the forward model, as an observation (R = G = B, optional stderr).
pub fn predicted(
    scene: &Scene,
    model: BssrdfKind,
    sigma: [f64; 2],
    stderr: Option<f64>,
) -> ExrImage {
    let m = Material::new(sigma[0], sigma[1], scene.g, scene.eta).unwrap();
    let fm = ImageIntegral::new(scene, integrator(), &m).unwrap();
    let image = match model {
        BssrdfKind::Directional => fm.image(&DirectionalDipole, &m),
        BssrdfKind::Dipole => fm.image(&ClassicDipole, &m),
    };
    let v: Vec<f32> = image.values.iter().map(|&x| x as f32).collect();
    let stderr = stderr.map(|s| vec![s as f32; image.values.len()]);
    ExrImage::grey(scene.camera.width, scene.camera.height, v, stderr)
}

/// Seeded Gaussian noise of standard deviation `sigma` on every sphere pixel, with the stderr channel.
pub fn noisy(exr: &ExrImage, scene: &Scene, sigma: f64, seed: u64) -> ExrImage {
    use rand::RngExt;
    let mut rng = sssfit::rng::stream(seed, 0);
    let mask = scene.object_mask();
    let clean = exr.channel(channel::R).unwrap();
    let values: Vec<f32> = clean
        .iter()
        .zip(&mask)
        .map(|(&v, &m)| {
            if !m {
                return v;
            }
            // Box-Muller.
            let (u1, u2): (f64, f64) = (rng.random(), rng.random());
            let z = (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            (v as f64 + sigma * z) as f32
        })
        .collect();
    let stderr = vec![sigma as f32; clean.len()];
    ExrImage::grey(exr.width, exr.height, values, Some(stderr))
}

/// Assert that `actual` rounds to the printed reference `printed` (a decimal or scientific literal):
/// `|actual - printed| <= half a unit in the last printed digit` (with a hair of slack for the
/// reference's own rounding).
#[track_caller]
pub fn assert_printed(actual: f64, printed: &str, what: &str) {
    let reference: f64 = printed.parse().expect("a number");
    let unit = last_digit_unit(printed);
    let tolerance = 0.5 * unit * (1.0 + 1e-6);
    assert!(
        (actual - reference).abs() <= tolerance,
        "{what}: {actual:.12e} does not round to the printed {printed} (|diff| = {:.3e} > {:.3e})",
        (actual - reference).abs(),
        tolerance
    );
}

/// The value of one unit in the last printed digit of a decimal literal such as `0.020059` or
/// `2.8245031e-01`.
pub fn last_digit_unit(printed: &str) -> f64 {
    let (mantissa, exponent) = match printed.find(['e', 'E']) {
        Some(i) => (&printed[..i], printed[i + 1..].parse::<i32>().unwrap()),
        None => (printed, 0),
    };
    let decimals = mantissa.find('.').map_or(0, |i| mantissa.len() - i - 1) as i32;
    10f64.powi(exponent - decimals)
}

/// Assert a relative difference no larger than `rel` (with an absolute floor `abs`).
#[track_caller]
pub fn assert_close(actual: f64, expected: f64, rel: f64, abs: f64, what: &str) {
    let diff = (actual - expected).abs();
    assert!(
        diff <= rel * expected.abs().max(actual.abs()) + abs,
        "{what}: {actual:.15e} vs {expected:.15e} (relative difference {:.3e})",
        diff / expected.abs().max(f64::MIN_POSITIVE)
    );
}

#[test]
fn last_digit_units() {
    assert_eq!(last_digit_unit("0.020059"), 1e-6);
    assert!((last_digit_unit("2.8245031e-01") - 1e-8).abs() < 1e-22);
    assert!((last_digit_unit("-1.6849432e-08") - 1e-15).abs() < 1e-29);
    assert_eq!(last_digit_unit("2"), 1.0);
}
