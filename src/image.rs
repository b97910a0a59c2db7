//! Images: a scalar per pixel with the mask of sphere pixels, and their files (OpenEXR, PNG previews).
//!
//! Conventions (`docs/scene-format.md`): row-major, row 0 at the top; OpenEXR files hold 32-bit float
//! channels `R`, `G`, `B` (equal for a monochrome image) plus, where a command writes them, the
//! derivative channels `dL/dsigma_a`, `dL/dsigma_s` and the renderer's `stderr`. A PNG beside an EXR is
//! a tone-mapped preview, never an input.

use crate::io::write_bytes_atomic;
use crate::setting::{Front, Key, Message};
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
    /// A PNG or TIFF image that is not declared linear, or cannot be.
    #[error("{}", self.message(Front::Cli))]
    NotLinear {
        /// The file.
        path: String,
        /// What it is, and why it is refused.
        what: String,
        /// Whether decoding it as sRGB (`--srgb`) would read it.
        srgb_reads_it: bool,
    },
}

impl Message for ImageError {
    fn message(&self, front: Front) -> String {
        let ImageError::NotLinear {
            path,
            what,
            srgb_reads_it,
        } = self
        else {
            return self.to_string();
        };
        // The setting that reads it: the command line's flag, Python's reader.
        let read_with = |key: &'static str| match front {
            Front::Cli => Key(key).flag(front),
            Front::Python => format!("sssfit.read_image(path, {})", Key(key).flag(front)),
        };
        let mut s = format!(
            "{path} is {what}: a gamma-encoded image fitted as radiance biases every coefficient; \
             give an OpenEXR file, or a 16-bit PNG or TIFF of linear values read with {}",
            read_with("linear")
        );
        if *srgb_reads_it {
            s += &format!(
                ", or decode an sRGB image with {} (approximately: a camera's own curve is not \
                 sRGB's)",
                read_with("srgb")
            );
        }
        s
    }
}

/// How an image file other than OpenEXR (PNG, TIFF) is read as radiance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Decoding {
    /// Refused: it may be gamma-encoded (OpenEXR files are linear by definition).
    #[default]
    Refuse,
    /// Declared linear: 16-bit integers (or floats) scaled to `[0, 1]`; 8 bits are refused.
    Linear,
    /// sRGB-encoded: decoded by the sRGB transfer function, at any bit depth.
    Srgb,
}

/// The sRGB transfer function's inverse: an encoded value in `[0, 1]` to linear.
fn srgb_to_linear(v: f64) -> f64 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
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

    /// The `q`-quantile (`q` in `[0, 1]`) of the masked values, by the nearest rank (0 for an empty
    /// mask): a scale that a few outliers (a firefly of a render) do not set, as the maximum is.
    pub fn quantile(&self, q: f64) -> f64 {
        quantile(self.masked().collect(), q)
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
    /// `(name, value)` of every text attribute of the file's header that is not one of OpenEXR's own,
    /// sorted by name (for example [`attribute::MIRROR`] of a render that traced one half of a
    /// mirror-symmetric scene); empty for an image from another format or from memory.
    pub attributes: Vec<(String, String)>,
}

/// The names of the header attributes sssfit writes and reads ([`write_exr_with`]).
pub mod attribute {
    /// A render that traced only one pixel of each mirror pair and copied it to the other
    /// (`docs/renderer.md`, "Mirror symmetry"): the copies are perfectly correlated, so a fit must use
    /// each pair once. Its value says which pixels are pairs: `rows` (rows `i` and `H - 1 - i`) or
    /// `columns` (columns `j` and `W - 1 - j`).
    pub const MIRROR: &str = "sssfit:mirror";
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
            attributes: Vec::new(),
        }
    }

    /// The value of the text attribute `name` of the file's header, if it has one.
    pub fn attribute(&self, name: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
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
    write_exr_with(path, width, height, channels, &[])
}

/// [`write_exr`] with text attributes `(name, value)` in the header ([`attribute`]; OpenEXR's text
/// holds characters up to U+00FF, others are an error).
pub fn write_exr_with(
    path: &Path,
    width: usize,
    height: usize,
    channels: &[(&str, &[f64])],
    attributes: &[(&str, &str)],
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
    let mut layer_attributes = LayerAttributes::default();
    for (name, value) in attributes {
        let text = |t: &str| {
            Text::new_or_none(t)
                .ok_or_else(|| encode(format!("attribute {t}: characters beyond U+00FF")))
        };
        layer_attributes
            .other
            .insert(text(name)?, AttributeValue::Text(text(value)?));
    }
    let layer = Layer::new(
        (width, height),
        layer_attributes,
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
    let mut attributes: Vec<(String, String)> = layer
        .attributes
        .other
        .iter()
        .filter_map(|(name, value)| match value {
            exr::meta::attribute::AttributeValue::Text(t) => {
                Some((name.to_string(), t.to_string()))
            }
            _ => None,
        })
        .collect();
    attributes.sort();
    Ok(ExrImage {
        width,
        height,
        channels,
        attributes,
    })
}

/// The file formats an observation can be read from, by their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Exr,
    Png,
    Tiff,
}

