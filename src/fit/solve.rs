//! One solve: a solver run from a point on a fixed problem, within a box.

use super::lm::{LmOutcome, LmPoint, LmSettings, LmTermination, levenberg_marquardt_model};
use super::options::{FitError, Method, SIGMA_RANGE};
use super::problem::{Bounds, LeastSquares, ln_bounds, on_trust_face};
use super::report::{Solve, SolverStop};
use super::solvers;
use nalgebra::{DMatrix, DVector};

/// How a solve starts: in the first phase of a fit, or in a later one, which continues the minimisation
/// on a re-centred model from the estimate of the phase before.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Start {
    /// The first phase (Nelder-Mead starts with a larger simplex there).
    pub(crate) first: bool,
    /// Levenberg-Marquardt's damping at the end of the phase before, where it starts again (at most
    /// the cold start's): the phases minimise nearly the same cost from nearly its minimum, where the
    /// cold start's damping would cut each Gauss-Newton step to about 1e-3 of its length and cost two
    /// or three evaluations per phase (measured: 5 and 3 evaluations in the second and third phases of
    /// the R = 1 mm dipole fit of `cargo bench --bench fit`).
    pub(crate) damping: Option<f64>,
}

/// Run one solver from `p0` on a fixed problem, within `bounds`; `scale` normalises the cost for the
/// argmin solvers, and `start` says which phase this is ([`Start`]). Levenberg-Marquardt also rejects
/// trial points where the model is not trusted ([`ImageModel::trusts`]), and stops at `deadline` (the
/// argmin solvers, used for comparisons, run to their own ends).
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve<P: LeastSquares>(
    problem: &P,
    method: Method,
    p0: [f64; 2],
    scale: f64,
    start: Start,
    bounds: Bounds,
    max_iterations: usize,
    deadline: Option<std::time::Instant>,
) -> Result<Solve, String> {
    match method {
        Method::Lm => lm(problem, p0, start, bounds, max_iterations, deadline),
        Method::Lbfgs => solvers::lbfgs(problem, p0, scale, bounds, max_iterations),
        Method::NelderMead => {
            let size = if start.first { 0.5 } else { 0.05 };
            solvers::nelder_mead(problem, p0, scale, size, bounds, max_iterations)
        }
    }
}

/// Levenberg-Marquardt from `p0` within `bounds` (less [`FACE_MARGIN`]), stopping where it is held on
/// a face of the trust box (the driver rebuilds the model there); on a face of the physical range it
/// goes on along the face.
fn lm<P: LeastSquares>(
    problem: &P,
    p0: [f64; 2],
    start: Start,
    bounds: Bounds,
    max_iterations: usize,
    deadline: Option<std::time::Instant>,
) -> Result<Solve, String> {
    let cold = LmSettings::default().initial_damping;
    let settings = LmSettings {
        max_iterations,
        deadline,
        x_tol: problem.step_tolerance(),
        initial_damping: start.damping.map_or(cold, |d| d.min(cold)),
        stop_at_faces: true,
        ..LmSettings::default()
    };
    let inner = inside(bounds);
    let run = |p0: [f64; 2], settings: &LmSettings| {
        levenberg_marquardt_model(&p0, &inner.0, &inner.1, settings, |p| {
            let p = [p[0], p[1]];
            let o = problem.objective_at(p);
            if !problem.trusts_at(p) || !o.is_finite() {
                return None;
            }
            Some(LmPoint {
                cost: o.cost,
                gradient: DVector::from_column_slice(&o.gradient),
                normal: DMatrix::from_fn(2, 2, |i, k| o.normal[(i, k)]),
            })
        })
        .ok_or("the residuals at the starting point are not finite")
    };
    let mut out = run(p0, &settings)?;
    let p = [out.params[0], out.params[1]];
    if out.termination == LmTermination::AtFace && !on_trust_face(p, &bounds) {
        // Held on a face of the physical range, not of the trust box: a boundary solution,
        // minimised to the end along the face.
        let rest = LmSettings {
            stop_at_faces: false,
            initial_damping: out.damping,
            max_iterations: max_iterations.saturating_sub(out.iterations),
            ..settings
        };
        let more = run(p, &rest)?;
        out = LmOutcome {
            iterations: out.iterations + more.iterations,
            evaluations: out.evaluations + more.evaluations,
            ..more
        };
    }
    Ok(Solve {
        p: [out.params[0], out.params[1]],
        iterations: out.iterations,
        residual_evaluations: out.evaluations,
        jacobian_evaluations: out.evaluations,
        stop: SolverStop::Lm(out.termination),
        left_trust: out.termination == LmTermination::Infeasible,
        damping: Some(out.damping),
    })
}

/// How far inside the trust box Levenberg-Marquardt's box lies, in `ln sigma`. A trial point projected
/// onto a face of the trust box itself fails the model's own trust test about half the time
/// (`|ln exp(p) - ln sigma_ref| <= half`, rounded: measured, every step held on the face of a far
/// start's first phase was rejected as infeasible at random, 59 of its 71 iterations). Rounding there is
/// a few units in the last place of `ln sigma` (at most 21 in magnitude: 4e-15 each), so 1e-13 clears
/// it, and it stays well within the 1e-12 by which a phase that ends there is still on the face
/// ([`on_trust_face`]).
const FACE_MARGIN: f64 = 1e-13;

/// `bounds` with every face of the trust box moved inward by [`FACE_MARGIN`] (the faces of the physical
/// range stay: a boundary solution ends exactly at the lower limit).
fn inside(bounds: Bounds) -> Bounds {
    let (lo, hi) = ln_bounds();
    let low = |b: f64| if b > lo { b + FACE_MARGIN } else { b };
    let high = |b: f64| if b < hi { b - FACE_MARGIN } else { b };
    (
        [low(bounds.0[0]), low(bounds.0[1])],
        [high(bounds.1[0]), high(bounds.1[1])],
    )
}

/// An estimate that is not finite or reached the upper limit is a divergence.
pub(crate) fn check_range(
    p: [f64; 2],
    diverged: &impl Fn(String) -> FitError,
) -> Result<(), FitError> {
    let hi = ln_bounds().1;
    if p.iter().any(|x| !x.is_finite()) || p[0] >= hi - 1e-12 || p[1] >= hi - 1e-12 {
        return Err(diverged(format!(
            "the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 left the range [{:e}, {:e}]",
            p[0].exp(),
            p[1].exp(),
            SIGMA_RANGE.0,
            SIGMA_RANGE.1
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{FACE_MARGIN, inside};

    /// A point on a face of the box moved inside passes the models' trust test
    /// (`|ln exp(p) - ln sigma_ref| <= half`, `ImageModel::trusts`) at every reference of the range,
    /// where one on the face itself fails it for some.
    #[test]
    fn points_on_the_inner_faces_are_trusted() {
        let half = 1.5;
        let mut failed_on_face = 0;
        for k in 0..2000 {
            let reference = 1e-8 * 1.0137f64.powi(k);
            let centre = reference.ln();
            let bounds = ([centre - half; 2], [centre + half; 2]);
            let inner = inside(bounds);
            let trusted = |p: f64| (p.exp().ln() - reference.ln()).abs() <= half;
            assert!(trusted(inner.0[0]) && trusted(inner.1[0]), "{reference}");
            failed_on_face += usize::from(!trusted(bounds.0[0]) || !trusted(bounds.1[0]));
            assert!(inner.0[0] - bounds.0[0] <= FACE_MARGIN * 1.01);
        }
        // The rounding the margin is there for.
        assert!(failed_on_face > 0);
    }
}
