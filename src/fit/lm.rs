//! Levenberg-Marquardt for a small number of parameters, over nalgebra.
//!
//! The damped Gauss-Newton step `(J^T J + lambda diag(J^T J)) delta = -J^T r` (Marquardt's scaling, so
//! that the step is invariant under rescaling of the parameters), with Nielsen's (1999) update of the
//! damping from the gain ratio `rho` of the actual to the predicted decrease of the cost. Every trial
//! point is evaluated with its Jacobian (the dual-number forward model gives both in one pass, and near
//! the optimum nearly every trial is accepted).

use nalgebra::{DMatrix, DVector};

/// Why the iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LmTermination {
    /// The relative step fell below `x_tol`.
    SmallStep,
    /// The relative decrease of the cost fell below `f_tol`.
    SmallCostDecrease,
    /// The gradient `J^T r` fell below `g_tol` (relative to the cost).
    SmallGradient,
    /// The residuals are (numerically) zero.
    ZeroResidual,
    /// The iteration limit.
    MaxIterations,
    /// No step decreased the cost, even with the largest damping.
    NoProgress,
    /// Several trial points in a row could not be evaluated (outside the region where the model is
    /// defined or trusted): the minimum lies beyond it.
    Infeasible,
    /// An accepted step ended held on a face of the box (the gradient pushing outward): the minimum
    /// within the box lies on that face (only with [`LmSettings::stop_at_faces`]).
    AtFace,
    /// The deadline ([`LmSettings::deadline`]) passed.
    TimeLimit,
}

impl LmTermination {
    /// Whether the stop means convergence.
    pub fn converged(self) -> bool {
        !matches!(
            self,
            LmTermination::MaxIterations
                | LmTermination::NoProgress
                | LmTermination::Infeasible
                | LmTermination::AtFace
                | LmTermination::TimeLimit
        )
    }
}

/// The tolerances and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmSettings {
    /// Stop when `|delta| <= x_tol (|p| + x_tol)`.
    pub x_tol: f64,
    /// Stop when an accepted step decreases the cost by less than `f_tol` relative.
    pub f_tol: f64,
    /// Stop when `|J^T r|_inf <= g_tol * cost`.
    pub g_tol: f64,
    /// Iteration limit (accepted or rejected trials).
    pub max_iterations: usize,
    /// Stop after this many trial points in a row that could not be evaluated.
    pub max_infeasible: usize,
    /// The damping `lambda` of the first step (relative to the curvature, by Marquardt's scaling):
    /// Nielsen's `tau = 1e-3` from a cold start; a minimisation that continues an earlier one on a
    /// slightly different cost (a fit's next re-centring phase) starts from that one's last damping
    /// ([`LmOutcome::damping`]).
    pub initial_damping: f64,
    /// Stop ([`LmTermination::AtFace`]) when an accepted step ends held on a face of the box: for a
    /// caller whose box is a trust region around a model's reference, which rebuilds the model there
    /// rather than minimise along the face a cost it does not trust beyond it.
    pub stop_at_faces: bool,
    /// Stop ([`LmTermination::TimeLimit`]) at the first iteration that starts after this instant: a
    /// caller with a time limit (a path fit, whose evaluations reweight every path) bounds its solve.
    pub deadline: Option<std::time::Instant>,
}

impl Default for LmSettings {
    fn default() -> Self {
        Self {
            x_tol: 1e-10,
            f_tol: 1e-15,
            g_tol: 1e-14,
            max_iterations: 200,
            max_infeasible: 10,
            initial_damping: 1e-3,
            stop_at_faces: false,
            deadline: None,
        }
    }
}

/// The outcome of a Levenberg-Marquardt minimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct LmOutcome {
    /// The parameters at the end.
    pub params: Vec<f64>,
    /// `sum r^2` at the end.
    pub cost: f64,
    /// Iterations (trial steps, accepted or not).
    pub iterations: usize,
    /// Evaluations of the residuals (each with its Jacobian).
    pub evaluations: usize,
    /// Why it stopped.
    pub termination: LmTermination,
    /// The damping `lambda` at the end (the start of a minimisation that continues this one).
    pub damping: f64,
}