fn format_of(path: &Path) -> Result<Format, ImageError> {
    use std::io::Read;
    let read_error = |message: String| ImageError::Read {
        path: path.display().to_string(),
        message,
    };
    let mut magic = [0u8; 4];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .map_err(|e| read_error(e.to_string()))?;
    match magic {
        [0x76, 0x2f, 0x31, 0x01] => Ok(Format::Exr),
        [0x89, b'P', b'N', b'G'] => Ok(Format::Png),
        [b'I', b'I', 42, 0] | [b'M', b'M', 0, 42] => Ok(Format::Tiff),
        _ => Err(read_error(
            "is neither OpenEXR, PNG nor TIFF (by its first bytes)".into(),
        )),
    }
}

/// Read an image of radiance: OpenEXR as [`read_exr`]; a PNG or TIFF as `decoding` says, its samples
/// scaled to `[0, 1]` (grey as one channel `Y`, colour as `R`, `G`, `B`, alpha left out).
pub fn read_image(path: &Path, decoding: Decoding) -> Result<ExrImage, ImageError> {
    let format = format_of(path)?;
    if format == Format::Exr {
        if decoding == Decoding::Srgb {
            return Err(ImageError::Content {
                path: path.display().to_string(),
                message: "is OpenEXR, linear by definition: it has no sRGB encoding to decode"
                    .into(),
            });
        }
        return read_exr(path);
    }
    let raster = match format {
        Format::Png => read_png(path)?,
        _ => read_tiff(path)?,
    };
    raster.decode(path, decoding)
}

/// The samples of a PNG or TIFF file, before decoding.
struct Raster {
    width: usize,
    height: usize,
    /// Samples per pixel, of which the first `colours` (1 or 3) are kept.
    samples: usize,
    colours: usize,
    /// Every sample scaled to `[0, 1]` (integers) or as stored (floats).
    values: Vec<f64>,
    /// Bits per sample; 0 for floats.
    bits: u8,
    /// What the file says of its encoding, where it says so (an sRGB or gamma chunk).
    declared: Option<String>,
    kind: &'static str,
}

impl Raster {
    fn decode(self, path: &Path, decoding: Decoding) -> Result<ExrImage, ImageError> {
        let not_linear = |what: String, srgb_reads_it: bool| ImageError::NotLinear {
            path: path.display().to_string(),
            what,
            srgb_reads_it,
        };
        let depth = if self.bits == 0 {
            "floating-point".to_string()
        } else {
            format!("{}-bit", self.bits)
        };
        let transfer: fn(f64) -> f64 = match decoding {
            Decoding::Refuse => {
                return Err(not_linear(
                    format!("a {depth} {} not declared linear", self.kind),
                    true,
                ));
            }
            Decoding::Linear if self.bits == 8 || (1..8).contains(&self.bits) => {
                return Err(not_linear(
                    format!(
                        "an {depth} {}: so few levels are how gamma-encoded images are stored",
                        self.kind
                    ),
                    true,
                ));
            }
            Decoding::Linear => match &self.declared {
                Some(says) => {
                    return Err(not_linear(
                        format!("a {} that says it is {says}", self.kind),
                        true,
                    ));
                }
                None => |v| v,
            },
            Decoding::Srgb => srgb_to_linear,
        };
        let n = self.width * self.height;
        let channel = |c: usize| -> Vec<f32> {
            (0..n)
                .map(|k| transfer(self.values[k * self.samples + c]) as f32)
                .collect()
        };
        let channels = if self.colours == 1 {
            vec![("Y".to_string(), channel(0))]
        } else {
            vec![
                (channel::B.into(), channel(2)),
                (channel::G.into(), channel(1)),
                (channel::R.into(), channel(0)),
            ]
        };
        Ok(ExrImage {
            width: self.width,
            height: self.height,
            channels,
            attributes: Vec::new(),
        })
    }
}

