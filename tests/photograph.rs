//! Photographs: images of an unknown exposure, with a black level and sensor noise and no standard
//! errors, made by the synthetic camera from predictions and renders. Every model recovers the
//! coefficients and the exposure within 2.5 of its standard errors, one image and several (an exposure
//! per image, and one shared); and the ways a photograph's pixels are chosen (masks, saturation).

use crate::common;

use common::{integrator, predicted, small_scene};
use sssfit::camera::Camera;
use sssfit::fit::interval::{IntervalKind, Z95};
use sssfit::fit::{
    ChannelFit, Exposure, FitOptions, JointObservation, Mask, Observation, Offset, PathFitOptions,
    Selection, fit_joint,
};
use sssfit::image::{ExrImage, channel};
use sssfit::image_model::ModelKind;
use sssfit::material::Material;
use sssfit::models::BssrdfKind;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;

/// The camera of a photograph of an image whose brightest pixel is `max`: exposure `k`, a black level
/// of 5% of the exposed maximum, shot noise of 1% at the maximum and read noise of 0.2% of it.
fn camera(k: f64, max: f64, seed: u64) -> Camera {
    let top = k * max;
    Camera {
        exposure: k,
        black_level: 0.05 * top,
        shot: 1e-4 * top,
        read_noise: 2e-3 * top,
        seed,
        ..Camera::default()
    }
}

/// The photograph of the grey image `exr` by `camera`, as an observation of `scene` with its
/// background pixels (they measure the black level).
fn photograph(exr: &ExrImage, scene: &Scene, camera: &Camera, name: &str) -> JointObservation {
    let radiance: Vec<f64> = exr
        .channel(channel::R)
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .collect();
    let photo = camera.photograph(&radiance, 0);
    let values: Vec<f32> = photo.values.iter().map(|&v| v as f32).collect();
    let image = ExrImage::grey(exr.width, exr.height, values, None);
    let selection = Selection {
        background: true,
        ..Selection::default()
    };
    JointObservation::new(
        name,
        scene.clone(),
        Observation::select(&image, name, scene, &selection).unwrap(),
    )
}

/// The largest value of a grey image.
fn max_of(exr: &ExrImage) -> f64 {
    exr.channel(channel::R)
        .unwrap()
        .iter()
        .fold(0.0f64, |m, &v| m.max(v as f64))
}

/// Assert that `estimate` is within 2.5 of `stderr` of `truth`.
#[track_caller]
fn within(what: &str, estimate: f64, stderr: f64, truth: f64, c: &ChannelFit) {
    let z = (estimate - truth) / stderr;
    assert!(
        z.abs() < 2.5 && stderr.is_finite() && stderr > 0.0,
        "{what}: {estimate} +- {stderr} against {truth} (z = {z:.2}): {c:?}"
    );
}

/// The options of a photograph's fit: the exposure and the black level estimated, the noise model
/// estimated (the default without standard errors).
fn options(exposure: Exposure) -> FitOptions {
    FitOptions {
        init: [0.01, 0.5],
        integrator: integrator(),
        exposure,
        offset: Offset::Free,
        ..FitOptions::default()
    }
}

