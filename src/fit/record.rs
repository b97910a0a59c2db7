//! The path model's rule (`sssfit fit --model path`, docs/fitting.md): record the renderer's paths,
//! solve on the reweighted record, re-record at the estimate until a record of the full count is
//! settled.
//!
//! 1. **Start** from the (joint) directional-dipole fit of the same images (fast, biased, but near), or
//!    from the initial guess where the dipole does not apply (a constant environment) or ends on a
//!    boundary.
//! 2. **Record** every image's paths at the current estimate, first with few samples, each image with
//!    its own random streams (the images' model noises are then independent, and their information
//!    adds).
//! 3. **Solve** with the reweighted models inside their trusted region (Levenberg-Marquardt rejects
//!    every trial point where the effective sample size of any image's record has collapsed).
//! 4. **Re-record** at the estimate unless the records are settled: the model is still as good there
//!    as at its reference (the relative effective sample size at the estimate is at least
//!    [`SETTLED_ESS`] for every record), or the estimate is within [`SETTLED_STEP`] of its own standard
//!    errors from the reference (a new record with as many samples could not place it better). Once
//!    settled, the next records have 4 times the samples, up to the asked-for count. The fit is done
//!    when records with the full count are settled.
//!
//! The standard errors include the records' own Monte Carlo noise (`super::statistics`: the
//! observation's and the records' meats summed over the images, the mirror copies of a pixel perfectly
//! correlated).

use super::driver;
use super::joint::{JointObservation, JointProblem};
use super::lm::LmTermination;
use super::options::{
    FitError, FitOptions, Method, PathError, PathFitOptions, PathStart, SIGMA_RANGE,
};
use super::problem::{LeastSquares, ln_bounds, on_trust_face};
use super::rebuild::{AtOptimum, Next, Phase, Rebuild};
use super::recentre::Recentring;
use super::report::{ChannelFit, Cut, End, PathFitDetails, Records, SolverStop, TimeLimit};
use super::statistics::{Optimum, covariance_at, noise_at};
use crate::forward::IntegratorConfig;
use crate::image_model::{ImageModel, ModelKind};
use crate::material::Material;
use crate::models::BssrdfKind;
use crate::path_model::PathModel;
use crate::path_model::record::{RecordError, RecordSettings, RecordStatistics};
use crate::progress::Progress;
use std::time::{Duration, Instant};

/// A record is settled (the fit may stop, or go on to more samples) when the relative effective sample
/// size at the estimate is at least this: the reweighted model is then about as accurate there as a new
/// record would be.
pub const SETTLED_ESS: f64 = 0.9;

/// A record is also settled when its estimate is within this many of its standard errors from the
/// record's reference in both coefficients: the step is then within the record's own noise, which a
/// new record with the same samples would only draw again.
pub const SETTLED_STEP: f64 = 2.0;

/// After this many records at one sample count that did not settle, the next records have 4 times
/// the samples even so: an estimate that a record's own noise keeps moving (each solve ending on the
/// face of the trusted region of the last, or several of its standard errors from it) is settled by
/// a less noisy record, not by another as noisy. Measured on photographs with the exposure free
/// (2026-12-23): two in ten fits from the initial guess alternated between two faces at 64 spp over
/// all 12 records; no fit that settles needed more than 3 records at one count before.
pub const UNSETTLED_RECORDS: usize = 3;

/// The first record has this fraction of the samples (rounded to a multiple of the batches).
pub const FIRST_RECORD_FRACTION: u64 = 16;

/// The fewest samples per batch of a record: the model's own variance comes from the spread of the
/// batch means, and means of one or two heavy-tailed samples (the beam connection's) give an unreliable
/// spread (measured: with one sample per batch, fits wandered over 12 records without settling).
pub const MIN_BATCH_SAMPLES: u64 = 4;

/// The share of what is left of a fit's time limit that its next records may take; the rest is for the
/// solve on them, which reweights every contribution at each of its evaluations (measured on a 16 x 16
/// image of a 3 mm sphere, 2 cores: the solve from the directional-dipole start, 45 iterations, took
/// 0.55 times its record, so a fit ends at about 0.8 of its limit).
pub const RECORD_SHARE: f64 = 0.5;

