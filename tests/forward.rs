//! The forward model: the end-to-end sphere table, the integrators' error estimates, scale invariance,
//! exact gradient images, the mirror symmetry, the lit cap, and the EXR round trip.

use crate::common;

use common::assert_close;
use glam::DVec3;
use sssfit::forward::{ForwardError, ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::image::{channel, read_exr, write_exr};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::scene::{Scene, SurfaceView};

/// The end-to-end table of the model specification: (sigma_a, sigma_s, R, a in degrees, L_dir, L_J).
const TABLE: [(f64, f64, f64, f64, f64, f64); 13] = [
    (0.01, 1.0, 5.0, 45.0, 0.170501, 0.101083),
    (0.01, 1.0, 5.0, 0.0, 0.20912, 0.138479),
    (0.01, 1.0, 5.0, 90.0, 0.0443846, 0.0230251),
    (0.01, 1.0, 5.0, 110.0, 0.0194362, 0.0110513),
    (0.01, 1.0, 5.0, -30.0, 0.155723, 0.0981267),
    (0.1, 1.0, 5.0, 45.0, 0.115954, 0.0603010),
    (0.1, 1.0, 5.0, 0.0, 0.14290, 0.0851708),
    (0.1, 1.0, 5.0, 90.0, 0.0183623, 0.00696864),
    (0.1, 1.0, 5.0, 110.0, 0.00468300, 0.00162244),
    (0.01, 1.0, 1.0, 45.0, 0.0781598, 0.0341774),
    (0.01, 1.0, 1.0, 110.0, 0.0416425, 0.0140443),
    (0.5, 0.5, 5.0, 45.0, 0.0586878, 0.0153198),
    (0.5, 0.5, 5.0, 110.0, 0.000521503, 6.57619e-05),
];

fn view_at(radius: f64, a_deg: f64) -> SurfaceView {
    let a = a_deg.to_radians();
    let no = DVec3::new(a.sin(), 0.0, a.cos());
    let wo = DVec3::new(
        std::f64::consts::FRAC_1_SQRT_2,
        0.0,
        std::f64::consts::FRAC_1_SQRT_2,
    );
    SurfaceView {
        xo: radius * no,
        no,
        wo,
    }
}

fn forward(
    scene: &Scene,
    kind: IntegratorKind,
    samples: usize,
    reference: &Material,
) -> ImageIntegral {
    ImageIntegral::new(
        scene,
        IntegratorConfig {
            cache_bytes: 0,
            ..IntegratorConfig::of(kind, samples)
        },
        reference,
    )
    .unwrap()
}

#[test]
fn quadrature_reproduces_the_sphere_table() {
    for (sigma_a, sigma_s, radius, a, l_dir, l_j) in TABLE {
        let m = Material::new(sigma_a, sigma_s, 0.0, 1.33).unwrap();
        let fm = forward(
            &Scene::paper_default(radius).unwrap(),
            IntegratorKind::Quadrature,
            1024,
            &m,
        );
        let c = m.coefficients();
        let what = format!("({sigma_a}, {sigma_s}, R {radius}) at {a} deg");
        // The table is converged to about 1e-5, and to about 1e-4 at a = 0 (its own statement).
        let tolerance = 1e-4;
        assert_close(
            fm.radiance_at(&DirectionalDipole, &c, view_at(radius, a), 0),
            l_dir,
            tolerance,
            0.0,
            &format!("L_dir {what}"),
        );
        assert_close(
            fm.radiance_at(&ClassicDipole, &c, view_at(radius, a), 0),
            l_j,
            tolerance,
            0.0,
            &format!("L_J {what}"),
        );
    }
}

#[test]
fn monte_carlo_integrators_agree_within_their_standard_errors() {
    // Every row, both integrators, both models: z = (estimate - table) / stderr within 4, and the
    // standard errors are not absurdly large (a meaningful test: at most 5% of the value).
    let mut z_max: f64 = 0.0;
    for (k, (sigma_a, sigma_s, radius, a, l_dir, l_j)) in TABLE.into_iter().enumerate() {
        let m = Material::new(sigma_a, sigma_s, 0.0, 1.33).unwrap();
        let scene = Scene::paper_default(radius).unwrap();
        for kind in [IntegratorKind::Mc, IntegratorKind::Qmc] {
            let fm = forward(&scene, kind, 8192, &m);
            for (model, expected) in [(BssrdfKind::Directional, l_dir), (BssrdfKind::Dipole, l_j)] {
                let (value, stderr) = match model {
                    BssrdfKind::Directional => {
                        fm.radiance_and_stderr_at(&DirectionalDipole, &m, view_at(radius, a), k)
                    }
                    BssrdfKind::Dipole => {
                        fm.radiance_and_stderr_at(&ClassicDipole, &m, view_at(radius, a), k)
                    }
                };
                let stderr = stderr.expect("a Monte Carlo standard error");
                let z = (value - expected) / stderr;
                assert!(
                    z.abs() < 4.0,
                    "{kind} {model} row {k}: {value} vs {expected}, z = {z:.2}"
                );
                assert!(
                    stderr < 0.05 * expected,
                    "{kind} {model} row {k}: stderr {stderr} of {expected}"
                );
                z_max = z_max.max(z.abs());
            }
        }
    }
    assert!(z_max > 0.0);
}

#[test]
fn the_image_is_scale_invariant() {
    // (sigma, R) and (2 sigma, R / 2) give the same image, pixel by pixel.
    let small = |k: f64| {
        let mut scene = Scene::paper_default(1.0 / k).unwrap();
        scene.camera.width = 24;
        scene.camera.height = 24;
        let m = Material::new(0.01 * k, 1.0 * k, 0.0, 1.33).unwrap();
        let fm = forward(&scene, IntegratorKind::Quadrature, 128, &m);
        (
            fm.image(&DirectionalDipole, &m),
            fm.image(&ClassicDipole, &m),
        )
    };
    let (d1, j1) = small(1.0);
    let (d2, j2) = small(2.0);
    assert!(d1.max() > 0.0);
    assert!(d2.relative_l2(&d1) < 1e-12, "{}", d2.relative_l2(&d1));
    assert!(j2.relative_l2(&j1) < 1e-12, "{}", j2.relative_l2(&j1));
}

#[test]
fn gradient_images_agree_with_finite_differences() {
    let mut scene = Scene::paper_default(5.0).unwrap();
    scene.camera.width = 20;
    scene.camera.height = 20;
    let m = Material::new(0.02, 0.8, 0.0, 1.33).unwrap();
    for kind in [IntegratorKind::Quadrature, IntegratorKind::Qmc] {
        let fm = forward(&scene, kind, 128, &m);
        for model in BssrdfKind::ALL {
            let (image, [d_a, d_s]) = match model {
                BssrdfKind::Directional => fm.image_and_jacobian(&DirectionalDipole, &m),
                BssrdfKind::Dipole => fm.image_and_jacobian(&ClassicDipole, &m),
            };
            let at = |sa: f64, ss: f64| {
                let mm = Material::new(sa, ss, 0.0, 1.33).unwrap();
                match model {
                    BssrdfKind::Directional => fm.image(&DirectionalDipole, &mm),
                    BssrdfKind::Dipole => fm.image(&ClassicDipole, &mm),
                }
            };
            // The f64 image is the real part of the dual one.
            assert!(at(m.sigma_a, m.sigma_s).relative_l2(&image) < 1e-13);
            // Central differences with one Richardson step, per pixel.
            let fd = |f: &dyn Fn(f64) -> sssfit::image::Image, x: f64| {
                let h = 1e-3 * x;
                let d = |h: f64| {
                    let (p, q) = (f(x + h), f(x - h));
                    p.values
                        .iter()
                        .zip(&q.values)
                        .map(|(a, b)| (a - b) / (2.0 * h))
                        .collect::<Vec<_>>()
                };
                let (d1, d2) = (d(h), d(h / 2.0));
                sssfit::image::Image {
                    values: d1
                        .iter()
                        .zip(&d2)
                        .map(|(a, b)| (4.0 * b - a) / 3.0)
                        .collect(),
                    ..image.clone()
                }
            };
            let fa = fd(&|x| at(x, m.sigma_s), m.sigma_a);
            let fs = fd(&|x| at(m.sigma_a, x), m.sigma_s);
            assert!(
                d_a.relative_l2(&fa) < 1e-7,
                "{kind} {model} d/dsigma_a: {}",
                d_a.relative_l2(&fa)
            );
            assert!(
                d_s.relative_l2(&fs) < 1e-7,
                "{kind} {model} d/dsigma_s: {}",
                d_s.relative_l2(&fs)
            );
        }
    }
}

#[test]
fn the_default_scene_image_is_mirror_symmetric() {
    let mut scene = Scene::paper_default(2.0).unwrap();
    scene.camera.width = 32;
    scene.camera.height = 31;
    let m = Material::new(0.05, 1.0, 0.0, 1.33).unwrap();
    let config = IntegratorConfig {
        use_mirror: false,
        cache_bytes: 0,
        ..IntegratorConfig::of(IntegratorKind::Quadrature, 128)
    };
    let full = ImageIntegral::new(&scene, config, &m).unwrap();
    let half = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            use_mirror: true,
            ..config
        },
        &m,
    )
    .unwrap();
    // Half the pixels, plus the middle row of the odd height, which lies on the mirror plane.
    let middle_row = (0..scene.camera.width)
        .filter(|&j| scene.pixel_view(15, j).is_some())
        .count();
    assert_eq!(
        2 * half.computed_pixels(),
        full.computed_pixels() + middle_row
    );
    let image = full.image(&DirectionalDipole, &m);
    let (w, h) = (image.width, image.height);
    for row in 0..h {
        for column in 0..w {
            let (a, b) = (image.at(row, column), image.at(h - 1 - row, column));
            assert_close(a, b, 1e-12, 1e-300, &format!("pixel ({row}, {column})"));
        }
    }
    assert!(half.image(&DirectionalDipole, &m).relative_l2(&image) < 1e-12);
}