/// One point of a Gauss-Newton model of a cost: its value, its half gradient `g` (for `sum r^2`,
/// `J^T r`) and the approximation `A` of its half Hessian (for `sum r^2`, `J^T J`), so that the cost near
/// the point is `cost + 2 g . delta + delta^T A delta`.
#[derive(Debug, Clone, PartialEq)]
pub struct LmPoint {
    /// The cost.
    pub cost: f64,
    /// Half its gradient.
    pub gradient: DVector<f64>,
    /// The positive semi-definite approximation of half its Hessian.
    pub normal: DMatrix<f64>,
}

impl LmPoint {
    /// The point of `sum r^2` with residuals `r` and Jacobian `j`.
    pub fn from_residuals(r: &DVector<f64>, j: &DMatrix<f64>) -> Self {
        Self {
            cost: r.norm_squared(),
            gradient: j.transpose() * r,
            normal: j.transpose() * j,
        }
    }
}

/// Minimise `sum r(p)^2` from `p0` within the box `[lower, upper]` (trial points are projected onto
/// it). `evaluate(p)` returns the residuals and their Jacobian (rows: residuals, columns: parameters),
/// or `None` where the model cannot be evaluated (the step is then rejected and the damping increased).
pub fn levenberg_marquardt(
    p0: &[f64],
    lower: &[f64],
    upper: &[f64],
    settings: &LmSettings,
    mut evaluate: impl FnMut(&[f64]) -> Option<(DVector<f64>, DMatrix<f64>)>,
) -> Option<LmOutcome> {
    levenberg_marquardt_model(p0, lower, upper, settings, |p| {
        evaluate(p).map(|(r, j)| LmPoint::from_residuals(&r, &j))
    })
}

/// Levenberg-Marquardt on any cost given with its Gauss-Newton model ([`LmPoint`]) at every point: for
/// `sum r^2` it is [`levenberg_marquardt`]; a cost that is not a sum of squares (the squared error less
/// a Monte Carlo model's own variance, say) gives its gradient and a positive semi-definite normal matrix.
pub fn levenberg_marquardt_model(
    p0: &[f64],
    lower: &[f64],
    upper: &[f64],
    settings: &LmSettings,
    mut evaluate: impl FnMut(&[f64]) -> Option<LmPoint>,
) -> Option<LmOutcome> {
    let domain = Domain {
        lower,
        upper,
        n: p0.len(),
    };
    let p = domain.project(DVector::from_column_slice(p0));
    let first = evaluate(p.as_slice())?;
    let mut lm = Iteration {
        p,
        cost: first.cost,
        a: first.normal,
        g: first.gradient,
        // Initial damping (Nielsen's tau = 1e-3 from a cold start). With Marquardt's scaling the
        // damping is relative to the curvature already, so it is dimensionless.
        lambda: settings.initial_damping,
        nu: 2.0,
        iterations: 0,
        evaluations: 1,
        infeasible: 0,
        rejected: None,
    };
    loop {
        if let Some(termination) = lm.step(&domain, settings, &mut evaluate) {
            return Some(lm.outcome(termination));
        }
    }
}

/// The box of a minimisation: trial points are projected onto it.
struct Domain<'a> {
    lower: &'a [f64],
    upper: &'a [f64],
    n: usize,
}

impl Domain<'_> {
    /// `v` projected onto the box.
    fn project(&self, v: DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            self.n,
            (0..self.n).map(|i| v[i].clamp(self.lower[i], self.upper[i])),
        )
    }

    /// The parameters on a face of the box whose gradient pushes outward (the active set): they are
    /// held, and the step is taken in the others.
    fn active(&self, p: &DVector<f64>, g: &DVector<f64>) -> Vec<bool> {
        (0..self.n)
            .map(|i| (p[i] <= self.lower[i] && g[i] > 0.0) || (p[i] >= self.upper[i] && g[i] < 0.0))
            .collect()
    }
}

/// The state of a minimisation between iterations: the point with its Gauss-Newton model, Nielsen's
/// damping `lambda` and its growth `nu`, and the counts.
struct Iteration {
    p: DVector<f64>,
    cost: f64,
    a: DMatrix<f64>,
    g: DVector<f64>,
    lambda: f64,
    nu: f64,
    iterations: usize,
    evaluations: usize,
    /// Trial points in a row that could not be evaluated.
    infeasible: usize,
    /// The last trial point, where it was rejected.
    rejected: Option<DVector<f64>>,
}

