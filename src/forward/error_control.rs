//! Error control of the quadrature: a rule per pixel that meets a relative tolerance on the value and on
//! both gradients, and the estimate of every pixel's error.
//!
//! The rules of a pixel form a sequence of levels, `N_l = 64 * 2^l` points (each split into azimuths and
//! radial nodes as the fixed rule of that many points). The error of the rule of `N` points is estimated
//! from the differences of successive levels, `d(N) = |Q(N/2) - Q(N)|` (of `L`, `dL/dsigma_a` and
//! `dL/dsigma_s`):
//!
//! ```text
//! rho = min(d(N) / d(N/2), 0.8),   e(N) = max( d(N) max(1, rho / (1 - rho)), d(N/2) / 2 )
//! ```
//!
//! relative to `|L|` for the value and to `max(|dL/dsigma|, 1e-3 L / sigma)` for a gradient (a gradient
//! can pass through zero). `d(N)` is the error of the coarser rule, so while the rules converge it
//! over-states the error of the finer one, which the pixel uses, as long as the rules converge by at
//! least 2 per doubling; where they converge more slowly (`rho > 1/2`) the first term extrapolates the
//! geometric series of the differences ([`SLOWEST_CONVERGENCE`]), and the second guards against two
//! rules that agree by accident ([`FASTEST_CONVERGENCE`]). It is an estimate, not a bound: a pixel whose
//! successive rules agree while all are off is under-estimated (docs/limits.md); the rules are made to
//! refine every piece of every azimuth's lit interval at every level (`subdivided` in integrators.rs),
//! so that no piece keeps the same nodes from one level to the next. When the sample sets
//! are built, every pixel climbs the levels from `Q(64), Q(128)` until `e(N)` is within the tolerance
//! (value; gradients `gradient_factor` times it) for the reference material and every model the forward
//! model serves, and keeps the rule of `N` points; the sample set stays fixed afterwards (common random
//! numbers: the estimate is a smooth function of the coefficients). [`ImageIntegral::error_estimate`]
//! estimates the error again at any other material.

use super::{
    Azimuth, ImageIntegral, IntegratorConfig, IntegratorKind, Prediction, RadialMap, Sample,
    quadrature_split,
};
use crate::derivatives::seed_sigma;
use crate::image::Image;
use crate::material::{Coefficients, Material};
use crate::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole};
use crate::scalar::{Grad2, grad2_parts};
use rayon::prelude::*;
use std::sync::Arc;

/// The default relative tolerance of the quadrature per pixel (of the value; the gradients get
/// `gradient_factor` times it).
pub const DEFAULT_TOLERANCE: f64 = 1e-3;

/// The coarsest rule of the error control (points per pixel); the first comparison is of 64 and 128
/// (smaller rules can agree by accident before they converge: measured, 32 and 64 points did).
pub(super) const FIRST_LEVEL: usize = 64;

/// The floor of a gradient's scale, relative to `L / sigma`: a gradient that passes through zero is
/// measured against `1e-3 L / sigma` (issue 15).
const GRADIENT_FLOOR: f64 = 1e-3;

/// What the error control chose for every computed pixel.
#[derive(Debug, Clone)]
pub(super) struct Levels {
    /// The models whose value and gradients the rules were chosen for.
    pub models: Vec<BssrdfKind>,
    /// The points of every computed pixel's rule (the `samples` of its split).
    pub samples: Vec<usize>,
    /// Per model (in the order of `models`), per computed pixel: the estimated relative errors of the
    /// value and the two gradients at the reference material.
    pub estimates: Vec<Vec<[f64; 3]>>,
    /// Per model, per computed pixel: `(L, dL/dsigma_a, dL/dsigma_s)` of the kept rule at the
    /// reference material, as the error control evaluated them (served again by
    /// [`ImageIntegral::evaluate`] at the reference; empty when not evaluated).
    pub values: Vec<Vec<[f64; 3]>>,
    /// The samples of all the rules together (the sets' lengths, summed: known whether or not the
    /// sets are kept).
    pub total_samples: usize,
    /// The material the levels were chosen at and the worst estimated errors `[value, gradients]`
    /// there (every model): kept over the re-centrings that keep the levels, dropped where a
    /// refinement changes them ([`ImageIntegral::chosen_error`]).
    pub chosen: Option<(Material, [f64; 2])>,
}

