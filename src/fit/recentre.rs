//! The dipoles' rule: re-centre the sample sets on the estimate until it no longer moves, then check
//! the quadrature's error at the optimum.
//!
//! **Common random numbers, re-centred.** The image integral's sample set follows a fixed reference
//! material (docs/forward-model.md), so that within one solve the objective is a smooth deterministic
//! function. A fit starts with the initial guess as the reference; when the solver stops, the sample
//! sets are rebuilt around the estimate and the solver is run again from it, until the estimate no
//! longer moves ([`settles`]; at most [`FitOptions::max_phases`] phases). Each solve is confined to a
//! box of a factor 4.5 around its reference, within which the sample set stays accurate; a solve that
//! ends on a face of the box is re-centred there and continued. The final estimate is then the optimum
//! of an objective whose sample set is matched to it.
//!
//! **The error control at the optimum**, under a tolerance (with a fixed rule the user chose the rule,
//! and the estimate would cost the rules of N/2 and N/4 points with gradients, 25-35% of an lm fit:
//! `predict --error-map` gives it). The first phase runs on a provisional fixed rule
//! ([`PROVISIONAL_POINTS`]); the first re-centring chooses the rules (every pixel climbs its levels at
//! the new reference), and so does a later re-centring that moves the reference by more than
//! [`RECHOOSE_MOVE`]; a smaller re-centring keeps every pixel's level, azimuths and switch points and
//! places only the radial nodes again (`ImageIntegral::recentre`), as the fixed rule's do. At the
//! optimum, where the rules' levels were chosen within [`ESTIMATE_MOVE`] of it (the usual end: chosen
//! at the second re-centring, the last move about 1e-6), their estimate there is the report's;
//! otherwise the error is estimated again at the optimum, the worst over the problem's images, and the
//! pixels that miss the tolerance there get finer rules (`BssrdfImage::refine`: they climb from their
//! level, the others keep theirs); if any rule changed, the phases run again from the optimum and the
//! error is estimated at their optimum. Choosing the rules at the start and at every re-centring had
//! cost three climbs, with the estimate at the optimum two thirds of an error-controlled fit at 1e-2;
//! the provisional phase and the kept rules make such fits 5-17% faster, the estimate from the rules'
//! reference 13-16% faster again (issue 32; docs/benchmarks.md).

use super::joint::{JointObservation, JointProblem};
use super::options::{FitError, FitOptions};
use super::problem::on_trust_face;
use super::rebuild::{AtOptimum, Next, Phase, Rebuild};
use super::report::{ChannelFit, End};
use super::statistics::Optimum;
use crate::forward::{BssrdfImage, IntegratorConfig};
use crate::image_model::ModelKind;
use crate::material::Material;
use crate::models::BssrdfKind;

/// The re-centring of a BSSRDF model's sample sets over one fit.
#[derive(Debug, Clone)]
pub(crate) struct Recentring {
    kind: BssrdfKind,
    /// The move of the phase before the last (for the contraction of the re-centrings).
    previous_move: f64,
    /// The reference of the phase before the last (the estimate two phases ago), to tell an
    /// alternation.
    previous_reference: Option<[f64; 2]>,
    /// Whether the error control at the optimum has refined the rules there once.
    retried: bool,
    /// Whether the next phase 0 continues the sequence of re-centrings before it: after a refinement
    /// at the optimum, which keeps the reference, its solve is judged as the last phase's successor.
    continuing: bool,
    /// The quadrature's worst estimated error at the optimum, `[value, gradients]`.
    estimate: Option<[f64; 2]>,
    /// The move of the last phase (in `ln sigma`), which the next re-centring follows.
    last_move: f64,
    /// Whether the sample sets are the first phase's provisional fixed rule ([`PROVISIONAL_POINTS`]),
    /// which the first re-centring replaces by the error control's rules.
    provisional: bool,
}

/// The points of the fixed rule of an error-controlled fit's first phase. That phase only steers the
/// estimate from the start to near the optimum, where the first re-centring chooses the error
/// control's rules; choosing them at the start as well (every pixel climbing its levels) cost a climb
/// for rules that missed the tolerance at the optimum anyway. 256 points (the fixed rule's default)
/// leave the first re-centring within 3e-3 of the optimum; 128 points left it 5e-2 away, where the
/// rules chosen there missed the tolerance at the optimum and the fit solved again: measured on the
/// fit benchmark, the fits with 256 were the fastest of 256, 128 and no provisional rule (issue 32,
/// docs/benchmarks.md).
const PROVISIONAL_POINTS: usize = 256;

