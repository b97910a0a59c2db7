//! Images: a scalar per pixel with the mask of sphere pixels, and their files (OpenEXR, PNG previews).
//!
//! Conventions (`docs/scene-format.md`): row-major, row 0 at the top; OpenEXR files hold 32-bit float
//! channels `R`, `G`, `B` (equal for a monochrome image) plus, where a command writes them, the
//! derivative channels `dL/dsigma_a`, `dL/dsigma_s` and the renderer's `stderr`. A PNG beside an EXR is
//! a tone-mapped preview, never an input.

use crate::io::write_bytes_atomic;
use std::path::Path;

/// Channel names of the image files.
pub mod channel {
    /// Radiance, red.
    pub const R: &str = "R";
    /// Radiance, green.
    pub const G: &str = "G";
    /// Radiance, blue.
    pub const B: &str = "B";
    /// Derivative of the radiance with respect to `sigma_a`.
    pub const D_SIGMA_A: &str = "dL/dsigma_a";
    /// Derivative of the radiance with respect to `sigma_s`.
    pub const D_SIGMA_S: &str = "dL/dsigma_s";
    /// Standard error of a Monte Carlo radiance estimate.
    pub const STDERR: &str = "stderr";
    /// Standard error of a Monte Carlo estimate of `dL/dsigma_a` (the layer `dL/dsigma_a`, channel
    /// `stderr`, in OpenEXR's naming).
    pub const STDERR_D_SIGMA_A: &str = "dL/dsigma_a.stderr";
    /// Standard error of a Monte Carlo estimate of `dL/dsigma_s`.
    pub const STDERR_D_SIGMA_S: &str = "dL/dsigma_s.stderr";
    /// The quadrature's estimated relative error of the radiance (`sssfit predict --error-map`).
    pub const ERROR: &str = "error";
    /// Its estimated relative error of `dL/dsigma_a` (relative to `max(|dL/dsigma_a|, 1e-3 L /
    /// sigma_a)`).
    pub const ERROR_D_SIGMA_A: &str = "dL/dsigma_a.error";
    /// Its estimated relative error of `dL/dsigma_s`.
    pub const ERROR_D_SIGMA_S: &str = "dL/dsigma_s.error";
}

/// A file of images that cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The file does not exist or cannot be read.
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The file cannot be written.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// The data cannot be encoded.
    #[error("cannot encode {path}: {message}")]
    Encode {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A channel is missing or has the wrong size.
    #[error("{path}: {message}")]
    Content {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// A scalar image with the mask of the pixels whose centre ray hits the sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The values, row-major (0 outside the mask by convention).
    pub values: Vec<f64>,
    /// `true` for sphere pixels, row-major.
    pub mask: Vec<bool>,
}

impl Image {
    /// An image of zeros with the given mask.
    pub fn zeros(width: usize, height: usize, mask: Vec<bool>) -> Self {
        assert_eq!(mask.len(), width * height, "mask of the wrong size");
        Self {
            width,
            height,
            values: vec![0.0; width * height],
            mask,
        }
    }

    /// The value of pixel `(row, column)`.
    #[inline]
    pub fn at(&self, row: usize, column: usize) -> f64 {
        self.values[row * self.width + column]
    }

    /// The values of the masked pixels, in order.
    pub fn masked(&self) -> impl Iterator<Item = f64> + '_ {
        self.values
            .iter()
            .zip(&self.mask)
            .filter(|(_, m)| **m)
            .map(|(v, _)| *v)
    }

    /// The largest masked value (0 for an empty mask).
    pub fn max(&self) -> f64 {
        self.masked().fold(0.0, f64::max)
    }

    /// `|self - reference|_2 / |reference|_2` over the pixels of `reference`'s mask.
    pub fn relative_l2(&self, reference: &Image) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for ((a, b), m) in self
            .values
            .iter()
            .zip(&reference.values)
            .zip(&reference.mask)
        {
            if *m {
                num += (a - b) * (a - b);
                den += b * b;
            }
        }
        if den > 0.0 {
            (num / den).sqrt()
        } else if num > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }
}

/// The channels of an OpenEXR file, as f32 samples, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ExrImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `(name, samples)` for every channel, sorted by name.
    pub channels: Vec<(String, Vec<f32>)>,
}

impl ExrImage {
    /// A grey image: the same samples in R, G and B, and optionally a `stderr` channel (channels
    /// sorted by name, as [`read_exr`] gives them).
    pub fn grey(width: usize, height: usize, values: Vec<f32>, stderr: Option<Vec<f32>>) -> Self {
        let mut channels = vec![
            (channel::B.into(), values.clone()),
            (channel::G.into(), values.clone()),
            (channel::R.into(), values),
        ];
        if let Some(se) = stderr {
            channels.push((channel::STDERR.into(), se));
        }
        Self {
            width,
            height,
            channels,
        }
    }

