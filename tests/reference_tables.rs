//! Every reference table of the model specification (`docs/models.md`, from the project's
//! `bssrdf-model.md`), at the precision it is printed with.

use crate::common;

use common::{assert_close, assert_printed};
use glam::DVec3;
use sssfit::fresnel;
use sssfit::material::{Coefficients, Material};
use sssfit::models::{BssrdfModel, ClassicDipole, DirectionalDipole, Query, plane_integral};
use sssfit::numerics::gauss_legendre_on;
use std::f64::consts::PI;

const ETA: f64 = 1.33;

fn coefficients(sigma_a: f64, sigma_s: f64) -> Coefficients {
    Material::new(sigma_a, sigma_s, 0.0, ETA)
        .unwrap()
        .coefficients()
}

fn unit_at(theta_deg: f64) -> DVec3 {
    let t = theta_deg.to_radians();
    DVec3::new(t.sin(), 0.0, t.cos())
}

#[test]
fn fresnel_at_external_incidence() {
    let table: [(f64, &str, &str); 6] = [
        (0.0, "0.020059", "0.979941"),
        (30.0, "0.021112", "0.978888"),
        (45.0, "0.027521", "0.972479"),
        (60.0, "0.059126", "0.940874"),
        (80.0, "0.346916", "0.653084"),
        (89.0, "0.896047", "0.103953"),
    ];
    for (theta, f_r, t) in table {
        let cos = theta.to_radians().cos();
        assert_printed(
            fresnel::reflectance_external(ETA, cos),
            f_r,
            &format!("F_r({theta})"),
        );
        assert_printed(
            fresnel::transmittance_external(ETA, cos),
            t,
            &format!("T({theta})"),
        );
    }
    let normal = ((ETA - 1.0) / (ETA + 1.0)).powi(2);
    assert_printed(normal, "0.020059", "((eta-1)/(eta+1))^2");
}

#[test]
fn fresnel_is_reciprocal_and_has_total_internal_reflection() {
    // T at the external angle equals T from inside at the refracted angle.
    for theta in [0.0f64, 20.0, 45.0, 70.0, 89.0] {
        let t = theta.to_radians();
        let sin_t = t.sin() / ETA;
        let cos_t = (1.0 - sin_t * sin_t).sqrt();
        assert_close(
            fresnel::transmittance_external(ETA, t.cos()),
            fresnel::transmittance_internal(ETA, cos_t),
            1e-13,
            1e-15,
            "reciprocity",
        );
    }
    // The critical angle of 1.33 is 48.753 degrees.
    let critical = (1.0 / ETA).asin().to_degrees();
    assert_printed(critical, "48.753", "critical angle");
    let just_inside = (critical - 1e-6).to_radians().cos();
    let just_beyond = (critical + 1e-6).to_radians().cos();
    assert!(fresnel::reflectance_internal(ETA, just_inside) < 1.0);
    assert_eq!(fresnel::reflectance_internal(ETA, just_beyond), 1.0);
    assert_eq!(fresnel::transmittance_internal(ETA, 0.0), 0.0);
}

#[test]
fn moments_and_constants_of_the_polynomial_fits() {
    assert_printed(fresnel::two_c1(ETA), "0.472925", "2C1(eta)");
    assert_printed(fresnel::two_c1(1.0 / ETA), "0.065908", "2C1(1/eta)");
    assert_printed(fresnel::three_c2(ETA), "0.325534", "3C2(eta)");
    assert_printed(fresnel::three_c2(1.0 / ETA), "0.039453", "3C2(1/eta)");
    assert_printed(fresnel::c_phi(ETA), "0.131769", "C_phi(eta)");
    assert_printed(fresnel::c_phi(1.0 / ETA), "0.233523", "C_phi(1/eta)");
    assert_printed(
        4.0 * fresnel::c_phi(1.0 / ETA),
        "0.934092",
        "4 C_phi(1/eta)",
    );
    assert_printed(fresnel::c_e(ETA), "0.337233", "C_E(eta)");
    assert_printed(fresnel::f_dr_jensen(ETA), "0.472357", "F_dr");
    let c = coefficients(0.01, 1.0);
    assert_printed(c.a, "2.514886", "A");
    assert_printed(c.a_j, "2.790444", "A_J");
    assert_printed(1.0 / (4.0 * c.c_phi_ext), "1.070558", "1/(4 C_phi(1/eta))");
}

