//! The renderer's camera paths at a reference material, recorded for reweighting.
//!
//! Every contribution a camera path scores is `c = C sigma_s^n exp(-sigma_t l)` (n scattering events,
//! length `l` in the medium, `C` independent of the coefficients), and every sampling decision of the
//! path was made with the reference coefficients `(sigma_a0, sigma_s0)`. So the same contribution at
//! any other `(sigma_a, sigma_s)` is
//!
//! ```text
//! c(sigma) = c0 (sigma_s / sigma_s0)^n exp(-(sigma_t - sigma_t0) l),
//! ```
//!
//! an unbiased estimate of the image there (importance sampling with the reference's path density).
//! A record keeps, per computed pixel, exactly what this needs: for every contribution its `l` and its
//! `c0`, grouped by batch and by `n` (which is shared within a group).
//!
//! | part | stored as | bytes |
//! |---|---|---|
//! | `l` (mm) | `f32` | 4 per contribution |
//! | `c0` | `f32`, relative to the pixel's largest contribution (an `f64` per pixel) | 4 per contribution |
//! | a group: batch, `n`, first contribution, shortest and longest `l` | | 24 per group |
//!
//! The `f32` storage rounds each contribution by at most 6e-8 relative and its length likewise; at the
//! reference the record reproduces the render's image to 1e-7 relative, and the reweighting factor's
//! exponent `(sigma_t - sigma_t0) l` is exact to 6e-8 of itself. The paths are those of
//! [`Renderer::render`] with the same seed: pixel `p`'s batch `b` draws from `stream2(seed, p, b)`.

use crate::progress::Progress;
use crate::render::{Renderer, Score};
use crate::rng::stream2;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

/// The contributions of one batch with one number of scattering events `n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Group {
    /// The batch.
    pub batch: u32,
    /// The number of scattering events `n` of every contribution of the group.
    pub n: u32,
    /// The first contribution of the group (the next group's `start` ends it).
    pub start: u32,
    /// The shortest path length of the group (mm).
    pub min_l: f32,
    /// The longest path length of the group (mm).
    pub max_l: f32,
}

/// The recorded contributions of one computed pixel.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PixelRecord {
    /// The groups, in batch order and within a batch by increasing `n`; a last group with no
    /// contributions ends the list (its `start` is the number of contributions).
    pub groups: Vec<Group>,
    /// The path length `l` of every contribution (mm).
    pub lengths: Vec<f32>,
    /// The contribution `c0 / scale` at the reference material.
    pub weights: Vec<f32>,
    /// The scale of the weights: the pixel's largest contribution at the reference (1 without any).
    pub scale: f64,
}

impl PixelRecord {
    /// The number of contributions.
    pub fn len(&self) -> usize {
        self.lengths.len()
    }

    /// Whether the pixel has no contribution.
    pub fn is_empty(&self) -> bool {
        self.lengths.is_empty()
    }

    /// The memory the record takes (bytes, without the vectors' headers).
    pub fn bytes(&self) -> usize {
        self.lengths.len() * 2 * std::mem::size_of::<f32>()
            + self.groups.len() * std::mem::size_of::<Group>()
    }

    /// The groups with their contributions' range.
    pub fn ranges(&self) -> impl Iterator<Item = (&Group, std::ops::Range<usize>)> + '_ {
        self.groups
            .windows(2)
            .map(|w| (&w[0], w[0].start as usize..w[1].start as usize))
    }
}

/// How a record is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordSettings {
    /// Samples per pixel (a multiple of `batches`).
    pub spp: u64,
    /// Independent batches (at least 2): the model's own standard errors come from their spread.
    pub batches: u64,
    /// The seed of the random streams (`stream2(seed, pixel, batch)`, as the renderer's).
    pub seed: u64,
    /// The most memory the contributions may take (bytes).
    pub max_bytes: usize,
}

impl Default for RecordSettings {
    fn default() -> Self {
        Self {
            spp: 1024,
            batches: 16,
            seed: 1,
            max_bytes: 2 << 30,
        }
    }
}

/// A record that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    /// The contributions do not fit the memory limit.
    #[error(
        "the path record at {spp} samples per pixel needs about {needed:.2} GB ({per_sample:.1} contributions per sample over {pixels} pixels), above the limit of {limit:.2} GB: lower the samples per pixel, or raise the limit"
    )]
    Memory {
        /// Samples per pixel asked for.
        spp: u64,
        /// The memory the whole record would need (GB), extrapolated from the pixels recorded.
        needed: f64,
        /// The limit (GB).
        limit: f64,
        /// Contributions per sample, measured.
        per_sample: f64,
        /// Computed pixels.
        pixels: usize,
    },
    /// A setting is out of range.
    #[error("{0}")]
    Setting(String),
}

/// The contributions of one sample, as the tracer scores them.
#[derive(Default)]
struct Contributions(Vec<(u32, f64, f64)>);

impl Score for Contributions {
    #[inline]
    fn add(&mut self, c: f64, n: u32, l: f64) {
        // A contribution that is exactly 0 (an irradiance below the smallest f64) is 0 at every
        // material: nothing to reweight.
        if c != 0.0 {
            self.0.push((n, l, c));
        }
    }
}