/// What the error control chose for one pixel.
struct Chosen {
    /// The points of its rule.
    points: usize,
    /// Per model: the estimated relative errors of the value and the two gradients at the reference.
    errors: Vec<[f64; 3]>,
    /// Per model: `(L, dL/dsigma_a, dL/dsigma_s)` of the kept rule at the reference.
    values: Vec<[f64; 3]>,
    /// The length of the rule's sample set.
    length: usize,
    /// The rule's sample set and its azimuths, when they are kept.
    kept: Option<(Vec<Sample>, Vec<Azimuth>)>,
}

/// The sample sets of the computed pixels' kept rules and their azimuths (with the switch points of
/// their lit intervals), in order.
pub(super) type KeptRules = (Vec<Vec<Sample>>, Vec<Vec<Azimuth>>);

/// A pixel's finer rule of [`ImageIntegral::refine_at`].
struct Refined {
    /// Its points.
    points: usize,
    /// Its sample set.
    samples: Vec<Sample>,
    /// Its azimuths, with the switch points of their lit intervals.
    azimuths: Vec<Azimuth>,
}

/// The estimated relative error of every pixel of a prediction (0 outside the sphere).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorEstimate {
    /// Of the value `L`.
    pub value: Image,
    /// Of `dL/dsigma_a`, relative to `max(|dL/dsigma_a|, 1e-3 L / sigma_a)`.
    pub d_sigma_a: Image,
    /// Of `dL/dsigma_s`, relative to `max(|dL/dsigma_s|, 1e-3 L / sigma_s)`.
    pub d_sigma_s: Image,
}

impl ErrorEstimate {
    /// The largest estimated error of the value over the sphere pixels.
    pub fn worst_value(&self) -> f64 {
        worst(&self.value)
    }

    /// The largest estimated error of either gradient over the sphere pixels.
    pub fn worst_gradient(&self) -> f64 {
        worst(&self.d_sigma_a).max(worst(&self.d_sigma_s))
    }

    /// The largest estimated error of the value or a gradient over the sphere pixels.
    pub fn worst(&self) -> f64 {
        self.worst_value().max(self.worst_gradient())
    }
}

/// The largest value over the sphere pixels (NaN counts as infinite: a failed estimate is a miss).
fn worst(image: &Image) -> f64 {
    image
        .values
        .iter()
        .zip(&image.mask)
        .filter(|(_, m)| **m)
        .map(|(v, _)| if v.is_nan() { f64::INFINITY } else { *v })
        .fold(0.0, f64::max)
}

/// `|a - b| / scale`, 0 when they agree (also at a zero scale), infinite when they differ at a zero one.
fn relative(a: f64, b: f64, scale: f64) -> f64 {
    let diff = (a - b).abs();
    if diff == 0.0 {
        0.0
    } else if scale > 0.0 {
        diff / scale
    } else {
        f64::INFINITY
    }
}

/// The relative differences of `(L, dL/dsigma_a, dL/dsigma_s)` between an estimate and a reference
/// (`reference` sets the scales): the value relative to `|L|`, a gradient relative to
/// `max(|dL/dsigma|, 1e-3 |L| / sigma)`. At `sigma = 0` the floor is infinite: that gradient is not
/// measured (its relative difference is 0).
///
/// A reference value of 0 (or not finite) gives infinite errors: every sphere pixel sees part of the
/// lit cap, so a zero sum means that the rule missed what it should integrate (or that the radiance
/// underflows f64), and the error is unknown.
pub fn relative_errors(estimate: [f64; 3], reference: [f64; 3], sigma: [f64; 2]) -> [f64; 3] {
    if !(reference[0].abs() > 0.0 && reference[0].is_finite()) {
        return [f64::INFINITY; 3];
    }
    let floor = |j: usize| GRADIENT_FLOOR * reference[0].abs() / sigma[j];
    [
        relative(estimate[0], reference[0], reference[0].abs()),
        relative(estimate[1], reference[1], reference[1].abs().max(floor(0))),
        relative(estimate[2], reference[2], reference[2].abs().max(floor(1))),
    ]
}

