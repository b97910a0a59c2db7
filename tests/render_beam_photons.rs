//! The beam's irradiance field against brute-force photon counting (validation plan 9c).
//!
//! Photons are traced in 3-D, independently of the renderer: impact point uniform on the disk, vector
//! Snell refraction, ray-sphere intersections and Fresnel-weighted internal reflections. In a voxel, the
//! track length of chord `k` weighted by the photon's power times `exp(-sigma_t s)` (integrated exactly
//! over the segment), over the voxel's volume, is an unbiased estimate of the voxel-averaged fluence of
//! chord `k`; the renderer's `sum_roots E_k`, integrated over the same voxel by quadrature, must agree.
//! Tolerance: 4 photon standard errors (from 16 independent batches) plus 1e-3 relative for the
//! quadrature.

use crate::render_support;

use glam::DVec3;
use rand::RngExt;
use rayon::prelude::*;
use render_support::{basis, fresnel, mean_se, refract, to_sphere};
use sssfit::numerics::gauss_legendre_on;
use sssfit::render::beam::{Beam, Truncation};
use sssfit::rng::stream2;

const CHORDS: usize = 3;
const BATCHES: usize = 16;
const SIGMA_T: f64 = 0.3;

/// The points of the validation plan, `(u, z) / R`: one in every root-count region, the fold and the axis.
const POINTS: [(f64, f64); 8] = [
    (0.3, 0.5),
    (0.6, -0.2),
    (0.3, -0.85),
    (0.05, -0.75),
    (0.85, 0.1),
    (0.15, 0.0),
    (0.42, -0.69),
    (0.5, -0.5),
];

/// A voxel: a ring `|u - u0| <= a/2, |z - z0| <= a/2` about the light axis, or an axis-aligned cube.
#[derive(Debug, Clone, Copy)]
enum Voxel {
    Ring { u0: f64, z0: f64, a: f64 },
    Cube { center: DVec3, a: f64 },
}

/// The scene of one comparison.
struct Setup {
    c: DVec3,
    radius: f64,
    l: DVec3,
    eta: f64,
    voxels: Vec<Voxel>,
}

impl Voxel {
    fn volume(&self) -> f64 {
        match *self {
            Voxel::Ring { u0, a, .. } => 2.0 * std::f64::consts::PI * u0 * a * a,
            Voxel::Cube { a, .. } => a * a * a,
        }
    }

    /// The parameter intervals of the segment `p + t d`, `t in [0, len]`, inside the voxel.
    fn overlaps(&self, s: &Setup, p: DVec3, d: DVec3, len: f64, out: &mut Vec<(f64, f64)>) {
        out.clear();
        match *self {
            Voxel::Ring { u0, z0, a } => {
                // The slab in z, then the cylindrical shell u in [u0 - a/2, u0 + a/2].
                let (zp, zd) = ((p - s.c).dot(s.l), d.dot(s.l));
                let (mut lo, mut hi) = (0.0f64, len);
                if zd.abs() < 1e-300 {
                    if (zp - z0).abs() > 0.5 * a {
                        return;
                    }
                } else {
                    let (t1, t2) = ((z0 - 0.5 * a - zp) / zd, (z0 + 0.5 * a - zp) / zd);
                    lo = lo.max(t1.min(t2));
                    hi = hi.min(t1.max(t2));
                }
                if lo >= hi {
                    return;
                }
                let wp = (p - s.c) - zp * s.l;
                let wd = d - zd * s.l;
                // u^2(t) = A t^2 + 2 B t + C.
                let (qa, qb, qc) = (wd.length_squared(), wp.dot(wd), wp.length_squared());
                let inside = |r: f64| -> Option<(f64, f64)> {
                    // t with u^2(t) <= r^2.
                    if qa < 1e-300 {
                        return (qc <= r * r).then_some((f64::NEG_INFINITY, f64::INFINITY));
                    }
                    let disc = qb * qb - qa * (qc - r * r);
                    (disc > 0.0).then(|| {
                        let root = disc.sqrt();
                        ((-qb - root) / qa, (-qb + root) / qa)
                    })
                };
                let Some((o1, o2)) = inside(u0 + 0.5 * a) else {
                    return;
                };
                let (lo, hi) = (lo.max(o1), hi.min(o2));
                if lo >= hi {
                    return;
                }
                match inside(u0 - 0.5 * a) {
                    None => out.push((lo, hi)),
                    Some((i1, i2)) => {
                        if i1 > lo {
                            out.push((lo, hi.min(i1)));
                        }
                        if i2 < hi {
                            out.push((lo.max(i2), hi));
                        }
                    }
                }
            }
            Voxel::Cube { center, a } => {
                let (mut lo, mut hi) = (0.0f64, len);
                for axis in 0..3 {
                    let (pa, da, ca) = (p[axis], d[axis], center[axis]);
                    if da.abs() < 1e-300 {
                        if (pa - ca).abs() > 0.5 * a {
                            return;
                        }
                        continue;
                    }
                    let (t1, t2) = ((ca - 0.5 * a - pa) / da, (ca + 0.5 * a - pa) / da);
                    lo = lo.max(t1.min(t2));
                    hi = hi.min(t1.max(t2));
                }
                if lo < hi {
                    out.push((lo, hi));
                }
            }
        }
    }
}