/// `integral_0^1 F(mu) mu^n dmu` by Gauss-Legendre. With total internal reflection below `kink` the
/// integrand has a square-root singularity in its derivative at the kink (the refracted cosine vanishes
/// there), so the piece above it is integrated in `t` with `mu = kink + (1 - kink) t^2`, which is smooth.
fn moment(reflectance: impl Fn(f64) -> f64, n: i32, kink: Option<f64>) -> f64 {
    let k = kink.unwrap_or(0.0);
    let below: f64 = gauss_legendre_on(64, 0.0, k)
        .into_iter()
        .map(|(mu, w)| w * reflectance(mu) * mu.powi(n))
        .sum();
    let above: f64 = gauss_legendre_on(64, 0.0, 1.0)
        .into_iter()
        .map(|(t, w)| {
            let mu = k + (1.0 - k) * t * t;
            w * 2.0 * (1.0 - k) * t * reflectance(mu) * mu.powi(n)
        })
        .sum();
    below + above
}

#[test]
fn moments_by_numerical_integration_of_the_fresnel_reflectance() {
    // The "exact" column of the constants table: the moments integrated from the Fresnel functions.
    let cos_critical = (1.0 - 1.0 / (ETA * ETA)).sqrt();
    let internal = |mu| fresnel::reflectance_internal(ETA, mu);
    let from_outside = |mu| fresnel::reflectance_external(ETA, mu);
    let two_c1 = 2.0 * moment(internal, 1, Some(cos_critical));
    let three_c2 = 3.0 * moment(internal, 2, Some(cos_critical));
    let two_c1_ext = 2.0 * moment(from_outside, 1, None);
    let three_c2_ext = 3.0 * moment(from_outside, 2, None);
    assert_printed(two_c1, "0.471949", "2C1(eta) exact");
    assert_printed(two_c1_ext, "0.065931", "2C1(1/eta) exact");
    assert_printed(three_c2, "0.328239", "3C2(eta) exact");
    assert_printed(three_c2_ext, "0.039413", "3C2(1/eta) exact");
    assert_printed((1.0 + three_c2) / (1.0 - two_c1), "2.515361", "A exact");
    // Reciprocity of the diffuse transmittances: 1 - 2C1(eta) = (1 - 2C1(1/eta)) / eta^2.
    assert_close(
        1.0 - two_c1,
        (1.0 - two_c1_ext) / (ETA * ETA),
        1e-6,
        0.0,
        "reciprocity",
    );
    // The fits are within 0.2% (2C1) and 0.9% (3C2) of the integrals at 1.33.
    assert_close(fresnel::two_c1(ETA), two_c1, 2.2e-3, 0.0, "2C1 fit");
    assert_close(fresnel::three_c2(ETA), three_c2, 9e-3, 0.0, "3C2 fit");
}

#[test]
fn derived_coefficients_of_the_test_materials() {
    let p1 = coefficients(0.01, 1.0);
    assert_printed(p1.d, "0.330033", "P1 D");
    assert_printed(p1.sigma_tr, "0.174069", "P1 sigma_tr");
    assert_printed(p1.alpha_p, "0.990099", "P1 alpha'");
    assert_printed(p1.d_e, "0.706808", "P1 d_e");
    assert_printed(p1.z_v_dd, "3.555083", "P1 2 A d_e");
    assert_printed(p1.z_r, "0.990099", "P1 z_r");
    assert_printed(p1.z_v, "4.673854", "P1 z_v");
    let p2 = coefficients(0.5, 0.5);
    assert_printed(p2.d, "0.333333", "P2 D");
    assert_printed(p2.sigma_tr, "1.224745", "P2 sigma_tr");
    assert_printed(p2.alpha_p, "0.5", "P2 alpha'");
    assert_printed(p2.d_e, "1.004563", "P2 d_e");
    assert_printed(p2.z_v_dd, "5.052722", "P2 2 A d_e");
}

/// One row of a point-value table: the terms, and the clamped difference.
#[track_caller]
fn check_row(c: &Coefficients, q: &Query, row: [&str; 5], what: &str) {
    let terms = DirectionalDipole::terms(c, q).expect("not an antipode");
    assert_printed(terms.d_r, row[0], &format!("{what} d_r"));
    assert_printed(terms.d_v, row[1], &format!("{what} d_v"));
    assert_printed(terms.real, row[2], &format!("{what} S'_d real"));
    assert_printed(
        terms.virtual_source,
        row[3],
        &format!("{what} S'_d virtual"),
    );
    assert_printed(DirectionalDipole.sd(c, q), row[4], &format!("{what} S_d"));
}

