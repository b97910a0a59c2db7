//! Unit tests of the beam (validation plan 9f): the index-matched closed form, the chord closed forms
//! against an explicit construction, the root finder against a dense grid, the symmetry about the light
//! axis, and the truncation rule.

use crate::render_support;

use glam::DVec3;
use rand::RngExt;
use rayon::prelude::*;
use render_support::{basis, in_ball, refract, to_sphere, unit};
use sssfit::render::beam::{Beam, Truncation, dropped_fraction};
use sssfit::rng::stream;
use std::f64::consts::{FRAC_PI_2, PI};

#[test]
fn the_index_matched_field_is_the_attenuated_straight_beam() {
    let mut rng = stream(1, 0);
    for case in 0..20 {
        let (c, radius, sigma_t) = (
            in_ball(&mut rng, DVec3::ZERO, 5.0),
            0.5 + 10.0 * rng.random::<f64>(),
            0.01 + rng.random::<f64>(),
        );
        let l = unit(&mut rng);
        let beam = Beam::new(c, radius, l, 2.5, 1.0, sigma_t);
        assert_eq!(beam.truncation(), Truncation { k: 0, dropped: 0.0 });
        for _ in 0..50 {
            let y = in_ball(&mut rng, c, radius);
            // The beam reaches y along -l from the surface point y + t l.
            let s = to_sphere(y, l, c, radius);
            let rays = beam.rays_through(y);
            assert_eq!(rays.len(), 1, "case {case}");
            let r = rays[0];
            let expected = 2.5 * (-sigma_t * s).exp();
            assert!(
                (r.irradiance - expected).abs() <= 1e-12 * expected,
                "case {case}: {} vs {expected}",
                r.irradiance
            );
            assert!((r.path_length - s).abs() <= 1e-12 * radius);
            assert!((r.direction + l).length() < 1e-15);
        }
    }
}

/// The explicit beam ray of incidence `theta` in the meridional plane `(e, l)` of the sphere `(c, R)`:
/// the vertices `P_0 .. P_{k+1}` and the chord directions, by vector Snell and reflection.
fn explicit_chords(
    c: DVec3,
    radius: f64,
    l: DVec3,
    e: DVec3,
    eta: f64,
    theta: f64,
    chords: usize,
) -> Vec<(DVec3, DVec3)> {
    let b = radius * theta.sin();
    let p0 = c + b * e + (radius * radius - b * b).sqrt() * l;
    let n0 = (p0 - c) / radius;
    let mut d = refract(-l, n0, 1.0, eta).expect("no total internal reflection from outside");
    let mut p = p0;
    let mut out = Vec::new();
    for _ in 0..=chords {
        out.push((p, d));
        let t = to_sphere(p + 1e-9 * radius * d, d, c, radius) + 1e-9 * radius;
        p += t * d;
        let n = (p - c) / radius;
        d -= 2.0 * d.dot(n) * n;
    }
    out
}

#[test]
fn the_closed_forms_of_path_length_and_direction_match_the_explicit_chords() {
    let mut rng = stream(2, 0);
    for &eta in &[1.33, 1.5, 1.05] {
        let (c, radius) = (DVec3::new(1.0, -2.0, 0.5), 3.0);
        let l = DVec3::new(0.3, 0.4, 0.866).normalize();
        let beam = Beam::with_truncation(
            c,
            radius,
            l,
            1.0,
            eta,
            0.2,
            Truncation { k: 3, dropped: 0.0 },
        );
        let mut checked = 0;
        for _ in 0..400 {
            let theta = rng.random_range(-1.5..1.5);
            let e = {
                let (a, b) = basis(l);
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                phi.cos() * a + phi.sin() * b
            };
            let k = rng.random_range(0..4usize);
            let chords = explicit_chords(c, radius, l, e, eta, theta, k + 1);
            let (pk, dk) = chords[k];
            let length = (chords[k + 1].0 - pk).length();
            let f = rng.random_range(0.05..0.95);
            let y = pk + f * length * dk;
            let s: f64 = (0..k)
                .map(|j| (chords[j + 1].0 - chords[j].0).length())
                .sum::<f64>()
                + f * length;
            // The ray of chord k with |theta| through y: the closed forms give its direction and s.
            let found = beam
                .rays_through(y)
                .into_iter()
                .find(|r| r.k == k && (r.theta.abs() - theta.abs()).abs() < 1e-8);
            let Some(r) = found else {
                panic!("eta {eta}: no ray of chord {k} with theta {theta} through {y}");
            };
            assert!(
                (r.direction - dk).length() < 1e-9,
                "eta {eta} k {k} theta {theta}: {} vs {dk}",
                r.direction
            );
            assert!(
                (r.path_length - s).abs() < 1e-9 * radius,
                "eta {eta} k {k}: s {} vs {s}",
                r.path_length
            );
            // The sign of theta says on which side of the axis the ray entered.
            let side = (y - c - (y - c).dot(l) * l).dot(e).signum();
            assert_eq!(
                r.theta.signum(),
                side * theta.signum(),
                "eta {eta} k {k} theta {theta}"
            );
            checked += 1;
        }
        assert_eq!(checked, 400);
    }
}

