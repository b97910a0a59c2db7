//! The paper's experiment, reproduced on sssfit's own ground truth: spheres of radius 1, 5, 10 and
//! 100 mm rendered by the path tracer, fitted with both models, and reported as the paper's tables and
//! figures; and beside them, a third table: the fits with the path model, which has no model error.
//!
//! The paper states the ground truth as `sigma_a = 0.01, sigma_s = 0.3` mm^-1 in its text and as
//! `sigma_a = 0.001` in its tables; both are run. Observations are rendered once and cached under the
//! output folder, keyed by a hash of the scene, the coefficients, the sample count and seed, and the
//! renderer's source code.

use crate::fit::{ChannelFit, FitError, FitOptions, Method, Observation, PathFitOptions, fit};
use crate::forward::IntegratorConfig;
use crate::image::{Image, channel, write_exr};
use crate::image_model::ModelKind;
use crate::material::Material;
use crate::plot::{GridScale, LinePlot, Series, write_image_grid, write_line_plot};
use crate::progress::Progress;
use crate::render::{RenderSettings, Renderer};
use crate::scene::Scene;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The paper's estimates (Table 2, directional dipole; Table 3, classic dipole) for the ground truth
/// `sigma_a = 0.001`, `sigma_s = 0.3` mm^-1: `(radius, sigma_a, sigma_s)`.
pub const PAPER_TABLE2: [(f64, f64, f64); 4] = [
    (1.0, 0.2895, 0.0),
    (5.0, 0.0, 0.4171),
    (10.0, 0.0025, 0.3383),
    (100.0, 0.0064, 0.1023),
];
/// See [`PAPER_TABLE2`].
pub const PAPER_TABLE3: [(f64, f64, f64); 4] = [
    (1.0, 0.0, 0.2938),
    (5.0, 0.0088, 0.1066),
    (10.0, 0.0336, 0.0777),
    (100.0, 0.0199, 0.0038),
];

/// A reproduction that cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    /// A scene or material of the experiment is invalid (cannot happen with the built-in settings).
    #[error("invalid setting: {0}")]
    Setting(String),
    /// The renderer refused a setting.
    #[error(transparent)]
    Render(#[from] crate::render::RenderError),
    /// A fit failed.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// An output could not be written.
    #[error("{0}")]
    Output(String),
}

/// The settings of a reproduction.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceSettings {
    /// The radii (mm).
    pub radii: Vec<f64>,
    /// The ground truths `(sigma_a, sigma_s)` (mm^-1).
    pub truths: Vec<[f64; 2]>,
    /// Image width and height (pixels).
    pub size: usize,
    /// Renderer samples per pixel, per radius (the same order as `radii`).
    pub spp: Vec<u64>,
    /// Renderer batches.
    pub batches: u64,
    /// Renderer seed.
    pub seed: u64,
    /// The forward model's integrator for the fits.
    pub integrator: IntegratorConfig,
    /// Weight the fits by the renderer's standard errors; `false` (the default) fits the paper's plain
    /// squared error, Eq. 6.
    pub weighted: bool,
    /// The path model's settings (its records use their own streams, never the observation's).
    pub path: PathFitOptions,
}

impl ReproduceSettings {
    /// Publication quality: 128 x 128 pixels, as the paper's default scene.
    pub fn full() -> Self {
        Self {
            radii: vec![1.0, 5.0, 10.0, 100.0],
            truths: vec![[0.001, 0.3], [0.01, 0.3]],
            size: 128,
            // About 1.4% median per-pixel standard error at every radius (docs/benchmarks.md, reference
            // renderer), in about 15 minutes for the four renders (one per radius, making both ground
            // truths' observations) on 2 cores (docs/benchmarks.md).
            spp: vec![4096, 4096, 4096, 4096],
            batches: 16,
            seed: 1,
            // The fixed rule of 256 points the tables of docs/results.md were made with (the default is
            // now the error control at a tolerance, docs/forward-model.md).
            integrator: IntegratorConfig::of(crate::forward::IntegratorKind::Quadrature, 256),
            weighted: false,
            // 128 x 128 pixels at 1024 samples take up to 3 GB at R = 100 mm, sigma_a = 0.001.
            // No snapshot (a model share of 1): at this size a snapshot to the fit's default share of
            // 0.5 costs up to 64 records of 1024 samples per path fit, several renders' worth each
            // (measured: the fits of one case over 11 minutes, docs/benchmarks.md), so Table 4's
            // intervals hold the records' noise; `--model-noise-share` asks for narrower ones.
            path: PathFitOptions {
                spp: 1024,
                max_bytes: 8 << 30,
                model_noise_share: 1.0,
                ..PathFitOptions::default()
            },
        }
    }

