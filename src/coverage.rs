//! The coverage of the fits' intervals: many replicate observations of one truth, each fitted, and how
//! often the interval `estimate +- k stderr` holds the truth (`sssfit coverage`).
//!
//! A fit's standard errors are a claim: that the estimate would scatter by that much over repeated
//! observations. This module tests the claim by repeating the observation. For the dipoles a replicate
//! is the image the same forward model predicts at the truth, `L_i`, with Gaussian noise of a given
//! relative level on every pixel, `y_i = L_i (1 + noise z_i)`, and the standard errors
//! `noise L_i` of the truth (not of the draw: the weights must not depend on it). For the path model it
//! is an independent render of the truth, with the standard errors of its batches, as `sssfit render`
//! writes it, and every fit records its own paths with its own seed.
//!
//! With a camera ([`CoverageSettings::camera`]) every replicate is a photograph instead: the noise-free
//! prediction (dipoles) or the render (path model) through the synthetic camera ([`Camera`]: exposure,
//! black level, shot and read noise, a seed per replicate), without standard errors, fitted as a
//! photograph is (the exposure and the black level free, the background pixels fitted, the noise model
//! estimated from the residuals): the coverage of the intervals a photograph's fit reports.
//!
//! The intervals of a fit are quadratic in `ln sigma` (the fit's parameters), so each replicate is
//! scored by `z = (ln estimate - ln truth) / se_log` with `se_log = stderr / estimate`; the 68% interval
//! covers the truth where `|z| <= 1`, the 95% one where `|z| <= 1.959964`. A replicate without a finite
//! standard error covers nothing, and is counted separately. Honest standard errors give a mean `z`
//! near 0, a spread of `ln estimate` equal to the mean claimed `se_log`, and the nominal coverage.
//!
//! | item | what |
//! |---|---|
//! | [`CoverageSettings`] | the truth, the model, the replicates and their noise, the fit's options |
//! | [`Replicate`] | one replicate's estimates, standard errors and scores |
//! | [`Summary`] | per coefficient: mean `z`, spread over claim, coverage with Wilson intervals, bias |
//! | [`study`] | the whole study, replicate after replicate |

use crate::camera::Camera;
use crate::fit::{Exposure, FitError, FitOptions, Observation, Offset, Selection};
use crate::forward::{BssrdfImage, ForwardError};
use crate::image::ExrImage;
use crate::image_model::{ImageModel, ModelKind};
use crate::material::{Material, MaterialError};
use crate::models::BssrdfKind;
use crate::render::{RenderError, RenderSettings, Renderer};
use crate::scene::Scene;
use crate::setting::{Front, Key, Message, SettingError, positive};

/// The half-width of the 68% interval in standard errors.
pub const Z68: f64 = 1.0;

/// The half-width of the 95% interval in standard errors (the normal distribution's 97.5% quantile).
pub const Z95: f64 = 1.959_963_984_540_054;

/// The batches of every replicate render of the path model (as `sssfit render` by default).
pub const RENDER_BATCHES: u64 = 16;

/// The names of the two coefficients, in the order of every pair here.
pub const COEFFICIENTS: [&str; 2] = ["sigma_a", "sigma_s"];

/// A coverage study that cannot be set up or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoverageError {
    /// A setting out of its range.
    #[error("{}", .0.message(Front::Cli))]
    Setting(SettingError),
    /// The truth is not a valid material of the scene.
    #[error("the truth: {0}")]
    Material(MaterialError),
    /// The forward model of the dipoles cannot be built.
    #[error(transparent)]
    Forward(ForwardError),
    /// The renderer refuses the scene or its settings.
    #[error("{}", .0.message(Front::Cli))]
    Render(RenderError),
    /// A replicate's observation or fit failed (other than by diverging, which is a failed replicate).
    #[error("replicate {replicate}: {}", .error.message(Front::Cli))]
    Fit {
        /// The replicate (from 0).
        replicate: usize,
        /// What failed.
        error: FitError,
    },
}

impl From<SettingError> for CoverageError {
    fn from(e: SettingError) -> Self {
        CoverageError::Setting(e)
    }
}

