//! The observed image of a fit: its channels, the fitted pixels and their weights.

use super::options::{ObservationError, Weighting};
use crate::image::{Decoding, ExrImage, attribute, channel, read_image, read_mask};
use crate::scene::{Mirror, Scene};
use crate::setting::{Front, Message};
use std::path::Path;

/// One channel to fit: its name and the observed value of every image pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedChannel {
    /// The channel name (`R`, `G`, `B`, or `R,G,B` when the three are equal).
    pub name: String,
    /// Row-major values of every pixel.
    pub values: Vec<f64>,
}

/// An observation: the channels to fit, the optional per-pixel standard errors, and the fitted pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The channels to fit (one when R, G and B are equal).
    pub channels: Vec<ObservedChannel>,
    /// The `stderr` channel, if the observation carries one.
    pub stderr: Option<Vec<f64>>,
    /// Row-major indices of the fitted pixels: sphere pixels with a finite observation (and, where the
    /// selection asks for them, background pixels), less those the selection leaves out.
    pub pixels: Vec<usize>,
    /// How many of the fitted pixels are background pixels (off the sphere).
    pub background: usize,
    /// The pixels left out, and why.
    pub left_out: LeftOut,
}

/// Which pixels of an observation are fitted ([`Observation::select`]): the sphere's, and with
/// `background` the rest of the image too (they measure a free black level), less those outside a
/// mask, those at or above the saturation level in any channel and their eight neighbours (a glint, a
/// clipped highlight), and those whose value or standard error is not finite (an error unless
/// `ignore_nonfinite`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// Leave out pixels with a non-finite value instead of refusing the observation.
    pub ignore_nonfinite: bool,
    /// The pixels that may be fitted (row-major, the image's size); `None`: every pixel.
    pub mask: Option<Mask>,
    /// The saturation level: pixels at or above it in any channel, and their neighbours, are left out.
    pub saturation: Option<f64>,
    /// Fit the background pixels too.
    pub background: bool,
    /// How an observation file other than OpenEXR (a PNG or TIFF) is read.
    pub decoding: Decoding,
}

/// A mask: which pixels may be fitted, and where it came from (for messages).
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Its name (a file).
    pub name: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major: whether each pixel may be fitted.
    pub fit: Vec<bool>,
}

/// The pixels of an observation left out of a fit, by reason (a pixel counted once, for the first
/// reason in this order).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LeftOut {
    /// Outside the mask.
    pub mask: usize,
    /// At or above the saturation level, or next to such a pixel.
    pub saturated: usize,
    /// A non-finite value or standard error.
    pub nonfinite: usize,
    /// The copy of a fitted pixel in a mirrored render (`sssfit render --mirror`): perfectly correlated
    /// with its partner, so each mirror pair is fitted once.
    pub mirror: usize,
}

impl Mask {
    /// Read a mask file (OpenEXR: any channel non-zero; PNG: any sample non-zero), named by its path.
    pub fn read(path: &Path) -> Result<Self, ObservationError> {
        let (width, height, fit) =
            read_mask(path).map_err(|e| ObservationError::Other(format!("the mask: {e}")))?;
        Ok(Self {
            name: path.display().to_string(),
            width,
            height,
            fit,
        })
    }
}

impl LeftOut {
    /// The sum of two counts.
    pub fn plus(self, other: LeftOut) -> LeftOut {
        LeftOut {
            mask: self.mask + other.mask,
            saturated: self.saturated + other.saturated,
            nonfinite: self.nonfinite + other.nonfinite,
            mirror: self.mirror + other.mirror,
        }
    }
}

impl Observation {
    /// Read an observation EXR for `scene`, check it, and select the fitted pixels. Non-finite values
    /// in sphere pixels are an error unless `ignore_nonfinite`, in which case those pixels are left out.
    pub fn read(
        path: &Path,
        scene: &Scene,
        ignore_nonfinite: bool,
    ) -> Result<Self, ObservationError> {
        let selection = Selection {
            ignore_nonfinite,
            ..Selection::default()
        };
        Self::read_selected(path, scene, &selection)
    }

