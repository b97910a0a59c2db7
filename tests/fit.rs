//! Fits: self-consistency from far starts, coverage of the reported standard errors under noise, and
//! the error cases.

use crate::common;

use common::{integrator, noisy, predicted, small_scene};
use sssfit::fit::{
    FitError, FitOptions, JointObservation, Method, Observation, fit, fit_bssrdf, fit_joint,
};
use sssfit::forward::{ImageIntegral, IntegratorConfig};
use sssfit::image::{ExrImage, channel};
use sssfit::image_model::ImageModel;
use sssfit::image_model::ModelKind;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::progress::Progress;

#[test]
fn self_consistent_fits_recover_the_parameters_from_far_starts() {
    // Starts one to two decades away; the gradient methods from all of them, Nelder-Mead from one
    // (it is the slow baseline). The observation is stored in f32 (as in an EXR), which limits the
    // recovery to about 1e-7.
    let truth = [0.01, 0.3];
    for radius in [1.0, 10.0, 100.0] {
        let scene = small_scene(radius, 24);
        for model in BssrdfKind::ALL {
            let exr = predicted(&scene, model, truth, None);
            let obs = Observation::from_exr(&exr, "prediction", &scene, false).unwrap();
            for (k, init) in [[0.1, 3.0], [0.001, 0.03], [0.5, 0.05]]
                .into_iter()
                .enumerate()
            {
                for (method, tolerance) in [
                    (Method::Lm, 1e-6),
                    (Method::Lbfgs, 1e-6),
                    (Method::NelderMead, 1e-4),
                ] {
                    if method == Method::NelderMead && k != 1 {
                        continue;
                    }
                    let options = FitOptions {
                        method,
                        init,
                        integrator: integrator(),
                        ..FitOptions::default()
                    };
                    let (report, _) = fit(&scene, model, &obs, &options).unwrap();
                    let c = &report.channels[0];
                    let err = ((c.sigma_a - truth[0]) / truth[0])
                        .abs()
                        .max(((c.sigma_s - truth[1]) / truth[1]).abs());
                    println!(
                        "R {radius} {model} {method} from {init:?}: ({:.8}, {:.8}) err {err:.1e}, {} it, {} res, {} jac, {} phases, {}",
                        c.sigma_a,
                        c.sigma_s,
                        c.iterations,
                        c.residual_evaluations,
                        c.jacobian_evaluations,
                        c.phases,
                        c.termination
                    );
                    assert!(
                        err < tolerance,
                        "R {radius} {model} {method} from {init:?}: relative error {err:.2e} ({c:?})"
                    );
                    assert!(c.converged);
                }
            }
        }
    }
}

#[test]
fn reported_standard_errors_cover_the_truth_under_noise() {
    let truth = [0.02, 0.5];
    let scene = small_scene(5.0, 24);
    let clean = predicted(&scene, BssrdfKind::Directional, truth, None);
    let max = clean
        .channel(channel::R)
        .unwrap()
        .iter()
        .fold(0.0f32, |a, &b| a.max(b)) as f64;
    let sigma = 0.02 * max;
    let (mut inside, mut total, mut z2) = ([0; 2], 0, [0.0; 2]);
    for seed in 0..60 {
        let obs =
            Observation::from_exr(&noisy(&clean, &scene, sigma, seed), "noisy", &scene, false)
                .unwrap();
        let options = FitOptions {
            integrator: integrator(),
            ..FitOptions::default()
        };
        let (report, _) = fit(&scene, BssrdfKind::Directional, &obs, &options).unwrap();
        let c = &report.channels[0];
        assert!(c.converged, "seed {seed}: {c:?}");
        // Weighted by 1/stderr^2 with the true noise: the residual variance is about 1.
        assert!(
            (c.residual_variance - 1.0).abs() < 0.25,
            "seed {seed}: s^2 = {}",
            c.residual_variance
        );
        for (k, (estimate, se)) in [(c.sigma_a, c.stderr_sigma_a), (c.sigma_s, c.stderr_sigma_s)]
            .into_iter()
            .enumerate()
        {
            let z = (estimate - truth[k]) / se;
            z2[k] += z * z;
            if z.abs() <= 3.0 {
                inside[k] += 1;
            }
        }
        total += 1;
    }
    // At least 90% within 3 reported standard errors (99.7% expected), and calibrated on average.
    for k in 0..2 {
        assert!(
            inside[k] as f64 >= 0.9 * total as f64,
            "parameter {k}: {} of {total}",
            inside[k]
        );
        let rms = (z2[k] / total as f64).sqrt();
        assert!((0.6..1.5).contains(&rms), "parameter {k}: rms z {rms}");
    }
}

