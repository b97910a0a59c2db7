//! Derivatives of both models: against finite differences, between first and second order dual
//! numbers, and the log-sigma chain rule.

use crate::common;

use common::assert_close;
use glam::DVec3;
use num_dual::{Dual2SVec64, hessian};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use sssfit::derivatives::{wrt_log_sigma, wrt_sigma};
use sssfit::material::Material;
use sssfit::models::bssrdf_wrt_sigma;
use sssfit::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole, Query};

/// A random unit vector in the hemisphere around `n`.
fn hemisphere(rng: &mut Xoshiro256PlusPlus, n: DVec3) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            let v = v / l;
            return if v.dot(n) > 0.0 { v } else { -v };
        }
    }
}

fn unit(rng: &mut Xoshiro256PlusPlus) -> DVec3 {
    hemisphere(rng, DVec3::Z) * if rng.random::<bool>() { 1.0 } else { -1.0 }
}

fn log_uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    (rng.random_range(lo.ln()..hi.ln())).exp()
}

/// A random material and a random query on a sphere (or the plane), the light in the hemisphere of
/// `n_i` and the camera in that of `n_o`.
fn random_case(rng: &mut Xoshiro256PlusPlus) -> (Material, Query) {
    let material = Material::new(
        log_uniform(rng, 1e-3, 1.0),
        log_uniform(rng, 0.1, 10.0),
        rng.random_range(-0.3..0.9),
        rng.random_range(1.0..1.6),
    )
    .unwrap();
    let radius = log_uniform(rng, 0.5, 50.0);
    let (ni, no) = (unit(rng), unit(rng));
    let query = if rng.random_range(0.0..1.0) < 0.2 {
        // The plane z = 0.
        let xo = DVec3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            0.0,
        );
        Query {
            xi: DVec3::ZERO,
            ni: DVec3::Z,
            wi: hemisphere(rng, DVec3::Z),
            xo,
            no: DVec3::Z,
            wo: hemisphere(rng, DVec3::Z),
        }
    } else {
        Query {
            xi: radius * ni,
            ni,
            wi: hemisphere(rng, ni),
            xo: radius * no,
            no,
            wo: hemisphere(rng, no),
        }
    };
    (material, query)
}

/// Central difference with one Richardson step (error O(h^4)). The relative step shrinks with the
/// optical distance `tau = sigma_tr r` of the query, since `exp(-tau)` varies by a relative `tau` per
/// relative change of the coefficients.
fn finite_difference(f: impl Fn(f64) -> f64, x: f64, tau: f64) -> f64 {
    let h = 1e-3 * x / (1.0 + tau);
    let d = |h: f64| (f(x + h) - f(x - h)) / (2.0 * h);
    (4.0 * d(h / 2.0) - d(h)) / 3.0
}

/// The optical distance `sigma_tr |x_o - x_i|` of a query.
fn tau(m: &Material, q: &Query) -> f64 {
    m.coefficients().sigma_tr * (q.xo - q.xi).length()
}

fn value(model: BssrdfKind, m: &Material, q: &Query, full: bool) -> f64 {
    let c = m.coefficients();
    if full {
        model.s(&c, q)
    } else {
        model.sd(&c, q)
    }
}

#[test]
fn gradients_agree_with_finite_differences() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let mut checked = [0usize; 2];
    for _ in 0..3000 {
        let (m, q) = random_case(&mut rng);
        for (k, model) in BssrdfKind::ALL.into_iter().enumerate() {
            let (sd, s) = match model {
                BssrdfKind::Directional => bssrdf_wrt_sigma(&DirectionalDipole, &m, &q),
                BssrdfKind::Dipole => bssrdf_wrt_sigma(&ClassicDipole, &m, &q),
            };
            // The real part of the dual evaluation is the f64 evaluation, up to the rounding of the
            // dual arithmetic (num-dual divides by multiplying with the reciprocal), amplified where
            // the real and the virtual source cancel.
            assert_close(
                sd.value,
                value(model, &m, &q, false),
                1e-12,
                1e-300,
                "value of S_d",
            );
            assert_close(
                s.value,
                value(model, &m, &q, true),
                1e-12,
                1e-300,
                "value of S",
            );
            // Smooth where the clamp is inactive with a margin (the finite difference must not cross
            // it) and where the real and virtual sources do not cancel to the last digits.
            if model == BssrdfKind::Directional {
                let Some(t) = DirectionalDipole::terms(&m.coefficients(), &q) else {
                    continue;
                };
                if sd.value < 1e-3 * t.real.abs() || sd.value < 1e-300 {
                    continue;
                }
            }
            for (full, vg) in [(false, sd), (true, s)] {
                let fa = finite_difference(
                    |x| value(model, &Material { sigma_a: x, ..m }, &q, full),
                    m.sigma_a,
                    tau(&m, &q),
                );
                let fs = finite_difference(
                    |x| value(model, &Material { sigma_s: x, ..m }, &q, full),
                    m.sigma_s,
                    tau(&m, &q),
                );
                // Relative to the scale of the gradient: sigma dS/dsigma is of the order of S.
                let scale = vg.value;
                assert_close(
                    m.sigma_a * vg.gradient[0],
                    m.sigma_a * fa,
                    1e-7,
                    1e-9 * scale,
                    "dS/dsigma_a",
                );
                assert_close(
                    m.sigma_s * vg.gradient[1],
                    m.sigma_s * fs,
                    1e-7,
                    1e-9 * scale,
                    "dS/dsigma_s",
                );
            }
            checked[k] += 1;
        }
    }
    assert!(checked[0] > 1500 && checked[1] > 2900, "{checked:?}");
}

