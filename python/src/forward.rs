//! `ForwardModel` and `predict`: the forward model's images and their exact Jacobians.
//!
//! A `ForwardModel` is one of the core's forward models behind its interface [`ImageModel`]: the image
//! integral of a BSSRDF model ([`BssrdfImage`]) over a sample set built around a reference material, or
//! the renderer's paths recorded at the reference and reweighted ([`PathModel`]). Either is fixed once
//! built, so that the image is a smooth deterministic function of `(sigma_a, sigma_s)` and the Jacobian
//! is its exact derivative. This is what the JAX and PyTorch functions differentiate. `predict` is the
//! command line's `sssfit predict`: the sample set built around the material itself.

use crate::errors::{self, parse};
use crate::scene::{PyScene, image_array};
use numpy::ndarray::{ArrayD, ArrayViewD, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayDyn, PyArrayLikeDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sssfit::forward::{BssrdfImage, ImageIntegral, IntegratorConfig, IntegratorKind, Prediction};
use sssfit::image::Image;
use sssfit::image_model::{ImageModel, ModelKind};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::path_model::PathModel;
use sssfit::path_model::record::RecordSettings;
use sssfit::progress::Progress;
use std::sync::atomic::{AtomicU64, Ordering};

/// Evaluate `$body` with `$m` bound to the model of `$kind` (the models' methods are generic, so the
/// choice is made once per call, as in the command line).
macro_rules! with_model {
    ($kind:expr, $m:ident => $body:expr) => {
        match $kind {
            BssrdfKind::Directional => {
                let $m = &DirectionalDipole;
                $body
            }
            BssrdfKind::Dipole => {
                let $m = &ClassicDipole;
                $body
            }
        }
    };
}

/// The integrator settings of `integrator`, `samples`, `tolerance` and `seed`, checked by the core as
/// the command line's `--integrator`, `--samples`, `--tolerance` and `--seed` ([`IntegratorConfig::chosen`]),
/// before any work, with the messages in Python's words: a fixed rule unless `tolerance` is given
/// (`samples` or the integrator's default count), else the quadrature's error control at `tolerance`
/// (relative, per pixel, on the value; the gradients 10 times it). `samples` and `tolerance` exclude
/// each other, and mc and qmc take no tolerance.
pub fn integrator_config(
    integrator: &str,
    samples: Option<i64>,
    tolerance: Option<f64>,
    seed: i64,
) -> PyResult<IntegratorConfig> {
    let kind: IntegratorKind = parse(integrator)?;
    let samples = samples
        .map(|n| errors::count("samples", n).map(|n| n as usize))
        .transpose()?;
    IntegratorConfig::chosen(kind, samples, tolerance, errors::count("seed", seed)?)
        .map_err(errors::core)
}

/// The default number of samples per pixel of an integrator's fixed rule (the command line's).
#[pyfunction]
pub fn default_samples(integrator: &str) -> PyResult<usize> {
    Ok(parse::<IntegratorKind>(integrator)?.default_samples())
}

/// The shape that two array shapes broadcast to (numpy's rule).
fn broadcast_shape(a: &[usize], b: &[usize]) -> PyResult<Vec<usize>> {
    let n = a.len().max(b.len());
    let dim = |s: &[usize], k: usize| {
        if k + s.len() < n {
            1
        } else {
            s[k + s.len() - n]
        }
    };
    (0..n)
        .map(|k| match (dim(a, k), dim(b, k)) {
            (x, y) if x == y || y == 1 => Ok(x),
            (1, y) => Ok(y),
            _ => Err(errors::input(format!(
                "sigma_a of shape {} and sigma_s of shape {} do not broadcast together",
                errors::shape(a),
                errors::shape(b)
            ))),
        })
        .collect()
}

/// A forward model of the core, behind its one interface [`ImageModel`].
enum Model {
    /// The image integral of an analytic BSSRDF over a sample set.
    Bssrdf(BssrdfImage),
    /// The renderer's paths, recorded and reweighted (boxed: far larger than a BSSRDF image).
    Path(Box<PathModel>),
}

impl Model {
    /// The value of every pixel at `material` (f64 only).
    fn values(&self, material: &Material) -> Vec<f64> {
        match self {
            Model::Bssrdf(m) => m.evaluate(material),
            Model::Path(m) => m.evaluate(material),
        }
    }

    /// The value of every pixel and its exact derivatives `[dL/dsigma_a, dL/dsigma_s]`.
    fn value_and_jacobian(&self, material: &Material) -> (Vec<f64>, Vec<[f64; 2]>) {
        match self {
            Model::Bssrdf(m) => m.value_and_jacobian(material),
            Model::Path(m) => m.value_and_jacobian(material),
        }
    }

    fn image_model(&self) -> &dyn ModelInfo {
        match self {
            Model::Bssrdf(m) => m,
            Model::Path(m) => m.as_ref(),
        }
    }
}

/// The object-safe part of [`ImageModel`] that the getters need.
trait ModelInfo: Send + Sync {
    fn trusted(&self, material: &Material) -> bool;
    fn half_widths(&self) -> [f64; 2];
}

impl<M: ImageModel> ModelInfo for M {
    fn trusted(&self, material: &Material) -> bool {
        self.trusts(material)
    }
    fn half_widths(&self) -> [f64; 2] {
        self.trust_box()
    }
}

/// A forward model of one scene: the image integral of a BSSRDF model over a sample set built around a
/// reference material, or the renderer's paths recorded at the reference and reweighted (`"path"`).
#[pyclass(name = "ForwardModel", module = "sssfit", frozen, weakref)]
pub struct PyForwardModel {
    model: Model,
    kind: ModelKind,
    scene: PyScene,
    reference: Material,
    token: u64,
}

/// Images `S + (height, width)` and Jacobians `S + (height, width, 2)`.
type ImagesAndJacobians<'py> = (Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>);

/// The tokens of forward models (for the PyTorch operator, which refers to its model by an integer).
static TOKENS: AtomicU64 = AtomicU64::new(1);

impl PyForwardModel {
    /// The validated materials of broadcast `sigma_a` and `sigma_s`, with their common shape.
    fn materials(
        &self,
        sigma_a: ArrayViewD<'_, f64>,
        sigma_s: ArrayViewD<'_, f64>,
    ) -> PyResult<(Vec<usize>, Vec<Material>)> {
        let shape = broadcast_shape(sigma_a.shape(), sigma_s.shape())?;
        let dim = IxDyn(&shape);
        let (a, s) = (
            sigma_a
                .broadcast(dim.clone())
                .expect("a broadcastable shape"),
            sigma_s.broadcast(dim).expect("a broadcastable shape"),
        );
        let scalar = shape.is_empty();
        let materials = a
            .iter()
            .zip(s.iter())
            .enumerate()
            .map(|(i, (&sa, &ss))| {
                self.scene.checked_material(sa, ss).map_err(|e| {
                    if scalar {
                        errors::input(e)
                    } else {
                        errors::input(format!("at flat index {i}: {e}"))
                    }
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        Ok((shape, materials))
    }

    /// `shape + inner` as an array over `values`, without copying them.
    fn array<'py>(
        py: Python<'py>,
        mut shape: Vec<usize>,
        inner: &[usize],
        values: Vec<f64>,
    ) -> Bound<'py, PyArrayDyn<f64>> {
        shape.extend_from_slice(inner);
        ArrayD::from_shape_vec(IxDyn(&shape), values)
            .expect("one image per material")
            .into_pyarray(py)
    }
}

#[pymethods]
impl PyForwardModel {
    /// The forward model of `scene` with `model` (`"directional"`, `"dipole"` or `"path"`), built around
    /// `reference = (sigma_a, sigma_s)` (mm^-1): the BSSRDF models' sample set of `integrator` with
    /// `samples` points per pixel (or, with `tolerance`, the quadrature's error control: every pixel's
    /// rule chosen for the reference material to that relative tolerance), or the path model's record of
    /// `spp` samples per pixel in `batches` (at most `max_memory` GB); `seed` seeds the random streams
    /// of either.
    #[new]
    #[pyo3(signature = (scene, model, reference, *, integrator = "quadrature", samples = None, tolerance = None, seed = 1, spp = 1024, batches = 16, max_memory = 2.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scene: PyScene,
        model: &str,
        reference: (f64, f64),
        integrator: &str,
        samples: Option<i64>,
        tolerance: Option<f64>,
        seed: i64,
        spp: i64,
        batches: i64,
        max_memory: f64,
    ) -> PyResult<Self> {
        // 1. Every input.
        let kind: ModelKind = parse(model)?;
        let reference = scene
            .checked_material(reference.0, reference.1)
            .map_err(|e| errors::input(format!("reference: {e}")))?;
        let config = integrator_config(integrator, samples, tolerance, seed)?;
        if !(max_memory.is_finite() && max_memory > 0.0) {
            return Err(errors::input(format!(
                "max_memory = {max_memory}: must be a positive number of GB"
            )));
        }
        let record = RecordSettings {
            spp: errors::count("spp", spp)?,
            batches: errors::count("batches", batches)?,
            seed: config.seed,
            max_bytes: (max_memory * 1e9) as usize,
            // The Python API records to the end (no time limit).
            time_limit: None,
        };
        // 2. The sample set, or the record of paths, without the GIL.
        let s = scene.scene.clone();
        let model = py.detach(|| match kind.bssrdf() {
            Some(bssrdf) => BssrdfImage::new(&s, bssrdf, config, &reference)
                .map(Model::Bssrdf)
                .map_err(|e| e.to_string()),
            None => PathModel::record(&s, &reference, record, &Progress::hidden())
                .map(|m| Model::Path(Box::new(m)))
                .map_err(|e| e.to_string()),
        });
        Ok(Self {
            model: model.map_err(errors::input)?,
            kind,
            scene,
            reference,
            token: TOKENS.fetch_add(1, Ordering::Relaxed),
        })
    }

    /// The predicted images at `(sigma_a, sigma_s)` (mm^-1; arrays broadcast together to a shape `S`):
    /// an array of shape `S + (height, width)`.
    fn image<'py>(
        &self,
        py: Python<'py>,
        sigma_a: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        sigma_s: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (shape, materials) = self.materials(sigma_a.as_array(), sigma_s.as_array())?;
        let model = &self.model;
        let values = py.detach(|| match materials.as_slice() {
            [one] => model.values(one),
            many => many.iter().flat_map(|m| model.values(m)).collect(),
        });
        let (h, w) = self.scene.shape();
        Ok(Self::array(py, shape, &[h, w], values))
    }

    /// The predicted images and their exact Jacobians at `(sigma_a, sigma_s)` (broadcast to a shape
    /// `S`): arrays of shapes `S + (height, width)` and `S + (height, width, 2)` (`dL/dsigma_a`, then
    /// `dL/dsigma_s`, per pixel: the layout of `jax.jacfwd`).
    fn image_and_jacobian<'py>(
        &self,
        py: Python<'py>,
        sigma_a: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        sigma_s: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<ImagesAndJacobians<'py>> {
        let (shape, materials) = self.materials(sigma_a.as_array(), sigma_s.as_array())?;
        let model = &self.model;
        let (values, jacobian) = py.detach(|| match materials.as_slice() {
            [one] => {
                let (v, j) = model.value_and_jacobian(one);
                (v, j.into_flattened())
            }
            many => {
                let (mut values, mut jacobian) = (Vec::new(), Vec::new());
                for m in many {
                    let (v, j) = model.value_and_jacobian(m);
                    values.extend(v);
                    jacobian.extend(j.into_iter().flatten());
                }
                (values, jacobian)
            }
        });
        let (h, w) = self.scene.shape();
        Ok((
            Self::array(py, shape.clone(), &[h, w], values),
            Self::array(py, shape, &[h, w, 2], jacobian),
        ))
    }

    /// Whether the model may be trusted at `(sigma_a, sigma_s)`: within its trust box around the
    /// reference (and, for the path model, where the reweighted paths' effective sample size stays
    /// high). Beyond it, build a new forward model around the estimate.
    fn trusts(&self, sigma_a: f64, sigma_s: f64) -> PyResult<bool> {
        let material = self.scene.material(sigma_a, sigma_s)?;
        Ok(self.model.image_model().trusted(&material))
    }

    /// The half-widths of the trust box, in `(ln sigma_a, ln sigma_s)` around the reference.
    #[getter]
    fn trust_box(&self) -> (f64, f64) {
        let [a, s] = self.model.image_model().half_widths();
        (a, s)
    }

    /// The scene.
    #[getter]
    fn scene(&self) -> PyScene {
        self.scene.clone()
    }

    /// The model's name.
    #[getter]
    fn model(&self) -> &'static str {
        self.kind.name()
    }

    /// The reference material's `(sigma_a, sigma_s)` (mm^-1), around which the model was built.
    #[getter]
    fn reference(&self) -> (f64, f64) {
        (self.reference.sigma_a, self.reference.sigma_s)
    }

    /// `(height, width)` of the images.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        self.scene.shape()
    }

    /// A number that identifies this forward model for as long as the process lives.
    #[getter]
    fn token(&self) -> u64 {
        self.token
    }

    /// The mask of sphere pixels, `(height, width)` booleans.
    fn mask<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<bool>> {
        image_array(py, self.scene.shape(), self.scene.scene.object_mask())
    }

    fn __repr__(&self) -> String {
        let settings = match &self.model {
            Model::Bssrdf(m) => {
                let Some(integral) = m.integral() else {
                    return format!("ForwardModel({:?}, mesh quadrature)", m.kind().name());
                };
                let config = integral.config();
                match config.adaptive_tolerance() {
                    Some(t) => format!("integrator={:?}, tolerance={t:?}", config.kind.name()),
                    None => format!(
                        "integrator={:?}, samples={}",
                        config.kind.name(),
                        config.samples
                    ),
                }
            }
            Model::Path(m) => format!("spp={}, batches={}", m.settings().spp, m.settings().batches),
        };
        format!(
            "ForwardModel({}, model={:?}, reference=({:?}, {:?}), {settings})",
            self.scene.__repr__(),
            self.kind.name(),
            self.reference.sigma_a,
            self.reference.sigma_s,
        )
    }
}

