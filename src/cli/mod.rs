//! The `sssfit` command line.
//!
//! Every subcommand validates all of its input before it writes anything, writes its outputs
//! atomically ([`crate::io::write_atomic`]), and exits with code 2 on bad input (a usage error, a
//! malformed or missing input file, an invalid value), 1 on any other failure, 0 on success.

mod batch;
mod bssrdf;
mod coverage;
mod design;
mod export;
mod fit;
mod locate;
mod photograph;
mod predict;
mod render;
mod reproduce;
mod sensitivity;

use crate::material::Material;
use crate::scene::Scene;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

pub use batch::{BatchArgs, CliCommands};
pub use bssrdf::BssrdfArgs;
pub use coverage::CoverageArgs;
pub use design::DesignArgs;
pub use export::ExportArgs;
pub use fit::{FitArgs, summary};
pub use locate::LocateArgs;
pub use photograph::PhotographArgs;
pub use predict::PredictArgs;
pub use render::RenderArgs;
pub use reproduce::ReproduceArgs;
pub use sensitivity::SensitivityArgs;

/// sssfit: measure the scattering coefficients of a translucent sphere by inverse rendering.
#[derive(Debug, Parser)]
#[command(name = "sssfit", version, about, long_about = None)]
pub struct Cli {
    /// Silence progress output on stderr.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Evaluate a BSSRDF model and its derivatives at the queries of a JSON file.
    Bssrdf(BssrdfArgs),
    /// Predict the image of a scene with a model (the forward model), optionally with its derivatives.
    Predict(PredictArgs),
    /// Fit sigma_a and sigma_s to an observed image, or to several images of one material at once
    /// (repeated --scene/--observed pairs, or --manifest).
    Fit(Box<FitArgs>),
    /// Export the forward model's sample set and values (for the cross-checks).
    ExportSamples(ExportArgs),
    /// Cramer-Rao bounds of sigma_a and sigma_s against the sphere's curvature, for both models (and of
    /// the set of all radii with --joint).
    Sensitivity(SensitivityArgs),
    /// Which images to take: every set of a few candidate images (radii, views, light directions)
    /// ranked by the worst relative Cramer-Rao bound over a range of materials.
    Design(DesignArgs),
    /// How often the fits' intervals cover the truth: replicate observations of one material, each
    /// fitted, and per coefficient the mean score, the spread against the claimed standard errors and
    /// the coverage of the 68% and 95% intervals.
    Coverage(Box<CoverageArgs>),
    /// Reproduce the paper's experiment: render, fit both models, write its tables and figures.
    Reproduce(ReproduceArgs),
    /// Render the ground-truth image of a scene by volumetric path tracing, with standard errors.
    Render(RenderArgs),
    /// Make a render or a prediction into a photograph: an exposure, a black level, shot and read
    /// noise, clipping and quantisation (the synthetic camera).
    Photograph(PhotographArgs),
    /// Find the sphere in a camera image (its outline to a fraction of a pixel, the light from the
    /// lamp's glint or as given) and write the scene that describes it, optionally with the image
    /// cropped to the sphere and binned.
    Locate(LocateArgs),
    /// Run the jobs of a manifest (fits, renders, ... each in its own folder), resumably; one of them
    /// with --index (a task of a job array); a summary of every job (docs/batch.md).
    Batch(BatchArgs),
}

/// How an image other than OpenEXR is read (`--linear`, `--srgb`): refused unless declared.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct DecodingArgs {
    /// Read a 16-bit PNG or TIFF (or a float TIFF) as linear values, scaled to [0, 1] (a camera RAW
    /// developed linearly; docs/photographs.md).
    #[arg(long, conflicts_with = "srgb")]
    pub linear: bool,
    /// Decode a PNG or TIFF by the sRGB transfer function (approximately linear: a camera's own
    /// curve is not sRGB's).
    #[arg(long)]
    pub srgb: bool,
}