#[test]
fn bad_observations_are_refused_with_a_clear_message() {
    let scene = small_scene(5.0, 16);
    let clean = predicted(&scene, BssrdfKind::Directional, [0.02, 0.5], None);
    // The wrong size.
    let other = small_scene(5.0, 20);
    let e = Observation::from_exr(&clean, "obs.exr", &other, false).unwrap_err();
    assert!(
        e.to_string().contains("16 x 16") && e.to_string().contains("20 x 20"),
        "{e}"
    );
    // Non-finite values in sphere pixels: refused, or left out on request.
    let mask = scene.object_mask();
    let first = mask.iter().position(|m| *m).unwrap();
    let mut nan = clean.clone();
    for (_, v) in nan.channels.iter_mut() {
        v[first] = f32::NAN;
    }
    let e = Observation::from_exr(&nan, "obs.exr", &scene, false).unwrap_err();
    assert!(
        e.to_string().contains("non-finite") && e.to_string().contains("--ignore-nonfinite"),
        "{e}"
    );
    let obs = Observation::from_exr(&nan, "obs.exr", &scene, true).unwrap();
    assert_eq!(obs.left_out.nonfinite, 1);
    assert_eq!(obs.pixels.len(), mask.iter().filter(|m| **m).count() - 1);
    // Every sphere pixel non-finite: nothing to fit.
    let mut all_nan = clean.clone();
    for (_, v) in all_nan.channels.iter_mut() {
        v.iter_mut().for_each(|x| *x = f32::INFINITY);
    }
    let e = Observation::from_exr(&all_nan, "obs.exr", &scene, true).unwrap_err();
    assert!(e.to_string().contains("no pixel to fit"), "{e}");
    // All zero.
    let mut zero = clean.clone();
    for (_, v) in zero.channels.iter_mut() {
        v.iter_mut().for_each(|x| *x = 0.0);
    }
    let e = Observation::from_exr(&zero, "obs.exr", &scene, false).unwrap_err();
    assert!(e.to_string().contains("zero in every sphere pixel"), "{e}");
    // No radiance channel.
    let odd = ExrImage {
        channels: vec![("A".into(), vec![1.0; 256]), ("Z".into(), vec![1.0; 256])],
        ..clean.clone()
    };
    let e = Observation::from_exr(&odd, "obs.exr", &scene, false).unwrap_err();
    assert!(e.to_string().contains("A, Z"), "{e}");
    // An invalid initial guess.
    let obs = Observation::from_exr(&clean, "obs.exr", &scene, false).unwrap();
    let options = FitOptions {
        init: [-1.0, 0.5],
        integrator: integrator(),
        ..FitOptions::default()
    };
    assert!(matches!(
        fit(&scene, BssrdfKind::Directional, &obs, &options),
        Err(FitError::Init(_))
    ));
}

#[test]
fn an_observation_no_model_can_explain_diverges_clearly() {
    // Fifty times brighter than the brightest image the model can make: sigma_s runs off to infinity.
    let scene = small_scene(5.0, 16);
    let mut bright = predicted(&scene, BssrdfKind::Directional, [0.02, 0.5], None);
    for (_, v) in bright.channels.iter_mut() {
        v.iter_mut().for_each(|x| *x *= 50.0);
    }
    let obs = Observation::from_exr(&bright, "obs.exr", &scene, false).unwrap();
    for method in [Method::Lm, Method::Lbfgs] {
        let options = FitOptions {
            method,
            integrator: integrator(),
            ..FitOptions::default()
        };
        match fit(&scene, BssrdfKind::Directional, &obs, &options) {
            Err(FitError::Diverged { reason, .. }) => {
                assert!(
                    reason.contains("left the range") || reason.contains("still moving"),
                    "{reason}"
                )
            }
            Err(other) => panic!("{method}: expected a divergence, got {other}"),
            Ok((report, _)) => panic!("{method}: expected a divergence, got {:?}", report.channels),
        }
    }
}

