//! A window of a frame, cropped and binned: an observation as small as the sphere allows.
//!
//! A binned pixel is the mean of its `bin x bin` pixels of the frame, in every channel of radiance
//! and derivative; a standard error channel (`stderr`, `*.stderr`) combines as that of a mean of
//! independent pixels, `sqrt(sum se^2) / bin^2`. A noise model `var = a s + b` of the frame's pixels is
//! `var = (a s + b) / bin^2` of the binned ones.

use crate::image::ExrImage;

/// A window of a frame: the frame's pixel `(column, row)` at its top-left corner, its size in binned
/// pixels, and the bin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Window {
    /// The frame's column and row at the window's top-left corner.
    pub crop: (usize, usize),
    /// The window's width and height in binned pixels.
    pub size: (usize, usize),
    /// Frame pixels per binned pixel, in each direction.
    pub bin: usize,
}

impl Window {
    /// The square window of `bin x bin` pixels that holds the disc of radius `radius` about `(x, y)`
    /// (frame pixels) with a margin of a tenth of the radius and a pixel, moved inside the frame of
    /// `frame` pixels where it reaches past it, and cut to the frame where the frame is smaller.
    pub fn around(x: f64, y: f64, radius: f64, frame: (usize, usize), bin: usize) -> Window {
        let side = 2.0 * (1.1 * radius + 1.0);
        let n = ((side / bin as f64).ceil() as usize).max(1);
        let place = |centre: f64, length: usize| -> (usize, usize) {
            let n = n.min(length / bin).max(1);
            let start = (centre - 0.5 * (n * bin) as f64).round().max(0.0) as usize;
            (start.min(length.saturating_sub(n * bin)), n)
        };
        let (x0, w) = place(x, frame.0);
        let (y0, h) = place(y, frame.1);
        Window {
            crop: (x0, y0),
            size: (w, h),
            bin,
        }
    }

    /// The window of the image `exr` (its frame), every channel binned. With a `saturation` level, a
    /// binned pixel that holds a frame pixel at or above it (in any channel of radiance, within a
    /// 32-bit float's precision) is itself at the level in every channel of radiance: the mean of a
    /// clipped pixel and others is below the level but no measurement, and a fit with the same
    /// `--saturation` leaves it out.
    pub fn apply(&self, exr: &ExrImage, saturation: Option<f64>) -> ExrImage {
        let (w, h) = self.size;
        let clipped = saturation.map(|level| self.clipped(exr, level));
        let channels = exr
            .channels
            .iter()
            .map(|(name, v)| {
                let error = name == "stderr" || name.ends_with(".stderr");
                let mut binned = self.bin_channel(v, exr.width, error);
                let radiance = !error && !name.starts_with("dL/");
                if let (Some(clipped), Some(level), true) = (&clipped, saturation, radiance) {
                    for (b, &c) in binned.iter_mut().zip(clipped) {
                        if c {
                            *b = level as f32;
                        }
                    }
                }
                (name.clone(), binned)
            })
            .collect();
        ExrImage {
            width: w,
            height: h,
            channels,
            // A mirrored render stays one: the fit checks the mirror against the window's scene.
            attributes: exr.attributes.clone(),
        }
    }

    /// Which binned pixels hold a frame pixel at or above `level` in a channel of radiance.
    fn clipped(&self, exr: &ExrImage, level: f64) -> Vec<bool> {
        let level = level - level.abs() * f64::from(f32::EPSILON);
        let (w, h) = self.size;
        let b = self.bin;
        let mut out = vec![false; w * h];
        for (name, v) in &exr.channels {
            if name == "stderr" || name.ends_with(".stderr") || name.starts_with("dL/") {
                continue;
            }
            for (k, o) in out.iter_mut().enumerate() {
                let (i, j) = (k / w, k % w);
                let rows = self.crop.1 + i * b..self.crop.1 + (i + 1) * b;
                *o |= rows.into_iter().any(|r| {
                    let start = r * exr.width + self.crop.0 + j * b;
                    v[start..start + b].iter().any(|&x| x as f64 >= level)
                });
            }
        }
        out
    }

    /// The frame's pixels (row-major indices, in a frame `frame_width` wide) that the window's pixel
    /// `(i, j)` holds.
    pub fn frame_pixels_in(
        &self,
        i: usize,
        j: usize,
        frame_width: usize,
    ) -> impl Iterator<Item = usize> + '_ {
        let b = self.bin;
        let (x0, y0) = (self.crop.0 + j * b, self.crop.1 + i * b);
        (y0..y0 + b).flat_map(move |r| (x0..x0 + b).map(move |c| r * frame_width + c))
    }

    /// One channel of a frame `width` pixels wide, binned: means, or for standard errors that of a
    /// mean of independent pixels.
    fn bin_channel(&self, v: &[f32], width: usize, error: bool) -> Vec<f32> {
        let (w, h) = self.size;
        let b = self.bin;
        let count = (b * b) as f64;
        let mut out = Vec::with_capacity(w * h);
        for i in 0..h {
            for j in 0..w {
                let mut sum = 0.0f64;
                for r in self.crop.1 + i * b..self.crop.1 + (i + 1) * b {
                    for c in self.crop.0 + j * b..self.crop.0 + (j + 1) * b {
                        let x = v[r * width + c] as f64;
                        sum += if error { x * x } else { x };
                    }
                }
                out.push(if error {
                    (sum.sqrt() / count) as f32
                } else {
                    (sum / count) as f32
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binning_averages_and_combines_standard_errors_as_a_mean() {
        let v: Vec<f32> = (0..16).map(|k| k as f32).collect();
        let exr = ExrImage {
            width: 4,
            height: 4,
            channels: vec![("R".into(), v), ("stderr".into(), vec![2.0; 16])],
            attributes: Vec::new(),
        };
        let window = Window {
            crop: (0, 0),
            size: (2, 2),
            bin: 2,
        };
        let out = window.apply(&exr, None);
        // The top-left 2 x 2 of 0 1 / 4 5: 2.5; standard errors 2 / sqrt(4) = 1.
        assert_eq!(out.channel("R").unwrap(), &[2.5, 4.5, 10.5, 12.5]);
        assert_eq!(out.channel("stderr").unwrap(), &[1.0; 4]);
        // A block that holds a pixel at the saturation level is at the level.
        let clipped = window.apply(&exr, Some(15.0));
        assert_eq!(clipped.channel("R").unwrap(), &[2.5, 4.5, 10.5, 15.0]);
        assert_eq!(clipped.channel("stderr").unwrap(), &[1.0; 4]);
    }

    #[test]
    fn a_window_holds_the_disc_and_stays_in_the_frame() {
        let w = Window::around(50.0, 40.0, 20.0, (200, 100), 2);
        let (x1, y1) = (w.crop.0 + 2 * w.size.0, w.crop.1 + 2 * w.size.1);
        assert!(w.crop.0 as f64 <= 50.0 - 22.0 && x1 as f64 >= 50.0 + 22.0);
        assert!(w.crop.1 as f64 <= 40.0 - 22.0 && y1 as f64 >= 40.0 + 22.0);
        let edge = Window::around(5.0, 5.0, 20.0, (200, 100), 1);
        assert_eq!(edge.crop, (0, 0));
    }
}