impl Iteration {
    fn outcome(&self, termination: LmTermination) -> LmOutcome {
        LmOutcome {
            params: self.p.as_slice().to_vec(),
            cost: self.cost,
            iterations: self.iterations,
            evaluations: self.evaluations,
            termination,
            damping: self.lambda,
        }
    }

    /// One iteration: the tests, the damped step, the trial point and its gain ratio; `Some` where the
    /// minimisation stops.
    fn step(
        &mut self,
        domain: &Domain,
        settings: &LmSettings,
        evaluate: &mut impl FnMut(&[f64]) -> Option<LmPoint>,
    ) -> Option<LmTermination> {
        if self.cost == 0.0 {
            return Some(LmTermination::ZeroResidual);
        }
        let n = domain.n;
        let active = domain.active(&self.p, &self.g);
        let free_gradient =
            DVector::from_iterator(n, (0..n).map(|i| if active[i] { 0.0 } else { self.g[i] }));
        if free_gradient.amax() <= settings.g_tol * self.cost.abs() {
            return Some(LmTermination::SmallGradient);
        }
        if self.iterations >= settings.max_iterations {
            return Some(LmTermination::MaxIterations);
        }
        if settings
            .deadline
            .is_some_and(|d| std::time::Instant::now() >= d)
        {
            return Some(LmTermination::TimeLimit);
        }
        // Damping beyond 1e16 times the curvature: steps below rounding, no decrease possible.
        if self.lambda > 1e16 {
            return Some(LmTermination::NoProgress);
        }
        self.iterations += 1;
        // 1. The damped step (no step where the damped matrix is not positive definite: more damping).
        let Some(step) = self.damped_step(&active, &free_gradient) else {
            self.reject();
            return None;
        };
        // The trial point, projected onto the box; the step actually taken.
        let trial = domain.project(&self.p + &step);
        let delta = &trial - &self.p;
        if delta.norm() <= settings.x_tol * (self.p.norm() + settings.x_tol) {
            return Some(LmTermination::SmallStep);
        }
        // A trial point within 1% (of the step) of the one just rejected for its cost would be rejected
        // again: a step clipped by the box stays where it was while the damping is still small
        // (measured: the first three trials of a far start's first phase were one corner of the box).
        // More damping, no evaluation, and no iteration counted.
        if self
            .rejected
            .as_ref()
            .is_some_and(|r| (&trial - r).norm() <= 0.01 * (r - &self.p).norm())
        {
            self.iterations -= 1;
            self.reject();
            return None;
        }
        // 2. The gain ratio at the trial point.
        let evaluated = evaluate(trial.as_slice());
        self.evaluations += 1;
        self.infeasible = if evaluated.is_none() {
            self.infeasible + 1
        } else {
            0
        };
        if self.infeasible >= settings.max_infeasible {
            return Some(LmTermination::Infeasible);
        }
        let feasible = evaluated.is_some();
        match evaluated.and_then(|point| self.gain(point, &delta)) {
            Some((point, rho)) => {
                self.rejected = None;
                self.accept(trial, point, rho, settings, domain)
            }
            None => {
                // Only a trial rejected for its cost: one the model could not evaluate counts toward
                // `max_infeasible`, every such trial evaluated (a Monte Carlo model's trusted region
                // is not a box, and the run of them tells the caller the minimum lies beyond it).
                self.rejected = feasible.then_some(trial);
                self.reject();
                None
            }
        }
    }

    /// `(J^T J + lambda diag(J^T J)) delta = -J^T r` in the free parameters, with Marquardt's diagonal
    /// scaling (a zero diagonal entry is floored so that the damped matrix stays positive definite);
    /// `None` where its Cholesky factorisation fails.
    fn damped_step(&self, active: &[bool], free_gradient: &DVector<f64>) -> Option<DVector<f64>> {
        let n = active.len();
        let a = &self.a;
        let scale = (0..n).map(|i| a[(i, i)]).fold(0.0, f64::max);
        let mut damped = a.clone();
        for i in 0..n {
            damped[(i, i)] += self.lambda * a[(i, i)].max(1e-30 * scale.max(f64::MIN_POSITIVE));
        }
        for i in (0..n).filter(|&i| active[i]) {
            for k in 0..n {
                damped[(i, k)] = 0.0;
                damped[(k, i)] = 0.0;
            }
            damped[(i, i)] = 1.0;
        }
        damped.cholesky().map(|c| c.solve(&(-free_gradient)))
    }

