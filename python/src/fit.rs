//! `fit` and `fit_joint`: estimate `(sigma_a, sigma_s)` from an observed image, or from several images
//! of one material at once (the command line's `sssfit fit`, with one `--observed` or several).

use crate::convert;
use crate::errors::{self, parse};
use crate::observed::{mask_of, read_observed};
use crate::scene::{PyScene, image_array};
use numpy::IntoPyArray;
use numpy::ndarray::Array3;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use sssfit::fit::{
    CORNERS, DEFAULT_INIT, Exposure, FitError, FitOptions, FitReport, JointObservation, Mask,
    Method, NoiseModel, Offset, PathFitOptions, PathStart, Predictions, Selection,
    fit_joint as core_fit_joint,
};
use sssfit::forward::IntegratorConfig;
use sssfit::image::Image;
use sssfit::image_model::ModelKind;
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
    weights: String,
    spp: i64,
    batches: i64,
    time_limit: Option<f64>,
    max_memory: f64,
    model_noise_share: f64,
    start: String,
    progress: bool,
    /// The exposure, offset and noise model as the command line spells them (`free`, `2.5`, `A,B`).
    exposure: String,
    offset: String,
    noise: String,
    saturation: Option<f64>,
}

/// A camera setting given as a number or a word (`exposure=2.5`, `exposure="free"`), as the command
/// line's text.
fn setting_text(value: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(s) = value.extract::<String>() {
        return Ok(s);
    }
    if let Ok((a, b)) = value.extract::<(f64, f64)>() {
        return Ok(format!("{a},{b}"));
    }
    Ok(value.extract::<f64>()?.to_string())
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
            model_noise_share: self.model_noise_share,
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
            weighting: self
                .weights
                .parse()
                .map_err(|e: String| errors::input(format!("weights = {:?}: {e}", self.weights)))?,
            path,
            exposure: self.exposure.parse::<Exposure>().map_err(errors::core)?,
            offset: self.offset()?,
            noise: self.noise.parse::<NoiseModel>().map_err(errors::core)?,
            ..FitOptions::default()
        })
    }

    fn offset(&self) -> PyResult<Offset> {
        self.offset.parse::<Offset>().map_err(errors::core)
    }

    /// The pixels of every observation: the sphere's (and the background's where the offset is
    /// estimated), less those of `mask` and the saturated ones.
    fn selection(&self, mask: Option<Mask>) -> PyResult<Selection> {
        if let Some(level) = self.saturation
            && !level.is_finite()
        {
            return Err(errors::input(format!(
                "saturation = {level}: must be a finite number"
            )));
        }
        Ok(Selection {
            ignore_nonfinite: self.ignore_nonfinite,
            mask,
            saturation: self.saturation,
            background: self.offset()?.is_estimated(),
            ..Selection::default()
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
/// `weighted=False`; `weights="pooled"`, the default, pools each pixel's variance from its neighbours
/// as `--weights`). `tolerance` is the quadrature's error control (`--tolerance`: met at every
/// reference the fit re-centres on and checked at the optimum; the report gives the tolerance and the
/// worst estimated error) instead of the fixed rule of `samples` points. `spp`, `batches`,
/// `time_limit`, `max_memory` (GB), `model_noise_share` (`--model-noise-share`) and `start` are the
/// path model's settings. A photograph:
/// `exposure` (a number, known; `"free"`, estimated) and `offset` (the black level, likewise), `noise`
/// (the noise model of an image without standard errors: `"estimate"`, the default, or `(a, b)`
/// of `var = a signal + b`), `mask` (an array of the image's shape, non-zero = fit, or an EXR or PNG file)
/// and `saturation` (pixels at or above it in any channel, and their neighbours, left out). Returns the
/// report, the JSON object of `sssfit fit --report`, as a dict; with `prediction=True` it also holds
/// the image predicted at the estimate, `prediction` (as `--prediction`: `(height, width)`, or
/// `(height, width, 3)` for R, G and B).
#[pyfunction]
#[pyo3(signature = (scene, model, observed, *, stderr = None, method = "lm", init = None, multistart = false, extra_starts = None, integrator = "quadrature", samples = None, tolerance = None, seed = 1, max_iterations = 200, ignore_nonfinite = false, weighted = true, weights = "pooled", spp = 1024, batches = 16, time_limit = None, max_memory = 2.0, model_noise_share = 0.5, start = "directional", progress = false, prediction = false, exposure = None, offset = None, noise = None, mask = None, saturation = None))]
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
    weights: &str,
    spp: i64,
    batches: i64,
    time_limit: Option<f64>,
    max_memory: f64,
    model_noise_share: f64,
    start: &str,
    progress: bool,
    prediction: bool,
    exposure: Option<&Bound<'py, PyAny>>,
    offset: Option<&Bound<'py, PyAny>>,
    noise: Option<&Bound<'py, PyAny>>,
    mask: Option<&Bound<'py, PyAny>>,
    saturation: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    crate::errors::kernel()?;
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
        weights: weights.to_string(),
        spp,
        batches,
        time_limit,
        max_memory,
        model_noise_share,
        start: start.to_string(),
        progress,
        exposure: exposure.map_or(Ok("1".into()), setting_text)?,
        offset: offset.map_or(Ok("0".into()), setting_text)?,
        noise: noise.map_or(Ok("estimate".into()), setting_text)?,
        saturation,
    };
    parse::<ModelKind>(model)?;
    settings.options()?;
    let s = scene.scene;
    let selection = settings.selection(mask.map(mask_of).transpose()?)?;
    let observation =
        read_observed(observed, stderr, &s, &selection)?.map_err(|e| error(e.into()))?;
    // Named as the command line names it: its file's name, or `observed` for an array.
    let name = match observed.extract::<PathBuf>() {
        Ok(path) if !observed.hasattr("shape")? => path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        _ => "observed".to_string(),
    };
    let one = JointObservation::new(&name, s, observation);
    // 2. The fit, and its report.
    run(py, vec![one], model, &settings, prediction, false)
}

/// The parts of one observation of `fit_joint`: `(scene, observed)`, `(scene, observed, stderr)`, or a
/// dict with the keys `scene`, `observed`, and optionally `stderr`, `name`, `mask` and `exposure` (its
/// exposure relative to the others').
struct JointItem<'py> {
    scene: PyScene,
    observed: Bound<'py, PyAny>,
    stderr: Option<Bound<'py, PyAny>>,
    name: Option<String>,
    mask: Option<Bound<'py, PyAny>>,
    exposure: Option<f64>,
}