/// The fastest convergence the estimate assumes, per doubling of the points: the error of `Q(N)` is
/// taken as at least `d(N/2) / 2`. Two rules can agree by accident before they converge (measured: the
/// rules of 256 and 512 points of a pixel at the limb agreed to 6e-5 while the 512-point rule was off by
/// 1.1e-4, after a difference of 2e-3 between 128 and 256; and a pixel of the sparse grid whose error
/// fell by only 1.2 from 512 to 1024 points after a difference of 6e-5, where `d(512) / 4` was 0.7 of
/// the 1024-point rule's error). With `1/4` the estimate bounded the achieved error in 97.2% of the
/// values and gradients of the sparse grid (tests/error_control.rs) at 1e-3 and 97.4% at 1e-4; with
/// `1/2`, 99.4% and 99.6% (2026-12-18; it costs 18% to 29% more sample points on the paper's material
/// at 1e-3).
const FASTEST_CONVERGENCE: f64 = 0.5;

/// The slowest convergence per doubling of the points that the estimate extrapolates: a ratio
/// `d(N) / d(N/2)` above it (or differences that grow) is taken as this ratio (`rho / (1 - rho) = 4`).
const SLOWEST_CONVERGENCE: f64 = 0.8;

/// The estimated error of the rule of `N` points from the last difference `d = d(N)` and the one
/// before, `d_prev = d(N/2)` (when the level exists), per quantity:
///
/// ```text
/// rho = min(d(N) / d(N/2), 0.8),   e(N) = max( d(N) max(1, rho / (1 - rho)), d(N/2) / 2 )
/// ```
///
/// `d(N)` is the error of the coarser rule; if the differences keep shrinking by `rho` per doubling,
/// the finer rule's error is the rest of the geometric series, `d(N) rho / (1 - rho)`, which exceeds
/// `d(N)` when the rules converge by less than 2 per doubling (measured: pixels near a kink of the
/// integrand whose rules converge by less than 2 per doubling, with `d(N)` 1.0 to 1.6 times below the
/// achieved error; the extrapolation raised the share of the sparse grid's values and gradients that
/// the estimate bounds from 99.1% to 99.4% at 1e-3 and from 98.7% to 99.6% at 1e-4, for 1% to 4% more
/// points). [`FASTEST_CONVERGENCE`] guards against two rules that agree by accident;
/// [`SLOWEST_CONVERGENCE`] bounds the extrapolation where the differences are not yet shrinking.
pub(super) fn estimated(d: [f64; 3], d_prev: Option<[f64; 3]>) -> [f64; 3] {
    let prev = d_prev.unwrap_or([0.0; 3]);
    std::array::from_fn(|j| {
        let rho = if prev[j] > 0.0 {
            (d[j] / prev[j]).min(SLOWEST_CONVERGENCE)
        } else {
            0.0
        };
        (d[j] * (rho / (1.0 - rho)).max(1.0)).max(FASTEST_CONVERGENCE * prev[j])
    })
}

/// The worst `[value, gradients]` of per-model, per-pixel estimates (a NaN counts as infinite).
fn worst_of(estimates: &[Vec<[f64; 3]>]) -> [f64; 2] {
    estimates.iter().flatten().fold([0.0, 0.0], |[v, g], e| {
        [
            max3([e[0], 0.0, 0.0]).max(v),
            max3([0.0, e[1], e[2]]).max(g),
        ]
    })
}

fn triple(v: &Grad2) -> [f64; 3] {
    let g = grad2_parts(v);
    [v.re, g[0], g[1]]
}

fn max3(e: [f64; 3]) -> f64 {
    e.iter()
        .map(|x| if x.is_nan() { f64::INFINITY } else { *x })
        .fold(0.0, f64::max)
}

