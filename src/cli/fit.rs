//! `sssfit fit`: estimate `(sigma_a, sigma_s)` from an observed image, or from several images of one
//! material at once (a joint fit: repeated `--scene S --observed O` pairs, or a manifest).

use super::CliError;
use crate::fit::describe::{finite_or, fixed_or_none, sci_or_none};
use crate::fit::{
    CORNERS, DEFAULT_INIT, Exposure, FitError, FitOptions, FitReport, JointObservation, Mask,
    Method, NoiseModel, Observation, Offset, PathFitOptions, PathStart, Selection, fit_joint,
};
use crate::forward::{IntegratorConfig, IntegratorKind};
use crate::image::{Image, channel, preview_path, write_exr, write_png_preview};
use crate::image_model::ModelKind;
use crate::scene::Scene;
use crate::setting::{Key, gigabytes, time_limit};
use std::path::{Path, PathBuf};

/// Arguments of `sssfit fit`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// The scene TOML of an observation (docs/scene-format.md). Repeat `--scene S --observed O` for a
    /// joint fit of several observations: the n-th `--scene` goes with the n-th `--observed`.
    #[arg(long = "scene", required_unless_present_any = ["radius", "manifest"])]
    pub scenes: Vec<PathBuf>,
    /// Use the paper's default scene with a sphere of this radius (mm) instead of a scene file;
    /// repeat with `--observed` for a joint fit (the n-th `--radius` goes with the n-th `--observed`).
    #[arg(
        long = "radius",
        conflicts_with = "scenes",
        allow_negative_numbers = true
    )]
    pub radius: Vec<f64>,
    /// The observed image (OpenEXR: R, G, B, and optionally `stderr`, which weights the pixels); one per
    /// `--scene` or `--radius`.
    #[arg(long = "observed", required_unless_present = "manifest")]
    pub observed: Vec<PathBuf>,
    /// A TOML manifest of the observations of a joint fit, instead of `--scene`/`--radius` and
    /// `--observed`: one `[[observation]]` table each, with `observed`, `scene` or `radius`, and an
    /// optional `name` (paths relative to the manifest; docs/fitting.md).
    #[arg(long, conflicts_with_all = ["scenes", "radius", "observed"])]
    pub manifest: Option<PathBuf>,
    /// The model: `directional` (Frisvad et al. 2014), `dipole` (Jensen et al. 2001), or `path` (the
    /// path tracer's own paths, reweighted: no model error; docs/fitting.md).
    #[arg(long)]
    pub model: ModelKind,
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
    /// Points of incidence per pixel: a fixed rule (the quadrature's default is the error control at
    /// 1e-3, `--tolerance`; for mc and qmc, their default counts).
    #[arg(long)]
    pub samples: Option<usize>,
    /// The quadrature's error control at this relative tolerance per pixel on the value (the gradients:
    /// 10 times it); the default, at 1e-3, unless `--samples` asks for a fixed rule: met at every
    /// reference the fit re-centres on and checked at the optimum.
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Seed of the random streams of `mc`, `qmc` and of the path model's records.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `--model path`: samples per pixel of the final record (a multiple of --batches).
    #[arg(long, default_value_t = 1024)]
    pub spp: u64,
    /// `--model path`: independent batches of every record (the model's own standard errors).
    #[arg(long, default_value_t = 16)]
    pub batches: u64,
    /// `--model path`: end within about this many seconds, every record (the first included) stopping
    /// at its share of them, and report the estimate so far (not converged).
    #[arg(long, allow_negative_numbers = true)]
    pub time_limit: Option<f64>,
    /// `--model path`: the most memory one record may take, in GB.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub max_memory: f64,
    /// The path model: the largest share of each coefficient's variance that the model's own noise
    /// may have. Once the records of `--spp` samples have settled, a snapshot of the paths (their
    /// moments: memory that does not grow with the samples) with the samples that bring the share
    /// there, within `--time-limit` and at most 64 times `--spp`; 1 makes none.
    #[arg(long, default_value_t = 0.5)]
    pub model_noise_share: f64,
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
    /// Where the weights `1/var` of an observation with standard errors come from: `pooled` (the
    /// default), each pixel's variance the mean of its neighbours' `stderr^2` within 2 pixels, itself
    /// left out, so that no weight depends on its own pixel's noise (weights from a render's own
    /// standard errors bias a fit); or `observed`, each pixel's own `1/stderr^2`.
    #[arg(long, default_value = "pooled")]
    pub weights: crate::fit::Weighting,
    /// Where to write the JSON report.
    #[arg(long)]
    pub report: PathBuf,
    /// Also write the image predicted at the estimate (OpenEXR, with a PNG preview); for several
    /// observations, one per observation, `STEM-1.exr`, `STEM-2.exr`, ... in their order.
    #[arg(long)]
    pub prediction: Option<PathBuf>,
    /// The exposure, the factor between the model's radiance and the image: a positive number (known;
    /// default 1, a calibrated camera or a render), `free` (estimated per channel with the
    /// coefficients; in a joint fit one per observation, or one times each observation's `exposure`
    /// ratio where the manifest gives them), or `shared` (one for every observation)
    /// (docs/photographs.md).
    #[arg(long, default_value = "1", allow_hyphen_values = true)]
    pub exposure: String,
    /// The black level added to every pixel: a number (known; default 0), `free` (estimated per channel
    /// and observation; the background pixels off the sphere are fitted too, and measure it), or
    /// `shared`.
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    pub offset: String,
    /// The noise model of an observation without standard errors, `var = A signal + B` (shot and read
    /// noise, from the predicted signal): `estimate` (the default: from the residuals, iteratively
    /// reweighted) or `A,B`.
    #[arg(long, default_value = "estimate")]
    pub noise: String,
    /// A mask of the pixels to fit (OpenEXR or PNG of the image's size, non-zero = fit): one for every
    /// observation, or one per observation in their order (a manifest's `mask` per observation).
    #[arg(long = "mask")]
    pub masks: Vec<PathBuf>,
    /// Leave out the pixels at or above this value in any channel, and their neighbours (a glint, a
    /// clipped highlight).
    #[arg(long, allow_negative_numbers = true)]
    pub saturation: Option<f64>,
    /// How a PNG or TIFF observation is read.
    #[command(flatten)]
    pub decoding: super::DecodingArgs,
}

