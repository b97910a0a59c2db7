//! `fit`: estimate `(sigma_a, sigma_s)` from an observed image (the command line's `sssfit fit`).

use crate::convert;
use crate::errors::{self, parse};
use crate::forward::integrator_config;
use crate::scene::PyScene;
use numpy::ndarray::{ArrayViewD, Axis};
use numpy::{AllowTypeChange, PyArrayLikeDyn};
use pyo3::prelude::*;
use sssfit::fit::{
    FitError, FitModel, FitOptions, Method, Observation, ObservedChannel, PathFitOptions,
    PathStart, fit as core_fit,
};
use sssfit::image::{ExrImage, channel};
use sssfit::scene::Scene;
use std::path::PathBuf;
use std::time::Duration;

/// The extra starts of `multistart`: the command line's `--multistart`, four corners of the paper's
/// range (sigma_a 1e-3..0.1, sigma_s 0.1..3).
const CORNERS: [[f64; 2]; 4] = [[0.001, 0.1], [0.001, 3.0], [0.1, 0.1], [0.1, 3.0]];

/// The exception of a fit's error, as the command line's exit codes: divergence is a failure of the
/// computation, everything else bad input.
fn error(e: FitError) -> PyErr {
    match e {
        FitError::Diverged { .. } => errors::failure(e),
        _ => errors::input(e),
    }
}

/// An observation from arrays: `values` of shape `(height, width)` (one channel) or
/// `(height, width, 3)` (R, G, B), and optional standard errors `(height, width)`.
///
/// The core's checks see the observation as the command line reads it from an EXR file (32-bit
/// channels), so that the messages are the same; the fit then uses the arrays' own 64-bit values.
fn observation_of(
    values: ArrayViewD<'_, f64>,
    stderr: Option<ArrayViewD<'_, f64>>,
    scene: &Scene,
    ignore_nonfinite: bool,
) -> Result<Observation, FitError> {
    let bad = |m: String| FitError::Observation(m);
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
        [one] => ExrImage::grey(width, height, f32s(one), stderr.as_deref().map(f32s)),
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
            }
        }
        _ => unreachable!("one or three channels"),
    };
    // 1. The core's checks and choice of fitted pixels, as for the command line's EXR file.
    let mut observation = Observation::from_exr(&exr, "observed", scene, ignore_nonfinite)?;
    // 2. The 64-bit values: one channel when the three are equal, else R, G and B.
    observation.channels = match rgb.as_slice() {
        [one] => vec![ObservedChannel {
            name: observation.channels[0].name.clone(),
            values: one.clone(),
        }],
        [r, g, b] if r == g && g == b => vec![ObservedChannel {
            name: "R,G,B".into(),
            values: r.clone(),
        }],
        _ => [channel::R, channel::G, channel::B]
            .iter()
            .zip(rgb)
            .map(|(name, values)| ObservedChannel {
                name: name.to_string(),
                values,
            })
            .collect(),
    };
    if stderr.is_some() {
        observation.stderr = stderr;
    }
    Ok(observation)
}

/// The path model's settings (`model="path"`), checked as the command line checks them.
#[allow(clippy::too_many_arguments)]
fn path_options(
    spp: i64,
    batches: i64,
    seed: u64,
    time_limit: Option<f64>,
    max_memory: f64,
    start: &str,
    progress: bool,
) -> PyResult<PathFitOptions> {
    let time_limit = match time_limit {
        None => None,
        Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t)),
        Some(t) => {
            return Err(errors::input(format!(
                "time_limit = {t}: must be a positive number of seconds"
            )));
        }
    };
    if !(max_memory.is_finite() && max_memory > 0.0) {
        return Err(errors::input(format!(
            "max_memory = {max_memory}: must be a positive number of GB"
        )));
    }
    if batches < 2 || spp <= 0 || spp % batches != 0 {
        return Err(errors::input(format!(
            "spp = {spp} with batches = {batches}: the samples per pixel must be a positive multiple of the batches, and there must be at least 2 batches"
        )));
    }
    let start = match start {
        "directional" => PathStart::Directional,
        "init" => PathStart::Init,
        other => {
            return Err(errors::input(format!(
                "start = {other:?}: expected `directional` or `init`"
            )));
        }
    };
    Ok(PathFitOptions {
        spp: spp as u64,
        batches: batches as u64,
        seed,
        time_limit,
        max_bytes: (max_memory * 1e9) as usize,
        start,
        show_progress: progress,
        ..PathFitOptions::default()
    })
}

