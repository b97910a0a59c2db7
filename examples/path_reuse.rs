//! How far the path model can be reweighted: a record of the default scene at a reference material,
//! evaluated at materials along sigma_a and along sigma_s, against fresh renders there.
//!
//! ```sh
//! cargo run --release --example path_reuse -- [--radius 10] [--size 64] [--spp 1024]
//! ```
//!
//! For every material it prints the relative effective sample size (its 10% quantile over the pixels,
//! the trust criterion, and its median), and the comparison with an independent render of the same
//! samples: the z statistic of the validation plan (rms and max over the computed pixels, and the z of
//! the image sums) and the ratio of the reweighted model's median per-pixel standard error to the
//! fresh render's. Then the record's size: contributions and bytes per pixel and sample.

use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::path_model::PathModel;
use sssfit::path_model::record::RecordSettings;
use sssfit::progress::Progress;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;
use std::collections::HashSet;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let radius = arg("--radius", 10.0);
    let size = arg("--size", 64.0) as usize;
    let spp = arg("--spp", 1024.0) as u64;
    let mut scene = Scene::paper_default(radius).expect("a valid scene");
    scene.camera.width = size;
    scene.camera.height = size;
    let reference = [0.01, 0.3];
    let material = |s: [f64; 2]| Material::new(s[0], s[1], scene.g, scene.eta).unwrap();
    let settings = RecordSettings {
        spp,
        batches: 16,
        seed: 1,
        max_bytes: 8 << 30,
        time_limit: None,
    };
    let start = std::time::Instant::now();
    let model = PathModel::record(&scene, &material(reference), settings, &Progress::hidden())
        .expect("a record");
    let stats = *model.statistics();
    println!(
        "record: R = {radius} mm, {size} x {size}, {spp} spp at (sigma_a, sigma_s) = {reference:?}: {:.1} s, {} computed pixels",
        start.elapsed().as_secs_f64(),
        model.computed_pixels().len()
    );
    println!(
        "  {} contributions = {:.2} per sample, {:.1} MB = {:.1} bytes per pixel and sample\n",
        stats.contributions,
        stats.contributions as f64 / stats.paths as f64,
        stats.bytes as f64 / 1e6,
        stats.bytes as f64 / stats.paths as f64
    );
    let computed: HashSet<usize> = model.computed_pixels().iter().copied().collect();
    println!(
        "| sigma_a | sigma_s | factor | relative ESS (10% quantile) | median | trusted | rms z | max abs z | z of sums | se ratio |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let factors = [0.25, 0.5, 0.7, 1.4, 2.0, 4.0];
    let along_a = factors
        .iter()
        .map(|f| ([reference[0] * f, reference[1]], format!("sigma_a x {f}")));
    let along_s = [0.7, 0.8, 0.9, 1.15, 1.3, 1.5]
        .into_iter()
        .map(|f| ([reference[0], reference[1] * f], format!("sigma_s x {f}")));
    for (k, (sigma, label)) in along_a.chain(along_s).enumerate() {
        let m = material(sigma);
        let (values, _, variance) = model.predict(&m);
        let rendered = Renderer::new(&scene, &m)
            .unwrap()
            .render(
                &RenderSettings {
                    spp,
                    batches: 16,
                    seed: 100 + k as u64,
                    ..RenderSettings::default()
                },
                true,
            )
            .unwrap();
        let (mut sq, mut max, mut n, mut sums, mut var) = (0.0, 0.0f64, 0, [0.0; 2], 0.0);
        let mut ratios = Vec::new();
        for &p in &computed {
            let v = variance[p] + rendered.stderr[p].powi(2);
            if v == 0.0 {
                continue;
            }
            let z = (values[p] - rendered.radiance.values[p]) / v.sqrt();
            sq += z * z;
            max = max.max(z.abs());
            n += 1;
            sums[0] += values[p];
            sums[1] += rendered.radiance.values[p];
            var += v;
            if rendered.stderr[p] > 0.0 {
                ratios.push(variance[p].sqrt() / rendered.stderr[p]);
            }
        }
        let ess = model.relative_ess(&m);
        // The median of the per-pixel relative ESS needs the per-pixel values.
        let reference_ess: Vec<f64> = model
            .reweighted(&material(reference))
            .iter()
            .map(|r| r.ess)
            .collect();
        let at: Vec<f64> = model
            .reweighted(&m)
            .iter()
            .zip(&reference_ess)
            .filter(|(_, e0)| **e0 > 0.0)
            .map(|(r, e0)| r.ess / e0)
            .collect();
        println!(
            "| {:.4} | {:.3} | {label} | {ess:.3} | {:.3} | {} | {:.2} | {max:.2} | {:+.2} | {:.2} |",
            sigma[0],
            sigma[1],
            median(at),
            if model.trusts(&m) { "yes" } else { "no" },
            (sq / n as f64).sqrt(),
            (sums[0] - sums[1]) / var.sqrt(),
            median(ratios)
        );
    }
}