/// `h_k(theta)` from its definition (design note, section 3).
fn h(theta: f64, eta: f64, k: usize, radius: f64, u: f64, z: f64) -> f64 {
    let theta_t = (theta.sin() / eta).asin();
    let psi = theta + (k as f64 + 0.5) * (PI - 2.0 * theta_t);
    u * psi.sin() + z * psi.cos() - radius * theta_t.sin()
}

#[test]
fn the_root_finder_misses_no_root_of_a_dense_grid() {
    for &eta in &[1.33, 1.5] {
        let radius = 2.0;
        let beam = Beam::with_truncation(
            DVec3::ZERO,
            radius,
            DVec3::Z,
            1.0,
            eta,
            0.3,
            Truncation { k: 3, dropped: 0.0 },
        );
        let failures: Vec<String> = (0..10_000u64)
            .into_par_iter()
            .filter_map(|i| {
                let mut rng = stream(3, i);
                let y = in_ball(&mut rng, DVec3::ZERO, radius);
                let m = beam.meridional(y)?;
                for k in 0..=3 {
                    let mut roots = Vec::new();
                    beam.for_each_ray(&m, k, |r| roots.push(r.theta));
                    // Every root found is a root.
                    for &t in &roots {
                        if h(t, eta, k, radius, m.u, m.z).abs() > 1e-9 * radius {
                            return Some(format!("eta {eta} point {i} k {k}: theta {t} is not a root"));
                        }
                    }
                    // Every sign change of a grid of 2000 (k+1) nodes holds a root found.
                    let nodes = 2000 * (k + 1);
                    let (lo, hi) = (-FRAC_PI_2 + 1e-9, FRAC_PI_2 - 1e-9);
                    let theta = |g: usize| lo + (hi - lo) * g as f64 / nodes as f64;
                    let mut prev = h(theta(0), eta, k, radius, m.u, m.z);
                    for g in 0..nodes {
                        let next = h(theta(g + 1), eta, k, radius, m.u, m.z);
                        if (prev < 0.0) != (next < 0.0) {
                            let (a, b) = (theta(g) - 1e-12, theta(g + 1) + 1e-12);
                            if !roots.iter().any(|&t| t >= a && t <= b) {
                                return Some(format!("eta {eta} point {i} (u {}, z {}) k {k}: missed the root in [{a}, {b}]", m.u, m.z));
                            }
                        }
                        prev = next;
                    }
                }
                None
            })
            .collect();
        assert!(
            failures.is_empty(),
            "{} failures, first: {}",
            failures.len(),
            failures[0]
        );
    }
}