/// Per batch, voxel and chord: the fluence and the net flux vector (photon estimates).
type Tally = Vec<Vec<[(f64, DVec3); CHORDS]>>;

fn photon_tally(s: &Setup, photons_per_batch: usize, seed: u64) -> Tally {
    let (e1, e2) = basis(s.l);
    let area = std::f64::consts::PI * s.radius * s.radius;
    (0..BATCHES)
        .into_par_iter()
        .map(|batch| {
            let mut tally = vec![[(0.0, DVec3::ZERO); CHORDS]; s.voxels.len()];
            let mut rng = stream2(seed, batch as u64, 0);
            let mut spans = Vec::new();
            let power0 = area / photons_per_batch as f64; // E0 = 1
            for _ in 0..photons_per_batch {
                // 1. Impact point uniform on the disk, entry on the lit hemisphere, refraction.
                let rho = s.radius * rng.random::<f64>().sqrt();
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let b = rho * (phi.cos() * e1 + phi.sin() * e2);
                let mut p = s.c + b + (s.radius * s.radius - rho * rho).sqrt() * s.l;
                let n = (p - s.c) / s.radius;
                let cos_i = n.dot(s.l);
                let mut power = power0 * (1.0 - fresnel(cos_i, 1.0, s.eta));
                let Some(mut d) = refract(-s.l, n, 1.0, s.eta) else {
                    continue;
                };
                let mut path = 0.0;
                for k in 0..CHORDS {
                    // 2. The chord, and its track in every voxel, attenuated from entry.
                    let len =
                        to_sphere(p + 1e-12 * s.radius * d, d, s.c, s.radius) + 1e-12 * s.radius;
                    for (voxel, row) in s.voxels.iter().zip(tally.iter_mut()) {
                        voxel.overlaps(s, p, d, len, &mut spans);
                        for &(t0, t1) in &spans {
                            let w = power
                                * ((-SIGMA_T * (path + t0)).exp() - (-SIGMA_T * (path + t1)).exp())
                                / SIGMA_T;
                            let entry = &mut row[k];
                            entry.0 += w;
                            entry.1 += w * d;
                        }
                    }
                    // 3. The internal reflection, with the Fresnel reflectance seen from inside.
                    p += len * d;
                    path += len;
                    let n = (p - s.c) / s.radius;
                    power *= fresnel(d.dot(n), s.eta, 1.0);
                    d -= 2.0 * d.dot(n) * n;
                }
            }
            // Per unit volume.
            for (v, voxel) in s.voxels.iter().enumerate() {
                let vol = voxel.volume();
                for e in tally[v].iter_mut() {
                    e.0 /= vol;
                    e.1 /= vol;
                }
            }
            tally
        })
        .collect()
}

/// The field `(sum_roots E_k, sum_roots E_k d_k)` at `y`, 0 outside the sphere.
fn field(s: &Setup, beam: &Beam, k: usize, y: DVec3) -> (f64, DVec3) {
    let mut acc = (0.0, DVec3::ZERO);
    if (y - s.c).length() < s.radius
        && let Some(m) = beam.meridional(y)
    {
        beam.for_each_ray(&m, k, |r| {
            acc.0 += r.irradiance;
            acc.1 += r.irradiance * r.direction;
        });
    }
    acc
}

/// The quadrature of chord `k`'s field over a ring voxel, in the meridional half-plane `(e_u, l)`.
struct RingQuadrature<'a> {
    s: &'a Setup,
    beam: &'a Beam,
    k: usize,
    e_u: DVec3,
}