#[test]
fn rgb_channels_are_fitted_one_by_one() {
    let scene = small_scene(5.0, 16);
    let truths = [[0.01, 0.5], [0.03, 0.4], [0.1, 0.3]];
    let mut channels = Vec::new();
    for (name, truth) in ["R", "G", "B"].iter().zip(truths) {
        let exr = predicted(&scene, BssrdfKind::Dipole, truth, None);
        channels.push((name.to_string(), exr.channel(channel::R).unwrap().to_vec()));
    }
    let exr = ExrImage {
        width: 16,
        height: 16,
        channels,
        attributes: Vec::new(),
    };
    let obs = Observation::from_exr(&exr, "rgb", &scene, false).unwrap();
    assert_eq!(obs.channels.len(), 3);
    let options = FitOptions {
        integrator: integrator(),
        ..FitOptions::default()
    };
    let (report, _) = fit(&scene, BssrdfKind::Dipole, &obs, &options).unwrap();
    for (c, truth) in report.channels.iter().zip(truths) {
        assert!(((c.sigma_a - truth[0]) / truth[0]).abs() < 1e-5, "{c:?}");
        assert!(((c.sigma_s - truth[1]) / truth[1]).abs() < 1e-5, "{c:?}");
    }
    assert_eq!(
        report
            .channels
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>(),
        ["R", "G", "B"]
    );
}

/// Observations of several scenes for a joint fit: the forward model's predictions at `truth`.
fn joint_observations(
    scenes: &[(f64, usize)],
    model: BssrdfKind,
    truth: [f64; 2],
) -> Vec<JointObservation> {
    scenes
        .iter()
        .map(|&(radius, size)| {
            let scene = small_scene(radius, size);
            let exr = predicted(&scene, model, truth, None);
            let observation = Observation::from_exr(&exr, "prediction", &scene, false).unwrap();
            JointObservation {
                name: format!("R{radius}"),
                scene,
                observation,
                exposure: None,
            }
        })
        .collect()
}

#[test]
fn joint_self_fits_recover_the_coefficients() {
    // Spheres of 2 and 30 mm (and images of different sizes), one view lit from the side: predictions
    // at the truth, fitted from a decade away. f32 observations limit the recovery to about 1e-7.
    let truth = [0.01, 0.3];
    for model in BssrdfKind::ALL {
        let mut observations = joint_observations(&[(2.0, 16), (30.0, 20)], model, truth);
        let mut side = small_scene(8.0, 16);
        side.light = sssfit::scene::Light::Directional {
            direction: glam::DVec3::new(0.6, 0.0, 0.8),
            irradiance: 1.0,
        };
        let exr = predicted(&side, model, truth, None);
        observations.push(JointObservation {
            name: "side".into(),
            observation: Observation::from_exr(&exr, "side", &side, false).unwrap(),
            scene: side,
            exposure: None,
        });
        // L-BFGS on the dipole only: on the directional dipole it takes 100 times longer than lm here.
        for (method, init, tolerance) in [
            (Method::Lm, [0.1, 3.0], 1e-6),
            (Method::Lm, [0.001, 0.05], 1e-6),
            (Method::Lbfgs, [0.1, 3.0], 1e-6),
            (Method::NelderMead, [0.001, 0.05], 1e-4),
        ] {
            if method != Method::Lm && model == BssrdfKind::Directional {
                continue;
            }
            let options = FitOptions {
                method,
                init,
                integrator: integrator(),
                ..FitOptions::default()
            };
            let fitted = fit_bssrdf(&observations, model, &options).unwrap();
            let (report, problems) = (&fitted.report, &fitted.problems);
            let c = &report.channels[0];
            let err = ((c.sigma_a - truth[0]) / truth[0])
                .abs()
                .max(((c.sigma_s - truth[1]) / truth[1]).abs());
            println!(
                "{model} {method} {init:?}: {:.2} s, {} phases, {} iterations, {} evaluations",
                c.wall_seconds, c.phases, c.iterations, c.residual_evaluations
            );
            assert!(
                err < tolerance,
                "{model} {method} from {init:?}: {err:.2e} ({c:?})"
            );
            assert!(c.converged, "{c:?}");
            // Each observation's share: its own pixels, its E' at rounding level, the costs adding up.
            assert_eq!(c.observations.len(), 3);
            assert_eq!(report.observations.len(), 3);
            let pixels: usize = c.observations.iter().map(|o| o.pixels).sum();
            assert_eq!(pixels, c.pixels);
            assert_eq!(pixels, problems[0].len());
            let cost: f64 = c.observations.iter().map(|o| o.cost).sum();
            assert!(
                (cost - c.cost).abs() <= 1e-6 * c.cost.max(1e-30),
                "{cost} vs {}",
                c.cost
            );
            for o in &c.observations {
                assert!(o.e_prime < 1e-6, "{o:?}");
            }
        }
    }
}