#[test]
fn the_pair_detection_finds_both_roots_next_to_the_fold() {
    // Near the first chord's fold caustic at eta = 1.33 (about (u, z) = (0.50, -0.60) R) two rays of
    // chord 0 pass within a twentieth of a grid cell of each other: no cell of the grid brackets them.
    let radius = 1.0;
    let beam = Beam::with_truncation(
        DVec3::ZERO,
        radius,
        DVec3::Z,
        1.0,
        1.33,
        0.3,
        Truncation { k: 0, dropped: 0.0 },
    );
    let mut found_close_pair = false;
    for i in 0..2000 {
        let u = 0.50 + 0.02 * i as f64 / 2000.0;
        let y = DVec3::new(u, 0.0, -0.6);
        let m = beam.meridional(y).unwrap();
        let mut roots = Vec::new();
        beam.for_each_ray(&m, 0, |r| roots.push((r.theta, r.irradiance)));
        roots.sort_by(|a, b| a.0.total_cmp(&b.0));
        for pair in roots.windows(2) {
            // Both rays are genuine and bright: the irradiance grows like distance^(-1/2) at the fold.
            if pair[1].0 - pair[0].0 < PI / 16.0 / 20.0 {
                found_close_pair = true;
                assert!(pair[0].1 > 10.0 && pair[1].1 > 10.0, "u {u}: {pair:?}");
            }
        }
    }
    assert!(
        found_close_pair,
        "no pair of roots closer than a tenth of a grid cell near the fold"
    );
}

#[test]
fn the_field_is_symmetric_about_the_light_axis() {
    let mut rng = stream(4, 0);
    let (c, radius) = (DVec3::new(0.5, 0.2, -1.0), 4.0);
    let l = DVec3::new(-0.2, 0.5, 0.7).normalize();
    for &eta in &[1.0, 1.33, 1.5] {
        let beam = Beam::new(c, radius, l, 1.0, eta, 0.4);
        for _ in 0..300 {
            let y = in_ball(&mut rng, c, radius);
            let rays = beam.rays_through(y);
            let total: f64 = rays.iter().map(|r| r.irradiance).sum();
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            // Rodrigues' rotation of y - c about l.
            let v = y - c;
            let rotated =
                c + v * angle.cos() + l.cross(v) * angle.sin() + l * l.dot(v) * (1.0 - angle.cos());
            let turned = beam.rays_through(rotated);
            let total_turned: f64 = turned.iter().map(|r| r.irradiance).sum();
            assert_eq!(
                rays.len(),
                turned.len(),
                "eta {eta}: ray count changed under rotation"
            );
            assert!(
                (total - total_turned).abs() <= 1e-9 * total.max(1e-300),
                "eta {eta}: {total} vs {total_turned}"
            );
        }
    }
}

#[test]
fn the_dropped_fractions_and_the_truncation_rule_are_those_of_the_design_note() {
    // Section 7, eta = 1.33: (sigma_t R, K, D_K) as printed (two significant digits).
    let table: [(f64, usize, f64); 20] = [
        (0.1, 0, 4.9e-2),
        (0.1, 1, 7.9e-3),
        (0.1, 3, 1.2e-3),
        (0.1, 10, 4.4e-5),
        (0.3, 0, 3.5e-2),
        (0.3, 1, 4.2e-3),
        (0.3, 2, 1.0e-3),
        (0.3, 6, 2.5e-5),
        (1.0, 0, 1.2e-2),
        (1.0, 1, 5.6e-4),
        (1.0, 2, 5.2e-5),
        (1.0, 3, 6.6e-6),
        (1.0, 4, 9.7e-7),
        (1.0, 6, 2.8e-8),
        (3.0, 0, 6.5e-4),
        (3.0, 1, 2.4e-6),
        (3.0, 2, 1.6e-8),
        (3.0, 3, 1.5e-10),
        (10.0, 0, 3.5e-8),
        (10.0, 1, 1.5e-14),
    ];
    for (optical_radius, k, printed) in table {
        let d = dropped_fraction(1.33, optical_radius, k);
        // Half a unit of the second significant digit, and a little for the printed rounding.
        assert!(
            (d - printed).abs() <= 0.051 * printed,
            "sigma_t R {optical_radius}, K {k}: {d:.3e} vs {printed:.1e}"
        );
    }
    // The rule K = max(3, smallest K with D_K < 1e-7).
    for (optical_radius, k) in [
        (2.0, 3),
        (5.0, 3),
        (1.5, 4),
        (1.0, 6),
        (0.5, 10),
        (0.3, 15),
        (0.1, 34),
    ] {
        let t = Truncation::choose(1.33, optical_radius);
        assert_eq!(t.k, k, "sigma_t R {optical_radius}");
        assert!(
            t.dropped < 1e-7 && dropped_fraction(1.33, optical_radius, t.k - 1) >= 1e-7 || t.k == 3
        );
    }
    // Index-matched: nothing is reflected, nothing dropped.
    assert_eq!(
        Truncation::choose(1.0, 0.1),
        Truncation { k: 0, dropped: 0.0 }
    );
}