impl RingQuadrature<'_> {
    /// Two-point Gauss-Legendre over the rectangle `[u0, u1] x [z0, z1]` of `2 pi u (E, E d.l)`.
    fn cell(&self, (u0, u1, z0, z1): (f64, f64, f64, f64)) -> [f64; 2] {
        let s = self.s;
        let mut acc = [0.0; 2];
        for (u, wu) in gauss_legendre_on(2, u0, u1) {
            for (z, wz) in gauss_legendre_on(2, z0, z1) {
                let (e, f) = field(s, self.beam, self.k, s.c + u * self.e_u + z * s.l);
                let w = 2.0 * std::f64::consts::PI * u * wu * wz;
                acc[0] += w * e;
                acc[1] += w * f.dot(s.l);
            }
        }
        acc
    }

    /// Adaptive refinement of a cell: split into four until the estimate changes by less than `tol` (or
    /// 10 levels); returns the integral and the sum of the last changes (an estimate of the error). The
    /// integrand jumps and has inverse-square-root peaks where a fold caustic crosses the voxel, which
    /// only a refinement toward the fold integrates well.
    fn adaptive(
        &self,
        cell: (f64, f64, f64, f64),
        whole: [f64; 2],
        tol: f64,
        depth: u32,
    ) -> ([f64; 2], f64) {
        let (u0, u1, z0, z1) = cell;
        let (um, zm) = (0.5 * (u0 + u1), 0.5 * (z0 + z1));
        let quarters = [
            (u0, um, z0, zm),
            (um, u1, z0, zm),
            (u0, um, zm, z1),
            (um, u1, zm, z1),
        ];
        let parts = quarters.map(|q| self.cell(q));
        let sum = [0, 1].map(|i| parts.iter().map(|p| p[i]).sum::<f64>());
        let change = (sum[0] - whole[0]).abs();
        if change <= tol || depth >= 10 {
            return (sum, change);
        }
        let mut total = ([0.0; 2], 0.0);
        for (q, part) in quarters.into_iter().zip(parts) {
            let (v, e) = self.adaptive(q, part, 0.25 * tol, depth + 1);
            total.0[0] += v[0];
            total.0[1] += v[1];
            total.1 += e;
        }
        total
    }
}

/// The voxel average of `sum_roots E_k` and of `sum_roots E_k d_k` (for rings only its axial component,
/// the radial ones cancel around the ring), and an estimate of the quadrature error of the first.
fn reference(s: &Setup, beam: &Beam, voxel: &Voxel, k: usize) -> (f64, DVec3, f64) {
    let vol = voxel.volume();
    match *voxel {
        Voxel::Ring { u0, z0, a } => {
            let (e_u, _) = basis(s.l);
            let quad = RingQuadrature { s, beam, k, e_u };
            // A 16 x 16 grid of cells, each refined to 2e-4 of the cell's share of the voxel.
            let n = 16;
            let h = a / n as f64;
            let cells: Vec<(f64, f64, f64, f64)> = (0..n * n)
                .map(|c| {
                    let (i, j) = ((c % n) as f64, (c / n) as f64);
                    let (ua, za) = (u0 - 0.5 * a + i * h, z0 - 0.5 * a + j * h);
                    (ua, ua + h, za, za + h)
                })
                .collect();
            let coarse: Vec<[f64; 2]> = cells.iter().map(|&c| quad.cell(c)).collect();
            let scale: f64 = coarse.iter().map(|c| c[0].abs()).sum::<f64>().max(1e-300);
            let (mut value, mut axial, mut error) = (0.0, 0.0, 0.0);
            for (&c, &q) in cells.iter().zip(&coarse) {
                let (v, e) = quad.adaptive(c, q, 2e-4 * scale / (n * n) as f64, 0);
                value += v[0];
                axial += v[1];
                error += e;
            }
            (value / vol, axial / vol * s.l, error / vol)
        }
        Voxel::Cube { center, a } => {
            // Fixed composite rules at two resolutions; the photon errors of the small cubes are larger.
            let cube = |panels: usize| {
                let h = a / panels as f64;
                let xs: Vec<(f64, f64)> = (0..panels)
                    .flat_map(|i| {
                        gauss_legendre_on(2, -0.5 * a + i as f64 * h, -0.5 * a + (i + 1) as f64 * h)
                    })
                    .collect();
                let mut acc = (0.0, DVec3::ZERO);
                for &(x, wx) in &xs {
                    for &(y, wy) in &xs {
                        for &(z, wz) in &xs {
                            let (e, f) = field(s, beam, k, center + DVec3::new(x, y, z));
                            acc.0 += wx * wy * wz * e;
                            acc.1 += wx * wy * wz * f;
                        }
                    }
                }
                (acc.0 / vol, acc.1 / vol)
            };
            let (fine, coarse) = (cube(32), cube(16));
            (fine.0, fine.1, (fine.0 - coarse.0).abs())
        }
    }
}

