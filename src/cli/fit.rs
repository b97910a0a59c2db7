//! `sssfit fit`: estimate `(sigma_a, sigma_s)` from an observed image.

use super::{CliError, SceneArgs};
use crate::fit::{
    FitError, FitModel, FitOptions, FitReport, Method, Observation, PathFitOptions, PathStart, fit,
};
use crate::forward::{IntegratorConfig, IntegratorKind};
use crate::image::{channel, preview_path, write_exr, write_png_preview};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `sssfit fit`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// The scene of the observation.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// The observed image (OpenEXR: R, G, B, and optionally `stderr`, which weights the pixels).
    #[arg(long)]
    pub observed: PathBuf,
    /// The model: `directional` (Frisvad et al. 2014), `dipole` (Jensen et al. 2001), or `path` (the
    /// path tracer's own paths, reweighted: no model error; docs/fitting.md).
    #[arg(long)]
    pub model: FitModel,
    /// The solver: `lm` (default), `lbfgs`, or `nelder-mead` (the paper's method).
    #[arg(long, default_value = "lm")]
    pub method: Method,
    /// The initial guess `SIGMA_A,SIGMA_S` (mm^-1); default 0.01,0.5.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub init: Option<[f64; 2]>,
    /// Also start from four corners of the paper's range (sigma_a 1e-3..0.1, sigma_s 0.1..3) and keep the
    /// best fit.
    #[arg(long)]
    pub multistart: bool,
    /// The integrator of the forward model.
    #[arg(long, default_value = "quadrature")]
    pub integrator: IntegratorKind,
    /// Points of incidence per pixel (default: the integrator's default).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the random streams of `mc`, `qmc` and of the path model's records.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `--model path`: samples per pixel of the final record (a multiple of --batches).
    #[arg(long, default_value_t = 1024)]
    pub spp: u64,
    /// `--model path`: independent batches of every record (the model's own standard errors).
    #[arg(long, default_value_t = 16)]
    pub batches: u64,
    /// `--model path`: stop recording after this many seconds and report the estimate so far (not
    /// converged).
    #[arg(long, allow_negative_numbers = true)]
    pub time_limit: Option<f64>,
    /// `--model path`: the most memory one record may take, in GB.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub max_memory: f64,
    /// `--model path`: where to start: `directional` (the directional-dipole fit of the image, the
    /// default) or `init` (--init).
    #[arg(long, default_value = "directional")]
    pub start: String,
    /// Iteration limit of each solve.
    #[arg(long, default_value_t = 200)]
    pub max_iterations: usize,
    /// Leave out sphere pixels whose observation is not finite (otherwise they are an error).
    #[arg(long)]
    pub ignore_nonfinite: bool,
    /// Fit the plain squared error (the paper's Eq. 6) even if the observation has standard errors.
    #[arg(long)]
    pub unweighted: bool,
    /// Where to write the JSON report.
    #[arg(long)]
    pub report: PathBuf,
    /// Also write the image predicted at the estimate (OpenEXR, with a PNG preview).
    #[arg(long)]
    pub prediction: Option<PathBuf>,
}

/// Parse `A,B` into two finite numbers.
fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [a, b] = parts.as_slice() else {
        return Err(format!(
            "expected two numbers `SIGMA_A,SIGMA_S`, found `{s}`"
        ));
    };
    let number = |x: &str| {
        x.parse::<f64>()
            .map_err(|e| format!("`{x}` is not a number: {e}"))
    };
    let (a, b) = (number(a)?, number(b)?);
    if !(a.is_finite() && b.is_finite()) {
        return Err(format!("`{s}`: the initial guess must be finite"));
    }
    Ok([a, b])
}

/// The path model's settings from the command line, checked.
fn path_options(args: &FitArgs, quiet: bool) -> Result<PathFitOptions, CliError> {
    let time_limit = match args.time_limit {
        None => None,
        Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t)),
        Some(t) => {
            return Err(CliError::Input(format!(
                "--time-limit {t}: must be a positive number of seconds"
            )));
        }
    };
    if !(args.max_memory.is_finite() && args.max_memory > 0.0) {
        return Err(CliError::Input(format!(
            "--max-memory {}: must be a positive number of GB",
            args.max_memory
        )));
    }
    if args.batches < 2 || args.spp == 0 || !args.spp.is_multiple_of(args.batches) {
        return Err(CliError::Input(format!(
            "--spp {} with --batches {}: the samples per pixel must be a positive multiple of the batches, and there must be at least 2 batches",
            args.spp, args.batches
        )));
    }
    let start = match args.start.as_str() {
        "directional" => PathStart::Directional,
        "init" => PathStart::Init,
        other => {
            return Err(CliError::Input(format!(
                "--start {other}: expected `directional` or `init`"
            )));
        }
    };
    Ok(PathFitOptions {
        spp: args.spp,
        batches: args.batches,
        seed: args.seed,
        time_limit,
        max_bytes: (args.max_memory * 1e9) as usize,
        start,
        show_progress: !quiet,
        ..PathFitOptions::default()
    })
}