#[test]
fn beam_points_lie_on_the_rays_the_connection_finds_and_their_density_integrates_to_one() {
    // A thin sphere (sigma_t R = 0.3, K = 15) off the origin with a tilted light.
    let (c, radius, sigma_t) = (DVec3::new(0.3, -0.2, 0.5), 1.0, 0.3);
    let l = DVec3::new(0.3, 0.4, 0.9).normalize();
    let beam = Beam::new(c, radius, l, 2.0, 1.33, sigma_t);
    let mut rng = stream(7, 0);
    let slab = |y: DVec3| {
        let z = (y - c).dot(l) / radius;
        usize::from(z > -0.5) + usize::from(z > 0.5)
    };
    // 1. Every sampled point is a root the connection finds: the same chord, |theta|, irradiance,
    //    path length and direction; and its density is the ray's.
    let mut counts = [0usize; 3];
    let n = 100_000;
    for i in 0..n {
        let xi = [rng.random(), rng.random(), rng.random(), rng.random()];
        let Some(p) = beam.sample_point(xi) else {
            continue;
        };
        assert!((p.position - c).length() <= radius * (1.0 + 1e-12));
        counts[slab(p.position)] += 1;
        if i % 100 == 0 {
            let rays = beam.rays_through(p.position);
            let same = rays
                .iter()
                .find(|r| r.k == p.ray.k && (r.theta.abs() - p.ray.theta).abs() < 1e-9);
            let Some(r) = same else {
                panic!("no ray of the connection matches {p:?}: {rays:?}");
            };
            assert!(
                (r.irradiance / p.ray.irradiance - 1.0).abs() < 1e-6,
                "{r:?} {p:?}"
            );
            assert!(
                (r.path_length - p.ray.path_length).abs() < 1e-9,
                "{r:?} {p:?}"
            );
            assert!(
                (r.direction - p.ray.direction).length() < 1e-9,
                "{r:?} {p:?}"
            );
            assert!((beam.point_density(r) / p.density - 1.0).abs() < 1e-6);
        }
    }
    // 2. The density summed over the rays through a point, integrated over the ball (uniform points),
    //    is 1, and over each slab it is the share of the samples there.
    let volume = 4.0 / 3.0 * PI * radius.powi(3);
    let m = 200_000;
    let mut sums = [[0.0f64; 2]; 3];
    for _ in 0..m {
        let y = in_ball(&mut rng, c, radius);
        let density: f64 = beam
            .rays_through(y)
            .iter()
            .map(|r| beam.point_density(r))
            .sum();
        let slab = &mut sums[slab(y)];
        slab[0] += density * volume;
        slab[1] += (density * volume).powi(2);
    }
    let mut total = 0.0;
    for (slab, count) in sums.iter().zip(counts) {
        let mean = slab[0] / m as f64;
        let se = ((slab[1] / m as f64 - mean * mean) / m as f64).sqrt();
        let share = count as f64 / n as f64;
        let se_share = (share * (1.0 - share) / n as f64).sqrt();
        let z = (mean - share) / (se * se + se_share * se_share).sqrt();
        println!("slab: integral {mean:.4} +- {se:.4}, share of samples {share:.4}: z {z:.2}");
        assert!(z.abs() < 4.0, "slab: {mean} +- {se} vs {share}");
        total += mean;
    }
    assert!(
        (total - 1.0).abs() < 0.03,
        "the density integrates to {total}"
    );
}
