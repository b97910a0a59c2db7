//! What the error control costs against the fixed default rule, for the 1.5x goal of issue 15: on the
//! default 128 x 128 scene and the paper's material (sigma_a = 0.01, sigma_s = 0.3 mm^-1, g = 0,
//! eta = 1.33), at R = 1, 10 and 100 mm, for each model, the fixed 256-point rule and the tolerance
//! (default 1e-3; `-- --tolerance T`): the samples, the time of the build (the forward model served
//! for that model, as a fit builds it, and for both models, as `ForwardModel::new` builds it), of the
//! first prediction with both gradient images (which also keeps the lane kernels' geometry), of a
//! second one and of one image without gradients; each the best of `--repeat` runs (default 3: the
//! machine may be shared). Then the ratio of tolerance to fixed of `build + first prediction`.
//!
//! A third row per model is the tolerance with the error control's largest rule capped at 256 points
//! (`max_samples`): most pixels then climb 32, 64, 128 to 256 points and keep the fixed rule's size,
//! so its build is what the climb of the levels costs by itself, whatever the stopping rule (the
//! floor of any rule that stops at 256 points with this sequence of levels).
//!
//! `cargo run --release --example error_cost [-- --radii 1,10 --tolerance 1e-3 --repeat 3]`

use sssfit::forward::{ForwardModel, IntegratorConfig, IntegratorKind};
use sssfit::material::Material;
use sssfit::models::{BssrdfModel, ClassicDipole, DirectionalDipole, ModelKind};
use sssfit::progress::Progress;
use sssfit::scene::Scene;
use std::time::Instant;

/// The times of one rule (seconds, best of the repeats).
#[derive(Debug, Clone, Copy)]
struct Times {
    build_one: f64,
    build_both: f64,
    first_grad: f64,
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
    kind: ModelKind,
    scene: &Scene,
    config: IntegratorConfig,
    m: &Material,
    repeat: usize,
) -> Times {
    let build = |models: &[ModelKind]| {
        ForwardModel::build_for(scene, config, m, Progress::hidden(), models).unwrap()
    };
    let (build_both, _) = best(repeat, || build(&ModelKind::ALL));
    let (build_one, fm) = best(repeat, || build(&[kind]));
    // The first prediction of a fresh model keeps the lane kernels' geometry: timed on fresh models.
    let mut first_grad = f64::INFINITY;
    for _ in 0..repeat {
        let fresh = build(&[kind]);
        let start = Instant::now();
        fresh.image_and_jacobian(model, m);
        first_grad = first_grad.min(start.elapsed().as_secs_f64());
    }
    let (grad, _) = best(repeat, || fm.image_and_jacobian(model, m));
    let (image, _) = best(repeat, || fm.image(model, m));
    let (_, mean_points, max_points) = fm.rule_points_summary();
    Times {
        build_one,
        build_both,
        first_grad,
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
        "| R (mm) | model | rule | points/px mean (max) | samples | build, 1 model (s) | build, both (s) | first image+grad (s) | image+grad (s) | image (s) | build + first, x fixed |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for &radius in &radii {
        let scene = Scene::paper_default(radius).unwrap();
        for kind in ModelKind::ALL {
            let run = |config| match kind {
                ModelKind::Directional => {
                    measure(&DirectionalDipole, kind, &scene, config, &m, repeat)
                }
                ModelKind::Dipole => measure(&ClassicDipole, kind, &scene, config, &m, repeat),
            };
            let fixed = run(IntegratorConfig::of(IntegratorKind::Quadrature, 256));
            let adaptive = run(IntegratorConfig::with_tolerance(tolerance));
            let capped = run(IntegratorConfig {
                max_samples: 256,
                ..IntegratorConfig::with_tolerance(tolerance)
            });
            let total = |t: &Times| t.build_one + t.first_grad;
            for (name, t) in [
                ("fixed 256".to_string(), fixed),
                (format!("tolerance {tolerance:e}"), adaptive),
                (format!("tolerance {tolerance:e}, at most 256"), capped),
            ] {
                println!(
                    "| {radius} | {} | {name} | {:.0} ({}) | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} |",
                    kind.name(),
                    t.mean_points,
                    t.max_points,
                    t.samples,
                    t.build_one,
                    t.build_both,
                    t.first_grad,
                    t.grad,
                    t.image,
                    total(&t) / total(&fixed)
                );
            }
        }
    }
}
