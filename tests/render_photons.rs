//! The directional light at `eta != 1` end to end, against forward photon tracing (validation plan 9e).
//!
//! Photons are traced from the light, independently of the renderer: impact uniform on the disk,
//! Fresnel-sampled entry, free flights, isotropic scattering with absorption, Fresnel-sampled reflection or
//! refraction at every boundary hit. Those that scattered at least once and leave within a cone of
//! half-angle `eps` about the camera direction add their power to the pixel that contains the image-plane
//! projection of their exit point; `power / (A_pixel pi sin^2 eps)` estimates the pixel-area average of
//! the radiance (the renderer's `jitter` option). The cone bias is of order `eps^2` (0.2% at 10 degrees in
//! the design note's prototype), well below the errors here.
//!
//! This is the only independent check of the full directional estimator at `eta != 1`: it catches any
//! error in the `eta^2` factors (1.77x at 1.33), the root bookkeeping or the Jacobian.

use crate::render_support;

use rand::RngExt;
use rayon::prelude::*;
use render_support::{ZStats, basis, fresnel, mean_se, refract, to_sphere};
use sssfit::material::Material;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::rng::stream2;
use sssfit::scene::Scene;
use std::f64::consts::{PI, TAU};

const BATCHES: usize = 16;
const CONES_DEG: [f64; 2] = [7.0, 10.0];

/// Per batch and cone, the radiance estimate of every pixel.
fn photons(
    scene: &Scene,
    sigma_a: f64,
    sigma_s: f64,
    per_batch: usize,
    seed: u64,
) -> Vec<[Vec<f64>; 2]> {
    let (l, e0) = scene.directional_light().unwrap();
    let (c, radius, eta) = (
        scene.sphere("the test").unwrap().center,
        scene.sphere("the test").unwrap().radius,
        scene.eta,
    );
    let cam = scene.camera;
    let sssfit::scene::Projection::Orthographic { extent } = cam.projection else {
        panic!("orthographic only")
    };
    let (w, h) = (cam.width, cam.height);
    let pixel_area = (extent / w as f64).powi(2);
    let sigma_t = sigma_a + sigma_s;
    let (e1, e2) = basis(l);
    (0..BATCHES)
        .into_par_iter()
        .map(|batch| {
            let mut rng = stream2(seed, batch as u64, 2);
            let mut tally = [vec![0.0; w * h], vec![0.0; w * h]];
            let power = e0 * PI * radius * radius / per_batch as f64;
            let cos_cone = CONES_DEG.map(|d: f64| d.to_radians().cos());
            for _ in 0..per_batch {
                // 1. Entry: uniform on the disk, Fresnel-sampled (a reflected photon never scatters).
                let rho = radius * rng.random::<f64>().sqrt();
                let phi: f64 = rng.random_range(0.0..TAU);
                let b = rho * (phi.cos() * e1 + phi.sin() * e2);
                let mut p = c + b + (radius * radius - rho * rho).sqrt() * l;
                let n = (p - c) / radius;
                if rng.random::<f64>() < fresnel(n.dot(l), 1.0, eta) {
                    continue;
                }
                let mut d = refract(-l, n, 1.0, eta).unwrap();
                let mut scattered = false;
                loop {
                    // 2. Free flight: scattering (or absorption), or the boundary.
                    let t = -(1.0 - rng.random::<f64>()).ln() / sigma_t;
                    let t_b = to_sphere(p, d, c, radius);
                    if t < t_b {
                        p += t * d;
                        if rng.random::<f64>() >= sigma_s / sigma_t {
                            break;
                        }
                        scattered = true;
                        let z: f64 = rng.random_range(-1.0..1.0);
                        let phi: f64 = rng.random_range(0.0..TAU);
                        let s = (1.0 - z * z).sqrt();
                        d = glam::DVec3::new(s * phi.cos(), s * phi.sin(), z);
                        continue;
                    }
                    // 3. The boundary: Fresnel-sampled reflection, or the exit.
                    p += t_b * d;
                    let n = (p - c) / radius;
                    p = c + radius * n;
                    if rng.random::<f64>() < fresnel(d.dot(n), eta, 1.0) {
                        d -= 2.0 * d.dot(n) * n;
                        continue;
                    }
                    if scattered {
                        let out = refract(d, -n, eta, 1.0).unwrap();
                        let r = p - c;
                        let (sx, sy) = (r.dot(cam.right) / extent, r.dot(cam.up) / extent);
                        let col = ((sx + 0.5) * w as f64).floor();
                        let row = ((0.5 - sy * w as f64 / h as f64) * h as f64).floor();
                        if (0.0..w as f64).contains(&col) && (0.0..h as f64).contains(&row) {
                            for (cone, &cos) in cos_cone.iter().enumerate() {
                                if out.dot(cam.back) >= cos {
                                    tally[cone][row as usize * w + col as usize] += power;
                                }
                            }
                        }
                    }
                    break;
                }
            }
            for (cone, t) in tally.iter_mut().enumerate() {
                let solid = PI * CONES_DEG[cone].to_radians().sin().powi(2);
                t.iter_mut().for_each(|v| *v /= pixel_area * solid);
            }
            tally
        })
        .collect()
}