/// The most samples per pixel of a snapshot, in multiples of the records' full count: an
/// observation with next to no noise (a prediction) would otherwise ask for samples without end.
pub const MAX_SNAPSHOT_FACTOR: u64 = 64;

/// A snapshot has this many more samples than the shares of the last record ask for: the shares are
/// themselves estimated from 16 batches (each variance to about 35%), and a snapshot a little too
/// large costs less than a second one.
pub const SNAPSHOT_MARGIN: f64 = 1.2;

/// The most snapshots of one fit: a snapshot is trusted only near its reference, and a solve that
/// leaves its trust is followed by another at its estimate.
pub const MAX_SNAPSHOTS: usize = 3;

/// The quadrature points per pixel of the directional-dipole fit that starts a path fit (its bias is
/// far larger than the coarse quadrature's error).
pub const START_SAMPLES: usize = 64;

/// The records of one path fit of one channel from one start.
#[derive(Debug)]
pub(crate) struct Recording {
    /// When the fit started (its time limit counts from here).
    started: Instant,
    progress: Progress,
    /// Where the phases started (mm^-1), what that was, and how long the start took (s).
    start: ([f64; 2], String, f64),
    /// Samples per pixel of the current records (the next ones' once decided).
    spp: u64,
    /// How many records in a row at this count did not settle.
    unsettled: usize,
    /// The samples each record holds (the fewest over the images), in order.
    records: Vec<u64>,
    /// Camera paths traced and wall time of all records.
    paths: u64,
    seconds: f64,
    /// The records the time limit stopped, of the last records made.
    cuts: Vec<Cut>,
    /// When the next records must end (from the fit's start), decided with them.
    records_end: Option<Duration>,
    /// The smallest relative effective sample size at the last estimate.
    ess: f64,
    /// Whether the time limit ended the records.
    time_limited: bool,
    /// The samples of the snapshot to make next (`super::super::path_model::moments`), once the
    /// records have settled with the model's share of the variance above the target.
    snapshot: Option<u64>,
    /// The samples each snapshot holds (the fewest over the images), in order.
    snapshots: Vec<u64>,
    /// Why no (further) snapshot was made where the model's share is above the target.
    short: Option<String>,
    /// The target: the largest share of each coefficient's variance the model's noise may have.
    target_share: f64,
}

impl Recording {
    /// The rule of a fit with `options`, starting now.
    pub(crate) fn new(options: &FitOptions) -> Self {
        Self {
            started: Instant::now(),
            progress: if options.path.show_progress {
                Progress::new(0, "record", false)
            } else {
                Progress::hidden()
            },
            start: ([0.0; 2], String::new(), 0.0),
            spp: first_spp(&options.path),
            unsettled: 0,
            records: Vec::new(),
            paths: 0,
            seconds: 0.0,
            cuts: Vec::new(),
            records_end: None,
            ess: f64::NAN,
            time_limited: false,
            snapshot: None,
            snapshots: Vec::new(),
            short: None,
            target_share: options.path.model_noise_share,
        }
    }

    /// The settings of the record of observation `k` of `n` made now: the time it may take shared
    /// equally among the records still to make.
    fn settings(&self, options: &FitOptions, k: usize, n: usize) -> RecordSettings {
        let time = record_time(self.records_end, self.started.elapsed(), n - k);
        match self.snapshot {
            Some(spp) => {
                let mut settings = member_record(&options.path, spp, k, time);
                // Every snapshot its own streams, independent of the records' and of each other's.
                let tag = 0x736e_6170_7368_6f74 ^ (self.snapshots.len() as u64 + 1);
                settings.seed = crate::rng::mix64(settings.seed ^ tag);
                settings
            }
            None => member_record(&options.path, self.spp, k, time),
        }
    }

