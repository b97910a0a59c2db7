//! Fits with the path tracer as the forward model (`sssfit fit --model path`, docs/fitting.md).
//!
//! 1. **Start** from the directional-dipole fit of the same image (fast, biased, but near), or from the
//!    initial guess where the dipole does not apply (a constant environment) or ends on a boundary.
//! 2. **Record** the renderer's paths at the current estimate ([`PathModel`]), first with few samples.
//! 3. **Solve** with the reweighted model inside its trusted region (Levenberg-Marquardt rejects every
//!    trial point where the effective sample size has collapsed).
//! 4. **Re-record** at the estimate unless the record is settled: the model is still as good there as
//!    at its reference (the relative effective sample size at the estimate is at least
//!    [`SETTLED_ESS`]), or the estimate is within [`SETTLED_STEP`] of its own standard errors from the
//!    reference (a new record with as many samples could not place it better). Once settled, the next
//!    record has 4 times the samples, up to the asked-for count. The fit is done when a record with the
//!    full count is settled.
//!
//! The standard errors include the forward model's own Monte Carlo noise: to first order the estimate
//! moves by `(J^T J)^-1 J^T (delta r)` for a perturbation `delta r` of the weighted residuals, whose
//! covariance is the observation's (its `stderr` channel, or the residuals' spread less the model's
//! share) plus the record's (the spread of its batches, with the mirror copies of a pixel perfectly
//! correlated).

pub(super) mod joint;

use super::statistics::{Statistics, at_optimum, boundary_termination, normal_matrix, spread};
use super::{
    AnyModel, ChannelFit, Counts, FitError, FitOptions, FitProblem, Observation, ObservedChannel,
    Start, channel_fit, check_range, ln_bounds, observation_weights, on_trust_face, solve,
    trust_bounds,
};
use crate::forward::ImageModel;
use crate::material::Material;
use crate::models::ModelKind;
use crate::path_model::record::RecordSettings;
use crate::path_model::{PathModel, PathModelError};
use crate::progress::Progress;
use crate::scene::Scene;
use nalgebra::Matrix2;
use std::time::{Duration, Instant};

/// A record is settled (the fit may stop, or go on to more samples) when the relative effective sample
/// size at the estimate is at least this: the reweighted model is then about as accurate there as a new
/// record would be.
pub const SETTLED_ESS: f64 = 0.9;

/// A record is also settled when its estimate is within this many of its standard errors from the
/// record's reference in both coefficients: the step is then within the record's own noise, which a
/// new record with the same samples would only draw again.
pub const SETTLED_STEP: f64 = 2.0;

/// The first record has this fraction of the samples (rounded to a multiple of the batches).
pub const FIRST_RECORD_FRACTION: u64 = 16;

/// The fewest samples per batch of a record: the model's own variance comes from the spread of the
/// batch means, and means of one or two heavy-tailed samples (the beam connection's) give an unreliable
/// spread (measured: with one sample per batch, fits wandered over 12 records without settling).
pub const MIN_BATCH_SAMPLES: u64 = 4;

/// The share of what is left of a fit's time limit that its next record may take; the rest is for the
/// solve on it, which reweights every contribution at each of its evaluations (measured on a 16 x 16
/// image of a 3 mm sphere, 2 cores: the solve from the directional-dipole start, 45 iterations, took
/// 0.55 times its record, so a fit ends at about 0.8 of its limit).
pub const RECORD_SHARE: f64 = 0.5;

/// The quadrature points per pixel of the directional-dipole fit that starts a path fit (its bias is
/// far larger than the coarse quadrature's error).
pub const START_SAMPLES: usize = 64;

/// How a path fit starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathStart {
    /// From the directional-dipole fit of the same image (the initial guess where it does not apply).
    Directional,
    /// From the initial guess.
    Init,
}

/// The settings of a fit with the path model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathFitOptions {
    /// Samples per pixel of the final record.
    pub spp: u64,
    /// Batches of every record (the model's standard errors come from their spread).
    pub batches: u64,
    /// The seed of the records' random streams (mixed, so that a record never repeats the streams of a
    /// `sssfit render` with the same seed).
    pub seed: u64,
    /// Stop recording and re-recording after this much time from the fit's start: a record stops at it
    /// (its batches then hold fewer samples), and a record that would end past it is not started (the
    /// fit then reports that it did not converge).
    pub time_limit: Option<Duration>,
    /// The most memory one record may take (bytes).
    pub max_bytes: usize,
    /// Where the fit starts.
    pub start: PathStart,
    /// The most records one fit makes.
    pub max_records: usize,
    /// Show the records' progress on stderr.
    pub show_progress: bool,
}