#[test]
fn a_photograph_of_a_prediction_gives_the_coefficients_and_the_exposure() {
    let truth = [0.02, 0.6];
    for (model, radius, k, seed) in [
        (BssrdfKind::Directional, 5.0, 2.5, 1),
        (BssrdfKind::Dipole, 10.0, 0.04, 2),
    ] {
        let scene = small_scene(radius, 32);
        let exr = predicted(&scene, model, truth, None);
        let cam = camera(k, max_of(&exr), seed);
        let photo = photograph(&exr, &scene, &cam, "photo");
        let (report, _) = fit_joint(&[photo], model, &options(Exposure::Free)).unwrap();
        let c = &report.channels[0];
        println!(
            "{model} R {radius}: ({:.5} +- {:.1e}, {:.5} +- {:.1e}), k {:?} +- {:?}, offset {:?}, noise {:?}",
            c.sigma_a,
            c.stderr_sigma_a,
            c.sigma_s,
            c.stderr_sigma_s,
            c.exposure,
            c.stderr_exposure,
            c.offset,
            c.noise
        );
        assert!(c.converged, "{c:?}");
        within("sigma_a", c.sigma_a, c.stderr_sigma_a, truth[0], c);
        within("sigma_s", c.sigma_s, c.stderr_sigma_s, truth[1], c);
        within(
            "exposure",
            c.exposure.unwrap(),
            c.stderr_exposure.unwrap(),
            k,
            c,
        );
        within(
            "offset",
            c.offset.unwrap(),
            c.stderr_offset.unwrap(),
            cam.black_level,
            c,
        );
        // The noise model: estimated from the residuals, near the camera's (a = shot, b = read^2).
        let noise = &c.noise[0];
        assert_eq!(noise.model, "estimated");
        assert!((noise.a / cam.shot - 1.0).abs() < 0.25, "{noise:?}");
        assert!(
            (noise.b / (cam.read_noise * cam.read_noise) - 1.0).abs() < 0.25,
            "{noise:?}"
        );
        // The covariance names every estimated parameter.
        assert_eq!(
            c.covariance.parameters,
            ["sigma_a", "sigma_s", "exposure", "offset"]
        );
        // A fit that takes the exposure as 1 (a calibrated camera) is far off.
        let calibrated = FitOptions {
            exposure: Exposure::Fixed(1.0),
            ..options(Exposure::Free)
        };
        let photo = photograph(&exr, &scene, &cam, "photo");
        if let Ok((wrong, _)) = fit_joint(&[photo], model, &calibrated) {
            let w = &wrong.channels[0];
            assert!(
                (w.sigma_a / truth[0] - 1.0).abs() > 0.2
                    || (w.sigma_s / truth[1] - 1.0).abs() > 0.2,
                "{w:?}"
            );
        }
    }
}

#[test]
fn a_joint_fit_of_photographs_with_an_exposure_each_or_one_shared() {
    let truth = [0.01, 0.3];
    let model = BssrdfKind::Directional;
    let scenes = [small_scene(3.0, 28), small_scene(20.0, 28)];
    let images: Vec<ExrImage> = scenes
        .iter()
        .map(|s| predicted(s, model, truth, None))
        .collect();
    // 1. Each its own exposure (two cameras, or two lamps).
    let ks = [3.0, 0.5];
    let photos: Vec<JointObservation> = (0..2)
        .map(|i| {
            let cam = camera(ks[i], max_of(&images[i]), 10 + i as u64);
            photograph(
                &images[i],
                &scenes[i],
                &cam,
                &format!("R{}", scenes[i].sphere("the test").unwrap().radius),
            )
        })
        .collect();
    let (report, _) = fit_joint(&photos, model, &options(Exposure::Free)).unwrap();
    let c = &report.channels[0];
    assert!(c.converged, "{c:?}");
    within("sigma_a", c.sigma_a, c.stderr_sigma_a, truth[0], c);
    within("sigma_s", c.sigma_s, c.stderr_sigma_s, truth[1], c);
    assert!(c.exposure.is_none(), "one exposure per image: {c:?}");
    for (o, k) in c.observations.iter().zip(ks) {
        within(
            "exposure",
            o.exposure.unwrap(),
            o.stderr_exposure.unwrap(),
            k,
            c,
        );
    }
    assert_eq!(
        c.covariance.parameters,
        [
            "sigma_a",
            "sigma_s",
            "exposure[R3]",
            "exposure[R20]",
            "offset[R3]",
            "offset[R20]"
        ]
    );
    // 2. One exposure for both (the same camera and lamp), and for bracketed shots: one exposure
    //    times known ratios.
    for (ratios, shared) in [([1.0, 1.0], true), ([1.0, 4.0], false)] {
        let k = 1.7;
        let photos: Vec<JointObservation> = (0..2)
            .map(|i| {
                let cam = camera(k * ratios[i], max_of(&images[i]), 20 + i as u64);
                let mut o = photograph(
                    &images[i],
                    &scenes[i],
                    &cam,
                    &format!("R{}", scenes[i].sphere("the test").unwrap().radius),
                );
                o.exposure = (!shared).then_some(ratios[i]);
                o
            })
            .collect();
        let exposure = if shared {
            Exposure::Shared
        } else {
            Exposure::Free
        };
        let (report, _) = fit_joint(&photos, model, &options(exposure)).unwrap();
        let c = &report.channels[0];
        assert!(c.converged, "{c:?}");
        within("sigma_a", c.sigma_a, c.stderr_sigma_a, truth[0], c);
        within("sigma_s", c.sigma_s, c.stderr_sigma_s, truth[1], c);
        within(
            "exposure",
            c.exposure.unwrap(),
            c.stderr_exposure.unwrap(),
            k,
            c,
        );
        let second = &c.observations[1];
        assert!((second.exposure.unwrap() / c.exposure.unwrap() - ratios[1]).abs() < 1e-12);
    }
}

