//! `read_exr` and `write_exr`: OpenEXR files in the channels of docs/scene-format.md (`R`, `G`, `B`,
//! `dL/dsigma_a`, `dL/dsigma_s`, `stderr`), 32-bit floats, row-major `(height, width)` arrays.

use crate::errors;
use crate::scene::image_array;
use numpy::{AllowTypeChange, PyArrayLikeDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sssfit::image::{
    Decoding, ImageError, channel, read_exr as core_read, read_image as core_read_image,
    write_exr as core_write,
};
use sssfit::setting::{Front, Message};
use std::path::PathBuf;

fn error(e: ImageError) -> PyErr {
    match e {
        ImageError::Write(_) => errors::io(e),
        _ => errors::input(e.message(Front::Python)),
    }
}

/// Every channel of the first layer of an OpenEXR file: a dict from channel name to a float32 array
/// of shape `(height, width)`.
#[pyfunction]
pub fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let exr = py.detach(|| core_read(&path)).map_err(error)?;
    let d = PyDict::new(py);
    for (name, values) in exr.channels {
        d.set_item(name, image_array(py, (exr.height, exr.width), values))?;
    }
    Ok(d)
}

/// An image of radiance: OpenEXR as `read_exr`; a PNG or TIFF only as declared, `linear=True` (16-bit
/// or float samples scaled to [0, 1]) or `srgb=True` (decoded by the sRGB curve), its grey channel
/// `Y` or its `R`, `G`, `B`; refused otherwise, with the reason.
#[pyfunction]
#[pyo3(signature = (path, *, linear = false, srgb = false))]
pub fn read_image<'py>(
    py: Python<'py>,
    path: PathBuf,
    linear: bool,
    srgb: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let decoding = match (linear, srgb) {
        (true, true) => {
            return Err(errors::input(
                "linear=True and srgb=True exclude each other: an image is one or the other",
            ));
        }
        (true, false) => Decoding::Linear,
        (false, true) => Decoding::Srgb,
        (false, false) => Decoding::Refuse,
    };
    let exr = py
        .detach(|| core_read_image(&path, decoding))
        .map_err(error)?;
    let d = PyDict::new(py);
    for (name, values) in exr.channels {
        d.set_item(name, image_array(py, (exr.height, exr.width), values))?;
    }
    Ok(d)
}

/// Write an OpenEXR file of 32-bit float channels, atomically: `channels` is a dict from channel name
/// to an array of shape `(height, width)` (all of one shape), or a single array, written as `R`, `G`
/// and `B`.
#[pyfunction]
pub fn write_exr(py: Python<'_>, path: PathBuf, channels: &Bound<'_, PyAny>) -> PyResult<()> {
    let named: Vec<(String, Bound<'_, PyAny>)> = match channels.cast::<PyDict>() {
        Ok(d) => d
            .iter()
            .map(|(k, v)| Ok((k.extract::<String>()?, v)))
            .collect::<PyResult<_>>()?,
        Err(_) => [channel::R, channel::G, channel::B]
            .iter()
            .map(|n| (n.to_string(), channels.clone()))
            .collect(),
    };
    if named.is_empty() {
        return Err(errors::input("write_exr: no channel to write"));
    }
    let mut shape: Option<(String, Vec<usize>)> = None;
    let mut data: Vec<(String, Vec<f64>)> = Vec::new();
    for (name, v) in &named {
        let array: PyArrayLikeDyn<'_, f64, AllowTypeChange> = v.extract()?;
        let a = array.as_array();
        if a.ndim() != 2 {
            return Err(errors::input(format!(
                "channel {name} has shape {}: expected (height, width)",
                errors::shape(a.shape())
            )));
        }
        match &shape {
            Some((first, s)) if s.as_slice() != a.shape() => {
                return Err(errors::input(format!(
                    "channel {name} has shape {} but channel {first} has {}",
                    errors::shape(a.shape()),
                    errors::shape(s)
                )));
            }
            Some(_) => {}
            None => shape = Some((name.clone(), a.shape().to_vec())),
        }
        data.push((name.clone(), a.iter().copied().collect()));
    }
    let (_, s) = shape.expect("at least one channel");
    let (height, width) = (s[0], s[1]);
    py.detach(|| {
        let refs: Vec<(&str, &[f64])> = data
            .iter()
            .map(|(n, v)| (n.as_str(), v.as_slice()))
            .collect();
        core_write(&path, width, height, &refs)
    })
    .map_err(error)
}