impl<'py> JointItem<'py> {
    fn of(item: &Bound<'py, PyAny>, k: usize) -> PyResult<Self> {
        if let Ok(d) = item.cast::<PyDict>() {
            let known = ["scene", "observed", "stderr", "name", "mask", "exposure"];
            if let Some(unknown) = d
                .keys()
                .iter()
                .filter_map(|key| key.extract::<String>().ok())
                .find(|key| !known.contains(&key.as_str()))
            {
                return Err(errors::input(format!(
                    "observations[{k}]: unknown key `{unknown}` (expected: {})",
                    known.join(", ")
                )));
            }
            let required = |key: &str| {
                d.get_item(key)?
                    .ok_or_else(|| errors::input(format!("observations[{k}]: no `{key}`")))
            };
            let optional = |key: &str| d.get_item(key).map(|v| v.filter(|v| !v.is_none()));
            return Ok(Self {
                scene: required("scene")?.extract()?,
                observed: required("observed")?,
                stderr: optional("stderr")?,
                name: optional("name")?.map(|n| n.extract()).transpose()?,
                mask: optional("mask")?,
                exposure: optional("exposure")?.map(|e| e.extract()).transpose()?,
            });
        }
        let Ok(t) = item.cast::<PyTuple>() else {
            return Err(errors::input(format!(
                "observations[{k}]: expected a tuple (scene, observed[, stderr]) or a dict"
            )));
        };
        if !(2..=3).contains(&t.len()) {
            return Err(errors::input(format!(
                "observations[{k}] has {} items: expected (scene, observed) or (scene, observed, stderr)",
                t.len()
            )));
        }
        Ok(Self {
            scene: t.get_item(0)?.extract()?,
            observed: t.get_item(1)?,
            stderr: (t.len() == 3).then(|| t.get_item(2)).transpose()?,
            name: None,
            mask: None,
            exposure: None,
        })
    }
}

