//! The Python extension `sssfit._sssfit`: sssfit's scenes, forward model, renderer, fits, sensitivity
//! analysis and image files as Python classes and functions over numpy arrays.
//!
//! The binding is thin: every function validates its arguments with the core crate's own checks and
//! reports them with the core's messages (the command line's), as `ValueError`; it converts the Python
//! arguments into Rust values, releases the GIL for the computation (rayon threads never see a Python
//! object), and hands the Rust buffers of the results to numpy without copying them. The Python package
//! around it (`python/sssfit/`) adds the JAX and PyTorch functions.
//!
//! | module | what it binds |
//! |---|---|
//! | [`scene`] | `Scene` (TOML file, TOML text or keyword sections; `paper_default`) and `Material` |
//! | [`forward`] | `ForwardModel` (a fixed sample set: values and exact Jacobians, batched) and `predict` |
//! | [`bssrdf`] | `bssrdf`: a model and its derivatives at a list of queries |
//! | [`render`] | `render`: the ground-truth path tracer with standard errors; `render_batches`, `merge_batches`: a render split by its batches and merged |
//! | [`fit`] | `fit` and `fit_joint`: the least-squares fit of one image or several, its report as a dict |
//! | [`sensitivity`] | `sensitivity`, `sensitivity_sweep`, `sensitivity_set`, `design`: Fisher information and Cramer-Rao bounds, and which images to take |
//! | [`exr`] | `read_exr`, `write_exr` in the scene format's channels; `read_image` (PNG and TIFF as declared) |
//! | [`observed`], [`photograph`] | observations and masks from arrays and files; `photograph`: the synthetic camera |
//! | [`convert`], [`errors`] | Python values to TOML and JSON and back; the exception of each error |

use pyo3::prelude::*;

mod bssrdf;
mod convert;
mod errors;
mod exr;
mod fit;
mod forward;
mod observed;
mod photograph;
mod render;
mod scene;
mod sensitivity;

/// The native module, re-exported by the `sssfit` package.
#[pymodule]
fn _sssfit(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<scene::PyScene>()?;
    m.add_class::<scene::PyMaterial>()?;
    m.add_class::<forward::PyForwardModel>()?;
    m.add_function(wrap_pyfunction!(forward::predict, m)?)?;
    m.add_function(wrap_pyfunction!(forward::default_samples, m)?)?;
    m.add_function(wrap_pyfunction!(bssrdf::bssrdf, m)?)?;
    m.add_function(wrap_pyfunction!(render::render, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_batches, m)?)?;
    m.add_function(wrap_pyfunction!(render::merge_batches, m)?)?;
    m.add_function(wrap_pyfunction!(fit::fit, m)?)?;
    m.add_function(wrap_pyfunction!(fit::fit_joint, m)?)?;
    m.add_function(wrap_pyfunction!(photograph::photograph, m)?)?;
    m.add_function(wrap_pyfunction!(sensitivity::sensitivity, m)?)?;
    m.add_function(wrap_pyfunction!(sensitivity::sensitivity_sweep, m)?)?;
    m.add_function(wrap_pyfunction!(sensitivity::sensitivity_set, m)?)?;
    m.add_function(wrap_pyfunction!(sensitivity::design, m)?)?;
    m.add_function(wrap_pyfunction!(exr::read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(exr::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(exr::write_exr, m)?)?;
    Ok(())
}