    /// A quick run: 32 x 32 pixels and few samples (under two minutes), for CI and a first look.
    pub fn quick() -> Self {
        Self {
            size: 32,
            spp: vec![128, 128, 128, 128],
            batches: 16,
            path: PathFitOptions {
                spp: 128,
                ..PathFitOptions::default()
            },
            ..Self::full()
        }
    }

    fn scene(&self, radius: f64) -> Result<Scene, ReproduceError> {
        let mut scene =
            Scene::paper_default(radius).map_err(|e| ReproduceError::Setting(e.to_string()))?;
        scene.camera.width = self.size;
        scene.camera.height = self.size;
        Ok(scene)
    }
}

/// The forward models of a reproduction, in the order of the tables: the directional dipole (the
/// paper's Table 2), the classic dipole (Table 3) and the path model.
pub const MODELS: [ModelKind; 3] = ModelKind::ALL;

/// One case: a ground truth at one radius, its observation and the fits of the three models.
#[derive(Debug, Clone)]
pub struct Case {
    /// The ground truth `(sigma_a, sigma_s)`.
    pub truth: [f64; 2],
    /// The radius (mm).
    pub radius: f64,
    /// The rendered observation.
    pub observed: Image,
    /// Its standard errors.
    pub stderr: Vec<f64>,
    /// Whether the observation came from the cache.
    pub cached: bool,
    /// The render time (s; 0 when cached).
    pub render_seconds: f64,
    /// The fits, in the order of [`MODELS`].
    pub fits: [ChannelFit; 3],
    /// The predictions at the estimates, in the same order.
    pub predictions: [Image; 3],
    /// Whether the fits were weighted by the standard errors.
    pub weighted: bool,
}

/// FNV-1a over a string: a stable cache key.
fn fnv(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Where a case's observation comes from: a render of its own ground truth, which may carry the image
/// of a second ground truth that differs from it in `sigma_a` only (a higher one, reweighted from the
/// same paths: [`RenderSettings::reweight_sigma_a`]), or that second image.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// Rendered alone.
    Alone,
    /// Rendered, with the image of this ground truth reweighted from its paths.
    Carries([f64; 2]),
    /// Reweighted from the paths of the render of this ground truth.
    CarriedBy([f64; 2]),
}

/// The source of `truth`'s observation among `truths`: the ground truths of one `sigma_s`, in
/// increasing `sigma_a`, go in pairs, the first of each pair carrying the second (so every weight
/// `exp(-(sigma_a' - sigma_a) l)` is at most 1). The paper's two truths at each radius are one pair:
/// one render instead of two, at about the same standard errors (docs/benchmarks.md, "Two
/// absorptions from one set of paths").
fn source(truths: &[[f64; 2]], truth: [f64; 2]) -> Source {
    let mut group: Vec<[f64; 2]> = truths
        .iter()
        .copied()
        .filter(|t| t[1] == truth[1])
        .collect();
    group.sort_by(|a, b| a[0].total_cmp(&b[0]));
    group.dedup();
    let k = group
        .iter()
        .position(|&t| t == truth)
        .expect("truth among truths");
    match (k % 2, group.get(k ^ 1)) {
        (0, Some(&other)) => Source::Carries(other),
        (1, Some(&other)) => Source::CarriedBy(other),
        _ => Source::Alone,
    }
}

/// The cache key of the observation of `scene` at `truth` (`from`: the ground truth whose paths it
/// was reweighted from).
fn cache_key(
    scene: &Scene,
    truth: [f64; 2],
    render: &RenderSettings,
    from: Option<[f64; 2]>,
) -> String {
    let reweighted = from.map_or(String::new(), |f| {
        format!("\nreweighted from sigma_a={:?}", f[0])
    });
    format!(
        "{}\nsigma_a={:?} sigma_s={:?} spp={} batches={} seed={} jitter={}\nrenderer={} version={}{reweighted}",
        scene.to_toml(),
        truth[0],
        truth[1],
        render.spp,
        render.batches,
        render.seed,
        render.jitter,
        env!("SSSFIT_RENDER_HASH"),
        env!("CARGO_PKG_VERSION")
    )
}