/// The settings of a coverage study.
///
/// | field | unit | meaning |
/// |---|---|---|
/// | `truth` | mm^-1 | `(sigma_a, sigma_s)` of every replicate |
/// | `model` | | the model that makes the replicates and fits them |
/// | `replicates` | | how many (at least 2) |
/// | `noise` | fraction | the dipoles' pixel noise, relative to each pixel's value |
/// | `observed_spp` | samples per pixel | the path model's replicate renders (a multiple of [`RENDER_BATCHES`]) |
/// | `seed` | | the seed of every replicate's noise, render and record |
/// | `camera` | | where set, every replicate is its photograph (the camera's seed replaced by each replicate's), fitted with the exposure and the black level free |
/// | `fit` | | the fit's options (integrator, path model's samples); the path model's seed is replaced by each replicate's |
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageSettings {
    /// `(sigma_a, sigma_s)` of the truth (mm^-1).
    pub truth: [f64; 2],
    /// The model of the replicates and of the fits.
    pub model: ModelKind,
    /// How many replicates.
    pub replicates: usize,
    /// The dipoles' relative pixel noise (a fraction of each pixel's value).
    pub noise: f64,
    /// The path model's samples per pixel of each replicate's render.
    pub observed_spp: u64,
    /// The seed of the replicates.
    pub seed: u64,
    /// The camera that photographs every replicate, if any.
    pub camera: Option<Camera>,
    /// The fit's options.
    pub fit: FitOptions,
}

impl CoverageSettings {
    /// Check every setting against `scene`, before any work: at least 2 replicates, a positive finite
    /// noise, the truth a valid material of the scene, the integrator's settings, and for the path model
    /// the renders' and records' settings and that the renderer takes the scene. Returns the truth.
    pub fn validate(&self, scene: &Scene) -> Result<Material, CoverageError> {
        if self.replicates < 2 {
            return Err(SettingError::new(
                Key("replicates"),
                self.replicates,
                "at least 2 replicates are needed for a spread",
            )
            .into());
        }
        positive(
            Key("noise"),
            self.noise,
            "a positive fraction of the pixel value",
        )?;
        let truth = Material::new(self.truth[0], self.truth[1], scene.g, scene.eta)
            .map_err(CoverageError::Material)?;
        if let Some(camera) = &self.camera {
            camera.validate()?;
        }
        self.fit
            .integrator
            .validate()
            .map_err(CoverageError::Forward)?;
        if self.model == ModelKind::Path {
            if self.observed_spp == 0 || !self.observed_spp.is_multiple_of(RENDER_BATCHES) {
                return Err(SettingError::new(
                    Key("observed_spp"),
                    self.observed_spp,
                    format!("must be a positive multiple of the renders' {RENDER_BATCHES} batches"),
                )
                .into());
            }
            self.fit.path.validate()?;
            self.render_settings(0)
                .check_light(scene)
                .map_err(CoverageError::Render)?;
            Renderer::new(scene, &truth).map_err(CoverageError::Render)?;
        }
        Ok(truth)
    }

    /// The render of replicate `k` (path model): `observed_spp` samples in [`RENDER_BATCHES`], a seed of
    /// its own.
    pub fn render_settings(&self, k: usize) -> RenderSettings {
        RenderSettings {
            spp: self.observed_spp,
            batches: RENDER_BATCHES,
            seed: replicate_seed(self.seed, k, 1),
            ..RenderSettings::default()
        }
    }

    /// The fit's options of replicate `k`: the path model's records seeded by the replicate; for a
    /// photograph, the exposure and the black level free (the noise model as the options say).
    pub fn fit_options(&self, k: usize) -> FitOptions {
        let mut options = self.fit.clone();
        options.path.seed = replicate_seed(self.seed, k, 2);
        if self.camera.is_some() {
            options.exposure = Exposure::Free;
            options.offset = Offset::Free;
        }
        options
    }

    /// The camera of replicate `k`: the study's, with a seed of the replicate's own.
    fn camera_of(&self, k: usize) -> Option<Camera> {
        self.camera.as_ref().map(|c| Camera {
            seed: replicate_seed(self.seed, k, 3),
            ..*c
        })
    }
}

