//! The one fit driver: every model, one image or several.
//!
//! For every channel and every start: the rule's start point, the models built there, then phases of
//! solve and rebuild until the rule says the estimate has settled (or a limit), the rule's check at the
//! optimum (which may rebuild there and run the phases again), and the statistics at the optimum. The
//! start with the lowest cost is kept. Every evaluation of every phase is counted.

use super::interval::{Interval, intervals};
use super::joint::{JointObservation, JointProblem, check_material, joint_channels};
use super::noise::{NOISE_FREE, SETTLED, estimate, variances, weight_change};
use super::options::{FitError, FitOptions, Method, NoiseModel, ObservationError};
use super::photometry::{Kind, Photometry};
use super::problem::LeastSquares;
use super::rebuild::{AtOptimum, Next, Phase, Rebuild};
use super::report::{
    ChannelFit, Counts, Covariance, End, FitReport, NoiseFit, ObservationFit, ObservationInfo,
    Solve, Termination,
};
use super::solve::{Start, check_range, solve};
use super::statistics::{Optimum, at_optimum};
use crate::material::Material;
use std::time::Instant;

/// A finished fit with its problems: the report and, per channel, the joint problem at the optimum
/// (its members' models as the fit left them, for predictions and further analysis).
#[derive(Debug, Clone)]
pub struct Fitted<M: crate::image_model::ImageModel> {
    /// The report.
    pub report: FitReport,
    /// Per channel, the problem at the optimum.
    pub problems: Vec<JointProblem<M>>,
}

/// How the phases of one run ended.
struct Phases {
    p: [f64; 2],
    counts: Counts,
    last: Solve,
    end: End,
}

impl Phases {
    /// These phases, after the `earlier` ones (their counts added).
    fn after(mut self, earlier: &Phases) -> Phases {
        self.counts.phases += earlier.counts.phases;
        self.counts.iterations += earlier.counts.iterations;
        self.counts.residual_evaluations += earlier.counts.residual_evaluations;
        self.counts.jacobian_evaluations += earlier.counts.jacobian_evaluations;
        self
    }
}

/// The most times the weights of a noise model are made again from the prediction.
const MAX_REWEIGHTINGS: usize = 12;

/// The phases of a rule from `p` (log space): solve within the trust box of the current models, then
/// settle, rebuild the models at the estimate, or stop, as the rule says.
fn run_phases<R: Rebuild>(
    rule: &mut R,
    problem: &mut JointProblem<R::Model>,
    mut p: [f64; 2],
    options: &FitOptions,
    diverged: &impl Fn(String) -> FitError,
) -> Result<Phases, FitError> {
    // The cost at the start normalises the argmin solvers' cost (their tolerances are absolute);
    // Levenberg-Marquardt's tests are relative, and it does not evaluate it. Its evaluation counts.
    let normalised = options.method != Method::Lm;
    let scale = if normalised {
        problem.cost(p).max(f64::MIN_POSITIVE)
    } else {
        1.0
    };
    let mut counts = Counts {
        residual_evaluations: usize::from(normalised),
        ..Counts::default()
    };
    let mut damping = None;
    let mut index = 0;
    loop {
        if index > 0 {
            let m = problem.material_at(p);
            Material::new(m.sigma_a, m.sigma_s, m.g, m.eta).map_err(|e| diverged(e.to_string()))?;
            rule.rebuild(problem, &m, options)?;
        }
        // 1. Solve within the trust box around the reference (and the physical range).
        let (reference, bounds) = (problem.reference_at(), problem.trust_bounds());
        let start = Start {
            first: index == 0,
            damping: if R::CARRY_DAMPING { damping } else { None },
        };
        let s = solve(
            &*problem,
            options.method,
            p,
            scale,
            start,
            bounds,
            options.max_iterations,
            rule.deadline(options),
        )
        .map_err(diverged)?;
        counts.add(&s);
        (p, damping) = (s.p, s.damping);
        check_range(p, diverged)?;
        // 2. The rule: settled, rebuild at the estimate, or stop.
        let phase = Phase {
            index,
            solve: &s,
            reference,
            bounds,
        };
        let end = match rule.next(problem, phase, p, options)? {
            Next::Rebuild => {
                index += 1;
                continue;
            }
            Next::Diverged(reason) => return Err(diverged(reason)),
            Next::Settled => End::Settled,
            Next::Stop(end) => end,
        };
        return Ok(Phases {
            p,
            counts,
            last: s,
            end,
        });
    }
}