/// A manifest of the observations of a joint fit.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    /// The observations, in order.
    #[serde(default)]
    observation: Vec<ManifestEntry>,
}

/// One observation of a manifest.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestEntry {
    /// The name in messages and the report (default: the observed file's name).
    name: Option<String>,
    /// The scene TOML (relative to the manifest).
    scene: Option<PathBuf>,
    /// The paper's default scene with this radius (mm), instead of `scene`.
    radius: Option<f64>,
    /// The observed image (relative to the manifest).
    observed: PathBuf,
    /// Its exposure relative to the others' (bracketed shots): a free exposure is then one for all,
    /// times these ratios.
    exposure: Option<f64>,
    /// A mask of its pixels to fit (relative to the manifest).
    mask: Option<PathBuf>,
}

/// Where an observation's scene comes from.
enum SceneSource {
    File(PathBuf),
    Radius(f64),
}

/// One observation to read: its name, its scene, its image, and the manifest's exposure ratio and
/// mask.
struct Source {
    name: String,
    scene: SceneSource,
    observed: PathBuf,
    exposure: Option<f64>,
    mask: Option<PathBuf>,
}

/// The observations of the command line: `--scene`/`--radius` and `--observed` paired in order, or the
/// manifest's.
fn sources(args: &FitArgs) -> Result<Vec<Source>, CliError> {
    let default_name = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )
    };
    let Some(manifest) = &args.manifest else {
        let scenes: Vec<SceneSource> = if args.radius.is_empty() {
            args.scenes.iter().cloned().map(SceneSource::File).collect()
        } else {
            args.radius
                .iter()
                .copied()
                .map(SceneSource::Radius)
                .collect()
        };
        if scenes.len() != args.observed.len() {
            return Err(CliError::Input(format!(
                "{} scenes (--scene or --radius) but {} --observed images: give one scene per observation, in the same order",
                scenes.len(),
                args.observed.len()
            )));
        }
        return Ok(scenes
            .into_iter()
            .zip(&args.observed)
            .map(|(scene, observed)| Source {
                name: default_name(observed),
                scene,
                observed: observed.clone(),
                exposure: None,
                mask: None,
            })
            .collect());
    };
    let what = format!("manifest {}", manifest.display());
    let text = std::fs::read_to_string(manifest)
        .map_err(|e| CliError::Input(format!("cannot read {what}: {e}")))?;
    let parsed: Manifest =
        toml::from_str(&text).map_err(|e| CliError::Input(format!("{what}: {e}")))?;
    if parsed.observation.is_empty() {
        return Err(CliError::Input(format!(
            "{what} lists no observation: give one [[observation]] table per image"
        )));
    }
    let dir = manifest.parent().unwrap_or(Path::new(""));
    parsed
        .observation
        .into_iter()
        .enumerate()
        .map(|(k, e)| {
            let name = e.name.unwrap_or_else(|| default_name(&e.observed));
            let scene = match (e.scene, e.radius) {
                (Some(s), None) => SceneSource::File(dir.join(s)),
                (None, Some(r)) => SceneSource::Radius(r),
                _ => {
                    return Err(CliError::Input(format!(
                        "{what}, observation {} (`{name}`): give exactly one of `scene` and `radius`",
                        k + 1
                    )));
                }
            };
            Ok(Source {
                name,
                scene,
                observed: dir.join(e.observed),
                exposure: e.exposure,
                mask: e.mask.map(|m| dir.join(m)),
            })
        })
        .collect()
}