/// The seed of the stream `role` of replicate `k` of the study seeded `seed` (1: its render, 2: its
/// records): distinct for every triple.
fn replicate_seed(seed: u64, k: usize, role: u64) -> u64 {
    crate::rng::mix64(crate::rng::mix64(seed ^ crate::rng::mix64(k as u64 + 1)) ^ role)
}

/// One replicate: its estimates, their standard errors and how far they are from the truth.
///
/// | field | unit | meaning |
/// |---|---|---|
/// | `index` | | the replicate (from 0) |
/// | `estimate` | mm^-1 | `(sigma_a, sigma_s)`; NaN where the fit failed |
/// | `stderr` | mm^-1 | their standard errors; infinite where undefined |
/// | `z` | standard errors | `(ln estimate - ln truth) / se_log`; NaN without a finite standard error |
/// | `converged` | | whether the fit converged |
/// | `failed` | | whether the fit diverged (no estimate) |
/// | `residual_variance` | | the fit's `s^2 = cost / (N - 2)` (1 expected with known standard errors) |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Replicate {
    /// The replicate (from 0).
    pub index: usize,
    /// The estimates `(sigma_a, sigma_s)` (mm^-1).
    pub estimate: [f64; 2],
    /// Their standard errors (mm^-1), infinite where undefined.
    pub stderr: [f64; 2],
    /// The scores `(ln estimate - ln truth) / se_log`, NaN without a finite standard error.
    pub z: [f64; 2],
    /// Whether the fit converged.
    pub converged: bool,
    /// Whether the fit diverged.
    pub failed: bool,
    /// The fit's residual variance `s^2`.
    pub residual_variance: f64,
}

impl Replicate {
    /// The replicate `index` with the estimates `estimate` and standard errors `stderr` (mm^-1) of a fit
    /// of the truth `truth` (mm^-1), scored.
    pub fn new(
        index: usize,
        truth: [f64; 2],
        estimate: [f64; 2],
        stderr: [f64; 2],
        converged: bool,
        residual_variance: f64,
    ) -> Self {
        let z = std::array::from_fn(|j| {
            let se_log = stderr[j] / estimate[j];
            if se_log.is_finite() && se_log > 0.0 {
                (estimate[j].ln() - truth[j].ln()) / se_log
            } else {
                f64::NAN
            }
        });
        Self {
            index,
            estimate,
            stderr,
            z,
            converged,
            failed: false,
            residual_variance,
        }
    }

    /// The replicate `index` whose fit diverged: no estimate, no standard error.
    pub fn failed(index: usize) -> Self {
        Self {
            index,
            estimate: [f64::NAN; 2],
            stderr: [f64::INFINITY; 2],
            z: [f64::NAN; 2],
            converged: false,
            failed: true,
            residual_variance: f64::NAN,
        }
    }

    /// The standard error of `ln` of coefficient `j` (0: `sigma_a`, 1: `sigma_s`): `stderr / estimate`.
    pub fn se_log(&self, j: usize) -> f64 {
        self.stderr[j] / self.estimate[j]
    }

    /// Whether coefficient `j` has a finite, positive standard error (and so a score).
    pub fn has_stderr(&self, j: usize) -> bool {
        self.z[j].is_finite()
    }

    /// Whether the interval of `half_width` standard errors (in `ln sigma`) of coefficient `j` covers
    /// the truth: `|z| <= half_width` ([`Z68`], [`Z95`]); never without a standard error.
    pub fn covers(&self, j: usize, half_width: f64) -> bool {
        self.has_stderr(j) && self.z[j].abs() <= half_width
    }
}

/// How often an interval covered the truth.
///
/// | field | unit | meaning |
/// |---|---|---|
/// | `covered` | replicates | how many covered it |
/// | `fraction` | | `covered / replicates` (every replicate, those without a standard error included) |
/// | `wilson` | | the binomial 95% interval of the fraction (Wilson's score interval) |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Coverage {
    /// How many replicates' intervals covered the truth.
    pub covered: usize,
    /// Their fraction of all replicates.
    pub fraction: f64,
    /// Wilson's 95% interval of the fraction.
    pub wilson: [f64; 2],
}