/// The report of one channel at the optimum of `phases`, before the rule's part.
fn channel_fit(
    name: &str,
    phases: Phases,
    optimum: &Optimum,
    init: [f64; 2],
    intervals: [Interval; 2],
) -> ChannelFit {
    let (p, stats) = (phases.p, &optimum.stats);
    let sigma = [p[0].exp(), p[1].exp()];
    let end = if stats.at_lower.contains(&true) {
        End::AtLowerLimit(stats.at_lower)
    } else {
        phases.end
    };
    ChannelFit {
        name: name.to_string(),
        sigma_a: sigma[0],
        sigma_s: sigma[1],
        stderr_sigma_a: sigma[0] * stats.se_log[0],
        stderr_sigma_s: sigma[1] * stats.se_log[1],
        correlation: stats.correlation,
        intervals,
        at_lower_limit: stats.at_lower,
        cost: stats.cost,
        residual_variance: stats.residual_variance,
        e_prime: stats.e_prime,
        pixels: stats.pixels,
        iterations: phases.counts.iterations,
        residual_evaluations: phases.counts.residual_evaluations,
        jacobian_evaluations: phases.counts.jacobian_evaluations,
        phases: phases.counts.phases,
        wall_seconds: 0.0,
        termination: Termination {
            solver: phases.last.stop,
            end,
            records: None,
        },
        converged: false,
        init,
        path: None,
        // A fit of one image has no shares: the channel's own numbers are its.
        observations: match optimum.observations.len() {
            1 => Vec::new(),
            _ => optimum.observations.clone(),
        },
        estimated_error: None,
        exposure: None,
        stderr_exposure: None,
        offset: None,
        stderr_offset: None,
        noise: Vec::new(),
        covariance: Covariance {
            parameters: Vec::new(),
            matrix: Vec::new(),
        },
    }
}

/// Fit channel `channel` of `observations` with `rule` from one start, `init` (mm^-1).
pub(crate) fn fit_from<R: Rebuild>(
    mut rule: R,
    observations: &[JointObservation],
    channel: &str,
    options: &FitOptions,
    init: [f64; 2],
) -> Result<(ChannelFit, JointProblem<R::Model>), FitError> {
    let started = Instant::now();
    let diverged = |reason: String| FitError::Diverged {
        channel: channel.to_string(),
        reason,
    };
    // 1. The start, and the models there, with the camera's response of every observation.
    let p0 = rule.start(observations, channel, options, init)?;
    let scene = &observations[0].scene;
    let reference = Material::new(p0[0], p0[1], scene.g, scene.eta).map_err(FitError::Init)?;
    let models = rule.build(observations, &reference, options)?;
    let members = observations
        .iter()
        .zip(models)
        .map(|(o, m)| o.problem(channel, m, options.weighted.then_some(options.weighting)))
        .collect::<Result<Vec<_>, _>>()?;
    let names = observations.iter().map(|o| o.name.clone()).collect();
    let ratios: Vec<Option<f64>> = observations.iter().map(|o| o.exposure).collect();
    let photometry = Photometry::new(options.exposure, options.offset, &ratios);
    let mut problem = JointProblem::new(members, names)?.with_photometry(photometry);
    check_parameters(&problem)?;
    // 2. The phases, again from the optimum where the rule rebuilds there, and again while the weights
    //    of a noise model made from the prediction move.
    let mut phases = run_phases(
        &mut rule,
        &mut problem,
        [p0[0].ln(), p0[1].ln()],
        options,
        &diverged,
    )?;
    let mut reweightings = 0;
    let noise = loop {
        while rule.at_optimum(&mut problem, phases.p, options)? == AtOptimum::Again {
            let again = run_phases(&mut rule, &mut problem, phases.p, options, &diverged)?;
            phases = again.after(&phases);
        }
        let (change, noise) = reweight(&mut problem, observations, options, phases.p);
        if change <= SETTLED || reweightings >= MAX_REWEIGHTINGS {
            break noise;
        }
        reweightings += 1;
        let again = run_phases(&mut rule, &mut problem, phases.p, options, &diverged)?;
        phases = again.after(&phases);
    };
    // 3. The statistics at the optimum, and the report.
    let p = phases.p;
    problem.settle_responses(p);
    let optimum = at_optimum(&problem, p);
    let intervals = intervals(
        &problem,
        p,
        optimum.stats.se_log,
        optimum.stats.at_lower,
        optimum.profile_scale,
    );
    let mut fit = channel_fit(channel, phases, &optimum, init, intervals);
    camera_estimates(&problem, p, &optimum, &mut fit);
    fit.noise = noise
        .into_iter()
        .map(|n| NoiseFit { reweightings, ..n })
        .collect();
    rule.report(&problem, p, &optimum, &mut fit);
    fit.converged = fit.termination.converged();
    fit.wall_seconds = started.elapsed().as_secs_f64();
    Ok((fit, problem))
}