/// Read and check every observation and its scene; a failure names the observation.
fn read_observations(
    args: &FitArgs,
    offset: Offset,
    quiet: bool,
) -> Result<Vec<JointObservation>, CliError> {
    let sources = sources(args)?;
    let several = sources.len() > 1;
    if args.masks.len() > 1 && args.masks.len() != sources.len() {
        return Err(CliError::Input(format!(
            "{} masks (--mask) for {} observations: give one for all, or one per observation in their order",
            args.masks.len(),
            sources.len()
        )));
    }
    let decoding = args.decoding.decoding(quiet);
    let mut out = Vec::with_capacity(sources.len());
    for (k, s) in sources.into_iter().enumerate() {
        let label = |e: &dyn std::fmt::Display| {
            if several || args.manifest.is_some() {
                CliError::Input(format!("observation {} (`{}`): {e}", k + 1, s.name))
            } else {
                CliError::Input(e.to_string())
            }
        };
        let scene = match &s.scene {
            SceneSource::File(path) => Scene::from_file(path),
            SceneSource::Radius(r) => Scene::paper_default(*r),
        }
        .map_err(|e| label(&e))?;
        let mask_path = s.mask.clone().or_else(|| {
            args.masks
                .get(k.min(args.masks.len().saturating_sub(1)))
                .cloned()
        });
        let selection = Selection {
            ignore_nonfinite: args.ignore_nonfinite,
            mask: mask_path
                .map(|m| Mask::read(&m).map_err(|e| e.to_string()))
                .transpose()
                .map_err(|e| label(&e))?,
            saturation: args.saturation,
            background: offset.is_estimated(),
            decoding,
        };
        let observation =
            Observation::read_selected(&s.observed, &scene, &selection).map_err(|e| {
                // Named by the label; one observation alone keeps the library's `observation: ...`.
                if several || args.manifest.is_some() {
                    label(&e)
                } else {
                    label(&FitError::from(e))
                }
            })?;
        if observation.left_out.nonfinite > 0 && !quiet {
            eprintln!(
                "sssfit: warning: {}: {} sphere pixels with a non-finite observation were left out",
                s.name, observation.left_out.nonfinite
            );
        }
        out.push(JointObservation {
            name: s.name,
            scene,
            observation,
            exposure: s.exposure,
        });
    }
    Ok(out)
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

/// The path model's settings from the command line, checked ([`PathFitOptions::validate`]).
fn path_options(args: &FitArgs, quiet: bool) -> Result<PathFitOptions, CliError> {
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    let start: PathStart = args
        .start
        .parse()
        .map_err(|e: String| CliError::Input(format!("--start {}: {e}", args.start)))?;
    let options = PathFitOptions {
        spp: args.spp,
        batches: args.batches,
        seed: args.seed,
        time_limit: time_limit(Key("time_limit"), args.time_limit).map_err(|e| input(&e))?,
        max_bytes: gigabytes(Key("max_memory"), args.max_memory).map_err(|e| input(&e))?,
        start,
        show_progress: !quiet,
        model_noise_share: args.model_noise_share,
        ..PathFitOptions::default()
    };
    options.validate().map_err(|e| input(&e))?;
    Ok(options)
}

fn error(e: FitError) -> CliError {
    match e {
        FitError::Diverged { .. } => CliError::Failure(e.to_string()),
        _ => CliError::Input(e.to_string()),
    }
}

pub(super) fn run(args: &FitArgs, quiet: bool) -> Result<(), CliError> {
    // 1. Every input, before any work.
    let input = |e: &dyn std::fmt::Display| CliError::Input(e.to_string());
    let exposure: Exposure = args.exposure.parse().map_err(|e| input(&e))?;
    let offset: Offset = args.offset.parse().map_err(|e| input(&e))?;
    let noise: NoiseModel = args.noise.parse().map_err(|e| input(&e))?;
    if let Some(level) = args.saturation
        && !level.is_finite()
    {
        return Err(CliError::Input(format!(
            "--saturation {level}: must be a finite number"
        )));
    }
    let observations = read_observations(args, offset, quiet)?;
    let with_stderr = observations
        .iter()
        .filter(|o| o.observation.stderr.is_some())
        .count();
    if !args.unweighted && with_stderr > 0 && with_stderr < observations.len() && !quiet {
        // Weights 1/stderr^2 beside weights 1 put the images on unrelated scales.
        eprintln!(
            "sssfit: warning: {with_stderr} of {} observations have standard errors and are weighted by 1/stderr^2, the others by 1; pass --unweighted to weigh every pixel alike",
            observations.len()
        );
    }
    let path = path_options(args, quiet)?;
    let integrator =
        IntegratorConfig::chosen(args.integrator, args.samples, args.tolerance, args.seed)
            .map_err(|e| CliError::Input(e.to_string()))?;
    let options = FitOptions {
        method: args.method,
        init: args.init.unwrap_or(DEFAULT_INIT),
        extra_starts: if args.multistart {
            CORNERS.to_vec()
        } else {
            Vec::new()
        },
        integrator,
        exposure,
        offset,
        noise,
        max_iterations: args.max_iterations,
        ignore_nonfinite: args.ignore_nonfinite,
        weighted: !args.unweighted,
        weighting: args.weights,
        path,
        ..FitOptions::default()
    };
    // 2. The fit, of one observation or several (a fit of one is the joint fit of one).
    let (report, predictions) = fit_joint(&observations, args.model, &options).map_err(error)?;
    // 3. The outputs: the report, then the predictions.
    let mut json = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::Failure(format!("cannot encode the report: {e}")))?;
    json.push('\n');
    if let Some(path) = &args.prediction {
        let all = predictions.all();
        for (k, images) in all.iter().enumerate() {
            let path = if all.len() == 1 {
                path.clone()
            } else {
                numbered(path, k + 1)
            };
            write_prediction(&path, images)?;
        }
    }
    crate::io::write_bytes_atomic(&args.report, json.as_bytes())?;
    print!("{}", summary(&report));
    Ok(())
}

