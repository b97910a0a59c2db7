//! The path tracer as a forward model: the renderer's camera paths, recorded once at a reference
//! material, reweighted to any nearby `(sigma_a, sigma_s)` (docs/path-model.md).
//!
//! The image the renderer would estimate at another material is, path by path, the recorded
//! contribution times `(sigma_s / sigma_s0)^n exp(-(sigma_t - sigma_t0) l)` ([`record`]): a smooth,
//! deterministic function of the coefficients with an exact Jacobian, like the quadrature's common random
//! numbers, and unbiased for the true image (the renderer has no model error). Its accuracy falls as the
//! material moves away from the reference, because the weights spread: the effective sample size of
//! each pixel's contributions, relative to the reference's, measures it, and decides how far the model
//! is trusted ([`PathModel::trusts`]).
//!
//! | parameter | meaning | default |
//! |---|---|---|
//! | `spp` | samples per pixel of the record | 1024 |
//! | `batches` | independent batches, for the model's own standard errors | 16 |
//! | `seed` | the random streams (those of `sssfit render` with the same seed) | 1 |
//! | `max_bytes` | the most memory the record may take | 2 GiB |
//! | `time_limit` | stop making samples by then, every batch with the same count (the renderer's rounds) | none |
//! | [`TRUST_ESS`] | the relative effective sample size below which a material is not trusted | 0.5 |
//! | [`TRUST_QUANTILE`] | the share of pixels allowed below it | 0.1 |

pub mod moments;
pub mod record;
pub mod reweight;

use crate::image_model::{Evaluation, ImageModel, PixelNoise};
use crate::material::Material;
use crate::progress::Progress;
use crate::render::{RenderError, Renderer};
use crate::scalar::Single;
use crate::scene::{Mirror, Scene};
use nalgebra::DMatrix;
use rayon::prelude::*;
use record::{
    Moments, PixelRecord, RecordError, RecordSettings, RecordStatistics, moment_pixels,
    record_pixels,
};
use reweight::{Reweighted, Shift, reweight, reweight_scalar};
use std::sync::Mutex;

/// A material is trusted where at most a share [`TRUST_QUANTILE`] of the pixels have an effective
/// sample size below `TRUST_ESS` times their reference's.
pub const TRUST_ESS: f64 = 0.5;

/// The share of the pixels allowed below [`TRUST_ESS`].
pub const TRUST_QUANTILE: f64 = 0.1;

/// The largest step from the reference in `ln sigma` a solve may take: a box around the finer check of
/// the effective sample size, which is what limits the steps in practice. It is wide because a
/// coefficient far below the other changes the weights little over a large range of its logarithm (a
/// sigma_a of 1e-5 against a sigma_s of 0.3).
pub const TRUST_BOX: f64 = 5.0;

/// A path model that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathModelError {
    /// The renderer cannot render the scene.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The record cannot be made.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// What a path model holds of the renderer's paths, per computed pixel.
#[derive(Debug, Clone)]
enum Paths {
    /// Every contribution, reweighted exactly to any material ([`record`]).
    Recorded(Vec<PixelRecord>),
    /// Per batch, the moments of the contributions: a model of second order around the reference
    /// that stores nothing per path ([`moments`]).
    Snapshot(Vec<Vec<Moments>>),
}

/// The image of the renderer's paths recorded at a reference material, reweighted (or, for a
/// snapshot, expanded to second order about it).
#[derive(Debug)]
pub struct PathModel {
    scene: Scene,
    reference: Material,
    settings: RecordSettings,
    /// The computed pixels (one half of the sphere pixels where the scene has a mirror plane).
    pixels: Vec<usize>,
    /// For every image pixel, the computed pixel whose value it takes.
    source: Vec<Option<usize>>,
    paths: Paths,
    /// The effective sample size of every computed pixel at the reference.
    reference_ess: Vec<f64>,
    statistics: RecordStatistics,
    /// The last trust decision: `(sigma_a, sigma_s)` and its relative effective sample size quantile.
    memo: Mutex<Option<([f64; 2], f64)>>,
}

