//! Error-controlled fits against fixed rules (issue 32): wall time and final accuracy of lm self-fits on
//! the paper's default scene (128 x 128) at R = 1, 5, 10 and 100 mm, both dipoles, from the default
//! start, of an observation predicted at tolerance 1e-5 (stored in f32, as in an EXR file) at sigma_a =
//! 0.01, sigma_s = 0.3 mm^-1, so that each rule's own error shows in its estimate.
//!
//! `cargo run --release --example fit_cost -- [--repeat N] [--unweighted] [--radius R] [--model M]`
//! prints the table of docs/benchmarks.md ("Error-controlled fits at the same final accuracy");
//! `--unweighted` fits the plain squared error (no noise model); `--radius` and `--model` (directional,
//! dipole) keep only the cases of that radius or model. The rules (fixed 256, 512, 1024 and 2048 points,
//! the error control at tolerances 1e-2, 3e-3 and its default 1e-3) alternate, fit by fit, `N` times each
//! (default 3, after one untimed fit); the table gives the medians of the wall times. Its last column
//! compares each error control with the cheapest fixed rule whose estimate is at least as accurate (the
//! larger of the two relative errors against the truth). A second table gives issue 32's bar the other
//! way round: the cheapest error control at least as accurate as the fixed rule of 256 points, and its
//! wall time over that rule's.

use sssfit::fit::{ChannelFit, FitOptions, Observation, fit};
use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::image::ExrImage;
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;