#[test]
fn the_directional_light_through_a_dielectric_matches_forward_photon_tracing() {
    let (sigma_a, sigma_s) = (0.1, 1.0);
    let scene =
        Scene::from_toml("[sphere]\nradius = 1.0\n[camera]\nwidth = 16\nheight = 16\n").unwrap();
    let material = Material::new(sigma_a, sigma_s, 0.0, scene.eta).unwrap();
    let renderer = Renderer::new(&scene, &material).unwrap();
    let settings = RenderSettings {
        spp: 2048,
        batches: 16,
        seed: 5,
        jitter: true,
        ..RenderSettings::default()
    };
    let ours = renderer.render(&settings, true).unwrap();
    let tally = photons(&scene, sigma_a, sigma_s, 1_250_000, 6);

    // Pixels whose square lies fully inside the silhouette (both images are pixel-area averages).
    let cam = scene.camera;
    let inside: Vec<bool> = (0..cam.width * cam.height)
        .map(|p| {
            let corners = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)];
            corners.iter().all(|&(dx, dy)| {
                let (x, y) = cam.image_plane(p / cam.width, p % cam.width, dx, dy);
                (x * x + y * y).sqrt() * 2.2 < 1.0
            })
        })
        .collect();
    for (cone, deg) in CONES_DEG.iter().enumerate() {
        let per_pixel: Vec<(f64, f64)> = (0..inside.len())
            .map(|p| mean_se(&tally.iter().map(|b| b[cone][p]).collect::<Vec<_>>()))
            .collect();
        let (mean, se): (Vec<f64>, Vec<f64>) = per_pixel.into_iter().unzip();
        let stats = ZStats::new(&ours.radiance.values, &ours.stderr, &mean, &se, |p| {
            inside[p]
        });
        let sum_ours: f64 = (0..inside.len())
            .filter(|&p| inside[p])
            .map(|p| ours.radiance.values[p])
            .sum();
        let sum_photons: f64 = (0..inside.len())
            .filter(|&p| inside[p])
            .map(|p| mean[p])
            .sum();
        let all_ours: f64 = ours.radiance.values.iter().sum();
        let all_se = ours.stderr.iter().map(|s| s * s).sum::<f64>().sqrt();
        let all_photons: f64 = mean.iter().sum();
        let all_photons_se = se.iter().map(|s| s * s).sum::<f64>().sqrt();
        println!(
            "cone {deg} deg: sum over the pixels inside {sum_ours:.4} (renderer) vs {sum_photons:.4} (photons); \
             over all pixels {all_ours:.4} +- {all_se:.4} vs {all_photons:.4} +- {all_photons_se:.4}; {stats:?}"
        );
        stats.assert_agree(&format!("photons in a cone of {deg} degrees"));
    }
}