impl Clone for PathModel {
    fn clone(&self) -> Self {
        Self {
            scene: self.scene.clone(),
            reference: self.reference,
            settings: self.settings,
            pixels: self.pixels.clone(),
            source: self.source.clone(),
            paths: self.paths.clone(),
            reference_ess: self.reference_ess.clone(),
            statistics: self.statistics,
            memo: Mutex::new(*self.memo.lock().expect("the memo is never poisoned")),
        }
    }
}

impl PathModel {
    /// Record the paths of `scene` at `reference` with `settings`, reporting to `progress`. Where the
    /// scene has a mirror plane only one half of the sphere pixels is traced. Where the settings' time
    /// limit stops the record, the model's settings have the samples per pixel made.
    pub fn record(
        scene: &Scene,
        reference: &Material,
        settings: RecordSettings,
        progress: &Progress,
    ) -> Result<Self, PathModelError> {
        let renderer = Renderer::new(scene, reference)?;
        let (pixels, source) = computed_pixels(scene);
        let (records, statistics) = record_pixels(&renderer, &pixels, &settings, progress)?;
        Ok(Self::with_paths(
            scene,
            reference,
            settings,
            (pixels, source),
            Paths::Recorded(records),
            statistics,
        ))
    }

    /// A snapshot of the paths of `scene` at `reference` with `settings`: the moments of every
    /// batch's contributions ([`moments`]), made with the streams, rounds and time limit of a record
    /// but with memory that does not grow with the samples. A model of second order about the
    /// reference, trusted where the spread of the reweighting exponents stays within
    /// [`moments::SNAPSHOT_SPREAD`].
    pub fn snapshot(
        scene: &Scene,
        reference: &Material,
        settings: RecordSettings,
        progress: &Progress,
    ) -> Result<Self, PathModelError> {
        let renderer = Renderer::new(scene, reference)?;
        let (pixels, source) = computed_pixels(scene);
        let (moments, statistics) = moment_pixels(&renderer, &pixels, &settings, progress)?;
        Ok(Self::with_paths(
            scene,
            reference,
            settings,
            (pixels, source),
            Paths::Snapshot(moments),
            statistics,
        ))
    }

    /// The model of `paths` made with `settings` (their samples per pixel those made).
    fn with_paths(
        scene: &Scene,
        reference: &Material,
        settings: RecordSettings,
        (pixels, source): (Vec<usize>, Vec<Option<usize>>),
        paths: Paths,
        statistics: RecordStatistics,
    ) -> Self {
        let mut model = Self {
            scene: scene.clone(),
            reference: *reference,
            settings: RecordSettings {
                spp: statistics.spp,
                ..settings
            },
            pixels,
            source,
            paths,
            reference_ess: Vec::new(),
            statistics,
            memo: Mutex::new(None),
        };
        model.reference_ess = model.reweighted(reference).iter().map(|r| r.ess).collect();
        model
    }

    /// Whether the model is a snapshot ([`PathModel::snapshot`]) rather than a record.
    pub fn is_snapshot(&self) -> bool {
        matches!(self.paths, Paths::Snapshot(_))
    }

    /// Record again, at a new reference material, with new settings (the same scene).
    pub fn rerecord(
        &mut self,
        reference: &Material,
        settings: RecordSettings,
        progress: &Progress,
    ) -> Result<(), PathModelError> {
        *self = Self::record(&self.scene, reference, settings, progress)?;
        Ok(())
    }

    /// The settings of the record, with the samples per pixel it holds (fewer than asked where its
    /// time limit stopped it: [`RecordStatistics::time_limited`]).
    pub fn settings(&self) -> &RecordSettings {
        &self.settings
    }

    /// What the record cost, and its size.
    pub fn statistics(&self) -> &RecordStatistics {
        &self.statistics
    }

    /// The computed pixels (row-major image indices).
    pub fn computed_pixels(&self) -> &[usize] {
        &self.pixels
    }

    /// For every image pixel, the index of the computed pixel whose value it takes (`None` for the
    /// background). Pixels that share one are perfectly correlated in the model's noise.
    pub fn sources(&self) -> &[Option<usize>] {
        &self.source
    }

