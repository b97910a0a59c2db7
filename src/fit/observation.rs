//! The observed image of a fit: its channels, the fitted pixels and their weights.

use super::options::ObservationError;
use crate::image::{ExrImage, channel, read_exr};
use crate::scene::Scene;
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
    /// Row-major indices of the fitted pixels: sphere pixels with a finite observation.
    pub pixels: Vec<usize>,
    /// Sphere pixels left out because their observation is not finite.
    pub skipped: usize,
}

impl Observation {
    /// Read an observation EXR for `scene`, check it, and select the fitted pixels. Non-finite values
    /// in sphere pixels are an error unless `ignore_nonfinite`, in which case those pixels are left out.
    pub fn read(
        path: &Path,
        scene: &Scene,
        ignore_nonfinite: bool,
    ) -> Result<Self, ObservationError> {
        let exr = read_exr(path).map_err(|e| ObservationError::Other(e.to_string()))?;
        Self::from_exr(&exr, &path.display().to_string(), scene, ignore_nonfinite)
    }

    /// As [`Observation::read`], from channels already in memory (`what` names them in messages).
    pub fn from_exr(
        exr: &ExrImage,
        what: &str,
        scene: &Scene,
        ignore_nonfinite: bool,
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
        // 2. The fitted pixels: sphere pixels whose observation (and standard error) is finite.
        let mask = scene.sphere_mask();
        let finite = |k: usize| {
            channels.iter().all(|c| c.values[k].is_finite())
                && stderr
                    .as_ref()
                    .is_none_or(|s| s[k].is_finite() && s[k] >= 0.0)
        };
        let sphere: Vec<usize> = (0..w * h).filter(|&k| mask[k]).collect();
        let bad: Vec<usize> = sphere.iter().copied().filter(|&k| !finite(k)).collect();
        if let Some(&first) = bad.first()
            && !ignore_nonfinite
        {
            return Err(ObservationError::NonFinite {
                what: what.to_string(),
                count: bad.len(),
                first: (first / w, first % w),
            });
        }
        let pixels: Vec<usize> = sphere.into_iter().filter(|&k| finite(k)).collect();
        if pixels.is_empty() {
            return Err(ObservationError::Other(format!(
                "{what} has no pixel to fit: no sphere pixel has a finite observation"
            )));
        }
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
            skipped: bad.len(),
        })
    }

    /// `sqrt` of the weight of every fitted pixel: `1 / stderr` with the standard errors floored at
    /// 1e-3 of their median over the fitted pixels (a pixel whose estimate happens to have a zero spread
    /// would otherwise get an infinite weight), or 1 without standard errors.
    pub fn sqrt_weights(&self) -> Vec<f64> {
        match &self.stderr {
            None => vec![1.0; self.pixels.len()],
            Some(se) => {
                let mut fitted: Vec<f64> = self.pixels.iter().map(|&k| se[k]).collect();
                fitted.sort_by(f64::total_cmp);
                let median = fitted[fitted.len() / 2];
                let floor = if median > 0.0 {
                    1e-3 * median
                } else {
                    f64::MIN_POSITIVE.sqrt()
                };
                self.pixels
                    .iter()
                    .map(|&k| 1.0 / se[k].max(floor))
                    .collect()
            }
        }
    }
}