/// Check that the problem has more fitted pixels than parameters (the coefficients and every free
/// exposure and offset): a mask may leave too few.
fn check_parameters<M: crate::image_model::ImageModel>(
    problem: &JointProblem<M>,
) -> Result<(), FitError> {
    let parameters = 2 + problem.photometry().count();
    if problem.len() <= parameters {
        return Err(FitError::Observation(ObservationError::Other(format!(
            "{} pixels to fit, no more than the {parameters} parameters estimated (the two coefficients and every free exposure and offset): fit more pixels (a larger mask), or fix the exposure or the offset",
            problem.len()
        ))));
    }
    Ok(())
}

/// Make the weights of every observation without standard errors (where the fit is weighted) from
/// the noise model at the estimate `p` (`super::noise`): the largest change of a relative weight, and
/// the noise model of each. An image fitted to a relative noise below [`NOISE_FREE`] keeps its
/// weights.
///
/// Where no observation brings its own standard errors the variances are scaled by one factor for
/// all, their mean (weights known up to a scale, which the residual variance then estimates, as for an
/// unweighted fit): the costs stay in the image's units, so that a noise-free image's estimate at
/// rounding level does not inflate them to the number of pixels, where the solvers' stopping rules
/// would chase rounding. The relative weights, between pixels and between observations, are those of
/// the noise models, and the covariance does not depend on the factor.
fn reweight<M: crate::image_model::ImageModel>(
    problem: &mut JointProblem<M>,
    observations: &[JointObservation],
    options: &FitOptions,
    p: [f64; 2],
) -> (f64, Vec<NoiseFit>) {
    let material = problem.material_at(p);
    let responses = problem.responses_at(p);
    let parameters = 2 + problem.photometry().count();
    let n = problem.len() as f64;
    let dof = n / (n - parameters as f64).max(1.0);
    let mut new: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut fits = Vec::new();
    for (i, o) in observations.iter().enumerate() {
        if !options.weighted || o.observation.stderr.is_some() {
            continue;
        }
        let member = &problem.members()[i];
        let e = member.evaluation(&material);
        let (model, ab, sensor, quiet) = match options.noise {
            NoiseModel::Estimated => {
                let x = estimate(member, &e, responses[i], dof);
                ("estimated", x.total, x.sensor, x.relative < NOISE_FREE)
            }
            NoiseModel::Given { a, b } => ("given", (a, b), (a, b), false),
        };
        if !quiet {
            new.push((i, variances(member, &e, responses[i], Some(ab))));
        }
        fits.push(NoiseFit {
            observation: o.name.clone(),
            model,
            a: sensor.0,
            b: sensor.1,
            reweightings: 0,
        });
    }
    let own_errors = observations.iter().any(|o| o.observation.stderr.is_some());
    let scale = if !own_errors && !new.is_empty() {
        let (sum, count) = new.iter().fold((0.0, 0usize), |(s, c), (_, v)| {
            (s + v.iter().sum::<f64>(), c + v.len())
        });
        // A mean of zero or less is no scale at all (every variance floored to the smallest).
        Some(sum / count.max(1) as f64).filter(|m| m.is_finite() && *m > 0.0)
    } else {
        None
    };
    let mut change = 0.0f64;
    for (i, variance) in new {
        let c = scale.unwrap_or(1.0);
        let weights: Vec<f64> = variance.iter().map(|v| (c / v).sqrt()).collect();
        let member = &mut problem.members_mut()[i];
        change = change.max(weight_change(member.sqrt_weights(), &weights));
        member.set_sqrt_weights(weights);
    }
    (change, fits)
}