    fn shift(&self, material: &Material) -> Shift {
        let r = &self.reference;
        Shift {
            ln_ratio: (material.sigma_s / r.sigma_s).ln(),
            delta_sigma_t: (material.sigma_a + material.sigma_s) - (r.sigma_a + r.sigma_s),
        }
    }

    /// Every computed pixel reweighted to `material`.
    pub fn reweighted(&self, material: &Material) -> Vec<Reweighted> {
        let shift = self.shift(material);
        let (spp, batches) = (self.settings.spp, self.settings.batches as usize);
        match &self.paths {
            Paths::Recorded(records) => records
                .par_iter()
                .with_min_len(8)
                .map(|r| reweight(r, &shift, material.sigma_s, spp, batches))
                .collect(),
            Paths::Snapshot(pixels) => pixels
                .par_iter()
                .with_min_len(8)
                .map(|m| moments::evaluate(m, &shift, material.sigma_s, spp))
                .collect(),
        }
    }

    /// The image pixels' values from the computed pixels' (mirror copies filled, background 0).
    fn expand<T: Copy>(&self, computed: &[T], zero: T) -> Vec<T> {
        self.source
            .iter()
            .map(|s| s.map_or(zero, |k| computed[k]))
            .collect()
    }

    /// The value, the Jacobian and the variance of the model's own estimate of every image pixel at
    /// `material`.
    pub fn predict(&self, material: &Material) -> (Vec<f64>, Vec<[f64; 2]>, Vec<f64>) {
        let r = self.reweighted(material);
        self.remember(material, &r);
        let values: Vec<f64> = r.iter().map(|p| p.value).collect();
        let jacobian: Vec<[f64; 2]> = r.iter().map(|p| p.jacobian).collect();
        let variance: Vec<f64> = r.iter().map(|p| p.variance).collect();
        (
            self.expand(&values, 0.0),
            self.expand(&jacobian, [0.0; 2]),
            self.expand(&variance, 0.0),
        )
    }

    /// The effective sample size of the pixels at `material` relative to the reference's: the
    /// [`TRUST_QUANTILE`] quantile over the computed pixels that have contributions.
    pub fn relative_ess(&self, material: &Material) -> f64 {
        if let Some((at, q)) = *self.memo.lock().expect("the memo is never poisoned")
            && at == [material.sigma_a, material.sigma_s]
        {
            return q;
        }
        let r = self.reweighted(material);
        self.remember(material, &r)
    }

    /// Remember the trust quantile of one evaluation (the fits ask for it at every trial point, right
    /// after evaluating there).
    fn remember(&self, material: &Material, r: &[Reweighted]) -> f64 {
        let mut ratios: Vec<f64> = r
            .iter()
            .zip(&self.reference_ess)
            .filter(|(_, e0)| **e0 > 0.0)
            .map(|(p, &e0)| p.ess / e0)
            .collect();
        let q = if ratios.is_empty() {
            0.0
        } else {
            ratios.sort_by(f64::total_cmp);
            ratios[((ratios.len() - 1) as f64 * TRUST_QUANTILE).floor() as usize]
        };
        *self.memo.lock().expect("the memo is never poisoned") =
            Some(([material.sigma_a, material.sigma_s], q));
        q
    }
}

/// The pixels to trace: the sphere pixels, one of each mirror pair; and for every image pixel the
/// computed pixel it copies.
fn computed_pixels(scene: &Scene) -> (Vec<usize>, Vec<Option<usize>>) {
    let (width, height) = (scene.camera.width, scene.camera.height);
    let mask = scene.object_mask();
    let mirror = scene.mirror();
    let mut pixels = Vec::new();
    let mut slot = vec![None; width * height];
    for index in (0..width * height).filter(|&k| mask[k]) {
        let (row, column) = (index / width, index % width);
        if mirror.is_none_or(|m: Mirror| m.is_primary(row, column, width, height)) {
            slot[index] = Some(pixels.len());
            pixels.push(index);
        }
    }
    let source = (0..width * height)
        .map(|index| {
            let (row, column) = (index / width, index % width);
            match mirror {
                _ if !mask[index] => None,
                Some(m) if !m.is_primary(row, column, width, height) => {
                    let (r, c) = m.partner(row, column, width, height);
                    slot[r * width + c]
                }
                _ => slot[index],
            }
        })
        .collect();
    (pixels, source)
}