impl DecodingArgs {
    /// The decoding, with a warning on stderr for sRGB unless `quiet`.
    pub fn decoding(&self, quiet: bool) -> crate::image::Decoding {
        use crate::image::Decoding;
        if self.srgb {
            if !quiet {
                eprintln!(
                    "sssfit: warning: --srgb decodes the image by the sRGB curve; a camera's own tone \
                     curve differs from it and biases the coefficients: develop the RAW file linearly"
                );
            }
            Decoding::Srgb
        } else if self.linear {
            Decoding::Linear
        } else {
            Decoding::Refuse
        }
    }
}

/// Whether the images' exposure is known or estimated (`--exposure` of `design` and `sensitivity`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExposureRole {
    /// Calibrated images.
    Known,
    /// Estimated with the coefficients, one per image.
    Free,
}

/// A failure of a command, with the exit code it maps to.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: a malformed or missing file, an invalid value (exit code 2).
    #[error("{0}")]
    Input(String),
    /// Anything else, such as an output that cannot be written (exit code 1).
    #[error("{0}")]
    Failure(String),
}

impl CliError {
    /// The process exit code of this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failure(_) => 1,
        }
    }
}

impl From<crate::io::WriteError> for CliError {
    fn from(e: crate::io::WriteError) -> Self {
        CliError::Failure(e.to_string())
    }
}

/// The scene of a command: a TOML file, or the paper's default scene for a given radius.
#[derive(Debug, Clone, clap::Args)]
pub struct SceneArgs {
    /// The scene TOML file (docs/scene-format.md).
    #[arg(long, conflicts_with = "radius", required_unless_present = "radius")]
    pub scene: Option<PathBuf>,
    /// Use the paper's default scene with a sphere of this radius (mm) instead of a scene file.
    #[arg(long)]
    pub radius: Option<f64>,
}

impl SceneArgs {
    /// Read and validate the scene.
    pub fn load(&self) -> Result<Scene, CliError> {
        let result = match (&self.scene, self.radius) {
            (Some(path), _) => Scene::from_file(path),
            (None, Some(radius)) => Scene::paper_default(radius),
            (None, None) => unreachable!("clap requires --scene or --radius"),
        };
        result.map_err(|e| CliError::Input(e.to_string()))
    }
}

/// The material of a command: the coefficients from the command line, `eta` and `g` from the scene.
pub fn scene_material(scene: &Scene, sigma_a: f64, sigma_s: f64) -> Result<Material, CliError> {
    Material::new(sigma_a, sigma_s, scene.g, scene.eta).map_err(|e| CliError::Input(e.to_string()))
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Bssrdf(args) => bssrdf::run(&args),
        Command::Predict(args) => predict::run(&args, cli.quiet),
        Command::Fit(args) => fit::run(&args, cli.quiet),
        Command::ExportSamples(args) => export::run(&args, cli.quiet),
        Command::Sensitivity(args) => sensitivity::run(&args, cli.quiet),
        Command::Design(args) => design::run(&args, cli.quiet),
        Command::Coverage(args) => coverage::run(&args, cli.quiet),
        Command::Reproduce(args) => reproduce::run(&args, cli.quiet),
        Command::Render(args) => render::run(&args, cli.quiet),
        Command::Photograph(args) => photograph::run(&args, cli.quiet),
        Command::Locate(args) => locate::run(&args, cli.quiet),
        Command::Batch(args) => batch::run(&args, cli.quiet),
    }
}

/// The entry point of the binary: parse the arguments, run, print any error and map it to an exit code.
pub fn main() -> ExitCode {
    restore_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // A kernel pinned by the environment that cannot be used is an error before any work (the library
    // would fall back on the best one, and give other bytes than asked for).
    let checked = crate::lanes::Kernel::from_env().map_err(CliError::Input);
    match checked.and_then(|_| run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sssfit: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Let a closed pipe end the process quietly, as it does any Unix filter (`sssfit render | head`):
/// Rust's runtime ignores SIGPIPE, so the next write to stdout fails and `println!` panics. The
/// outputs are written before anything is printed, so nothing is left half-written.
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called once at the start of `main`, before any thread exists; `signal` with `SIG_DFL`
    // only resets the disposition of one signal.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
