//! Two absorptions from one set of paths (`RenderSettings::reweight_sigma_a`) against two renders:
//! the cost and the standard errors of `reproduce`'s two ground truths at each radius (sigma_a 0.001
//! and 0.01, sigma_s 0.3; docs/benchmarks.md, "Two absorptions from one set of paths").
//!
//! For each of the paper's radii, on the paper's scene at `size x size` pixels and `spp` samples (16
//! batches): the render at sigma_a 0.001 alone, the same render with the image at 0.01 reweighted from
//! its paths, and the direct render at 0.01 (other streams). `se ratio` is the reweighted image's
//! per-pixel standard error over the direct one's (10th percentile, median and 90th percentile over
//! the pixels both hold light: with 16 batches each standard error is itself uncertain by about 18%,
//! so two equal ones differ by a factor of 1.4 at the 90th percentile) and the root of the ratio of
//! their summed variances (`rms se ratio`), and `saved` the share of the two renders' time that one
//! render with the reweighting saves. `rms z` compares the two 0.01 images.
//!
//!     cargo run --release --example reweight_absorption [-- size spp]
//!
//! Defaults: 32 x 32 pixels, 256 samples per pixel.

use sssfit::image::quantile;
use sssfit::material::Material;
use sssfit::render::{RenderSettings, Rendered, Renderer};
use sssfit::scene::Scene;
use std::time::Instant;

/// A render and its wall time (s).
fn timed(r: &Renderer, s: &RenderSettings) -> (Rendered, f64) {
    let start = Instant::now();
    let out = r.render(s, true).expect("a valid render");
    (out, start.elapsed().as_secs_f64())
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("size and spp are whole numbers"))
        .collect();
    let size = args.first().copied().unwrap_or(32);
    let spp = args.get(1).copied().unwrap_or(256) as u64;
    let (low, high, sigma_s) = (0.001, 0.01, 0.3);
    println!("{size} x {size} pixels, {spp} spp, 16 batches; sigma_a {low} with {high} reweighted");
    println!(
        "| R (mm) | {low} alone (s) | {low} + {high} reweighted (s) | {high} direct (s) | se ratio p10 | median | p90 | rms se ratio | saved | rms z |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for radius in [1.0, 5.0, 10.0, 100.0] {
        let mut scene = Scene::paper_default(radius).expect("the paper's scene");
        (scene.camera.width, scene.camera.height) = (size, size);
        let material = |a: f64| Material::new(a, sigma_s, scene.g, scene.eta).expect("a material");
        let r_low = Renderer::new(&scene, &material(low)).expect("a renderer");
        let r_high = Renderer::new(&scene, &material(high)).expect("a renderer");
        let plain = RenderSettings {
            spp,
            batches: 16,
            seed: 1,
            ..RenderSettings::default()
        };
        let both = RenderSettings {
            reweight_sigma_a: Some(high),
            ..plain
        };
        let (_, t_low) = timed(&r_low, &plain);
        let (two, t_both) = timed(&r_low, &both);
        let (direct, t_high) = timed(&r_high, &RenderSettings { seed: 2, ..plain });
        let (image, se) = two.reweighted.expect("asked for");
        let lit: Vec<usize> = (0..se.len())
            .filter(|&p| se[p] > 0.0 && direct.stderr[p] > 0.0)
            .collect();
        let ratio: Vec<f64> = lit.iter().map(|&p| se[p] / direct.stderr[p]).collect();
        let [p10, median, p90] = [0.1, 0.5, 0.9].map(|q| quantile(ratio.clone(), q));
        let variance = |se: &[f64]| lit.iter().map(|&p| se[p] * se[p]).sum::<f64>();
        let mean_ratio = (variance(&se) / variance(&direct.stderr)).sqrt();
        let saved = 1.0 - t_both / (t_low + t_high);
        let z2: f64 = lit
            .iter()
            .map(|&p| {
                let d = image.values[p] - direct.radiance.values[p];
                d * d / (se[p] * se[p] + direct.stderr[p] * direct.stderr[p])
            })
            .sum();
        let rms_z = (z2 / lit.len() as f64).sqrt();
        println!(
            "| {radius} | {t_low:.2} | {t_both:.2} | {t_high:.2} | {p10:.3} | {median:.3} | {p90:.3} | {mean_ratio:.3} | {:.0}% | {rms_z:.3} |",
            100.0 * saved
        );
    }
}
