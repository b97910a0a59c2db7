//! The lane kernels against the scalar reference, on every instruction set this CPU has (each path
//! forced in turn): the polynomial `exp` against libm and against mpmath's values; the bare BSSRDF over
//! the stress grid; the forward model's images, Jacobians and standard errors; and the same bytes
//! whatever the thread count.

use crate::common;

use common::stress::{Grid, queries};
use glam::DVec3;
use sssfit::derivatives::{ValueAndGradient, wrt_sigma};
use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::lanes::{self, Isa, Kernel, Lanes, Task, exp_lanes};
use sssfit::material::Material;
use sssfit::models::bssrdf_wrt_sigma;
use sssfit::models::{
    BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole, Incidence, OwnedQueryColumns, Query,
    QueryColumns, SWithGradient, bssrdf_wrt_sigma_many, s_columns, s_columns_into,
    s_wrt_sigma_columns, s_wrt_sigma_columns_into, sd_and_s_many,
};
use sssfit::scalar::{Grad2, Scalar, grad2_parts};
use sssfit::scene::Scene;

/// The agreement the lane paths must reach with the scalar path, relative to the size of what is
/// summed or differenced (see `scale_of`).
const AGREEMENT: f64 = 1e-13;

/// `exp` over a slice, `W` at a time.
struct ExpTask<'a, const W: usize>(&'a [f64]);

impl<const W: usize> Task for ExpTask<'_, W> {
    type Output = Vec<f64>;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.0.len());
        for c in self.0.chunks(W) {
            let mut l = [0.0; W];
            l[..c.len()].copy_from_slice(c);
            out.extend_from_slice(&exp_lanes(Lanes(l)).0[..c.len()]);
        }
        out
    }
}

fn exp_on(isa: Isa, xs: &[f64]) -> Vec<f64> {
    sssfit::with_width!(isa.width(), W => lanes::enter(isa, ExpTask::<W>(xs)))
}

/// The distance in units in the last place between two non-negative f64 (infinity included).
fn ulps(a: f64, b: f64) -> u64 {
    assert!(a >= 0.0 && b >= 0.0, "{a} {b}");
    a.to_bits().abs_diff(b.to_bits())
}

/// Seeded arguments over the range of `exp` (mostly the models' x <= 0).
fn exp_arguments() -> Vec<f64> {
    let mut rng = sssfit::rng::stream(3, 0);
    use rand::RngExt;
    let mut xs: Vec<f64> = (0..600_000)
        .map(|_| rng.random_range(-746.0..0.0))
        .collect();
    xs.extend((0..100_000).map(|_| rng.random_range(0.0..710.0)));
    xs.extend((0..100_000).map(|_| rng.random_range(-1.0..1.0)));
    xs.extend((0..200_000).map(|_| {
        let m = 10f64.powf(rng.random_range(-20.0..2.87));
        if rng.random::<bool>() { m } else { -m }
    }));
    // The reduction's boundaries, (k + 1/2) ln 2, and their neighbours.
    for k in -1076..1024 {
        let mid = (k as f64 + 0.5) * std::f64::consts::LN_2;
        for d in -3i64..=3 {
            xs.push(f64::from_bits((mid.to_bits() as i64 + d) as u64));
        }
    }
    xs.retain(|x| (-746.0..=710.0).contains(x));
    xs
}

#[test]
fn exp_is_within_one_ulp_of_libm_on_every_instruction_set() {
    let xs = exp_arguments();
    let libm: Vec<f64> = xs.iter().map(|x| x.exp()).collect();
    for isa in Isa::all_available() {
        let ours = exp_on(isa, &xs);
        let mut worst = (0, 0.0);
        let mut equal = 0usize;
        for ((&x, &a), &b) in xs.iter().zip(&ours).zip(&libm) {
            let d = ulps(a, b);
            if d > worst.0 {
                worst = (d, x);
            }
            equal += usize::from(d == 0);
        }
        println!(
            "{isa}: {} arguments, {:.4}% identical to libm, worst {} ulp at {:e}",
            xs.len(),
            100.0 * equal as f64 / xs.len() as f64,
            worst.0,
            worst.1
        );
        assert!(
            worst.0 <= 1,
            "{isa}: {} ulp from libm at x = {:e}",
            worst.0,
            worst.1
        );
    }
}

#[test]
fn exp_is_within_one_ulp_of_the_exact_value_from_mpmath() {
    let table = include_str!("data/exp_mpmath.txt");
    let rows: Vec<(f64, f64, f64)> = table
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let hex = |s: &str| f64::from_bits(u64::from_str_radix(s, 16).unwrap());
            (hex(f[0]), hex(f[1]), f[2].parse().unwrap())
        })
        .collect();
    assert!(rows.len() > 2000);
    let xs: Vec<f64> = rows.iter().map(|r| r.0).collect();
    // The error of a value in ulps of the correctly rounded one: (value - rounded) / ulp - offset.
    let error = |value: f64, rounded: f64, offset: f64| -> f64 {
        if rounded.is_infinite() {
            return if value.is_infinite() {
                0.0
            } else {
                f64::INFINITY
            };
        }
        (value.to_bits() as f64 - rounded.to_bits() as f64) - offset
    };
    let libm_worst = rows
        .iter()
        .map(|&(x, r, o)| error(x.exp(), r, o).abs())
        .fold(0.0, f64::max);
    println!("libm: worst {libm_worst:.3} ulp from the exact value");
    assert!(libm_worst < 1.0, "the table or libm is off by {libm_worst}");
    for isa in Isa::all_available() {
        let ours = exp_on(isa, &xs);
        let (mut worst, mut at) = (0.0f64, 0.0);
        for (&(x, r, o), &v) in rows.iter().zip(&ours) {
            let e = error(v, r, o).abs();
            if e > worst {
                (worst, at) = (e, x);
            }
        }
        println!("{isa}: worst {worst:.3} ulp from the exact value (at {at:e})");
        assert!(
            worst < 1.0,
            "{isa}: {worst} ulp from mpmath's value at x = {at:e}"
        );
    }
}