/// What recording the pixels cost.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecordStatistics {
    /// Camera paths traced.
    pub paths: u64,
    /// Scattering vertices of all paths.
    pub vertices: u64,
    /// Contributions kept.
    pub contributions: u64,
    /// Bytes of the contributions and groups.
    pub bytes: usize,
    /// Wall time (s).
    pub seconds: f64,
}

/// Record the contributions of the camera paths of `pixels` (row-major image indices) with
/// `renderer`, `settings.spp` samples each in `settings.batches` batches, reporting to `progress`.
pub fn record_pixels(
    renderer: &Renderer,
    pixels: &[usize],
    settings: &RecordSettings,
    progress: &Progress,
) -> Result<(Vec<PixelRecord>, RecordStatistics), RecordError> {
    validate(settings)?;
    let start = Instant::now();
    let width = renderer.scene().camera.width;
    let per_batch = settings.spp / settings.batches;
    let bytes = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let vertices = AtomicUsize::new(0);
    let over = AtomicBool::new(false);
    progress.restart(pixels.len() as u64, "record");
    let records: Vec<PixelRecord> = pixels
        .par_iter()
        .with_min_len(2)
        .map(|&p| {
            if over.load(Ordering::Relaxed) {
                return PixelRecord::default();
            }
            let (record, v) = record_pixel(renderer, p, width, per_batch, settings);
            vertices.fetch_add(v as usize, Ordering::Relaxed);
            let total = bytes.fetch_add(record.bytes(), Ordering::Relaxed) + record.bytes();
            done.fetch_add(1, Ordering::Relaxed);
            if total > settings.max_bytes {
                over.store(true, Ordering::Relaxed);
            }
            progress.inc(1);
            record
        })
        .collect();
    progress.finish();
    let bytes = bytes.into_inner();
    let contributions: usize = records.iter().map(PixelRecord::len).sum();
    if over.into_inner() {
        let done = done.into_inner().max(1);
        let paths = done as f64 * settings.spp as f64;
        return Err(RecordError::Memory {
            spp: settings.spp,
            needed: bytes as f64 / done as f64 * pixels.len() as f64 / 1e9,
            limit: settings.max_bytes as f64 / 1e9,
            per_sample: contributions as f64 / paths,
            pixels: pixels.len(),
        });
    }
    let statistics = RecordStatistics {
        paths: pixels.len() as u64 * settings.spp,
        vertices: vertices.into_inner() as u64,
        contributions: contributions as u64,
        bytes,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((records, statistics))
}

fn validate(settings: &RecordSettings) -> Result<(), RecordError> {
    if settings.batches < 2 {
        return Err(RecordError::Setting(format!(
            "batches = {}: at least 2 batches are needed for the model's standard errors",
            settings.batches
        )));
    }
    if settings.spp == 0 || !settings.spp.is_multiple_of(settings.batches) {
        return Err(RecordError::Setting(format!(
            "spp = {}: must be a positive multiple of the number of batches ({})",
            settings.spp, settings.batches
        )));
    }
    if settings.batches > u64::from(u32::MAX) {
        return Err(RecordError::Setting(format!(
            "batches = {}: too many",
            settings.batches
        )));
    }
    Ok(())
}

/// Record one pixel: every batch on its own stream, its contributions grouped by `n`. Returns the record
/// and the number of scattering vertices traced.
fn record_pixel(
    renderer: &Renderer,
    p: usize,
    width: usize,
    per_batch: u64,
    settings: &RecordSettings,
) -> (PixelRecord, u64) {
    let mut raw: Vec<(u32, u32, f64, f64)> = Vec::new();
    let mut vertices = 0u64;
    let mut sample = Contributions::default();
    // 1. The samples of every batch, in order, on the renderer's streams.
    for batch in 0..settings.batches {
        let mut rng = stream2(settings.seed, p as u64, batch);
        for _ in 0..per_batch {
            sample.0.clear();
            let (v, _) = renderer.trace_pixel(p / width, p % width, false, &mut rng, &mut sample);
            vertices += u64::from(v);
            raw.extend(sample.0.iter().map(|&(n, l, c)| (batch as u32, n, l, c)));
        }
    }
    // 2. Grouped by (batch, n); the sort is stable, so the order within a group is the paths' order.
    raw.sort_by_key(|&(batch, n, _, _)| (batch, n));
    let scale = raw.iter().fold(0.0f64, |m, r| m.max(r.3.abs()));
    let scale = if scale > 0.0 { scale } else { 1.0 };
    let mut record = PixelRecord {
        groups: Vec::new(),
        lengths: Vec::with_capacity(raw.len()),
        weights: Vec::with_capacity(raw.len()),
        scale,
    };
    for (i, &(batch, n, l, c)) in raw.iter().enumerate() {
        let l32 = l as f32;
        match record.groups.last_mut() {
            Some(g) if g.batch == batch && g.n == n => {
                g.min_l = g.min_l.min(l32);
                g.max_l = g.max_l.max(l32);
            }
            _ => record.groups.push(Group {
                batch,
                n,
                start: i as u32,
                min_l: l32,
                max_l: l32,
            }),
        }
        record.lengths.push(l32);
        record.weights.push((c / scale) as f32);
    }
    record.groups.push(Group {
        batch: settings.batches as u32,
        n: 0,
        start: raw.len() as u32,
        min_l: 0.0,
        max_l: 0.0,
    });
    (record, vertices)
}