    /// Read an observation EXR for `scene` and select its fitted pixels with `selection`.
    pub fn read_selected(
        path: &Path,
        scene: &Scene,
        selection: &Selection,
    ) -> Result<Self, ObservationError> {
        let exr =
            read_image(path, selection.decoding).map_err(|e| ObservationError::Unreadable {
                cli: e.message(Front::Cli),
                python: e.message(Front::Python),
            })?;
        Self::select(&exr, &path.display().to_string(), scene, selection)
    }

    /// As [`Observation::read`], from channels already in memory (`what` names them in messages).
    pub fn from_exr(
        exr: &ExrImage,
        what: &str,
        scene: &Scene,
        ignore_nonfinite: bool,
    ) -> Result<Self, ObservationError> {
        let selection = Selection {
            ignore_nonfinite,
            ..Selection::default()
        };
        Self::select(exr, what, scene, &selection)
    }

    /// The observation of `scene` in the channels `exr` (named `what` in messages), its fitted pixels
    /// chosen by `selection`.
    pub fn select(
        exr: &ExrImage,
        what: &str,
        scene: &Scene,
        selection: &Selection,
    ) -> Result<Self, ObservationError> {
        let (w, h) = (scene.camera.width, scene.camera.height);
        if (exr.width, exr.height) != (w, h) {
            return Err(ObservationError::Other(format!(
                "{what} is {} x {} pixels but the scene's camera is {w} x {h}",
                exr.width, exr.height
            )));
        }
        let to_f64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        // 1. The channels: R, G, B (merged when equal), or a single channel of another name.
        let rgb: Vec<(&str, &[f32])> = [channel::R, channel::G, channel::B]
            .iter()
            .filter_map(|&n| exr.channel(n).map(|v| (n, v)))
            .collect();
        let channels = if rgb.len() == 3 {
            if rgb[1].1 == rgb[0].1 && rgb[2].1 == rgb[0].1 {
                vec![ObservedChannel {
                    name: "R,G,B".into(),
                    values: to_f64(rgb[0].1),
                }]
            } else {
                rgb.iter()
                    .map(|(n, v)| ObservedChannel {
                        name: n.to_string(),
                        values: to_f64(v),
                    })
                    .collect()
            }
        } else {
            let others: Vec<&(String, Vec<f32>)> = exr
                .channels
                .iter()
                .filter(|(n, _)| !n.starts_with("dL/") && n != channel::STDERR)
                .collect();
            match others.as_slice() {
                [(name, values)] => vec![ObservedChannel {
                    name: name.clone(),
                    values: to_f64(values),
                }],
                _ => {
                    let names: Vec<&str> = exr.channels.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(ObservationError::Other(format!(
                        "{what} has no R, G, B channels nor a single radiance channel (it has: {})",
                        names.join(", ")
                    )));
                }
            }
        };
        let stderr = exr.channel(channel::STDERR).map(to_f64);
        // 2. The fitted pixels (each mirror pair once, in a mirrored render).
        let mirror = mirrored(exr, what, scene)?;
        let (pixels, background, left_out) =
            fitted_pixels(what, scene, &channels, stderr.as_deref(), selection, mirror)?;
        for c in &channels {
            if pixels.iter().all(|&k| c.values[k] == 0.0) {
                return Err(ObservationError::Other(format!(
                    "{what}: channel {} is zero in every sphere pixel; there is nothing to fit",
                    c.name
                )));
            }
        }
        Ok(Self {
            width: w,
            height: h,
            channels,
            stderr,
            pixels,
            background,
            left_out,
        })
    }

