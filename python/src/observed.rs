//! What a fit observes, from Python's values: an observation from an EXR file or from arrays, and a
//! mask from an array or a file.

use crate::errors;
use numpy::ndarray::{ArrayViewD, Axis};
use numpy::{AllowTypeChange, PyArrayLikeDyn};
use pyo3::prelude::*;
use sssfit::fit::{Mask, Observation, ObservationError, ObservedChannel, Selection};
use sssfit::image::{ExrImage, channel};
use sssfit::scene::Scene;
use std::path::PathBuf;

/// An observation from arrays: `values` of shape `(height, width)` (one channel) or
/// `(height, width, 3)` (R, G, B), and optional standard errors `(height, width)`.
///
/// The core's checks see the observation as the command line reads it from an EXR file (32-bit
/// channels), so that the messages are the same; the fit then uses the arrays' own 64-bit values.
pub fn observation_of(
    values: ArrayViewD<'_, f64>,
    stderr: Option<ArrayViewD<'_, f64>>,
    scene: &Scene,
    selection: &Selection,
) -> Result<Observation, ObservationError> {
    let bad = ObservationError::Other;
    let shape = values.shape().to_vec();
    let (height, width, rgb) = match shape.as_slice() {
        [h, w] => (*h, *w, vec![values.to_owned()]),
        [h, w, 3] => (
            *h,
            *w,
            (0..3)
                .map(|c| values.index_axis(Axis(2), c).to_owned().into_dyn())
                .collect(),
        ),
        _ => {
            return Err(bad(format!(
                "observed has shape {}: expected (height, width) or (height, width, 3)",
                errors::shape(&shape)
            )));
        }
    };
    // Row-major f64 buffers of every channel.
    let rgb: Vec<Vec<f64>> = rgb
        .into_iter()
        .map(|a| a.iter().copied().collect())
        .collect();
    let stderr: Option<Vec<f64>> = match stderr {
        None => None,
        Some(se) if se.shape() == [height, width] => Some(se.iter().copied().collect()),
        Some(se) => {
            return Err(bad(format!(
                "stderr has shape {} but observed is {height} x {width} pixels",
                errors::shape(se.shape())
            )));
        }
    };
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let exr = match rgb.as_slice() {
        [r, g, b] => {
            let mut channels = vec![
                (channel::B.to_string(), f32s(b)),
                (channel::G.to_string(), f32s(g)),
                (channel::R.to_string(), f32s(r)),
            ];
            if let Some(se) = &stderr {
                channels.push((channel::STDERR.to_string(), f32s(se)));
            }
            ExrImage {
                width,
                height,
                channels,
                attributes: Vec::new(),
            }
        }
        // One channel (the shapes above give one or three).
        _ => ExrImage::grey(width, height, f32s(&rgb[0]), stderr.as_deref().map(f32s)),
    };
    // 1. The core's checks and choice of fitted pixels, as for the command line's EXR file.
    let mut observation = Observation::select(&exr, "observed", scene, selection)?;
    // 2. The 64-bit values: one channel when the three are equal, else R, G and B.
    observation.channels = match rgb.as_slice() {
        [r, g, b] if r != g || g != b => [channel::R, channel::G, channel::B]
            .iter()
            .zip(rgb)
            .map(|(name, values)| ObservedChannel {
                name: name.to_string(),
                values,
            })
            .collect(),
        _ => vec![ObservedChannel {
            name: observation.channels[0].name.clone(),
            values: rgb[0].clone(),
        }],
    };
    if stderr.is_some() {
        observation.stderr = stderr;
    }
    Ok(observation)
}

/// The observation `observed` of `scene`: a path to an OpenEXR file (its standard errors its `stderr`
/// channel), or an array with optional standard errors. The outer error is Python's (an argument of
/// the wrong type), the inner the core's.
pub fn read_observed<'py>(
    observed: &Bound<'py, PyAny>,
    stderr: Option<&Bound<'py, PyAny>>,
    scene: &Scene,
    selection: &Selection,
) -> PyResult<Result<Observation, ObservationError>> {
    let is_path =
        observed.is_instance_of::<pyo3::types::PyString>() || observed.hasattr("__fspath__")?;
    if is_path {
        if stderr.is_some_and(|s| !s.is_none()) {
            return Err(errors::input(
                "stderr: the standard errors of an EXR file are its `stderr` channel",
            ));
        }
        let path: PathBuf = observed.extract()?;
        return Ok(Observation::read_selected(&path, scene, selection));
    }
    let values: PyArrayLikeDyn<'py, f64, AllowTypeChange> = observed.extract()?;
    let stderr: Option<PyArrayLikeDyn<'py, f64, AllowTypeChange>> = match stderr {
        Some(s) if !s.is_none() => Some(s.extract()?),
        _ => None,
    };
    Ok(observation_of(
        values.as_array(),
        stderr.as_ref().map(|se| se.as_array()),
        scene,
        selection,
    ))
}

/// A mask from Python: an array of the image's shape (non-zero = fit) or a path to an OpenEXR or PNG
/// file (as the command line's `--mask`).
pub fn mask_of(mask: &Bound<'_, PyAny>) -> PyResult<Mask> {
    if mask.is_instance_of::<pyo3::types::PyString>() || mask.hasattr("__fspath__")? {
        let path: PathBuf = mask.extract()?;
        return Mask::read(&path).map_err(|e| errors::input(e.to_string()));
    }
    let a: PyArrayLikeDyn<'_, f64, AllowTypeChange> = mask.extract()?;
    let a = a.as_array();
    let [height, width] = a.shape() else {
        return Err(errors::input(format!(
            "mask has shape {}: expected (height, width)",
            errors::shape(a.shape())
        )));
    };
    Ok(Mask {
        name: "mask".into(),
        width: *width,
        height: *height,
        fit: a.iter().map(|&v| v != 0.0).collect(),
    })
}
