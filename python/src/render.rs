//! `render`: the ground-truth image by volumetric path tracing, with per-pixel standard errors (the
//! command line's `sssfit render`); `render_batches` and `merge_batches`: the same render split by its
//! batches (over the workers of `sssfit.dask.render`) and merged, bit for bit.

use crate::errors;
use crate::scene::{PyScene, image_array};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use sssfit::render::{RenderPart, RenderSettings, Rendered, Renderer};
use sssfit::setting::{self, Key};

/// Render `scene` with the coefficients `(sigma_a, sigma_s)` (mm^-1): a dict with the radiance `value`,
/// its `stderr`, the sphere `mask`, `max_share` (the largest single sample as a share of its pixel's
/// sum), optionally `unscattered` and `unscattered_stderr`, and the statistics `batches`, `spp` (the
/// samples per pixel made: fewer than asked where `time_limit` stopped the render, `time_limited`),
/// `paths`, `vertices`, `seconds` and `truncation` (`{"k", "dropped"}` of the beam, or None). With
/// `gradients`, also the derivative images estimated from the same paths, `jacobian`
/// (`(dL/dsigma_a, dL/dsigma_s)`), and their standard errors `jacobian_stderr`; the radiance is the same
/// with and without them.
/// The settings of a render from Python's arguments, checked by the core (as the command line's).
#[allow(clippy::too_many_arguments)]
fn settings(
    scene: &PyScene,
    spp: i64,
    batches: i64,
    seed: i64,
    time_limit: Option<f64>,
    jitter: bool,
    max_order: Option<i64>,
    unscattered: bool,
    gradients: bool,
) -> PyResult<RenderSettings> {
    let time_limit = setting::time_limit(Key("time_limit"), time_limit).map_err(errors::core)?;
    let settings = RenderSettings {
        spp: errors::count("spp", spp)?,
        batches: errors::count("batches", batches)?,
        seed: errors::count("seed", seed)?,
        jitter,
        time_limit,
        max_order: match max_order {
            Some(n) => Some(u32::try_from(n).map_err(|_| {
                errors::input(format!("max_order = {n}: must be a positive integer"))
            })?),
            None => None,
        },
        unscattered,
        gradients,
        // Python's render returns arrays, not a file that could say so: every pixel traced.
        mirror: false,
        reweight_sigma_a: None,
    };
    settings.validate().map_err(errors::core)?;
    settings.check_light(&scene.scene).map_err(errors::core)?;
    Ok(settings)
}

/// Run `work` without the GIL, in `threads` threads (default: rayon's pool).
fn detached<T: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    py.detach(|| match threads {
        None => Ok(work()),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| pool.install(work))
            .map_err(|e| format!("cannot start {n} threads: {e}")),
    })
    .map_err(errors::failure)
}

/// Render `scene` with the coefficients `(sigma_a, sigma_s)` (mm^-1): a dict with the radiance `value`,
/// its `stderr`, the sphere `mask`, `max_share` (the largest single sample as a share of its pixel's
/// sum), optionally `unscattered` and `unscattered_stderr`, and the statistics `batches`, `spp` (the
/// samples per pixel made: fewer than asked where `time_limit` stopped the render, `time_limited`),
/// `paths`, `vertices`, `seconds` and `truncation` (`{"k", "dropped"}` of the beam, or None). With
/// `gradients`, also the derivative images estimated from the same paths, `jacobian`
/// (`(dL/dsigma_a, dL/dsigma_s)`), and their standard errors `jacobian_stderr`; the radiance is the same
/// with and without them.
#[pyfunction]
#[pyo3(signature = (scene, sigma_a, sigma_s, *, spp = 256, batches = 16, seed = 1, time_limit = None, jitter = false, max_order = None, unscattered = false, gradients = false, threads = None, progress = false))]
#[allow(clippy::too_many_arguments)]
pub fn render<'py>(
    py: Python<'py>,
    scene: PyScene,
    sigma_a: f64,
    sigma_s: f64,
    spp: i64,
    batches: i64,
    seed: i64,
    time_limit: Option<f64>,
    jitter: bool,
    max_order: Option<i64>,
    unscattered: bool,
    gradients: bool,
    threads: Option<i64>,
    progress: bool,
) -> PyResult<Bound<'py, PyDict>> {
    crate::errors::kernel()?;
    // 1. Every input, as the command line checks it (the core's checks), before any work.
    let material = scene.material(sigma_a, sigma_s)?;
    let settings = settings(
        &scene,
        spp,
        batches,
        seed,
        time_limit,
        jitter,
        max_order,
        unscattered,
        gradients,
    )?;
    let threads = setting::threads(Key("threads"), threads).map_err(errors::core)?;
    let renderer = Renderer::new(&scene.scene, &material).map_err(errors::input)?;
    // 2. The render, without the GIL, in the requested number of threads.
    let rendered =
        detached(py, threads, || renderer.render(&settings, !progress))?.map_err(errors::input)?;
    to_dict(py, &scene, &renderer, rendered)
}

