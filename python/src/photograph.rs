//! `photograph`: an image of radiance made into a photograph by the synthetic camera (the command
//! line's `sssfit photograph`).

use crate::errors;
use numpy::ndarray::{ArrayD, Axis, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayDyn, PyArrayLikeDyn};
use pyo3::prelude::*;
use sssfit::camera::Camera;

/// The photograph of `radiance` (an array `(height, width)` or `(height, width, 3)`, such as `render`'s
/// or `predict`'s `value`) by the synthetic camera: `exposure` (image units per unit of radiance), the
/// `black_level`, shot noise of variance `shot` per unit of signal, read noise of standard deviation
/// `read_noise`, clipping at `white_level` and quantisation to `2**bits` levels up to it, every pixel
/// and channel its own seeded stream (`seed`). Returns an array of the same shape.
#[pyfunction]
#[pyo3(signature = (radiance, *, exposure = 1.0, black_level = 0.0, shot = 0.0, read_noise = 0.0, white_level = None, bits = None, seed = 1))]
#[allow(clippy::too_many_arguments)]
pub fn photograph<'py>(
    py: Python<'py>,
    radiance: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    exposure: f64,
    black_level: f64,
    shot: f64,
    read_noise: f64,
    white_level: Option<f64>,
    bits: Option<u32>,
    seed: i64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let camera = Camera {
        exposure,
        black_level,
        shot,
        read_noise,
        white_level,
        bits,
        seed: errors::count("seed", seed)?,
    };
    camera.validate().map_err(errors::core)?;
    let a = radiance.as_array();
    let shape = a.shape().to_vec();
    let channels: Vec<Vec<f64>> = match shape.as_slice() {
        [_, _] => vec![a.iter().copied().collect()],
        [_, _, 3] => (0..3)
            .map(|c| a.index_axis(Axis(2), c).iter().copied().collect())
            .collect(),
        _ => {
            return Err(errors::input(format!(
                "radiance has shape {}: expected (height, width) or (height, width, 3)",
                errors::shape(&shape)
            )));
        }
    };
    let photos: Vec<Vec<f64>> = py.detach(|| {
        channels
            .iter()
            .enumerate()
            .map(|(c, v)| camera.photograph(v, c as u64).values)
            .collect()
    });
    let (h, w) = (shape[0], shape[1]);
    let out = ArrayD::from_shape_fn(IxDyn(&shape), |ix| {
        let c = if shape.len() == 3 { ix[2] } else { 0 };
        photos[c][ix[0] * w + ix[1]]
    });
    let _ = h;
    Ok(out.into_pyarray(py))
}
