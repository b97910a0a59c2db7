//! Levenberg-Marquardt from far starts against Nelder-Mead (issue 32): self-fits of the paper's scene
//! with a 7.3 mm sphere at the truth (sigma_a, sigma_s) = (0.023, 0.71) mm^-1, both dipoles, the default
//! integrator (the error control), from (0.2, 2.0), from the four corners of the paper's range
//! (`fit::CORNERS`) and from the four corners of the range widened by a factor of 3 on each side.
//!
//! ```sh
//! cargo run --release --example lm_starts              # 128 x 128, with Nelder-Mead
//! cargo run --release --example lm_starts -- 48 --no-nm  # a 48 x 48 image, lm only
//! ```
//!
//! The table (start x model): lm's iterations (all phases), phases, evaluations (residuals, each with
//! its Jacobian from one dual pass), Nelder-Mead's evaluations (cost values), their ratio, the worse
//! relative error of the two coefficients, and each fit's wall time. Written to
//! `target/bench/lm_starts/table.md` as well.

use sssfit::fit::{CORNERS, ChannelFit, FitOptions, Method, Observation, fit};
use sssfit::forward::{BssrdfImage, IntegratorConfig};
use sssfit::image::ExrImage;
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::models::BssrdfKind;
use sssfit::scene::Scene;
use std::fmt::Write as _;

/// The truth of the self-fits (mm^-1).
const TRUTH: [f64; 2] = [0.023, 0.71];

/// The radius of the sphere (mm).
const RADIUS: f64 = 7.3;

/// The model's own prediction at the truth, stored in f32 (as in an EXR file).
fn observation(scene: &Scene, model: BssrdfKind) -> Observation {
    let m = Material::new(TRUTH[0], TRUTH[1], scene.g, scene.eta).unwrap();
    let fm = BssrdfImage::new(scene, model, IntegratorConfig::default(), &m).unwrap();
    let v: Vec<f32> = fm.evaluate(&m).iter().map(|&x| x as f32).collect();
    let exr = ExrImage::grey(scene.camera.width, scene.camera.height, v, None);
    Observation::from_exr(&exr, "prediction", scene, false).unwrap()
}

/// The starts: (0.2, 2.0), the paper's corners, and the corners 3 times beyond them.
fn starts() -> Vec<(String, [f64; 2])> {
    let mut out = vec![("(0.2, 2.0)".to_string(), [0.2, 2.0])];
    for c in CORNERS {
        out.push((format!("corner ({}, {})", c[0], c[1]), c));
    }
    for c in CORNERS {
        // Beyond each corner by a factor of 3 in both coefficients, away from the range.
        let f = |x: f64, low: bool| if low { x / 3.0 } else { x * 3.0 };
        let b = [f(c[0], c[0] < 0.01), f(c[1], c[1] < 0.5)];
        out.push((format!("3x beyond ({:.4}, {:.4})", b[0], b[1]), b));
    }
    out
}

fn run(
    scene: &Scene,
    model: BssrdfKind,
    obs: &Observation,
    method: Method,
    init: [f64; 2],
) -> ChannelFit {
    let options = FitOptions {
        method,
        init,
        ..FitOptions::default()
    };
    let (report, _) = fit(scene, model, obs, &options).unwrap();
    report.channels[0].clone()
}

fn error(c: &ChannelFit) -> f64 {
    ((c.sigma_a - TRUTH[0]) / TRUTH[0])
        .abs()
        .max(((c.sigma_s - TRUTH[1]) / TRUTH[1]).abs())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let size: usize = args.iter().find_map(|a| a.parse().ok()).unwrap_or(128);
    let nelder_mead = !args.iter().any(|a| a == "--no-nm");
    // `--only WORD`: the starts whose name contains it; `--model NAME`: one model.
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let only = value("--only").unwrap_or_default();
    let one_model = value("--model");
    let mut scene = Scene::paper_default(RADIUS).unwrap();
    scene.camera.width = size;
    scene.camera.height = size;
    let mut table = String::new();
    writeln!(
        table,
        "| start | model | lm iterations | phases | lm evaluations | NM evaluations | NM / lm | lm error | NM error | lm wall (s) | NM wall (s) |"
    )
    .unwrap();
    writeln!(table, "|---|---|---|---|---|---|---|---|---|---|---|").unwrap();
    for model in BssrdfKind::ALL {
        if one_model.as_deref().is_some_and(|m| m != model.name()) {
            continue;
        }
        let obs = observation(&scene, model);
        for (name, init) in starts().into_iter().filter(|(n, _)| n.contains(&only)) {
            let lm = run(&scene, model, &obs, Method::Lm, init);
            let nm = nelder_mead.then(|| run(&scene, model, &obs, Method::NelderMead, init));
            let (nm_evals, ratio, nm_err, nm_wall) = match &nm {
                Some(n) => (
                    n.residual_evaluations.to_string(),
                    format!(
                        "{:.1}",
                        n.residual_evaluations as f64 / lm.residual_evaluations as f64
                    ),
                    format!("{:.1e}", error(n)),
                    format!("{:.2}", n.wall_seconds),
                ),
                None => ("-".into(), "-".into(), "-".into(), "-".into()),
            };
            let row = format!(
                "| {name} | {model} | {} | {} | {} | {nm_evals} | {ratio} | {:.1e} | {nm_err} | {:.2} | {nm_wall} |",
                lm.iterations,
                lm.phases,
                lm.residual_evaluations,
                error(&lm),
                lm.wall_seconds
            );
            println!("{row}  [{}]", lm.termination);
            writeln!(table, "{row}").unwrap();
        }
    }
    println!("\n{table}");
    std::fs::create_dir_all("target/bench/lm_starts").unwrap();
    std::fs::write("target/bench/lm_starts/table.md", table).unwrap();
}
