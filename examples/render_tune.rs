//! Compare the renderer's variance-reduction settings on the paper's default scene (64 x 64 pixels), over
//! three seeds: time, the median relative standard error, the 90th percentile of the relative standard
//! error over the pixels brighter than 1% of the image's scale (its 99th-percentile value: the maximum
//! itself can be a firefly), the worst standard error over the scale, the largest single sample's share
//! of its pixel, the efficiency `1 / (median^2 time)` and the image sums. Every setting but `kN` and `ss`
//! renders the same expected image (`tests/render_image.rs`); this measures which one gets there faster.
//!
//! `cargo run --release --example render_tune -- R SIGMA_A SPP MODES`, with `MODES` a comma-separated list
//! of: `on` (the defaults), `s` (no local chord probabilities), `i` (no weight window), `f` (no forced
//! collisions), `c` (every beam connection made), `b` (the beam points on, docs/renderer.md), combinable
//! (`sf`); `tX` (connection threshold X); `kN`
//! (keep only the chords `0..=N`, a truncation study) and `ss` (single scattering only).
//! Example: `cargo run --release --example render_tune -- 10 0.01 1024 on,t0.5,c`.

use sssfit::material::Material;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 5 {
        eprintln!("usage: render_tune R SIGMA_A SPP MODES (see the source)");
        std::process::exit(2);
    }
    let radius: f64 = a[1].parse().expect("R");
    let sigma_a: f64 = a[2].parse().expect("SIGMA_A");
    let spp: u64 = a[3].parse().expect("SPP");
    let toml = format!("[sphere]\nradius = {radius}\n[camera]\nwidth = 64\nheight = 64\n");
    let scene = Scene::from_toml(&toml).unwrap();
    let material = Material::new(sigma_a, 0.3, 0.0, scene.eta).unwrap();
    for mode in a[4].split(',') {
        let single = mode.contains("ss");
        let flags = mode.replace("ss", "");
        let mut r = Renderer::new(&scene, &material).unwrap();
        let t = r.tracer_mut();
        if let Some(x) = flags.strip_prefix('t') {
            t.connect_threshold = x.parse().expect("tX: a number");
        } else {
            if flags.contains('s') {
                t.shares = None;
            }
            if flags.contains('i') {
                t.importance = None;
            }
            if flags.contains('f') {
                t.force_below = 0.0;
            }
            if flags.contains('c') {
                t.connect_threshold = 0.0;
            }
            if flags.contains('b') {
                t.beam_points = true;
            }

            if let Some(k) = flags
                .find('k')
                .and_then(|i| flags[i + 1..i + 2].parse::<usize>().ok())
            {
                // Keep only chords 0..=k (a truncation study; the image changes).
                let sphere = *scene.sphere("the truncation study").unwrap();
                let (c, rr) = (sphere.center, sphere.radius);
                let (l, e0) = scene.directional_light().unwrap();
                let sigma_t = sigma_a + 0.3;
                let trunc = sssfit::render::beam::Truncation {
                    k,
                    dropped: sssfit::render::beam::dropped_fraction(scene.eta, sigma_t * rr, k),
                };
                t.source = sssfit::render::tracer::Source::Beam(Box::new(
                    sssfit::render::beam::Beam::with_truncation(
                        c, rr, l, e0, scene.eta, sigma_t, trunc,
                    ),
                ));
                t.shares = None;
            }
        }
        let (mut time, mut medians, mut worst, mut shares) = (0.0, vec![], vec![], vec![]);
        let mut p90s = vec![];
        let mut sums = vec![];
        for seed in 1..=3 {
            let settings = RenderSettings {
                spp,
                batches: 16,
                seed,
                max_order: single.then_some(1),
                ..RenderSettings::default()
            };
            let out = r.render(&settings, true).unwrap();
            time += out.elapsed.as_secs_f64();
            let img = &out.radiance;
            let sphere: Vec<usize> = (0..img.values.len()).filter(|&p| img.mask[p]).collect();
            let mut values: Vec<f64> = sphere.iter().map(|&p| img.values[p]).collect();
            values.sort_by(f64::total_cmp);
            let scale = values[(values.len() - 1) * 99 / 100];
            let mut rel: Vec<f64> = sphere
                .iter()
                .filter(|&&p| img.values[p] > 0.0)
                .map(|&p| out.stderr[p] / img.values[p])
                .collect();
            rel.sort_by(f64::total_cmp);
            medians.push(rel[rel.len() / 2]);
            let mut bright: Vec<f64> = sphere
                .iter()
                .filter(|&&p| img.values[p] > 0.01 * scale)
                .map(|&p| out.stderr[p] / img.values[p])
                .collect();
            bright.sort_by(f64::total_cmp);
            p90s.push(bright[bright.len() * 9 / 10]);
            sums.push(img.masked().sum::<f64>());
            worst.push(
                sphere
                    .iter()
                    .map(|&p| out.stderr[p] / scale)
                    .fold(0.0, f64::max),
            );
            shares.push(
                (0..img.values.len())
                    .filter(|&p| img.mask[p])
                    .map(|p| out.max_share[p])
                    .fold(0.0, f64::max),
            );
        }
        let f = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let median = medians.iter().sum::<f64>() / medians.len() as f64;
        println!(
            "{mode}: {time:.1} s; median relative se {}, p90 (pixels > 1% scale) {}, worst se / p99 value {}; \
             largest sample share {}; efficiency {:.3e}; image sums {}",
            f(&medians),
            f(&p90s),
            f(&worst),
            f(&shares),
            3.0 / (median * median * time),
            f(&sums)
        );
    }
}
