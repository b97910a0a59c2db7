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
use crate::render::{Renderer, Rounds, Score};
use crate::rng::{Rng, stream2};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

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
    /// Stop making samples by this much time after the record starts: every batch then holds the same,
    /// smaller number of samples (at least one), exactly those of a record without a limit at the
    /// samples made ([`record_pixels`]).
    pub time_limit: Option<Duration>,
}

impl Default for RecordSettings {
    fn default() -> Self {
        Self {
            spp: 1024,
            batches: 16,
            seed: 1,
            max_bytes: 2 << 30,
            time_limit: None,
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

/// The contributions of one sample, as the tracer scores them: `(n, l, c)`, the length already in the
/// record's `f32`.
#[derive(Default)]
struct Contributions(Vec<Raw>);

/// One contribution before the pixel's record is made: its `n`, its length `l` (mm, as stored) and its
/// `c0` (whose share of the pixel's largest is stored once that is known). 16 bytes.
#[derive(Debug, Clone, Copy)]
struct Raw {
    n: u32,
    l: f32,
    c: f64,
}

/// The moments of one batch's contributions that a model of second order in the coefficients needs:
/// the sums of `c`, `n c`, `l c`, `n^2 c`, `n l c` and `l^2 c` (`c` at the reference, `l` in mm).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments(pub [f64; 6]);

impl Moments {
    /// Fold in one contribution (its length as the record stores it, in `f32`).
    #[inline]
    fn add(&mut self, r: &Raw) {
        let (n, l, c) = (f64::from(r.n), f64::from(r.l), r.c);
        let m = &mut self.0;
        m[0] += c;
        m[1] += n * c;
        m[2] += l * c;
        m[3] += n * n * c;
        m[4] += n * l * c;
        m[5] += l * l * c;
    }
}

impl Score for Contributions {
    #[inline]
    fn add(&mut self, c: f64, n: u32, l: f64) {
        // A contribution that is exactly 0 (an irradiance below the smallest f64) is 0 at every
        // material: nothing to reweight.
        if c != 0.0 {
            self.0.push(Raw { n, l: l as f32, c });
        }
    }
}

/// What recording the pixels cost.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecordStatistics {
    /// Samples per pixel made (fewer than asked where the time limit stopped the record).
    pub spp: u64,
    /// Whether the time limit stopped the record before `spp` reached the samples asked for.
    pub time_limited: bool,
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

/// One computed pixel while it is recorded: a stream per batch, continued from round to round, and the
/// contributions so far, per batch in the paths' order; once every round is made, its record.
struct Cell {
    pixel: usize,
    streams: Vec<Rng>,
    raw: Vec<Vec<Raw>>,
    /// A snapshot's cell keeps, per batch, the moments of its contributions instead ([`Moments`]).
    moments: Option<Vec<Moments>>,
    vertices: u64,
    record: Option<PixelRecord>,
}

impl Cell {
    /// The memory the cell's contributions take (bytes): 16 per contribution before its record is made.
    fn bytes(&self) -> usize {
        if let Some(m) = &self.moments {
            return m.len() * std::mem::size_of::<Moments>();
        }
        match &self.record {
            Some(r) => r.bytes(),
            None => self.raw.iter().map(Vec::len).sum::<usize>() * std::mem::size_of::<Raw>(),
        }
    }
}

/// The running totals of a record over its cells, shared by the threads.
#[derive(Default)]
struct Totals {
    /// The memory the cells take (bytes).
    bytes: AtomicUsize,
    /// The camera paths traced.
    paths: AtomicU64,
    /// The contributions kept.
    contributions: AtomicU64,
    /// Whether the memory limit was passed.
    over: AtomicBool,
}

impl Totals {
    /// Account for a cell whose memory went from `before` to `after` bytes after `paths` paths with
    /// `contributions` new contributions.
    fn update(&self, before: usize, after: usize, paths: u64, contributions: u64, limit: usize) {
        self.paths.fetch_add(paths, Ordering::Relaxed);
        self.contributions
            .fetch_add(contributions, Ordering::Relaxed);
        let total = if after >= before {
            self.bytes.fetch_add(after - before, Ordering::Relaxed) + (after - before)
        } else {
            self.bytes.fetch_sub(before - after, Ordering::Relaxed) - (before - after)
        };
        if total > limit {
            self.over.store(true, Ordering::Relaxed);
        }
    }
}

/// Record the contributions of the camera paths of `pixels` (row-major image indices) with
/// `renderer`, `settings.spp` samples each in `settings.batches` batches, reporting to `progress`.
///
/// The samples are made in the renderer's rounds ([`Renderer::render`]): a round adds the same number
/// of samples to every batch of every pixel, each (pixel, batch) continuing its own stream. Without a
/// time limit there is one round; with one, the rounds are sized from the measured speed so that the
/// last ends at the limit, and the record stops at a round boundary with every batch holding the same
/// number of samples. A batch keeps its contributions in its stream's order whatever the rounds, so a
/// record the limit stopped is bit-identical to one without a limit at the `spp` it reports. Until its
/// last round a pixel holds its contributions at 16 bytes each (twice the record's 8), and that is what
/// `max_bytes` bounds meanwhile.
pub fn record_pixels(
    renderer: &Renderer,
    pixels: &[usize],
    settings: &RecordSettings,
    progress: &Progress,
) -> Result<(Vec<PixelRecord>, RecordStatistics), RecordError> {
    let (cells, statistics) = run_rounds(renderer, pixels, settings, progress, false)?;
    let records: Vec<PixelRecord> = cells
        .into_iter()
        .map(|c| {
            c.record
                .expect("every cell has its record after the last round")
        })
        .collect();
    let statistics = RecordStatistics {
        contributions: records.iter().map(|r| r.len() as u64).sum(),
        bytes: records.iter().map(PixelRecord::bytes).sum(),
        ..statistics
    };
    Ok((records, statistics))
}

/// The moments of the contributions of the camera paths of `pixels`, per batch, made as
/// [`record_pixels`] makes a record (the same streams, rounds and time limit) but keeping nothing of
/// the paths: a snapshot of the image and its derivatives at the reference, for a model of second
/// order around it (`super::moments`). Its statistics count the contributions folded in; its bytes
/// are the moments'.
pub fn moment_pixels(
    renderer: &Renderer,
    pixels: &[usize],
    settings: &RecordSettings,
    progress: &Progress,
) -> Result<(Vec<Vec<Moments>>, RecordStatistics), RecordError> {
    let (cells, statistics) = run_rounds(renderer, pixels, settings, progress, true)?;
    let moments: Vec<Vec<Moments>> = cells
        .into_iter()
        .map(|c| c.moments.expect("a snapshot's cells hold moments"))
        .collect();
    let bytes = moments.len() * settings.batches as usize * std::mem::size_of::<Moments>();
    Ok((
        moments,
        RecordStatistics {
            bytes,
            ..statistics
        },
    ))
}

/// Make the samples of `pixels` in rounds (module documentation of [`record_pixels`]), each cell
/// keeping its contributions (or their `moments`): the cells, every record made, and the statistics
/// but the contributions' count and size.
fn run_rounds(
    renderer: &Renderer,
    pixels: &[usize],
    settings: &RecordSettings,
    progress: &Progress,
    moments: bool,
) -> Result<(Vec<Cell>, RecordStatistics), RecordError> {
    validate(settings)?;
    let start = Instant::now();
    let per_batch = settings.spp / settings.batches;
    let batches = settings.batches as usize;
    let mut cells: Vec<Cell> = pixels
        .iter()
        .map(|&p| Cell {
            pixel: p,
            streams: (0..settings.batches)
                .map(|b| stream2(settings.seed, p as u64, b))
                .collect(),
            raw: vec![Vec::new(); if moments { 0 } else { batches }],
            moments: moments.then(|| vec![Moments::default(); batches]),
            vertices: 0,
            record: None,
        })
        .collect();
    let totals = Totals::default();
    let what = if moments { "snapshot" } else { "record" };
    progress.restart(pixels.len() as u64 * settings.spp, what);
    // 1. Rounds until every batch is full, the time limit is reached or the memory limit passed.
    let mut done = 0u64;
    let mut rounds = Rounds::new(settings.time_limit, per_batch);
    while let Some(m) = rounds.next(done, start.elapsed()) {
        let last = done + m == per_batch;
        cells.par_iter_mut().with_min_len(2).for_each(|cell| {
            if totals.over.load(Ordering::Relaxed) {
                return;
            }
            let before = cell.bytes();
            let (paths, added) = advance(renderer, cell, m);
            if last && !moments {
                cell.record = Some(make_record(cell, settings.batches));
            }
            let after = cell.bytes();
            totals.update(before, after, paths, added, settings.max_bytes);
            progress.inc(paths);
        });
        done += m;
        if totals.over.load(Ordering::Relaxed) {
            progress.finish();
            return Err(memory_error(settings, pixels.len(), &totals));
        }
    }
    // 2. The records of a record the time limit stopped.
    if done < per_batch && !moments {
        cells.par_iter_mut().with_min_len(2).for_each(|cell| {
            cell.record = Some(make_record(cell, settings.batches));
        });
    }
    progress.finish();
    let statistics = RecordStatistics {
        spp: done * settings.batches,
        time_limited: done < per_batch,
        paths: pixels.len() as u64 * done * settings.batches,
        vertices: cells.iter().map(|c| c.vertices).sum(),
        contributions: totals.contributions.load(Ordering::Relaxed),
        bytes: 0,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((cells, statistics))
}

/// The memory error of a record that passed its limit, with the memory of the whole record
/// extrapolated from the paths traced so far.
fn memory_error(settings: &RecordSettings, pixels: usize, totals: &Totals) -> RecordError {
    // At least one path: the limit is passed only after some were traced.
    let paths = totals.paths.load(Ordering::Relaxed).max(1) as f64;
    let bytes = totals.bytes.load(Ordering::Relaxed) as f64;
    RecordError::Memory {
        spp: settings.spp,
        needed: bytes / paths * pixels as f64 * settings.spp as f64 / 1e9,
        limit: settings.max_bytes as f64 / 1e9,
        per_sample: totals.contributions.load(Ordering::Relaxed) as f64 / paths,
        pixels,
    }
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

/// Add `m` samples to every batch of `cell`, each continuing its stream. Returns the paths traced and
/// the contributions they added.
fn advance(renderer: &Renderer, cell: &mut Cell, m: u64) -> (u64, u64) {
    let width = renderer.scene().camera.width;
    let (row, column) = (cell.pixel / width, cell.pixel % width);
    let mut sample = Contributions::default();
    let mut added = 0u64;
    for (b, rng) in cell.streams.iter_mut().enumerate() {
        for _ in 0..m {
            sample.0.clear();
            let (v, _) = renderer.trace_pixel(row, column, false, rng, &mut sample);
            cell.vertices += u64::from(v);
            match &mut cell.moments {
                Some(moments) => sample.0.iter().for_each(|r| moments[b].add(r)),
                None => cell.raw[b].extend_from_slice(&sample.0),
            }
            added += sample.0.len() as u64;
        }
    }
    (m * cell.streams.len() as u64, added)
}

/// The record of one pixel from its contributions: within every batch grouped by `n`, each group in
/// the paths' order (the sort is stable), the weights relative to the pixel's largest contribution.
/// Frees the contributions.
fn make_record(cell: &mut Cell, batches: u64) -> PixelRecord {
    let mut raw = std::mem::take(&mut cell.raw);
    let count: usize = raw.iter().map(Vec::len).sum();
    let scale = raw.iter().flatten().fold(0.0f64, |m, r| m.max(r.c.abs()));
    let scale = if scale > 0.0 { scale } else { 1.0 };
    let mut record = PixelRecord {
        groups: Vec::new(),
        lengths: Vec::with_capacity(count),
        weights: Vec::with_capacity(count),
        scale,
    };
    for (batch, contributions) in raw.iter_mut().enumerate() {
        contributions.sort_by_key(|r| r.n);
        let batch = batch as u32;
        for r in contributions.drain(..) {
            match record.groups.last_mut() {
                Some(g) if g.batch == batch && g.n == r.n => {
                    g.min_l = g.min_l.min(r.l);
                    g.max_l = g.max_l.max(r.l);
                }
                _ => record.groups.push(Group {
                    batch,
                    n: r.n,
                    start: record.lengths.len() as u32,
                    min_l: r.l,
                    max_l: r.l,
                }),
            }
            record.lengths.push(r.l);
            record.weights.push((r.c / scale) as f32);
        }
        contributions.shrink_to_fit();
    }
    record.groups.push(Group {
        batch: batches as u32,
        n: 0,
        start: count as u32,
        min_l: 0.0,
        max_l: 0.0,
    });
    record
}