fn plane_query(theta_i: f64, xo: f64) -> Query {
    Query {
        wi: unit_at(theta_i),
        ..Query::plane_normal_incidence(DVec3::new(xo, 0.0, 0.0))
    }
}

#[test]
fn directional_dipole_on_the_plane_p1() {
    let c = coefficients(0.01, 1.0);
    let table: [(f64, f64, [&str; 5]); 10] = [
        (
            0.0,
            0.0,
            [
                "0.330033",
                "3.555083",
                "2.8245031e-01",
                "6.6282688e-04",
                "2.8178748e-01",
            ],
        ),
        (
            0.0,
            0.1,
            [
                "0.429276",
                "3.556489",
                "1.3756064e-01",
                "6.6260487e-04",
                "1.3689804e-01",
            ],
        ),
        (
            0.0,
            0.5,
            [
                "0.792688",
                "3.590072",
                "2.9918446e-02",
                "6.5743665e-04",
                "2.9261010e-02",
            ],
        ),
        (
            0.0,
            1.0,
            [
                "1.220616",
                "3.693050",
                "1.2053293e-02",
                "6.4295220e-04",
                "1.1410341e-02",
            ],
        ),
        (
            0.0,
            2.0,
            [
                "2.132792",
                "4.079046",
                "4.3849391e-03",
                "5.9868269e-04",
                "3.7862564e-03",
            ],
        ),
        (
            0.0,
            5.0,
            [
                "5.056765",
                "6.135032",
                "9.4248087e-04",
                "3.9457838e-04",
                "5.4790249e-04",
            ],
        ),
        (
            45.0,
            1.0,
            [
                "1.162509",
                "3.693050",
                "8.8383747e-03",
                "6.6736509e-04",
                "8.1710096e-03",
            ],
        ),
        (
            45.0,
            -1.0,
            [
                "1.162509",
                "3.693050",
                "1.5963785e-02",
                "7.2290390e-04",
                "1.5240881e-02",
            ],
        ),
        (
            80.0,
            1.0,
            [
                "1.105125",
                "3.693050",
                "6.7327582e-03",
                "7.1607906e-04",
                "6.0166792e-03",
            ],
        ),
        (
            80.0,
            -1.0,
            [
                "1.105125",
                "3.693050",
                "1.8303097e-02",
                "7.9342954e-04",
                "1.7509668e-02",
            ],
        ),
    ];
    for (theta, xo, row) in table {
        check_row(
            &c,
            &plane_query(theta, xo),
            row,
            &format!("P1 theta {theta} x_o {xo}"),
        );
    }
}

#[test]
fn directional_dipole_on_the_plane_p2() {
    let c = coefficients(0.5, 0.5);
    let table: [(f64, f64, [&str; 5]); 6] = [
        (
            0.0,
            0.0,
            [
                "0.333333",
                "5.052722",
                "2.5254578e-01",
                "5.3896011e-07",
                "2.5254524e-01",
            ],
        ),
        (
            0.0,
            1.0,
            [
                "1.258407",
                "5.150729",
                "4.3209444e-03",
                "3.6207148e-07",
                "4.3205823e-03",
            ],
        ),
        (
            0.0,
            5.0,
            [
                "5.076189",
                "7.108446",
                "5.2199966e-06",
                "-1.6849432e-08",
                "5.2368461e-06",
            ],
        ),
        (
            45.0,
            -1.0,
            [
                "1.191062",
                "5.150729",
                "6.6419622e-03",
                "-8.6050857e-09",
                "6.6419708e-03",
            ],
        ),
        (
            80.0,
            1.0,
            [
                "1.124109",
                "5.150729",
                "1.6504776e-03",
                "2.9812048e-07",
                "1.6501795e-03",
            ],
        ),
        (
            80.0,
            -1.0,
            [
                "1.124109",
                "5.150729",
                "8.3548619e-03",
                "-2.7723687e-07",
                "8.3551391e-03",
            ],
        ),
    ];
    for (theta, xo, row) in table {
        check_row(
            &c,
            &plane_query(theta, xo),
            row,
            &format!("P2 theta {theta} x_o {xo}"),
        );
    }
}

fn sphere_query(radius: f64, phi_deg: f64) -> Query {
    let n_o = unit_at(phi_deg);
    Query {
        xi: DVec3::new(0.0, 0.0, radius),
        ni: DVec3::Z,
        wi: DVec3::Z,
        xo: radius * n_o,
        no: n_o,
        wo: n_o,
    }
}