fn compare(s: &Setup, photons_per_batch: usize, seed: u64, what: &str) -> usize {
    let beam = Beam::with_truncation(
        s.c,
        s.radius,
        s.l,
        1.0,
        s.eta,
        SIGMA_T,
        Truncation {
            k: CHORDS - 1,
            dropped: 0.0,
        },
    );
    let tally = photon_tally(s, photons_per_batch, seed);
    let references: Vec<(f64, DVec3, f64)> = (0..s.voxels.len() * CHORDS)
        .into_par_iter()
        .map(|i| reference(s, &beam, &s.voxels[i / CHORDS], i % CHORDS))
        .collect();
    let mut nonzero = 0;
    let mut failures = Vec::new();
    let mut worst = (0.0f64, 0.0f64);
    for (v, voxel) in s.voxels.iter().enumerate() {
        for k in 0..CHORDS {
            let (reference_fluence, reference_flux, quadrature) = references[v * CHORDS + k];
            assert!(
                quadrature <= 0.01 * reference_fluence,
                "{what} {voxel:?} k {k}: the quadrature has not converged ({quadrature:.2e} of {reference_fluence:.4e})"
            );
            let mut check = |name: &str,
                             values: Vec<f64>,
                             expected: f64,
                             failures: &mut Vec<String>| {
                let (mean, se) = mean_se(&values);
                if se > 0.0 && name == "fluence" {
                    worst.0 = worst.0.max((mean - expected).abs() / se);
                    worst.1 = worst.1.max((mean - expected).abs() / expected.abs());
                }
                // The quadrature's error estimate applies to the flux components in proportion.
                let quad = quadrature * expected.abs() / reference_fluence.max(1e-300);
                let tol = 4.0 * se + 1e-3 * expected.abs() + quad;
                if (mean - expected).abs() > tol {
                    failures.push(format!("{what} {voxel:?} k {k} {name}: photons {mean:.5e} +- {se:.2e}, beam {expected:.5e}"));
                }
            };
            let fluence: Vec<f64> = tally.iter().map(|b| b[v][k].0).collect();
            check("fluence", fluence, reference_fluence, &mut failures);
            let axes: Vec<DVec3> = match voxel {
                Voxel::Ring { .. } => vec![s.l],
                Voxel::Cube { .. } => vec![DVec3::X, DVec3::Y, DVec3::Z],
            };
            for axis in axes {
                let flux: Vec<f64> = tally.iter().map(|b| b[v][k].1.dot(axis)).collect();
                check("flux", flux, reference_flux.dot(axis), &mut failures);
            }
            if reference_fluence > 0.0 {
                nonzero += 1;
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    println!(
        "{what}: {nonzero} lit voxel-chord pairs; largest |difference| {:.2} photon standard errors, {:.2e} relative",
        worst.0, worst.1
    );
    nonzero
}

fn rings(radius: f64) -> Vec<Voxel> {
    POINTS
        .iter()
        .map(|&(u, z)| Voxel::Ring {
            u0: u * radius,
            z0: z * radius,
            a: 0.04 * radius,
        })
        .collect()
}

#[test]
fn ring_voxels_agree_with_photon_counting() {
    let mut nonzero = 0;
    for (i, &(eta, radius)) in [(1.33, 1.0), (1.33, 10.0), (1.5, 1.0), (1.5, 10.0)]
        .iter()
        .enumerate()
    {
        let s = Setup {
            c: DVec3::ZERO,
            radius,
            l: DVec3::Z,
            eta,
            voxels: rings(radius),
        };
        nonzero += compare(&s, 200_000, 10 + i as u64, &format!("eta {eta} R {radius}"));
    }
    // Most point-chord pairs are lit (the shadow zones leave some at 0, which photons must confirm).
    assert!(nonzero >= 70, "only {nonzero} lit comparisons");
}

#[test]
fn cube_voxels_with_a_tilted_light_and_an_offset_centre_agree_with_photon_counting() {
    let (c, radius) = (DVec3::new(0.3, -0.2, 0.1), 1.0);
    let l = DVec3::new(0.3, -0.2, 0.9).normalize();
    let (e1, e2) = basis(l);
    let mut rng = stream2(20, 0, 0);
    let voxels = POINTS
        .iter()
        .map(|&(u, z)| {
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let e_u = phi.cos() * e1 + phi.sin() * e2;
            Voxel::Cube {
                center: c + radius * (u * e_u + z * l),
                a: 0.04 * radius,
            }
        })
        .collect();
    let s = Setup {
        c,
        radius,
        l,
        eta: 1.33,
        voxels,
    };
    let nonzero = compare(&s, 250_000, 21, "cubes");
    assert!(nonzero >= 17, "only {nonzero} lit comparisons");
}
