//! Energy balance with `sigma_a = 0` (validation plan 9d): all light that scatters leaves the sphere.
//!
//! The scattered power that leaves, `Phi_out = int int L dA_perp dw`, is estimated with the renderer's
//! camera paths from a uniformly random direction and a uniform point of the projected disk:
//! `Phi_out = 4 pi * pi R^2 * mean(L)`. It must equal the power the beam loses to scattering on the chords
//! `k <= K` that the renderer keeps, computed here by quadrature:
//!
//! `Phi_in = E0 2 pi R^2 int_0^(pi/2) (1-F) (1 - (F a)^(K+1)) (1-a) / (1 - F a) sin th cos th dth`,
//! `a = exp(-sigma_t 2 R cos th_t)`.
//!
//! This tests the `K` bookkeeping, both Fresnel factors and the `1/eta^2` camera factor together.
//! Tolerance: 4 standard errors from 16 independent batches.

use crate::render_support;

use rand::RngExt;
use rayon::prelude::*;
use render_support::{basis, fresnel, mean_se, unit};
use sssfit::material::Material;
use sssfit::numerics::gauss_legendre_on;
use sssfit::render::Renderer;
use sssfit::rng::stream2;
use sssfit::scene::Scene;
use std::f64::consts::{FRAC_PI_2, PI};

const BATCHES: u64 = 16;

/// `Phi_in` by Gauss-Legendre over the angle of incidence (independent Fresnel formula).
fn power_in(eta: f64, radius: f64, sigma_t: f64, chords: usize, e0: f64) -> f64 {
    let mut sum = 0.0;
    for i in 0..64 {
        let (lo, hi) = (
            FRAC_PI_2 * i as f64 / 64.0,
            FRAC_PI_2 * (i + 1) as f64 / 64.0,
        );
        for (theta, w) in gauss_legendre_on(8, lo, hi) {
            let f = fresnel(theta.cos(), 1.0, eta);
            let cos_t = (1.0 - (theta.sin() / eta).powi(2)).sqrt();
            let a = (-sigma_t * 2.0 * radius * cos_t).exp();
            let kept = 1.0 - (f * a).powi(chords as i32 + 1);
            sum += w * (1.0 - f) * kept * (1.0 - a) / (1.0 - f * a) * theta.sin() * theta.cos();
        }
    }
    e0 * 2.0 * PI * radius * radius * sum
}

/// `Phi_out` from `samples_per_batch` camera paths per batch, and its standard error.
fn power_out(renderer: &Renderer, samples_per_batch: usize, seed: u64) -> (f64, f64) {
    let scene = renderer.scene();
    let (c, radius) = (
        scene.sphere("the test").unwrap().center,
        scene.sphere("the test").unwrap().radius,
    );
    let batches: Vec<f64> = (0..BATCHES)
        .into_par_iter()
        .map(|batch| {
            let mut rng = stream2(seed, batch, 1);
            let mut sum = 0.0;
            for _ in 0..samples_per_batch {
                // A uniform direction toward the viewer, a uniform point of the projected disk.
                let w = unit(&mut rng);
                let (e1, e2) = basis(w);
                let rho = radius * rng.random::<f64>().sqrt();
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let q = rho * (phi.cos() * e1 + phi.sin() * e2);
                let xo = c + q + (radius * radius - rho * rho).sqrt() * w;
                let no = (xo - c) / radius;
                sum += renderer.tracer().radiance(xo, no, w, &mut rng).value;
            }
            4.0 * PI * PI * radius * radius * sum / samples_per_batch as f64
        })
        .collect();
    mean_se(&batches)
}

fn check(eta: f64, sigma_s: f64, samples_per_batch: usize, seed: u64) {
    let radius = 1.0;
    let toml = format!(
        "[sphere]\nradius = {radius}\ncenter = [0.2, -0.1, 0.3]\n[light]\ndirection = [0.3, 0.1, 1.0]\nirradiance = 1.7\n[material]\neta = {eta}\n"
    );
    let scene = Scene::from_toml(&toml).unwrap();
    let material = Material::new(0.0, sigma_s, 0.0, eta).unwrap();
    let renderer = Renderer::new(&scene, &material).unwrap();
    let chords = renderer.truncation().unwrap().k;
    let expected = power_in(eta, radius, sigma_s, chords, 1.7);
    let (phi, se) = power_out(&renderer, samples_per_batch, seed);
    let z = (phi - expected) / se;
    println!(
        "eta {eta}, sigma_s R {sigma_s}, K {chords}: Phi_out / Phi_in = {:.4} +- {:.4} (z = {z:+.2})",
        phi / expected,
        se / expected
    );
    assert!(
        z.abs() < 4.0,
        "eta {eta}, sigma_s R {sigma_s}: Phi_out {phi} +- {se}, Phi_in {expected}"
    );
}

#[test]
fn index_matched_spheres_conserve_energy() {
    for (i, sigma_s) in [0.1, 1.0, 10.0].into_iter().enumerate() {
        check(1.0, sigma_s, 30_000, 100 + i as u64);
    }
}

#[test]
fn dielectric_spheres_conserve_energy() {
    for (i, sigma_s) in [0.1, 1.0, 10.0].into_iter().enumerate() {
        check(1.33, sigma_s, 30_000, 200 + i as u64);
    }
}
