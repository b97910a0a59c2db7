//! The Cramer-Rao bounds of `sssfit sensitivity` against the spread of seeded noisy fits.

mod common;

use common::{integrator, noisy, predicted, small_scene};
use sssfit::fit::{FitOptions, Observation, fit};
use sssfit::image::channel;
use sssfit::material::Material;
use sssfit::models::ModelKind;
use sssfit::sensitivity::analyse;

#[test]
fn the_cramer_rao_bound_matches_the_spread_of_noisy_fits() {
    let truth = [0.02, 0.5];
    let scene = small_scene(5.0, 24);
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let noise_fraction = 0.02;
    let bound = analyse(
        &scene,
        ModelKind::Directional,
        &m,
        noise_fraction,
        integrator(),
    )
    .unwrap();
    let clean = predicted(&scene, ModelKind::Directional, truth, None);
    let max = clean
        .channel(channel::R)
        .unwrap()
        .iter()
        .fold(0.0f32, |a, &b| a.max(b)) as f64;
    assert!((bound.noise - noise_fraction * max).abs() < 1e-6 * bound.noise);
    let n = 100;
    let mut estimates = Vec::new();
    for seed in 1000..1000 + n {
        let obs = Observation::from_exr(
            &noisy(&clean, &scene, bound.noise, seed),
            "noisy",
            &scene,
            false,
        )
        .unwrap();
        let options = FitOptions {
            integrator: integrator(),
            ..FitOptions::default()
        };
        let (report, _) = fit(&scene, ModelKind::Directional, &obs, &options).unwrap();
        estimates.push([report.channels[0].sigma_a, report.channels[0].sigma_s]);
    }
    // The sample standard deviation of the estimates has a relative sampling error of about
    // 1 / sqrt(2 (n - 1)) = 7%: it must agree with the bound within 3 of those.
    let tolerance = 3.0 / (2.0 * (n as f64 - 1.0)).sqrt();
    for (k, crb) in [bound.crb_sigma_a, bound.crb_sigma_s]
        .into_iter()
        .enumerate()
    {
        let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n as f64;
        let sd = (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0))
            .sqrt();
        assert!(
            (sd / crb - 1.0).abs() < tolerance,
            "parameter {k}: spread {sd:.3e} vs bound {crb:.3e}"
        );
        // And the estimator is unbiased within its standard error.
        assert!(
            (mean - truth[k]).abs() < 4.0 * sd / (n as f64).sqrt(),
            "parameter {k}: mean {mean} vs {}",
            truth[k]
        );
    }
    // The correlation of the estimates agrees with the bound's too (sampling error ~ (1 - rho^2)/sqrt(n)).
    let means: Vec<f64> = (0..2)
        .map(|k| estimates.iter().map(|e| e[k]).sum::<f64>() / n as f64)
        .collect();
    let cov: f64 = estimates
        .iter()
        .map(|e| (e[0] - means[0]) * (e[1] - means[1]))
        .sum::<f64>()
        / (n as f64 - 1.0);
    let sds: Vec<f64> = (0..2)
        .map(|k| {
            (estimates
                .iter()
                .map(|e| (e[k] - means[k]).powi(2))
                .sum::<f64>()
                / (n as f64 - 1.0))
                .sqrt()
        })
        .collect();
    let rho = cov / (sds[0] * sds[1]);
    let rho_se = (1.0 - bound.correlation.powi(2)) / (n as f64).sqrt();
    assert!(
        (rho - bound.correlation).abs() < 4.0 * rho_se + 0.02,
        "correlation {rho} vs {}",
        bound.correlation
    );
}

#[test]
fn bad_settings_are_refused() {
    let scene = small_scene(5.0, 8);
    let m = Material::new(0.02, 0.5, 0.0, 1.33).unwrap();
    for noise in [0.0, -1.0, f64::NAN] {
        assert!(analyse(&scene, ModelKind::Dipole, &m, noise, integrator()).is_err());
    }
}