    /// `sqrt` of the weight of every fitted pixel under `weighting` ([`Weighting`]), or 1 without
    /// standard errors. The variances are floored at 1e-6 of their median over the fitted pixels (a
    /// pixel whose estimate happens to have a zero spread would otherwise get an infinite weight).
    pub fn sqrt_weights(&self, weighting: Weighting) -> Vec<f64> {
        let Some(se) = &self.stderr else {
            return vec![1.0; self.pixels.len()];
        };
        let variances: Vec<f64> = match weighting {
            Weighting::Observed => self.pixels.iter().map(|&k| se[k] * se[k]).collect(),
            Weighting::Pooled => self.pooled_variances(se),
        };
        let mut sorted = variances.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let floor = if median > 0.0 {
            1e-6 * median
        } else {
            f64::MIN_POSITIVE
        };
        variances
            .iter()
            .map(|v| 1.0 / v.max(floor).sqrt())
            .collect()
    }

    /// Every fitted pixel's variance pooled from its neighbours: the mean of `stderr^2` over the other
    /// fitted pixels of its kind (sphere or background) within [`POOL_RADIUS`] pixels, itself left
    /// out, so that its weight does not depend on its own noise draw; the median of its kind where it
    /// has no such neighbour.
    fn pooled_variances(&self, se: &[f64]) -> Vec<f64> {
        let (w, h) = (self.width, self.height);
        let sphere = self.pixels.len() - self.background;
        // The kind of every fitted pixel (0 sphere, 1 background); None where not fitted.
        let mut kind = vec![None; w * h];
        for (i, &k) in self.pixels.iter().enumerate() {
            kind[k] = Some(usize::from(i >= sphere));
        }
        let median_of = |class: usize| {
            let mut v: Vec<f64> = (self.pixels.iter().enumerate())
                .filter(|&(i, _)| usize::from(i >= sphere) == class)
                .map(|(_, &k)| se[k] * se[k])
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        };
        let medians = [median_of(0), median_of(1)];
        let r = POOL_RADIUS;
        self.pixels
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let class = usize::from(i >= sphere);
                let (row, col) = (k / w, k % w);
                let (mut sum, mut count) = (0.0, 0usize);
                for y in row.saturating_sub(r)..=(row + r).min(h - 1) {
                    for x in col.saturating_sub(r)..=(col + r).min(w - 1) {
                        let j = y * w + x;
                        if j != k && kind[j] == Some(class) {
                            sum += se[j] * se[j];
                            count += 1;
                        }
                    }
                }
                if count > 0 {
                    sum / count as f64
                } else {
                    medians[class]
                }
            })
            .collect()
    }
}

/// The half-width (pixels) of the window over which [`Weighting::Pooled`] pools a pixel's
/// neighbours' variances: 5 x 5 pixels, 24 neighbours inside the sphere, so that a pooled variance
/// from 16 batches is as precise as one from about 360 (while the variance across a sphere's image
/// changes little over 2 pixels at the image sizes of the experiment).
pub const POOL_RADIUS: usize = 2;

/// The mirror of a mirrored render `exr` (named `what`; header attribute [`attribute::MIRROR`]),
/// checked against `scene`'s: `None` for an image without the attribute. A mirror the scene does not
/// have is an error: its copies are correlated pixels that a fit of this scene would count twice.
fn mirrored(exr: &ExrImage, what: &str, scene: &Scene) -> Result<Option<Mirror>, ObservationError> {
    let Some(name) = exr.attribute(attribute::MIRROR) else {
        return Ok(None);
    };
    match (Mirror::from_name(name), scene.mirror()) {
        (Some(m), Some(s)) if m == s => Ok(Some(m)),
        (file, scene_mirror) => Err(ObservationError::Other(format!(
            "{what} is a mirrored render ({} = {name}: one half of its pixels are copies of the other) \
             but {}; render it without --mirror, or fit it with the scene it was rendered with",
            attribute::MIRROR,
            match (file, scene_mirror) {
                (None, _) => "that mirror is not one sssfit knows (rows or columns)".to_string(),
                (Some(_), None) => "the scene has no mirror plane".to_string(),
                (Some(_), Some(s)) => format!("the scene's mirror is {}", s.name()),
            }
        ))),
    }
}