/// Write an observation and its cache key beside it.
fn write_observation(
    path: &Path,
    key: &str,
    scene: &Scene,
    values: &[f64],
    stderr: &[f64],
) -> Result<(), ReproduceError> {
    write_exr(
        path,
        scene.camera.width,
        scene.camera.height,
        &[
            (channel::R, values),
            (channel::G, values),
            (channel::B, values),
            (channel::STDERR, stderr),
        ],
    )
    .map_err(|e| ReproduceError::Output(e.to_string()))?;
    crate::io::write_bytes_atomic(&path.with_extension("key.txt"), key.as_bytes())
        .map_err(|e| ReproduceError::Output(e.to_string()))
}

/// Render (or load from the cache) the observation of `scene` at `truth`, made as `source` says: a
/// render that carries a second truth writes that truth's observation too. Returns its path, whether
/// it was in the cache, and the render's time (s; 0 when cached).
fn observation(
    cache: &Path,
    scene: &Scene,
    truth: [f64; 2],
    source: Source,
    render: &RenderSettings,
    quiet: bool,
) -> Result<(PathBuf, bool, f64), ReproduceError> {
    let file = |key: &str| cache.join(format!("render-{:016x}.exr", fnv(key)));
    // The render that makes this observation: of `truth` itself, or of the truth that carries it.
    let (rendered_truth, carried) = match source {
        Source::Alone => (truth, None),
        Source::Carries(other) => (truth, Some(other)),
        Source::CarriedBy(other) => (other, Some(truth)),
    };
    let key = cache_key(scene, rendered_truth, render, None);
    let carried_key = carried.map(|c| cache_key(scene, c, render, Some(rendered_truth)));
    let (path, carried_path) = (file(&key), carried_key.as_deref().map(file));
    let wanted = match (source, &carried_path) {
        (Source::CarriedBy(_), Some(p)) => p.clone(),
        _ => path.clone(),
    };
    if path.exists() && carried_path.as_ref().is_none_or(|p| p.exists()) {
        return Ok((wanted, true, 0.0));
    }
    let material = Material::new(rendered_truth[0], rendered_truth[1], scene.g, scene.eta)
        .map_err(|e| ReproduceError::Setting(e.to_string()))?;
    let start = Instant::now();
    let settings = RenderSettings {
        reweight_sigma_a: carried.map(|c| c[0]),
        ..*render
    };
    let rendered = Renderer::new(scene, &material)?.render(&settings, quiet)?;
    write_observation(
        &path,
        &key,
        scene,
        &rendered.radiance.values,
        &rendered.stderr,
    )?;
    if let (Some(k), Some(p), Some((image, stderr))) =
        (&carried_key, &carried_path, &rendered.reweighted)
    {
        write_observation(p, k, scene, &image.values, stderr)?;
    }
    Ok((wanted, false, start.elapsed().as_secs_f64()))
}

/// How a case's observation was made, for its line on stderr.
fn made_by(source: Source, cached: bool, seconds: f64) -> String {
    let rendered = format!("rendered in {seconds:.1} s");
    match source {
        // Its carrier was rendered (and timed) first, unless the cache had lost this one.
        Source::CarriedBy(from) if cached => {
            format!(
                "reweighted from the paths of truth ({}, {})",
                from[0], from[1]
            )
        }
        Source::CarriedBy(from) => format!(
            "reweighted from the paths of truth ({}, {}), {rendered}",
            from[0], from[1]
        ),
        _ if cached => "cached".to_string(),
        Source::Carries(other) => format!(
            "{rendered}, with truth ({}, {}) reweighted from its paths",
            other[0], other[1]
        ),
        Source::Alone => rendered,
    }
}