    /// Count a record of one of `n` observations (named `name`), and what the time limit left of it.
    fn account(
        &mut self,
        options: &FitOptions,
        statistics: &RecordStatistics,
        (n, name): (usize, &str),
    ) -> Result<(), FitError> {
        self.seconds += statistics.seconds;
        self.paths += statistics.paths;
        let observation = (n > 1).then(|| name.to_string());
        let planned = self.snapshot.unwrap_or(self.spp);
        self.cuts
            .extend(check_cut(&options.path, statistics, planned, observation)?);
        Ok(())
    }

    /// The fit stops at the time limit, for `reason`.
    fn time_limit(&mut self, reason: TimeLimit) -> Next {
        self.time_limited = true;
        Next::Stop(End::TimeLimit(reason))
    }

    /// The fewest samples per pixel the records of `problem` hold.
    fn held(problem: &JointProblem<PathModel>) -> u64 {
        problem
            .members()
            .iter()
            .map(|m| m.model().settings().spp)
            .min()
            .unwrap_or(0)
    }

    /// Whether the next records, of `spp` samples per pixel, fit the memory limit: each extrapolated from
    /// its last record.
    fn check_memory(
        problem: &JointProblem<PathModel>,
        options: &PathFitOptions,
        spp: u64,
    ) -> Result<(), FitError> {
        let several = problem.members().len() > 1;
        for (member, name) in problem.members().iter().zip(problem.names()) {
            let model = member.model();
            let last = model.statistics();
            let needed = last.bytes as f64 / model.settings().spp as f64 * spp as f64;
            if needed > options.max_bytes as f64 {
                let e = RecordError::Memory {
                    spp,
                    needed: needed / 1e9,
                    limit: options.max_bytes as f64 / 1e9,
                    per_sample: last.contributions as f64 / last.paths.max(1) as f64,
                    pixels: model.computed_pixels().len(),
                };
                let text = match several {
                    true => format!("observation `{name}`: {e}"),
                    false => e.to_string(),
                };
                return Err(PathError::Record(text).into());
            }
        }
        Ok(())
    }

