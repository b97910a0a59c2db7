//! argmin's L-BFGS and Nelder-Mead on the fit problem.
//!
//! The cost handed to argmin is normalised by its value at the initial guess of the fit (`f / f0`), so
//! that argmin's absolute tolerances mean the same for every image scale. Every distinct image the solver asks for is
//! counted: cost-only evaluations (f64) as residual evaluations, gradient evaluations (one 2-gradient
//! dual pass, which also gives the cost, kept for the next request at the same point) as both.

use super::problem::{Bounds, LeastSquares};
use super::report::{ArgminStop, Solve, SolverStop};
use argmin::core::{
    CostFunction, Error, Executor, Gradient, State, TerminationReason, TerminationStatus,
};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::neldermead::NelderMead;
use argmin::solver::quasinewton::LBFGS;
use std::cell::{Cell, RefCell};

/// A point with its normalised cost and gradient.
type Evaluated = ([f64; 2], f64, [f64; 2]);

/// Residual and Jacobian evaluations.
#[derive(Default)]
struct Counters(Cell<usize>, Cell<usize>);

/// The fit problem as an argmin problem, with counters and a one-point cache.
struct ArgminCost<'a, P: LeastSquares> {
    problem: &'a P,
    /// The box: the model is evaluated at the projection of the parameters onto it, plus a quadratic
    /// penalty on the distance to it, which keeps the cost continuous for the line search.
    bounds: Bounds,
    /// `f0`, the normalisation of the cost.
    scale: f64,
    residual_evaluations: &'a Cell<usize>,
    jacobian_evaluations: &'a Cell<usize>,
    /// The last dual evaluation.
    last: RefCell<Option<Evaluated>>,
    /// Use the dual evaluation for costs too (L-BFGS, which asks for the gradient at nearly every point).
    cost_with_gradient: bool,
}

impl<'a, P: LeastSquares> ArgminCost<'a, P> {
    fn new(
        problem: &'a P,
        scale: f64,
        bounds: Bounds,
        cost_with_gradient: bool,
        counters: &'a Counters,
    ) -> Self {
        Self {
            problem,
            bounds,
            scale,
            residual_evaluations: &counters.0,
            jacobian_evaluations: &counters.1,
            last: RefCell::new(None),
            cost_with_gradient,
        }
    }

    /// The projection of `p` onto the box, and the excess `p - projection`.
    fn project(&self, p: &[f64]) -> Result<([f64; 2], [f64; 2]), Error> {
        if p.len() != 2 || p.iter().any(|x| !x.is_finite()) {
            return Err(Error::msg(format!("the parameters {p:?} are not finite")));
        }
        let q = [
            p[0].clamp(self.bounds.0[0], self.bounds.1[0]),
            p[1].clamp(self.bounds.0[1], self.bounds.1[1]),
        ];
        Ok((q, [p[0] - q[0], p[1] - q[1]]))
    }

    fn dual(&self, p: [f64; 2]) -> Result<(f64, [f64; 2]), Error> {
        if let Some((q, c, g)) = *self.last.borrow()
            && q == p
        {
            return Ok((c, g));
        }
        let o = self.problem.objective_at(p);
        self.residual_evaluations
            .set(self.residual_evaluations.get() + 1);
        self.jacobian_evaluations
            .set(self.jacobian_evaluations.get() + 1);
        let cost = o.cost / self.scale;
        let g = [
            2.0 * o.gradient[0] / self.scale,
            2.0 * o.gradient[1] / self.scale,
        ];
        if !cost.is_finite() || g.iter().any(|x| !x.is_finite()) {
            return Err(Error::msg("the model gave non-finite values"));
        }
        *self.last.borrow_mut() = Some((p, cost, g));
        Ok((cost, g))
    }
}

/// The weight of the penalty outside the box, per unit of normalised cost and squared excess.
const PENALTY: f64 = 1e3;

impl<P: LeastSquares> CostFunction for ArgminCost<'_, P> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Self::Param) -> Result<f64, Error> {
        let (q, e) = self.project(p)?;
        let penalty = PENALTY * (e[0] * e[0] + e[1] * e[1]);
        if self.cost_with_gradient {
            return Ok(self.dual(q)?.0 + penalty);
        }
        self.residual_evaluations
            .set(self.residual_evaluations.get() + 1);
        let c = self.problem.cost_at(q) / self.scale;
        if c.is_finite() {
            Ok(c + penalty)
        } else {
            Err(Error::msg("the model gave a non-finite cost"))
        }
    }
}