#[test]
fn log_sigma_gradient_is_sigma_times_the_sigma_gradient() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    for _ in 0..500 {
        let (m, q) = random_case(&mut rng);
        let plain = wrt_sigma(&m, |c| DirectionalDipole.s(c, &q));
        let log = wrt_log_sigma(&m, |c| DirectionalDipole.s(c, &q));
        assert_eq!(plain.value, log.value);
        // The two differ only by rounding: the seeds differ by the factor sigma, and the derivative
        // parts then pass through the same cancellations (real minus virtual source, up to 1e3 for
        // high albedo) with different rounding.
        let floor = 1e-12 * plain.value;
        assert_close(
            log.gradient[0],
            m.sigma_a * plain.gradient[0],
            1e-10,
            floor,
            "ln sigma_a",
        );
        assert_close(
            log.gradient[1],
            m.sigma_s * plain.gradient[1],
            1e-10,
            floor,
            "ln sigma_s",
        );
    }
}

#[test]
fn second_derivatives_are_consistent_with_the_first() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
    let mut checked = 0;
    for _ in 0..400 {
        let (m, q) = random_case(&mut rng);
        for model in BssrdfKind::ALL {
            if model == BssrdfKind::Directional {
                let t = DirectionalDipole::terms(&m.coefficients(), &q);
                let sd = DirectionalDipole.sd(&m.coefficients(), &q);
                if t.is_none_or(|t| sd < 1e-3 * t.real.abs()) {
                    continue;
                }
            }
            let f = |x: nalgebra::SVector<Dual2SVec64<2>, 2>| {
                let md = Material {
                    sigma_a: x[0],
                    sigma_s: x[1],
                    g: m.g,
                    eta: m.eta,
                };
                model.s(&md.coefficients(), &q)
            };
            let (v, g, h) = hessian(f, &nalgebra::SVector::from([m.sigma_a, m.sigma_s]));
            // The first derivatives of the second-order type equal those of the first-order type.
            let first = wrt_sigma(&m, |c| model.s(c, &q));
            assert_close(v, first.value, 1e-14, 1e-300, "value");
            assert_close(g[0], first.gradient[0], 1e-13, 1e-300, "gradient a");
            assert_close(g[1], first.gradient[1], 1e-13, 1e-300, "gradient s");
            // The Hessian is symmetric and matches the finite differences of the exact gradient.
            assert_close(h[(0, 1)], h[(1, 0)], 1e-12, 1e-300, "symmetry");
            let grad_at = |a: f64, s: f64| {
                wrt_sigma(
                    &Material {
                        sigma_a: a,
                        sigma_s: s,
                        ..m
                    },
                    |c| model.s(c, &q),
                )
                .gradient
            };
            let t = tau(&m, &q);
            let ha = finite_difference(|a| grad_at(a, m.sigma_s)[0], m.sigma_a, t);
            let hs = finite_difference(|s| grad_at(m.sigma_a, s)[1], m.sigma_s, t);
            let has = finite_difference(|s| grad_at(m.sigma_a, s)[0], m.sigma_s, t);
            let scale = v;
            let (sa, ss) = (m.sigma_a, m.sigma_s);
            assert_close(
                sa * sa * h[(0, 0)],
                sa * sa * ha,
                1e-6,
                1e-9 * scale,
                "d2/dsigma_a2",
            );
            assert_close(
                ss * ss * h[(1, 1)],
                ss * ss * hs,
                1e-6,
                1e-9 * scale,
                "d2/dsigma_s2",
            );
            assert_close(
                sa * ss * h[(0, 1)],
                sa * ss * has,
                1e-6,
                1e-9 * scale,
                "d2/dsigma_a dsigma_s",
            );
            checked += 1;
        }
    }
    assert!(checked > 500, "{checked}");
}

#[test]
fn derivatives_at_zero_absorption_are_finite() {
    // sigma_a = 0 is a valid material; sigma_tr = 0 there and its square root has an infinite
    // derivative, which must not turn the other derivatives into NaN.
    let m = Material::new(0.0, 1.0, 0.0, 1.33).unwrap();
    let q = Query::plane_normal_incidence(DVec3::new(1.0, 0.0, 0.0));
    for model in BssrdfKind::ALL {
        let g = wrt_sigma(&m, |c| model.s(c, &q));
        assert!(
            g.value > 0.0 && g.gradient.iter().all(|d| d.is_finite()),
            "{model}: {g:?}"
        );
        let fs = finite_difference(
            |x| value(model, &Material { sigma_s: x, ..m }, &q, true),
            1.0,
            0.0,
        );
        assert_close(g.gradient[1], fs, 1e-7, 0.0, "dS/dsigma_s at sigma_a = 0");
    }
}