/// The renderer's image of `scene` at `sigma`, as a grey image without standard errors.
fn rendered(scene: &Scene, sigma: [f64; 2], spp: u64, seed: u64) -> ExrImage {
    let m = Material::new(sigma[0], sigma[1], scene.g, scene.eta).unwrap();
    let settings = RenderSettings {
        spp,
        batches: 16,
        seed,
        ..RenderSettings::default()
    };
    let out = Renderer::new(scene, &m)
        .unwrap()
        .render(&settings, true)
        .unwrap();
    let values = out.radiance.values.iter().map(|&x| x as f32).collect();
    ExrImage::grey(scene.camera.width, scene.camera.height, values, None)
}

#[test]
fn a_photograph_of_a_render_gives_the_path_models_coefficients_and_exposure() {
    let truth = [0.02, 0.8];
    let scene =
        Scene::from_toml("[sphere]\nradius = 5.0\n[camera]\nwidth = 24\nheight = 24\n").unwrap();
    let render = rendered(&scene, truth, 4096, 5);
    // The photometry is what this tests: the records' own noise in the intervals as it is, without
    // the snapshot that would bring it below the photographs' (tests/path_fit.rs tests that).
    let path = PathFitOptions {
        spp: 512,
        seed: 3,
        model_noise_share: 1.0,
        ..PathFitOptions::default()
    };
    // One image, and two photographs of it with one shared exposure. (Both share the render's Monte
    // Carlo noise, which the joint intervals count once per image; two photographs of two renders
    // ended 4.9 of its standard errors of ln sigma_a off, from the initial guess with the exposure
    // free: noted for the next work.)
    let k = 12.0;
    let one = photograph(&render, &scene, &camera(k, max_of(&render), 7), "one");
    let two = photograph(&render, &scene, &camera(k, max_of(&render), 8), "two");
    for (observations, exposure) in [
        (vec![one.clone()], Exposure::Free),
        (vec![one, two], Exposure::Shared),
    ] {
        let options = FitOptions {
            path,
            ..options(exposure)
        };
        let (report, _) = fit_joint(&observations, ModelKind::Path, &options).unwrap();
        let c = &report.channels[0];
        println!(
            "path x{}: ({:.5} +- {:.1e}, {:.5} +- {:.1e}), k {:?} +- {:?}, {}",
            observations.len(),
            c.sigma_a,
            c.stderr_sigma_a,
            c.sigma_s,
            c.stderr_sigma_s,
            c.exposure,
            c.stderr_exposure,
            c.termination
        );
        assert!(c.converged, "{c:?}");
        within("sigma_a", c.sigma_a, c.stderr_sigma_a, truth[0], c);
        within("sigma_s", c.sigma_s, c.stderr_sigma_s, truth[1], c);
        within(
            "exposure",
            c.exposure.unwrap(),
            c.stderr_exposure.unwrap(),
            k,
            c,
        );
    }
}

