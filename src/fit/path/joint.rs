//! Joint fits with the path model: one record per image, re-recorded together at the joint estimate.
//!
//! The steps of a single path fit (the parent module), over every image at once:
//!
//! 1. **Start** from the joint directional-dipole fit of the images (or the initial guess).
//! 2. **Record** every image's paths at the current estimate, each with its own random streams (the
//!    images' model noises are then independent, and their information adds).
//! 3. **Solve** the joint problem with the reweighted models; a trial point must be trusted by every
//!    image's record.
//! 4. **Re-record** every image at the estimate unless the records are *settled*: the relative
//!    effective sample size at the estimate is at least [`SETTLED_ESS`] for every record, or the
//!    estimate is within [`SETTLED_STEP`] joint standard errors of the records' reference. Settled
//!    records are followed by ones with 4 times the samples, up to the asked-for count.
//!
//! The standard errors are the sandwich of the single fit with every image's two meats (observation and
//! record) summed, and the expected normal matrix of the joint problem.

use super::super::joint::{JointObservation, JointProblem, channel_of, joint_fit_from};
use super::super::statistics::{boundary_termination, covariance_at};
use super::{
    AnyModel, ChannelFit, Counts, FitError, FitOptions, FitProblem, Noise, PathFitDetails,
    PathFitOptions, PathStart, SETTLED_ESS, SETTLED_STEP, START_SAMPLES, at_lower_limit, meats,
    path_error, record_ends_in_time, sandwich,
};
use crate::fit::LeastSquares;
use crate::fit::{
    Start, channel_fit, check_range, ln_bounds, observation_weights, on_trust_face, solve,
};
use crate::material::Material;
use crate::models::ModelKind;
use crate::path_model::PathModel;
use crate::path_model::record::RecordSettings;
use crate::progress::Progress;
use nalgebra::Matrix2;
use std::time::Instant;

/// The path model of a member of a joint path problem.
fn path_of(member: &FitProblem) -> &PathModel {
    match member.model() {
        AnyModel::Path(m) => m,
        AnyModel::Bssrdf(_) => unreachable!("a joint path fit's members have path models"),
    }
}

/// The record settings of image `k` at `spp` samples, stopping after `time_limit`: the fit's, with
/// streams of the image's own.
fn member_record(
    options: &FitOptions,
    spp: u64,
    k: usize,
    time_limit: Option<std::time::Duration>,
) -> RecordSettings {
    let s = options.path.record(spp, time_limit);
    RecordSettings {
        seed: crate::rng::mix64(s.seed ^ (k as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)),
        ..s
    }
}

/// What the record of observation `name` holds if the time limit stopped it ([`PathFitOptions`]'s
/// check, its error naming the observation).
fn cut_of(
    options: &FitOptions,
    model: &PathModel,
    planned: u64,
    name: &str,
) -> Result<Option<String>, FitError> {
    match options.path.check_cut(model, planned) {
        Ok(cut) => Ok(cut.map(|c| format!("`{name}`: {c}"))),
        Err(FitError::Path(m)) => Err(FitError::Path(format!("observation `{name}`: {m}"))),
        Err(e) => Err(e),
    }
}

/// The joint covariance at `p`: every image's meats summed, the joint expected normal matrix.
fn joint_noise(problem: &JointProblem, observations: &[JointObservation], p: [f64; 2]) -> Noise {
    let stats = covariance_at(problem, p, ln_bounds().0);
    let (mut obs, mut model) = (Matrix2::zeros(), Matrix2::zeros());
    for (member, o) in problem.members().iter().zip(observations) {
        let cost: f64 = member.residuals(p).iter().map(|r| r * r).sum();
        let (mo, mm) = meats(member, path_of(member), &o.observation, p, cost);
        obs += mo;
        model += mm;
    }
    let expected = problem.objective(p).expected_normal.unwrap_or(stats.jtj);
    sandwich(&stats, expected, obs, model)
}

/// The estimate's distance from the records' reference in joint standard errors (as the single fit's
/// rule: undefined standard errors count as far, infinite ones as settled).
fn step_in_stderr(problem: &JointProblem, observations: &[JointObservation], p: [f64; 2]) -> f64 {
    let stats = joint_noise(problem, observations, p).stats;
    if stats.at_lower.contains(&true) {
        // At a limit the records count as settled (as the single fit's rule).
        return 0.0;
    }
    let se = stats.se_log;
    let r = problem.reference_at();
    let steps = [(p[0] - r[0]).abs() / se[0], (p[1] - r[1]).abs() / se[1]];
    if steps.iter().any(|s| s.is_nan()) {
        f64::INFINITY
    } else {
        steps[0].max(steps[1])
    }
}