#[test]
fn directional_dipole_on_the_sphere() {
    let table: [((f64, f64), f64, [&str; 5]); 6] = [
        (
            (0.01, 1.0),
            30.0,
            [
                "2.675239",
                "4.397425",
                "3.6424831e-03",
                "6.4262302e-04",
                "2.9998601e-03",
            ],
        ),
        (
            (0.01, 1.0),
            80.0,
            [
                "6.432928",
                "7.345489",
                "8.0150604e-04",
                "4.4265178e-04",
                "3.5885425e-04",
            ],
        ),
        (
            (0.01, 1.0),
            100.0,
            [
                "7.667550",
                "8.445178",
                "5.5570355e-04",
                "3.5928506e-04",
                "1.9641849e-04",
            ],
        ),
        (
            (0.01, 1.0),
            150.0,
            [
                "9.664895",
                "10.292710",
                "3.2525153e-04",
                "2.5347251e-04",
                "7.1779013e-05",
            ],
        ),
        (
            (0.5, 0.5),
            30.0,
            [
                "2.702652",
                "5.677036",
                "3.3887040e-04",
                "-1.5265398e-07",
                "3.3902305e-04",
            ],
        ),
        (
            (0.5, 0.5),
            100.0,
            [
                "7.667693",
                "9.176732",
                "4.5631861e-07",
                "2.6364313e-08",
                "4.2995430e-07",
            ],
        ),
    ];
    for ((sigma_a, sigma_s), phi, row) in table {
        let c = coefficients(sigma_a, sigma_s);
        check_row(
            &c,
            &sphere_query(5.0, phi),
            row,
            &format!("sphere ({sigma_a}, {sigma_s}) phi {phi}"),
        );
    }
}

#[test]
fn r_zero_and_the_antipode() {
    for (sigma_a, sigma_s) in [(0.01, 1.0), (0.5, 0.5), (1.0, 0.1)] {
        let c = coefficients(sigma_a, sigma_s);
        // Coincident points: finite and positive (the reference program gives NaN here).
        for theta in [0.0, 45.0, 89.0] {
            let q = plane_query(theta, 0.0);
            let s = DirectionalDipole.sd(&c, &q);
            assert!(s.is_finite() && s > 0.0, "r = 0, theta {theta}: {s}");
            let q = sphere_query(5.0, 0.0);
            assert!(DirectionalDipole.sd(&c, &q) > 0.0);
        }
        // The antipode: exactly 0, for both models finite.
        let q = sphere_query(5.0, 180.0);
        let q = Query {
            xo: DVec3::new(0.0, 0.0, -5.0),
            no: -DVec3::Z,
            ..q
        };
        assert!(DirectionalDipole::terms(&c, &q).is_none());
        assert_eq!(DirectionalDipole.sd(&c, &q), 0.0);
        assert_eq!(DirectionalDipole.s(&c, &q), 0.0);
        assert!(ClassicDipole.sd(&c, &q) > 0.0);
    }
}

#[test]
fn the_mu0_switch_example_is_front_lit() {
    // Pitfall 4: n_o = (sin 90, 0, cos 90) gives mu0 = 6e-17 > 0 in f64, the front-lit branch.
    let c = coefficients(0.01, 1.0);
    let q = sphere_query(5.0, 90.0);
    let mu0 = -q.no.dot(-DVec3::Z);
    assert!(mu0 > 0.0 && mu0 < 1e-16);
    let terms = DirectionalDipole::terms(&c, &q).unwrap();
    // Front-lit: d_r^2 = r^2 + D mu0 (D mu0 - 2 d_e cos_beta) is r^2 to within 1e-16; back-lit would add
    // (1/(3 sigma_t))^2 = 0.1100.
    let r2 = (q.xo - q.xi).length_squared();
    assert_close(terms.d_r * terms.d_r, r2, 1e-14, 0.0, "front-lit d_r");
}