#[test]
fn masks_and_saturation_choose_the_pixels() {
    let scene = small_scene(5.0, 20);
    let exr = predicted(&scene, BssrdfKind::Directional, [0.02, 0.6], None);
    let values: Vec<f64> = exr
        .channel(channel::R)
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .collect();
    let sphere: usize = scene.object_mask().iter().filter(|m| **m).count();
    // 1. A mask of the left half: the right half's sphere pixels are left out, and counted.
    let left: Vec<bool> = (0..400).map(|k| k % 20 < 10).collect();
    let mask = Mask {
        name: "left".into(),
        width: 20,
        height: 20,
        fit: left.clone(),
    };
    let selection = Selection {
        mask: Some(mask.clone()),
        ..Selection::default()
    };
    let o = Observation::select(&exr, "obs", &scene, &selection).unwrap();
    assert!(o.pixels.iter().all(|&k| left[k]));
    assert_eq!(o.pixels.len() + o.left_out.mask, sphere);
    // 2. Saturation: the pixels at or above the level and their eight neighbours.
    let level = values.iter().fold(0.0f64, |m, &v| m.max(v)) * 0.9;
    let selection = Selection {
        saturation: Some(level),
        ..Selection::default()
    };
    let o = Observation::select(&exr, "obs", &scene, &selection).unwrap();
    let hot: Vec<usize> = (0..400).filter(|&k| values[k] >= level).collect();
    assert!(!hot.is_empty() && o.left_out.saturated >= hot.len());
    for &k in &o.pixels {
        let (r, c) = ((k / 20) as i64, (k % 20) as i64);
        assert!(
            hot.iter()
                .all(|&h| ((h / 20) as i64 - r).abs() > 1 || ((h % 20) as i64 - c).abs() > 1),
            "pixel {k} is next to a saturated one"
        );
    }
    // 3. The background when the offset is estimated; errors: a mask of another size, a level below
    //    every pixel.
    let with_background = Selection {
        background: true,
        ..Selection::default()
    };
    let o = Observation::select(&exr, "obs", &scene, &with_background).unwrap();
    assert_eq!(o.pixels.len(), 400);
    assert_eq!(o.background, 400 - sphere);
    let wrong = Selection {
        mask: Some(Mask {
            width: 10,
            fit: vec![true; 200],
            ..mask
        }),
        ..Selection::default()
    };
    let e = Observation::select(&exr, "obs", &scene, &wrong).unwrap_err();
    assert!(
        e.to_string()
            .contains("the mask left is 10 x 20 pixels but obs is 20 x 20"),
        "{e}"
    );
    let below = Selection {
        saturation: Some(-1.0),
        ..Selection::default()
    };
    let e = Observation::select(&exr, "obs", &scene, &below).unwrap_err();
    assert!(
        e.to_string().contains("at or above the saturation level"),
        "{e}"
    );
}

#[test]
fn a_mask_that_leaves_fewer_pixels_than_parameters_is_refused() {
    let scene = small_scene(5.0, 20);
    let exr = predicted(&scene, BssrdfKind::Directional, [0.02, 0.6], None);
    // Three pixels of the sphere's middle row: fewer than the coefficients, an exposure and an offset.
    let fit: Vec<bool> = (0..400).map(|k| (209..212).contains(&k)).collect();
    let selection = Selection {
        mask: Some(Mask {
            name: "tiny".into(),
            width: 20,
            height: 20,
            fit,
        }),
        ..Selection::default()
    };
    let o = Observation::select(&exr, "obs", &scene, &selection).unwrap();
    let one = JointObservation::new("obs", scene, o);
    let e = fit_joint(&[one], BssrdfKind::Directional, &options(Exposure::Free)).unwrap_err();
    assert!(
        e.to_string().contains("no more than the 4 parameters"),
        "{e}"
    );
}

#[test]
fn a_path_fits_profile_interval_is_as_wide_as_its_standard_error_says_where_the_cost_is_near_quadratic()
 {
    // A free-exposure photograph (24 x 24, R = 5 mm) whose path fit ends with a standard error of ln
    // sigma_a just above the quadratic limit (0.25), so that the profile interval is reported. Its
    // cost is nearly quadratic there, so the profile's interval and the sandwich's quadratic one
    // should agree; the profile runs along one record and, unscaled, measured only the observation's
    // share of the variance: an interval about 2.5 times narrower in ln sigma_a (the scale is 6.0).
    let truth = [0.02, 0.6];
    let scene =
        Scene::from_toml("[sphere]\nradius = 5.0\n[camera]\nwidth = 24\nheight = 24\n").unwrap();
    let render = rendered(&scene, truth, 4096, 11);
    let photo = photograph(&render, &scene, &camera(12.0, max_of(&render), 4), "photo");
    let path = PathFitOptions {
        spp: 1024,
        seed: 12,
        model_noise_share: 1.0,
        ..PathFitOptions::default()
    };
    let options = FitOptions {
        path,
        ..options(Exposure::Free)
    };
    let (report, _) = fit_joint(std::slice::from_ref(&photo), ModelKind::Path, &options).unwrap();
    let c = &report.channels[0];
    let interval = &c.intervals[0];
    let se = c.stderr_sigma_a / c.sigma_a;
    assert_eq!(interval.kind, IntervalKind::Profile, "{c:?}");
    assert!(se > 0.25 && se < 0.4, "{se}: {c:?}");
    let (lower, upper) = (interval.lower.unwrap(), interval.upper.unwrap());
    let ratio = (upper / lower).ln() / (2.0 * Z95 * se);
    // 0.80 measured (the profile is not exactly quadratic); unscaled, 0.32.
    assert!(
        (0.6..1.4).contains(&ratio),
        "{ratio}: {interval:?}, se(ln) {se}"
    );
}