#[test]
fn exp_handles_the_ends_of_the_range() {
    let xs = [
        f64::NAN,
        f64::NEG_INFINITY,
        f64::INFINITY,
        -1e300,
        1e300,
        -746.0,
        -745.2,
        709.8,
        0.0,
        -0.0,
    ];
    for isa in Isa::all_available() {
        let e = exp_on(isa, &xs);
        assert!(e[0].is_nan(), "{isa}");
        assert_eq!(
            &e[1..],
            &[
                0.0,
                f64::INFINITY,
                0.0,
                f64::INFINITY,
                0.0,
                0.0,
                f64::INFINITY,
                1.0,
                1.0
            ]
        );
    }
}

/// `f` over a slice on lanes, `W` at a time (padded with zeros).
struct MapTask<'a, const W: usize>(&'a [f64], fn(Lanes<W>) -> [Lanes<W>; 2]);

impl<const W: usize> Task for MapTask<'_, W> {
    type Output = Vec<[f64; 2]>;
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) -> Vec<[f64; 2]> {
        let mut out = Vec::with_capacity(self.0.len());
        for c in self.0.chunks(W) {
            let mut l = [0.0; W];
            l[..c.len()].copy_from_slice(c);
            let [a, b] = (self.1)(Lanes(l));
            out.extend((0..c.len()).map(|i| [a.0[i], b.0[i]]));
        }
        out
    }
}

/// `(sin x, cos x)` and `(e^x - 1, 0)` of every argument on `isa`.
fn trig_on(isa: Isa, xs: &[f64]) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    sssfit::with_width!(isa.width(), W => {
        let sin_cos: fn(Lanes<W>) -> [Lanes<W>; 2] = |x| {
            let (s, c) = lanes::sin_cos_lanes(x);
            [s, c]
        };
        let exp_m1: fn(Lanes<W>) -> [Lanes<W>; 2] = |x| [lanes::exp_m1_lanes(x), Lanes::splat(0.0)];
        (
            lanes::enter(isa, MapTask::<W>(xs, sin_cos)),
            lanes::enter(isa, MapTask::<W>(xs, exp_m1)),
        )
    })
}

/// `|a - b|` in units in the last place of `b` (the spacing of f64 at `|b|`; 0 and subnormals
/// measured with the smallest normal's spacing).
fn ulps_of(a: f64, b: f64) -> f64 {
    let m = b.abs().max(f64::MIN_POSITIVE);
    (a - b).abs() / (f64::from_bits(m.to_bits() + 1) - m)
}

/// Seeded arguments for `sin_cos` and `exp_m1`: the quadrature's polar angles `[0, pi]` and mapped
/// coordinates `v < 0`, wider ranges, tiny magnitudes, and the neighbours of the reduction's
/// boundaries `(k + 1/2) pi/2` and of the multiples of `pi/2`.
fn trig_arguments() -> Vec<f64> {
    use rand::RngExt;
    let mut rng = sssfit::rng::stream(5, 0);
    let mut xs: Vec<f64> = (0..300_000)
        .map(|_| rng.random_range(0.0..std::f64::consts::PI))
        .collect();
    xs.extend((0..100_000).map(|_| rng.random_range(-30.0..0.0)));
    xs.extend((0..100_000).map(|_| rng.random_range(-1.0..1.0)));
    xs.extend((0..100_000).map(|_| rng.random_range(-1e4..1e4)));
    xs.extend((0..100_000).map(|_| {
        let m = 10f64.powf(rng.random_range(-20.0..0.0));
        if rng.random::<bool>() { m } else { -m }
    }));
    for k in -40..40 {
        for at in [k as f64, k as f64 + 0.5] {
            let x = at * std::f64::consts::FRAC_PI_2;
            for d in -3i64..=3 {
                xs.push(f64::from_bits((x.to_bits() as i64 + d) as u64));
            }
        }
    }
    xs
}

