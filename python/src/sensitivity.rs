//! `sensitivity`, `sensitivity_sweep`, `sensitivity_set` and `design`: the Fisher information of images
//! and the Cramer-Rao bounds of the coefficients (the command line's `sssfit sensitivity` and `sssfit
//! design`).

use crate::convert;
use crate::errors::{self, parse};
use crate::forward::integrator_config;
use crate::scene::PyScene;
use pyo3::prelude::*;
use sssfit::forward::{IntegratorConfig, IntegratorKind};
use sssfit::models::BssrdfKind;
use sssfit::sensitivity::{
    Candidate, DesignSearch, analyse, analyse_set, design_report, design_search, joint_sets, sweep,
};

/// The sensitivity of the image of `scene` under `model` to the coefficients at
/// `(sigma_a, sigma_s)`, for a pixel noise of `noise` times the image maximum: a dict with the
/// `fisher` information (row-major, for `(sigma_a, sigma_s)`), the Cramer-Rao bounds `crb_sigma_a`,
/// `crb_sigma_s` and `relative_crb`, the `correlation` and the log-space `condition_number` (the
/// objects of `sensitivity.json`). The images and Jacobians are the quadrature's fixed rule of `samples`
/// points, or with `tolerance` its error control (as `sssfit sensitivity --tolerance`).
#[pyfunction]
#[pyo3(signature = (scene, model, sigma_a, sigma_s, *, noise = 0.01, integrator = "quadrature", samples = None, tolerance = None, seed = 1, exposure = "known"))]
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
    exposure: &str,
) -> PyResult<Bound<'py, PyAny>> {
    crate::errors::kernel()?;
    let model: BssrdfKind = parse(model)?;
    let material = scene.material(sigma_a, sigma_s)?;
    let config = integrator_config(integrator, samples, tolerance, seed)?;
    let free = exposure_free(exposure)?;
    let s = scene.scene;
    let row = py
        .detach(|| analyse(&s, model, &material, noise, config, free))
        .map_err(errors::core)?;
    convert::to_py(py, &row)
}

/// Whether `exposure` (`"known"` or `"free"`) asks for the exposure to be estimated.
fn exposure_free(exposure: &str) -> PyResult<bool> {
    match exposure {
        "known" => Ok(false),
        "free" => Ok(true),
        other => Err(errors::input(format!(
            "exposure = {other:?}: expected \"known\" or \"free\""
        ))),
    }
}

/// The quadrature's settings of the sensitivity commands: `samples` or `tolerance`.
fn quadrature(samples: Option<i64>, tolerance: Option<f64>) -> PyResult<IntegratorConfig> {
    integrator_config(IntegratorKind::Quadrature.name(), samples, tolerance, 1)
}

/// The command line's `sssfit sensitivity`: the bounds of both models at every radius of the paper's
/// scene (`radii`, mm), at `(sigma_a, sigma_s)` and a pixel noise of `noise` times each image's
/// maximum: a dict with `rows`, the objects of `sensitivity.json` (radius by radius, both models), and
/// with `joint=True`, `joint`, those of `sensitivity_joint.json` (all the radii as one measurement, per
/// model; else None).
#[pyfunction]
#[pyo3(signature = (radii = vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0], sigma_a = 0.01, sigma_s = 0.3, *, noise = 0.01, joint = false, samples = None, tolerance = None, exposure = "known"))]
#[allow(clippy::too_many_arguments)]
pub fn sensitivity_sweep<'py>(
    py: Python<'py>,
    radii: Vec<f64>,
    sigma_a: f64,
    sigma_s: f64,
    noise: f64,
    joint: bool,
    samples: Option<i64>,
    tolerance: Option<f64>,
    exposure: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let config = quadrature(samples, tolerance)?;
    let free = exposure_free(exposure)?;
    let (rows, sets) = py
        .detach(|| {
            let rows = sweep(
                &radii,
                &BssrdfKind::ALL,
                [sigma_a, sigma_s],
                noise,
                config,
                free,
                || {},
            )?;
            let sets = joint.then(|| joint_sets(&rows, noise)).transpose()?;
            Ok::<_, sssfit::sensitivity::SensitivityError>((rows, sets))
        })
        .map_err(errors::core)?;
    convert::to_py(py, &serde_json::json!({ "rows": rows, "joint": sets }))
}

