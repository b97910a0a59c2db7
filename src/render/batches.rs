//! A render split by its batches: some of them rendered alone ([`Renderer::render_batches`], on another
//! machine or process), and the parts merged into the render of all of them ([`Renderer::merge`]),
//! identical bit for bit to [`Renderer::render`] with the same settings. Every (pixel, batch) has its
//! own stream, seeded by (seed, pixel, batch) alone, and the merge is the renderer's own fold, in pixel
//! and batch order: where a batch was rendered does not show.

use super::{Cell, PixelBatch, RenderError, RenderSettings, Rendered, Renderer};
use crate::progress::Progress;
use crate::rng::stream2;
use crate::setting::{Front, Key, Message, SettingError};
use rayon::prelude::*;
use std::ops::Range;
use std::time::{Duration, Instant};

/// The batches `first..end` of a render: per traced pixel and batch, the sums of its samples.
#[derive(Debug, Clone)]
pub struct RenderPart {
    /// What the part belongs to: a hash of the scene, the tracer and the settings.
    fingerprint: u64,
    first: u64,
    end: u64,
    /// The traced pixels.
    pixels: u64,
    /// The time it took (s).
    seconds: f64,
    /// Pixel-major: pixel `i`'s batches at `i * (end - first)..`.
    sums: Vec<PixelBatch>,
}

/// A part of a render that cannot be made, read or merged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartError {
    /// The render's settings.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The parts do not make one render: another render's, missing or repeated batches, or bytes that
    /// are not a part.
    #[error("{0}")]
    Parts(String),
}

impl Message for PartError {
    fn message(&self, front: Front) -> String {
        match self {
            PartError::Render(e) => e.message(front),
            PartError::Parts(m) => m.clone(),
        }
    }
}

/// The first bytes of a part's serialised form, with its version.
const MAGIC: &[u8; 8] = b"SSSFRP01";
/// The numbers of a part's header after the magic: fingerprint, first, end, pixels, seconds.
const HEADER: usize = 8 + 5 * 8;
/// The numbers of one (pixel, batch): sum, max, unscattered, vertices and the two derivatives.
const SUMS: usize = 6 * 8;

