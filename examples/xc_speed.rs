//! The Rust side of the cross-check speed comparison (crosscheck/bench.sh): the same work as the JAX and
//! Dr.Jit runs, timed warm, median of several runs.
//!
//! ```text
//! cargo run --release --example xc_speed -- --export DIR [--runs N] [--queries N] [--write-bssrdf FILE]
//!     [--only image|jacobian|bare|bare-wi|bare-f64] [--kernel scalar|baseline|avx2|avx512]
//! ```
//!
//! `DIR` is a folder written by `sssfit export-samples` (the default quadrature, with the mirror). The
//! example builds the same `ImageIntegral` again (the sample set is deterministic), checks that its sample
//! count and its image with the Jacobian equal the export's `rust.npy` bit for bit, then times
//! `ImageIntegral::image` (f64) and `ImageIntegral::image_and_jacobian` (one 2-gradient dual pass) on the
//! rayon pool (all cores unless RAYON_NUM_THREADS is set), with the default kernel (lanes on the best
//! instruction set of the CPU) and with the scalar kernel (one sample at a time, the reference); and
//! the bare BSSRDF `S = T12 S_d T21` over the first `--queries` samples of the export as queries (x_i,
//! n_i of the sample; x_o, n_o, w_o of its pixel; w_i the light), in f64 and with its two derivatives,
//! with the array batch functions (`sd_and_s_many`, `bssrdf_wrt_sigma_many`: lanes, each query with its
//! material) and the column batch (`s_columns`, `s_wrt_sigma_columns`: one material, queries as
//! columns, `w_i` the light's direction for all, as the JAX and Dr.Jit kernels take it; and once with
//! `w_i` as three more columns) on the pool and on one thread, and one query at a time with the scalar
//! kernel. It prints one JSON object on stdout;
//! `--write-bssrdf` writes the lane values as `.npy` (Q x 4: the f64 S, then the S of the dual
//! evaluation and its two derivatives) for the Python side to check that it computes the same numbers.
//! `--only` runs just one evaluation `--runs` times, without the checks (for a profiler; `bare` and
//! `bare-f64` are the column batch with and without the gradient, `bare-wi` the first with `w_i` as
//! columns);
//! `--kernel scalar|baseline|avx2|avx512` chooses the kernel of the forward model.

use rayon::prelude::*;
use sssfit::derivatives::seed_sigma;
use sssfit::export::npy_f64;
use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind, Kernel};
use sssfit::material::Material;
use sssfit::models::{
    BssrdfModel, ClassicDipole, DirectionalDipole, OwnedQueryColumns, Query, bssrdf_wrt_sigma_many,
    s_columns_into, s_wrt_sigma_columns, s_wrt_sigma_columns_into, sd_and_s_many,
};
use sssfit::scalar::{Grad2, grad2_parts};
use sssfit::scene::Scene;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A 2-D little-endian f64 `.npy` file (format 1.0 or 2.0, C order), as (rows, columns, data).
fn read_npy(path: &Path) -> (usize, usize, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..6],
        b"\x93NUMPY",
        "{}: not a .npy file",
        path.display()
    );
    let (len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            12,
        )
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    assert!(
        header.contains("'<f8'") && header.contains("'fortran_order': False"),
        "{}: expected little-endian f64 in C order: {header}",
        path.display()
    );
    let shape = header.split("'shape': (").nth(1).unwrap();
    let dims: Vec<usize> = shape[..shape.find(')').unwrap()]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    assert_eq!(dims.len(), 2, "{}: expected a 2-D array", path.display());
    let data: Vec<f64> = bytes[start + len..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(
        data.len(),
        dims[0] * dims[1],
        "{}: truncated",
        path.display()
    );
    (dims[0], dims[1], data)
}

/// Median wall time (seconds) of `runs` calls after one warm-up call, and all the times.
fn time<R>(runs: usize, mut f: impl FnMut() -> R) -> (f64, Vec<f64>) {
    std::hint::black_box(f());
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64()
        })
        .collect();
    let all = times.clone();
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], all)
}

struct Args {
    export: PathBuf,
    runs: usize,
    queries: usize,
    write_bssrdf: Option<PathBuf>,
    only: Option<String>,
    kernel: Kernel,
}

