//! The one fit driver: every model, one image or several.
//!
//! For every channel and every start: the rule's start point, the models built there, then phases of
//! solve and rebuild until the rule says the estimate has settled (or a limit), the rule's check at the
//! optimum (which may rebuild there and run the phases again), and the statistics at the optimum. The
//! start with the lowest cost is kept. Every evaluation of every phase is counted.

use super::joint::{JointObservation, JointProblem, check_material, joint_channels};
use super::options::{FitError, FitOptions, Method};
use super::problem::LeastSquares;
use super::rebuild::{AtOptimum, Next, Phase, Rebuild};
use super::report::{ChannelFit, Counts, End, FitReport, ObservationInfo, Solve, Termination};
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
fn channel_fit(name: &str, phases: Phases, optimum: &Optimum, init: [f64; 2]) -> ChannelFit {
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
    // 1. The start, and the models there.
    let p0 = rule.start(observations, channel, options, init)?;
    let scene = &observations[0].scene;
    let reference = Material::new(p0[0], p0[1], scene.g, scene.eta).map_err(FitError::Init)?;
    let models = rule.build(observations, &reference, options)?;
    let members = observations
        .iter()
        .zip(models)
        .map(|(o, m)| o.problem(channel, m, options.weighted))
        .collect::<Result<Vec<_>, _>>()?;
    let names = observations.iter().map(|o| o.name.clone()).collect();
    let mut problem = JointProblem::new(members, names)?;
    // 2. The phases, and again from the optimum where the rule rebuilds there.
    let mut phases = run_phases(
        &mut rule,
        &mut problem,
        [p0[0].ln(), p0[1].ln()],
        options,
        &diverged,
    )?;
    while rule.at_optimum(&mut problem, phases.p, options)? == AtOptimum::Again {
        let mut again = run_phases(&mut rule, &mut problem, phases.p, options, &diverged)?;
        again.counts.phases += phases.counts.phases;
        again.counts.iterations += phases.counts.iterations;
        again.counts.residual_evaluations += phases.counts.residual_evaluations;
        again.counts.jacobian_evaluations += phases.counts.jacobian_evaluations;
        phases = again;
    }
    // 3. The statistics at the optimum, and the report.
    let p = phases.p;
    let optimum = at_optimum(&problem, p);
    let mut fit = channel_fit(channel, phases, &optimum, init);
    rule.report(&problem, p, &optimum, &mut fit);
    fit.converged = fit.termination.converged();
    fit.wall_seconds = started.elapsed().as_secs_f64();
    Ok((fit, problem))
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
        channels: fits,
        // A fit of one image lists no observations.
        observations: match observations {
            [_] => Vec::new(),
            all => all
                .iter()
                .map(|o| ObservationInfo {
                    name: o.name.clone(),
                    radius: o.scene.sphere.radius,
                    pixels: o.observation.pixels.len(),
                    weighted: weighted(o),
                })
                .collect(),
        },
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
