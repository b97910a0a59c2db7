//! `sssfit photograph`: a render or a prediction made into a photograph by the synthetic camera
//! ([`crate::camera`]): an exposure, a black level, shot and read noise, clipping and quantisation.

use super::CliError;
use crate::camera::Camera;
use crate::image::{Image, channel, preview_path, read_exr, write_exr, write_png_preview};
use std::path::PathBuf;

/// Arguments of `sssfit photograph`.
#[derive(Debug, clap::Args)]
pub struct PhotographArgs {
    /// The image of radiance (OpenEXR: R, G, B, or one channel), such as `sssfit render`'s or
    /// `sssfit predict`'s; its `stderr` and derivative channels are left out.
    #[arg(long)]
    pub observed: PathBuf,
    /// The exposure `k`: image units per unit of radiance (the camera's gain times the lamp's
    /// irradiance).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub exposure: f64,
    /// The black level added to every pixel (image units).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub black_level: f64,
    /// Shot noise: its variance per unit of signal above the black level (the white level over the
    /// sensor's full well, in electrons).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub shot: f64,
    /// Read noise: its standard deviation (image units).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub read_noise: f64,
    /// The white level: pixels at or above it clip to it.
    #[arg(long, allow_negative_numbers = true)]
    pub white_level: Option<f64>,
    /// Quantise to 2^BITS levels from 0 to the white level (needs --white-level).
    #[arg(long)]
    pub bits: Option<u32>,
    /// The seed of the noise (every pixel and channel its own stream).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The photograph (OpenEXR: R, G, B; a PNG preview beside it).
    #[arg(long)]
    pub out: PathBuf,
}

pub(super) fn run(args: &PhotographArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input before any work.
    let camera = Camera {
        exposure: args.exposure,
        black_level: args.black_level,
        shot: args.shot,
        read_noise: args.read_noise,
        white_level: args.white_level,
        bits: args.bits,
        seed: args.seed,
    };
    camera
        .validate()
        .map_err(|e| CliError::Input(e.to_string()))?;
    let exr = read_exr(&args.observed).map_err(|e| CliError::Input(e.to_string()))?;
    let sources = exr.radiance_channels().ok_or_else(|| {
        CliError::Input(format!(
            "{} has no R, G, B channels nor a single radiance channel",
            args.observed.display()
        ))
    })?;
    // 2. The photograph of each channel, its own noise (a grey image's three channels alike).
    let grey = sources.windows(2).all(|w| w[0] == w[1]);
    let photographs: Vec<_> = sources
        .iter()
        .enumerate()
        .map(|(c, values)| {
            let radiance: Vec<f64> = values.iter().map(|&v| v as f64).collect();
            camera.photograph(&radiance, if grey { 0 } else { c as u64 })
        })
        .collect();
    // 3. The file and its preview.
    let channels: Vec<(&str, &[f64])> = [channel::R, channel::G, channel::B]
        .into_iter()
        .zip(&photographs)
        .map(|(n, p)| (n, p.values.as_slice()))
        .collect();
    write_exr(&args.out, exr.width, exr.height, &channels)
        .map_err(|e| CliError::Failure(e.to_string()))?;
    let preview = Image {
        width: exr.width,
        height: exr.height,
        values: photographs[0].values.clone(),
        mask: vec![true; exr.width * exr.height],
    };
    write_png_preview(&preview_path(&args.out), &preview)
        .map_err(|e| CliError::Failure(e.to_string()))?;
    if !quiet {
        let clipped = photographs.iter().map(|p| p.clipped).max().unwrap_or(0);
        eprintln!(
            "sssfit: photographed {} x {} pixels; {clipped} clipped at the white level",
            exr.width, exr.height
        );
    }
    Ok(())
}