#[test]
fn the_lit_cap_integral_equals_the_whole_sphere_integral() {
    let mut scene = Scene::paper_default(1.0).unwrap();
    scene.camera.width = 8;
    scene.camera.height = 8;
    let m = Material::new(0.01, 1.0, 0.0, 1.33).unwrap();
    let lit = forward(&scene, IntegratorKind::Quadrature, 2048, &m).image(&DirectionalDipole, &m);
    let whole = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            lit_cap_only: false,
            cache_bytes: 0,
            ..IntegratorConfig::of(IntegratorKind::Mc, 1 << 16)
        },
        &m,
    )
    .unwrap();
    let (value, stderr) = whole.image_and_stderr(&DirectionalDipole, &m);
    let stderr = stderr.unwrap();
    let mut checked = 0;
    for k in 0..value.values.len() {
        if value.mask[k] {
            let z = (value.values[k] - lit.values[k]) / stderr.values[k];
            assert!(
                z.abs() < 4.5,
                "pixel {k}: whole sphere {} vs lit cap {}, z = {z:.2}",
                value.values[k],
                lit.values[k]
            );
            checked += 1;
        }
    }
    assert!(checked > 30);
}

#[test]
fn a_constant_light_is_refused() {
    let scene = Scene::from_toml("[sphere]\nradius = 1.0\n[light]\nkind = \"constant\"\n").unwrap();
    let m = Material::new(0.01, 1.0, 0.0, 1.33).unwrap();
    let e = ImageIntegral::new(&scene, IntegratorConfig::default(), &m).unwrap_err();
    assert!(matches!(e, ForwardError::UnsupportedLight(_)));
    assert!(e.to_string().contains("directional"));
    let e = ImageIntegral::new(
        &Scene::paper_default(1.0).unwrap(),
        IntegratorConfig::of(IntegratorKind::Mc, 0),
        &m,
    )
    .unwrap_err();
    assert!(matches!(e, ForwardError::Setting(_)));
}