    /// The trial `point` with the gain ratio `rho` of the actual to the predicted decrease of the cost,
    /// if the step decreased it.
    fn gain(&self, point: LmPoint, delta: &DVector<f64>) -> Option<(LmPoint, f64)> {
        // Predicted decrease of the cost by its Gauss-Newton model: -(2 g.delta + delta^T A delta).
        let predicted = -(2.0 * self.g.dot(delta) + delta.dot(&(&self.a * delta)));
        let rho = (self.cost - point.cost) / predicted;
        (point.cost.is_finite() && predicted > 0.0 && rho > 0.0).then_some((point, rho))
    }

    /// Move to the trial point, and lower the damping by Nielsen's rule; `Some` where the decrease was
    /// below the tolerance, or where the point is held on a face of the box and the settings stop there.
    fn accept(
        &mut self,
        trial: DVector<f64>,
        point: LmPoint,
        rho: f64,
        settings: &LmSettings,
        domain: &Domain,
    ) -> Option<LmTermination> {
        let decrease = (self.cost - point.cost) / self.cost.abs();
        self.p = trial;
        self.cost = point.cost;
        self.a = point.normal;
        self.g = point.gradient;
        self.lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
        self.nu = 2.0;
        if decrease < settings.f_tol {
            return Some(LmTermination::SmallCostDecrease);
        }
        (settings.stop_at_faces && domain.active(&self.p, &self.g).contains(&true))
            .then_some(LmTermination::AtFace)
    }

    /// A rejected step: more damping, faster each time.
    fn reject(&mut self) {
        self.lambda *= self.nu;
        self.nu *= 2.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10 (y - x^2), 1 - x); minimum (1, 1), cost 0.
    #[test]
    fn minimises_rosenbrock() {
        let out = levenberg_marquardt(
            &[-1.2, 1.0],
            &[-10.0; 2],
            &[10.0; 2],
            &LmSettings::default(),
            |p| {
                let (x, y) = (p[0], p[1]);
                let r = DVector::from_vec(vec![10.0 * (y - x * x), 1.0 - x]);
                let j = DMatrix::from_row_slice(2, 2, &[-20.0 * x, 10.0, -1.0, 0.0]);
                Some((r, j))
            },
        )
        .unwrap();
        assert!(out.termination.converged(), "{out:?}");
        assert!(
            (out.params[0] - 1.0).abs() < 1e-8 && (out.params[1] - 1.0).abs() < 1e-8,
            "{out:?}"
        );
        assert!(out.evaluations < 40);
    }

