//! Property tests over a wide box of materials and geometries: both models are finite and
//! non-negative, and so are their derivatives finite.

use glam::DVec3;
use proptest::prelude::*;
use sssfit::material::Material;
use sssfit::models::bssrdf_wrt_sigma;
use sssfit::models::{ClassicDipole, DirectionalDipole, Query};

fn unit_vector() -> impl Strategy<Value = DVec3> {
    (-1.0f64..1.0, 0.0f64..std::f64::consts::TAU).prop_map(|(z, phi)| {
        let s = (1.0 - z * z).sqrt();
        DVec3::new(s * phi.cos(), s * phi.sin(), z)
    })
}

fn hemisphere_of(n: DVec3, v: DVec3) -> DVec3 {
    if v.dot(n) >= 0.0 { v } else { -v }
}

prop_compose! {
    fn material()(log_a in -6.0f64..1.0, zero_a in proptest::bool::weighted(0.05),
                  log_s in -3.0f64..2.0, g in -0.9f64..0.95, eta in 1.0f64..2.0) -> Material {
        let sigma_a = if zero_a { 0.0 } else { 10f64.powf(log_a) };
        Material::new(sigma_a, 10f64.powf(log_s), g, eta).unwrap()
    }
}

prop_compose! {
    /// Points on a sphere of radius 1e-2 to 1e4 mm (coincident and antipodal points included), or on
    /// the plane; light and camera directions anywhere in the hemispheres (grazing included).
    fn query()(log_r in -2.0f64..4.0, ni in unit_vector(), no in unit_vector(),
               wi in unit_vector(), wo in unit_vector(), special in 0u8..4) -> Query {
        let radius = 10f64.powf(log_r);
        let no = match special { 0 => ni, 1 => -ni, _ => no };
        Query {
            xi: radius * ni, ni, wi: hemisphere_of(ni, wi),
            xo: radius * no, no, wo: hemisphere_of(no, wo),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn finite_and_non_negative(m in material(), q in query()) {
        for (sd, s) in [bssrdf_wrt_sigma(&DirectionalDipole, &m, &q), bssrdf_wrt_sigma(&ClassicDipole, &m, &q)] {
            prop_assert!(sd.value.is_finite() && sd.value >= 0.0, "sd = {:?}", sd);
            prop_assert!(s.value.is_finite() && s.value >= 0.0 && s.value <= sd.value, "s = {:?}", s);
            prop_assert!(sd.gradient.iter().chain(&s.gradient).all(|d| d.is_finite()), "{:?} {:?}", sd, s);
        }
    }
}