/// The largest of the value's error and the gradients' errors divided by `gradient_factor`: the error
/// in units of the value's tolerance (NaN counts as infinite).
fn scaled_worst(e: [f64; 3], gradient_factor: f64) -> f64 {
    max3([e[0], e[1] / gradient_factor, e[2] / gradient_factor])
}

impl IntegratorConfig {
    /// The most points per pixel of the error control, on its sequence of levels.
    pub(super) fn top_level(&self) -> usize {
        let mut n = 2 * FIRST_LEVEL;
        while 2 * n <= self.max_samples {
            n *= 2;
        }
        n
    }
}

impl ImageIntegral {
    /// The quadrature's sample set of one pixel for the rule of `n` points.
    pub(super) fn quadrature_samples(&self, px: &super::PixelGeometry, n: usize) -> Vec<Sample> {
        let mut out = Vec::with_capacity(n + 16);
        self.quadrature_samples_into(px, n, &mut out);
        out
    }

    /// [`ImageIntegral::quadrature_samples`] into `out` (cleared first; its memory is reused), and the
    /// rule's azimuths (the same samples as [`super::SamplingContext::quadrature`]).
    fn quadrature_samples_into(
        &self,
        px: &super::PixelGeometry,
        n: usize,
        out: &mut Vec<Sample>,
    ) -> Vec<Azimuth> {
        let (n_phi, n_theta) = quadrature_split(n, self.optical_radius);
        let azimuths = self.context.azimuths(px, n_phi, &self.rules);
        out.clear();
        self.context
            .radial_quadrature(px, &azimuths, n_theta, &self.rules, out);
        azimuths
    }

    /// `(L, dL/dsigma_a, dL/dsigma_s)` of one pixel over `samples` for the model `kind`.
    fn pixel_triple(
        &self,
        kind: BssrdfKind,
        c: &Coefficients<Grad2>,
        px: &super::PixelGeometry,
        samples: &[Sample],
    ) -> [f64; 3] {
        triple(&match kind {
            BssrdfKind::Directional => self.pixel_value(&DirectionalDipole, c, px, samples),
            BssrdfKind::Dipole => self.pixel_value(&ClassicDipole, c, px, samples),
        })
    }