/// The prediction as a dict of numpy arrays, the Rust buffers handed over as they are.
fn prediction_dict<'py>(
    py: Python<'py>,
    shape: (usize, usize),
    p: Prediction,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let array = |image: Image| image_array(py, shape, image.values);
    d.set_item("mask", image_array(py, shape, p.value.mask.clone()))?;
    d.set_item("value", array(p.value))?;
    match p.jacobian {
        Some([d_a, d_s]) => d.set_item("jacobian", (array(d_a), array(d_s)))?,
        None => d.set_item("jacobian", py.None())?,
    }
    match p.stderr {
        Some(se) => d.set_item("stderr", array(se))?,
        None => d.set_item("stderr", py.None())?,
    }
    match p.error {
        Some(e) => {
            let error = PyDict::new(py);
            error.set_item("value", array(e.value))?;
            error.set_item("d_sigma_a", array(e.d_sigma_a))?;
            error.set_item("d_sigma_s", array(e.d_sigma_s))?;
            d.set_item("error", error)?;
        }
        None => d.set_item("error", py.None())?,
    }
    Ok(d)
}

/// The command line's `sssfit predict`: the image of `scene` at `(sigma_a, sigma_s)` by the BSSRDF
/// `model`, its sample set built around that material (with `tolerance`, the quadrature's error control
/// chooses every pixel's rule for it, as `--tolerance`): a dict with the image `value`, the `jacobian`
/// (`(dL/dsigma_a, dL/dsigma_s)` if `gradients`, else None), the Monte Carlo `stderr` (None for the
/// quadrature), the sphere `mask`, and, if `error` (the quadrature only, as `--error-map`), the
/// quadrature's estimated relative `error` of every pixel: a dict of images `value`, `d_sigma_a` and
/// `d_sigma_s` (else None).
#[pyfunction]
#[pyo3(signature = (scene, model, sigma_a, sigma_s, *, integrator = "quadrature", samples = None, tolerance = None, seed = 1, gradients = false, error = false))]
#[allow(clippy::too_many_arguments)]
pub fn predict<'py>(
    py: Python<'py>,
    scene: PyScene,
    model: &str,
    sigma_a: f64,
    sigma_s: f64,
    integrator: &str,
    samples: Option<i64>,
    tolerance: Option<f64>,
    seed: i64,
    gradients: bool,
    error: bool,
) -> PyResult<Bound<'py, PyDict>> {
    crate::errors::kernel()?;
    // 1. Validate every input before any work, in the command line's order.
    let model: BssrdfKind = parse(model)?;
    let material = scene.material(sigma_a, sigma_s)?;
    let config = integrator_config(integrator, samples, tolerance, seed)?;
    if error && config.kind != IntegratorKind::Quadrature {
        return Err(errors::input(format!(
            "error needs the quadrature; {} gives its standard errors (`stderr`) instead",
            config.kind
        )));
    }
    let shape = scene.shape();
    let s = scene.scene;
    // 2. The forward model (under a tolerance, its rules chosen for `model` only, as the command
    // line's) and the prediction, without the GIL.
    let p = py
        .detach(|| {
            let forward =
                ImageIntegral::build_for(&s, config, &material, Progress::hidden(), &[model])?;
            Ok::<_, sssfit::forward::ForwardError>(with_model!(model, b => if error {
                forward.predict_with_error(b, &material, gradients)
            } else {
                forward.predict(b, &material, gradients)
            }))
        })
        .map_err(errors::input)?;
    prediction_dict(py, shape, p)
}