/// Fit channel `channel` of several observations with the path model from one start.
pub(in crate::fit) fn fit_path_joint_from(
    observations: &[JointObservation],
    channel: &str,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, JointProblem), FitError> {
    let start = Instant::now();
    options.path.validate()?;
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.to_string(),
        reason,
    };
    // 1. The start: the joint directional-dipole fit with a coarse quadrature.
    let directional = observations
        .iter()
        .all(|o| o.scene.directional_light().is_some());
    let (p0, start_from) = if options.path.start == PathStart::Init || !directional {
        (init, "initial guess")
    } else {
        let dipole = FitOptions {
            method: super::super::Method::Lm,
            integrator: crate::forward::IntegratorConfig {
                samples: START_SAMPLES,
                // A fixed coarse rule: only a first guess is needed (no error control).
                tolerance: None,
                ..options.integrator
            },
            ..options.clone()
        };
        match joint_fit_from(observations, ModelKind::Directional, channel, &dipole, init) {
            Ok((f, _)) if f.converged && !at_lower_limit(&f) => {
                ([f.sigma_a, f.sigma_s], "joint directional-dipole fit")
            }
            _ => (
                init,
                "initial guess (the joint directional-dipole fit failed or ended on a boundary)",
            ),
        }
    };
    let start_seconds = start.elapsed().as_secs_f64();
    // 2. The first records.
    let progress = if options.path.show_progress {
        Progress::new(0, "record", false)
    } else {
        Progress::hidden()
    };
    let scene = &observations[0].scene;
    let reference = Material::new(p0[0], p0[1], scene.g, scene.eta).map_err(FitError::Init)?;
    let mut spp = options.path.first_spp();
    let mut members = Vec::with_capacity(observations.len());
    let mut cuts = Vec::new();
    // The images share the records' part of the time limit.
    let end = options.path.records_end(start.elapsed());
    for (k, o) in observations.iter().enumerate() {
        let values = channel_of(&o.observation, channel).expect("the channels were checked");
        let time = PathFitOptions::record_time(end, start.elapsed(), observations.len() - k);
        let model = PathModel::record(
            &o.scene,
            &reference,
            member_record(options, spp, k, time),
            &progress,
        )
        .map_err(path_error)?;
        cuts.extend(cut_of(options, &model, spp, &o.name)?);
        members.push(FitProblem::with_model(
            AnyModel::Path(model),
            o.observation.pixels.clone(),
            &values.values,
            observation_weights(&o.observation, options),
        ));
    }
    let names = observations.iter().map(|o| o.name.clone()).collect();
    let mut problem = JointProblem::new(members, names)?;
    // 3. Solves and records until full records are settled.
    let mut p = [p0[0].ln(), p0[1].ln()];
    let scale = problem.cost(p).max(f64::MIN_POSITIVE);
    let mut counts = Counts {
        residual_evaluations: 1,
        ..Counts::default()
    };
    let held = |problem: &JointProblem| {
        problem
            .members()
            .iter()
            .map(|m| path_of(m).settings().spp)
            .min()
            .unwrap_or(0)
    };
    let mut records = vec![held(&problem)];
    let (termination, converged, time_limited) = loop {
        let bounds = problem.trust_bounds();
        let s = solve(
            &problem,
            options.method,
            p,
            scale,
            Start {
                first: records.len() == 1,
                damping: None,
            },
            bounds,
            options.max_iterations,
        )
        .map_err(diverged)?;
        counts.add(&s);
        p = s.p;
        check_range(p, &diverged)?;
        let m = problem.material_at(p);
        let ess = problem
            .members()
            .iter()
            .map(|member| path_of(member).relative_ess(&m))
            .fold(f64::INFINITY, f64::min);
        let step = step_in_stderr(&problem, observations, p);
        let settled = (ess >= SETTLED_ESS || step <= SETTLED_STEP)
            && !on_trust_face(p, &bounds)
            && !s.left_trust;
        let step_text =
            crate::fit::describe::finite_or(step, "infinitely many (no standard error)", |x| {
                format!("{x:.2}")
            });
        let fewest = held(&problem);
        progress.println(&format!(
            "records {} ({fewest} spp at the fewest): estimate ({:.4e}, {:.4e}) after {} iterations, smallest relative ESS {ess:.3}, {step_text} standard errors away{}",
            records.len(),
            p[0].exp(),
            p[1].exp(),
            s.iterations,
            if settled { ", settled" } else { "" }
        ));
        let describe = |what: &str| {
            format!(
                "{}; {what} after {} records of every image ({} spp), smallest relative ESS {ess:.3} at the estimate",
                s.termination,
                records.len(),
                records
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        if settled && fewest == options.path.spp {
            break (describe("settled"), s.converged, false);
        }
        if !cuts.is_empty() {
            let what = format!(
                "time limit reached: the last records hold fewer samples than planned ({})",
                cuts.join("; ")
            );
            break (describe(&what), false, true);
        }
        if options
            .path
            .time_limit
            .is_some_and(|t| start.elapsed() >= t)
        {
            break (describe("time limit reached"), false, true);
        }
        if records.len() >= options.path.max_records {
            break (describe("record limit reached, not settled"), false, false);
        }
        if settled {
            spp = (spp * 4).min(options.path.spp);
        }
        let paths: u64 = problem
            .members()
            .iter()
            .map(|m| path_of(m).computed_pixels().len() as u64 * spp)
            .sum();
        let last = problem.members().iter().map(|m| path_of(m).statistics());
        let end = options.path.records_end(start.elapsed());
        if !record_ends_in_time(end, start.elapsed(), last, paths) {
            let what =
                format!("time limit reached (the next records, of {spp} spp, would end past it)");
            break (describe(&what), false, true);
        }
        let images = problem.members().len();
        for (k, member) in problem.members_mut().iter_mut().enumerate() {
            let AnyModel::Path(model) = member.model_mut() else {
                unreachable!("a joint path fit's members have path models")
            };
            let time = PathFitOptions::record_time(end, start.elapsed(), images - k);
            let next = member_record(options, spp, k, time);
            let needed = model.statistics().bytes as f64 / model.settings().spp as f64 * spp as f64;
            if needed > next.max_bytes as f64 {
                return Err(FitError::Path(format!(
                    "observation `{}`: a record of {spp} samples per pixel needs about {:.2} GB, more than the limit of {:.2} GB",
                    observations[k].name,
                    needed / 1e9,
                    next.max_bytes as f64 / 1e9
                )));
            }
            model.rerecord(&m, next, &progress).map_err(path_error)?;
            cuts.extend(cut_of(options, model, spp, &observations[k].name)?);
        }
        records.push(held(&problem));
    };
    // 4. The statistics at the optimum, with every record's noise.
    let noise = joint_noise(&problem, observations, p);
    let mut fit = channel_fit(channel, p, &noise.stats, &counts, init);
    let shares: Vec<_> = problem
        .members()
        .iter()
        .zip(problem.names())
        .map(|(m, name)| super::super::joint::observation_fit(m, name, p))
        .collect();
    fit.e_prime = shares
        .iter()
        .map(|s| s.e_prime * s.pixels as f64)
        .sum::<f64>()
        / fit.pixels as f64;
    fit.observations = shares;
    let boundary = boundary_termination(noise.stats.at_lower);
    fit.termination = boundary.map_or(termination, str::to_string);
    fit.converged = (converged && !time_limited) || boundary.is_some();
    let sigma = [p[0].exp(), p[1].exp()];
    let r = problem.reference_at();
    let steps = [
        (p[0] - r[0]).abs() / noise.stats.se_log[0],
        (p[1] - r[1]).abs() / noise.stats.se_log[1],
    ];
    let m = problem.material_at(p);
    let models: Vec<&PathModel> = problem.members().iter().map(path_of).collect();
    fit.path = Some(PathFitDetails {
        start: p0,
        start_from: start_from.to_string(),
        records,
        paths: models.iter().map(|m| m.statistics().paths).sum(),
        record_seconds: models.iter().map(|m| m.statistics().seconds).sum(),
        start_seconds,
        contributions: models.iter().map(|m| m.statistics().contributions).sum(),
        record_bytes: models.iter().map(|m| m.statistics().bytes).sum(),
        model_stderr: [sigma[0] * noise.model[0], sigma[1] * noise.model[1]],
        observation_stderr: [
            sigma[0] * noise.observation[0],
            sigma[1] * noise.observation[1],
        ],
        relative_ess: models
            .iter()
            .map(|model| model.relative_ess(&m))
            .fold(f64::INFINITY, f64::min),
        last_step_in_stderr: steps[0].max(steps[1]),
        time_limited,
    });
    fit.wall_seconds = start.elapsed().as_secs_f64();
    Ok((fit, problem))
}