/// Render the batches `batch_range = (first, end)` of the render of `render(scene, sigma_a, sigma_s,
/// spp=..., batches=..., seed=..., ...)` alone (no `time_limit`): an opaque part (bytes) for
/// `merge_batches`. Where a batch is rendered does not change it: each has its own streams.
#[pyfunction]
#[pyo3(signature = (scene, sigma_a, sigma_s, batch_range, *, spp = 256, batches = 16, seed = 1, jitter = false, max_order = None, unscattered = false, gradients = false, threads = None, progress = false))]
#[allow(clippy::too_many_arguments)]
pub fn render_batches<'py>(
    py: Python<'py>,
    scene: PyScene,
    sigma_a: f64,
    sigma_s: f64,
    batch_range: (i64, i64),
    spp: i64,
    batches: i64,
    seed: i64,
    jitter: bool,
    max_order: Option<i64>,
    unscattered: bool,
    gradients: bool,
    threads: Option<i64>,
    progress: bool,
) -> PyResult<Bound<'py, PyBytes>> {
    crate::errors::kernel()?;
    let material = scene.material(sigma_a, sigma_s)?;
    let settings = settings(
        &scene,
        spp,
        batches,
        seed,
        None,
        jitter,
        max_order,
        unscattered,
        gradients,
    )?;
    let threads = setting::threads(Key("threads"), threads).map_err(errors::core)?;
    let (first, end) = batch_range;
    let range = match (u64::try_from(first), u64::try_from(end)) {
        (Ok(a), Ok(b)) => a..b,
        _ => {
            return Err(errors::input(format!(
                "batch_range = ({first}, {end}): must be a range of batches from 0"
            )));
        }
    };
    let renderer = Renderer::new(&scene.scene, &material).map_err(errors::input)?;
    let part = detached(py, threads, || {
        renderer.render_batches(&settings, range, !progress)
    })?
    .map_err(errors::core)?;
    Ok(PyBytes::new(py, &part.to_bytes()))
}

/// The render of every batch from the `parts` of `render_batches` (any order; together each batch
/// once) with the same scene, coefficients and settings: the dict of `render`, identical to it but for
/// `seconds` (the sum of the parts').
#[pyfunction]
#[pyo3(signature = (scene, sigma_a, sigma_s, parts, *, spp = 256, batches = 16, seed = 1, jitter = false, max_order = None, unscattered = false, gradients = false))]
#[allow(clippy::too_many_arguments)]
pub fn merge_batches<'py>(
    py: Python<'py>,
    scene: PyScene,
    sigma_a: f64,
    sigma_s: f64,
    parts: Vec<Vec<u8>>,
    spp: i64,
    batches: i64,
    seed: i64,
    jitter: bool,
    max_order: Option<i64>,
    unscattered: bool,
    gradients: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let material = scene.material(sigma_a, sigma_s)?;
    let settings = settings(
        &scene,
        spp,
        batches,
        seed,
        None,
        jitter,
        max_order,
        unscattered,
        gradients,
    )?;
    let renderer = Renderer::new(&scene.scene, &material).map_err(errors::input)?;
    let parts = parts
        .iter()
        .map(|b| RenderPart::from_bytes(b))
        .collect::<Result<Vec<_>, _>>()
        .map_err(errors::core)?;
    let rendered =
        detached(py, None, || renderer.merge(&settings, &parts))?.map_err(errors::core)?;
    to_dict(py, &scene, &renderer, rendered)
}

/// The dict of a render: the arrays (the Rust buffers, not copied) and the statistics.
fn to_dict<'py>(
    py: Python<'py>,
    scene: &PyScene,
    renderer: &Renderer,
    rendered: Rendered,
) -> PyResult<Bound<'py, PyDict>> {
    let shape = scene.shape();
    let d = PyDict::new(py);
    d.set_item("mask", image_array(py, shape, rendered.radiance.mask))?;
    d.set_item("value", image_array(py, shape, rendered.radiance.values))?;
    d.set_item("stderr", image_array(py, shape, rendered.stderr))?;
    d.set_item("max_share", image_array(py, shape, rendered.max_share))?;
    if let Some((image, se)) = rendered.unscattered {
        d.set_item("unscattered", image_array(py, shape, image.values))?;
        d.set_item("unscattered_stderr", image_array(py, shape, se))?;
    }
    if let Some([(d_a, se_a), (d_s, se_s)]) = rendered.gradients {
        d.set_item(
            "jacobian",
            (
                image_array(py, shape, d_a.values),
                image_array(py, shape, d_s.values),
            ),
        )?;
        d.set_item(
            "jacobian_stderr",
            (image_array(py, shape, se_a), image_array(py, shape, se_s)),
        )?;
    }
    d.set_item("batches", rendered.batches)?;
    d.set_item("spp", rendered.spp)?;
    d.set_item("time_limited", rendered.time_limited)?;
    d.set_item("paths", rendered.paths)?;
    d.set_item("vertices", rendered.vertices)?;
    d.set_item("seconds", rendered.elapsed.as_secs_f64())?;
    match renderer.truncation() {
        Some(t) => {
            let tr = PyDict::new(py);
            tr.set_item("k", t.k)?;
            tr.set_item("dropped", t.dropped)?;
            d.set_item("truncation", tr)?;
        }
        None => d.set_item("truncation", py.None())?,
    }
    Ok(d)
}
