//! What a fit with the path model costs, against one render, and the time it takes to measure both
//! coefficients to 1%.
//!
//! ```sh
//! cargo run --release --example path_fit_bench -- [--radius 10] [--size 64] [--seeds 3]
//! ```
//!
//! The observation is the renderer's image of the paper's scene at `(0.01, 0.3)` with 4096 samples per
//! pixel (seed 1). It is fitted with `--model path` at 256, 512 and 1024 samples per pixel, each with
//! `--seeds` independent record seeds, and with the directional dipole for comparison. The table gives
//! the wall time (and its ratio to one render of the same samples), the records, the relative errors
//! against the truth and the reported relative standard errors. "Time to 1%" is the cheapest setting
//! whose reported standard errors are below 1% in both coefficients and whose fits all land within 1%.
//! Last, the cost of one evaluation of the reweighted model (the image, its Jacobian and its noise) on a
//! record of 1024 samples per pixel.

use sssfit::fit::{FitOptions, Observation, PathFitOptions, fit};
use sssfit::image::ExrImage;
use sssfit::image_model::ImageModel;
use sssfit::image_model::ModelKind;
use sssfit::material::Material;
use sssfit::models::BssrdfKind;
use sssfit::path_model::PathModel;
use sssfit::path_model::record::RecordSettings;
use sssfit::progress::Progress;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;
use std::time::Instant;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

/// One render of `scene` at `truth` with `spp` samples; its wall time.
fn render(scene: &Scene, truth: [f64; 2], spp: u64, seed: u64) -> (ExrImage, f64) {
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).expect("a valid material");
    let start = Instant::now();
    let out = Renderer::new(scene, &m)
        .expect("a renderable scene")
        .render(
            &RenderSettings {
                spp,
                batches: 16,
                seed,
                ..RenderSettings::default()
            },
            true,
        )
        .expect("a render");
    let seconds = start.elapsed().as_secs_f64();
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let image = ExrImage::grey(
        scene.camera.width,
        scene.camera.height,
        f(&out.radiance.values),
        Some(f(&out.stderr)),
    );
    (image, seconds)
}

fn main() {
    let radius = arg("--radius", 10.0);
    let size = arg("--size", 64.0) as usize;
    let seeds = arg("--seeds", 3.0) as u64;
    let mut scene = Scene::paper_default(radius).expect("a valid scene");
    scene.camera.width = size;
    scene.camera.height = size;
    let truth = [0.01, 0.3];
    let (image, obs_seconds) = render(&scene, truth, 4096, 1);
    let obs = Observation::from_exr(&image, "observation", &scene, false).expect("an observation");
    println!(
        "R = {radius} mm, {size} x {size}, truth (sigma_a, sigma_s) = {truth:?}; observation 4096 spp ({obs_seconds:.1} s)\n"
    );

    let start = Instant::now();
    let (report, _) = fit(
        &scene,
        BssrdfKind::Directional,
        &obs,
        &FitOptions::default(),
    )
    .expect("a directional-dipole fit");
    let c = &report.channels[0];
    println!(
        "directional dipole: {:.2} s, sigma_a {:+.1}%, sigma_s {:+.1}%\n",
        start.elapsed().as_secs_f64(),
        100.0 * (c.sigma_a / truth[0] - 1.0),
        100.0 * (c.sigma_s / truth[1] - 1.0)
    );

    println!(
        "| spp | seed | wall (s) | / one render | records | sigma_a error | sigma_s error | se sigma_a | se sigma_s | model share of se (a, s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut time_to_1 = None;
    for spp in [256u64, 512, 1024] {
        let (_, render_seconds) = render(&scene, truth, spp, 99);
        let mut all_within = true;
        let mut worst_se = 0.0f64;
        let mut total = 0.0;
        for seed in 0..seeds {
            let options = FitOptions {
                path: PathFitOptions {
                    spp,
                    seed: 10 + seed,
                    ..PathFitOptions::default()
                },
                ..FitOptions::default()
            };
            let start = Instant::now();
            let (report, _) = fit(&scene, ModelKind::Path, &obs, &options).expect("a path fit");
            let wall = start.elapsed().as_secs_f64();
            total += wall;
            let c = &report.channels[0];
            let p = c.path.as_ref().expect("path details");
            let err = [c.sigma_a / truth[0] - 1.0, c.sigma_s / truth[1] - 1.0];
            let se = [c.stderr_sigma_a / c.sigma_a, c.stderr_sigma_s / c.sigma_s];
            all_within &= err[0].abs() < 0.01 && err[1].abs() < 0.01;
            worst_se = worst_se.max(se[0]).max(se[1]);
            println!(
                "| {spp} | {seed} | {wall:.1} | {:.2} | {:?} | {:+.2}% | {:+.2}% | {:.2}% | {:.2}% | {:.2}, {:.2} |",
                wall / render_seconds,
                p.records,
                100.0 * err[0],
                100.0 * err[1],
                100.0 * se[0],
                100.0 * se[1],
                p.model_stderr[0] / c.stderr_sigma_a,
                p.model_stderr[1] / c.stderr_sigma_s,
            );
        }
        println!("| {spp} | render | {render_seconds:.1} | 1 | | | | | | |");
        if time_to_1.is_none() && all_within && worst_se < 0.01 {
            time_to_1 = Some((spp, total / seeds as f64));
        }
    }
    evaluation_cost(&scene, truth);
    match time_to_1 {
        Some((spp, t)) => println!("\ntime to 1% in both coefficients: {t:.1} s ({spp} spp)"),
        None => println!("\nno setting reached 1% in both coefficients"),
    }
}

/// The time of one evaluation of the reweighted model with its Jacobian and noise (the best of 5), per
/// recorded contribution.
fn evaluation_cost(scene: &Scene, truth: [f64; 2]) {
    let m = |s: [f64; 2]| Material::new(s[0], s[1], scene.g, scene.eta).expect("a valid material");
    let settings = RecordSettings {
        spp: 1024,
        batches: 16,
        seed: 7,
        max_bytes: 8 << 30,
        time_limit: None,
    };
    let start = Instant::now();
    let model =
        PathModel::record(scene, &m(truth), settings, &Progress::hidden()).expect("a record");
    let record_seconds = start.elapsed().as_secs_f64();
    let at = m([truth[0] * 1.1, truth[1] * 0.95]);
    let best = (0..5)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(model.evaluation(&at));
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    let stats = model.statistics();
    println!(
        "\nrecord of 1024 spp: {record_seconds:.1} s, {} contributions ({:.1} MB); one evaluation with Jacobian and noise: {:.1} ms = {:.2} ns per contribution",
        stats.contributions,
        stats.bytes as f64 / 1e6,
        1e3 * best,
        1e9 * best / stats.contributions as f64
    );
}