/// The observation of the forward model at `truth`, at tolerance 1e-5 (stored in f32).
fn observation(scene: &Scene, model: BssrdfKind, truth: [f64; 2]) -> Observation {
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let fm = ImageIntegral::new(scene, IntegratorConfig::with_tolerance(1e-5), &m).unwrap();
    let image = match model {
        BssrdfKind::Directional => fm.image(&DirectionalDipole, &m),
        BssrdfKind::Dipole => fm.image(&ClassicDipole, &m),
    };
    let v: Vec<f32> = image.values.iter().map(|&x| x as f32).collect();
    let exr = ExrImage::grey(128, 128, v, None);
    Observation::from_exr(&exr, "prediction", scene, false).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n % 2 {
        1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// One rule's fits of one case: the median wall time and the last report.
struct Timed {
    wall: f64,
    fit: ChannelFit,
}

impl Timed {
    /// The larger relative error of the two coefficients against `truth`.
    fn error(&self, truth: [f64; 2]) -> f64 {
        let e = self.relative(truth);
        e[0].abs().max(e[1].abs())
    }

    fn relative(&self, truth: [f64; 2]) -> [f64; 2] {
        [
            (self.fit.sigma_a - truth[0]) / truth[0],
            (self.fit.sigma_s - truth[1]) / truth[1],
        ]
    }
}

/// The wall time of `this` against the cheapest of `others` at least as accurate (its name and the
/// ratio), or against the most accurate where none is.
fn against_equal_accuracy(this: &Timed, others: &[(String, Timed)], truth: [f64; 2]) -> String {
    let target = this.error(truth);
    let equal = others
        .iter()
        .filter(|(_, t)| t.error(truth) <= target)
        .min_by(|a, b| a.1.wall.total_cmp(&b.1.wall));
    match equal {
        Some((name, t)) => format!("{:.2} ({name})", this.wall / t.wall),
        None => {
            let (name, t) = others
                .iter()
                .min_by(|a, b| a.1.error(truth).total_cmp(&b.1.error(truth)))
                .unwrap();
            format!("< {:.2} (none; {name} less accurate)", this.wall / t.wall)
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let repeat = args
        .iter()
        .position(|a| a == "--repeat")
        .and_then(|i| args.get(i + 1))
        .map_or(3, |s| s.parse().unwrap());
    let weighted = !args.iter().any(|a| a == "--unweighted");
    let value_of = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    // `--radius R` and `--model NAME` restrict the cases (for profiling one of them).
    let radii: Vec<f64> = value_of("--radius").map_or(vec![1.0, 5.0, 10.0, 100.0], |r| {
        vec![r.parse().expect("--radius takes a number (mm)")]
    });
    let models: Vec<BssrdfKind> = value_of("--model").map_or(BssrdfKind::ALL.to_vec(), |m| {
        vec![m.parse().expect("--model takes directional or dipole")]
    });
    let truth = [0.01, 0.3];
    let quadrature = |n| IntegratorConfig::of(IntegratorKind::Quadrature, n);
    let rules = [
        ("fixed 256".to_string(), quadrature(256)),
        ("fixed 512".to_string(), quadrature(512)),
        ("fixed 1024".to_string(), quadrature(1024)),
        ("fixed 2048".to_string(), quadrature(2048)),
        (
            "tolerance 1e-2".to_string(),
            IntegratorConfig::with_tolerance(1e-2),
        ),
        (
            "tolerance 3e-3".to_string(),
            IntegratorConfig::with_tolerance(3e-3),
        ),
        ("tolerance 1e-3".to_string(), IntegratorConfig::default()),
    ];
    // The first `FIXED` rules are fixed, the others the error control.
    const FIXED: usize = 4;
    println!(
        "| R (mm) | model | rule | wall median (s) | iterations | phases | noise reweightings | rel. error sigma_a | rel. error sigma_s | wall / fixed 256 | error control / fixed rule of equal accuracy |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut summary = Vec::new();
    for &radius in &radii {
        let scene = Scene::paper_default(radius).unwrap();
        for &model in &models {
            let obs = observation(&scene, model, truth);
            let options = |integrator| FitOptions {
                integrator,
                weighted,
                ..FitOptions::default()
            };
            // One untimed fit of each rule: the lane kernels' tables and the allocator warm.
            for (_, config) in &rules {
                fit(&scene, model, &obs, &options(*config)).unwrap();
            }
            let mut walls = vec![Vec::new(); rules.len()];
            let mut last: Vec<Option<ChannelFit>> = vec![None; rules.len()];
            for _ in 0..repeat {
                for (i, (_, config)) in rules.iter().enumerate() {
                    let started = std::time::Instant::now();
                    let (report, _) = fit(&scene, model, &obs, &options(*config)).unwrap();
                    walls[i].push(started.elapsed().as_secs_f64());
                    last[i] = Some(report.channels[0].clone());
                }
            }
            let timed: Vec<(String, Timed)> = rules
                .iter()
                .zip(walls.into_iter().zip(last))
                .map(|((name, _), (w, f))| {
                    let wall = median(w);
                    (
                        name.clone(),
                        Timed {
                            wall,
                            fit: f.unwrap(),
                        },
                    )
                })
                .collect();
            let fixed = timed[0].1.wall;
            for (i, (name, t)) in timed.iter().enumerate() {
                let c = &t.fit;
                let e = t.relative(truth);
                let reweightings = c.noise.first().map_or(0, |n| n.reweightings);
                let equal = match i >= FIXED {
                    true => against_equal_accuracy(t, &timed[..FIXED], truth),
                    false => String::new(),
                };
                println!(
                    "| {radius} | {model} | {name} | {:.3} | {} | {} | {reweightings} | {:.1e} | {:.1e} | {:.2} | {equal} |",
                    t.wall,
                    c.iterations,
                    c.phases,
                    e[0],
                    e[1],
                    t.wall / fixed
                );
            }
            // The bar of issue 32: the cheapest error control at least as accurate as fixed 256, its
            // wall time over fixed 256's.
            let (_, fixed_256) = &timed[0];
            let target = fixed_256.error(truth);
            let cheapest = timed[FIXED..]
                .iter()
                .filter(|(_, t)| t.error(truth) <= target)
                .min_by(|a, b| a.1.wall.total_cmp(&b.1.wall));
            summary.push(match cheapest {
                Some((name, t)) => format!(
                    "| {radius} | {model} | {target:.1e} | {name} | {:.1e} | {:.2} |",
                    t.error(truth),
                    t.wall / fixed_256.wall
                ),
                None => format!("| {radius} | {model} | {target:.1e} | none as accurate | | |"),
            });
        }
    }
    println!();
    println!(
        "| R (mm) | model | fixed 256: larger rel. error | the cheapest error control as accurate | its error | its wall / fixed 256 |"
    );
    println!("|---|---|---|---|---|---|");
    for line in summary {
        println!("{line}");
    }
}