#[test]
fn sin_cos_and_exp_m1_are_within_two_ulp_of_libm_on_every_instruction_set() {
    let xs = trig_arguments();
    for isa in Isa::all_available() {
        let (sin_cos, exp_m1) = trig_on(isa, &xs);
        let mut worst = [(0.0f64, 0.0); 3];
        for (k, &x) in xs.iter().enumerate() {
            let (s, c) = x.sin_cos();
            let errors = [
                ulps_of(sin_cos[k][0], s),
                ulps_of(sin_cos[k][1], c),
                ulps_of(exp_m1[k][0], x.exp_m1()),
            ];
            for j in 0..3 {
                if errors[j] > worst[j].0 {
                    worst[j] = (errors[j], x);
                }
            }
        }
        println!("{isa}: worst (ulp, at x) of sin, cos, exp_m1: {worst:?}");
        for (name, (e, x)) in ["sin", "cos", "exp_m1"].iter().zip(worst) {
            assert!(e <= 2.0, "{isa}: {name} is {e} ulp from libm at x = {x:e}");
        }
    }
}

#[test]
fn the_radial_nodes_in_lanes_are_the_scalar_nodes() {
    for radius in [1.0, 100.0] {
        let config = IntegratorConfig::of(IntegratorKind::Quadrature, 256);
        let (_, _, reference) = forward(radius, config, Kernel::Scalar);
        let want = reference.pixel_samples();
        for isa in Isa::all_available() {
            let (_, _, fm) = forward(radius, config, Kernel::Lanes(isa));
            let got = fm.pixel_samples();
            assert_eq!(got.len(), want.len());
            for ((_, a), (px, b)) in got.iter().zip(&want) {
                assert_eq!(a.len(), b.len(), "pixel {}", px.index);
                // Relative to the pixel's largest weight: near the terminator `n_i . w_L` is a
                // difference of numbers of size 1, and a weight there carries its absolute rounding.
                let scale = b.iter().map(|t| t.weight.abs()).fold(0.0, f64::max);
                for (s, t) in a.iter().zip(b) {
                    // A node's polar angle (up to pi) carries a few ulp from the map's exp and
                    // expm1 and from sin/cos: a few 1e-16 radians.
                    assert!(
                        (s.ni - t.ni).abs().max_element() <= 1e-14,
                        "{isa}: {s:?} {t:?}"
                    );
                    assert!(
                        (s.weight - t.weight).abs() <= 1e-13 * scale,
                        "{isa}: {s:?} {t:?} (largest weight {scale:e})"
                    );
                }
            }
        }
    }
}

/// Every (material, query) of the bounded stress grid, in the grid's order.
fn stress_cases() -> Vec<(Material, Query)> {
    let grid = Grid::bounded();
    let mut out = Vec::new();
    for &radius in &grid.radii {
        let qs = queries(&grid, radius);
        for &sa in &grid.sigma_a {
            for &ss in &grid.sigma_s {
                for &eta in &grid.eta {
                    if let Ok(m) = Material::new(sa, ss, 0.0, eta) {
                        out.extend(qs.iter().map(|(_, q)| (m, *q)));
                    }
                }
            }
        }
    }
    out
}

/// The size of what a model's `S_d` (and its derivatives) at one query is computed from: for the
/// directional dipole the two sources it is the difference of (where they cancel, the difference
/// cannot be more accurate than a rounding error of the sources), for the classic dipole its two
/// (positive) sources; for the value and the two derivatives. A derivative is a sum of many
/// contributions of the chain rule, which cancel where `S` hardly depends on a coefficient (at low
/// albedo, on `sigma_s`): its scale is at least the value's per unit of the coefficient (an error of
/// `1e-13 S` in the derivative with respect to `ln sigma`).
fn scale_of(model: BssrdfKind, m: &Material, q: &Query) -> [f64; 3] {
    let [v, a, s] = source_scale(model, m, q);
    let per_unit = |x: f64, sigma: f64| if sigma > 0.0 { x.max(v / sigma) } else { x };
    [v, per_unit(a, m.sigma_a), per_unit(s, m.sigma_s)]
}

/// The sums of the magnitudes of a model's sources, for the value and the two derivatives.
fn source_scale(model: BssrdfKind, m: &Material, q: &Query) -> [f64; 3] {
    match model {
        BssrdfKind::Directional => {
            let c = sssfit::derivatives::seed_sigma(m).coefficients();
            match DirectionalDipole::terms(&c, q) {
                Some(t) => {
                    let (a, b) = (grad2_parts(&t.real), grad2_parts(&t.virtual_source));
                    [
                        t.real.re.abs() + t.virtual_source.re.abs(),
                        a[0].abs() + b[0].abs(),
                        a[1].abs() + b[1].abs(),
                    ]
                }
                None => [0.0; 3],
            }
        }
        BssrdfKind::Dipole => {
            // The two sources of R_d, each with its derivatives.
            let r = (q.xo - q.xi).length();
            let g = wrt_sigma(m, |c| {
                let d = (c.z_r * c.z_r + r * r).sqrt();
                let t = c.sigma_tr * d;
                c.z_r * (t + 1.0) * (-t).exp() / (d * d * d) * c.alpha_p
            });
            let h = wrt_sigma(m, |c| {
                let d = (c.z_v * c.z_v + r * r).sqrt();
                let t = c.sigma_tr * d;
                c.z_v * (t + 1.0) * (-t).exp() / (d * d * d) * c.alpha_p
            });
            let k = 0.25 / std::f64::consts::PI / std::f64::consts::PI;
            [
                k * (g.value.abs() + h.value.abs()),
                k * (g.gradient[0].abs() + h.gradient[0].abs()),
                k * (g.gradient[1].abs() + h.gradient[1].abs()),
            ]
        }
    }
}