#[test]
fn a_joint_fit_of_one_observation_is_the_single_fit() {
    let truth = [0.02, 0.5];
    let scene = small_scene(5.0, 16);
    let clean = predicted(&scene, BssrdfKind::Directional, truth, None);
    let noisy_exr = noisy(&clean, &scene, 1e-3, 7);
    let observation = Observation::from_exr(&noisy_exr, "noisy", &scene, false).unwrap();
    let options = FitOptions {
        integrator: integrator(),
        ..FitOptions::default()
    };
    let (single, _) = fit(&scene, BssrdfKind::Directional, &observation, &options).unwrap();
    let joint = [JointObservation {
        name: "one".into(),
        scene,
        observation,
        exposure: None,
    }];
    let (report, _) = fit_joint(&joint, BssrdfKind::Directional, &options).unwrap();
    let (a, b) = (&single.channels[0], &report.channels[0]);
    for (x, y) in [
        (a.sigma_a, b.sigma_a),
        (a.sigma_s, b.sigma_s),
        (a.stderr_sigma_a, b.stderr_sigma_a),
        (a.stderr_sigma_s, b.stderr_sigma_s),
        (a.cost, b.cost),
        (a.e_prime, b.e_prime),
    ] {
        assert!((x - y).abs() <= 1e-12 * x.abs(), "{x} vs {y}");
    }
    assert!(report.weighted);
}

#[test]
fn joint_fits_weight_each_observation_by_its_own_standard_errors() {
    // Two images with noise of very different size: weighted by their own standard errors, each
    // image's residual variance is about 1 (an unweighted or commonly weighted fit would give the quiet
    // image a variance far from 1).
    let truth = [0.02, 0.5];
    let mut observations = Vec::new();
    for (radius, relative, seed) in [(3.0, 0.002, 11), (20.0, 0.05, 12)] {
        let scene = small_scene(radius, 20);
        let clean = predicted(&scene, BssrdfKind::Directional, truth, None);
        let max = clean
            .channel(channel::R)
            .unwrap()
            .iter()
            .fold(0.0f32, |a, &b| a.max(b)) as f64;
        let exr = noisy(&clean, &scene, relative * max, seed);
        observations.push(JointObservation {
            name: format!("R{radius}"),
            observation: Observation::from_exr(&exr, "noisy", &scene, false).unwrap(),
            scene,
            exposure: None,
        });
    }
    let options = FitOptions {
        integrator: integrator(),
        ..FitOptions::default()
    };
    let (report, _) = fit_joint(&observations, BssrdfKind::Directional, &options).unwrap();
    let c = &report.channels[0];
    assert!(c.converged, "{c:?}");
    for o in &c.observations {
        assert!((o.residual_variance - 1.0).abs() < 0.3, "{o:?}");
    }
    for (k, (estimate, se)) in [(c.sigma_a, c.stderr_sigma_a), (c.sigma_s, c.stderr_sigma_s)]
        .into_iter()
        .enumerate()
    {
        assert!((estimate - truth[k]).abs() < 4.0 * se, "{c:?}");
    }
}