/// A re-centring that moves the reference by more than this (in `ln sigma`, either coefficient)
/// chooses the error control's rules again at the new reference; a smaller one keeps every pixel's
/// level (`ImageIntegral::recentre`). After the provisional phase the re-centrings move by about
/// 5e-1, 3e-3 and 1e-6 (the fit benchmark), so that the rules are chosen at the first two references
/// and kept at the last: the rules at the optimum are then those chosen within 1e-4 of it, and a fit of
/// the model's own prediction recovers it as exactly as with rules chosen at every re-centring (to
/// 1.8e-7 at most from the far starts of `examples/lm_starts.rs`). With 0.1 the rules were chosen at
/// the first reference only, some 3e-3 from the optimum: 7-10% faster again, but the self-fits
/// recovered the truth to 3.3e-6 only, depending on the start (issue 32, docs/benchmarks.md).
const RECHOOSE_MOVE: f64 = 1e-4;

/// The error control's estimate where the rules' levels were chosen stands for the estimate at the
/// optimum when the optimum is within this (in `ln sigma`, both coefficients) of that material
/// ([`Recentring::chosen_near`]). Twice [`RECHOOSE_MOVE`]: the re-centrings after a choice each move
/// by at most that, and their sum can pass it a little (measured: 1.02e-4 and 1.05e-4 from two of
/// the far starts of `examples/lm_starts.rs`); a move of 2e-4 changes the estimate by a like
/// fraction.
const ESTIMATE_MOVE: f64 = 2.0 * RECHOOSE_MOVE;

impl Recentring {
    /// The rule of the BSSRDF `kind`.
    pub(crate) fn new(kind: BssrdfKind) -> Self {
        Self {
            kind,
            previous_move: f64::INFINITY,
            previous_reference: None,
            retried: false,
            continuing: false,
            estimate: None,
            last_move: f64::INFINITY,
            provisional: false,
        }
    }

    /// The quadrature's worst estimated relative error `[value, gradients]` at `p` over every image
    /// ([`crate::forward::ImageIntegral::error_estimate`]); `None` if any image has none (mc, qmc).
    fn error_at(problem: &JointProblem<BssrdfImage>, p: [f64; 2]) -> Option<[f64; 2]> {
        let material = problem.material_at(p);
        let mut worst: Option<[f64; 2]> = None;
        for m in problem.members() {
            let e = m.model().error_estimate(&material)?;
            let e = [e.worst_value(), e.worst_gradient()];
            worst = Some(worst.map_or(e, |w| [w[0].max(e[0]), w[1].max(e[1])]));
        }
        worst
    }

    /// The worst estimated relative errors `[value, gradients]` over every image at the material its
    /// rules' levels were chosen at, where that is within [`ESTIMATE_MOVE`] of the optimum `p` in both
    /// coefficients (in `ln sigma`) and no refinement changed the levels since
    /// (`ImageIntegral::chosen_error`; re-centrings that keep the levels may have placed the radial
    /// nodes again since, each after a move of at most [`RECHOOSE_MOVE`]); `None` otherwise.
    ///
    /// They stand for the estimate at the optimum: the estimate is a smooth function of the material
    /// and of the reference the nodes are placed for (common random numbers), and the move left,
    /// about 1e-6 in a fit that settles (the contraction of the re-centrings, [`settles`]), changes it
    /// by a like fraction, far below its own accuracy (a difference of two rules, not a bound).
    /// Estimating it again at the optimum cost the rules of N/2 and N/4 points at every pixel, 15-20%
    /// of an error-controlled fit; and at a tolerance met by a hair where the rules were chosen, the
    /// estimate at the optimum missed it by such a fraction (0.06%) and the fit solved again for a
    /// move of 3.5e-6 (issue 32, docs/benchmarks.md).
    fn chosen_near(problem: &JointProblem<BssrdfImage>, p: [f64; 2]) -> Option<[f64; 2]> {
        let mut worst = [0.0f64; 2];
        for m in problem.members() {
            let (at, [value, gradient]) = m.model().integral()?.chosen_error()?;
            let moved = (p[0] - at.sigma_a.ln())
                .abs()
                .max((p[1] - at.sigma_s.ln()).abs());
            if moved.is_nan() || moved > ESTIMATE_MOVE {
                return None;
            }
            worst = [worst[0].max(value), worst[1].max(gradient)];
        }
        Some(worst)
    }
}