/// The worst `|lane - scalar| / scale` over the value and the two derivatives.
fn disagreement(lane: &ValueAndGradient, scalar: &ValueAndGradient, scale: [f64; 3]) -> f64 {
    let parts = |v: &ValueAndGradient| [v.value, v.gradient[0], v.gradient[1]];
    let (a, b) = (parts(lane), parts(scalar));
    (0..3)
        .map(|j| {
            let d = (a[j] - b[j]).abs();
            if d == 0.0 { 0.0 } else { d / scale[j] }
        })
        .fold(0.0, f64::max)
}

fn bssrdf_many(
    model: BssrdfKind,
    cases: &[(Material, Query)],
    kernel: Kernel,
) -> Vec<(ValueAndGradient, ValueAndGradient)> {
    match model {
        BssrdfKind::Directional => bssrdf_wrt_sigma_many(&DirectionalDipole, cases, kernel),
        BssrdfKind::Dipole => bssrdf_wrt_sigma_many(&ClassicDipole, cases, kernel),
    }
}

#[test]
fn the_bare_bssrdf_in_lanes_matches_the_scalar_path_over_the_stress_grid() {
    let mut cases = stress_cases();
    // A second copy in a scrambled order, so that the lanes of a group hold different materials.
    let n = cases.len();
    let scrambled: Vec<_> = (0..n).map(|i| cases[(i * 7919) % n]).collect();
    cases.extend(scrambled);
    for model in BssrdfKind::ALL {
        let scalar: Vec<_> = cases
            .iter()
            .map(|(m, q)| match model {
                BssrdfKind::Directional => bssrdf_wrt_sigma(&DirectionalDipole, m, q),
                BssrdfKind::Dipole => bssrdf_wrt_sigma(&ClassicDipole, m, q),
            })
            .collect();
        assert_eq!(
            bssrdf_many(model, &cases, Kernel::Scalar),
            scalar,
            "{model}"
        );
        let scales: Vec<[f64; 3]> = cases.iter().map(|(m, q)| scale_of(model, m, q)).collect();
        for isa in Isa::all_available() {
            let lanes = bssrdf_many(model, &cases, Kernel::Lanes(isa));
            let values = match model {
                BssrdfKind::Directional => {
                    sd_and_s_many(&DirectionalDipole, &cases, Kernel::Lanes(isa))
                }
                BssrdfKind::Dipole => sd_and_s_many(&ClassicDipole, &cases, Kernel::Lanes(isa)),
            };
            let (mut worst, mut at, mut identical) = (0.0f64, 0, 0usize);
            for (k, ((l, s), scale)) in lanes.iter().zip(&scalar).zip(&scales).enumerate() {
                let t = model_transmittance(&cases[k]);
                let d = disagreement(&l.0, &s.0, *scale).max(disagreement(
                    &l.1,
                    &s.1,
                    scale.map(|x| x * t),
                ));
                identical += usize::from(l == s);
                if d > worst {
                    (worst, at) = (d, k);
                }
                // The f64 batch against the scalar f64 evaluation.
                let (m, q) = &cases[k];
                let c = m.coefficients();
                let want = [model.sd(&c, q), model.s(&c, q)];
                for (j, scale) in [scale[0], scale[0] * t].into_iter().enumerate() {
                    let e = (values[k][j] - want[j]).abs();
                    assert!(
                        e == 0.0 || e <= AGREEMENT * scale,
                        "{model} {isa} f64 case {k}: {:?} vs {want:?}",
                        values[k]
                    );
                }
            }
            println!(
                "{model} {isa}: {} cases, {:.1}% identical, worst disagreement {worst:.2e} (case {at}: {:?})",
                cases.len(),
                100.0 * identical as f64 / cases.len() as f64,
                cases[at]
            );
            assert!(
                worst <= AGREEMENT,
                "{model} {isa}: {worst:e} at case {at}: {:?}",
                cases[at]
            );
        }
    }
}