    /// The error control at build time: for every computed pixel, the rule of the smallest level whose
    /// estimated error (against the level below) is within `tolerance` for every model of `models` at
    /// the reference material, with its sample set and its azimuths if `keep` (else `None`: a forward
    /// model that only serves its own evaluation at the reference never reads them).
    ///
    /// The levels of a pixel are placed one after the other in one buffer per worker, whose memory is
    /// reused (fresh memory for every level, and its page faults, were a seventh of a build in a fresh
    /// process); the kept rule is copied out of it.
    pub(super) fn choose_levels(
        &self,
        tolerance: f64,
        models: &[BssrdfKind],
        keep: bool,
    ) -> (Levels, Option<KeptRules>) {
        let c = seed_sigma(&self.reference).coefficients();
        let sigma = [self.reference.sigma_a, self.reference.sigma_s];
        let top = self.config.top_level();
        self.progress
            .restart(self.pixels.len() as u64, "pixels (error control)");
        let chosen: Vec<Chosen> = self
            .pixels
            .par_iter()
            .map_init(Vec::new, |buffer: &mut Vec<Sample>, px| {
                self.progress.inc(1);
                let mut values = |n: usize| -> (Vec<[f64; 3]>, Vec<Azimuth>) {
                    let azimuths = self.quadrature_samples_into(px, n, buffer);
                    let values = models
                        .iter()
                        .map(|&m| self.pixel_triple(m, &c, px, buffer))
                        .collect();
                    (values, azimuths)
                };
                let mut n = 2 * FIRST_LEVEL;
                let (mut coarse, _) = values(FIRST_LEVEL);
                // The guard of the first comparison: the difference of the rules of 32 and 64 points.
                let (guard, _) = values(FIRST_LEVEL / 2);
                let mut previous: Option<Vec<[f64; 3]>> = Some(
                    guard
                        .iter()
                        .zip(&coarse)
                        .map(|(a, b)| relative_errors(*a, *b, sigma))
                        .collect(),
                );
                loop {
                    let (fine, azimuths) = values(n);
                    let differences: Vec<[f64; 3]> = coarse
                        .iter()
                        .zip(&fine)
                        .map(|(a, b)| relative_errors(*a, *b, sigma))
                        .collect();
                    let errors: Vec<[f64; 3]> = differences
                        .iter()
                        .enumerate()
                        .map(|(m, d)| estimated(*d, previous.as_ref().map(|p| p[m])))
                        .collect();
                    previous = Some(differences);
                    let worst = errors
                        .iter()
                        .map(|e| scaled_worst(*e, self.config.gradient_factor))
                        .fold(0.0, f64::max);
                    if worst <= tolerance || n >= top {
                        return Chosen {
                            points: n,
                            errors,
                            values: fine,
                            length: buffer.len(),
                            kept: keep.then(|| (buffer.to_vec(), azimuths)),
                        };
                    }
                    n *= 2;
                    coarse = fine;
                }
            })
            .collect();
        self.progress.finish();
        let mut levels = Levels {
            models: models.to_vec(),
            samples: Vec::with_capacity(chosen.len()),
            estimates: vec![Vec::with_capacity(chosen.len()); models.len()],
            values: vec![Vec::with_capacity(chosen.len()); models.len()],
            total_samples: 0,
            chosen: None,
        };
        let capacity = if keep { chosen.len() } else { 0 };
        let (mut sets, mut azimuths) = (Vec::with_capacity(capacity), Vec::with_capacity(capacity));
        for pixel in chosen {
            levels.samples.push(pixel.points);
            levels.total_samples += pixel.length;
            for (m, (e, v)) in pixel.errors.into_iter().zip(pixel.values).enumerate() {
                levels.estimates[m].push(e);
                levels.values[m].push(v);
            }
            if let Some((set, a)) = pixel.kept {
                sets.push(set);
                azimuths.push(a);
            }
        }
        levels.chosen = Some((self.reference, worst_of(&levels.estimates)));
        (levels, keep.then_some((sets, azimuths)))
    }

    /// Re-centre the error control's rules on `reference` in place, keeping what a re-centring does
    /// not change: every pixel keeps the level its rule was chosen at, and the rule's azimuths with
    /// the switch points of their lit intervals (which do not depend on the material); only the radial
    /// nodes are placed again by the new reference's radial map, into the memory of the old ones. A
    /// pixel whose split into azimuths and radial nodes changes with the new optical radius
    /// ([`quadrature_split`]) gets its azimuths again. The estimates and values at the old reference
    /// are dropped (an estimate at the new one is computed where asked,
    /// [`ImageIntegral::error_estimate`]).
    ///
    /// The rules are not chosen again: a fit's re-centrings move the reference by less and less, and
    /// choosing again (climbing every pixel's levels from 32 points with gradients) cost two thirds of
    /// an error-controlled fit (issue 32); the fit estimates the error at its optimum and chooses the
    /// rules there if the kept ones miss the tolerance (`fit::recentre`).
    ///
    /// Returns `false`, and changes nothing, where the sample sets or their azimuths are not kept
    /// (beyond the memory budget): then only choosing again rebuilds the rules.
    pub(super) fn recentre_levels(&mut self, reference: &Material) -> bool {
        let (Some(levels), Some(_), Some(_)) = (&self.levels, &self.cache, &self.azimuths) else {
            return false;
        };
        let levels = Arc::clone(levels);
        let before = self.optical_radius;
        self.context.map = RadialMap::for_profile(&reference.coefficients(), self.context.radius);
        self.optical_radius = reference.coefficients().sigma_t_p * self.context.radius;
        self.reference = *reference;
        let (mut sets, mut azimuths) = self.take_kept();
        self.progress.restart(self.pixels.len() as u64, "samples");
        sets.par_iter_mut()
            .zip(azimuths.par_iter_mut())
            .zip(self.pixels.par_iter().zip(&levels.samples))
            .for_each(|((out, azimuths), (px, &n))| {
                self.progress.inc(1);
                let (n_phi, n_theta) = quadrature_split(n, self.optical_radius);
                if quadrature_split(n, before).0 != n_phi {
                    *azimuths = self.context.azimuths(px, n_phi, &self.rules);
                }
                out.clear();
                self.context
                    .radial_quadrature(px, azimuths, n_theta, &self.rules, out);
            });
        self.progress.finish();
        let samples = levels.samples.clone();
        self.keep_rules(&levels.models, samples, sets, azimuths, levels.chosen);
        true
    }

