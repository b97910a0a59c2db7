//! `sssfit predict`: the forward model's image of a scene, with its derivative images.

use super::{CliError, SceneArgs, scene_material};
use crate::forward::{ForwardModel, IntegratorConfig, IntegratorKind, Prediction};
use crate::image::{channel, preview_path, write_exr, write_png_preview};
use crate::models::{ClassicDipole, DirectionalDipole, ModelKind};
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
    pub model: ModelKind,
    /// Absorption coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// Scattering coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// The integrator of the image integral: `quadrature` (default), `qmc` or `mc`.
    #[arg(long, default_value = "quadrature")]
    pub integrator: IntegratorKind,
    /// Points of incidence per pixel (default: the integrator's default, docs/benchmarks.md).
    #[arg(long)]
    pub samples: Option<usize>,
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

/// The default number of samples per pixel of each integrator (docs/benchmarks.md).
pub fn default_samples(kind: IntegratorKind) -> usize {
    match kind {
        IntegratorKind::Quadrature => IntegratorConfig::default().samples,
        IntegratorKind::Qmc => 1024,
        IntegratorKind::Mc => 4096,
    }
}

pub(super) fn run(args: &PredictArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Validate every input before any work.
    let scene = args.scene.load()?;
    let material = scene_material(&scene, args.sigma_a, args.sigma_s)?;
    let config = IntegratorConfig {
        kind: args.integrator,
        samples: args.samples.unwrap_or(default_samples(args.integrator)),
        seed: args.seed,
        ..IntegratorConfig::default()
    };
    let progress = Progress::new(0, "samples", quiet);
    let forward = ForwardModel::build(&scene, config, &material, progress.clone())
        .map_err(|e| CliError::Input(e.to_string()))?;
    // 2. The prediction.
    let start = std::time::Instant::now();
    let prediction = match args.model {
        ModelKind::Directional => forward.predict(&DirectionalDipole, &material, args.gradients),
        ModelKind::Dipole => forward.predict(&ClassicDipole, &material, args.gradients),
    };
    progress.println(&format!(
        "predicted {} x {} ({} sphere pixels, {} computed, {} samples) in {:.2} s",
        scene.camera.width,
        scene.camera.height,
        forward.mask().iter().filter(|m| **m).count(),
        forward.computed_pixels(),
        forward.sample_count(),
        start.elapsed().as_secs_f64()
    ));
    // 3. The files.
    write(&prediction, args)?;
    Ok(())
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