impl ImageModel for PathModel {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn name(&self) -> &'static str {
        "path"
    }

    fn evaluate<T: Single>(&self, material: &Material<T>) -> Vec<T> {
        let r = &self.reference;
        let ln_ratio = (material.sigma_s / r.sigma_s).ln();
        let delta = material.sigma_a + material.sigma_s - (r.sigma_a + r.sigma_s);
        let spp = self.settings.spp;
        let computed: Vec<T> = match &self.paths {
            Paths::Recorded(records) => records
                .par_iter()
                .with_min_len(8)
                .map(|rec| reweight_scalar(rec, ln_ratio, delta, spp))
                .collect(),
            Paths::Snapshot(pixels) => pixels
                .par_iter()
                .with_min_len(8)
                .map(|m| moments::evaluate_scalar(m, ln_ratio, delta, spp))
                .collect(),
        };
        self.expand(&computed, T::from(0.0))
    }

    fn value_and_jacobian(&self, material: &Material) -> (Vec<f64>, Vec<[f64; 2]>) {
        let (values, jacobian, _) = self.predict(material);
        (values, jacobian)
    }

    fn evaluation(&self, material: &Material) -> Evaluation {
        let r = self.reweighted(material);
        self.remember(material, &r);
        let values: Vec<f64> = r.iter().map(|p| p.value).collect();
        let jacobian: Vec<[f64; 2]> = r.iter().map(|p| p.jacobian).collect();
        let noise: Vec<PixelNoise> = r
            .iter()
            .map(|p| PixelNoise {
                variance: p.variance,
                covariance: p.covariance,
                jacobian_covariance: p.jacobian_covariance,
            })
            .collect();
        Evaluation {
            values: self.expand(&values, 0.0),
            jacobian: self.expand(&jacobian, [0.0; 2]),
            noise: Some(self.expand(&noise, PixelNoise::default())),
        }
    }

    fn values_and_variance(&self, material: &Material) -> (Vec<f64>, Option<Vec<f64>>) {
        let (values, _, variance) = self.predict(material);
        (values, Some(variance))
    }

    fn reference(&self) -> &Material {
        &self.reference
    }

    /// 1e-7 in `ln sigma`: 1e-4 of the standard error of a fit of a 64 x 64 image with 1024 samples per
    /// pixel, and far below any record's noise.
    fn step_tolerance(&self) -> f64 {
        1e-7
    }

    fn trust_box(&self) -> [f64; 2] {
        [TRUST_BOX; 2]
    }

    /// The covariance from the record's noise: the coefficients of the mirror copies of a computed
    /// pixel summed (their estimates are one), each computed pixel's variance times their outer product.
    fn noise_covariance(
        &self,
        evaluation: &Evaluation,
        pixels: &[usize],
        coefficients: &DMatrix<f64>,
    ) -> Option<DMatrix<f64>> {
        let noise = evaluation.noise.as_ref()?;
        let n = coefficients.ncols();
        let mut g = vec![vec![0.0f64; n]; self.pixels.len()];
        for (row, &pixel) in pixels.iter().enumerate() {
            if let Some(k) = self.source[pixel] {
                for a in 0..n {
                    g[k][a] += coefficients[(row, a)];
                }
            }
        }
        let mut meat = DMatrix::zeros(n, n);
        for (gk, &pixel) in g.iter().zip(&self.pixels) {
            let variance = noise[pixel].variance;
            for a in 0..n {
                for b in 0..n {
                    meat[(a, b)] += variance * gk[a] * gk[b];
                }
            }
        }
        Some(meat)
    }

    fn trusts(&self, material: &Material) -> bool {
        let r = &self.reference;
        let least = match self.paths {
            Paths::Recorded(_) => TRUST_ESS,
            Paths::Snapshot(_) => (-moments::SNAPSHOT_SPREAD).exp(),
        };
        (material.sigma_a.ln() - r.sigma_a.ln()).abs() <= TRUST_BOX
            && (material.sigma_s.ln() - r.sigma_s.ln()).abs() <= TRUST_BOX
            && self.relative_ess(material) >= least
    }
}