impl Default for PathFitOptions {
    fn default() -> Self {
        Self {
            spp: 1024,
            batches: 16,
            seed: 1,
            time_limit: None,
            max_bytes: 2 << 30,
            start: PathStart::Directional,
            max_records: 12,
            show_progress: false,
        }
    }
}

impl PathFitOptions {
    fn validate(&self) -> Result<(), FitError> {
        if self.batches < 2 || self.spp < self.batches || !self.spp.is_multiple_of(self.batches) {
            return Err(FitError::Setting(format!(
                "--spp {} with {} batches: the samples per pixel must be a multiple of the batches, and there must be at least 2 batches",
                self.spp, self.batches
            )));
        }
        if self.max_records == 0 {
            return Err(FitError::Setting(
                "at least one record is needed".to_string(),
            ));
        }
        Ok(())
    }

    /// The record settings at `spp` samples per pixel, the record stopping after `time_limit`.
    fn record(&self, spp: u64, time_limit: Option<Duration>) -> RecordSettings {
        RecordSettings {
            spp,
            batches: self.batches,
            // A fixed tag keeps the records' streams apart from a render's with the same seed.
            seed: crate::rng::mix64(self.seed ^ 0x7061_7468_5f72_6563),
            max_bytes: self.max_bytes,
            time_limit,
        }
    }

    /// When (from the fit's start) records started at `elapsed` must end: after a share
    /// [`RECORD_SHARE`] of what is left of the limit, the rest being for the solve on them. None
    /// without a limit.
    fn records_end(&self, elapsed: Duration) -> Option<Duration> {
        self.time_limit
            .map(|t| elapsed + t.saturating_sub(elapsed).mul_f64(RECORD_SHARE))
    }

    /// The time a record started at `elapsed` (from the fit's start) may take, of records that must
    /// end at `end` ([`Self::records_end`]): what is left until then, shared equally among the
    /// `records` made one after another from now on (a joint fit's images; 1 otherwise).
    fn record_time(end: Option<Duration>, elapsed: Duration, records: usize) -> Option<Duration> {
        // At least one record shares the time.
        let records = records.max(1) as u32;
        end.map(|e| e.saturating_sub(elapsed) / records)
    }

    /// Check a record of `planned` samples per pixel: where the time limit stopped it with fewer
    /// samples in each batch than the model's standard errors need ([`MIN_BATCH_SAMPLES`], or the
    /// planned count if that is smaller), an error; otherwise, for a record it stopped, what it holds
    /// (for the termination).
    fn check_cut(&self, model: &PathModel, planned: u64) -> Result<Option<String>, FitError> {
        let statistics = model.statistics();
        if !statistics.time_limited {
            return Ok(None);
        }
        let (held, batches) = (statistics.spp, self.batches);
        let needed = MIN_BATCH_SAMPLES.min(planned / batches);
        let limit = self.time_limit.map_or(0.0, |t| t.as_secs_f64());
        if held / batches < needed {
            return Err(FitError::Path(format!(
                "the time limit ({limit} s) stopped a record of {planned} samples per pixel after {held} ({} in each of {batches} batches): the model's standard errors need at least {needed} in each batch; raise --time-limit, or lower --batches",
                held / batches
            )));
        }
        Ok(Some(format!(
            "{held} of {planned} spp ({} in each of {batches} batches)",
            held / batches
        )))
    }

    /// The samples of the first record: a sixteenth of the final count, in whole batches of at least
    /// [`MIN_BATCH_SAMPLES`] samples.
    fn first_spp(&self) -> u64 {
        let per_batch = (self.spp / FIRST_RECORD_FRACTION / self.batches).max(MIN_BATCH_SAMPLES);
        (per_batch * self.batches).min(self.spp)
    }
}