#[test]
fn reciprocity_examples() {
    // Section 4.5: the model is not reciprocal; S includes the Fresnel transmittances.
    let c = coefficients(0.01, 1.0);
    let wi = unit_at(60.0);
    let wo = DVec3::new(-(30f64.to_radians().sin()), 0.0, 30f64.to_radians().cos());
    let forward = |xo: f64| Query {
        xi: DVec3::ZERO,
        ni: DVec3::Z,
        wi,
        xo: DVec3::new(xo, 0.0, 0.0),
        no: DVec3::Z,
        wo,
    };
    let swapped = |q: Query| Query {
        xi: q.xo,
        ni: q.no,
        wi: q.wo,
        xo: q.xi,
        no: q.ni,
        wo: q.wi,
    };
    let q = forward(-1.0);
    let s_io = DirectionalDipole.s(&c, &q);
    let s_oi = DirectionalDipole.s(&c, &swapped(q));
    assert_printed(s_io, "1.5169e-2", "S(i->o)");
    assert_printed(s_oi, "1.2794e-2", "S(o->i)");
    assert_printed(s_io / s_oi, "1.19", "ratio at x_o = -1");
    let q = forward(1.0);
    let ratio = DirectionalDipole.s(&c, &q) / DirectionalDipole.s(&c, &swapped(q));
    assert_printed(ratio, "0.77", "ratio at x_o = +1");
}

#[test]
fn cancellation_example() {
    // Pitfall 6: alpha' = 0.999, plane, normal incidence, r = 5 mm.
    let c = coefficients(0.0021, 2.19);
    let terms = DirectionalDipole::terms(&c, &plane_query(0.0, 5.0)).unwrap();
    assert_printed(terms.real, "2.63e-3", "real");
    assert_printed(terms.virtual_source, "2.20e-3", "virtual");
    assert_printed(terms.real - terms.virtual_source, "4.3e-4", "S_d");
}

#[test]
fn classic_dipole_profile() {
    let c = coefficients(0.01, 1.0);
    let table = [
        (0.0, "8.220776e-02"),
        (0.1, "8.099720e-02"),
        (0.5, "5.907206e-02"),
        (1.0, "2.996745e-02"),
        (2.0, "8.788832e-03"),
        (5.0, "1.222448e-03"),
    ];
    for (r, printed) in table {
        assert_printed(ClassicDipole::r_d(&c, r), printed, &format!("R_d({r})"));
        let q = Query::plane_normal_incidence(DVec3::new(r, 0.0, 0.0));
        assert_close(
            ClassicDipole.sd(&c, &q) * PI,
            ClassicDipole::r_d(&c, r),
            1e-15,
            0.0,
            "S_d = R_d / pi",
        );
    }
}

#[test]
fn classic_dipole_totals_closed_form_and_numerical() {
    let table = [
        ((0.01, 1.0), "0.636119", "0.63612"),
        ((0.1, 1.0), "0.308265", "0.30826"),
        ((0.5, 0.5), "0.074229", "0.07423"),
        ((0.0021, 2.19), "0.861283", "0.86128"),
    ];
    for ((sigma_a, sigma_s), closed, _) in table {
        let c = coefficients(sigma_a, sigma_s);
        let total = ClassicDipole::total_diffuse_reflectance(&c);
        assert_printed(
            total,
            closed,
            &format!("closed form ({sigma_a}, {sigma_s})"),
        );
        let numerical = PI * plane_integral(&ClassicDipole, &c, 0.0);
        assert_close(
            numerical,
            total,
            1e-9,
            0.0,
            "numerical vs closed-form total",
        );
    }
}

/// `pi * 4 C_phi(1/eta) * integral over the plane of S_d dA` at incidence `theta_i` (degrees).
fn directional_plane_albedo(c: &Coefficients, theta_i: f64) -> f64 {
    PI * 4.0 * c.c_phi_ext * plane_integral(&DirectionalDipole, c, theta_i.to_radians())
}

#[test]
fn directional_dipole_plane_albedo() {
    let table = [
        ((0.01, 1.0), "0.85248", "0.86825"),
        ((0.1, 1.0), "0.47230", "0.51095"),
        ((0.5, 0.5), "0.21468", "0.26090"),
        ((0.0021, 2.19), "1.09216", "1.09013"),
    ];
    for ((sigma_a, sigma_s), at_0, at_60) in table {
        let c = coefficients(sigma_a, sigma_s);
        assert_printed(
            directional_plane_albedo(&c, 0.0),
            at_0,
            &format!("albedo ({sigma_a}, {sigma_s}) at 0"),
        );
        assert_printed(
            directional_plane_albedo(&c, 60.0),
            at_60,
            &format!("albedo ({sigma_a}, {sigma_s}) at 60"),
        );
    }
    // Pitfall 7: above 1 at alpha' = 0.999, and 1.070 after multiplying by T12 (normal incidence).
    let c = coefficients(0.0021, 2.19);
    let t12 = fresnel::transmittance_external(ETA, 1.0);
    assert_printed(
        directional_plane_albedo(&c, 0.0) * t12,
        "1.070",
        "albedo times T12",
    );
}
