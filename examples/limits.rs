//! The limits of the models, measured: the plane albedo of both models against the reduced albedo
//! (where the directional dipole exceeds 1), for docs/limits.md.
//!
//! `cargo run --release --example limits`

use sssfit::material::Material;
use sssfit::models::{ClassicDipole, DirectionalDipole, plane_integral};
use std::f64::consts::PI;

fn main() {
    println!(
        "| alpha' | sigma_a, sigma_s (mm^-1) | directional, 0 deg | directional, 60 deg | directional x T12(0) | classic, integral R_d dA |"
    );
    println!("|---|---|---|---|---|---|");
    for alpha in [0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.998, 0.999, 0.9999] {
        // sigma_t' = 1 mm^-1: sigma_s = alpha', sigma_a = 1 - alpha'.
        let m = Material::new(1.0 - alpha, alpha, 0.0, 1.33).unwrap();
        let c = m.coefficients();
        let dd = |t: f64| {
            PI * 4.0 * c.c_phi_ext * plane_integral(&DirectionalDipole, &c, t.to_radians())
        };
        let t12 = sssfit::fresnel::transmittance_external(1.33, 1.0);
        let classic = PI * plane_integral(&ClassicDipole, &c, 0.0);
        println!(
            "| {alpha} | {:.4}, {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
            1.0 - alpha,
            alpha,
            dd(0.0),
            dd(60.0),
            dd(0.0) * t12,
            classic
        );
    }
}