/// The column batch (one material, queries as columns) against the scalar path, for every material
/// of the stress grid with all its queries: the scalar kernel gives the scalar values exactly, the
/// lanes agree to 1e-13 of the sources' scale, as the array batch does.
#[test]
fn the_column_batch_matches_the_scalar_path_over_the_stress_grid() {
    let cases = stress_cases();
    let mut runs: Vec<(Material, Vec<Query>)> = Vec::new();
    for (m, q) in &cases {
        match runs.last_mut() {
            Some((last, qs)) if last == m => qs.push(*q),
            _ => runs.push((*m, vec![*q])),
        }
    }
    let (mut worst, mut compared) = (0.0f64, 0usize);
    for model in BssrdfKind::ALL {
        for (m, qs) in &runs {
            let owned = OwnedQueryColumns::from_queries(qs);
            let columns = owned.view();
            let run = |kernel| match model {
                BssrdfKind::Directional => {
                    s_wrt_sigma_columns(&DirectionalDipole, m, &columns, kernel).unwrap()
                }
                BssrdfKind::Dipole => {
                    s_wrt_sigma_columns(&ClassicDipole, m, &columns, kernel).unwrap()
                }
            };
            let values = |kernel| match model {
                BssrdfKind::Directional => {
                    s_columns(&DirectionalDipole, m, &columns, kernel).unwrap()
                }
                BssrdfKind::Dipole => s_columns(&ClassicDipole, m, &columns, kernel).unwrap(),
            };
            let scalar: Vec<ValueAndGradient> = qs
                .iter()
                .map(|q| match model {
                    BssrdfKind::Directional => bssrdf_wrt_sigma(&DirectionalDipole, m, q).1,
                    BssrdfKind::Dipole => bssrdf_wrt_sigma(&ClassicDipole, m, q).1,
                })
                .collect();
            let as_values = |g: &SWithGradient| -> Vec<ValueAndGradient> {
                (0..g.s.len())
                    .map(|k| ValueAndGradient {
                        value: g.s[k],
                        gradient: [g.ds_dsigma_a[k], g.ds_dsigma_s[k]],
                    })
                    .collect()
            };
            assert_eq!(as_values(&run(Kernel::Scalar)), scalar, "{model} {m:?}");
            let c = m.coefficients();
            let want: Vec<f64> = qs.iter().map(|q| model.s(&c, q)).collect();
            assert_eq!(values(Kernel::Scalar), want, "{model} {m:?}");
            for isa in Isa::all_available() {
                let lanes = as_values(&run(Kernel::Lanes(isa)));
                let f64_lanes = values(Kernel::Lanes(isa));
                for (k, q) in qs.iter().enumerate() {
                    let t = model_transmittance(&(*m, *q));
                    let scale = scale_of(model, m, q).map(|x| x * t);
                    let d = disagreement(&lanes[k], &scalar[k], scale);
                    let e = (f64_lanes[k] - want[k]).abs();
                    let e = if e == 0.0 { 0.0 } else { e / scale[0] };
                    assert!(
                        d.max(e) <= AGREEMENT,
                        "{model} {isa} {m:?} query {k}: {:?} vs {:?}",
                        lanes[k],
                        scalar[k]
                    );
                    worst = worst.max(d).max(e);
                    compared += 1;
                }
            }
        }
    }
    println!("column batch: {compared} comparisons, worst disagreement {worst:.2e}");
}

/// A batch of any length gives, query by query, exactly the values of a longer batch: the partial last
/// chunk (padded) and the parallel slices (4096 queries) change nothing. Lengths 1 to 17 and around
/// the slice size.
#[test]
fn the_column_batch_is_the_same_at_every_length() {
    let cases = stress_cases();
    let m = cases[0].0;
    let qs: Vec<Query> = cases.iter().map(|(_, q)| *q).cycle().take(4100).collect();
    for isa in Isa::all_available() {
        let kernel = Kernel::Lanes(isa);
        let all = OwnedQueryColumns::from_queries(&qs);
        let full = s_wrt_sigma_columns(&DirectionalDipole, &m, &all.view(), kernel).unwrap();
        let full_f64 = s_columns(&DirectionalDipole, &m, &all.view(), kernel).unwrap();
        for n in (1..=17).chain(4093..=4100) {
            let part = OwnedQueryColumns::from_queries(&qs[..n]);
            let got = s_wrt_sigma_columns(&DirectionalDipole, &m, &part.view(), kernel).unwrap();
            assert_eq!(got.s, full.s[..n], "{isa} n = {n}");
            assert_eq!(got.ds_dsigma_a, full.ds_dsigma_a[..n], "{isa} n = {n}");
            assert_eq!(got.ds_dsigma_s, full.ds_dsigma_s[..n], "{isa} n = {n}");
            let got = s_columns(&DirectionalDipole, &m, &part.view(), kernel).unwrap();
            assert_eq!(got, full_f64[..n], "{isa} n = {n}");
        }
    }
}

/// Queries lit from one direction give, given that direction once ([`Incidence::Shared`]), the values
/// of the same queries with `w_i` as three columns, bit for bit, on the scalar path and on every
/// instruction set, with and without the gradient; the batch's length check then leaves `w_i` out.
#[test]
fn the_column_batch_with_one_light_direction_is_the_batch_with_its_columns() {
    let cases = stress_cases();
    let m = cases[0].0;
    let w_l = DVec3::new(1.0, 0.0, 1.0).normalize();
    // The stress grid's points and normals, every query lit from w_l; 4099 queries, so that a partial
    // last chunk and two parallel slices are included.
    let qs: Vec<Query> = cases
        .iter()
        .map(|(_, q)| Query { wi: w_l, ..*q })
        .cycle()
        .take(4099)
        .collect();
    let owned = OwnedQueryColumns::from_queries(&qs);
    let (columns, shared) = (owned.view(), owned.view().lit_from(w_l));
    assert!(matches!(shared.wi, Incidence::Shared(w) if w == w_l));
    let mut kernels = vec![Kernel::Scalar];
    kernels.extend(Isa::all_available().into_iter().map(Kernel::Lanes));
    for kernel in kernels {
        for model in BssrdfKind::ALL {
            let (want, got, want_f64, got_f64) = match model {
                BssrdfKind::Directional => (
                    s_wrt_sigma_columns(&DirectionalDipole, &m, &columns, kernel).unwrap(),
                    s_wrt_sigma_columns(&DirectionalDipole, &m, &shared, kernel).unwrap(),
                    s_columns(&DirectionalDipole, &m, &columns, kernel).unwrap(),
                    s_columns(&DirectionalDipole, &m, &shared, kernel).unwrap(),
                ),
                BssrdfKind::Dipole => (
                    s_wrt_sigma_columns(&ClassicDipole, &m, &columns, kernel).unwrap(),
                    s_wrt_sigma_columns(&ClassicDipole, &m, &shared, kernel).unwrap(),
                    s_columns(&ClassicDipole, &m, &columns, kernel).unwrap(),
                    s_columns(&ClassicDipole, &m, &shared, kernel).unwrap(),
                ),
            };
            assert!(want.s.iter().any(|&s| s > 0.0), "{model}: all zero");
            assert_eq!(got, want, "{model} {kernel:?}");
            assert_eq!(got_f64, want_f64, "{model} {kernel:?}");
        }
    }
    // A w_i column of another length is refused; shared, the w_i columns are not read at all.
    let Incidence::Columns(wi) = columns.wi else {
        unreachable!("the owned columns hold w_i")
    };
    let short = QueryColumns {
        wi: Incidence::Columns([wi[0], &wi[1][..4098], wi[2]]),
        ..columns
    };
    let e = s_columns(&DirectionalDipole, &m, &short, Kernel::best()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "column `wi.y` has 4098 values, the queries 4099"
    );
    let ok = s_columns(&DirectionalDipole, &m, &short.lit_from(w_l), Kernel::best());
    assert_eq!(
        ok.unwrap(),
        s_columns(&DirectionalDipole, &m, &shared, Kernel::best()).unwrap()
    );
}