/// Run every case (render or load, then fit the three models with lm).
pub fn run_cases(
    out: &Path,
    settings: &ReproduceSettings,
    quiet: bool,
) -> Result<Vec<Case>, ReproduceError> {
    let cache = out.join("cache");
    std::fs::create_dir_all(&cache)
        .map_err(|e| ReproduceError::Output(format!("cannot create {}: {e}", cache.display())))?;
    let mut cases = Vec::new();
    let total = (settings.truths.len() * settings.radii.len()) as u64;
    let progress = Progress::new(total, "cases", quiet);
    for &truth in &settings.truths {
        for (k, &radius) in settings.radii.iter().enumerate() {
            let scene = settings.scene(radius)?;
            let render = RenderSettings {
                spp: settings.spp[k.min(settings.spp.len() - 1)],
                batches: settings.batches,
                seed: settings.seed,
                ..RenderSettings::default()
            };
            let source = source(&settings.truths, truth);
            let (path, cached, render_seconds) =
                observation(&cache, &scene, truth, source, &render, true)?;
            let obs = Observation::read(&path, &scene, false).map_err(FitError::from)?;
            let options = FitOptions {
                method: Method::Lm,
                integrator: settings.integrator,
                weighted: settings.weighted,
                path: PathFitOptions {
                    seed: settings.seed,
                    ..settings.path
                },
                ..FitOptions::default()
            };
            let mut fits = Vec::new();
            let mut predictions = Vec::new();
            let made = made_by(source, cached, render_seconds);
            progress.println(&format!(
                "R = {radius} mm, truth ({}, {}): {made}",
                truth[0], truth[1]
            ));
            for model in MODELS {
                let (report, predicted) = fit(&scene, model, &obs, &options)?;
                let channel = &report.channels[0];
                progress.println(&format!(
                    "R = {radius} mm, truth ({}, {}): {} fit in {:.1} s",
                    truth[0],
                    truth[1],
                    model.name(),
                    channel.wall_seconds
                ));
                predictions.extend(predicted.of(0));
                fits.push(channel.clone());
            }
            let observed = Image {
                width: scene.camera.width,
                height: scene.camera.height,
                values: obs.channels[0].values.clone(),
                mask: scene.object_mask(),
            };
            progress.println(&format!(
                "R = {radius} mm, truth ({}, {}): directional ({:.4e}, {:.4e}), dipole ({:.4e}, {:.4e}), path ({:.4e}, {:.4e})",
                truth[0],
                truth[1],
                fits[0].sigma_a,
                fits[0].sigma_s,
                fits[1].sigma_a,
                fits[1].sigma_s,
                fits[2].sigma_a,
                fits[2].sigma_s
            ));
            progress.inc(1);
            let fits: [ChannelFit; 3] = fits.try_into().expect("three models");
            let predictions: [Image; 3] = predictions.try_into().expect("three models");
            cases.push(Case {
                truth,
                radius,
                observed,
                stderr: obs.stderr.unwrap_or_default(),
                cached,
                render_seconds,
                fits,
                predictions,
                weighted: settings.weighted,
            });
        }
    }
    progress.finish();
    Ok(cases)
}

/// The paper's estimate for model `model` (of [`MODELS`]) at `radius`: its Tables 2 and 3 have the
/// two dipoles at the ground truth `(0.001, 0.3)`; it has no path model.
fn paper_value(model: usize, truth: [f64; 2], radius: f64) -> Option<(f64, f64)> {
    if truth != [0.001, 0.3] {
        return None;
    }
    let table = match MODELS[model] {
        ModelKind::Directional => &PAPER_TABLE2,
        ModelKind::Dipole => &PAPER_TABLE3,
        ModelKind::Path => return None,
    };
    table.iter().find(|r| r.0 == radius).map(|r| (r.1, r.2))
}

/// What every table says of its intervals (`crate::fit::interval`).
const INTERVALS: &str = "Every estimate has an interval or a bound: `+- se` is the standard error, the quadratic 95% interval `sigma exp(+- 1.96 se / sigma)`; where the cost is not quadratic (no standard error, or a wide one) the 95% profile-likelihood interval is given instead (`95% in [a, b]`, or `below b` / `above a` where a side reaches the range's limit); a coefficient at its lower limit has a one-sided 95% upper bound (`95% below b`), the other's standard error is conditional on it.\n\n";