impl<P: LeastSquares> Gradient for ArgminCost<'_, P> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Self::Param) -> Result<Vec<f64>, Error> {
        let (q, e) = self.project(p)?;
        let g = self.dual(q)?.1;
        // Outside the box the model's gradient in the excess direction is replaced by the penalty's.
        Ok((0..2)
            .map(|i| {
                if e[i] != 0.0 {
                    2.0 * PENALTY * e[i]
                } else {
                    g[i]
                }
            })
            .collect())
    }
}

fn stop_of(status: &TerminationStatus) -> ArgminStop {
    match status {
        TerminationStatus::Terminated(reason) => match reason {
            TerminationReason::SolverConverged => ArgminStop::SolverConverged,
            TerminationReason::MaxItersReached => ArgminStop::MaxIterations,
            TerminationReason::TargetCostReached => ArgminStop::TargetCostReached,
            TerminationReason::Interrupt => ArgminStop::Interrupt,
            TerminationReason::Timeout => ArgminStop::Timeout,
            TerminationReason::SolverExit(why) => ArgminStop::SolverExit(why.clone()),
        },
        TerminationStatus::NotTerminated => ArgminStop::NotTerminated,
    }
}

/// L-BFGS (memory 7) with a More-Thuente line search and the exact gradient.
pub(super) fn lbfgs<P: LeastSquares>(
    problem: &P,
    p0: [f64; 2],
    scale: f64,
    bounds: Bounds,
    max_iterations: usize,
) -> Result<Solve, String> {
    let counters = Counters::default();
    let objective = ArgminCost::new(problem, scale, bounds, true, &counters);
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
        .with_tolerance_grad(1e-13)
        .and_then(|s| s.with_tolerance_cost(0.0))
        .map_err(|e| e.to_string())?;
    let result = Executor::new(objective, solver)
        .configure(|state| state.param(p0.to_vec()).max_iters(max_iterations as u64))
        .run();
    let mut solve = finish(
        &counters,
        result.map(|r| {
            (
                r.state.get_best_param().cloned(),
                r.state.get_iter(),
                r.state.termination_status.clone(),
            )
        }),
        p0,
        bounds,
    )?;
    // The More-Thuente line search gives up (and argmin reports an exit, not convergence) when the
    // gradient is at rounding level and no further decrease exists: check the gradient at the best
    // point, and accept that stop as convergence when it is below 1e-8 of the cost scale.
    if let SolverStop::Argmin(stop) = &solve.stop
        && *stop != ArgminStop::SolverConverged
    {
        let o = problem.objective_at(solve.p);
        solve.residual_evaluations += 1;
        solve.jacobian_evaluations += 1;
        let g = (2.0 * o.gradient[0].abs()).max(2.0 * o.gradient[1].abs());
        if g <= 1e-8 * scale {
            solve.stop = SolverStop::RoundingGradient {
                stop: stop.clone(),
                gradient: g / scale,
            };
        }
    }
    Ok(solve)
}

/// Nelder-Mead on cost values alone, from the simplex `p0`, `p0 + size e_a`, `p0 + size e_s` (log
/// space); it stops when the spread of the simplex's normalised costs is below 1e-15.
pub(super) fn nelder_mead<P: LeastSquares>(
    problem: &P,
    p0: [f64; 2],
    scale: f64,
    size: f64,
    bounds: Bounds,
    max_iterations: usize,
) -> Result<Solve, String> {
    let counters = Counters::default();
    let objective = ArgminCost::new(problem, scale, bounds, false, &counters);
    let simplex = vec![
        p0.to_vec(),
        vec![p0[0] + size, p0[1]],
        vec![p0[0], p0[1] + size],
    ];
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-15)
        .map_err(|e| e.to_string())?;
    let result = Executor::new(objective, solver)
        .configure(|state| state.max_iters(max_iterations as u64))
        .run();
    finish(
        &counters,
        result.map(|r| {
            (
                r.state.get_best_param().cloned(),
                r.state.get_iter(),
                r.state.termination_status.clone(),
            )
        }),
        p0,
        bounds,
    )
}

type Outcome = (Option<Vec<f64>>, u64, TerminationStatus);

fn finish(
    counters: &Counters,
    result: Result<Outcome, Error>,
    p0: [f64; 2],
    bounds: Bounds,
) -> Result<Solve, String> {
    let (best, iterations, status) = result.map_err(|e| e.to_string())?;
    let p = best.unwrap_or_else(|| p0.to_vec());
    Ok(Solve {
        p: [
            p[0].clamp(bounds.0[0], bounds.1[0]),
            p[1].clamp(bounds.0[1], bounds.1[1]),
        ],
        iterations: iterations as usize,
        residual_evaluations: counters.0.get(),
        jacobian_evaluations: counters.1.get(),
        stop: SolverStop::Argmin(stop_of(&status)),
        left_trust: false,
        damping: None,
    })
}