/// The fitted pixels of an observation of `scene` with `channels` and `stderr` (module documentation
/// of [`Selection`]): the sphere pixels first, then the background pixels where asked for, of a
/// mirrored render (`mirror`) only the primary pixel of each pair; how many of them are background
/// pixels; and the pixels left out, by reason.
fn fitted_pixels(
    what: &str,
    scene: &Scene,
    channels: &[ObservedChannel],
    stderr: Option<&[f64]>,
    selection: &Selection,
    mirror: Option<Mirror>,
) -> Result<(Vec<usize>, usize, LeftOut), ObservationError> {
    let (w, h) = (scene.camera.width, scene.camera.height);
    let sphere = scene.object_mask();
    let allowed = match &selection.mask {
        Some(m) if (m.width, m.height) != (w, h) => {
            return Err(ObservationError::Other(format!(
                "the mask {} is {} x {} pixels but {what} is {w} x {h}",
                m.name, m.width, m.height
            )));
        }
        Some(m) => m.fit.clone(),
        None => vec![true; w * h],
    };
    let saturated = saturated_pixels(channels, selection.saturation, w, h);
    let finite = |k: usize| {
        channels.iter().all(|c| c.values[k].is_finite())
            && stderr.is_none_or(|s| s[k].is_finite() && s[k] >= 0.0)
    };
    // 1. Each candidate (the sphere's pixels, then the background's where asked), and why it is left
    //    out where it is.
    let candidates = (0..w * h)
        .filter(|&k| sphere[k])
        .chain((0..w * h).filter(|&k| selection.background && !sphere[k]));
    let (mut pixels, mut left_out, mut background) = (Vec::new(), LeftOut::default(), 0);
    let mut first_nonfinite = None;
    let copy = |k: usize| mirror.is_some_and(|m| !m.is_primary(k / w, k % w, w, h));
    for k in candidates {
        if copy(k) {
            left_out.mirror += 1;
        } else if !allowed[k] {
            left_out.mask += 1;
        } else if saturated[k] {
            left_out.saturated += 1;
        } else if !finite(k) {
            left_out.nonfinite += 1;
            first_nonfinite.get_or_insert(k);
        } else {
            background += usize::from(!sphere[k]);
            pixels.push(k);
        }
    }
    // 2. What cannot be fitted.
    if let Some(first) = first_nonfinite
        && !selection.ignore_nonfinite
    {
        return Err(ObservationError::NonFinite {
            what: what.to_string(),
            count: left_out.nonfinite,
            first: (first / w, first % w),
        });
    }
    if pixels.len() == background {
        let why = match (left_out.saturated, left_out.mask) {
            (s, _) if s > 0 => format!(
                "every sphere pixel the mask leaves is at or above the saturation level {} (or next to one)",
                selection.saturation.unwrap_or(f64::NAN)
            ),
            (_, m) if m > 0 => "the mask leaves no sphere pixel".to_string(),
            _ => "no sphere pixel has a finite observation".to_string(),
        };
        return Err(ObservationError::Other(format!(
            "{what} has no pixel to fit: {why}"
        )));
    }
    Ok((pixels, background, left_out))
}

/// The pixels at or above `level` in any channel, and their eight neighbours.
fn saturated_pixels(
    channels: &[ObservedChannel],
    level: Option<f64>,
    w: usize,
    h: usize,
) -> Vec<bool> {
    let mut out = vec![false; w * h];
    let Some(level) = level else {
        return out;
    };
    // At the level within a 32-bit float's precision (an image file's): a white level written to
    // a file rounds down as often as up, and a pixel clipped to it must count as at it.
    let level = level - level.abs() * f64::from(f32::EPSILON);
    for k in (0..w * h).filter(|&k| channels.iter().any(|c| c.values[k] >= level)) {
        let (row, col) = (k / w, k % w);
        for r in row.saturating_sub(1)..=(row + 1).min(h - 1) {
            for c in col.saturating_sub(1)..=(col + 1).min(w - 1) {
                out[r * w + c] = true;
            }
        }
    }
    out
}