/// The Markdown table of one model's fits (the paper's Table 2 for the directional dipole, Table 3 for
/// the classic dipole, and the path model's), both ground truths. A coefficient at its lower limit is
/// said in words, with the other's standard error conditional on it ([`crate::fit::describe`]).
pub fn table(cases: &[Case], model: usize) -> String {
    let name = MODELS[model];
    let weighting = if cases.iter().any(|c| c.weighted) {
        "weighted by the renderer's standard errors"
    } else {
        "the paper's unweighted squared error, Eq. 6"
    };
    let errors = if MODELS[model] == ModelKind::Path {
        "standard errors with the path model's own noise, from its records' batches"
    } else {
        "standard errors from s^2 (J^T J)^-1"
    };
    let mut s = format!("Estimates with the {name} model (lm, {weighting}; {errors}).\n\n");
    s += INTERVALS;
    s += "| truth sigma_a | truth sigma_s | R (mm) | sigma_a | rel. error | sigma_s | rel. error | paper sigma_a | paper sigma_s | E' | iterations | fit time (s) | termination |\n";
    s += "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for c in cases {
        let f = &c.fits[model];
        let paper = paper_value(model, c.truth, c.radius)
            .map_or(("-".into(), "-".into()), |(a, b)| {
                (format!("{a:.4}"), format!("{b:.4}"))
            });
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:+.2e} | {} | {:+.2e} | {} | {} | {:.2e} | {} | {:.1} | {}{} |",
            c.truth[0],
            c.truth[1],
            c.radius,
            f.estimate_text(0, 4, 1),
            f.sigma_a / c.truth[0] - 1.0,
            f.estimate_text(1, 4, 1),
            f.sigma_s / c.truth[1] - 1.0,
            paper.0,
            paper.1,
            f.e_prime,
            f.iterations,
            f.wall_seconds,
            f.termination,
            if f.converged { "" } else { " (not converged)" }
        );
    }
    s
}

/// A number of a CSV row, or an empty field where it is undefined (as the paper's missing values).
fn finite_or_empty(x: f64) -> String {
    if x.is_finite() {
        x.to_string()
    } else {
        String::new()
    }
}

/// The rows of a table as CSV; undefined standard errors and correlations are empty fields.
fn csv(cases: &[Case], model: usize) -> String {
    let mut s = String::from(
        "truth_sigma_a,truth_sigma_s,radius_mm,sigma_a,stderr_sigma_a,sigma_s,stderr_sigma_s,correlation,relative_error_sigma_a,relative_error_sigma_s,paper_sigma_a,paper_sigma_s,e_prime,cost,iterations,residual_evaluations,jacobian_evaluations,interval_sigma_a,lower_sigma_a,upper_sigma_a,interval_sigma_s,lower_sigma_s,upper_sigma_s,wall_seconds,converged\n",
    );
    for c in cases {
        let f = &c.fits[model];
        let paper = paper_value(model, c.truth, c.radius)
            .map_or((String::new(), String::new()), |(a, b)| {
                (a.to_string(), b.to_string())
            });
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.truth[0],
            c.truth[1],
            c.radius,
            f.sigma_a,
            finite_or_empty(f.stderr_sigma_a),
            f.sigma_s,
            finite_or_empty(f.stderr_sigma_s),
            finite_or_empty(f.correlation),
            f.sigma_a / c.truth[0] - 1.0,
            f.sigma_s / c.truth[1] - 1.0,
            paper.0,
            paper.1,
            f.e_prime,
            f.cost,
            f.iterations,
            f.residual_evaluations,
            f.jacobian_evaluations,
            interval_fields(&f.intervals[0]),
            interval_fields(&f.intervals[1]),
            f.wall_seconds,
            f.converged,
        );
    }
    s
}

/// An interval as three CSV fields: its kind, its lower and its upper end (empty where open).
fn interval_fields(i: &crate::fit::interval::Interval) -> String {
    let end = |x: Option<f64>| x.map_or(String::new(), |x| x.to_string());
    let kind = match i.kind {
        crate::fit::interval::IntervalKind::Quadratic => "quadratic",
        crate::fit::interval::IntervalKind::Profile => "profile",
        crate::fit::interval::IntervalKind::UpperBound => "upper_bound",
    };
    format!("{kind},{},{}", end(i.lower), end(i.upper))
}