#[test]
fn cached_and_regenerated_sample_sets_give_the_same_bytes() {
    let mut scene = Scene::paper_default(3.0).unwrap();
    scene.camera.width = 16;
    scene.camera.height = 16;
    let m = Material::new(0.02, 0.5, 0.0, 1.33).unwrap();
    for kind in [
        IntegratorKind::Mc,
        IntegratorKind::Qmc,
        IntegratorKind::Quadrature,
    ] {
        let cached = ImageIntegral::new(&scene, IntegratorConfig::of(kind, 64), &m).unwrap();
        let regenerated = forward(&scene, kind, 64, &m);
        assert_eq!(
            cached.image(&DirectionalDipole, &m),
            regenerated.image(&DirectionalDipole, &m)
        );
        // And the same whatever the thread count.
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let serial = one.install(|| cached.image(&DirectionalDipole, &m));
        assert_eq!(serial.values, cached.image(&DirectionalDipole, &m).values);
    }
}

#[test]
fn exr_round_trip_of_a_prediction() {
    let mut scene = Scene::paper_default(2.0).unwrap();
    scene.camera.width = 12;
    scene.camera.height = 10;
    let m = Material::new(0.02, 0.5, 0.0, 1.33).unwrap();
    let fm = forward(&scene, IntegratorKind::Quadrature, 64, &m);
    let p = fm.predict(&DirectionalDipole, &m, true);
    let [d_a, d_s] = p.jacobian.as_ref().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.exr");
    let v = &p.value.values;
    write_exr(
        &path,
        12,
        10,
        &[
            (channel::R, v),
            (channel::G, v),
            (channel::B, v),
            (channel::D_SIGMA_A, &d_a.values),
            (channel::D_SIGMA_S, &d_s.values),
        ],
    )
    .unwrap();
    let back = read_exr(&path).unwrap();
    assert_eq!((back.width, back.height), (12, 10));
    for (name, values) in [(channel::G, v), (channel::D_SIGMA_S, &d_s.values)] {
        let read = back.channel(name).unwrap();
        assert!(
            values.iter().zip(read).all(|(a, b)| *a as f32 == *b),
            "{name}"
        );
    }
    assert!(DirectionalDipole.name() == "directional");
}