fn read_png(path: &Path) -> Result<Raster, ImageError> {
    let read_error = |message: String| ImageError::Read {
        path: path.display().to_string(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| read_error(e.to_string()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    // Palettes and grey of fewer than 8 bits as 8-bit samples; 16 bits kept.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| read_error(e.to_string()))?;
    let info = reader.info();
    let declared = if info.srgb.is_some() {
        Some("sRGB-encoded (its sRGB chunk)".to_string())
    } else if let Some(g) = info
        .source_gamma
        .filter(|g| (g.into_value() - 1.0).abs() > 1e-3)
    {
        Some(format!(
            "encoded with gamma {:.3} (its gAMA chunk)",
            1.0 / g.into_value()
        ))
    } else if info.icc_profile.is_some() {
        Some("encoded by an ICC profile (its iCCP chunk)".to_string())
    } else {
        None
    };
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| read_error("the image is too large".into()))?;
    let mut bytes = vec![0u8; size];
    let frame = reader
        .next_frame(&mut bytes)
        .map_err(|e| read_error(e.to_string()))?;
    let (width, height) = (frame.width as usize, frame.height as usize);
    let samples = frame.color_type.samples();
    let colours = if samples >= 3 { 3 } else { 1 };
    let bits = frame.bit_depth as u8;
    let values: Vec<f64> = if bits == 16 {
        bytes[..frame.buffer_size()]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as f64 / 65535.0)
            .collect()
    } else {
        bytes[..frame.buffer_size()]
            .iter()
            .map(|&b| b as f64 / 255.0)
            .collect()
    };
    Ok(Raster {
        width,
        height,
        samples,
        colours,
        values,
        bits: if bits == 16 { 16 } else { 8 },
        declared,
        kind: "PNG",
    })
}

fn read_tiff(path: &Path) -> Result<Raster, ImageError> {
    use tiff::decoder::{Decoder, DecodingResult};
    let read_error = |message: String| ImageError::Read {
        path: path.display().to_string(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| read_error(e.to_string()))?;
    let mut decoder =
        Decoder::new(std::io::BufReader::new(file)).map_err(|e| read_error(e.to_string()))?;
    let (w, h) = decoder
        .dimensions()
        .map_err(|e| read_error(e.to_string()))?;
    let samples = match decoder.colortype().map_err(|e| read_error(e.to_string()))? {
        tiff::ColorType::Gray(_) => 1,
        tiff::ColorType::GrayA(_) => 2,
        tiff::ColorType::RGB(_) => 3,
        tiff::ColorType::RGBA(_) => 4,
        other => {
            return Err(read_error(format!(
                "has the colour type {other:?}: grey or RGB is read"
            )));
        }
    };
    let image = decoder
        .read_image()
        .map_err(|e| read_error(e.to_string()))?;
    let (values, bits): (Vec<f64>, u8) = match image {
        DecodingResult::U8(v) => (v.iter().map(|&x| x as f64 / 255.0).collect(), 8),
        DecodingResult::U16(v) => (v.iter().map(|&x| x as f64 / 65535.0).collect(), 16),
        DecodingResult::F32(v) => (v.iter().map(|&x| x as f64).collect(), 0),
        DecodingResult::F64(v) => (v, 0),
        _ => {
            return Err(read_error(
                "has samples other than 8 or 16-bit integers or floats".into(),
            ));
        }
    };
    Ok(Raster {
        width: w as usize,
        height: h as usize,
        samples,
        colours: if samples >= 3 { 3 } else { 1 },
        values,
        bits,
        declared: None,
        kind: "TIFF",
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

/// The `q`-quantile (`q` in `[0, 1]`, clamped to it) of `values` by the nearest rank, NaNs ignored
/// (0 when nothing is left).
pub fn quantile(mut values: Vec<f64>, q: f64) -> f64 {
    values.retain(|v| !v.is_nan());
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let rank = (q.clamp(0.0, 1.0) * (values.len() - 1) as f64).round() as usize;
    values[rank]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quantile_is_the_nearest_rank_and_ignores_outliers_and_the_background() {
        // 0, 1, ..., 100 in a scrambled order: the 0.99-quantile is 99, the median 50.
        let mut values: Vec<f64> = (0..=100).map(|k| ((k * 37) % 101) as f64).collect();
        assert_eq!(quantile(values.clone(), 0.99), 99.0);
        assert_eq!(quantile(values.clone(), 0.5), 50.0);
        assert_eq!(quantile(values.clone(), 2.0), 100.0);
        // One firefly a million times brighter does not move the 0.99-quantile by more than a rank.
        values.push(1e8);
        values.push(f64::NAN);
        assert_eq!(quantile(values.clone(), 0.99), 100.0);
        assert_eq!(quantile(Vec::new(), 0.5), 0.0);
        // Only the masked pixels count.
        let image = Image {
            width: 4,
            height: 1,
            values: vec![1.0, 2.0, 1e9, 3.0],
            mask: vec![true, true, false, true],
        };
        assert_eq!(image.quantile(1.0), 3.0);
    }

    #[test]
    fn exr_text_attributes_round_trip_and_plain_files_have_none() {
        let dir = tempfile::tempdir().unwrap();
        let (plain, marked) = (dir.path().join("p.exr"), dir.path().join("m.exr"));
        let v = vec![1.0; 6];
        write_exr(&plain, 3, 2, &[(channel::R, &v)]).unwrap();
        let attributes = [(attribute::MIRROR, "rows"), ("sssfit:other", "x y")];
        write_exr_with(&marked, 3, 2, &[(channel::R, &v)], &attributes).unwrap();
        assert!(read_exr(&plain).unwrap().attributes.is_empty());
        let back = read_exr(&marked).unwrap();
        assert_eq!(back.attribute(attribute::MIRROR), Some("rows"));
        assert_eq!(back.attribute("sssfit:other"), Some("x y"));
        assert_eq!(back.attributes.len(), 2);
        // A character beyond U+00FF is an error, not a panic.
        let bad = write_exr_with(&marked, 3, 2, &[(channel::R, &v)], &[("a", "\u{3b1}")]);
        assert!(bad.is_err());
    }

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