/// Whether the estimate `p` after a phase is where it was two phases ago (`before`, the previous
/// phase's reference), a move of `moved` ago: the re-centrings alternate. Equal to within a
/// millionth of the move.
fn alternates(p: [f64; 2], before: Option<[f64; 2]>, moved: f64) -> bool {
    before.is_some_and(|b| {
        moved > 0.0 && (p[0] - b[0]).abs().max((p[1] - b[1]).abs()) <= 1e-6 * moved
    })
}

/// Whether the re-centrings have settled after one that moved the estimate by `moved` (in `ln sigma`),
/// the one before by `previous` (infinite after the first re-centring).
///
/// Settled when the move is below 1e-9, or when the re-centrings contract (each move at most a tenth of
/// the one before, the rate `c = moved / previous`) and the distance to their fixed point that the rate
/// predicts, `moved c / (1 - c)`, is below 1e-8, a hundredth of the accuracy of a self-fit. Measured on
/// the fit benchmark (2026-12-17): the moves fall by about 1e-3 per re-centring (5e-1, 2e-3, 2e-6 at
/// R = 1 mm), so the second rule saves the last re-centring, whose solve did not move the estimate at all
/// (0.2 of 1.4 s at R = 1 mm).
fn settles(moved: f64, previous: f64) -> bool {
    let c = moved / previous;
    moved < 1e-9 || (previous.is_finite() && c <= 0.1 && moved * c / (1.0 - c) < 1e-8)
}

impl Rebuild for Recentring {
    type Model = BssrdfImage;
    const CARRY_DAMPING: bool = true;

    fn kind(&self) -> ModelKind {
        self.kind.into()
    }

    fn describe(&self, options: &FitOptions) -> (String, usize, Option<f64>) {
        let config = &options.integrator;
        let tolerance = config.adaptive_tolerance();
        let samples = match tolerance {
            Some(_) => config.max_samples,
            None => config.samples,
        };
        (config.kind.name().to_string(), samples, tolerance)
    }

    fn check(&self, _options: &FitOptions) -> Result<(), FitError> {
        Ok(())
    }

    fn start(
        &mut self,
        _observations: &[JointObservation],
        _channel: &str,
        _options: &FitOptions,
        init: [f64; 2],
    ) -> Result<[f64; 2], FitError> {
        Ok(init)
    }

    fn build(
        &mut self,
        observations: &[JointObservation],
        reference: &Material,
        options: &FitOptions,
    ) -> Result<Vec<BssrdfImage>, FitError> {
        // The first phase on a provisional fixed rule where the error control will choose the rules
        // at the first re-centring (there is one after the first phase unless a fit has one phase).
        self.provisional =
            options.integrator.adaptive_tolerance().is_some() && options.max_phases > 1;
        let config = match self.provisional {
            true => IntegratorConfig {
                tolerance: None,
                samples: PROVISIONAL_POINTS,
                ..options.integrator
            },
            false => options.integrator,
        };
        observations
            .iter()
            .map(|o| Ok(BssrdfImage::new(&o.scene, self.kind, config, reference)?))
            .collect()
    }