#[test]
fn the_default_integrator_reaches_its_stated_accuracy() {
    // docs/benchmarks.md: the default (quadrature, 256 points per pixel) reaches a relative L2 error of
    // 1e-3 for the image and both gradient images at radii 1, 10 and 100 mm (paper material), against a
    // converged quadrature.
    let m = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
    for radius in [1.0, 10.0, 100.0] {
        let mut scene = Scene::paper_default(radius).unwrap();
        scene.camera.width = 48;
        scene.camera.height = 48;
        let default = ImageIntegral::new(&scene, IntegratorConfig::default(), &m).unwrap();
        let reference = forward(&scene, IntegratorKind::Quadrature, 4096, &m);
        for model in BssrdfKind::ALL {
            let ((i, g), (ri, rg)) = match model {
                BssrdfKind::Directional => (
                    default.image_and_jacobian(&DirectionalDipole, &m),
                    reference.image_and_jacobian(&DirectionalDipole, &m),
                ),
                BssrdfKind::Dipole => (
                    default.image_and_jacobian(&ClassicDipole, &m),
                    reference.image_and_jacobian(&ClassicDipole, &m),
                ),
            };
            let errors = [
                i.relative_l2(&ri),
                g[0].relative_l2(&rg[0]),
                g[1].relative_l2(&rg[1]),
            ];
            assert!(
                errors.iter().all(|e| *e < 1e-3),
                "R {radius} {model}: {errors:?}"
            );
        }
    }
}
