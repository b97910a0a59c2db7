//! `fit` and `fit_joint`: estimate `(sigma_a, sigma_s)` from an observed image, or from several images
//! of one material at once (the command line's `sssfit fit`, with one `--observed` or several).

use crate::convert;
use crate::errors::{self, parse};
use crate::scene::{PyScene, image_array};
use numpy::ndarray::{Array3, ArrayViewD, Axis};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLikeDyn};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use sssfit::fit::{
    CORNERS, DEFAULT_INIT, FitError, FitOptions, FitReport, JointObservation, Method, Observation,
    ObservationError, ObservedChannel, PathFitOptions, PathStart, Predictions,
    fit_joint as core_fit_joint,
};
use sssfit::forward::IntegratorConfig;
use sssfit::image::{ExrImage, Image, channel};
use sssfit::image_model::ModelKind;
use sssfit::scene::Scene;
use sssfit::setting::{Front, Key, Message, gigabytes, time_limit};
use std::path::PathBuf;

/// The exception of a fit's error, as the command line's exit codes: divergence is a failure of the
/// computation, everything else bad input (in Python's words).
fn error(e: FitError) -> PyErr {
    match e {
        FitError::Diverged { .. } => errors::failure(e),
        _ => errors::core(e),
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
            }
        }
        // One channel (the shapes above give one or three).
        _ => ExrImage::grey(width, height, f32s(&rgb[0]), stderr.as_deref().map(f32s)),
    };
    // 1. The core's checks and choice of fitted pixels, as for the command line's EXR file.
    let mut observation = Observation::from_exr(&exr, "observed", scene, ignore_nonfinite)?;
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
fn read_observed<'py>(
    observed: &Bound<'py, PyAny>,
    stderr: Option<&Bound<'py, PyAny>>,
    scene: &Scene,
    ignore_nonfinite: bool,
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
        return Ok(Observation::read(&path, scene, ignore_nonfinite));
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
        ignore_nonfinite,
    ))
}

/// The settings of a fit from Python's keyword arguments, each checked by the core's option type, with
/// the messages in Python's words.
#[derive(Debug, Clone)]
struct Settings {
    method: String,
    init: Option<(f64, f64)>,
    multistart: bool,
    extra_starts: Option<Vec<(f64, f64)>>,
    integrator: String,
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
    start: String,
    progress: bool,
}

impl Settings {
    /// The core's options, checked.
    fn options(&self) -> PyResult<FitOptions> {
        let method: Method = parse(&self.method)?;
        let samples = self
            .samples
            .map(|n| errors::count("samples", n).map(|n| n as usize))
            .transpose()?;
        let seed = errors::count("seed", self.seed)?;
        let integrator =
            IntegratorConfig::chosen(parse(&self.integrator)?, samples, self.tolerance, seed)
                .map_err(errors::core)?;
        let start: PathStart = self
            .start
            .parse()
            .map_err(|e: String| errors::input(format!("start = {:?}: {e}", self.start)))?;
        let path = PathFitOptions {
            spp: errors::count("spp", self.spp)?,
            batches: errors::count("batches", self.batches)?,
            seed,
            time_limit: time_limit(Key("time_limit"), self.time_limit).map_err(errors::core)?,
            max_bytes: gigabytes(Key("max_memory"), self.max_memory).map_err(errors::core)?,
            start,
            show_progress: self.progress,
            ..PathFitOptions::default()
        };
        path.validate().map_err(errors::core)?;
        let mut extra_starts: Vec<[f64; 2]> = self
            .extra_starts
            .clone()
            .unwrap_or_default()
            .into_iter()
            .map(|(a, b)| [a, b])
            .collect();
        if self.multistart {
            extra_starts.extend(CORNERS);
        }
        Ok(FitOptions {
            method,
            init: self.init.map_or(DEFAULT_INIT, |(a, b)| [a, b]),
            extra_starts,
            integrator,
            max_iterations: errors::count("max_iterations", self.max_iterations)? as usize,
            ignore_nonfinite: self.ignore_nonfinite,
            weighted: self.weighted,
            path,
            ..FitOptions::default()
        })
    }
}