/// A column of another length is refused, by name.
#[test]
fn a_query_column_of_another_length_is_refused() {
    let q = Query::plane_normal_incidence(DVec3::new(0.5, 0.0, 0.0));
    let owned = OwnedQueryColumns::from_queries(&[q, q, q]);
    let columns = owned.view();
    let short = QueryColumns {
        no: [columns.no[0], columns.no[1], &columns.no[2][..2]],
        ..columns
    };
    let m = Material::new(0.01, 1.0, 0.0, 1.3).unwrap();
    let e = s_columns(&DirectionalDipole, &m, &short, Kernel::best()).unwrap_err();
    assert_eq!(e.to_string(), "column `no.z` has 2 values, the queries 3");
}

/// The lane kernels called directly (`LaneKernels`, which does not return errors), whose loads and
/// stores are not bounds checked, panic on a query column or an output column shorter than the
/// queries, on every lane instruction set of this machine, instead of reading or writing past it.
#[test]
fn the_lane_kernels_panic_on_a_short_column() {
    let q = Query::plane_normal_incidence(DVec3::new(0.5, 0.0, 0.0));
    let owned = OwnedQueryColumns::from_queries(&[q; 9]);
    let columns = owned.view().lit_from(DVec3::Z);
    let short = QueryColumns {
        wo: [columns.wo[0], columns.wo[1], &columns.wo[2][..5]],
        ..columns
    };
    let c = Material::new(0.01, 1.0, 0.0, 1.3).unwrap().coefficients();
    for isa in Isa::all_available() {
        let kernels = DirectionalDipole.lane_kernels();
        let refused =
            |f: &dyn Fn()| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).is_err();
        assert!(refused(&|| kernels.columns_f64(
            &c,
            &short,
            &mut [0.0; 9],
            isa
        )));
        assert!(refused(&|| kernels.columns_f64(
            &c,
            &columns,
            &mut [0.0; 8],
            isa
        )));
        let g = sssfit::derivatives::seed_sigma(&Material::new(0.01, 1.0, 0.0, 1.3).unwrap())
            .coefficients();
        assert!(refused(&|| {
            let (mut a, mut b, mut s) = ([0.0; 9], [0.0; 9], [0.0; 3]);
            kernels.columns_grad2(&g, &columns, [&mut a, &mut b, &mut s], isa)
        }));
        let mut full = [0.0; 9];
        kernels.columns_f64(&c, &columns, &mut full, isa);
        assert!(full.iter().all(|v| *v > 0.0));
    }
}

/// The `_into` variants write the same values into the caller's columns, over old contents, and refuse
/// an output column of another length, by name.
#[test]
fn the_batches_into_callers_columns_give_the_same_values() {
    let qs: Vec<Query> = (0..9)
        .map(|k| Query::plane_normal_incidence(DVec3::new(0.1 + 0.2 * k as f64, 0.05, 0.0)))
        .collect();
    let owned = OwnedQueryColumns::from_queries(&qs);
    let m = Material::new(0.01, 1.0, 0.0, 1.3).unwrap();
    let kernel = Kernel::best();
    let fresh = s_wrt_sigma_columns(&DirectionalDipole, &m, &owned.view(), kernel).unwrap();
    let mut reused = SWithGradient {
        s: vec![f64::NAN; 9],
        ds_dsigma_a: vec![7.0; 9],
        ds_dsigma_s: vec![-1.0; 9],
    };
    s_wrt_sigma_columns_into(&DirectionalDipole, &m, &owned.view(), kernel, &mut reused).unwrap();
    assert_eq!(reused, fresh);
    let mut s = vec![f64::NAN; 9];
    s_columns_into(&DirectionalDipole, &m, &owned.view(), kernel, &mut s).unwrap();
    assert_eq!(
        s,
        s_columns(&DirectionalDipole, &m, &owned.view(), kernel).unwrap()
    );
    reused.ds_dsigma_s.pop();
    let e = s_wrt_sigma_columns_into(&DirectionalDipole, &m, &owned.view(), kernel, &mut reused)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "column `ds_dsigma_s` has 8 values, the queries 9"
    );
    let e = s_columns_into(&DirectionalDipole, &m, &owned.view(), kernel, &mut s[..3]).unwrap_err();
    assert_eq!(e.to_string(), "column `s` has 3 values, the queries 9");
}

