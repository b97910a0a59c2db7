//! `sssfit coverage`: how often the fits' intervals cover the truth, over replicate observations.

use super::sensitivity::csv_number;
use super::{CliError, SceneArgs};
use crate::camera::Camera;
use crate::coverage::{
    COEFFICIENTS, CoefficientSummary, Coverage, CoverageSettings, Study, Z68, Z95, study,
};
use crate::fit::describe::finite_or;
use crate::fit::{FitOptions, PathFitOptions};
use crate::forward::{IntegratorConfig, IntegratorKind};
use crate::image_model::ModelKind;
use crate::progress::Progress;
use crate::scene::Scene;
use crate::setting::{Key, SettingError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `sssfit coverage`.
#[derive(Debug, clap::Args)]
pub struct CoverageArgs {
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// With `--radius`: the image's width and height in pixels (default: the paper's 128).
    #[arg(long, conflicts_with = "scene")]
    pub size: Option<usize>,
    /// The true absorption coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// The true scattering coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// The model that makes the replicates and fits them: `directional`, `dipole` (the image it predicts
    /// at the truth, with noise) or `path` (independent renders of the truth).
    #[arg(long)]
    pub model: ModelKind,
    /// How many replicate observations to fit (at least 2).
    #[arg(long)]
    pub replicates: usize,
    /// The dipoles: the pixel noise's standard deviation as a fraction of each pixel's value.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    pub noise: f64,
    /// `--model path`: samples per pixel of each replicate's render (16 batches).
    #[arg(long, default_value_t = 1024)]
    pub observed_spp: u64,
    /// `--model path`: samples per pixel of the fit's final record.
    #[arg(long, default_value_t = 1024)]
    pub spp: u64,
    /// `--model path`: the largest share of each coefficient's variance that the model's own noise may
    /// have (1: no snapshot), as `sssfit fit` has it.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub model_noise_share: f64,
    /// Photograph every replicate with this exposure (as `sssfit photograph`, with `--black-level`,
    /// `--shot` and `--read-noise`; a seed per replicate) and fit it as a photograph: the exposure and
    /// the black level free, the noise model estimated. `--noise` is then not used.
    #[arg(long, allow_negative_numbers = true)]
    pub exposure: Option<f64>,
    /// With `--exposure`: the black level added to every pixel (image units).
    #[arg(
        long,
        default_value_t = 0.0,
        requires = "exposure",
        allow_negative_numbers = true
    )]
    pub black_level: f64,
    /// With `--exposure`: the shot noise's variance per unit of signal.
    #[arg(
        long,
        default_value_t = 0.0,
        requires = "exposure",
        allow_negative_numbers = true
    )]
    pub shot: f64,
    /// With `--exposure`: the read noise's standard deviation (image units).
    #[arg(
        long,
        default_value_t = 0.0,
        requires = "exposure",
        allow_negative_numbers = true
    )]
    pub read_noise: f64,
    /// Seed of the replicates' noise, renders and records.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The quadrature's fixed rule of this many points per pixel instead of the error control.
    #[arg(long)]
    pub samples: Option<usize>,
    /// The quadrature's error control at this relative tolerance per pixel (the default, at 1e-3,
    /// unless `--samples` asks for a fixed rule).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// The output folder: replicates.csv, coverage.json and coverage.md.
    #[arg(long)]
    pub out: PathBuf,
}

/// What the study ran on, as `coverage.json` records it (no wall times: the same command gives the
/// same bytes).
#[derive(Debug, serde::Serialize)]
struct Report<'a> {
    model: ModelKind,
    radius: f64,
    width: usize,
    height: usize,
    truth: [f64; 2],
    replicates: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    noise: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    observed_spp: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    spp: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    model_noise_share: Option<f64>,
    /// The camera of the photographs (its seed is each replicate's).
    #[serde(skip_serializing_if = "Option::is_none")]
    camera: Option<CameraReport>,
    seed: u64,
    integrator: String,
    summary: &'a crate::coverage::Summary,
}

/// The camera of a study of photographs, as `coverage.json` records it.
#[derive(Debug, serde::Serialize)]
struct CameraReport {
    exposure: f64,
    black_level: f64,
    shot: f64,
    read_noise: f64,
}