    /// The channels of radiance: `R`, `G`, `B` where the file has all three, otherwise its one channel
    /// that is neither a standard error nor a derivative (three times); `None` where it has neither.
    pub fn radiance_channels(&self) -> Option<[&[f32]; 3]> {
        if let (Some(r), Some(g), Some(b)) = (
            self.channel(channel::R),
            self.channel(channel::G),
            self.channel(channel::B),
        ) {
            return Some([r, g, b]);
        }
        match self
            .channels
            .iter()
            .filter(|(n, _)| !n.starts_with("dL/") && n != channel::STDERR)
            .collect::<Vec<_>>()
            .as_slice()
        {
            [(_, v)] => Some([v.as_slice(); 3]),
            _ => None,
        }
    }

    /// The samples of a channel, if the file has it.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}

/// Write an OpenEXR file of 32-bit float channels (atomically). Every channel must hold
/// `width * height` values.
pub fn write_exr(
    path: &Path,
    width: usize,
    height: usize,
    channels: &[(&str, &[f64])],
) -> Result<(), ImageError> {
    use exr::prelude::*;
    let encode = |message: String| ImageError::Encode {
        path: path.display().to_string(),
        message,
    };
    let mut list = SmallVec::<[AnyChannel<FlatSamples>; 4]>::new();
    for (name, values) in channels {
        if values.len() != width * height {
            return Err(encode(format!(
                "channel {name} has {} values for a {width} x {height} image",
                values.len()
            )));
        }
        let samples = values.iter().map(|&v| v as f32).collect();
        list.push(AnyChannel::new(*name, FlatSamples::F32(samples)));
    }
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(list),
    );
    let mut bytes = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut bytes)
        .map_err(|e| encode(e.to_string()))?;
    write_bytes_atomic(path, bytes.get_ref())?;
    Ok(())
}

/// The most samples (pixels times channels) in one layer that [`read_exr`] accepts: 2^28, 1 GiB of
/// f32, 16384 x 16384 pixels of one channel; far above any image sssfit writes or fits.
pub const MAX_EXR_SAMPLES: usize = 1 << 28;

/// Read every channel of the first layer of an OpenEXR file, converted to f32.
///
/// A file whose header declares more than [`MAX_EXR_SAMPLES`] samples in a layer is refused before
/// any pixel is decoded.
pub fn read_exr(path: &Path) -> Result<ExrImage, ImageError> {
    use exr::prelude::*;
    let read_error = |message: String| ImageError::Read {
        path: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| read_error(e.to_string()))?;
    // 1. The header alone first: a corrupt size field would otherwise make the decoder allocate the
    //    declared image whole (tens of GB), which aborts the process instead of failing.
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&bytes), false)
        .map_err(|e| read_error(format!("not a readable OpenEXR file: {e}")))?;
    for header in meta.headers.iter() {
        let size = header.layer_size;
        let samples =
            (size.width() as u128) * (size.height() as u128) * header.channels.list.len() as u128;
        if samples > MAX_EXR_SAMPLES as u128 {
            return Err(read_error(format!(
                "its header declares {} x {} pixels with {} channels, more than the {} samples \
                 sssfit reads (a corrupt or foreign file)",
                size.width(),
                size.height(),
                header.channels.list.len(),
                MAX_EXR_SAMPLES
            )));
        }
    }
    // 2. The pixels.
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(|e| read_error(format!("not a readable OpenEXR file: {e}")))?;
    let layer = image.layer_data;
    let (width, height) = (layer.size.width(), layer.size.height());
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            (
                c.name.to_string(),
                c.sample_data.values_as_f32().collect::<Vec<f32>>(),
            )
        })
        .collect();
    Ok(ExrImage {
        width,
        height,
        channels,
    })
}