/// One observation of `fit_joint` (see [`JointItem`]); its name by default the file's, or
/// `observation k` (from 1); `mask` the mask of every observation without one of its own.
fn joint_observation<'py>(
    item: &Bound<'py, PyAny>,
    k: usize,
    settings: &Settings,
    mask: Option<&Bound<'py, PyAny>>,
) -> PyResult<JointObservation> {
    let item = JointItem::of(item, k)?;
    let observed = &item.observed;
    let is_path =
        observed.is_instance_of::<pyo3::types::PyString>() || observed.hasattr("__fspath__")?;
    let name = match (item.name, is_path) {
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
    let label = |m: String| errors::input(format!("observation {} (`{name}`): {m}", k + 1));
    let mask = item.mask.as_ref().or(mask).map(mask_of).transpose()?;
    let selection = settings.selection(mask)?;
    let observation = read_observed(
        observed,
        item.stderr.as_ref(),
        &item.scene.scene,
        &selection,
    )?
    .map_err(|e| label(e.message(Front::Python)))?;
    Ok(JointObservation {
        exposure: item.exposure,
        ..JointObservation::new(name, item.scene.scene, observation)
    })
}

/// The joint fit of one `(sigma_a, sigma_s)` per channel to several observations of one material
/// (the command line's repeated `--scene S --observed O`, or `--manifest`): `observations` is a list of
/// `(scene, observed)` or `(scene, observed, stderr)` tuples, or of dicts with the keys `scene`,
/// `observed` and optionally `stderr`, `name`, `mask` and `exposure` (the observation's exposure
/// relative to the others', for bracketed shots: a free exposure is then one times these ratios);
/// every other argument is `fit`'s, the path model included (one record per image), `exposure="free"`
/// one exposure per observation and `"shared"` one for all. Returns the report as a dict, with each
/// observation's share in every channel (`channels[i]["observations"]`) and the list of observations;
/// with `prediction=True`, the images predicted at the estimate, `predictions` (one per observation).
#[pyfunction]
#[pyo3(signature = (observations, model, *, method = "lm", init = None, multistart = false, extra_starts = None, integrator = "quadrature", samples = None, tolerance = None, seed = 1, max_iterations = 200, ignore_nonfinite = false, weighted = true, weights = "pooled", spp = 1024, batches = 16, time_limit = None, max_memory = 2.0, model_noise_share = 0.5, start = "directional", progress = false, prediction = false, exposure = None, offset = None, noise = None, mask = None, saturation = None))]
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
    weights: &str,
    spp: i64,
    batches: i64,
    time_limit: Option<f64>,
    max_memory: f64,
    model_noise_share: f64,
    start: &str,
    progress: bool,
    prediction: bool,
    exposure: Option<&Bound<'py, PyAny>>,
    offset: Option<&Bound<'py, PyAny>>,
    noise: Option<&Bound<'py, PyAny>>,
    mask: Option<&Bound<'py, PyAny>>,
    saturation: Option<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    crate::errors::kernel()?;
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
        weights: weights.to_string(),
        spp,
        batches,
        time_limit,
        max_memory,
        model_noise_share,
        start: start.to_string(),
        progress,
        exposure: exposure.map_or(Ok("1".into()), setting_text)?,
        offset: offset.map_or(Ok("0".into()), setting_text)?,
        noise: noise.map_or(Ok("estimate".into()), setting_text)?,
        saturation,
    };
    parse::<ModelKind>(model)?;
    settings.options()?;
    let items: Vec<Bound<'py, PyAny>> = observations.try_iter()?.collect::<PyResult<_>>()?;
    if items.is_empty() {
        return Err(errors::input(
            "observations: give at least one (scene, observed) pair",
        ));
    }
    let observations = items
        .iter()
        .enumerate()
        .map(|(k, item)| joint_observation(item, k, &settings, mask))
        .collect::<PyResult<Vec<_>>>()?;
    run(py, observations, model, &settings, prediction, true)
}