/// What a path fit adds to the report of a channel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PathFitDetails {
    /// Where the fit started, `(sigma_a, sigma_s)` (mm^-1).
    pub start: [f64; 2],
    /// What the start was: `directional-dipole fit` or `initial guess`.
    pub start_from: String,
    /// Samples per pixel of every record made, in order.
    pub records: Vec<u64>,
    /// Camera paths traced by all records.
    pub paths: u64,
    /// Wall time of the records (s).
    pub record_seconds: f64,
    /// Wall time of the start (the dipole fit; s).
    pub start_seconds: f64,
    /// Contributions in the last record, and the memory it takes (bytes).
    pub contributions: u64,
    /// Memory of the last record (bytes).
    pub record_bytes: usize,
    /// The share of the standard errors due to the forward model's own noise: standard errors of
    /// `sigma_a`, `sigma_s` from the last record's batches alone (mm^-1).
    pub model_stderr: [f64; 2],
    /// The share due to the observation's noise alone (mm^-1).
    pub observation_stderr: [f64; 2],
    /// The relative effective sample size at the estimate (1 at the last record's reference).
    pub relative_ess: f64,
    /// The last record's reference and the estimate, their distance in standard errors (the larger of
    /// the two coefficients).
    pub last_step_in_stderr: f64,
    /// Whether the time limit stopped the fit.
    pub time_limited: bool,
}

fn path_error(e: PathModelError) -> FitError {
    FitError::Path(e.to_string())
}

/// Where the path fit of one channel starts: the directional-dipole fit of the image, unless it does
/// not apply, fails, or ends on a boundary (then the initial guess).
fn start_point(
    scene: &Scene,
    observation: &Observation,
    channel: &ObservedChannel,
    options: &FitOptions,
    init: [f64; 2],
) -> ([f64; 2], &'static str) {
    if options.path.start == PathStart::Init || scene.directional_light().is_none() {
        return (init, "initial guess");
    }
    // Only a first guess is needed: a coarse quadrature.
    let dipole = FitOptions {
        method: super::Method::Lm,
        integrator: crate::forward::IntegratorConfig {
            samples: START_SAMPLES,
            // A fixed coarse rule: only a first guess is needed (no error control).
            tolerance: None,
            ..options.integrator
        },
        ..options.clone()
    };
    match super::fit_from(
        scene,
        ModelKind::Directional,
        observation,
        channel,
        &dipole,
        init,
    ) {
        Ok((f, _)) if f.converged && !at_lower_limit(&f) => {
            ([f.sigma_a, f.sigma_s], "directional-dipole fit")
        }
        Ok(_) => (
            init,
            "initial guess (the directional-dipole fit ended on a boundary)",
        ),
        Err(_) => (init, "initial guess (the directional-dipole fit failed)"),
    }
}

/// Whether a fit ended with a coefficient at its lower limit.
fn at_lower_limit(f: &ChannelFit) -> bool {
    let limit = super::SIGMA_RANGE.0 * (1.0 + 1e-6);
    f.sigma_a <= limit || f.sigma_s <= limit
}

/// The records and solves of one path fit.
struct Records {
    p: [f64; 2],
    counts: Counts,
    spp: Vec<u64>,
    paths: u64,
    seconds: f64,
    termination: String,
    converged: bool,
    time_limited: bool,
}