/// The quadrature's worst estimated error `[value, gradients]` of `model` at `sigma` over the images of
/// `observations`, each from its own forward model built from scratch for `reference` under `config`.
fn worst_estimate(
    observations: &[JointObservation],
    model: BssrdfKind,
    config: IntegratorConfig,
    reference: &Material,
    sigma: [f64; 2],
) -> [f64; 2] {
    let mut worst = [0.0f64; 2];
    for o in observations {
        let fm =
            ImageIntegral::build_for(&o.scene, config, reference, Progress::hidden(), &[model])
                .unwrap();
        let m = Material::new(sigma[0], sigma[1], o.scene.g, o.scene.eta).unwrap();
        let e = match model {
            BssrdfKind::Directional => fm.error_estimate(&DirectionalDipole, &m),
            BssrdfKind::Dipole => fm.error_estimate(&ClassicDipole, &m),
        }
        .unwrap();
        worst = [
            worst[0].max(e.worst_value()),
            worst[1].max(e.worst_gradient()),
        ];
    }
    worst
}

#[test]
fn a_joint_fit_under_a_tolerance_reports_the_worst_estimated_error_of_its_images() {
    // Spheres of 2 and 30 mm, fitted from a decade away at the tolerance 1e-3: the report's estimate at
    // the optimum is within the tolerance (gradients 10 times it) and is the worst of the two images'
    // own estimates at the material their rules' levels were chosen at, from forward models built
    // independently for it.
    let truth = [0.02, 0.6];
    let observations = joint_observations(&[(2.0, 12), (30.0, 14)], BssrdfKind::Directional, truth);
    let config = IntegratorConfig::with_tolerance(1e-3);
    let options = FitOptions {
        init: [0.2, 6.0],
        integrator: config,
        ..FitOptions::default()
    };
    let fitted = fit_bssrdf(&observations, BssrdfKind::Directional, &options).unwrap();
    let (report, problems) = (&fitted.report, &fitted.problems);
    assert_eq!(report.tolerance, Some(1e-3));
    let c = &report.channels[0];
    assert!(c.converged, "{c:?}");
    let [value, gradient] = c.estimated_error.expect("an estimate under a tolerance");
    assert!(value <= 1e-3 && gradient <= 1e-2, "{:?}", c.estimated_error);
    // Every member was re-centred on the same reference; their rules' levels were chosen at one
    // material, within 2e-4 of the optimum (in ln sigma; re-centrings that keep the levels may have
    // followed): the report gives their estimate there, that of forward models built for that
    // material from scratch.
    let reference = *problems[0].members()[0].model().reference();
    let chosen = problems[0].members()[0]
        .model()
        .integral()
        .unwrap()
        .chosen_error()
        .unwrap()
        .0;
    for m in problems[0].members() {
        assert_eq!(m.model().reference(), &reference);
        assert_eq!(
            m.model().integral().unwrap().chosen_error().unwrap().0,
            chosen
        );
    }
    let moved = (c.sigma_a / chosen.sigma_a)
        .ln()
        .abs()
        .max((c.sigma_s / chosen.sigma_s).ln().abs());
    assert!(
        moved <= 2e-4,
        "the optimum {moved:e} from the rules' material"
    );
    let want = worst_estimate(
        &observations,
        BssrdfKind::Directional,
        config,
        &chosen,
        [chosen.sigma_a, chosen.sigma_s],
    );
    for (got, want) in [value, gradient].into_iter().zip(want) {
        assert!((got - want).abs() <= 1e-12 * want, "{got:e} vs {want:e}");
    }
    // The same joint fit with a fixed rule reports no estimate.
    let fixed = FitOptions {
        init: [0.2, 6.0],
        integrator: integrator(),
        ..FitOptions::default()
    };
    let (report, _) = fit_joint(&observations, BssrdfKind::Directional, &fixed).unwrap();
    assert_eq!(report.tolerance, None);
    assert_eq!(report.channels[0].estimated_error, None);
}

