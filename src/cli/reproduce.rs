//! `sssfit reproduce`: the paper's experiment, its tables and figures.

use super::CliError;
use crate::reproduce::{ReproduceSettings, run_cases, write_results};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `sssfit reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// The output folder (created if missing); rendered observations are cached in its `cache/`.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// A quick run at low resolution and sample count (a couple of minutes), for CI and a first look.
    #[arg(long)]
    pub quick: bool,
    /// Renderer samples per pixel for every radius (default: the mode's own).
    #[arg(long)]
    pub spp: Option<u64>,
    /// Weight the fits by the renderer's standard errors instead of the paper's plain squared error.
    #[arg(long)]
    pub weighted: bool,
    /// The path model's fits: the largest share of each coefficient's variance that the model's own
    /// noise may have, reached by a snapshot (default: the mode's own; the full run makes none, 1).
    #[arg(long)]
    pub model_noise_share: Option<f64>,
}

pub(super) fn run(args: &ReproduceArgs, quiet: bool) -> Result<(), CliError> {
    let mut settings = if args.quick {
        ReproduceSettings::quick()
    } else {
        ReproduceSettings::full()
    };
    settings.weighted = args.weighted;
    if let Some(spp) = args.spp {
        if spp == 0 || !spp.is_multiple_of(settings.batches) {
            return Err(CliError::Input(format!(
                "--spp {spp}: must be a positive multiple of {} (the batches)",
                settings.batches
            )));
        }
        settings.spp = vec![spp; settings.radii.len()];
    }
    if let Some(share) = args.model_noise_share {
        settings.path.model_noise_share = share;
    }
    settings
        .path
        .validate()
        .map_err(|e| CliError::Input(e.to_string()))?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::Failure(format!("cannot create {}: {e}", args.out.display())))?;
    let start = Instant::now();
    let cases =
        run_cases(&args.out, &settings, quiet).map_err(|e| CliError::Failure(e.to_string()))?;
    let files = write_results(&args.out, &settings, &cases, start.elapsed(), args.quick)
        .map_err(|e| CliError::Failure(e.to_string()))?;
    println!(
        "wrote {} files to {} in {:.1} s; see {}",
        files.len(),
        args.out.display(),
        start.elapsed().as_secs_f64(),
        args.out.join("summary.md").display()
    );
    Ok(())
}