fn parse_args() -> Args {
    let mut args = Args {
        export: PathBuf::new(),
        runs: 7,
        queries: 1_000_000,
        write_bssrdf: None,
        only: None,
        kernel: Kernel::best(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--export" => args.export = value().into(),
            "--runs" => args.runs = value().parse().expect("--runs N"),
            "--queries" => args.queries = value().parse().expect("--queries N"),
            "--write-bssrdf" => args.write_bssrdf = Some(value().into()),
            "--only" => args.only = Some(value()),
            "--kernel" => args.kernel = value().parse().unwrap_or_else(|e| panic!("{e}")),
            other => panic!("unknown argument {other}"),
        }
    }
    assert!(
        !args.export.as_os_str().is_empty(),
        "usage: xc_speed --export DIR [--runs N] [--queries N] [--write-bssrdf FILE] [--only image|jacobian|bare|bare-f64]"
    );
    args
}

fn main() {
    let args = parse_args();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(args.export.join("meta.json")).unwrap())
            .unwrap();
    let num = |k: &str| meta[k].as_f64().unwrap_or_else(|| panic!("meta.json: {k}"));
    match meta["model"].as_str().unwrap() {
        "directional" => run(&DirectionalDipole, &args, &meta, &num),
        "dipole" => run(&ClassicDipole, &args, &meta, &num),
        other => panic!("unknown model {other}"),
    }
}