/// The estimated exposures and offsets of a fit that ended at `p` (`optimum`), and the covariance of
/// every estimated parameter, in the report's units.
fn camera_estimates<M: crate::image_model::ImageModel>(
    problem: &JointProblem<M>,
    p: [f64; 2],
    optimum: &Optimum,
    fit: &mut ChannelFit,
) {
    let sigma = [p[0].exp(), p[1].exp()];
    let stats = &optimum.stats;
    let mut names = vec!["sigma_a".to_string(), "sigma_s".to_string()];
    let (alpha, cov) = match &optimum.linear {
        Some((alpha, cov)) => (alpha.clone(), cov.clone()),
        None => {
            let [sa, ss] = stats.se_log;
            let c = stats.correlation * sa * ss;
            (
                Vec::new(),
                nalgebra::DMatrix::from_row_slice(2, 2, &[sa * sa, c, c, ss * ss]),
            )
        }
    };
    // 1. Each free parameter: for every observation when it applies to all, else per observation.
    let photometry = problem.photometry();
    let all = problem.members().len();
    for (index, &(kind, _)) in photometry.free().iter().enumerate() {
        let members = photometry.members_of(index);
        let se = cov[(2 + index, 2 + index)].sqrt();
        let word = match kind {
            Kind::Exposure => "exposure",
            Kind::Offset => "offset",
        };
        if members.len() == all {
            names.push(word.to_string());
            let (value, stderr) = match kind {
                Kind::Exposure => (&mut fit.exposure, &mut fit.stderr_exposure),
                Kind::Offset => (&mut fit.offset, &mut fit.stderr_offset),
            };
            (*value, *stderr) = (Some(alpha[index]), Some(se));
        } else {
            names.push(format!("{word}[{}]", problem.names()[members[0]]));
        }
        for &i in &members {
            let Some(share) = fit.observations.get_mut(i) else {
                continue;
            };
            set_share(
                share,
                kind,
                problem.members()[i].response(),
                alpha[index],
                se,
            );
        }
    }
    // 2. The covariance: the coefficients' rows and columns from log space (the delta method).
    let scale = |i: usize| if i < 2 { sigma[i] } else { 1.0 };
    let n = names.len();
    fit.covariance = Covariance {
        parameters: names,
        matrix: (0..n)
            .map(|i| (0..n).map(|j| cov[(i, j)] * scale(i) * scale(j)).collect())
            .collect(),
    };
}

/// An observation's own exposure or offset in its share of the report: its response, with the
/// standard error of the parameter `value` (`se`) scaled as the response is.
fn set_share(
    share: &mut ObservationFit,
    kind: Kind,
    response: super::problem::Response,
    value: f64,
    se: f64,
) {
    match kind {
        Kind::Exposure => {
            share.exposure = Some(response.exposure);
            share.stderr_exposure = Some(se * response.exposure / value);
        }
        Kind::Offset => {
            share.offset = Some(response.offset);
            share.stderr_offset = Some(se);
        }
    }
}

/// Fit every channel of `observations` (one image or several of one material) from every start of
/// `options`, each fit with a new rule from `rule`, keeping per channel the start of the lowest cost.
pub(crate) fn fit_all<R: Rebuild>(
    rule: impl Fn() -> R,
    observations: &[JointObservation],
    options: &FitOptions,
) -> Result<Fitted<R::Model>, FitError> {
    let started = Instant::now();
    // 1. Every input before any work: one material, the same channels, valid starts and settings.
    let Some(first) = observations.first() else {
        return Err(FitError::Observation(
            super::options::ObservationError::Other(
                "a joint fit needs at least one observation".to_string(),
            ),
        ));
    };
    check_material(observations)?;
    let channels = joint_channels(observations)?;
    options.check_starts(first.scene.g, first.scene.eta)?;
    let template = rule();
    template.check(options)?;
    // 2. Every channel from every start, the lowest cost kept (the first error where none succeeds).
    let mut fits = Vec::with_capacity(channels.len());
    let mut problems = Vec::with_capacity(channels.len());
    for channel in &channels {
        let mut best = fit_from(rule(), observations, channel, options, options.init);
        for &init in &options.extra_starts {
            best = better(best, fit_from(rule(), observations, channel, options, init));
        }
        let (fit, problem) = best?;
        fits.push(fit);
        problems.push(problem);
    }
    // 3. The report.
    let (integrator, samples, tolerance) = template.describe(options);
    let weighted = |o: &JointObservation| options.weighted && o.observation.stderr.is_some();
    let report = FitReport {
        model: template.kind(),
        method: options.method,
        integrator,
        samples,
        tolerance,
        weighted: observations.iter().any(weighted),
        weighting: options.weighting,
        channels: fits,
        observations: observations
            .iter()
            .map(|o| ObservationInfo {
                name: o.name.clone(),
                radius: o.scene.body.bounding_radius(),
                pixels: o.observation.pixels.len(),
                background: o.observation.background,
                left_out: o.observation.left_out,
                weighted: weighted(o),
            })
            .collect(),
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    Ok(Fitted { report, problems })
}

/// The better of two fits from different starts: the lower cost (the first where equal), a success over
/// an error, the first error where both failed.
fn better<M: crate::image_model::ImageModel>(
    a: Result<(ChannelFit, JointProblem<M>), FitError>,
    b: Result<(ChannelFit, JointProblem<M>), FitError>,
) -> Result<(ChannelFit, JointProblem<M>), FitError> {
    match (a, b) {
        (Ok(a), Ok(b)) => Ok(if b.0.cost < a.0.cost { b } else { a }),
        (Ok(a), Err(_)) => Ok(a),
        (Err(_), Ok(b)) => Ok(b),
        (Err(e), Err(_)) => Err(e),
    }
}