/// The extra starts of `--multistart`.
const CORNERS: [[f64; 2]; 4] = [[0.001, 0.1], [0.001, 3.0], [0.1, 0.1], [0.1, 3.0]];

fn error(e: FitError) -> CliError {
    match e {
        FitError::Diverged { .. } => CliError::Failure(e.to_string()),
        _ => CliError::Input(e.to_string()),
    }
}

pub(super) fn run(args: &FitArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input, before any work.
    let scene = args.scene.load()?;
    let observation =
        Observation::read(&args.observed, &scene, args.ignore_nonfinite).map_err(error)?;
    if observation.skipped > 0 && !quiet {
        eprintln!(
            "sssfit: warning: {} sphere pixels with a non-finite observation were left out",
            observation.skipped
        );
    }
    let kind = args.integrator;
    let path = path_options(args, quiet)?;
    let options = FitOptions {
        method: args.method,
        init: args.init.unwrap_or(crate::fit::DEFAULT_INIT),
        extra_starts: if args.multistart {
            CORNERS.to_vec()
        } else {
            Vec::new()
        },
        integrator: IntegratorConfig {
            kind,
            samples: args
                .samples
                .unwrap_or(super::predict::default_samples(kind)),
            seed: args.seed,
            ..IntegratorConfig::default()
        },
        max_iterations: args.max_iterations,
        ignore_nonfinite: args.ignore_nonfinite,
        weighted: !args.unweighted,
        path,
        ..FitOptions::default()
    };
    // 2. The fit.
    let (report, problems) = fit(&scene, args.model, &observation, &options).map_err(error)?;
    // 3. The outputs: the report, then the prediction.
    let mut json = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::Failure(format!("cannot encode the report: {e}")))?;
    json.push('\n');
    if let Some(path) = &args.prediction {
        let images: Vec<_> = problems
            .iter()
            .zip(&report.channels)
            .map(|(p, c)| p.prediction([c.sigma_a, c.sigma_s]))
            .collect();
        let (r, g, b) = match images.as_slice() {
            [one] => (one, one, one),
            [r, g, b] => (r, g, b),
            _ => unreachable!("one or three channels"),
        };
        write_exr(
            path,
            r.width,
            r.height,
            &[
                (channel::R, &r.values),
                (channel::G, &g.values),
                (channel::B, &b.values),
            ],
        )
        .map_err(|e| CliError::Failure(e.to_string()))?;
        write_png_preview(&preview_path(path), r).map_err(|e| CliError::Failure(e.to_string()))?;
    }
    crate::io::write_bytes_atomic(&args.report, json.as_bytes())?;
    print!("{}", summary(&report));
    Ok(())
}

/// The human-readable summary of a report.
pub fn summary(report: &FitReport) -> String {
    let mut s = format!(
        "{} fit with {} ({} {} samples/pixel{}), {:.2} s\n",
        report.model,
        report.method,
        report.integrator,
        report.samples,
        if report.weighted {
            ", weighted by 1/stderr^2"
        } else {
            ""
        },
        report.wall_seconds
    );
    for c in &report.channels {
        s += &format!(
            "  {:>6}: sigma_a = {:.6e} +- {:.2e}, sigma_s = {:.6e} +- {:.2e} mm^-1 (correlation {:+.3})\n          E' = {:.3e}, cost {:.4e}, {} iterations ({} residual, {} Jacobian evaluations, {} phases), {}{}\n",
            c.name,
            c.sigma_a,
            c.stderr_sigma_a,
            c.sigma_s,
            c.stderr_sigma_s,
            c.correlation,
            c.e_prime,
            c.cost,
            c.iterations,
            c.residual_evaluations,
            c.jacobian_evaluations,
            c.phases,
            c.termination,
            if c.converged { "" } else { " (NOT CONVERGED)" }
        );
        if let Some(p) = &c.path {
            s += &format!(
                "          path model: start ({:.4e}, {:.4e}) from the {} ({:.1} s); records of {} spp, {:.3e} paths in {:.1} s ({} contributions, {:.1} MB in the last)
          standard errors from the model's own noise +- ({:.2e}, {:.2e}), from the observation's +- ({:.2e}, {:.2e}); relative ESS {:.3} at the estimate, {:.2} standard errors from the last record's reference
",
                p.start[0],
                p.start[1],
                p.start_from,
                p.start_seconds,
                p.records
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                p.paths as f64,
                p.record_seconds,
                p.contributions,
                p.record_bytes as f64 / 1e6,
                p.model_stderr[0],
                p.model_stderr[1],
                p.observation_stderr[0],
                p.observation_stderr[1],
                p.relative_ess,
                p.last_step_in_stderr,
            );
        }
    }
    s
}