fn run<M: BssrdfModel>(
    model: &M,
    args: &Args,
    meta: &serde_json::Value,
    num: &dyn Fn(&str) -> f64,
) {
    let scene = Scene::paper_default(num("sphere_radius")).unwrap();
    let material = Material::new(num("sigma_a"), num("sigma_s"), num("g"), num("eta")).unwrap();
    let kind: IntegratorKind = meta["integrator"].as_str().unwrap().parse().unwrap();
    let config = IntegratorConfig {
        kernel: args.kernel,
        ..IntegratorConfig::of(kind, num("samples_per_pixel") as usize)
    };
    let forward = ImageIntegral::new(&scene, config, &material).unwrap();
    if let Some(only) = &args.only {
        // For profilers: only the one evaluation, `runs` times, no checks.
        let (n_px, _, pixels) = read_npy(&args.export.join("pixels.npy"));
        let (n_s, _, samples) = read_npy(&args.export.join("samples.npy"));
        let w_l = scene.directional_light().unwrap().0;
        let queries = bare_queries(&pixels[..12 * n_px], &samples, w_l, args.queries.min(n_s));
        let owned = OwnedQueryColumns::from_queries(&queries);
        // `bare-wi`: w_i as three columns; `bare`, `bare-f64`: one w_i for all (the light's).
        let columns = match only.as_str() {
            "bare-wi" => owned.view(),
            _ => owned.view().lit_from(w_l),
        };
        let mut col_dual = s_wrt_sigma_columns(model, &material, &columns, args.kernel).unwrap();
        let mut col_f64 = col_dual.s.clone();
        let t = Instant::now();
        for _ in 0..args.runs {
            match only.as_str() {
                "image" => drop(std::hint::black_box(forward.image(model, &material))),
                "jacobian" => drop(std::hint::black_box(
                    forward.image_and_jacobian(model, &material),
                )),
                "bare" | "bare-wi" => {
                    s_wrt_sigma_columns_into(
                        model,
                        &material,
                        &columns,
                        args.kernel,
                        &mut col_dual,
                    )
                    .unwrap();
                    std::hint::black_box(&col_dual);
                }
                "bare-f64" => {
                    s_columns_into(model, &material, &columns, args.kernel, &mut col_f64).unwrap();
                    std::hint::black_box(&col_f64);
                }
                other => {
                    panic!("--only {other}: expected image, jacobian, bare, bare-wi or bare-f64")
                }
            }
        }
        println!(
            "{only}: {:.6} s per run",
            t.elapsed().as_secs_f64() / args.runs as f64
        );
        return;
    }

    // 1. The same work as the export, bit for bit.
    let (n_px, _, pixels) = read_npy(&args.export.join("pixels.npy"));
    let (n_s, _, samples) = read_npy(&args.export.join("samples.npy"));
    let (_, _, exported) = read_npy(&args.export.join("rust.npy"));
    assert_eq!(forward.computed_pixels(), n_px, "computed pixels differ");
    assert_eq!(forward.sample_count(), n_s, "sample counts differ");
    let (image, jacobian) = forward.image_and_jacobian(model, &material);
    let f64_image = forward.image(model, &material);
    let (mut max_diff, mut f64_vs_dual) = (0.0f64, 0.0f64);
    for p in 0..n_px {
        let index = pixels[12 * p] as usize;
        let ours = [
            image.values[index],
            jacobian[0].values[index],
            jacobian[1].values[index],
        ];
        for (j, v) in ours.iter().enumerate() {
            max_diff = max_diff.max((v - exported[3 * p + j]).abs());
        }
        let rel = (f64_image.values[index] - ours[0]).abs() / ours[0].abs().max(f64::MIN_POSITIVE);
        f64_vs_dual = f64_vs_dual.max(rel);
    }
    // The export was made with the default kernel; another kernel agrees to rounding.
    if args.kernel == Kernel::best() {
        assert_eq!(
            max_diff, 0.0,
            "the rebuilt forward model differs from rust.npy"
        );
    }

    // 2. The image integral: the default (lane) kernel, and the scalar kernel for comparison.
    let threads = rayon::current_num_threads();
    let (t_image, image_runs) = time(args.runs, || forward.image(model, &material));
    let (t_jac, jac_runs) = time(args.runs, || forward.image_and_jacobian(model, &material));
    let scalar = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            kernel: Kernel::Scalar,
            ..config
        },
        &material,
    )
    .unwrap();
    let (t_image_scalar, _) = time(args.runs, || scalar.image(model, &material));
    let (t_jac_scalar, _) = time(args.runs, || scalar.image_and_jacobian(model, &material));

    // 3. The bare BSSRDF over the first `queries` samples as queries.
    let w_l = scene.directional_light().unwrap().0;
    let n_q = args.queries.min(n_s);
    let queries = bare_queries(&pixels, &samples, w_l, n_q);
    let cases: Vec<(Material, Query)> = queries.iter().map(|q| (material, *q)).collect();
    let kernel = forward.config().kernel;
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    //    The lane kernel (the batch functions, which spread over the pool).
    let mut out_f64 = Vec::new();
    let mut out_dual = Vec::new();
    let (t_q64, _) = time(args.runs, || out_f64 = sd_and_s_many(model, &cases, kernel));
    let (t_qd, _) = time(args.runs, || {
        out_dual = bssrdf_wrt_sigma_many(model, &cases, kernel)
    });
    let (t_q64_1, _) = time(args.runs, || {
        one_thread.install(|| sd_and_s_many(model, &cases, kernel))
    });
    let (t_qd_1, _) = time(args.runs, || {
        one_thread.install(|| bssrdf_wrt_sigma_many(model, &cases, kernel))
    });
    //    The column batch (one material, the queries as columns; lanes), with w_i one direction for
    //    every query (the light's), as the Dr.Jit and JAX kernels take it.
    let owned = OwnedQueryColumns::from_queries(&queries);
    let columns = owned.view().lit_from(w_l);
    //    Into columns allocated once (as Dr.Jit and JAX reuse their cached allocations).
    let mut col_dual = s_wrt_sigma_columns(model, &material, &columns, kernel).unwrap();
    let mut col_f64 = col_dual.s.clone();
    let (t_c64, _) = time(args.runs, || {
        s_columns_into(model, &material, &columns, kernel, &mut col_f64).unwrap()
    });
    let (t_cd, _) = time(args.runs, || {
        s_wrt_sigma_columns_into(model, &material, &columns, kernel, &mut col_dual).unwrap()
    });
    let (t_c64_1, _) = time(args.runs, || {
        one_thread
            .install(|| s_columns_into(model, &material, &columns, kernel, &mut col_f64).unwrap())
    });
    let (t_cd_1, _) = time(args.runs, || {
        one_thread.install(|| {
            s_wrt_sigma_columns_into(model, &material, &columns, kernel, &mut col_dual).unwrap()
        })
    });
    //    And into fresh columns at every call, and with w_i as three more columns, for comparison
    //    (the same values, bit for bit).
    let (t_cd_fresh, _) = time(args.runs, || {
        s_wrt_sigma_columns(model, &material, &columns, kernel).unwrap()
    });
    let per_query = owned.view();
    let mut col_dual_wi = s_wrt_sigma_columns(model, &material, &per_query, kernel).unwrap();
    let (t_cd_wi, _) = time(args.runs, || {
        s_wrt_sigma_columns_into(model, &material, &per_query, kernel, &mut col_dual_wi).unwrap()
    });
    assert_eq!(
        col_dual_wi, col_dual,
        "the column batch with w_i as columns differs from the one with the light's w_i"
    );
    // The column batch against the array batch (the same lane arithmetic: identical values).
    let columns_vs_array = out_dual
        .iter()
        .zip(&out_f64)
        .enumerate()
        .map(|(k, ((_, d), v))| {
            (d.value - col_dual.s[k])
                .abs()
                .max((d.gradient[0] - col_dual.ds_dsigma_a[k]).abs())
                .max((d.gradient[1] - col_dual.ds_dsigma_s[k]).abs())
                .max((v[1] - col_f64[k]).abs())
        })
        .fold(0.0f64, f64::max);
    //    The scalar kernel: `S` one query at a time, over f64 and Grad2.
    let c = material.coefficients();
    let cd = seed_sigma(&material).coefficients();
    const CHUNK: usize = 4096;
    let mut s_f64 = vec![0.0f64; n_q];
    let mut s_dual = vec![Grad2::from_re(0.0); n_q];
    let (t_q64_scalar, _) = time(args.runs, || {
        s_f64
            .par_chunks_mut(CHUNK)
            .zip(queries.par_chunks(CHUNK))
            .for_each(|(o, q)| o.iter_mut().zip(q).for_each(|(o, q)| *o = model.s(&c, q)));
    });
    let (t_qd_scalar, _) = time(args.runs, || {
        s_dual
            .par_chunks_mut(CHUNK)
            .zip(queries.par_chunks(CHUNK))
            .for_each(|(o, q)| o.iter_mut().zip(q).for_each(|(o, q)| *o = model.s(&cd, q)));
    });
    if let Some(path) = &args.write_bssrdf {
        let mut data = Vec::with_capacity(4 * n_q);
        for (v, (_, s)) in out_f64.iter().zip(&out_dual) {
            data.extend_from_slice(&[v[1], s.value, s.gradient[0], s.gradient[1]]);
        }
        std::fs::write(path, npy_f64(n_q, 4, &data)).unwrap();
    }
    // The lane kernel against the scalar one, on the bare BSSRDF (relative to the largest value).
    let largest = s_f64.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
    let lanes_vs_scalar = out_dual
        .iter()
        .zip(&s_dual)
        .map(|((_, l), s)| {
            let g = grad2_parts(s);
            (l.value - s.re)
                .abs()
                .max((l.gradient[0] - g[0]).abs() * material.sigma_a)
                .max((l.gradient[1] - g[1]).abs() * material.sigma_s)
                / largest
        })
        .fold(0.0f64, f64::max);
    let result = serde_json::json!({
        "model": model.name(),
        "radius": num("sphere_radius"),
        "threads": threads,
        "computed_pixels": n_px,
        "samples": n_s,
        "identical_to_export": max_diff == 0.0,
        "f64_image_vs_dual_value_max_rel": f64_vs_dual,
        "kernel": kernel.name(),
        "image_s": t_image,
        "image_runs": image_runs,
        "image_and_jacobian_s": t_jac,
        "image_and_jacobian_runs": jac_runs,
        "image_scalar_s": t_image_scalar,
        "image_and_jacobian_scalar_s": t_jac_scalar,
        "bssrdf_queries": n_q,
        "bssrdf_f64_s": t_q64,
        "bssrdf_grad2_s": t_qd,
        "bssrdf_f64_1thread_s": t_q64_1,
        "bssrdf_grad2_1thread_s": t_qd_1,
        "bssrdf_f64_scalar_s": t_q64_scalar,
        "bssrdf_grad2_scalar_s": t_qd_scalar,
        "bssrdf_lanes_vs_scalar_max_rel": lanes_vs_scalar,
        "bssrdf_columns_f64_s": t_c64,
        "bssrdf_columns_grad2_s": t_cd,
        "bssrdf_columns_f64_1thread_s": t_c64_1,
        "bssrdf_columns_grad2_1thread_s": t_cd_1,
        "bssrdf_columns_grad2_fresh_s": t_cd_fresh,
        "bssrdf_columns_grad2_wi_columns_s": t_cd_wi,
        "bssrdf_columns_vs_array_max_abs": columns_vs_array,
    });
    println!("{result}");
}

/// The bare-BSSRDF queries of the export: the first `n_q` samples (x_i, n_i) with their pixel's x_o,
/// n_o, w_o, and the light's direction as w_i.
fn bare_queries(pixels: &[f64], samples: &[f64], w_l: glam::DVec3, n_q: usize) -> Vec<Query> {
    let n_px = pixels.len() / 12;
    let first: Vec<usize> = (0..n_px).map(|p| pixels[12 * p + 11] as usize).collect();
    let mut out = Vec::with_capacity(n_q);
    let mut p = 0;
    for k in 0..n_q {
        while p + 1 < n_px && first[p + 1] <= k {
            p += 1;
        }
        let v3 = |a: &[f64], i: usize| glam::DVec3::new(a[i], a[i + 1], a[i + 2]);
        out.push(Query {
            xi: v3(samples, 7 * k),
            ni: v3(samples, 7 * k + 3),
            wi: w_l,
            xo: v3(pixels, 12 * p + 1),
            no: v3(pixels, 12 * p + 4),
            wo: v3(pixels, 12 * p + 7),
        });
    }
    out
}