fn model_transmittance((m, q): &(Material, Query)) -> f64 {
    DirectionalDipole.transmittance(m.eta, q)
}

/// The forward model of a small default scene with `kernel`.
fn forward(
    radius: f64,
    config: IntegratorConfig,
    kernel: Kernel,
) -> (Scene, Material, ImageIntegral) {
    let scene = common::small_scene(radius, 24);
    let m = Material::new(0.01, 0.3, scene.g, scene.eta).unwrap();
    let fm = ImageIntegral::new(&scene, IntegratorConfig { kernel, ..config }, &m).unwrap();
    (scene, m, fm)
}

/// Per pixel of the computed pixels: `T21 sum_k w_k |dS_d,k / dsigma|`, the scale of the Jacobian's
/// sums (a derivative image crosses 0 where its terms cancel).
fn jacobian_scale<M: BssrdfModel>(
    fm: &ImageIntegral,
    model: &M,
    m: &Material,
) -> Vec<(usize, [f64; 3])> {
    let ctx = fm.context();
    let c = sssfit::derivatives::seed_sigma(m).coefficients();
    fm.pixel_samples()
        .into_iter()
        .map(|(px, samples)| {
            let mut sum = [0.0; 3];
            for s in &samples {
                let q = Query {
                    xi: ctx.center + ctx.radius * s.ni,
                    ni: s.ni,
                    wi: ctx.w_l,
                    xo: px.view.xo,
                    no: px.view.no,
                    wo: px.view.wo,
                };
                let v: Grad2 = model.sd(&c, &q);
                let g = grad2_parts(&v);
                sum[0] += (v.re * s.weight).abs();
                sum[1] += (g[0] * s.weight).abs();
                sum[2] += (g[1] * s.weight).abs();
            }
            (px.index, sum.map(|x| x * px.t21))
        })
        .collect()
}

fn check_forward<M: BssrdfModel>(model: &M, radius: f64, config: IntegratorConfig) -> f64 {
    let (_, m, reference) = forward(radius, config, Kernel::Scalar);
    let (image, jac) = reference.image_and_jacobian(model, &m);
    let (value, stderr) = reference.image_and_stderr(model, &m);
    let scales = jacobian_scale(&reference, model, &m);
    let mut worst = 0.0f64;
    for isa in Isa::all_available() {
        let (_, _, fm) = forward(radius, config, Kernel::Lanes(isa));
        let (image_l, jac_l) = fm.image_and_jacobian(model, &m);
        let (value_l, stderr_l) = fm.image_and_stderr(model, &m);
        let f64_image = fm.image(model, &m);
        for &(i, scale) in &scales {
            let got = [image_l.values[i], jac_l[0].values[i], jac_l[1].values[i]];
            let want = [image.values[i], jac[0].values[i], jac[1].values[i]];
            for j in 0..3 {
                let d = (got[j] - want[j]).abs() / scale[j].max(f64::MIN_POSITIVE);
                assert!(
                    d <= AGREEMENT,
                    "{} R {radius} {} {isa}: pixel {i} column {j}: {} vs {} ({d:e})",
                    model.name(),
                    config.kind,
                    got[j],
                    want[j]
                );
                worst = worst.max(d);
            }
            // The f64 image and the value of the dual evaluation, and the statistics' estimate.
            let rel = |a: f64, b: f64| (a - b).abs() / scale[0].max(f64::MIN_POSITIVE);
            assert!(rel(f64_image.values[i], image.values[i]) <= AGREEMENT);
            assert!(rel(value_l.values[i], value.values[i]) <= AGREEMENT);
            if let (Some(a), Some(b)) = (&stderr_l, &stderr) {
                assert!(
                    (a.values[i] - b.values[i]).abs()
                        <= 1e-9 * b.values[i].abs() + 1e-13 * scale[0]
                );
            }
        }
        assert_eq!(stderr_l.is_some(), stderr.is_some());
    }
    worst
}

#[test]
fn forward_images_and_jacobians_in_lanes_match_the_scalar_path() {
    for radius in [1.0, 10.0, 100.0] {
        for kind in [
            IntegratorKind::Quadrature,
            IntegratorKind::Qmc,
            IntegratorKind::Mc,
        ] {
            let config = IntegratorConfig::of(kind, 64);
            let a = check_forward(&DirectionalDipole, radius, config);
            let b = check_forward(&ClassicDipole, radius, config);
            println!("R {radius} {kind}: worst {a:.2e} (directional), {b:.2e} (dipole)");
        }
    }
}