/// FNV-1a, 64 bits, of `text`: the fingerprint of a render's description.
fn fnv(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl RenderPart {
    /// The batches this part holds.
    pub fn batches(&self) -> Range<u64> {
        self.first..self.end
    }

    /// The time its render took.
    pub fn elapsed(&self) -> Duration {
        Duration::from_secs_f64(self.seconds)
    }

    /// The part as bytes (little-endian numbers after a versioned header), to send to another process.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER + SUMS * self.sums.len());
        out.extend_from_slice(MAGIC);
        for x in [self.fingerprint, self.first, self.end, self.pixels] {
            out.extend_from_slice(&x.to_le_bytes());
        }
        out.extend_from_slice(&self.seconds.to_le_bytes());
        for s in &self.sums {
            for x in [s.sum, s.max, s.unscattered] {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out.extend_from_slice(&s.vertices.to_le_bytes());
            for x in s.d_sigma {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out
    }

    /// The part of [`RenderPart::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PartError> {
        let bad = |why: &str| PartError::Parts(format!("not a part of a render: {why}"));
        if bytes.len() < HEADER || &bytes[..8] != MAGIC {
            return Err(bad("no header"));
        }
        let word = |k: usize| -> [u8; 8] { bytes[k..k + 8].try_into().expect("8 bytes") };
        let u = |k: usize| u64::from_le_bytes(word(k));
        let f = |k: usize| f64::from_le_bytes(word(k));
        let (fingerprint, first, end, pixels, seconds) = (u(8), u(16), u(24), u(32), f(40));
        let count = pixels
            .checked_mul(end.saturating_sub(first))
            .ok_or_else(|| bad("size"))?;
        if first >= end || (bytes.len() - HEADER) as u64 != count.saturating_mul(SUMS as u64) {
            return Err(bad("its length is not that of its batches and pixels"));
        }
        let sums = (0..count as usize)
            .map(|i| {
                let k = HEADER + i * SUMS;
                PixelBatch {
                    sum: f(k),
                    max: f(k + 8),
                    unscattered: f(k + 16),
                    vertices: u(k + 24),
                    d_sigma: [f(k + 32), f(k + 40)],
                    reweighted: 0.0,
                }
            })
            .collect();
        Ok(Self {
            fingerprint,
            first,
            end,
            pixels,
            seconds,
            sums,
        })
    }
}

/// A split render has no time limit: each part would stop at its own count.
fn check_split(settings: &RenderSettings) -> Result<(), PartError> {
    settings.validate()?;
    if settings.time_limit.is_some() {
        return Err(PartError::Render(RenderError::Setting(SettingError::new(
            Key("time_limit"),
            settings.time_limit.map_or(0.0, |t| t.as_secs_f64()),
            "a render split by batches has no time limit (each part would stop at its own count)",
        ))));
    }
    if let Some(sigma_a) = settings.reweight_sigma_a {
        return Err(PartError::Render(RenderError::Setting(SettingError::new(
            Key("reweight_sigma_a"),
            sigma_a,
            "a render split by batches does not carry the reweighted image (its parts hold no such sums)",
        ))));
    }
    Ok(())
}

impl Renderer {
    /// The fingerprint of a render of this scene and tracer with `settings` (but the time limit).
    fn fingerprint(&self, settings: &RenderSettings) -> u64 {
        let s = RenderSettings {
            time_limit: None,
            ..*settings
        };
        fnv(&format!("{:?} {:?} {s:?}", self.scene, self.tracer))
    }

    /// Render the batches `batches` (of `0..settings.batches`) alone: what [`Renderer::render`] makes
    /// of them, for [`Renderer::merge`]. No time limit.
    pub fn render_batches(
        &self,
        settings: &RenderSettings,
        batches: Range<u64>,
        quiet: bool,
    ) -> Result<RenderPart, PartError> {
        check_split(settings)?;
        if batches.start >= batches.end || batches.end > settings.batches {
            return Err(PartError::Render(RenderError::Setting(SettingError::new(
                Key("batch_range"),
                format!("{}..{}", batches.start, batches.end),
                format!(
                    "must be a non-empty range within the {} batches",
                    settings.batches
                ),
            ))));
        }
        let start = Instant::now();
        let work = self.work(settings);
        let per_batch = settings.spp / settings.batches;
        let count = batches.end - batches.start;
        let progress = Progress::new(work.len() as u64 * count * per_batch, "render", quiet);
        let mut renderer = self.clone();
        renderer.tracer.max_order = settings.max_order.unwrap_or(u32::MAX);
        // As `render`: one stream per (pixel, batch), pixel-major, and one round of every sample.
        let mut cells: Vec<Cell> = work
            .iter()
            .flat_map(|&p| {
                batches.clone().map(move |batch| Cell {
                    pixel: p,
                    rng: stream2(settings.seed, p as u64, batch),
                    acc: PixelBatch::default(),
                })
            })
            .collect();
        cells
            .par_iter_mut()
            .with_min_len(4)
            .for_each(|cell| renderer.advance(cell, per_batch, settings, &progress));
        progress.finish();
        Ok(RenderPart {
            fingerprint: self.fingerprint(settings),
            first: batches.start,
            end: batches.end,
            pixels: work.len() as u64,
            seconds: start.elapsed().as_secs_f64(),
            sums: cells.into_iter().map(|c| c.acc).collect(),
        })
    }

    /// The render of every batch from `parts` (in any order) that together hold each batch once:
    /// [`Renderer::render`] with `settings`, bit for bit, but its `elapsed`, the sum of the parts'.
    pub fn merge(
        &self,
        settings: &RenderSettings,
        parts: &[RenderPart],
    ) -> Result<Rendered, PartError> {
        check_split(settings)?;
        let work = self.work(settings);
        let fingerprint = self.fingerprint(settings);
        let mut sorted: Vec<&RenderPart> = parts.iter().collect();
        sorted.sort_by_key(|p| p.first);
        let mut next = 0;
        for p in &sorted {
            if p.fingerprint != fingerprint || p.pixels != work.len() as u64 {
                return Err(PartError::Parts(format!(
                    "the part of batches {}..{} is of another render (scene, material or settings)",
                    p.first, p.end
                )));
            }
            if p.first != next {
                return Err(PartError::Parts(format!(
                    "the parts hold batches {} from {}, where batch {next} was next",
                    if p.first < next { "again" } else { "missing" },
                    p.first.min(next)
                )));
            }
            next = p.end;
        }
        if next != settings.batches {
            return Err(PartError::Parts(format!(
                "the parts hold batches 0..{next} of {}",
                settings.batches
            )));
        }
        // The cells of `render`, pixel-major and in batch order (their streams as `render` seeds them;
        // the fold reads only the sums).
        let mut cells = Vec::with_capacity(work.len() * settings.batches as usize);
        for (i, &p) in work.iter().enumerate() {
            for part in &sorted {
                let k = (part.end - part.first) as usize;
                cells.extend((0..k).map(|j| Cell {
                    pixel: p,
                    rng: stream2(settings.seed, p as u64, part.first + j as u64),
                    acc: part.sums[i * k + j],
                }));
            }
        }
        let per_batch = settings.spp / settings.batches;
        let mut rendered = self.fold(&work, &cells, settings, per_batch, Instant::now());
        rendered.elapsed = parts.iter().map(RenderPart::elapsed).sum();
        if let Some(m) = self.scene.mirror().filter(|_| settings.mirror) {
            rendered.copy_mirror(m);
        }
        Ok(rendered)
    }
}