/// The predicted images of one observation as one array: `(height, width)` for one channel, or
/// `(height, width, 3)` for R, G and B.
fn prediction_array<'py>(py: Python<'py>, images: Vec<Image>) -> Bound<'py, PyAny> {
    match images.as_slice() {
        [one] => image_array(py, (one.height, one.width), one.values.clone()).into_any(),
        _ => {
            let (h, w) = (images[0].height, images[0].width);
            let mut a = Array3::<f64>::zeros((h, w, images.len()));
            for (c, image) in images.iter().enumerate() {
                for (k, v) in image.values.iter().enumerate() {
                    a[(k / w, k % w, c)] = *v;
                }
            }
            a.into_pyarray(py).into_any()
        }
    }
}

/// The report as the command line's JSON, as a dict; with `prediction`, the predicted images under
/// `prediction` (one observation) or `predictions` (a list, one per observation).
fn report_dict<'py>(
    py: Python<'py>,
    report: &FitReport,
    predictions: Option<(Predictions, bool)>,
) -> PyResult<Bound<'py, PyAny>> {
    let d = convert::to_py(py, report)?;
    if let Some((predictions, joint)) = predictions {
        let dict = d.cast::<PyDict>()?;
        let mut arrays: Vec<Bound<'py, PyAny>> = py
            .detach(|| predictions.all())
            .into_iter()
            .map(|images| prediction_array(py, images))
            .collect();
        match joint {
            false => dict.set_item("prediction", arrays.remove(0))?,
            true => dict.set_item("predictions", PyList::new(py, arrays)?)?,
        }
    }
    Ok(d)
}

/// Run a fit of `observations` with `model`, without the GIL; the report as a dict.
fn run<'py>(
    py: Python<'py>,
    observations: Vec<JointObservation>,
    model: &str,
    settings: &Settings,
    prediction: bool,
    joint: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let model: ModelKind = parse(model)?;
    let options = settings.options()?;
    let (report, predictions) = py
        .detach(|| core_fit_joint(&observations, model, &options))
        .map_err(error)?;
    report_dict(py, &report, prediction.then_some((predictions, joint)))
}

/// Fit `model` (`"directional"`, `"dipole"` or `"path"`) to the image `observed` of `scene`: a path to
/// an OpenEXR file (as the command line's `--observed`), or an array of shape `(height, width)` or
/// `(height, width, 3)` with optional standard errors `stderr` (which weight the pixels unless
/// `weighted=False`). `tolerance` is the quadrature's error control (`--tolerance`: met at every
/// reference the fit re-centres on and checked at the optimum; the report gives the tolerance and the
/// worst estimated error) instead of the fixed rule of `samples` points. `spp`, `batches`,
/// `time_limit`, `max_memory` (GB) and `start` are the path model's settings. Returns the report, the
/// JSON object of `sssfit fit --report`, as a dict; with `prediction=True` it also holds the image
/// predicted at the estimate, `prediction` (as `--prediction`: `(height, width)`, or
/// `(height, width, 3)` for R, G and B).
#[pyfunction]
#[pyo3(signature = (scene, model, observed, *, stderr = None, method = "lm", init = None, multistart = false, extra_starts = None, integrator = "quadrature", samples = None, tolerance = None, seed = 1, max_iterations = 200, ignore_nonfinite = false, weighted = true, spp = 1024, batches = 16, time_limit = None, max_memory = 2.0, start = "directional", progress = false, prediction = false))]
#[allow(clippy::too_many_arguments)]
pub fn fit<'py>(
    py: Python<'py>,
    scene: PyScene,
    model: &str,
    observed: &Bound<'py, PyAny>,
    stderr: Option<&Bound<'py, PyAny>>,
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
    prediction: bool,
) -> PyResult<Bound<'py, PyAny>> {
    // 1. Every input, before any work: the model and settings first, as the command line.
    let settings = Settings {
        method: method.to_string(),
        init,
        multistart,
        extra_starts,
        integrator: integrator.to_string(),
        samples,
        tolerance,
        seed,
        max_iterations,
        ignore_nonfinite,
        weighted,
        spp,
        batches,
        time_limit,
        max_memory,
        start: start.to_string(),
        progress,
    };
    parse::<ModelKind>(model)?;
    let s = scene.scene;
    let observation =
        read_observed(observed, stderr, &s, ignore_nonfinite)?.map_err(|e| error(e.into()))?;
    let one = JointObservation::new("observed", s, observation);
    // 2. The fit, and its report.
    run(py, vec![one], model, &settings, prediction, false)
}