    /// The kept sample sets and their azimuths, taken out to be changed in place (the azimuths copied
    /// where another model shares them).
    fn take_kept(&mut self) -> KeptRules {
        let sets = self.cache.take().unwrap_or_default();
        let azimuths = self
            .azimuths
            .take()
            .map(|a| Arc::try_unwrap(a).unwrap_or_else(|shared| (*shared).clone()))
            .unwrap_or_default();
        (sets, azimuths)
    }

    /// Keep the rules of `samples` points per computed pixel for `models`, with their sample sets and
    /// azimuths; their estimates and values are computed where asked (the lane kernels' geometry of
    /// the old sets is recycled). `chosen`: where the levels were chosen and their estimate there
    /// ([`ImageIntegral::chosen_error`]; `None` for levels a refinement changed).
    fn keep_rules(
        &mut self,
        models: &[BssrdfKind],
        samples: Vec<usize>,
        sets: Vec<Vec<Sample>>,
        azimuths: Vec<Vec<Azimuth>>,
        chosen: Option<(Material, [f64; 2])>,
    ) {
        self.levels = Some(Arc::new(Levels {
            models: models.to_vec(),
            samples,
            estimates: vec![Vec::new(); models.len()],
            values: vec![Vec::new(); models.len()],
            total_samples: sets.iter().map(Vec::len).sum(),
            chosen,
        }));
        self.geometry = std::mem::take(&mut self.geometry).recycled();
        self.keep_sets(sets);
        self.azimuths = Some(Arc::new(azimuths));
    }

    /// The same forward model with every pixel's rule `factor` times as many points (for checks of the
    /// error control against a finer rule: under error control every pixel's level times `factor`,
    /// else the fixed rule times `factor`). The estimates are not carried over.
    pub fn refined(&self, factor: usize) -> Result<Self, super::ForwardError> {
        let Some(levels) = &self.levels else {
            let config = IntegratorConfig {
                samples: self.config.samples * factor,
                ..self.config
            };
            return Self::build(&self.scene, config, &self.reference, self.progress.clone());
        };
        let mut model = self.clone_without_samples();
        let samples: Vec<usize> = levels.samples.iter().map(|n| n * factor).collect();
        let top = samples.iter().copied().max().unwrap_or(FIRST_LEVEL);
        let (_, n_theta) = quadrature_split(top, self.optical_radius);
        model.rules = super::GaussRules::new(n_theta.max(2) * 2);
        let sets: Vec<Vec<Sample>> = (0..model.pixels.len())
            .into_par_iter()
            .map(|k| model.quadrature_samples(&model.pixels[k], samples[k]))
            .collect();
        model.levels = Some(Arc::new(Levels {
            models: levels.models.clone(),
            samples,
            estimates: vec![Vec::new(); levels.models.len()],
            values: vec![Vec::new(); levels.models.len()],
            total_samples: sets.iter().map(Vec::len).sum(),
            chosen: None,
        }));
        model.keep_sets(sets);
        Ok(model)
    }

    /// The points of the rule of computed pixel `k`: its level under error control, else the fixed
    /// rule's `samples`.
    pub(super) fn rule_points(&self, k: usize) -> usize {
        self.levels
            .as_ref()
            .map_or(self.config.samples, |l| l.samples[k])
    }

    /// The points per pixel of the rules: `(smallest, mean, largest)` over the computed pixels.
    pub fn rule_points_summary(&self) -> (usize, f64, usize) {
        let n = self.pixels.len().max(1);
        let points: Vec<usize> = (0..self.pixels.len())
            .map(|k| self.rule_points(k))
            .collect();
        (
            points.iter().copied().min().unwrap_or(0),
            points.iter().sum::<usize>() as f64 / n as f64,
            points.iter().copied().max().unwrap_or(0),
        )
    }