/// The polar angle (degrees, from the light axis toward the camera) of the points seen by the pixels of
/// the row nearest the plane of light and camera, with their columns.
fn profile_row(scene: &Scene) -> Vec<(usize, f64)> {
    let (w_l, _) = scene
        .directional_light()
        .expect("the paper's scene has a directional light");
    let e = (scene.camera.back - scene.camera.back.dot(w_l) * w_l).normalize();
    let row = scene.camera.height / 2 - 1;
    (0..scene.camera.width)
        .filter_map(|j| {
            scene
                .pixel_view(row, j)
                .map(|v| (row * scene.camera.width + j, v))
        })
        .map(|(k, v)| {
            let x = v.xo - scene.body.origin();
            (k, x.dot(e).atan2(x.dot(w_l)).to_degrees())
        })
        .collect()
}

fn tag(truth: [f64; 2]) -> String {
    if truth == [0.001, 0.3] {
        String::new()
    } else {
        format!("_sigma_a_{}", truth[0])
    }
}

/// Write the tables, figures and summary of the cases into `out`; returns the names of the files
/// written, in order:
///
/// 1. The three tables, as Markdown, CSV and JSON (`write_tables`).
/// 2. Fig. 3, the profiles of each radius (`write_profiles`).
/// 3. Figs. 4 and 5 of each ground truth: the images (`write_images`) and the error maps
///    (`write_error_maps`).
/// 4. The summary, which links every file above (`write_summary`).
pub fn write_results(
    out: &Path,
    settings: &ReproduceSettings,
    cases: &[Case],
    wall: Duration,
    quick: bool,
) -> Result<Vec<String>, ReproduceError> {
    // 1. The tables.
    let mut files = write_tables(out, cases)?;
    // 2. Fig. 3.
    files.extend(write_profiles(out, settings, cases)?);
    // 3. Figs. 4 and 5, per ground truth.
    for truth in &settings.truths {
        let row: Vec<&Case> = settings
            .radii
            .iter()
            .filter_map(|r| cases.iter().find(|c| c.radius == *r && c.truth == *truth))
            .collect();
        let columns: Vec<String> = row.iter().map(|c| format!("R = {} mm", c.radius)).collect();
        files.push(write_images(out, *truth, &row, &columns)?);
        files.push(write_error_maps(out, *truth, &row, &columns)?);
    }
    // 4. The summary.
    files.push(write_summary(out, settings, cases, wall, quick, &files)?);
    Ok(files)
}

/// Write `text` to the file `name` of `out` (atomically).
fn write_text(out: &Path, name: &str, text: &str) -> Result<(), ReproduceError> {
    crate::io::write_bytes_atomic(&out.join(name), text.as_bytes())
        .map_err(|e| ReproduceError::Output(e.to_string()))
}

/// A figure that could not be written, as an output error.
fn figure_error(e: crate::image::ImageError) -> ReproduceError {
    ReproduceError::Output(e.to_string())
}

/// Write each model's table (`table2` for the directional dipole, `table3` for the classic dipole,
/// `table_path` for the path model) as Markdown ([`table`]), CSV ([`csv`]) and JSON (the truth, the
/// radius and the fit of each case); returns the names of the files.
fn write_tables(out: &Path, cases: &[Case]) -> Result<Vec<String>, ReproduceError> {
    let mut files = Vec::new();
    for (model, stem) in [(0, "table2"), (1, "table3"), (2, "table_path")] {
        write_text(out, &format!("{stem}.md"), &table(cases, model))?;
        write_text(out, &format!("{stem}.csv"), &csv(cases, model))?;
        let rows: Vec<_> = cases
            .iter()
            .map(
                |c| serde_json::json!({"truth": c.truth, "radius": c.radius, "fit": c.fits[model]}),
            )
            .collect();
        write_text(
            out,
            &format!("{stem}.json"),
            &(serde_json::to_string_pretty(&rows).expect("plain JSON") + "\n"),
        )?;
        files.extend([
            format!("{stem}.md"),
            format!("{stem}.csv"),
            format!("{stem}.json"),
        ]);
    }
    Ok(files)
}