/// The labels of `n` scenes: those given (one per scene), else `what 1`, `what 2`, ...
fn labels_of(given: Option<Vec<String>>, n: usize, what: &str) -> PyResult<Vec<String>> {
    match given {
        Some(l) if l.len() != n => Err(errors::input(format!(
            "labels: {} labels for {n} scenes",
            l.len()
        ))),
        Some(l) => Ok(l),
        None => Ok((1..=n).map(|k| format!("{what} {k}")).collect()),
    }
}

/// The bounds of a set of images of one material (several radii, views or light directions) as one
/// measurement: the images' noises are independent, so their Fisher information adds. `scenes` are the
/// images' scenes (`labels` names them, by default `image 1`, `image 2`, ...), each with a pixel noise of
/// `noise` times its own maximum; the dict is an object of `sensitivity_joint.json`.
#[pyfunction]
#[pyo3(signature = (scenes, model, sigma_a, sigma_s, *, noise = 0.01, labels = None, samples = None, tolerance = None, exposure = "known"))]
#[allow(clippy::too_many_arguments)]
pub fn sensitivity_set<'py>(
    py: Python<'py>,
    scenes: Vec<PyScene>,
    model: &str,
    sigma_a: f64,
    sigma_s: f64,
    noise: f64,
    labels: Option<Vec<String>>,
    samples: Option<i64>,
    tolerance: Option<f64>,
    exposure: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let model: BssrdfKind = parse(model)?;
    let config = quadrature(samples, tolerance)?;
    let free = exposure_free(exposure)?;
    let labels = labels_of(labels, scenes.len(), "image")?;
    let candidates = scenes
        .into_iter()
        .zip(labels)
        .map(|(s, label)| Candidate::new(label, s.scene))
        .collect::<Result<Vec<_>, _>>()
        .map_err(errors::core)?;
    let set = py
        .detach(|| analyse_set(&candidates, model, [sigma_a, sigma_s], noise, config, free))
        .map_err(errors::core)?;
    convert::to_py(py, &set)
}

/// The command line's `sssfit design`: which images to take. The candidates are the paper's scene at
/// every radius of `radii` (mm) at `size` x `size` pixels, then `scenes` (other views or light
/// directions, named by `labels`, by default `scene 1`, ...); every set of `sizes` candidates is ranked
/// by the worst relative Cramer-Rao bound over the materials (every pair of `sigma_a` and `sigma_s`),
/// at a pixel noise of `noise` times each image's maximum, with the `model`'s Jacobian from the
/// quadrature's fixed rule of `samples` points. Returns the object of `design.json`: `model`,
/// `noise_fraction`, `materials`, `candidates` and `designs`, best first.
#[pyfunction]
#[pyo3(signature = (radii = vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0], scenes = Vec::new(), *, labels = None, size = 128, sizes = vec![1, 2, 3], sigma_a = vec![0.001, 0.01], sigma_s = vec![0.3], noise = 0.01, model = "directional", samples = 256, exposure = "known"))]
#[allow(clippy::too_many_arguments)]
pub fn design<'py>(
    py: Python<'py>,
    radii: Vec<f64>,
    scenes: Vec<PyScene>,
    labels: Option<Vec<String>>,
    size: i64,
    sizes: Vec<i64>,
    sigma_a: Vec<f64>,
    sigma_s: Vec<f64>,
    noise: f64,
    model: &str,
    samples: i64,
    exposure: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let model: BssrdfKind = parse(model)?;
    let free = exposure_free(exposure)?;
    let size = errors::count("size", size)? as usize;
    let mut candidates = radii
        .iter()
        .map(|&r| Candidate::paper(r, size))
        .collect::<Result<Vec<_>, _>>()
        .map_err(errors::core)?;
    let labels = labels_of(labels, scenes.len(), "scene")?;
    for (s, label) in scenes.into_iter().zip(labels) {
        candidates.push(Candidate::new(label, s.scene).map_err(errors::core)?);
    }
    let sizes = sizes
        .into_iter()
        .map(|k| errors::count("sizes", k).map(|k| k as usize))
        .collect::<PyResult<Vec<_>>>()?;
    let materials: Vec<[f64; 2]> = sigma_a
        .iter()
        .flat_map(|&a| sigma_s.iter().map(move |&s| [a, s]))
        .collect();
    let samples = errors::count("samples", samples)? as usize;
    let search = DesignSearch::new(candidates, sizes, materials, noise, model, samples, free)
        .map_err(errors::core)?;
    let designs = py
        .detach(|| design_search(&search, || {}))
        .map_err(errors::core)?;
    convert::to_py(py, &design_report(&search, &designs))
}
