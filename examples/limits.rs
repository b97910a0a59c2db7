//! The limits of the models, measured, for docs/limits.md:
//!
//! 1. the plane albedo of both models against the reduced albedo (where the directional dipole passes 1);
//! 2. the models against the ground-truth renderer across albedo and optical radius: the ratio of the
//!    image sums (rendered over predicted at the true coefficients), and the relative errors of the
//!    coefficients fitted to the rendered image.
//!
//! `cargo run --release --example limits` (about ten minutes on 2 cores).

use sssfit::fit::{FitOptions, Observation, fit};
use sssfit::forward::{ImageIntegral, IntegratorConfig};
use sssfit::image::ExrImage;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole, plane_integral};
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;
use std::f64::consts::PI;

fn main() {
    println!("Plane albedo (sigma_t' = 1 mm^-1, eta = 1.33, g = 0):\n");
    println!(
        "| alpha' | directional, 0 deg | directional, 60 deg | directional x T12(0) | classic, integral R_d dA |"
    );
    println!("|---|---|---|---|---|");
    for alpha in [0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.998, 0.999, 0.9999] {
        let m = Material::new(1.0 - alpha, alpha, 0.0, 1.33).unwrap();
        let c = m.coefficients();
        let dd = |t: f64| {
            PI * 4.0 * c.c_phi_ext * plane_integral(&DirectionalDipole, &c, t.to_radians())
        };
        let t12 = sssfit::fresnel::transmittance_external(1.33, 1.0);
        let classic = PI * plane_integral(&ClassicDipole, &c, 0.0);
        println!(
            "| {alpha} | {:.4} | {:.4} | {:.4} | {:.4} |",
            dd(0.0),
            dd(60.0),
            dd(0.0) * t12,
            classic
        );
    }

    println!(
        "\nModels against the renderer (default scene, 24 x 24 pixels, 512 samples per pixel, sigma_t' = 1 mm^-1, so sigma_t' R = R / 1 mm):\n"
    );
    println!(
        "| alpha' | sigma_t' R | rendered / directional | rendered / dipole | directional fit: sigma_a, sigma_s error | dipole fit: sigma_a, sigma_s error |"
    );
    println!("|---|---|---|---|---|---|");
    for alpha in [0.5, 0.9, 0.99] {
        for radius in [1.0, 3.0, 10.0, 30.0] {
            let mut scene = Scene::paper_default(radius).unwrap();
            scene.camera.width = 24;
            scene.camera.height = 24;
            let truth = [1.0 - alpha, alpha];
            let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
            let settings = RenderSettings {
                spp: 512,
                batches: 16,
                seed: 3,
                ..RenderSettings::default()
            };
            let rendered = Renderer::new(&scene, &m)
                .unwrap()
                .render(&settings, true)
                .unwrap();
            let fm = ImageIntegral::new(&scene, IntegratorConfig::default(), &m).unwrap();
            let sum = |v: &[f64]| v.iter().sum::<f64>();
            let observed = sum(&rendered.radiance.values);
            let dir = sum(&fm.image(&DirectionalDipole, &m).values);
            let dip = sum(&fm.image(&ClassicDipole, &m).values);
            let v: Vec<f32> = rendered.radiance.values.iter().map(|&x| x as f32).collect();
            let se: Vec<f32> = rendered.stderr.iter().map(|&x| x as f32).collect();
            let exr = ExrImage::grey(24, 24, v, Some(se));
            let obs = Observation::from_exr(&exr, "render", &scene, false).unwrap();
            let errors = |model| match fit(
                &scene,
                model,
                &obs,
                &FitOptions {
                    init: truth,
                    ..FitOptions::default()
                },
            ) {
                Ok((r, _)) => format!(
                    "{:+.2}, {:+.2}",
                    r.channels[0].sigma_a / truth[0] - 1.0,
                    r.channels[0].sigma_s / truth[1] - 1.0
                ),
                Err(e) => format!("failed: {e}"),
            };
            println!(
                "| {alpha} | {radius} | {:.3} | {:.3} | {} | {} |",
                observed / dir,
                observed / dip,
                errors(BssrdfKind::Directional),
                errors(BssrdfKind::Dipole)
            );
        }
    }
}