/// Fit one channel with the path model from one start.
pub(super) fn fit_path_from(
    scene: &Scene,
    observation: &Observation,
    channel: &ObservedChannel,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, FitProblem), FitError> {
    let start = Instant::now();
    options.path.validate()?;
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.name.clone(),
        reason,
    };
    // 1. The start.
    let (p0, start_from) = start_point(scene, observation, channel, options, init);
    let start_seconds = start.elapsed().as_secs_f64();
    // 2. The first record, and the problem over it.
    let progress = if options.path.show_progress {
        Progress::new(0, "record", false)
    } else {
        Progress::hidden()
    };
    let first = options.path.first_spp();
    let material = |p: [f64; 2]| Material::new(p[0], p[1], scene.g, scene.eta);
    let reference = material(p0).map_err(FitError::Init)?;
    let elapsed = start.elapsed();
    let time = PathFitOptions::record_time(options.path.records_end(elapsed), elapsed, 1);
    let settings = options.path.record(first, time);
    let model = PathModel::record(scene, &reference, settings, &progress).map_err(path_error)?;
    let mut problem = FitProblem::with_model(
        AnyModel::Path(model),
        observation.pixels.clone(),
        &channel.values,
        observation_weights(observation, options),
    );
    // 3. Solves and records until a full record is settled.
    let ln_p0 = [p0[0].ln(), p0[1].ln()];
    let records = solve_and_record(
        &mut problem,
        observation,
        options,
        (ln_p0, first, start),
        &progress,
        &diverged,
    )?;
    check_range(records.p, &diverged)?;
    // 4. The statistics at the optimum, with the model's own noise.
    let p = records.p;
    let lo = ln_bounds().0;
    let stats = at_optimum(&problem, p, lo);
    let AnyModel::Path(model) = problem.model() else {
        unreachable!("a path fit's problem has a path model")
    };
    let noise = noise_covariance(&problem, model, observation, p, &stats);
    let mut fit = channel_fit(&channel.name, p, &noise.stats, &records.counts, init);
    let boundary = boundary_termination(stats.at_lower);
    fit.termination = boundary.map_or_else(|| records.termination.clone(), str::to_string);
    fit.converged = (records.converged && !records.time_limited) || boundary.is_some();
    let sigma = [p[0].exp(), p[1].exp()];
    let reference = model.reference();
    let steps = [
        (p[0] - reference.sigma_a.ln()).abs() / noise.stats.se_log[0],
        (p[1] - reference.sigma_s.ln()).abs() / noise.stats.se_log[1],
    ];
    fit.path = Some(PathFitDetails {
        start: p0,
        start_from: start_from.to_string(),
        records: records.spp.clone(),
        paths: records.paths,
        record_seconds: records.seconds,
        start_seconds,
        contributions: model.statistics().contributions,
        record_bytes: model.statistics().bytes,
        model_stderr: [sigma[0] * noise.model[0], sigma[1] * noise.model[1]],
        observation_stderr: [
            sigma[0] * noise.observation[0],
            sigma[1] * noise.observation[1],
        ],
        relative_ess: model.relative_ess(&problem.material_at(p)),
        last_step_in_stderr: steps[0].max(steps[1]),
        time_limited: records.time_limited,
    });
    fit.wall_seconds = start.elapsed().as_secs_f64();
    Ok((fit, problem))
}