    /// The records have settled at the full count: a snapshot where the records' own noise is more
    /// than the target share of either coefficient's variance ([`snapshot_spp`]), with the samples
    /// that bring it there (as many as the time limit allows); otherwise the fit is done.
    fn plan_snapshot(
        &mut self,
        problem: &JointProblem<PathModel>,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Next {
        let path = &options.path;
        let Some(plan) = snapshot_spp(problem, p, path) else {
            return Next::Settled;
        };
        let wanted = plan.spp;
        // A solve on a snapshot is cheap (its moments, not its paths): the snapshot may take most of
        // what is left of the limit.
        let elapsed = self.started.elapsed();
        self.records_end = path
            .time_limit
            .map(|t| elapsed + t.saturating_sub(elapsed).mul_f64(SNAPSHOT_SHARE));
        let last: Vec<&RecordStatistics> = problem
            .members()
            .iter()
            .map(|m| m.model().statistics())
            .collect();
        let spp = affordable_spp(self.records_end, elapsed, &last, problem, path).min(wanted);
        let held = Self::held(problem);
        if spp <= held {
            self.short = Some(format!(
                "no snapshot: the {wanted} spp that the target share asks for do not fit the time limit"
            ));
            return Next::Settled;
        }
        if spp < wanted {
            self.short = Some(format!(
                "the snapshot holds {spp} of the {wanted} spp that the target share asks for (the time limit)"
            ));
        } else if plan.capped {
            self.short = Some(format!(
                "the snapshot holds {spp} spp, {MAX_SNAPSHOT_FACTOR} times the records' {}: the target share asks for more, so the model's share stays above it",
                path.spp
            ));
        }
        self.snapshot = Some(spp);
        Next::Rebuild
    }

    /// The solve on a snapshot left its trusted region: another snapshot at the estimate, with as many
    /// samples, up to [`MAX_SNAPSHOTS`] and the time limit; otherwise the fit stops unsettled.
    fn snapshot_again(&mut self, problem: &JointProblem<PathModel>) -> Next {
        let spp = Self::held(problem);
        let paths: u64 = problem
            .members()
            .iter()
            .map(|m| m.model().computed_pixels().len() as u64 * spp)
            .sum();
        let last = problem.members().iter().map(|m| m.model().statistics());
        let elapsed = self.started.elapsed();
        if self.snapshots.len() >= MAX_SNAPSHOTS {
            return Next::Stop(End::RecordLimit);
        }
        if !record_ends_in_time(self.records_end, elapsed, last, paths) {
            return self.time_limit(TimeLimit::NextPast { spp });
        }
        self.snapshot = Some(spp);
        Next::Rebuild
    }

    /// The progress line of a solve on the records.
    fn say(
        &self,
        problem: &JointProblem<PathModel>,
        p: [f64; 2],
        iterations: usize,
        step: f64,
        settled: bool,
    ) {
        let step =
            crate::fit::describe::finite_or(step, "infinitely many (no standard error)", |x| {
                format!("{x:.2}")
            });
        let (ess, held) = (self.ess, Self::held(problem));
        let (what, n) = match self.snapshots.len() {
            0 => ("record", self.records.len()),
            k => ("snapshot", k),
        };
        let settled = if settled { ", settled" } else { "" };
        let r = problem.reference_at();
        let line = match problem.members().len() {
            1 => format!(
                "{what} {n} ({held} spp) at ({:.4e}, {:.4e}): estimate ({:.4e}, {:.4e}) after {iterations} iterations, relative ESS {ess:.3}, {step} standard errors away{settled}",
                r[0].exp(),
                r[1].exp(),
                p[0].exp(),
                p[1].exp()
            ),
            _ => format!(
                "{what}s {n} ({held} spp at the fewest): estimate ({:.4e}, {:.4e}) after {iterations} iterations, smallest relative ESS {ess:.3}, {step} standard errors away{settled}",
                p[0].exp(),
                p[1].exp()
            ),
        };
        self.progress.println(&line);
    }
}

/// The smallest relative effective sample size of the records of `problem` at `p`.
fn smallest_ess(problem: &JointProblem<PathModel>, p: [f64; 2]) -> f64 {
    let m = problem.material_at(p);
    problem
        .members()
        .iter()
        .map(|member| member.model().relative_ess(&m))
        .fold(f64::INFINITY, f64::min)
}

/// The distance of the estimate `p` from the records' reference in its standard errors (the larger of
/// the two coefficients). Undefined standard errors make it infinite; infinite ones (the record's noise
/// hides the curvature) make it 0, so that the record counts as settled and the next one has more
/// samples: re-recording with as few would only let the estimate wander along the valley (measured: an
/// RGB fit's G channel went to 2.7 times its truth).
fn step_in_stderr(problem: &JointProblem<PathModel>, p: [f64; 2]) -> f64 {
    let stats = covariance_at(problem, p, ln_bounds().0);
    if stats.at_lower.contains(&true) {
        // At a limit the record counts as settled (its step is 0): the free coefficient's conditional
        // standard error is for the report, not for this rule.
        return 0.0;
    }
    let se = noise_at(problem, p, &stats).map_or(stats.se_log, |n| n.stats.se_log);
    let r = problem.reference_at();
    let steps = [(p[0] - r[0]).abs() / se[0], (p[1] - r[1]).abs() / se[1]];
    // Where a standard error is undefined (NaN) the step counts as far.
    if steps.iter().any(|s| s.is_nan()) {
        f64::INFINITY
    } else {
        steps[0].max(steps[1])
    }
}

/// The share of what is left of a fit's time limit that a snapshot may take: its solve evaluates
/// moments, not paths, and takes next to nothing.
pub const SNAPSHOT_SHARE: f64 = 0.9;

/// The samples per pixel of a snapshot at `p` that bring the records' share of the variance of each
/// coefficient down to `options.model_noise_share` (the variance of the model's estimate falls as
/// `1 / spp`), with [`SNAPSHOT_MARGIN`], in whole batches, at most [`MAX_SNAPSHOT_FACTOR`] times
/// `options.spp` (the plan says whether that cap cut them). `None` where the share is met already (or asks for no bound: a share of 1), or no
/// coefficient has both shares (at a limit, or no standard error).
fn snapshot_spp(
    problem: &JointProblem<PathModel>,
    p: [f64; 2],
    options: &PathFitOptions,
) -> Option<SnapshotPlan> {
    let share = options.model_noise_share;
    if share >= 1.0 {
        return None;
    }
    let stats = covariance_at(problem, p, ln_bounds().0);
    let noise = noise_at(problem, p, &stats)?;
    // The model's variance may be `odds` times the observation's.
    let odds = share / (1.0 - share);
    let ratio = (0..2)
        .filter(|&k| !stats.at_lower[k])
        .map(|k| (noise.model[k], noise.observation[k]))
        .filter(|(m, o)| m.is_finite() && o.is_finite())
        .map(|(m, o)| m * m / (odds * o * o))
        .fold(0.0f64, f64::max);
    if ratio.is_nan() || ratio <= 1.0 {
        return None;
    }
    let held = Recording::held(problem) as f64;
    let batches = options.batches;
    let most = MAX_SNAPSHOT_FACTOR * options.spp;
    let wanted = (held * ratio * SNAPSHOT_MARGIN / batches as f64).ceil();
    // `wanted` may be infinite (an observation without noise): the cap decides.
    let asked = (wanted as u64).saturating_mul(batches);
    Some(SnapshotPlan {
        spp: asked.min(most),
        capped: asked > most,
    })
}

/// The samples of a snapshot that the target share asks for ([`snapshot_spp`]).
#[derive(Debug, Clone, Copy)]
struct SnapshotPlan {
    /// Samples per pixel, at most [`MAX_SNAPSHOT_FACTOR`] times the fit's.
    spp: u64,
    /// Whether the cap cut them: the model's share then stays above the target.
    capped: bool,
}

/// The most samples per pixel (in whole batches) a snapshot of every image started at `elapsed` can
/// make by `end`, at the speed of the last records `last`; unbounded without a limit.
fn affordable_spp(
    end: Option<Duration>,
    elapsed: Duration,
    last: &[&RecordStatistics],
    problem: &JointProblem<PathModel>,
    options: &PathFitOptions,
) -> u64 {
    let Some(end) = end else {
        return u64::MAX;
    };
    let (seconds, done) = last
        .iter()
        .fold((0.0, 0u64), |(s, n), r| (s + r.seconds, n + r.paths));
    let pixels: u64 = problem
        .members()
        .iter()
        .map(|m| m.model().computed_pixels().len() as u64)
        .sum();
    let per_path = seconds / done.max(1) as f64;
    let left = end.saturating_sub(elapsed).as_secs_f64();
    let spp = (left / (per_path * pixels.max(1) as f64)).floor();
    (spp as u64 / options.batches) * options.batches
}

/// The samples of the first record: a sixteenth of the final count, in whole batches of at least
/// [`MIN_BATCH_SAMPLES`] samples.
fn first_spp(options: &PathFitOptions) -> u64 {
    let per_batch =
        (options.spp / FIRST_RECORD_FRACTION / options.batches.max(1)).max(MIN_BATCH_SAMPLES);
    (per_batch * options.batches).min(options.spp)
}

/// The record settings of image `k` at `spp` samples per pixel, the record stopping after
/// `time_limit`: the first image's streams are those of a fit of it alone, every other image's its
/// own (mixed with a fixed tag, so that a record never repeats the streams of a `sssfit render` with
/// the same seed).
fn member_record(
    options: &PathFitOptions,
    spp: u64,
    k: usize,
    time_limit: Option<Duration>,
) -> RecordSettings {
    let seed = crate::rng::mix64(options.seed ^ 0x7061_7468_5f72_6563);
    RecordSettings {
        spp,
        batches: options.batches,
        seed: match k {
            0 => seed,
            _ => crate::rng::mix64(seed ^ (k as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
        },
        max_bytes: options.max_bytes,
        time_limit,
    }
}

/// When (from the fit's start) records started at `elapsed` must end: after a share [`RECORD_SHARE`]
/// of what is left of the limit, the rest being for the solve on them. None without a limit.
fn records_end(options: &PathFitOptions, elapsed: Duration) -> Option<Duration> {
    options
        .time_limit
        .map(|t| elapsed + t.saturating_sub(elapsed).mul_f64(RECORD_SHARE))
}

/// The time a record started at `elapsed` (from the fit's start) may take, of records that must end at
/// `end` ([`records_end`]): what is left until then, shared equally among the `records` made one after
/// another from now on.
fn record_time(end: Option<Duration>, elapsed: Duration, records: usize) -> Option<Duration> {
    // At least one record shares the time.
    let records = records.max(1) as u32;
    end.map(|e| e.saturating_sub(elapsed) / records)
}

/// A record of `planned` samples per pixel (`statistics`): where the time limit stopped it with fewer
/// samples in each batch than the model's standard errors need ([`MIN_BATCH_SAMPLES`], or the planned
/// count if that is smaller), an error; otherwise, for a record it stopped, what it holds.
fn check_cut(
    options: &PathFitOptions,
    statistics: &RecordStatistics,
    planned: u64,
    observation: Option<String>,
) -> Result<Option<Cut>, FitError> {
    if !statistics.time_limited {
        return Ok(None);
    }
    let (held, batches) = (statistics.spp, options.batches);
    let needed = MIN_BATCH_SAMPLES.min(planned / batches);
    if held / batches < needed {
        return Err(PathError::TooFewSamples {
            observation,
            limit: options.time_limit.map_or(0.0, |t| t.as_secs_f64()),
            planned,
            held,
            batches,
            needed,
        }
        .into());
    }
    Ok(Some(Cut {
        observation,
        held,
        planned,
        batches,
    }))
}

/// Whether a record of `paths` paths, started at `elapsed`, ends by `end` (the records' share of the
/// time limit, [`records_end`]) at the speed of the last records (`last`, one per image). A record
/// stops at its end with fewer samples in its batches; one that would not hold the samples planned is
/// not started, and the fit keeps the record it has.
fn record_ends_in_time<'a>(
    end: Option<Duration>,
    elapsed: Duration,
    last: impl IntoIterator<Item = &'a RecordStatistics>,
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

/// Whether a fit ended with a coefficient at its lower limit.
fn at_lower_limit(f: &ChannelFit) -> bool {
    let limit = SIGMA_RANGE.0 * (1.0 + 1e-6);
    f.sigma_a <= limit || f.sigma_s <= limit
}

/// Step 1: the (joint) directional-dipole fit of the images with a coarse fixed rule, where it applies
/// (every scene a sphere under a directional light) and converges inside the range; otherwise the
/// initial guess. Returns the start and what it is.
fn dipole_start(
    observations: &[JointObservation],
    channel: &str,
    options: &FitOptions,
    init: [f64; 2],
) -> ([f64; 2], String) {
    // The dipole models' image integral needs a directional light and a sphere.
    let directional = observations.iter().all(|o| {
        o.scene.directional_light().is_some()
            && matches!(o.scene.body, crate::scene::Body::Sphere(_))
    });
    if options.path.start == PathStart::Init || !directional {
        return (init, "initial guess".into());
    }
    // Only a first guess is needed: a coarse fixed rule (no error control).
    let dipole = FitOptions {
        method: Method::Lm,
        integrator: IntegratorConfig {
            samples: START_SAMPLES,
            tolerance: None,
            ..options.integrator
        },
        ..options.clone()
    };
    let rule = Recentring::new(BssrdfKind::Directional);
    let fit = driver::fit_from(rule, observations, channel, &dipole, init);
    let joint = if observations.len() > 1 { "joint " } else { "" };
    match fit {
        Ok((f, _)) if f.converged && !at_lower_limit(&f) => (
            [f.sigma_a, f.sigma_s],
            format!("{joint}directional-dipole fit"),
        ),
        Ok(_) if joint.is_empty() => (
            init,
            "initial guess (the directional-dipole fit ended on a boundary)".into(),
        ),
        Err(_) if joint.is_empty() => (
            init,
            "initial guess (the directional-dipole fit failed)".into(),
        ),
        _ => (
            init,
            "initial guess (the joint directional-dipole fit failed or ended on a boundary)".into(),
        ),
    }
}

impl Rebuild for Recording {
    type Model = PathModel;
    // The path fits start every solve at the cold damping (the records change between phases).
    const CARRY_DAMPING: bool = false;

    /// The fit's time limit bounds its solves too: a solve on a record reweights every path at each
    /// evaluation (a 2 s fit's solve had run 46 iterations, 15 s past its limit).
    fn deadline(&self, options: &FitOptions) -> Option<Instant> {
        options.path.time_limit.map(|t| self.started + t)
    }

    fn kind(&self) -> ModelKind {
        ModelKind::Path
    }

    fn describe(&self, options: &FitOptions) -> (String, usize, Option<f64>) {
        ("path".to_string(), options.path.spp as usize, None)
    }

    fn check(&self, options: &FitOptions) -> Result<(), FitError> {
        Ok(options.path.validate()?)
    }

    fn start(
        &mut self,
        observations: &[JointObservation],
        channel: &str,
        options: &FitOptions,
        init: [f64; 2],
    ) -> Result<[f64; 2], FitError> {
        let (p0, what) = dipole_start(observations, channel, options, init);
        self.start = (p0, what, self.started.elapsed().as_secs_f64());
        Ok(p0)
    }

    /// Step 2: the first records, the images sharing the records' part of the time limit.
    fn build(
        &mut self,
        observations: &[JointObservation],
        reference: &Material,
        options: &FitOptions,
    ) -> Result<Vec<PathModel>, FitError> {
        self.records_end = records_end(&options.path, self.started.elapsed());
        let n = observations.len();
        let mut models = Vec::with_capacity(n);
        for (k, o) in observations.iter().enumerate() {
            let settings = self.settings(options, k, n);
            let model = PathModel::record(&o.scene, reference, settings, &self.progress)
                .map_err(|e| PathError::Record(e.to_string()))?;
            self.account(options, model.statistics(), (n, &o.name))?;
            models.push(model);
        }
        self.records
            .push(models.iter().map(|m| m.settings().spp).min().unwrap_or(0));
        Ok(models)
    }

    /// Steps 3 and 4: settled, or a limit, or re-record (with more samples once settled).
    fn next(
        &mut self,
        problem: &JointProblem<PathModel>,
        phase: Phase,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Result<Next, FitError> {
        self.ess = smallest_ess(problem, p);
        let step = step_in_stderr(problem, p);
        // A solve cut by the deadline has not settled, whatever its step.
        let cut = phase.solve.stop == SolverStop::Lm(LmTermination::TimeLimit);
        let settled = (self.ess >= SETTLED_ESS || step <= SETTLED_STEP)
            && !on_trust_face(p, &phase.bounds)
            && !phase.solve.left_trust
            && !cut;
        self.say(problem, p, phase.solve.iterations, step, settled);
        let path = &options.path;
        let snapshot = problem.members().iter().any(|m| m.model().is_snapshot());
        if settled && (snapshot || Self::held(problem) == path.spp) {
            if snapshot && !self.cuts.is_empty() {
                let cuts = std::mem::take(&mut self.cuts);
                let held: Vec<String> = cuts.iter().map(|c| c.to_string()).collect();
                self.short = Some(format!(
                    "the time limit cut the snapshot: it holds {}",
                    held.join("; ")
                ));
            }
            return Ok(match snapshot {
                true => Next::Settled,
                false => self.plan_snapshot(problem, p, options),
            });
        }
        if snapshot {
            return Ok(self.snapshot_again(problem));
        }
        if !self.cuts.is_empty() {
            let cuts = std::mem::take(&mut self.cuts);
            return Ok(self.time_limit(TimeLimit::Cut(cuts)));
        }
        if path.time_limit.is_some_and(|t| self.started.elapsed() >= t) {
            return Ok(self.time_limit(TimeLimit::Passed));
        }
        if self.records.len() >= path.max_records {
            return Ok(Next::Stop(End::RecordLimit));
        }
        self.unsettled = if settled { 0 } else { self.unsettled + 1 };
        if settled || self.unsettled >= UNSETTLED_RECORDS {
            self.spp = (self.spp * 4).min(path.spp);
            self.unsettled = 0;
        }
        let paths: u64 = problem
            .members()
            .iter()
            .map(|m| m.model().computed_pixels().len() as u64 * self.spp)
            .sum();
        let elapsed = self.started.elapsed();
        self.records_end = records_end(path, elapsed);
        let last = problem.members().iter().map(|m| m.model().statistics());
        if !record_ends_in_time(self.records_end, elapsed, last, paths) {
            let spp = self.spp;
            return Ok(self.time_limit(TimeLimit::NextPast { spp }));
        }
        Self::check_memory(problem, path, self.spp)?;
        Ok(Next::Rebuild)
    }

    fn rebuild(
        &mut self,
        problem: &mut JointProblem<PathModel>,
        reference: &Material,
        options: &FitOptions,
    ) -> Result<(), FitError> {
        let n = problem.members().len();
        let names = problem.names().to_vec();
        for (k, member) in problem.members_mut().iter_mut().enumerate() {
            let settings = self.settings(options, k, n);
            let model = member.model_mut();
            let made = match self.snapshot {
                Some(_) => PathModel::snapshot(model.scene(), reference, settings, &self.progress)
                    .map(|snapshot| *model = snapshot),
                None => model.rerecord(reference, settings, &self.progress),
            };
            made.map_err(|e| PathError::Record(e.to_string()))?;
            self.account(options, model.statistics(), (n, &names[k]))?;
        }
        match self.snapshot {
            Some(_) => self.snapshots.push(Self::held(problem)),
            None => self.records.push(Self::held(problem)),
        }
        Ok(())
    }

    fn at_optimum(
        &mut self,
        _problem: &mut JointProblem<PathModel>,
        _p: [f64; 2],
        _options: &FitOptions,
    ) -> Result<AtOptimum, FitError> {
        Ok(AtOptimum::Done)
    }

    fn report(
        &self,
        problem: &JointProblem<PathModel>,
        p: [f64; 2],
        optimum: &Optimum,
        fit: &mut ChannelFit,
    ) {
        fit.termination.records = Some(Records {
            spp: self.records.clone(),
            snapshots: self.snapshots.clone(),
            images: problem.members().len(),
            ess: self.ess,
        });
        let sigma = [p[0].exp(), p[1].exp()];
        let se = optimum.stats.se_log;
        let r = problem.reference_at();
        let steps = [(p[0] - r[0]).abs() / se[0], (p[1] - r[1]).abs() / se[1]];
        let (model, observation) = optimum
            .shares
            .unwrap_or(([f64::INFINITY; 2], [f64::INFINITY; 2]));
        let last: Vec<&RecordStatistics> = problem
            .members()
            .iter()
            .map(|m| m.model().statistics())
            .collect();
        fit.path = Some(PathFitDetails {
            start: self.start.0,
            start_from: self.start.1.clone(),
            records: self.records.clone(),
            paths: self.paths,
            record_seconds: self.seconds,
            start_seconds: self.start.2,
            contributions: last.iter().map(|s| s.contributions).sum(),
            record_bytes: last.iter().map(|s| s.bytes).sum(),
            model_stderr: [sigma[0] * model[0], sigma[1] * model[1]],
            observation_stderr: [sigma[0] * observation[0], sigma[1] * observation[1]],
            snapshots: self.snapshots.clone(),
            model_noise_share: self.target_share,
            variance_share: [0, 1].map(|k| {
                let (m, o) = (model[k] * model[k], observation[k] * observation[k]);
                m / (m + o)
            }),
            snapshot_note: self.short.clone(),
            relative_ess: smallest_ess(problem, p),
            last_step_in_stderr: steps[0].max(steps[1]),
            time_limited: self.time_limited,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