#[test]
fn every_memory_budget_gives_the_same_lane_results() {
    // Kept geometry; kept samples without the geometry; nothing kept.
    let config = IntegratorConfig::of(IntegratorKind::Quadrature, 128);
    let (_, m, kept) = forward(10.0, config, Kernel::best());
    let samples_only = kept.sample_count() * std::mem::size_of::<sssfit::forward::Sample>();
    for model in BssrdfKind::ALL {
        let run = |fm: &ImageIntegral| match model {
            BssrdfKind::Directional => fm.image_and_jacobian(&DirectionalDipole, &m),
            BssrdfKind::Dipole => fm.image_and_jacobian(&ClassicDipole, &m),
        };
        let want = run(&kept);
        for cache_bytes in [samples_only, 0] {
            let (_, _, fm) = forward(
                10.0,
                IntegratorConfig {
                    cache_bytes,
                    ..config
                },
                Kernel::best(),
            );
            assert_eq!(run(&fm), want, "{model}, budget {cache_bytes}");
        }
    }
}

#[test]
fn lane_results_are_the_same_bytes_whatever_the_thread_count() {
    let config = IntegratorConfig::of(IntegratorKind::Quadrature, 128);
    for isa in Isa::all_available() {
        let (_, m, fm) = forward(10.0, config, Kernel::Lanes(isa));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let (v, j) = fm.image_and_jacobian(&DirectionalDipole, &m);
                let f = fm.image(&ClassicDipole, &m);
                let cases: Vec<(Material, Query)> = (0..5000)
                    .map(|k| {
                        let t = k as f64 * 1e-3;
                        (
                            m,
                            Query::plane_normal_incidence(DVec3::new(
                                t.cos() * t,
                                t.sin() * t,
                                0.0,
                            )),
                        )
                    })
                    .collect();
                (
                    v,
                    j,
                    f,
                    bssrdf_wrt_sigma_many(&DirectionalDipole, &cases, Kernel::Lanes(isa)),
                )
            })
        };
        let one = run(1);
        let two = run(2);
        assert!(
            one.0
                .values
                .iter()
                .zip(&two.0.values)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert!(one.1 == two.1 && one.2 == two.2 && one.3 == two.3, "{isa}");
    }
}

#[test]
fn a_kernel_the_cpu_lacks_is_refused_with_a_clear_message() {
    let scene = common::small_scene(10.0, 8);
    let m = Material::new(0.01, 0.3, scene.g, scene.eta).unwrap();
    for isa in Isa::ALL {
        let config = IntegratorConfig {
            kernel: Kernel::Lanes(isa),
            ..IntegratorConfig::default()
        };
        match ImageIntegral::new(&scene, config, &m) {
            Ok(_) => assert!(isa.available()),
            Err(e) => {
                assert!(!isa.available());
                assert!(e.to_string().contains(isa.name()), "{e}");
            }
        }
    }
}

/// `SSSFIT_KERNEL` pins the kernel of the binary: each kernel this CPU has gives the same bytes run
/// after run, the kernels agree to rounding (not bit for bit: that is why it can be pinned), and a name
/// that is not a kernel, or one this CPU lacks, is refused before any work (exit code 2, the variable
/// named, nothing written).
#[test]
fn the_kernel_pinned_by_the_environment_is_used_and_a_bad_one_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.toml");
    std::fs::write(
        &scene,
        "[sphere]\nradius = 5.0\n[camera]\nwidth = 12\nheight = 12\nextent = 11.0\n",
    )
    .unwrap();
    let predict = |kernel: &str, out: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_sssfit"))
            .env(lanes::KERNEL_VARIABLE, kernel)
            .args([
                "-q",
                "predict",
                "--model",
                "directional",
                "--sigma-a",
                "0.02",
            ])
            .args([
                "--sigma-s",
                "0.6",
                "--samples",
                "64",
                "--scene",
                scene.to_str().unwrap(),
            ])
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let mut images = Vec::new();
    for kernel in Kernel::all_available() {
        let bytes: Vec<Vec<u8>> = (0..2)
            .map(|run| {
                let out = dir.path().join(format!("{}-{run}.exr", kernel.name()));
                let o = predict(kernel.name(), &out);
                common::cli::assert_success(&o);
                std::fs::read(&out).unwrap()
            })
            .collect();
        assert_eq!(bytes[0], bytes[1], "{kernel}");
        let out = dir.path().join(format!("{}-0.exr", kernel.name()));
        images.push(sssfit::image::read_exr(&out).unwrap());
    }
    let reference = images[0].channel(sssfit::image::channel::R).unwrap();
    for image in &images[1..] {
        for (a, b) in reference
            .iter()
            .zip(image.channel(sssfit::image::channel::R).unwrap())
        {
            assert!((a - b).abs() <= 1e-5 * a.abs().max(1e-6), "{a} {b}");
        }
    }
    let missing: Vec<&str> = ["avx9"]
        .into_iter()
        .chain(
            Isa::ALL
                .into_iter()
                .filter(|isa| !isa.available())
                .map(|isa| isa.name()),
        )
        .collect();
    for bad in missing {
        let out = dir.path().join("bad.exr");
        let o = predict(bad, &out);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad}: {stderr}");
        assert!(stderr.contains(&format!("SSSFIT_KERNEL={bad}")), "{stderr}");
        assert!(!out.exists());
    }
}