/// One observation of `fit_joint`: `(scene, observed)`, `(scene, observed, stderr)`, or a dict with
/// the keys `scene`, `observed`, and optionally `stderr` and `name`; its name by default the file's, or
/// `observation k` (from 1).
fn joint_observation<'py>(
    item: &Bound<'py, PyAny>,
    k: usize,
    ignore_nonfinite: bool,
) -> PyResult<JointObservation> {
    let (scene, observed, stderr, name): (
        PyScene,
        Bound<'py, PyAny>,
        Option<Bound<'py, PyAny>>,
        Option<String>,
    ) = if let Ok(d) = item.cast::<PyDict>() {
        let get = |key: &str| d.get_item(key);
        let scene =
            get("scene")?.ok_or_else(|| errors::input(format!("observations[{k}]: no `scene`")))?;
        let observed = get("observed")?
            .ok_or_else(|| errors::input(format!("observations[{k}]: no `observed`")))?;
        let name = match get("name")? {
            Some(n) => Some(n.extract()?),
            None => None,
        };
        (scene.extract()?, observed, get("stderr")?, name)
    } else if let Ok(t) = item.cast::<PyTuple>() {
        match t.len() {
            2 => (t.get_item(0)?.extract()?, t.get_item(1)?, None, None),
            3 => (
                t.get_item(0)?.extract()?,
                t.get_item(1)?,
                Some(t.get_item(2)?),
                None,
            ),
            n => {
                return Err(errors::input(format!(
                    "observations[{k}] has {n} items: expected (scene, observed) or (scene, observed, stderr)"
                )));
            }
        }
    } else {
        return Err(errors::input(format!(
            "observations[{k}]: expected a tuple (scene, observed[, stderr]) or a dict"
        )));
    };
    let is_path =
        observed.is_instance_of::<pyo3::types::PyString>() || observed.hasattr("__fspath__")?;
    let name = match (name, is_path) {
        (Some(n), _) => n,
        (None, true) => {
            let path: PathBuf = observed.extract()?;
            path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        }
        (None, false) => format!("observation {}", k + 1),
    };
    let observation = read_observed(&observed, stderr.as_ref(), &scene.scene, ignore_nonfinite)?
        .map_err(|e| {
            errors::input(format!(
                "observation {} (`{name}`): {}",
                k + 1,
                e.message(Front::Python)
            ))
        })?;
    Ok(JointObservation::new(name, scene.scene, observation))
}

/// The joint fit of one `(sigma_a, sigma_s)` per channel to several observations of one material
/// (the command line's repeated `--scene S --observed O`, or `--manifest`): `observations` is a list of
/// `(scene, observed)` or `(scene, observed, stderr)` tuples, or of dicts with the keys `scene`,
/// `observed` and optionally `stderr` and `name`; every other argument is `fit`'s, the path model
/// included (one record per image). Returns the report as a dict, with each observation's share in
/// every channel (`channels[i]["observations"]`) and the list of observations; with
/// `prediction=True`, the images predicted at the estimate, `predictions` (one per observation).
#[pyfunction]
#[pyo3(signature = (observations, model, *, method = "lm", init = None, multistart = false, extra_starts = None, integrator = "quadrature", samples = None, tolerance = None, seed = 1, max_iterations = 200, ignore_nonfinite = false, weighted = true, spp = 1024, batches = 16, time_limit = None, max_memory = 2.0, start = "directional", progress = false, prediction = false))]
#[allow(clippy::too_many_arguments)]
pub fn fit_joint<'py>(
    py: Python<'py>,
    observations: &Bound<'py, PyAny>,
    model: &str,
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
    prediction: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let settings = Settings {
        method: method.to_string(),
        init,
        multistart,
        extra_starts,
        integrator: integrator.to_string(),
        samples,
        tolerance,
        seed,
        max_iterations,
        ignore_nonfinite,
        weighted,
        spp,
        batches,
        time_limit,
        max_memory,
        start: start.to_string(),
        progress,
    };
    parse::<ModelKind>(model)?;
    let items: Vec<Bound<'py, PyAny>> = observations.try_iter()?.collect::<PyResult<_>>()?;
    if items.is_empty() {
        return Err(errors::input(
            "observations: give at least one (scene, observed) pair",
        ));
    }
    let observations = items
        .iter()
        .enumerate()
        .map(|(k, item)| joint_observation(item, k, ignore_nonfinite))
        .collect::<PyResult<Vec<_>>>()?;
    run(py, observations, model, &settings, prediction, true)
}