/// Every input, validated: the scene and the study's settings.
fn prepare(args: &CoverageArgs) -> Result<(Scene, CoverageSettings), CliError> {
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    let mut scene = args.scene.load()?;
    if let Some(size) = args.size {
        if size == 0 {
            return Err(input(&SettingError::new(
                Key("size"),
                0,
                "must be at least 1 pixel",
            )));
        }
        scene.camera.width = size;
        scene.camera.height = size;
    }
    super::scene_material(&scene, args.sigma_a, args.sigma_s)?;
    let integrator = IntegratorConfig::chosen(
        IntegratorKind::Quadrature,
        args.samples,
        args.tolerance,
        args.seed,
    )
    .map_err(|e| input(&e))?;
    let settings = CoverageSettings {
        truth: [args.sigma_a, args.sigma_s],
        model: args.model,
        replicates: args.replicates,
        noise: args.noise,
        observed_spp: args.observed_spp,
        seed: args.seed,
        camera: args.exposure.map(|exposure| Camera {
            exposure,
            black_level: args.black_level,
            shot: args.shot,
            read_noise: args.read_noise,
            ..Camera::default()
        }),
        fit: FitOptions {
            integrator,
            path: PathFitOptions {
                spp: args.spp,
                model_noise_share: args.model_noise_share,
                ..PathFitOptions::default()
            },
            ..FitOptions::default()
        },
    };
    settings.validate(&scene).map_err(|e| input(&e))?;
    if args.out.exists() && !args.out.is_dir() {
        return Err(CliError::Input(format!(
            "--out {}: is a file, not a folder",
            args.out.display()
        )));
    }
    Ok((scene, settings))
}

pub(super) fn run(args: &CoverageArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input before any work.
    let (scene, settings) = prepare(args)?;
    // 2. The replicates, one after another.
    let start = std::time::Instant::now();
    let progress = Progress::new(settings.replicates as u64, "coverage", quiet);
    let result = study(&scene, &settings, |_| progress.inc(1))
        .map_err(|e| CliError::Failure(e.to_string()))?;
    progress.finish();
    if !quiet {
        eprintln!(
            "coverage: {} replicates in {:.1} s",
            settings.replicates,
            start.elapsed().as_secs_f64()
        );
    }
    // 3. The outputs.
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failure(format!("cannot create {}: {e}", args.out.display())))?;
    let text = table(&scene, &settings, &result);
    let report = Report {
        model: settings.model,
        radius: scene.body.bounding_radius(),
        width: scene.camera.width,
        height: scene.camera.height,
        truth: settings.truth,
        replicates: settings.replicates,
        noise: (settings.model != ModelKind::Path && settings.camera.is_none())
            .then_some(settings.noise),
        observed_spp: (settings.model == ModelKind::Path).then_some(settings.observed_spp),
        spp: (settings.model == ModelKind::Path).then_some(settings.fit.path.spp),
        model_noise_share: (settings.model == ModelKind::Path)
            .then_some(settings.fit.path.model_noise_share),
        camera: settings.camera.as_ref().map(|c| CameraReport {
            exposure: c.exposure,
            black_level: c.black_level,
            shot: c.shot,
            read_noise: c.read_noise,
        }),
        seed: settings.seed,
        integrator: settings.fit.integrator.describe(),
        summary: &result.summary,
    };
    let mut json =
        serde_json::to_string_pretty(&report).map_err(|e| CliError::Failure(e.to_string()))?;
    json.push('\n');
    write_text(&args.out, "replicates.csv", &csv(&result))?;
    write_text(&args.out, "coverage.json", &json)?;
    write_text(&args.out, "coverage.md", &text)?;
    print!("{text}");
    Ok(())
}

/// Write `text` to the file `name` of `dir` (atomically).
fn write_text(dir: &Path, name: &str, text: &str) -> Result<(), CliError> {
    Ok(crate::io::write_bytes_atomic(
        &dir.join(name),
        text.as_bytes(),
    )?)
}