    /// A non-zero-residual problem: fit y = a exp(b t) to noisy-free data off the model.
    #[test]
    fn minimises_an_exponential_fit_with_a_residual() {
        let t: Vec<f64> = (0..20).map(|k| k as f64 * 0.1).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|t| 2.0 * (-1.5 * t).exp() + 0.01 * (7.0 * t).sin())
            .collect();
        let out = levenberg_marquardt(
            &[1.0, -0.5],
            &[-10.0; 2],
            &[10.0; 2],
            &LmSettings::default(),
            |p| {
                let r = DVector::from_iterator(
                    t.len(),
                    t.iter().zip(&y).map(|(t, y)| p[0] * (p[1] * t).exp() - y),
                );
                let j = DMatrix::from_fn(t.len(), 2, |i, k| {
                    let e = (p[1] * t[i]).exp();
                    if k == 0 { e } else { p[0] * t[i] * e }
                });
                Some((r, j))
            },
        )
        .unwrap();
        assert!(out.termination.converged(), "{out:?}");
        // The normal equations hold at the optimum.
        let e: Vec<f64> = t.iter().map(|t| (out.params[1] * t).exp()).collect();
        let g0: f64 = t
            .iter()
            .zip(&y)
            .zip(&e)
            .map(|((_, y), e)| (out.params[0] * e - y) * e)
            .sum();
        assert!(g0.abs() < 1e-10, "{g0}");
    }

    /// With the minimum outside the box, the fit stops on the box face.
    #[test]
    fn a_passed_deadline_stops_the_solve_unconverged_where_it_is() {
        let rosenbrock = |p: &[f64]| {
            let (x, y) = (p[0], p[1]);
            let r = DVector::from_vec(vec![10.0 * (y - x * x), 1.0 - x]);
            let j = DMatrix::from_row_slice(2, 2, &[-20.0 * x, 10.0, -1.0, 0.0]);
            Some((r, j))
        };
        let settings = LmSettings {
            deadline: Some(std::time::Instant::now()),
            ..LmSettings::default()
        };
        let out = levenberg_marquardt(&[-1.2, 1.0], &[-10.0; 2], &[10.0; 2], &settings, rosenbrock)
            .unwrap();
        assert_eq!(out.termination, LmTermination::TimeLimit);
        assert!(!out.termination.converged());
        assert_eq!((out.iterations, out.params[0]), (0, -1.2), "{out:?}");
        // A deadline far ahead changes nothing.
        let later = LmSettings {
            deadline: Some(std::time::Instant::now() + std::time::Duration::from_secs(3600)),
            ..LmSettings::default()
        };
        let free = levenberg_marquardt(&[-1.2, 1.0], &[-10.0; 2], &[10.0; 2], &later, rosenbrock);
        assert!(free.unwrap().termination.converged());
    }

    #[test]
    fn stays_in_the_box() {
        let out = levenberg_marquardt(
            &[0.0, 0.0],
            &[-1.0, -1.0],
            &[0.5, 1.0],
            &LmSettings::default(),
            |p| {
                let r = DVector::from_vec(vec![p[0] - 2.0, p[1] - 0.25]);
                Some((r, DMatrix::identity(2, 2)))
            },
        )
        .unwrap();
        assert!(
            (out.params[0] - 0.5).abs() < 1e-12 && (out.params[1] - 0.25).abs() < 1e-8,
            "{out:?}"
        );
    }

    /// With `stop_at_faces`, the minimisation stops where it is first held on a face (the minimum of
    /// the box lies on it), before converging along the face; without, it converges there.
    #[test]
    fn stops_where_it_is_held_on_a_face() {
        let run = |stop_at_faces: bool| {
            let settings = LmSettings {
                stop_at_faces,
                ..LmSettings::default()
            };
            levenberg_marquardt(&[0.0, 0.0], &[-1.0, -1.0], &[0.5, 1.0], &settings, |p| {
                // Curved, so that the step to the face leaves the other coordinate unconverged.
                let r = DVector::from_vec(vec![p[0] - 2.0, p[1] - 0.25 + 0.5 * p[0] * p[0]]);
                Some((r, DMatrix::from_row_slice(2, 2, &[1.0, 0.0, p[0], 1.0])))
            })
            .unwrap()
        };
        let held = run(true);
        assert_eq!(held.termination, LmTermination::AtFace, "{held:?}");
        assert!(!held.termination.converged());
        assert!((held.params[0] - 0.5).abs() < 1e-12, "{held:?}");
        let free = run(false);
        assert!(free.termination.converged(), "{free:?}");
        assert!(
            (free.params[0] - 0.5).abs() < 1e-12 && (free.params[1] - 0.125).abs() < 1e-8,
            "{free:?}"
        );
        assert!(held.evaluations < free.evaluations);
    }

    /// A step clipped by the box to the trial point just rejected is not evaluated again: the damping
    /// grows until the trial moves.
    #[test]
    fn a_clipped_step_is_not_tried_twice() {
        let mut trials = Vec::new();
        let out = levenberg_marquardt(&[0.0], &[-0.5], &[0.5], &LmSettings::default(), |p| {
            trials.push(p[0]);
            // The Gauss-Newton step from 0 points far beyond the face at 0.5, where the cost is
            // higher than at 0 (a steep wall past 0.3).
            let wall = if p[0] > 0.3 {
                100.0 * (p[0] - 0.3)
            } else {
                0.0
            };
            let r = DVector::from_vec(vec![p[0] - 5.0 + wall, 0.1 * p[0]]);
            let d = if p[0] > 0.3 { 101.0 } else { 1.0 };
            Some((r, DMatrix::from_row_slice(2, 1, &[d, 0.1])))
        })
        .unwrap();
        // The face, rejected, is never the next trial again (without the rule it was, at each small
        // damping: the step from 0 is clipped to 0.5 until the damping is large).
        for pair in trials.windows(2) {
            assert!(pair[0] != 0.5 || pair[1] != 0.5, "{trials:?}");
        }
        assert!(out.params[0] > 0.2, "{out:?}");
    }
}