/// Fig. 3: for each radius, the pixel values along the row in the plane of light and camera
/// ([`profile_row`]), observed and fitted, for every ground truth ([`profile_series`]); returns the
/// names of the files.
fn write_profiles(
    out: &Path,
    settings: &ReproduceSettings,
    cases: &[Case],
) -> Result<Vec<String>, ReproduceError> {
    let mut files = Vec::new();
    for &radius in &settings.radii {
        let scene = settings.scene(radius)?;
        let row = profile_row(&scene);
        let mut plot = LinePlot::new(
            format!("Pixel values along the great circle of light and camera, R = {radius} mm"),
            "polar angle from the light (degrees)",
            "radiance",
        );
        for (t, truth) in settings.truths.iter().enumerate() {
            let Some(c) = cases
                .iter()
                .find(|c| c.radius == radius && c.truth == *truth)
            else {
                continue;
            };
            plot.series.extend(profile_series(c, t, &row));
        }
        let name = format!("fig3_profiles_R{radius}.png");
        write_line_plot(&out.join(&name), &plot).map_err(figure_error)?;
        files.push(name);
    }
    Ok(files)
}

/// The colours of Fig. 3's series, by model ([`PALETTE`](crate::plot::PALETTE) indices): the
/// observation black, the directional dipole blue, the classic dipole vermillion, the path model green.
const PROFILE_COLORS: [usize; 4] = [6, 0, 1, 2];

/// The four series of one case in Fig. 3, along the pixels `row` (`(pixel, polar angle)`): the
/// observation (with markers) and the directional, dipole and path fits, each in its model's colour
/// ([`PROFILE_COLORS`]); the `t`-th ground truth's drawn solid with filled markers for even `t`,
/// dashed with open markers for odd `t`, so that every curve of the plot is told apart.
fn profile_series(c: &Case, t: usize, row: &[(usize, f64)]) -> [Series; 4] {
    let sigma_a = c.truth[0];
    let values = |image: &Image| row.iter().map(|&(k, a)| (a, image.values[k])).collect();
    let series = |label: &str, points, kind: usize| Series {
        markers: kind == 0,
        dashed: t % 2 == 1,
        hollow: t % 2 == 1,
        ..Series::new(
            format!("{label}, sigma_a = {sigma_a}"),
            points,
            PROFILE_COLORS[kind],
        )
    };
    [
        series("observed", values(&c.observed), 0),
        series("directional fit", values(&c.predictions[0]), 1),
        series("dipole fit", values(&c.predictions[1]), 2),
        series("path fit", values(&c.predictions[2]), 3),
    ]
}

/// Fig. 4 of the ground truth `truth`: the observed and regenerated images of the cases `row` (one
/// column per radius, labelled `columns`), each column on the grey scale of its observation; returns
/// the name of the file.
fn write_images(
    out: &Path,
    truth: [f64; 2],
    row: &[&Case],
    columns: &[String],
) -> Result<String, ReproduceError> {
    let rows = vec![
        (
            "observed".to_string(),
            row.iter().map(|c| &c.observed).collect(),
        ),
        (
            "directional".to_string(),
            row.iter().map(|c| &c.predictions[0]).collect(),
        ),
        (
            "dipole".to_string(),
            row.iter().map(|c| &c.predictions[1]).collect(),
        ),
        (
            "path".to_string(),
            row.iter().map(|c| &c.predictions[2]).collect(),
        ),
    ];
    let name = format!("fig4_images{}.png", tag(truth));
    write_image_grid(
        &out.join(&name),
        &format!(
            "Observed and regenerated images, truth ({}, {}) mm^-1",
            truth[0], truth[1]
        ),
        columns,
        &rows,
        GridScale::GreyPerColumn,
        "",
    )
    .map_err(figure_error)?;
    Ok(name)
}

/// The quantile of an observation's sphere pixels that Fig. 5 divides its errors by, and the quantile
/// of all its maps' errors at which its colour scale tops out: robust scales, which a firefly of a
/// render (one pixel of R = 1 mm had an error twice the image's maximum) does not set.
const ERROR_QUANTILE: f64 = 0.99;

