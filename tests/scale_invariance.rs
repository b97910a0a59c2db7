//! Scale invariance: `S(k sigma; x / k) = k^2 S(sigma; x)` for both models, on the plane and the sphere.

use crate::common;

use common::assert_close;
use glam::DVec3;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, Query};

fn scaled(q: &Query, k: f64) -> Query {
    Query {
        xi: q.xi / k,
        xo: q.xo / k,
        ..*q
    }
}

#[test]
fn bssrdf_scales_with_the_square_of_the_coefficients() {
    let sphere = |phi: f64, radius: f64| {
        let no = DVec3::new(phi.to_radians().sin(), 0.0, phi.to_radians().cos());
        Query {
            xi: DVec3::Z * radius,
            ni: DVec3::Z,
            wi: DVec3::new(0.3, 0.0, 1.0).normalize(),
            xo: radius * no,
            no,
            wo: DVec3::new(0.5f64.sqrt(), 0.0, 0.5f64.sqrt()),
        }
    };
    let queries = [
        Query::plane_normal_incidence(DVec3::ZERO),
        Query::plane_normal_incidence(DVec3::new(0.7, -0.2, 0.0)),
        Query {
            wi: DVec3::new(0.8, 0.0, 0.6),
            ..Query::plane_normal_incidence(DVec3::new(-1.5, 0.4, 0.0))
        },
        sphere(30.0, 5.0),
        sphere(100.0, 5.0),
        sphere(150.0, 1.0),
    ];
    for (sigma_a, sigma_s) in [(0.01, 1.0), (0.5, 0.5), (0.0021, 2.19), (1.0, 0.1)] {
        let base = Material::new(sigma_a, sigma_s, 0.0, 1.33).unwrap();
        for k in [0.5, 2.0, 10.0, 1e3] {
            let scaled_m = Material::new(k * sigma_a, k * sigma_s, 0.0, 1.33).unwrap();
            for q in &queries {
                for model in BssrdfKind::ALL {
                    let s = model.s(&base.coefficients(), q);
                    let sk = model.s(&scaled_m.coefficients(), &scaled(q, k));
                    assert_close(sk, k * k * s, 1e-12, 1e-300, &format!("{model} k = {k}"));
                }
            }
        }
    }
}