#[test]
fn bad_joint_fits_name_the_observation() {
    let truth = [0.02, 0.5];
    let options = FitOptions {
        integrator: integrator(),
        ..FitOptions::default()
    };
    // A single non-RGB channel beside an RGB observation.
    let mut observations = joint_observations(&[(2.0, 16), (10.0, 16)], BssrdfKind::Dipole, truth);
    let scene = observations[1].scene.clone();
    let y = predicted(&scene, BssrdfKind::Dipole, truth, None);
    let y = ExrImage {
        channels: vec![("Y".into(), y.channel(channel::R).unwrap().to_vec())],
        ..y
    };
    observations[1].observation = Observation::from_exr(&y, "y", &scene, false).unwrap();
    observations[1].name = "luminance.exr".into();
    let e = fit_joint(&observations, BssrdfKind::Dipole, &options).unwrap_err();
    assert!(
        matches!(e, FitError::Observation(_)) && e.to_string().contains("luminance.exr"),
        "{e}"
    );
    // Another material.
    let mut observations = joint_observations(&[(2.0, 16), (10.0, 16)], BssrdfKind::Dipole, truth);
    observations[1].scene.eta = 1.5;
    observations[1].name = "glass".into();
    let e = fit_joint(&observations, BssrdfKind::Dipole, &options).unwrap_err();
    assert!(
        e.to_string().contains("glass") && e.to_string().contains("eta"),
        "{e}"
    );
    // No observation; path-model settings out of range.
    assert!(fit_joint(&[], BssrdfKind::Dipole, &options).is_err());
    let observations = joint_observations(&[(2.0, 16)], BssrdfKind::Dipole, truth);
    let mut odd = options.clone();
    odd.path.spp = 100;
    let e = fit_joint(&observations, ModelKind::Path, &odd).unwrap_err();
    assert!(matches!(e, FitError::Setting(_)), "{e}");
}

#[test]
fn a_grey_observation_joins_an_rgb_one_in_every_channel() {
    // The second image has R, G and B that differ (in a background pixel, which is not fitted): the
    // joint fit has three channels, and the grey first image takes part in each of them.
    let truth = [0.02, 0.5];
    let mut observations = joint_observations(&[(2.0, 16), (10.0, 16)], BssrdfKind::Dipole, truth);
    let scene = observations[1].scene.clone();
    let mut rgb = predicted(&scene, BssrdfKind::Dipole, truth, None);
    let background = scene.object_mask().iter().position(|m| !m).unwrap();
    rgb.channels[2].1[background] += 1.0;
    observations[1].observation = Observation::from_exr(&rgb, "rgb", &scene, false).unwrap();
    assert_eq!(observations[1].observation.channels.len(), 3);
    let options = FitOptions {
        integrator: integrator(),
        ..FitOptions::default()
    };
    let (report, _) = fit_joint(&observations, BssrdfKind::Dipole, &options).unwrap();
    let names: Vec<&str> = report.channels.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["R", "G", "B"]);
    for c in &report.channels {
        assert_eq!(c.observations.len(), 2);
        assert!(((c.sigma_a - truth[0]) / truth[0]).abs() < 1e-6, "{c:?}");
        assert!(((c.sigma_s - truth[1]) / truth[1]).abs() < 1e-6, "{c:?}");
    }
}

/// An observation brighter than any absorbing sphere of the model can be (the prediction at
/// `(0.001, 0.3)` times 1.3): the fit ends with `sigma_a` at its lower limit.
fn boundary_fit() -> sssfit::fit::Fitted<sssfit::forward::BssrdfImage> {
    let scene = small_scene(5.0, 20);
    let exr = predicted(&scene, BssrdfKind::Dipole, [0.001, 0.3], None);
    let bright: Vec<f32> = exr
        .channel(channel::R)
        .unwrap()
        .iter()
        .map(|v| 1.3 * v)
        .collect();
    let exr = sssfit::image::ExrImage::grey(exr.width, exr.height, bright, None);
    let obs = Observation::from_exr(&exr, "bright", &scene, false).unwrap();
    let options = FitOptions {
        init: [0.01, 0.3],
        integrator: integrator(),
        ..FitOptions::default()
    };
    let one = JointObservation::new("bright", scene, obs);
    fit_bssrdf(&[one], BssrdfKind::Dipole, &options).unwrap()
}

