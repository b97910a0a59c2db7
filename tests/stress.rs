//! The stress suite, bounded: both models and the forward model over the extremes of the parameter
//! space (the full grid is `cargo run --release --example stress`).

use crate::common;

use common::stress::{Grid, bssrdf_findings, forward_findings};
use sssfit::models::BssrdfKind;

#[test]
fn models_are_finite_and_their_derivatives_exact_over_the_whole_space() {
    let grid = Grid::bounded();
    for model in BssrdfKind::ALL {
        let f = bssrdf_findings(&grid, model);
        assert_eq!(f.bad, 0, "{model}: {:?}", f.first_bad);
        assert!(f.evaluated > 2000 && f.fd_checked > 1000, "{model}: {f:?}");
        assert!(
            f.fd_worst < 1e-6,
            "{model}: worst finite-difference disagreement {:.2e} at {}",
            f.fd_worst,
            f.fd_worst_at
        );
    }
}

#[test]
fn the_forward_model_is_finite_from_0_01_mm_to_10_m() {
    let (cases, bad, first) = forward_findings(&Grid::bounded(), 6);
    assert!(cases > 50);
    assert_eq!(bad, 0, "{first:?}");
}

#[test]
fn fits_from_random_starts_reach_the_optimum_or_say_they_did_not() {
    // Ten seeded starts over three decades of each coefficient (the full 100 starts at three radii
    // and for every method are in the stress example).
    let r = common::stress::robustness(10.0, 20, sssfit::fit::Method::Lm, [0.01, 0.3], 10, 7);
    assert_eq!(r.silent_failure, 0, "{r:?}");
    assert!(r.success >= 9, "{r:?}");
}

/// The corners of the domain `Material` accepts (docs/limits.md, "Domain"): coefficients up to 1e30
/// mm^-1, `sigma_a = 0`, a reduced extinction down to 1e-30 mm^-1, a reduced albedo just above 1e-12,
/// `|g|` close to 1, and `eta` on both sides of 1. Every accepted material gives finite, non-negative
/// values and finite derivatives at every distance from coincident points to 1 km, at normal and
/// oblique incidence; just outside the domain the material is refused.
#[test]
fn the_edges_of_the_accepted_domain_give_finite_values_and_derivatives() {
    use sssfit::derivatives::wrt_sigma;
    use sssfit::material::{MAX_COEFFICIENT, MIN_REDUCED_ALBEDO, MIN_REDUCED_EXTINCTION, Material};
    use sssfit::models::Query;
    let edges = [
        (MAX_COEFFICIENT, MAX_COEFFICIENT, 0.0),
        (0.0, MAX_COEFFICIENT, 0.0),
        (MAX_COEFFICIENT, 1.0e18 * 1.0001, 0.0), // reduced albedo 1.0001e-12
        (0.0, MIN_REDUCED_EXTINCTION, 0.0),
        (0.5e-30, 0.5e-30, 0.0),
        (0.0, 1000.0 * MIN_REDUCED_EXTINCTION, 0.999),
        (0.01, 0.3, 0.999),
        (0.01, 0.3, -0.999),
        (0.0, 1.0, 0.999),
    ];
    let (sa, ss, _) = edges[2];
    assert!(ss / (sa + ss) > MIN_REDUCED_ALBEDO);
    let oblique = glam::DVec3::new(60f64.to_radians().sin(), 0.0, 60f64.to_radians().cos());
    for (sigma_a, sigma_s, g) in edges {
        for eta in [0.5, 1.0, 1.33, 2.0] {
            let m = Material::new(sigma_a, sigma_s, g, eta).unwrap_or_else(|e| panic!("{e}"));
            for r in [0.0, 1e-12, 1e-6, 1e-3, 1.0, 1e3, 1e6] {
                for wi in [glam::DVec3::Z, oblique] {
                    let q = Query {
                        wi,
                        ..Query::plane_normal_incidence(glam::DVec3::new(r, 0.0, 0.0))
                    };
                    for model in BssrdfKind::ALL {
                        let s = wrt_sigma(&m, |c| model.s(c, &q));
                        let at =
                            format!("{model} {sigma_a:e} {sigma_s:e} g {g} eta {eta} r {r:e} {wi}");
                        assert!(
                            s.value.is_finite() && s.value >= 0.0,
                            "S = {} at {at}",
                            s.value
                        );
                        assert!(
                            s.gradient.iter().all(|d| d.is_finite()),
                            "dS = {:?} at {at}",
                            s.gradient
                        );
                    }
                }
            }
        }
    }
    // Just outside: refused, with the field named.
    for (sigma_a, sigma_s, g, eta, field) in [
        (MAX_COEFFICIENT * 1.0001, 1.0, 0.0, 1.33, "sigma_a"),
        (1.0, MAX_COEFFICIENT * 1.0001, 0.0, 1.33, "sigma_s"),
        (MAX_COEFFICIENT, 0.99e18, 0.0, 1.33, "sigma_s"),
        (
            0.0,
            0.99 * MIN_REDUCED_EXTINCTION,
            0.0,
            1.33,
            "reduced extinction",
        ),
        (0.01, 0.3, 1.0, 1.33, "g"),
        (0.01, 0.3, 0.0, 0.0, "eta"),
    ] {
        let e = Material::new(sigma_a, sigma_s, g, eta).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
}