/// Steps 2-4 of the module documentation from `p` (log space) and a first record planned with `spp`
/// samples, of a fit started at `start`: solve on the current record, re-record where the estimate has
/// moved out of what the record represents well, and grow the samples once it has not. A record the
/// time limit stopped ends the fit after its solve.
fn solve_and_record(
    problem: &mut FitProblem,
    observation: &Observation,
    options: &FitOptions,
    (mut p, mut spp, start): ([f64; 2], u64, Instant),
    progress: &Progress,
    diverged: &impl Fn(String) -> FitError,
) -> Result<Records, FitError> {
    let mut cut = options.path.check_cut(path_model(problem), spp)?;
    let scale = problem.cost(p).max(f64::MIN_POSITIVE);
    let mut counts = Counts {
        residual_evaluations: 1,
        ..Counts::default()
    };
    let mut out = Records {
        p,
        counts: Counts::default(),
        spp: vec![path_model(problem).settings().spp],
        paths: 0,
        seconds: 0.0,
        termination: String::new(),
        converged: false,
        time_limited: false,
    };
    let mut record_seconds = path_model(problem).statistics().seconds;
    let mut paths = path_model(problem).statistics().paths;
    loop {
        // 1. Solve on the current record, within its trusted region.
        let bounds = trust_bounds(problem.model());
        let s = solve(
            problem,
            options.method,
            p,
            scale,
            Start {
                first: out.spp.len() == 1,
                damping: None,
            },
            bounds,
            options.max_iterations,
        )
        .map_err(diverged)?;
        counts.add(&s);
        p = s.p;
        check_range(p, diverged)?;
        // 2. Settled where the record is as good at the estimate as at its reference.
        let model = path_model(problem);
        let ess = model.relative_ess(&problem.material_at(p));
        let reference = model.reference();
        let step = step_in_stderr(problem, model, observation, p);
        let settled = (ess >= SETTLED_ESS || step <= SETTLED_STEP)
            && !on_trust_face(p, &bounds)
            && !s.left_trust;
        let step_text =
            crate::fit::describe::finite_or(step, "infinitely many (no standard error)", |x| {
                format!("{x:.2}")
            });
        let held = model.settings().spp;
        progress.println(&format!(
            "record {} ({held} spp) at ({:.4e}, {:.4e}): estimate ({:.4e}, {:.4e}) after {} iterations, relative ESS {ess:.3}, {step_text} standard errors away{}",
            out.spp.len(),
            reference.sigma_a,
            reference.sigma_s,
            p[0].exp(),
            p[1].exp(),
            s.iterations,
            if settled { ", settled" } else { "" }
        ));
        let describe = |what: &str| {
            format!(
                "{}; {what} after {} records ({} spp), relative ESS {ess:.3} at the estimate",
                s.termination,
                out.spp.len(),
                out.spp
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        if settled && held == options.path.spp {
            out.termination = describe("settled");
            out.converged = s.converged;
            break;
        }
        if let Some(what) = cut.take() {
            out.termination =
                describe(&format!("time limit reached: the last record holds {what}"));
            out.time_limited = true;
            break;
        }
        if options
            .path
            .time_limit
            .is_some_and(|t| start.elapsed() >= t)
        {
            out.termination = describe("time limit reached");
            out.time_limited = true;
            break;
        }
        if out.spp.len() >= options.path.max_records {
            out.termination = describe("record limit reached, not settled");
            break;
        }
        // 3. Re-record at the estimate: with more samples once settled.
        if settled {
            spp = (spp * 4).min(options.path.spp);
        }
        let pixels = model.computed_pixels().len() as u64;
        let elapsed = start.elapsed();
        let end = options.path.records_end(elapsed);
        if !record_ends_in_time(end, elapsed, [model.statistics()], pixels * spp) {
            out.termination = describe(&format!(
                "time limit reached (the next record, of {spp} spp, would end past it)"
            ));
            out.time_limited = true;
            break;
        }
        let next = options
            .path
            .record(spp, PathFitOptions::record_time(end, start.elapsed(), 1));
        let needed = model.statistics().bytes as f64 / model.settings().spp as f64 * spp as f64;
        if needed > next.max_bytes as f64 {
            return Err(FitError::Path(
                crate::path_model::record::RecordError::Memory {
                    spp,
                    needed: needed / 1e9,
                    limit: next.max_bytes as f64 / 1e9,
                    per_sample: model.statistics().contributions as f64
                        / model.statistics().paths.max(1) as f64,
                    pixels: model.computed_pixels().len(),
                }
                .to_string(),
            ));
        }
        let m = problem.material_at(p);
        let AnyModel::Path(model) = problem.model_mut() else {
            unreachable!("a path fit's problem has a path model")
        };
        model.rerecord(&m, next, progress).map_err(path_error)?;
        record_seconds += model.statistics().seconds;
        paths += model.statistics().paths;
        out.spp.push(model.settings().spp);
        cut = options.path.check_cut(model, spp)?;
    }
    out.p = p;
    out.counts = counts;
    out.paths = paths;
    out.seconds = record_seconds;
    Ok(out)
}

/// Whether a record of `paths` paths, started at `elapsed`, ends by `end` (the records' share of the
/// time limit, [`PathFitOptions::records_end`]) at the speed of the last records (`last`, one per
/// image). A record stops at its end with fewer samples in its batches; one that would not hold the
/// samples planned is not started, and the fit keeps the record it has.
pub(super) fn record_ends_in_time<'a>(
    end: Option<Duration>,
    elapsed: Duration,
    last: impl IntoIterator<Item = &'a crate::path_model::record::RecordStatistics>,
    paths: u64,
) -> bool {
    let Some(end) = end else {
        return true;
    };
    let (seconds, done) = last
        .into_iter()
        .fold((0.0, 0u64), |(s, n), r| (s + r.seconds, n + r.paths));
    let predicted = seconds / done.max(1) as f64 * paths as f64;
    elapsed.as_secs_f64() + predicted <= end.as_secs_f64()
}

/// The distance of the estimate `p` from the record's reference in its standard errors (the larger of
/// the two coefficients). Undefined standard errors make it infinite; infinite ones (the record's noise
/// hides the curvature) make it 0, so that the record counts as settled and the next one has more
/// samples: re-recording with as few would only let the estimate wander along the valley (measured: an
/// RGB fit's G channel went to 2.7 times its truth).
fn step_in_stderr(
    problem: &FitProblem,
    model: &PathModel,
    observation: &Observation,
    p: [f64; 2],
) -> f64 {
    let stats = at_optimum(problem, p, ln_bounds().0);
    if stats.at_lower.contains(&true) {
        // At a limit the record counts as settled (its step is 0): the free coefficient's conditional
        // standard error is for the report, not for this rule.
        return 0.0;
    }
    let se = noise_covariance(problem, model, observation, p, &stats)
        .stats
        .se_log;
    let reference = model.reference();
    let steps = [
        (p[0] - reference.sigma_a.ln()).abs() / se[0],
        (p[1] - reference.sigma_s.ln()).abs() / se[1],
    ];
    // Where a standard error is undefined (NaN) the step counts as far.
    if steps.iter().any(|s| s.is_nan()) {
        f64::INFINITY
    } else {
        steps[0].max(steps[1])
    }
}

fn path_model(problem: &FitProblem) -> &PathModel {
    match problem.model() {
        AnyModel::Path(m) => m,
        AnyModel::Bssrdf(_) => unreachable!("a path fit's problem has a path model"),
    }
}

/// The covariance of a path fit's estimate in log space, and its two shares.
struct Noise {
    /// The statistics with the total standard errors and correlation.
    stats: Statistics,
    /// Standard errors of `ln sigma` from the model's noise alone.
    model: [f64; 2],
    /// From the observation's noise alone.
    observation: [f64; 2],
}

/// The sandwich `A (M_obs + M_model) A` with `A = (J^T J)^-1` (module documentation).
fn noise_covariance(
    problem: &FitProblem,
    model: &PathModel,
    observation: &Observation,
    p: [f64; 2],
    stats: &Statistics,
) -> Noise {
    let (meat_observation, meat_model) = meats(problem, model, observation, p, stats.cost);
    // The curvature of the expected cost: J^T J less the Jacobian's own noise.
    let expected = problem.objective(p).expected_normal.unwrap_or(stats.jtj);
    sandwich(stats, expected, meat_observation, meat_model)
}

/// The two meats of one image at `p`: the covariance of `J^T W delta r` from the observation's noise
/// and from the record's. `cost` is the image's cost at `p` (for an observation without standard
/// errors, whose noise is the residuals' spread less the model's share).
fn meats(
    problem: &FitProblem,
    model: &PathModel,
    observation: &Observation,
    p: [f64; 2],
    cost: f64,
) -> (Matrix2<f64>, Matrix2<f64>) {
    let (_, j) = problem.residuals_and_jacobian(p);
    let (_, _, variance) = model.predict(&problem.material_at(p));
    let w: Vec<f64> = problem.sqrt_weights().iter().map(|s| s * s).collect();
    // 1. The model's share: the mirror copies of a computed pixel share its noise.
    let sources = model.sources();
    let mut g = vec![[0.0f64; 2]; model.computed_pixels().len()];
    let mut model_cost = 0.0;
    for ((&pixel, row), &sw) in problem.pixels().iter().zip(&j).zip(problem.sqrt_weights()) {
        if let Some(k) = sources[pixel] {
            g[k][0] += sw * row[0];
            g[k][1] += sw * row[1];
            model_cost += sw * sw * variance[pixel];
        }
    }
    let mut meat_model = Matrix2::zeros();
    let computed = model.computed_pixels();
    for (gk, &pixel) in g.iter().zip(computed) {
        for a in 0..2 {
            for b in 0..2 {
                meat_model[(a, b)] += variance[pixel] * gk[a] * gk[b];
            }
        }
    }
    // 2. The observation's share: its standard errors, or the residuals' spread less the model's share.
    let meat_observation = match &observation.stderr {
        Some(se) => {
            let mut m = Matrix2::zeros();
            for ((&pixel, row), &wk) in problem.pixels().iter().zip(&j).zip(&w) {
                let v = wk * se[pixel] * se[pixel];
                for a in 0..2 {
                    for b in 0..2 {
                        m[(a, b)] += v * row[a] * row[b];
                    }
                }
            }
            m
        }
        None => {
            let n = (problem.len() as f64 - 2.0).max(1.0);
            // The residual variance less the model's expected share; a variance is at least 0.
            let s2 = ((cost - model_cost) / n).max(0.0);
            normal_matrix(&j) * s2
        }
    };
    (meat_observation, meat_model)
}

/// The sandwich of the free coefficient `free` alone, the other held at its lower limit:
/// `(M_obs + M_model)_ff / E_ff^2` with `E` the expected normal matrix (the 1 x 1 blocks), and its two
/// shares; none for the coefficient at the limit, and no correlation. None either where `E_ff` is not
/// positive (the noise hides the curvature).
fn conditional_sandwich(
    stats: &Statistics,
    free: usize,
    expected: Matrix2<f64>,
    [meat_observation, meat_model]: [Matrix2<f64>; 2],
) -> Noise {
    let e = expected[(free, free)];
    let se = |meat: f64| {
        let mut out = [f64::INFINITY; 2];
        if e > 0.0 {
            // A meat is a covariance: its diagonal is non-negative; the clamp only guards rounding.
            out[free] = meat.max(0.0).sqrt() / e;
        }
        out
    };
    let (mo, mm) = (meat_observation[(free, free)], meat_model[(free, free)]);
    let mut out = stats.clone();
    out.se_log = se(mo + mm);
    out.correlation = f64::NAN;
    Noise {
        stats: out,
        model: se(mm),
        observation: se(mo),
    }
}

/// The covariance `A (M_obs + M_model) A` with `A` the inverse of the expected normal matrix, and its
/// two shares. Where that matrix is not positive definite the data cannot separate the coefficients at
/// this noise: no standard error.
fn sandwich(
    stats: &Statistics,
    expected: Matrix2<f64>,
    meat_observation: Matrix2<f64>,
    meat_model: Matrix2<f64>,
) -> Noise {
    if let [bound_a, bound_s] = stats.at_lower
        && bound_a != bound_s
    {
        return conditional_sandwich(
            stats,
            usize::from(bound_a),
            expected,
            [meat_observation, meat_model],
        );
    }
    let mut out = stats.clone();
    let definite = expected[(0, 0)] > 0.0 && expected.determinant() > 0.0;
    let Some(a) = expected
        .try_inverse()
        .filter(|_| definite && !stats.at_lower.contains(&true))
    else {
        out.se_log = [f64::INFINITY; 2];
        out.correlation = f64::NAN;
        return Noise {
            stats: out,
            model: [f64::INFINITY; 2],
            observation: [f64::INFINITY; 2],
        };
    };
    let (se, correlation) = spread(&(a * (meat_observation + meat_model) * a));
    out.se_log = se;
    out.correlation = correlation;
    Noise {
        stats: out,
        model: spread(&(a * meat_model * a)).0,
        observation: spread(&(a * meat_observation * a)).0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The statistics of a made-up optimum with `sigma_a` at its lower limit.
    fn at_limit() -> Statistics {
        Statistics {
            cost: 1.0,
            residual_variance: 0.5,
            se_log: [f64::INFINITY, 0.1],
            correlation: f64::NAN,
            at_lower: [true, false],
            e_prime: 0.0,
            jtj: Matrix2::new(4.0, 1.0, 1.0, 2.0),
            pixels: 4,
        }
    }

    #[test]
    fn the_conditional_sandwich_is_that_of_the_free_coefficient_alone() {
        // With E = [[4, 1], [1, 2]] the free sigma_s alone has curvature 2: its variance in log space
        // is (M_obs + M_model)_ss / 2^2 = (0.3 + 0.1) / 4, whatever the sigma_a rows hold.
        let expected = Matrix2::new(4.0, 1.0, 1.0, 2.0);
        let obs = Matrix2::new(9.0, 5.0, 5.0, 0.3);
        let model = Matrix2::new(7.0, 3.0, 3.0, 0.1);
        let noise = sandwich(&at_limit(), expected, obs, model);
        assert_eq!(noise.stats.se_log[0], f64::INFINITY);
        assert!((noise.stats.se_log[1] - (0.4f64 / 4.0).sqrt()).abs() < 1e-15);
        assert!((noise.observation[1] - 0.3f64.sqrt() / 2.0).abs() < 1e-15);
        assert!((noise.model[1] - 0.1f64.sqrt() / 2.0).abs() < 1e-15);
        assert!(noise.stats.correlation.is_nan());
        // A curvature hidden by the noise: no standard error at all.
        let flat = Matrix2::new(4.0, 1.0, 1.0, -0.5);
        assert_eq!(
            sandwich(&at_limit(), flat, obs, model).stats.se_log,
            [f64::INFINITY; 2]
        );
    }

    #[test]
    fn a_record_is_started_only_if_it_ends_within_the_limit() {
        let last = crate::path_model::record::RecordStatistics {
            paths: 1000,
            seconds: 2.0,
            ..Default::default()
        };
        let limit = Some(Duration::from_secs(10));
        let at = Duration::from_secs(3);
        // 2 ms per path: 3000 paths take 6 s (ends at 9 s), 4000 take 8 s (ends at 11 s).
        assert!(record_ends_in_time(limit, at, [&last], 3000));
        assert!(!record_ends_in_time(limit, at, [&last], 4000));
        assert!(record_ends_in_time(None, at, [&last], u64::MAX));
    }
}
