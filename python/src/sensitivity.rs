//! `sensitivity`: the Fisher information of an image and the Cramer-Rao bounds of the coefficients
//! (one row of the command line's `sssfit sensitivity`).

use crate::convert;
use crate::errors::{self, parse};
use crate::forward::integrator_config;
use crate::scene::PyScene;
use pyo3::prelude::*;
use sssfit::models::ModelKind;
use sssfit::sensitivity::analyse;

/// The sensitivity of the image of `scene` under `model` to the coefficients at
/// `(sigma_a, sigma_s)`, for a pixel noise of `noise` times the image maximum: a dict with the
/// `fisher` information (row-major, for `(sigma_a, sigma_s)`), the Cramer-Rao bounds `crb_sigma_a`,
/// `crb_sigma_s` and `relative_crb`, the `correlation` and the log-space `condition_number` (the
/// objects of `sensitivity.json`). The images and Jacobians are the quadrature's fixed rule of `samples`
/// points, or with `tolerance` its error control (as `sssfit sensitivity --tolerance`).
#[pyfunction]
#[pyo3(signature = (scene, model, sigma_a, sigma_s, *, noise = 0.01, integrator = "quadrature", samples = None, tolerance = None, seed = 1))]
#[allow(clippy::too_many_arguments)]
pub fn sensitivity<'py>(
    py: Python<'py>,
    scene: PyScene,
    model: &str,
    sigma_a: f64,
    sigma_s: f64,
    noise: f64,
    integrator: &str,
    samples: Option<i64>,
    tolerance: Option<f64>,
    seed: i64,
) -> PyResult<Bound<'py, PyAny>> {
    let model: ModelKind = parse(model)?;
    let material = scene.material(sigma_a, sigma_s)?;
    let config = integrator_config(integrator, samples, tolerance, seed)?;
    let s = scene.scene;
    let row = py
        .detach(|| analyse(&s, model, &material, noise, config))
        .map_err(errors::input)?;
    convert::to_py(py, &row)
}