/// A mask from a file: which pixels may be fitted (row-major, `true` where the file is non-zero in any
/// channel). OpenEXR (any channels) or PNG (grey or colour, 8 or 16 bits; an alpha channel counts as a
/// channel). Returns the width, the height and the mask.
pub fn read_mask(path: &Path) -> Result<(usize, usize, Vec<bool>), ImageError> {
    let read_error = |message: String| ImageError::Read {
        path: path.display().to_string(),
        message,
    };
    let is_png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        let exr = read_exr(path)?;
        let mut fit = vec![false; exr.width * exr.height];
        for (_, values) in &exr.channels {
            for (f, v) in fit.iter_mut().zip(values) {
                *f |= *v != 0.0;
            }
        }
        return Ok((exr.width, exr.height, fit));
    }
    let file = std::fs::File::open(path).map_err(|e| read_error(e.to_string()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    // Palettes and grey of fewer than 8 bits as 8-bit samples.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| read_error(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| read_error("the image is too large".into()))?;
    let mut bytes = vec![0u8; size];
    let info = reader
        .next_frame(&mut bytes)
        .map_err(|e| read_error(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    // Every sample of a pixel's row of bytes (at any depth and colour type, zero means zero).
    let per_pixel = info.line_size / w.max(1);
    let fit = (0..w * h)
        .map(|k| {
            let (row, col) = (k / w, k % w);
            let start = row * info.line_size + col * per_pixel;
            bytes[start..start + per_pixel].iter().any(|&b| b != 0)
        })
        .collect();
    Ok((w, h, fit))
}

/// Write a tone-mapped 8-bit PNG preview of an image (atomically): linear values scaled so that the
/// 99.5th percentile of the masked pixels is white, then encoded with the sRGB transfer curve.
pub fn write_png_preview(path: &Path, image: &Image) -> Result<(), ImageError> {
    let mut masked: Vec<f64> = image.masked().filter(|v| v.is_finite()).collect();
    masked.sort_by(f64::total_cmp);
    let white = masked
        .get(((masked.len() as f64 * 0.995) as usize).min(masked.len().saturating_sub(1)))
        .copied()
        .filter(|w| *w > 0.0)
        .unwrap_or(1.0);
    let pixels: Vec<u8> = image
        .values
        .iter()
        .map(|&v| {
            let x = (v / white).clamp(0.0, 1.0);
            let x = if x.is_nan() { 0.0 } else { x };
            let srgb = if x <= 0.0031308 {
                12.92 * x
            } else {
                1.055 * x.powf(1.0 / 2.4) - 0.055
            };
            (srgb * 255.0).round() as u8
        })
        .collect();
    write_png_gray(path, image.width, image.height, &pixels)
}

/// Write an 8-bit grayscale PNG (atomically).
pub fn write_png_gray(
    path: &Path,
    width: usize,
    height: usize,
    pixels: &[u8],
) -> Result<(), ImageError> {
    encode_png(path, width, height, png::ColorType::Grayscale, pixels)
}

/// Write an 8-bit RGB PNG (atomically); `pixels` holds `3 * width * height` bytes.
pub fn write_png_rgb(
    path: &Path,
    width: usize,
    height: usize,
    pixels: &[u8],
) -> Result<(), ImageError> {
    encode_png(path, width, height, png::ColorType::Rgb, pixels)
}

fn encode_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    pixels: &[u8],
) -> Result<(), ImageError> {
    let encode = |message: String| ImageError::Encode {
        path: path.display().to_string(),
        message,
    };
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, width as u32, height as u32);
        encoder.set_color(color);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(|e| encode(e.to_string()))?;
        writer
            .write_image_data(pixels)
            .map_err(|e| encode(e.to_string()))?;
    }
    write_bytes_atomic(path, &bytes)?;
    Ok(())
}

/// The path of the PNG preview beside an image file: the same path with the extension `.png`.
pub fn preview_path(path: &Path) -> std::path::PathBuf {
    path.with_extension("png")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_keeps_every_channel_to_f32_precision() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.exr");
        let (w, h) = (5, 3);
        let a: Vec<f64> = (0..w * h).map(|k| 0.1 * k as f64 + 1e-3).collect();
        let b: Vec<f64> = (0..w * h).map(|k| -(k as f64).powi(3) * 1e-7).collect();
        write_exr(&path, w, h, &[(channel::R, &a), (channel::D_SIGMA_A, &b)]).unwrap();
        let back = read_exr(&path).unwrap();
        assert_eq!((back.width, back.height), (w, h));
        assert_eq!(back.channels.len(), 2);
        for (name, values) in [(channel::R, &a), (channel::D_SIGMA_A, &b)] {
            let read = back.channel(name).unwrap();
            for (x, y) in values.iter().zip(read) {
                assert_eq!(*x as f32, *y, "{name}");
            }
        }
        assert!(read_exr(&dir.path().join("missing.exr")).is_err());
        std::fs::write(dir.path().join("bad.exr"), b"not an exr").unwrap();
        assert!(read_exr(&dir.path().join("bad.exr")).is_err());
    }

    #[test]
    fn relative_l2_over_the_mask() {
        let mask = vec![true, true, false];
        let a = Image {
            width: 3,
            height: 1,
            values: vec![1.0, 2.0, 5.0],
            mask: mask.clone(),
        };
        let b = Image {
            width: 3,
            height: 1,
            values: vec![1.0, 1.0, 0.0],
            mask,
        };
        assert!((a.relative_l2(&b) - (1.0f64 / 2.0).sqrt()).abs() < 1e-15);
        assert_eq!(b.relative_l2(&b), 0.0);
    }
}