    /// Settled when the estimate is inside the box and (after the first phase) the re-centred sample
    /// set no longer moves it ([`settles`]); otherwise re-centre on the estimate, up to
    /// [`FitOptions::max_phases`] phases.
    fn next(
        &mut self,
        _problem: &JointProblem<BssrdfImage>,
        phase: Phase,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Result<Next, FitError> {
        // A phase 0 after a refinement at the optimum solved on the same reference as the phase
        // before it, whose contraction still predicts what a re-centring would move (`settles`).
        let continues = phase.index > 0 || std::mem::take(&mut self.continuing);
        if !continues {
            self.previous_move = f64::INFINITY;
            self.previous_reference = None;
        }
        let on_face = on_trust_face(p, &phase.bounds);
        let r = phase.reference;
        let moved = (p[0] - r[0]).abs().max((p[1] - r[1]).abs());
        if !on_face && continues && settles(moved, self.previous_move) {
            return Ok(Next::Settled);
        }
        if !on_face && alternates(p, self.previous_reference, moved) {
            return Ok(Next::Stop(End::Alternating { amplitude: moved }));
        }
        if phase.index > 0 {
            self.previous_move = moved;
        }
        self.last_move = moved;
        self.previous_reference = Some(r);
        if phase.index + 1 < options.max_phases.max(1) {
            return Ok(Next::Rebuild);
        }
        // The last phase: still moving is a divergence; a move below 1e-6 is reported as it is.
        if on_face || moved > 1e-6 {
            return Ok(Next::Diverged(format!(
                "after {} re-centrings the estimate (sigma_a, sigma_s) = ({:.3e}, {:.3e}) mm^-1 was still moving (by {moved:.1e} in ln sigma in the last one)",
                phase.index + 1,
                p[0].exp(),
                p[1].exp()
            )));
        }
        Ok(Next::Stop(End::NotSettled { last_move: moved }))
    }

    /// Re-centre every image's sample sets on `reference`: after the provisional first phase the
    /// error control's rules are chosen there, later again after a move of more than
    /// [`RECHOOSE_MOVE`], and kept after a smaller one.
    fn rebuild(
        &mut self,
        problem: &mut JointProblem<BssrdfImage>,
        reference: &Material,
        options: &FitOptions,
    ) -> Result<(), FitError> {
        let provisional = std::mem::take(&mut self.provisional);
        let choose = self.last_move > RECHOOSE_MOVE;
        for member in problem.members_mut() {
            let model = member.model_mut();
            match (provisional, choose) {
                (true, _) => model.rebuild_with(options.integrator, reference)?,
                (false, true) => model.rechoose(reference)?,
                (false, false) => model.recentre(reference)?,
            }
        }
        Ok(())
    }

    /// The error control (module documentation): once re-centred on the optimum and run again where
    /// the estimate there misses the tolerance.
    fn at_optimum(
        &mut self,
        problem: &mut JointProblem<BssrdfImage>,
        p: [f64; 2],
        options: &FitOptions,
    ) -> Result<AtOptimum, FitError> {
        let Some(tolerance) = options.integrator.adaptive_tolerance() else {
            return Ok(AtOptimum::Done);
        };
        let material = problem.material_at(p);
        if self.retried {
            self.estimate = Self::error_at(problem, p);
            return Ok(AtOptimum::Done);
        }
        // Rules chosen within ESTIMATE_MOVE of the optimum: their estimate there stands for the
        // optimum's.
        if let Some(worst) = Self::chosen_near(problem, p) {
            self.estimate = Some(worst);
            return Ok(AtOptimum::Done);
        }
        // The estimate at the optimum; the pixels that miss the tolerance there get finer rules.
        let (mut worst, mut changed) = (None::<[f64; 2]>, false);
        for member in problem.members_mut() {
            let Some((e, refined)) = member.model_mut().refine(&material, tolerance)? else {
                self.estimate = None;
                return Ok(AtOptimum::Done);
            };
            worst = Some(worst.map_or(e, |w| [w[0].max(e[0]), w[1].max(e[1])]));
            changed |= refined;
        }
        self.estimate = worst;
        if !changed {
            return Ok(AtOptimum::Done);
        }
        self.retried = true;
        self.continuing = true;
        Ok(AtOptimum::Again)
    }

    fn report(
        &self,
        _problem: &JointProblem<BssrdfImage>,
        _p: [f64; 2],
        _optimum: &Optimum,
        fit: &mut ChannelFit,
    ) {
        fit.estimated_error = self.estimate;
    }
}

#[cfg(test)]
mod tests {
    use super::{alternates, settles};

    #[test]
    fn re_centrings_settle_on_a_small_move_or_a_fast_contraction() {
        // A move below 1e-9 settles at once.
        assert!(settles(5e-10, f64::INFINITY));
        assert!(!settles(2e-9, f64::INFINITY));
        // R = 1 mm of the fit benchmark: 1.9e-3 then 2.0e-6, a rate of 1e-3: 2e-9 left.
        assert!(settles(2.043e-6, 1.925e-3));
        // A slow contraction (0.5) is not extrapolated, however small the move.
        assert!(!settles(2e-8, 4e-8));
        // A fast one with too much left (1e-6 predicted) goes on.
        assert!(!settles(1e-4, 1e-2));
        // A move that grew is never settled by the rate.
        assert!(!settles(1e-7, 1e-8));
    }

    #[test]
    fn an_estimate_back_where_it_was_two_phases_ago_alternates() {
        // The photograph at R = 10 mm: the estimate between two points 2.68e-6 apart.
        let (a, b) = (
            [-4.599830842266, -1.203877185613],
            [-4.599828159767, -1.203876650729],
        );
        assert!(alternates(a, Some(a), 2.68e-6));
        assert!(!alternates(a, Some(b), 2.68e-6));
        // No phase two back, or no move at all (that settles instead).
        assert!(!alternates(a, None, 2.68e-6));
        assert!(!alternates(a, Some(a), 0.0));
    }
}
