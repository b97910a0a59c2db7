//! What the error control costs against the fixed default rule, for the 1.5x goal of issue 15: on the
//! default 128 x 128 scene and the paper's material (sigma_a = 0.01, sigma_s = 0.3 mm^-1, g = 0,
//! eta = 1.33), at R = 1, 10 and 100 mm, for each model, the fixed 256-point rule and the tolerance
//! (default 1e-3; `-- --tolerance T`): the samples; the time of the build (the forward model served
//! for that model, as a fit and `sssfit predict` build it, and for both models, as
//! `ImageIntegral::new` builds it); on a fresh model, the first prediction with both gradient images at
//! the reference material (under error control the build's own evaluation, served again), then the
//! next one at a material 1% away (which also keeps the lane kernels' geometry); a later one there,
//! and one image without gradients; each the best of `--repeat` runs (default 3: the machine may be
//! shared). Then the ratios of tolerance to fixed of `build + first` (what `sssfit predict` does)
//! and of `build + first + next` (the start of a fit's phase).
//!
//! A third row per model is the tolerance with the error control's largest rule capped at 256 points
//! (`max_samples`): most pixels then climb 32, 64, 128 to 256 points and keep the fixed rule's size,
//! so its build is what the climb of the levels costs by itself, whatever the stopping rule (the
//! floor of any rule that stops at 256 points with this sequence of levels).
//!
//! The Gauss-Legendre rules are computed once per process: every build after the first finds them
//! (as every build of a fit after its first does); a fresh process's first build pays them once.
//!
//! `cargo run --release --example error_cost [-- --radii 1,10 --tolerance 1e-3 --repeat 3]`

use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::progress::Progress;
use sssfit::scene::Scene;
use std::time::Instant;

/// The times of one rule (seconds, best of the repeats).
#[derive(Debug, Clone, Copy)]
struct Times {
    build_one: f64,
    build_both: f64,
    first: f64,
    next: f64,
    grad: f64,
    image: f64,
    samples: usize,
    mean_points: f64,
    max_points: usize,
}

fn best<T>(repeat: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut t = f64::INFINITY;
    let mut out = None;
    for _ in 0..repeat {
        let start = Instant::now();
        out = Some(f());
        t = t.min(start.elapsed().as_secs_f64());
    }
    (t, out.unwrap())
}

fn measure<M: BssrdfModel>(
    model: &M,
    kind: BssrdfKind,
    scene: &Scene,
    config: IntegratorConfig,
    m: &Material,
    repeat: usize,
) -> Times {
    let build = |models: &[BssrdfKind]| {
        ImageIntegral::build_for(scene, config, m, Progress::hidden(), models).unwrap()
    };
    let away = Material::new(m.sigma_a * 1.01, m.sigma_s, m.g, m.eta).unwrap();
    let (build_both, _) = best(repeat, || build(&BssrdfKind::ALL));
    let (build_one, fm) = best(repeat, || build(&[kind]));
    // The first predictions of a fresh model: timed on fresh models.
    let (mut first, mut next) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..repeat {
        let fresh = build(&[kind]);
        let start = Instant::now();
        fresh.image_and_jacobian(model, m);
        first = first.min(start.elapsed().as_secs_f64());
        let start = Instant::now();
        fresh.image_and_jacobian(model, &away);
        next = next.min(start.elapsed().as_secs_f64());
    }
    fm.image_and_jacobian(model, &away);
    let (grad, _) = best(repeat, || fm.image_and_jacobian(model, &away));
    let (image, _) = best(repeat, || fm.image(model, &away));
    let (_, mean_points, max_points) = fm.rule_points_summary();
    Times {
        build_one,
        build_both,
        first,
        next,
        grad,
        image,
        samples: fm.sample_count(),
        mean_points,
        max_points,
    }
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str) -> Option<T> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1)?.parse().ok()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let radii: Vec<f64> = arg::<String>(&args, "--radii")
        .map(|s| s.split(',').map(|x| x.parse().unwrap()).collect())
        .unwrap_or(vec![1.0, 10.0, 100.0]);
    let tolerance: f64 = arg(&args, "--tolerance").unwrap_or(1e-3);
    let repeat: usize = arg(&args, "--repeat").unwrap_or(3);
    let m = Material::new(0.01, 0.3, 0.0, 1.33).unwrap();
    println!(
        "| R (mm) | model | rule | points/px mean (max) | samples | build, 1 model (s) | build, both (s) | first image+grad, at the reference (s) | next, 1% away (s) | image+grad (s) | image (s) | build + first, x fixed | build + first + next, x fixed |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &radius in &radii {
        let scene = Scene::paper_default(radius).unwrap();
        for kind in BssrdfKind::ALL {
            let run = |config| match kind {
                BssrdfKind::Directional => {
                    measure(&DirectionalDipole, kind, &scene, config, &m, repeat)
                }
                BssrdfKind::Dipole => measure(&ClassicDipole, kind, &scene, config, &m, repeat),
            };
            let fixed = run(IntegratorConfig::of(IntegratorKind::Quadrature, 256));
            let adaptive = run(IntegratorConfig::with_tolerance(tolerance));
            let capped = run(IntegratorConfig {
                max_samples: 256,
                ..IntegratorConfig::with_tolerance(tolerance)
            });
            let predict = |t: &Times| t.build_one + t.first;
            let start = |t: &Times| t.build_one + t.first + t.next;
            for (name, t) in [
                ("fixed 256".to_string(), fixed),
                (format!("tolerance {tolerance:e}"), adaptive),
                (format!("tolerance {tolerance:e}, at most 256"), capped),
            ] {
                println!(
                    "| {radius} | {} | {name} | {:.0} ({}) | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} |",
                    kind.name(),
                    t.mean_points,
                    t.max_points,
                    t.samples,
                    t.build_one,
                    t.build_both,
                    t.first,
                    t.next,
                    t.grad,
                    t.image,
                    predict(&t) / predict(&fixed),
                    start(&t) / start(&fixed),
                );
            }
        }
    }
}