/// The replicates as CSV, one row each; undefined numbers are empty fields.
fn csv(result: &Study) -> String {
    let mut s = String::from("replicate");
    for field in ["", "stderr_", "z_", "covered68_", "covered95_"] {
        for c in COEFFICIENTS {
            let _ = write!(s, ",{field}{c}");
        }
    }
    s += ",converged,failed,residual_variance\n";
    for r in &result.replicates {
        let _ = write!(s, "{}", r.index);
        for x in [r.estimate, r.stderr, r.z].iter().flatten() {
            let _ = write!(s, ",{}", csv_number(*x));
        }
        for half_width in [Z68, Z95] {
            for j in 0..2 {
                let _ = write!(s, ",{}", u8::from(r.covers(j, half_width)));
            }
        }
        let _ = writeln!(
            s,
            ",{},{},{}",
            u8::from(r.converged),
            u8::from(r.failed),
            csv_number(r.residual_variance)
        );
    }
    s
}

/// A coverage and its Wilson interval: `0.950 (0.910..0.973)`.
fn coverage_cell(c: &Coverage) -> String {
    format!("{:.3} ({:.3}..{:.3})", c.fraction, c.wilson[0], c.wilson[1])
}

/// A number with a sign and `digits` decimals, or `undefined`.
fn signed(x: f64, digits: usize) -> String {
    finite_or(x, "undefined", |x| format!("{x:+.digits$}"))
}

/// One row of the table.
fn row(c: &CoefficientSummary) -> String {
    format!(
        "| {} | {} | {} | {} | {} +- {} | {} | {} | {} | {} | {} +- {} |",
        c.coefficient,
        c.truth,
        c.replicates,
        c.without_stderr,
        signed(c.mean_z, 3),
        finite_or(c.stderr_mean_z, "undefined", |x| format!("{x:.3}")),
        finite_or(c.sd_z, "undefined", |x| format!("{x:.3}")),
        finite_or(c.spread_ratio, "undefined", |x| format!("{x:.3}")),
        coverage_cell(&c.coverage68),
        coverage_cell(&c.coverage95),
        finite_or(c.mean_relative_bias, "undefined", |x| format!("{x:+.2e}")),
        finite_or(c.stderr_relative_bias, "undefined", |x| format!("{x:.2e}")),
    )
}

/// The Markdown table of a study, with a heading line of what it ran on.
fn table(scene: &Scene, settings: &CoverageSettings, result: &Study) -> String {
    let mut observations = match (settings.model, &settings.camera) {
        (ModelKind::Path, _) => format!(
            "renders of {} samples per pixel, records of {} (model-noise share {})",
            settings.observed_spp, settings.fit.path.spp, settings.fit.path.model_noise_share
        ),
        (_, Some(_)) => format!(
            "the noise-free prediction, {}",
            settings.fit.integrator.describe()
        ),
        (_, None) => format!(
            "relative pixel noise {} (standard errors of the truth), {}",
            settings.noise,
            settings.fit.integrator.describe()
        ),
    };
    if let Some(c) = &settings.camera {
        observations += &format!(
            "; photographed (exposure {}, black level {}, shot {}, read noise {}) and fitted with the exposure and the black level free",
            c.exposure, c.black_level, c.shot, c.read_noise
        );
    }
    let mut s = format!(
        "Coverage of the intervals: model {}, R = {} mm, {} x {} pixels, truth sigma_a = {}, sigma_s = {} mm^-1, {} replicates (seed {}), {observations}\n\n",
        settings.model,
        scene.body.bounding_radius(),
        scene.camera.width,
        scene.camera.height,
        settings.truth[0],
        settings.truth[1],
        settings.replicates,
        settings.seed
    );
    s += "| coefficient | truth (mm^-1) | replicates | without stderr | mean z | sd z | spread / claimed | coverage 68% (Wilson 95%) | coverage 95% (Wilson 95%) | relative bias |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|\n";
    for c in &result.summary.coefficients {
        s += &row(c);
        s.push('\n');
    }
    let summary = &result.summary;
    let _ = writeln!(
        s,
        "\nz = (ln estimate - ln truth) / (stderr / estimate); spread / claimed = sd(ln estimate) / mean(stderr / estimate). Fits: {} not converged, {} failed; mean residual variance s^2 = {}.",
        summary.not_converged,
        summary.failed,
        finite_or(summary.mean_residual_variance, "undefined", |x| format!(
            "{x:.4}"
        ))
    );
    s
}