#[test]
fn a_boundary_solution_has_the_free_coefficients_conditional_standard_error() {
    let fitted = boundary_fit();
    let c = &fitted.report.channels[0];
    assert_eq!(c.at_lower_limit, [true, false], "{c:?}");
    assert!(
        (c.sigma_a / sssfit::fit::SIGMA_RANGE.0 - 1.0).abs() < 1e-12,
        "{c:?}"
    );
    assert!(c.converged, "{c:?}");
    // No standard error for sigma_a, no correlation; sigma_s's conditional on sigma_a at its limit.
    let [se_a, se_s] = c.stderr();
    assert_eq!((se_a, c.correlation()), (None, None), "{c:?}");
    // Independently: central differences of the residuals in ln sigma_s give J_s; the conditional
    // variance of ln sigma_s is s^2 / (J_s^T J_s) with s^2 = cost / (N - 2), and sigma_s's standard
    // error is sigma_s times its square root (the delta method).
    let problem = &fitted.problems[0].members()[0];
    let p = [c.sigma_a.ln(), c.sigma_s.ln()];
    let h = 1e-5;
    let (up, down) = (
        problem.residuals([p[0], p[1] + h]),
        problem.residuals([p[0], p[1] - h]),
    );
    let jtj: f64 = up
        .iter()
        .zip(&down)
        .map(|(u, d)| ((u - d) / (2.0 * h)).powi(2))
        .sum();
    let r = problem.residuals(p);
    let s2 = r.iter().map(|x| x * x).sum::<f64>() / (r.len() as f64 - 2.0);
    let expected = c.sigma_s * (s2 / jtj).sqrt();
    let se_s = se_s.expect("sigma_s is free");
    assert!((se_s / expected - 1.0).abs() < 1e-5, "{se_s} vs {expected}");
    // The words, and the JSON's nulls.
    // sigma_a's one-sided 95% bound: where the profile cost (minimised over sigma_s) has risen by
    // 2.71 s^2, checked by a scan of sigma_s at the bound.
    let bound = &c.intervals[0];
    assert_eq!(
        bound.kind,
        sssfit::fit::interval::IntervalKind::UpperBound,
        "{c:?}"
    );
    let upper = bound.upper.expect("a bound within the range");
    let cost = |q: [f64; 2]| problem.residuals(q).iter().map(|x| x * x).sum::<f64>();
    let profile = (0..=400)
        .map(|i| cost([upper.ln(), p[1] - 0.2 + 0.001 * i as f64]))
        .fold(f64::INFINITY, f64::min);
    let rise = (profile - cost(p)) / s2;
    assert!(
        (rise / sssfit::fit::interval::CHI2_90 - 1.0).abs() < 0.02,
        "rise {rise} s^2"
    );
    assert_eq!(
        c.estimate_text(0, 4, 1),
        format!(
            "{:.4e} (at the lower limit; 95% below {upper:.1e})",
            c.sigma_a
        )
    );
    assert_eq!(
        c.estimate_text(1, 4, 1),
        format!(
            "{:.4e} +- {se_s:.1e} (conditional on sigma_a at its limit)",
            c.sigma_s
        )
    );
    assert_eq!(
        c.correlation_text(3),
        "no correlation: sigma_a at its lower limit"
    );
    let json: serde_json::Value = serde_json::to_value(c).unwrap();
    assert!(
        json["stderr_sigma_a"].is_null() && json["correlation"].is_null(),
        "{json}"
    );
    assert_eq!(json["stderr_sigma_s"].as_f64(), Some(se_s));
    assert_eq!(json["at_lower_limit"], serde_json::json!([true, false]));
    // The reproduction's table of such a fit: words and numbers, no inf or NaN.
    let case = sssfit::reproduce::Case {
        truth: [0.001, 0.3],
        radius: 5.0,
        observed: problem.prediction([c.sigma_a, c.sigma_s]),
        stderr: Vec::new(),
        cached: false,
        render_seconds: 0.0,
        fits: [c.clone(), c.clone(), c.clone()],
        predictions: std::array::from_fn(|_| problem.prediction([c.sigma_a, c.sigma_s])),
        weighted: false,
    };
    let table = sssfit::reproduce::table(&[case], 0);
    assert!(
        table.contains(&format!("(at the lower limit; 95% below {upper:.1e})")),
        "{table}"
    );
    assert!(
        table.contains(&format!(
            "+- {se_s:.1e} (conditional on sigma_a at its limit)"
        )),
        "{table}"
    );
    assert!(!table.contains("inf") && !table.contains("NaN"), "{table}");
}