/// `STEM-k.EXT` beside `path`.
fn numbered(path: &Path, k: usize) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}-{k}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{k}"),
    };
    path.with_file_name(name)
}

/// Write the predicted channels (one grey, or R, G, B) as an EXR with a PNG preview.
fn write_prediction(path: &Path, images: &[Image]) -> Result<(), CliError> {
    let (r, g, b) = match images {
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
    write_png_preview(&preview_path(path), r).map_err(|e| CliError::Failure(e.to_string()))
}

/// The human-readable summary of a report (no `inf` or `NaN`: undefined numbers are said in words,
/// [`crate::fit::describe`]).
pub fn summary(report: &FitReport) -> String {
    let joint = if report.observations.len() <= 1 {
        String::new()
    } else {
        format!(" of {} observations", report.observations.len())
    };
    let rule = match report.tolerance {
        Some(t) => format!("{}, tolerance {t:e}", report.integrator),
        None => format!("{} {} samples/pixel", report.integrator, report.samples),
    };
    let mut s = format!(
        "{} fit{joint} with {} ({rule}{}), {:.2} s\n",
        report.model,
        report.method,
        match (
            report.weighted,
            report.channels.iter().any(|c| !c.noise.is_empty())
        ) {
            (true, false) => weights_text(report.weighting, ""),
            (true, true) => weights_text(report.weighting, " or a noise model"),
            (false, true) => ", weighted by a noise model".to_string(),
            (false, false) => String::new(),
        },
        report.wall_seconds
    );
    for o in &report.observations {
        s += &pixel_line(o);
    }
    for c in &report.channels {
        s += &format!(
            "  {:>6}: sigma_a = {}, sigma_s = {} mm^-1 ({})\n          E' = {:.3e}, cost {:.4e}, {} iterations ({} residual, {} Jacobian evaluations, {} phases), {}{}\n",
            c.name,
            c.estimate_text(0, 6, 2),
            c.estimate_text(1, 6, 2),
            c.correlation_text(3),
            c.e_prime,
            c.cost,
            c.iterations,
            c.residual_evaluations,
            c.jacobian_evaluations,
            c.phases,
            c.termination,
            if c.converged { "" } else { " (NOT CONVERGED)" }
        );
        s += &camera_lines(c);
        if let Some([value, gradient]) = c.estimated_error {
            // An estimate that failed (NaN counts as infinite) is said in words, not `inf`.
            let text = |e: f64| finite_or(e, "not finite (failed)", |e| format!("{e:.1e}"));
            s += &format!(
                "          quadrature's worst estimated error at the optimum: {} (value), {} (gradients)\n",
                text(value),
                text(gradient)
            );
        }
        for o in &c.observations {
            s += &format!(
                "          {}: E' = {:.3e}, cost {:.4e} over {} pixels (s^2 {:.3e}), mean residual {:+.2e}, largest {:.2e} of its maximum{}\n",
                o.name,
                o.e_prime,
                o.cost,
                o.pixels,
                o.residual_variance,
                o.mean_relative_residual,
                o.max_relative_residual,
                share_camera(o)
            );
        }
        if let Some(p) = &c.path {
            s += &format!(
                "          path model: start ({:.4e}, {:.4e}) from the {} ({:.1} s); records of {} spp, {:.3e} paths in {:.1} s ({} contributions, {:.1} MB in the last)
          standard errors from the model's own noise +- ({}, {}), from the observation's +- ({}, {}); relative ESS {:.3} at the estimate, {} standard errors from the last record's reference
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
                sci_or_none(p.model_stderr[0], 2),
                sci_or_none(p.model_stderr[1], 2),
                sci_or_none(p.observation_stderr[0], 2),
                sci_or_none(p.observation_stderr[1], 2),
                p.relative_ess,
                fixed_or_none(p.last_step_in_stderr, 2),
            );
            s += &share_line(p);
        }
    }
    s
}

/// An observation's pixels: how many are fitted (of them off the sphere), and how many are left out
/// for each reason.
fn pixel_line(o: &crate::fit::ObservationInfo) -> String {
    let l = &o.left_out;
    let reasons: Vec<String> = [
        (l.mask, "outside the mask"),
        (l.saturated, "saturated or next to a saturated pixel"),
        (l.nonfinite, "not finite"),
        (l.mirror, "copies of a fitted pixel in a mirrored render"),
    ]
    .into_iter()
    .filter(|(n, _)| *n > 0)
    .map(|(n, why)| format!("{n} {why}"))
    .collect();
    format!(
        "  pixels of {}: {} fitted{}; {}\n",
        o.name,
        o.pixels,
        if o.background > 0 {
            format!(" ({} of them off the sphere)", o.background)
        } else {
            String::new()
        },
        if reasons.is_empty() {
            "none left out".to_string()
        } else {
            format!("left out: {}", reasons.join(", "))
        }
    )
}

/// A value with its standard error in words (no `inf` or `NaN`).
fn with_stderr(value: f64, se: Option<f64>) -> String {
    match se.filter(|x| x.is_finite()) {
        Some(se) => format!("{value:.6e} +- {se:.2e}"),
        None => format!("{value:.6e} (no standard error: the data do not determine it)"),
    }
}

/// The lines of a channel's estimated exposure and offset, and of its noise models.
fn camera_lines(c: &crate::fit::ChannelFit) -> String {
    let mut parts = Vec::new();
    if let Some(k) = c.exposure {
        parts.push(format!("exposure = {}", with_stderr(k, c.stderr_exposure)));
    }
    if let Some(b) = c.offset {
        parts.push(format!("offset = {}", with_stderr(b, c.stderr_offset)));
    }
    let mut s = String::new();
    if !parts.is_empty() {
        // With a coefficient at its limit the others' standard errors hold it there.
        let conditional = match c.at_lower_limit {
            [true, false] => " (conditional on sigma_a at its limit)",
            [false, true] => " (conditional on sigma_s at its limit)",
            [true, true] => " (conditional on both coefficients at their limits)",
            [false, false] => "",
        };
        s += &format!("          {}{conditional}\n", parts.join(", "));
    }
    for n in &c.noise {
        s += &format!(
            "          noise of {}: var = a signal + b, a = {:.3e}, b = {:.3e} ({}, {} reweightings)\n",
            n.observation, n.a, n.b, n.model, n.reweightings
        );
    }
    s
}

/// An observation's own estimated exposure and offset, for its line of the summary.
fn share_camera(o: &crate::fit::ObservationFit) -> String {
    let mut s = String::new();
    if let Some(k) = o.exposure {
        s += &format!("; exposure {}", with_stderr(k, o.stderr_exposure));
    }
    if let Some(b) = o.offset {
        s += &format!("; offset {}", with_stderr(b, o.stderr_offset));
    }
    s
}

/// How the summary names the weights of observations with standard errors.
fn weights_text(weighting: crate::fit::Weighting, more: &str) -> String {
    match weighting {
        crate::fit::Weighting::Pooled => {
            format!(", weighted by 1/stderr^2 pooled over neighbours{more}")
        }
        crate::fit::Weighting::Observed => format!(", weighted by 1/stderr^2{more}"),
    }
}

/// The path model's share of the variance of each coefficient, against its target, and any snapshot.
fn share_line(p: &crate::fit::PathFitDetails) -> String {
    let snapshot = match p.snapshots.last() {
        Some(spp) => format!(" after a snapshot of {spp} spp"),
        None => String::new(),
    };
    let note = p
        .snapshot_note
        .as_ref()
        .map_or(String::new(), |n| format!(" ({n})"));
    format!(
        "          the model's share of the variance: ({}, {}){snapshot}, target at most {}{note}\n",
        fixed_or_none(p.variance_share[0], 2),
        fixed_or_none(p.variance_share[1], 2),
        p.model_noise_share
    )
}