/// Fig. 5 of the ground truth `truth`: the maps `|observed - regenerated| / q99(observed)` of each
/// model for the cases `row` (one column per radius, labelled `columns`), `q99` the
/// [`ERROR_QUANTILE`] of the observed sphere pixels, on one shared colour scale that ends at the
/// [`ERROR_QUANTILE`] of every map's pixels (larger errors take the top colour; the bar names the
/// scale and the largest error); returns the name of the file.
fn write_error_maps(
    out: &Path,
    truth: [f64; 2],
    row: &[&Case],
    columns: &[String],
) -> Result<String, ReproduceError> {
    let error_maps: Vec<[Image; 3]> = row
        .iter()
        .map(|c| {
            let scale = c.observed.quantile(ERROR_QUANTILE).max(f64::MIN_POSITIVE);
            [0, 1, 2].map(|m| Image {
                values: c
                    .observed
                    .values
                    .iter()
                    .zip(&c.predictions[m].values)
                    .map(|(o, p)| (o - p).abs() / scale)
                    .collect(),
                ..c.observed.clone()
            })
        })
        .collect();
    let all: Vec<f64> = error_maps
        .iter()
        .flatten()
        .flat_map(Image::masked)
        .collect();
    let largest = all.iter().copied().fold(0.0, f64::max);
    let shared = crate::image::quantile(all, ERROR_QUANTILE).max(f64::MIN_POSITIVE);
    let rows = ["directional", "dipole", "path"]
        .iter()
        .enumerate()
        .map(|(m, name)| (name.to_string(), error_maps.iter().map(|e| &e[m]).collect()))
        .collect::<Vec<_>>();
    let name = format!("fig5_error_maps{}.png", tag(truth));
    write_image_grid(
        &out.join(&name),
        &format!(
            "|observed - regenerated| / 99th pct. of observed, truth ({}, {}) mm^-1 (largest {largest:.2})",
            truth[0], truth[1]
        ),
        columns,
        &rows,
        GridScale::Shared(shared),
        "to 99th pct.",
    )
    .map_err(figure_error)?;
    Ok(name)
}

/// The summary `summary.md`: the mode and settings of the run with its wall time `wall`, the ground
/// truths, the three tables, and links to the other `files`; returns its name.
fn write_summary(
    out: &Path,
    settings: &ReproduceSettings,
    cases: &[Case],
    wall: Duration,
    quick: bool,
    files: &[String],
) -> Result<String, ReproduceError> {
    let mut s = String::from("# Reproduction of the paper's experiment\n\n");
    let _ = writeln!(
        s,
        "Mode: {} ({} x {} pixels, renderer {:?} samples per pixel in {} batches, seed {}; fits: lm, {}, {} {} points per pixel; the path model's last record {} samples per pixel). Wall time {:.1} s.\n",
        if quick { "quick" } else { "full" },
        settings.size,
        settings.size,
        settings.spp,
        settings.batches,
        settings.seed,
        if settings.weighted {
            "weighted by 1/stderr^2"
        } else {
            "unweighted (Eq. 6)"
        },
        settings.integrator.kind,
        settings.integrator.samples,
        settings.path.spp,
        wall.as_secs_f64()
    );
    s += "Ground truths: sigma_s = 0.3 mm^-1 with sigma_a = 0.001 (the paper's tables) and 0.01 (its text); eta = 1.33, g = 0; the paper's default scene (light +z, orthographic camera at 45 degrees, extent 2.2 R).\n\n";
    s += "## Directional dipole (the paper's Table 2)\n\n";
    s += &table(cases, 0);
    s += "\n## Classic dipole (the paper's Table 3)\n\n";
    s += &table(cases, 1);
    s += "\n## The path model (no model error)\n\n";
    s += &table(cases, 2);
    s += "\n## Files\n\n";
    for f in files {
        let _ = writeln!(s, "- [{f}]({f})");
    }
    s += "\nRendered observations are cached in `cache/` (keyed by scene, coefficients, samples, seed and renderer code); delete it to render again.\n";
    let name = "summary.md";
    write_text(out, name, &s)?;
    Ok(name.into())
}

#[cfg(test)]
mod tests {
    use super::{Source, source};

    /// The truths of one `sigma_s` pair up in increasing `sigma_a`, the lower carrying the higher; an
    /// odd one out, or a truth alone in its `sigma_s`, is rendered alone.
    #[test]
    fn truths_pair_up_by_sigma_s_in_increasing_sigma_a() {
        let truths = [[0.01, 0.3], [0.001, 0.3], [0.1, 0.3], [0.02, 1.0]];
        assert_eq!(source(&truths, [0.001, 0.3]), Source::Carries([0.01, 0.3]));
        assert_eq!(
            source(&truths, [0.01, 0.3]),
            Source::CarriedBy([0.001, 0.3])
        );
        assert_eq!(source(&truths, [0.1, 0.3]), Source::Alone);
        assert_eq!(source(&truths, [0.02, 1.0]), Source::Alone);
    }
}
