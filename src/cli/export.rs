//! `sssfit export-samples`: hand the forward model's exact work to another implementation.

use super::{CliError, SceneArgs, scene_material};
use crate::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use crate::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use std::path::PathBuf;

/// Arguments of `sssfit export-samples`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// The model whose values and derivatives are exported.
    #[arg(long)]
    pub model: BssrdfKind,
    /// Absorption coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_a: f64,
    /// Scattering coefficient (mm^-1).
    #[arg(long, allow_negative_numbers = true)]
    pub sigma_s: f64,
    /// The integrator whose sample set is exported.
    #[arg(long, default_value = "quadrature")]
    pub integrator: IntegratorKind,
    /// Points of incidence per pixel (default: the integrator's default).
    #[arg(long)]
    pub samples: Option<usize>,
    /// Seed of the random streams of `mc` and `qmc`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Export every sphere pixel instead of one half of a mirror-symmetric scene.
    #[arg(long)]
    pub no_mirror: bool,
    /// The output folder (created if missing): pixels.npy, samples.npy, rust.npy, meta.json.
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(args: &ExportArgs, quiet: bool) -> Result<(), CliError> {
    let scene = args.scene.load()?;
    let material = scene_material(&scene, args.sigma_a, args.sigma_s)?;
    let config = IntegratorConfig {
        kind: args.integrator,
        samples: args.samples.unwrap_or(args.integrator.default_samples()),
        seed: args.seed,
        use_mirror: !args.no_mirror,
        // The cross-checks compare fixed rules: the same number of points in every pixel.
        tolerance: None,
        ..IntegratorConfig::default()
    };
    let forward = ImageIntegral::new(&scene, config, &material)
        .map_err(|e| CliError::Input(e.to_string()))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failure(format!("cannot create {}: {e}", args.out.display())))?;
    let (pixels, samples) = match args.model {
        BssrdfKind::Directional => {
            crate::export::write_sample_set(&args.out, &forward, &DirectionalDipole, &material)
        }
        BssrdfKind::Dipole => {
            crate::export::write_sample_set(&args.out, &forward, &ClassicDipole, &material)
        }
    }?;
    if !quiet {
        eprintln!(
            "exported {pixels} pixels and {samples} samples to {}",
            args.out.display()
        );
    }
    Ok(())
}
