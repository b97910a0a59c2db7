//! `render`: the ground-truth image by volumetric path tracing, with per-pixel standard errors (the
//! command line's `sssfit render`).

use crate::errors;
use crate::scene::{PyScene, image_array};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::setting::{self, Key};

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
    // 1. Every input, as the command line checks it (the core's checks), before any work.
    let material = scene.material(sigma_a, sigma_s)?;
    let time_limit = setting::time_limit(Key("time_limit"), time_limit).map_err(errors::core)?;
    let threads = setting::threads(Key("threads"), threads).map_err(errors::core)?;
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
    };
    settings.validate().map_err(errors::core)?;
    settings.check_light(&scene.scene).map_err(errors::core)?;
    let renderer = Renderer::new(&scene.scene, &material).map_err(errors::input)?;
    // 2. The render, without the GIL, in the requested number of threads.
    let quiet = !progress;
    let rendered = py
        .detach(|| match threads {
            None => Ok(renderer.render(&settings, quiet)),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map(|pool| pool.install(|| renderer.render(&settings, quiet)))
                .map_err(|e| format!("cannot start {n} threads: {e}")),
        })
        .map_err(errors::failure)?
        .map_err(errors::input)?;
    // 3. The arrays (the Rust buffers, not copied) and the statistics.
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