/// Fit `model` (`"directional"`, `"dipole"` or `"path"`) to the image `observed` of `scene`: a path to
/// an OpenEXR file (as the command line's `--observed`), or an array of shape `(height, width)` or
/// `(height, width, 3)` with optional standard errors `stderr` (which weight the pixels unless
/// `weighted=False`). `tolerance` is the quadrature's error control (`--tolerance`: met at every
/// reference the fit re-centres on and checked at the optimum; the report gives the tolerance and the
/// worst estimated error) instead of the fixed rule of `samples` points. `spp`, `batches`,
/// `time_limit`, `max_memory` (GB) and `start` are the path model's settings. Returns the report, the
/// JSON object of `sssfit fit --report`, as a dict.
#[pyfunction]
#[pyo3(signature = (scene, model, observed, *, stderr = None, method = "lm", init = None, multistart = false, extra_starts = None, integrator = "quadrature", samples = None, tolerance = None, seed = 1, max_iterations = 200, ignore_nonfinite = false, weighted = true, spp = 1024, batches = 16, time_limit = None, max_memory = 2.0, start = "directional", progress = false))]
#[allow(clippy::too_many_arguments)]
pub fn fit<'py>(
    py: Python<'py>,
    scene: PyScene,
    model: &str,
    observed: &Bound<'py, PyAny>,
    stderr: Option<PyArrayLikeDyn<'py, f64, AllowTypeChange>>,
    method: &str,
    init: Option<(f64, f64)>,
    multistart: bool,
    extra_starts: Option<Vec<(f64, f64)>>,
    integrator: &str,
    samples: Option<i64>,
    tolerance: Option<f64>,
    seed: i64,
    max_iterations: i64,
    ignore_nonfinite: bool,
    weighted: bool,
    spp: i64,
    batches: i64,
    time_limit: Option<f64>,
    max_memory: f64,
    start: &str,
    progress: bool,
) -> PyResult<Bound<'py, PyAny>> {
    // 1. Every input, before any work.
    let model: FitModel = parse(model)?;
    let method: Method = parse(method)?;
    let s = scene.scene;
    let is_path =
        observed.is_instance_of::<pyo3::types::PyString>() || observed.hasattr("__fspath__")?;
    let observation = if is_path {
        if stderr.is_some() {
            return Err(errors::input(
                "stderr: the standard errors of an EXR file are its `stderr` channel",
            ));
        }
        let path: PathBuf = observed.extract()?;
        Observation::read(&path, &s, ignore_nonfinite).map_err(error)?
    } else {
        let values: PyArrayLikeDyn<'py, f64, AllowTypeChange> = observed.extract()?;
        observation_of(
            values.as_array(),
            stderr.as_ref().map(|se| se.as_array()),
            &s,
            ignore_nonfinite,
        )
        .map_err(error)?
    };
    let mut starts: Vec<[f64; 2]> = extra_starts
        .unwrap_or_default()
        .into_iter()
        .map(|(a, b)| [a, b])
        .collect();
    if multistart {
        starts.extend(CORNERS);
    }
    let integrator = integrator_config(integrator, samples, tolerance, seed)?;
    let path = path_options(
        spp,
        batches,
        integrator.seed,
        time_limit,
        max_memory,
        start,
        progress,
    )?;
    let options = FitOptions {
        method,
        init: init.map_or(sssfit::fit::DEFAULT_INIT, |(a, b)| [a, b]),
        extra_starts: starts,
        integrator,
        max_iterations: errors::count("max_iterations", max_iterations)? as usize,
        ignore_nonfinite,
        weighted,
        path,
        ..FitOptions::default()
    };
    // 2. The fit, without the GIL.
    let report = py
        .detach(|| core_fit(&s, model, &observation, &options).map(|(report, _)| report))
        .map_err(error)?;
    // 3. The report, as the command line's JSON.
    convert::to_py(py, &report)
}
