//! `sssfit predict`: the forward model's image of a scene, with its derivative images.

use super::{CliError, SceneArgs, scene_material};
use crate::forward::{ErrorEstimate, ImageIntegral, IntegratorConfig, IntegratorKind, Prediction};
use crate::image::{channel, preview_path, write_exr, write_png_preview};
use crate::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use crate::progress::Progress;
use std::path::PathBuf;

/// Arguments of `sssfit predict`.
#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// The model: `directional` (Frisvad et al. 2014) or `dipole` (Jensen et al. 2001).
    #[arg(long)]
    pub model: BssrdfKind,
    /// Absorption coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// Scattering coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// The integrator of the image integral: `quadrature` (default), `qmc` or `mc`.
    #[arg(long, default_value = "quadrature")]
    pub integrator: IntegratorKind,
    /// Points of incidence per pixel: a fixed rule (the quadrature's default is the error control at
    /// 1e-3, `--tolerance`; for mc and qmc, their default counts, docs/benchmarks.md).
    #[arg(long)]
    pub samples: Option<usize>,
    /// The quadrature's error control at this relative tolerance per pixel on the value (the gradients:
    /// 10 times it); the default, at 1e-3, unless `--samples` asks for a fixed rule
    /// (docs/forward-model.md, "Error control").
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Also write the quadrature's estimated relative error of every pixel to this OpenEXR file
    /// (channels `error`, `dL/dsigma_a.error`, `dL/dsigma_s.error`).
    #[arg(long)]
    pub error_map: Option<PathBuf>,
    /// Seed of the random streams of `mc` and `qmc`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the derivative images `dL/dsigma_a` and `dL/dsigma_s`.
    #[arg(long)]
    pub gradients: bool,
    /// The output OpenEXR file; a PNG preview is written beside it.
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(args: &PredictArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Validate every input before any work.
    let scene = args.scene.load()?;
    let material = scene_material(&scene, args.sigma_a, args.sigma_s)?;
    let config = IntegratorConfig::chosen(args.integrator, args.samples, args.tolerance, args.seed)
        .map_err(|e| CliError::Input(e.to_string()))?;
    if args.error_map.is_some() && config.kind != IntegratorKind::Quadrature {
        return Err(CliError::Input(format!(
            "--error-map needs the quadrature; {} writes its standard errors (channel `stderr`) instead",
            config.kind
        )));
    }
    // Under error control the build evaluates every pixel's rule at this material, and the prediction
    // (and the error map) are that evaluation served again: the sample sets are never read, so they
    // are not kept (0.1 GB at R = 10 mm, whose first touch was a tenth of the command).
    let config = match config.adaptive_tolerance() {
        Some(_) => IntegratorConfig {
            cache_bytes: 0,
            ..config
        },
        None => config,
    };
    let progress = Progress::new(0, "samples", quiet);
    let forward =
        ImageIntegral::build_for(&scene, config, &material, progress.clone(), &[args.model])
            .map_err(|e| CliError::Input(e.to_string()))?;
    // 2. The prediction, with the error estimate where asked.
    let start = std::time::Instant::now();
    let prediction = match (args.model, args.error_map.is_some()) {
        (BssrdfKind::Directional, false) => {
            forward.predict(&DirectionalDipole, &material, args.gradients)
        }
        (BssrdfKind::Directional, true) => {
            forward.predict_with_error(&DirectionalDipole, &material, args.gradients)
        }
        (BssrdfKind::Dipole, false) => forward.predict(&ClassicDipole, &material, args.gradients),
        (BssrdfKind::Dipole, true) => {
            forward.predict_with_error(&ClassicDipole, &material, args.gradients)
        }
    };
    progress.println(&format!(
        "predicted {} x {} ({} sphere pixels, {} computed, {} samples; {}) in {:.2} s",
        scene.camera.width,
        scene.camera.height,
        forward.mask().iter().filter(|m| **m).count(),
        forward.computed_pixels(),
        forward.sample_count(),
        rule_summary(&forward, prediction.error.as_ref()),
        start.elapsed().as_secs_f64()
    ));
    // 3. The files.
    write(&prediction, args)?;
    if let (Some(path), Some(error)) = (&args.error_map, &prediction.error) {
        write_error_map(path, error)?;
    }
    Ok(())
}

/// The rule in words: the tolerance, the points per pixel and the worst estimated error.
fn rule_summary(forward: &ImageIntegral, error: Option<&ErrorEstimate>) -> String {
    let config = forward.config();
    let (least, mean, most) = forward.rule_points_summary();
    let worst = error
        .map(|e| (e.worst_value(), e.worst_gradient()))
        .or(forward.reference_error());
    let mut s = match config.adaptive_tolerance() {
        Some(t) => format!(
            "tolerance {t:e} (gradients {:e}): {least} to {most} points per pixel, mean {mean:.0}",
            t * config.gradient_factor
        ),
        None => config.describe(),
    };
    if let Some((value, gradient)) = worst {
        s += &format!(", worst estimated error {value:.1e} (value), {gradient:.1e} (gradients)");
    }
    s
}

/// The error map: the estimated relative errors of the value and of both gradients.
fn write_error_map(path: &std::path::Path, e: &ErrorEstimate) -> Result<(), CliError> {
    let channels: Vec<(&str, &[f64])> = vec![
        (channel::ERROR, &e.value.values),
        (channel::ERROR_D_SIGMA_A, &e.d_sigma_a.values),
        (channel::ERROR_D_SIGMA_S, &e.d_sigma_s.values),
    ];
    write_exr(path, e.value.width, e.value.height, &channels)
        .map_err(|err| CliError::Failure(err.to_string()))
}

fn write(p: &Prediction, args: &PredictArgs) -> Result<(), CliError> {
    let (w, h) = (p.value.width, p.value.height);
    let v = &p.value.values;
    let mut channels: Vec<(&str, &[f64])> = vec![(channel::R, v), (channel::G, v), (channel::B, v)];
    if let Some([d_a, d_s]) = &p.jacobian {
        channels.push((channel::D_SIGMA_A, &d_a.values));
        channels.push((channel::D_SIGMA_S, &d_s.values));
    }
    if let Some(se) = &p.stderr {
        channels.push((channel::STDERR, &se.values));
    }
    write_exr(&args.out, w, h, &channels).map_err(|e| CliError::Failure(e.to_string()))?;
    write_png_preview(&preview_path(&args.out), &p.value)
        .map_err(|e| CliError::Failure(e.to_string()))?;
    Ok(())
}