/// The summary of one coefficient over the replicates.
///
/// | field | unit | meaning |
/// |---|---|---|
/// | `coefficient` | | `sigma_a` or `sigma_s` |
/// | `truth` | mm^-1 | its true value |
/// | `replicates` | | every replicate |
/// | `without_stderr` | replicates | those without a finite standard error (failed fits included) |
/// | `mean_z`, `stderr_mean_z` | standard errors | the mean score (the bias in standard errors) and its standard error `sd(z) / sqrt(n)` |
/// | `sd_z` | standard errors | the scores' standard deviation (1 for honest standard errors) |
/// | `sd_log_estimate` | | the standard deviation of `ln estimate` |
/// | `mean_se_log` | | the mean claimed standard error of `ln estimate` |
/// | `spread_ratio` | | `sd_log_estimate / mean_se_log` (1 for honest standard errors) |
/// | `coverage68`, `coverage95` | | the 68% and 95% intervals' coverage |
/// | `mean_relative_bias`, `stderr_relative_bias` | fraction | the mean of `estimate / truth - 1` and its standard error |
///
/// The scores, the spread and the claim are over the replicates with a standard error; the bias over
/// those with an estimate; the coverage over all.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CoefficientSummary {
    /// The coefficient's name.
    pub coefficient: &'static str,
    /// Its true value (mm^-1).
    pub truth: f64,
    /// Every replicate.
    pub replicates: usize,
    /// Replicates without a finite standard error.
    pub without_stderr: usize,
    /// The mean score.
    pub mean_z: f64,
    /// Its standard error.
    pub stderr_mean_z: f64,
    /// The scores' standard deviation.
    pub sd_z: f64,
    /// The standard deviation of `ln estimate`.
    pub sd_log_estimate: f64,
    /// The mean claimed standard error of `ln estimate`.
    pub mean_se_log: f64,
    /// `sd_log_estimate / mean_se_log`.
    pub spread_ratio: f64,
    /// The 68% interval's coverage.
    pub coverage68: Coverage,
    /// The 95% interval's coverage.
    pub coverage95: Coverage,
    /// The mean of `estimate / truth - 1`.
    pub mean_relative_bias: f64,
    /// Its standard error.
    pub stderr_relative_bias: f64,
}

/// The summary of a study: both coefficients and the fits' health.
///
/// | field | meaning |
/// |---|---|
/// | `coefficients` | `sigma_a`'s summary, then `sigma_s`'s |
/// | `not_converged` | replicates whose fit did not converge (failed ones included) |
/// | `failed` | replicates whose fit diverged |
/// | `mean_residual_variance` | the mean `s^2` of the fits (1 expected with known standard errors) |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Per coefficient.
    pub coefficients: [CoefficientSummary; 2],
    /// Replicates whose fit did not converge.
    pub not_converged: usize,
    /// Replicates whose fit diverged.
    pub failed: usize,
    /// The mean residual variance of the fits that did not fail.
    pub mean_residual_variance: f64,
}

/// The mean and the sample standard deviation (`n - 1`) of `x`; NaN where too few.
fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, if x.len() >= 2 { var.sqrt() } else { f64::NAN })
}