    /// The largest estimated errors `(value, gradients)` (every model served) of the rules at the
    /// reference material, as the error control found them (`None` without error control).
    pub fn reference_error(&self) -> Option<(f64, f64)> {
        let levels = self.levels.as_ref().filter(|l| !l.estimates[0].is_empty());
        levels.map(|l| {
            let [v, g] = worst_of(&l.estimates);
            (v, g)
        })
    }

    /// The material the error control chose the rules' levels at and the worst estimated errors
    /// `[value, gradients]` (every model served) of the rules it chose there: kept over re-centrings
    /// that keep the levels and place only the radial nodes again ([`ImageIntegral::recentre`]),
    /// dropped by a refinement or a re-choice elsewhere (`None` then, and without error control).
    /// After such a re-centring they are the estimate of the rules as they were at that material, not
    /// at the new reference: a fit takes them for its optimum where that is within 2e-4 of the
    /// material (`fit::recentre`).
    pub fn chosen_error(&self) -> Option<(Material, [f64; 2])> {
        self.levels.as_ref().and_then(|l| l.chosen)
    }

    /// The quadrature's estimate of its relative error in every pixel for `model` at `material` (value and
    /// both gradients), the difference of every pixel's rule from the rule of half as many points; `None`
    /// for mc and qmc (whose standard errors say this). At the reference material of a forward model with
    /// error control it is the estimate the control found; elsewhere it is computed (a second sample set
    /// per pixel and two evaluations with gradients).
    pub fn error_estimate<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
    ) -> Option<ErrorEstimate> {
        if self.config.kind != IntegratorKind::Quadrature {
            return None;
        }
        let stored = self.levels.as_ref().and_then(|l| {
            let m = l.models.iter().position(|k| k.name() == model.name())?;
            (material == &self.reference && l.estimates[m].len() == self.pixels.len())
                .then(|| l.estimates[m].clone())
        });
        let computed = stored.unwrap_or_else(|| {
            let c = seed_sigma(material).coefficients();
            self.pixels
                .par_iter()
                .enumerate()
                .map(|(k, px)| self.pixel_estimate(model, &c, k, px).0)
                .collect()
        });
        let expanded = self.expand_with(&computed);
        let image = |j: usize| self.image_of(expanded.iter().map(|e| e[j]).collect());
        Some(ErrorEstimate {
            value: image(0),
            d_sigma_a: image(1),
            d_sigma_s: image(2),
        })
    }

    /// The estimated relative errors of computed pixel `k`'s rule at the coefficients `c` (seeded on
    /// `(sigma_a, sigma_s)`), from the rules of half and a quarter as many points; with the rule's
    /// `(L, dL/dsigma_a, dL/dsigma_s)` and the difference from the rule of half as many points.
    fn pixel_estimate<M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<Grad2>,
        k: usize,
        px: &super::PixelGeometry,
    ) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let sigma = [c.material.sigma_a.re, c.material.sigma_s.re];
        let n = self.rule_points(k);
        let value =
            |n: usize| triple(&self.pixel_value(model, c, px, &self.quadrature_samples(px, n)));
        let fine = self.with_samples(k, px, |s| triple(&self.pixel_value(model, c, px, s)));
        let half = value(n / 2);
        // The difference before, where its coarser level exists (under error control the first
        // comparison, of 64 and 128 points, has the guard of 32 and 64; a fixed rule the same way).
        let previous =
            (n / 4 >= FIRST_LEVEL / 2).then(|| relative_errors(value(n / 4), half, sigma));
        let difference = relative_errors(half, fine, sigma);
        (estimated(difference, previous), fine, difference)
    }

    /// The error control at a material other than the reference, in place: every computed pixel
    /// whose estimated error at `material` for `model` misses `tolerance` (value; gradients
    /// `gradient_factor` times it) climbs from its level to the first one that meets it there (or the
    /// top level), as [`ImageIntegral::choose_levels`] climbs from the first; every other pixel keeps
    /// its rule. Returns the worst estimated errors `[value, gradients]` before the refinement and the
    /// number of pixels refined; `None`, changing nothing, without error control or where the sample
    /// sets or their azimuths are not kept.
    ///
    /// A fit's optimum is near the reference its rules were chosen at, so that only the pixels whose
    /// error was at the tolerance there miss it at the optimum: refining these costs a few pixels'
    /// climbs, where choosing every rule again cost a build (issue 32).
    pub(super) fn refine_at<M: BssrdfModel>(
        &mut self,
        model: &M,
        material: &Material,
        tolerance: f64,
    ) -> Option<([f64; 2], usize)> {
        let (Some(levels), Some(_), Some(_)) = (&self.levels, &self.cache, &self.azimuths) else {
            return None;
        };
        let levels = Arc::clone(levels);
        let c = seed_sigma(material).coefficients();
        let outcome: Vec<([f64; 3], Option<Refined>)> = self
            .pixels
            .par_iter()
            .enumerate()
            .map(|(k, px)| self.climb_from(model, &c, k, px, tolerance))
            .collect();
        // The worst value and gradient errors (a NaN counts as infinite, as in `max3`).
        let worst = outcome.iter().fold([0.0f64; 2], |w, (e, _)| {
            [max3([e[0], w[0], 0.0]), max3([e[1], e[2], w[1]])]
        });
        let refined = outcome.iter().filter(|(_, new)| new.is_some()).count();
        if refined == 0 {
            return Some((worst, 0));
        }
        let mut samples = levels.samples.clone();
        let (mut sets, mut azimuths) = self.take_kept();
        for (k, (_, new)) in outcome.into_iter().enumerate() {
            if let Some(r) = new {
                (samples[k], sets[k], azimuths[k]) = (r.points, r.samples, r.azimuths);
            }
        }
        self.keep_rules(&levels.models, samples, sets, azimuths, None);
        Some((worst, refined))
    }

    /// One pixel of [`ImageIntegral::refine_at`]: its estimated errors at the coefficients `c`, and
    /// where they miss `tolerance` the first finer rule that meets it there (or the top level).
    fn climb_from<M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<Grad2>,
        k: usize,
        px: &super::PixelGeometry,
        tolerance: f64,
    ) -> ([f64; 3], Option<Refined>) {
        let sigma = [c.material.sigma_a.re, c.material.sigma_s.re];
        let (factor, top) = (self.config.gradient_factor, self.config.top_level());
        let (errors, mut coarse, mut previous) = self.pixel_estimate(model, c, k, px);
        let mut n = self.rule_points(k);
        if scaled_worst(errors, factor) <= tolerance || n >= top {
            return (errors, None);
        }
        let mut samples = Vec::new();
        loop {
            n *= 2;
            let azimuths = self.quadrature_samples_into(px, n, &mut samples);
            let fine = triple(&self.pixel_value(model, c, px, &samples));
            let difference = relative_errors(coarse, fine, sigma);
            let e = estimated(difference, Some(previous));
            if scaled_worst(e, factor) <= tolerance || n >= top {
                let points = n;
                return (
                    errors,
                    Some(Refined {
                        points,
                        samples,
                        azimuths,
                    }),
                );
            }
            (coarse, previous) = (fine, difference);
        }
    }

    /// The full image of per-pixel triples (mirror copies filled, background 0).
    fn expand_with(&self, computed: &[[f64; 3]]) -> Vec<[f64; 3]> {
        self.source
            .iter()
            .map(|s| s.map_or([0.0; 3], |k| computed[k]))
            .collect()
    }

    /// [`ImageIntegral::predict`] with the quadrature's estimate of its error per pixel
    /// ([`ImageIntegral::error_estimate`]; `None` for mc and qmc).
    pub fn predict_with_error<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
        gradients: bool,
    ) -> Prediction {
        Prediction {
            error: self.error_estimate(model, material),
            ..self.predict(model, material, gradients)
        }
    }
}
