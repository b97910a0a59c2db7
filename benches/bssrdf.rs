//! Throughput of one BSSRDF evaluation, per model, for f64 values and for the 2-gradient dual, one query
//! at a time (the scalar kernel) and in lanes (the batch functions on the best instruction set of this
//! CPU), plus a hand-written f64 directional dipole as the yardstick for the generic code at `T = f64`.
//!
//! `cargo bench --bench bssrdf`; the figures go to docs/benchmarks.md.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use sssfit::derivatives::seed_sigma;
use sssfit::lanes::Kernel;
use sssfit::material::{Coefficients, Material};
use sssfit::models::{
    BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole, Query, bssrdf_wrt_sigma_many,
    sd_and_s_many,
};
use sssfit::scalar::{Grad2, grad2_parts};
use std::hint::black_box;

/// Queries like those of the forward model: a sphere of radius 10 mm lit from +z, points of incidence
/// on the lit cap within a few mean free paths of the point of emergence, camera at 45 degrees.
fn queries(n: usize) -> Vec<Query> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let radius = 10.0;
    let wo = DVec3::new(0.5f64.sqrt(), 0.0, 0.5f64.sqrt());
    let on_sphere = |rng: &mut Xoshiro256PlusPlus, cos_min: f64| {
        let z: f64 = rng.random_range(cos_min..1.0);
        let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let s = (1.0 - z * z).sqrt();
        DVec3::new(s * phi.cos(), s * phi.sin(), z)
    };
    (0..n)
        .map(|_| {
            let ni = on_sphere(&mut rng, 0.0);
            let no = on_sphere(&mut rng, -0.3);
            Query {
                xi: radius * ni,
                ni,
                wi: DVec3::Z,
                xo: radius * no,
                no,
                wo,
            }
        })
        .collect()
}

/// The directional dipole's S_d written directly in f64, without generics (same maths as
/// `DirectionalDipole::sd`).
fn hand_written_sd(c: &Coefficients, q: &Query) -> f64 {
    let x = q.xo - q.xi;
    let r2 = x.length_squared();
    let r = r2.sqrt();
    let eta = c.material.eta;
    let cos_i = q.ni.dot(q.wi).clamp(0.0, 1.0);
    let cos_t = (1.0 - (1.0 - cos_i * cos_i) / (eta * eta)).max(0.0).sqrt();
    let w12 = -q.wi / eta - (cos_t - cos_i / eta) * q.ni;
    let n_star = if r == 0.0 {
        q.ni
    } else {
        let xh = x / r;
        let p = q.ni - q.ni.dot(xh) * xh;
        let l = p.length();
        if l < 1e-12 {
            return 0.0;
        }
        p / l
    };
    let z = c.z_v_dd;
    let d_v = (r2 + z * z).sqrt();
    let w_v = w12 - 2.0 * w12.dot(n_star) * n_star;
    let xv = x - z * n_star;
    let mu0 = -q.no.dot(w12);
    let d_r = if mu0 > 0.0 {
        let xw = x.dot(w12);
        let cos_beta = -((r2 - xw * xw).max(0.0) / (r2 + c.d_e * c.d_e)).sqrt();
        let dm = c.d * mu0;
        (r2 + dm * (dm - 2.0 * c.d_e * cos_beta)).sqrt()
    } else {
        (r2 + c.d_back_sq).sqrt()
    };
    let sp = |r: f64, xw: f64, wn: f64, xn: f64| {
        let sr = c.sigma_tr * r;
        let op = 1.0 + sr;
        let t1 = c.c_phi * (r * r / c.d + 3.0 * op * xw);
        let t2 = c.c_e
            * (3.0 * c.d * op * wn - (op + 3.0 * c.d / (r * r) * (3.0 * op + sr * sr) * xw) * xn);
        c.sp_d_prefactor * (-sr).exp() / (r * r * r) * (t1 - t2)
    };
    let s =
        sp(d_r, x.dot(w12), -mu0, x.dot(q.no)) - sp(d_v, xv.dot(w_v), w_v.dot(q.no), xv.dot(q.no));
    s.max(0.0)
}

/// Use the value and both derivatives, so that the compiler cannot drop the derivative arithmetic.
fn all_parts(x: Grad2) -> f64 {
    let [da, ds] = grad2_parts(&x);
    x.re + da + ds
}

fn bench(crit: &mut Criterion) {
    let qs = queries(4096);
    let material = Material::new(0.01, 1.0, 0.0, 1.33).unwrap();
    let c = material.coefficients();
    let c2 = seed_sigma(&material).coefficients();
    // The hand-written version computes the same numbers.
    for q in &qs {
        let (a, b) = (DirectionalDipole.sd(&c, q), hand_written_sd(&c, q));
        assert!((a - b).abs() <= 1e-12 * a.abs().max(1e-300), "{a} vs {b}");
    }
    let mut group = crit.benchmark_group("bssrdf");
    group.throughput(Throughput::Elements(qs.len() as u64));
    group.bench_function("directional/f64", |b| {
        b.iter(|| {
            qs.iter()
                .map(|q| DirectionalDipole.s(black_box(&c), q))
                .sum::<f64>()
        })
    });
    group.bench_function("directional/hand-written-f64", |b| {
        b.iter(|| {
            qs.iter()
                .map(|q| {
                    hand_written_sd(black_box(&c), q) * DirectionalDipole.transmittance(1.33, q)
                })
                .sum::<f64>()
        })
    });
    group.bench_function("directional/grad2", |b| {
        b.iter(|| {
            qs.iter()
                .map(|q| all_parts(DirectionalDipole.s(black_box(&c2), q)))
                .sum::<f64>()
        })
    });
    // The lane kernel of this CPU's best instruction set, on one thread (a pool of one), through the
    // batch functions (each case with its material; the coefficients are derived once here).
    let cases: Vec<(Material, Query)> = qs.iter().map(|q| (material, *q)).collect();
    let kernel = Kernel::best();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for (name, model) in [
        ("directional", BssrdfKind::Directional),
        ("dipole", BssrdfKind::Dipole),
    ] {
        group.bench_function(format!("{name}/lanes-f64-{kernel}"), |b| {
            b.iter(|| {
                pool.install(|| match model {
                    BssrdfKind::Directional => {
                        sd_and_s_many(&DirectionalDipole, black_box(&cases), kernel)
                    }
                    BssrdfKind::Dipole => sd_and_s_many(&ClassicDipole, black_box(&cases), kernel),
                })
            })
        });
        group.bench_function(format!("{name}/lanes-grad2-{kernel}"), |b| {
            b.iter(|| {
                pool.install(|| match model {
                    BssrdfKind::Directional => {
                        bssrdf_wrt_sigma_many(&DirectionalDipole, black_box(&cases), kernel)
                    }
                    BssrdfKind::Dipole => {
                        bssrdf_wrt_sigma_many(&ClassicDipole, black_box(&cases), kernel)
                    }
                })
            })
        });
    }
    group.bench_function("dipole/f64", |b| {
        b.iter(|| {
            qs.iter()
                .map(|q| ClassicDipole.s(black_box(&c), q))
                .sum::<f64>()
        })
    });
    group.bench_function("dipole/grad2", |b| {
        b.iter(|| {
            qs.iter()
                .map(|q| all_parts(ClassicDipole.s(black_box(&c2), q)))
                .sum::<f64>()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