/// Wilson's score interval of a binomial fraction, `covered` of `n`, at `z` standard errors
/// (`[0, 1]` where `n` is 0).
pub fn wilson(covered: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, covered as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The coverage of the interval of `half_width` standard errors of coefficient `j`.
fn coverage(replicates: &[Replicate], j: usize, half_width: f64) -> Coverage {
    let covered = replicates
        .iter()
        .filter(|r| r.covers(j, half_width))
        .count();
    let n = replicates.len();
    Coverage {
        covered,
        fraction: covered as f64 / n as f64,
        wilson: wilson(covered, n, Z95),
    }
}

/// The summary of coefficient `j` (0: `sigma_a`, 1: `sigma_s`) of true value `truth` (mm^-1).
pub fn summarize_coefficient(replicates: &[Replicate], j: usize, truth: f64) -> CoefficientSummary {
    let scored: Vec<&Replicate> = replicates.iter().filter(|r| r.has_stderr(j)).collect();
    let z: Vec<f64> = scored.iter().map(|r| r.z[j]).collect();
    let ln: Vec<f64> = scored.iter().map(|r| r.estimate[j].ln()).collect();
    let se: Vec<f64> = scored.iter().map(|r| r.se_log(j)).collect();
    let relative: Vec<f64> = replicates
        .iter()
        .filter(|r| r.estimate[j].is_finite())
        .map(|r| r.estimate[j] / truth - 1.0)
        .collect();
    let (mean_z, sd_z) = mean_sd(&z);
    let (_, sd_log_estimate) = mean_sd(&ln);
    let (mean_se_log, _) = mean_sd(&se);
    let (mean_relative_bias, sd_relative) = mean_sd(&relative);
    CoefficientSummary {
        coefficient: COEFFICIENTS[j],
        truth,
        replicates: replicates.len(),
        without_stderr: replicates.len() - scored.len(),
        mean_z,
        stderr_mean_z: sd_z / (z.len() as f64).sqrt(),
        sd_z,
        sd_log_estimate,
        mean_se_log,
        spread_ratio: sd_log_estimate / mean_se_log,
        coverage68: coverage(replicates, j, Z68),
        coverage95: coverage(replicates, j, Z95),
        mean_relative_bias,
        stderr_relative_bias: sd_relative / (relative.len() as f64).sqrt(),
    }
}

/// The summary of replicates of the truth `truth` (mm^-1).
pub fn summarize(replicates: &[Replicate], truth: [f64; 2]) -> Summary {
    let fitted: Vec<f64> = replicates
        .iter()
        .filter(|r| !r.failed)
        .map(|r| r.residual_variance)
        .collect();
    Summary {
        coefficients: [0, 1].map(|j| summarize_coefficient(replicates, j, truth[j])),
        not_converged: replicates.iter().filter(|r| !r.converged).count(),
        failed: replicates.iter().filter(|r| r.failed).count(),
        mean_residual_variance: mean_sd(&fitted).0,
    }
}

/// The dipoles' replicates: the predicted image at the truth and its standard errors
/// `noise L_i`, made once.
struct Truth {
    values: Vec<f64>,
    stderr: Vec<f32>,
}

/// The image of the dipole `kind` at `truth` with the fit's integrator, and its standard errors.
fn predicted_truth(
    scene: &Scene,
    kind: BssrdfKind,
    settings: &CoverageSettings,
    truth: &Material,
) -> Result<Truth, CoverageError> {
    let image = BssrdfImage::new(scene, kind, settings.fit.integrator, truth)
        .map_err(CoverageError::Forward)?;
    let values: Vec<f64> = image.evaluate(truth);
    let stderr = values
        .iter()
        .map(|&v| (settings.noise * v) as f32)
        .collect();
    Ok(Truth { values, stderr })
}

/// A standard normal number from `rng` (Box-Muller, one of the pair).
fn normal(rng: &mut crate::rng::Rng) -> f64 {
    use rand::RngExt;
    let (u1, u2): (f64, f64) = (rng.random(), rng.random());
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The observation of replicate `k` of the dipoles: `L_i (1 + noise z_ik)`, `z` from the stream
/// `(seed, k)`, in row-major order, with the truth's standard errors.
fn dipole_replicate(truth: &Truth, scene: &Scene, noise: f64, seed: u64, k: usize) -> ExrImage {
    let mut rng = crate::rng::stream2(seed, k as u64, 0);
    let values = truth
        .values
        .iter()
        .map(|&v| (v * (1.0 + noise * normal(&mut rng))) as f32)
        .collect();
    ExrImage::grey(
        scene.camera.width,
        scene.camera.height,
        values,
        Some(truth.stderr.clone()),
    )
}

/// The observation of replicate `k` of the path model: a render of the truth with its standard
/// errors, in the 32-bit floats of the file `sssfit render` writes; or, with a camera, its photograph.
fn path_replicate(
    renderer: &Renderer,
    scene: &Scene,
    settings: &CoverageSettings,
    k: usize,
) -> Result<ExrImage, CoverageError> {
    let rendered = renderer
        .render(&settings.render_settings(k), true)
        .map_err(CoverageError::Render)?;
    if let Some(camera) = settings.camera_of(k) {
        return Ok(photographed(&camera, scene, &rendered.radiance.values));
    }
    let to_f32 = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    Ok(ExrImage::grey(
        rendered.radiance.width,
        rendered.radiance.height,
        to_f32(&rendered.radiance.values),
        Some(to_f32(&rendered.stderr)),
    ))
}

/// The photograph by `camera` of the radiance `radiance` (every pixel, row-major), rounded first to the
/// 32-bit floats of a file as `sssfit photograph` reads them, without standard errors.
fn photographed(camera: &Camera, scene: &Scene, radiance: &[f64]) -> ExrImage {
    let radiance: Vec<f64> = radiance.iter().map(|&v| f64::from(v as f32)).collect();
    let photo = camera.photograph(&radiance, 0);
    let values = photo.values.iter().map(|&v| v as f32).collect();
    ExrImage::grey(scene.camera.width, scene.camera.height, values, None)
}

/// The fit of replicate `k`'s observation `exr`, scored against `truth`.
fn fit_replicate(
    scene: &Scene,
    settings: &CoverageSettings,
    exr: &ExrImage,
    k: usize,
) -> Result<Replicate, CoverageError> {
    let failure = |error: FitError| CoverageError::Fit {
        replicate: k,
        error,
    };
    let what = format!("replicate {k}");
    // A photograph's background pixels measure its black level.
    let selection = Selection {
        background: settings.camera.is_some(),
        ..Selection::default()
    };
    let observation =
        Observation::select(exr, &what, scene, &selection).map_err(|e| failure(e.into()))?;
    let options = settings.fit_options(k);
    match crate::fit::fit(scene, settings.model, &observation, &options) {
        Ok((report, _)) => {
            let c = &report.channels[0];
            Ok(Replicate::new(
                k,
                settings.truth,
                [c.sigma_a, c.sigma_s],
                [c.stderr_sigma_a, c.stderr_sigma_s],
                c.converged,
                c.residual_variance,
            ))
        }
        Err(FitError::Diverged { .. }) => Ok(Replicate::failed(k)),
        Err(e) => Err(failure(e)),
    }
}

/// A study's result: every replicate and their summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Study {
    /// The replicates, in order.
    pub replicates: Vec<Replicate>,
    /// Their summary.
    pub summary: Summary,
}

/// Run the coverage study of `settings` on `scene`: validate, then make and fit the replicates one
/// after another (each fit is parallel), calling `done` after each. The result does not depend on the
/// number of threads. A fit that diverges is a failed replicate; any other failure ends the study.
///
/// | parameter | meaning |
/// |---|---|
/// | `scene` | the scene of every replicate |
/// | `settings` | the truth (mm^-1), the model, the replicates and their noise, the fit's options |
/// | `done` | called with each replicate once fitted (progress) |
pub fn study(
    scene: &Scene,
    settings: &CoverageSettings,
    mut done: impl FnMut(&Replicate),
) -> Result<Study, CoverageError> {
    let truth = settings.validate(scene)?;
    let mut replicates = Vec::with_capacity(settings.replicates);
    if let Some(kind) = settings.model.bssrdf() {
        let predicted = predicted_truth(scene, kind, settings, &truth)?;
        for k in 0..settings.replicates {
            let exr = match settings.camera_of(k) {
                Some(camera) => photographed(&camera, scene, &predicted.values),
                None => dipole_replicate(&predicted, scene, settings.noise, settings.seed, k),
            };
            replicates.push(fit_replicate(scene, settings, &exr, k)?);
            done(&replicates[k]);
        }
    } else {
        let renderer = Renderer::new(scene, &truth).map_err(CoverageError::Render)?;
        for k in 0..settings.replicates {
            let exr = path_replicate(&renderer, scene, settings, k)?;
            replicates.push(fit_replicate(scene, settings, &exr, k)?);
            done(&replicates[k]);
        }
    }
    let summary = summarize(&replicates, settings.truth);
    Ok(Study {
        replicates,
        summary,
    })
}
