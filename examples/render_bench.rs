//! Speed of the reference renderer (issue 4, point 7): the beam connection per chord, and paths per second
//! and the time to reach 1% per-pixel standard error on the paper's default scene at radii 1, 5, 10 and
//! 100 mm.
//!
//! `cargo run --release --example render_bench [-- --spp N] [--radii 1,5] [--sigma-a 0.01,0.001]
//! [--no-connections]`; the figures go to docs/benchmarks.md.
//!
//! The time to a target standard error is extrapolated from a render of `N` samples per pixel (default
//! 256, in 16 batches) with `se ~ 1/sqrt(samples)`: a pixel with relative standard error `r` after `N`
//! samples needs `N (r / 0.01)^2` for 1%. Three criteria are reported: the median sphere pixel at 1%
//! relative; 90% of the pixels brighter than 1% of the image's scale at 1% relative; and 99% of the sphere
//! pixels at an absolute standard error of 1% of the scale. The scale is the 99th percentile of the sphere
//! pixels' values, not the maximum, which can itself be a firefly; the worst pixel's standard error over
//! the scale is printed too (fold caustics make the second moment diverge, so a few pixels converge
//! slowly: `docs/renderer.md`).

use glam::DVec3;
use rand::RngExt;
use sssfit::material::Material;
use sssfit::render::beam::Beam;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;
use std::time::Instant;

/// The CPU time of this process so far (user + system, seconds), from `/proc/self/stat` (Linux; clock
/// ticks of 1/100 s). On a machine shared with other work the wall-clock time overstates the renderer's
/// cost; CPU time divided by the number of threads is what the same render takes on an idle machine.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the parenthesised command name; utime and stime are the 14th and 15th fields.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (ticks(11) + ticks(12)) / 100.0
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Nanoseconds per point and rays per point of chord `k`, over random interior points.
fn connection_table() {
    println!(
        "## Beam connection (single thread): per chord k, over 20000 uniform interior points\n"
    );
    println!("| eta | sigma_t R | K | k | ns per point | rays per point |");
    println!("|---|---|---|---|---|---|");
    let mut rng = sssfit::rng::stream(1, 0);
    let points: Vec<DVec3> = (0..20_000)
        .map(|_| {
            loop {
                let p = DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                if p.length() < 1.0 {
                    break p;
                }
            }
        })
        .collect();
    for &(eta, optical_radius) in &[(1.33, 0.31), (1.33, 3.1), (1.5, 1.1)] {
        let beam = Beam::new(DVec3::ZERO, 1.0, DVec3::Z, 1.0, eta, optical_radius);
        let big_k = beam.truncation().k;
        for k in (0..=big_k).filter(|&k| k <= 3 || k == big_k) {
            let start = Instant::now();
            let mut rays = 0usize;
            for p in &points {
                if let Some(m) = beam.meridional(*p) {
                    beam.for_each_ray(&m, k, |_| rays += 1);
                }
            }
            let ns = start.elapsed().as_secs_f64() * 1e9 / points.len() as f64;
            println!(
                "| {eta} | {optical_radius} | {big_k} | {k} | {ns:.0} | {:.2} |",
                rays as f64 / points.len() as f64
            );
        }
    }
    println!();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let spp: u64 = args
        .iter()
        .position(|a| a == "--spp")
        .map(|i| args[i + 1].parse().expect("--spp N"))
        .unwrap_or(256);
    let list = |name: &str, default: &[f64]| -> Vec<f64> {
        args.iter()
            .position(|a| a == name)
            .map(|i| {
                args[i + 1]
                    .split(',')
                    .map(|v| v.parse().expect("a comma-separated list of numbers"))
                    .collect()
            })
            .unwrap_or_else(|| default.to_vec())
    };
    let radii = list("--radii", &[1.0, 5.0, 10.0, 100.0]);
    let absorptions = list("--sigma-a", &[0.01, 0.001]);
    let threads = rayon::current_num_threads();
    if !args.iter().any(|a| a == "--no-connections") {
        connection_table();
    }
    println!(
        "## Default scene, 128 x 128, eta 1.33, sigma_s = 0.3 mm^-1, centre rays, {spp} spp in 16 batches, {threads} threads\n"
    );
    println!(
        "(times: CPU time / threads, i.e. on an idle machine; the wall time is printed after the table)\n"
    );
    let mut walls = Vec::new();
    println!(
        "| R (mm) | sigma_a | K | paths/s | vertices/path | s per spp | median rel. se | spp: 1% median | time | spp: 1% for 90% of pixels > 1% scale | time | spp: se < 1% scale for 99% | time | worst se / scale |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &sigma_a in &absorptions {
        for &radius in &radii {
            let scene = Scene::paper_default(radius).unwrap();
            let material = Material::new(sigma_a, 0.3, 0.0, 1.33).unwrap();
            let renderer = Renderer::new(&scene, &material).unwrap();
            let settings = RenderSettings {
                spp,
                batches: 16,
                seed: 1,
                ..RenderSettings::default()
            };
            let cpu0 = cpu_seconds();
            let out = renderer.render(&settings, true).unwrap();
            let wall = out.elapsed.as_secs_f64();
            // The time on an idle machine: CPU time over the threads (or the wall time, if smaller).
            let secs = ((cpu_seconds() - cpu0) / threads as f64)
                .min(wall)
                .max(1e-9);
            let img = &out.radiance;
            let mut values: Vec<f64> = (0..img.values.len())
                .filter(|&p| img.mask[p])
                .map(|p| img.values[p])
                .collect();
            values.sort_by(f64::total_cmp);
            let scale = percentile(&values, 0.99);
            let sphere: Vec<usize> = (0..img.values.len()).filter(|&p| img.mask[p]).collect();
            let mut relative: Vec<f64> = sphere
                .iter()
                .filter(|&&p| img.values[p] > 0.0)
                .map(|&p| out.stderr[p] / img.values[p])
                .collect();
            relative.sort_by(f64::total_cmp);
            let mut bright: Vec<f64> = sphere
                .iter()
                .filter(|&&p| img.values[p] > 0.01 * scale)
                .map(|&p| out.stderr[p] / img.values[p])
                .collect();
            bright.sort_by(f64::total_cmp);
            let mut absolute: Vec<f64> = sphere.iter().map(|&p| out.stderr[p] / scale).collect();
            absolute.sort_by(f64::total_cmp);
            let per_spp = secs / spp as f64;
            let needed = |r: f64| spp as f64 * (r / 0.01).powi(2);
            let (median, p90) = (percentile(&relative, 0.5), percentile(&bright, 0.9));
            let cell = |n: f64| format!("{n:.0} | {:.1} min", n * per_spp / 60.0);
            println!(
                "| {radius} | {sigma_a} | {} | {:.3e} | {:.1} | {per_spp:.3} | {:.2}% | {} | {} | {} | {:.3} |",
                renderer.truncation().unwrap().k,
                out.paths as f64 / secs,
                out.vertices as f64 / out.paths as f64,
                100.0 * median,
                cell(needed(median)),
                cell(needed(p90)),
                cell(needed(percentile(&absolute, 0.99))),
                absolute[absolute.len() - 1],
            );
            walls.push(format!(
                "R {radius}, sigma_a {sigma_a}: wall {wall:.1} s, CPU/threads {secs:.1} s"
            ));
        }
    }
    println!();
    for w in walls {
        println!("{w}");
    }
}
