//! `ForwardModel` and `predict`: the forward model's images and their exact Jacobians.
//!
//! A `ForwardModel` is the core's [`ForwardModel`]: a scene, an integrator and the sample set built
//! around a reference material, fixed from then on, so that the image is a smooth deterministic
//! function of `(sigma_a, sigma_s)` and the Jacobian is its exact derivative (the dual-number pass).
//! This is what the JAX and PyTorch functions differentiate. `predict` is the command line's
//! `sssfit predict`: the sample set built around the material itself.

use crate::errors::{self, parse};
use crate::scene::{PyScene, image_array};
use numpy::ndarray::{ArrayD, ArrayViewD, IxDyn};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayDyn, PyArrayLikeDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sssfit::forward::{ForwardModel, IntegratorConfig, IntegratorKind, Prediction};
use sssfit::image::Image;
use sssfit::material::Material;
use sssfit::models::{ClassicDipole, DirectionalDipole, ModelKind};
use std::sync::atomic::{AtomicU64, Ordering};

/// Evaluate `$body` with `$m` bound to the model of `$kind` (the models' methods are generic, so the
/// choice is made once per call, as in the command line).
macro_rules! with_model {
    ($kind:expr, $m:ident => $body:expr) => {
        match $kind {
            ModelKind::Directional => {
                let $m = &DirectionalDipole;
                $body
            }
            ModelKind::Dipole => {
                let $m = &ClassicDipole;
                $body
            }
        }
    };
}

/// The integrator settings of the command line's `--integrator`, `--samples` and `--seed`.
pub fn integrator_config(
    integrator: &str,
    samples: Option<i64>,
    seed: i64,
) -> PyResult<IntegratorConfig> {
    let kind: IntegratorKind = parse(integrator)?;
    let samples = match samples {
        Some(n) => errors::count("samples", n)? as usize,
        None => sssfit::cli::default_samples(kind),
    };
    Ok(IntegratorConfig {
        kind,
        samples,
        seed: errors::count("seed", seed)?,
        ..IntegratorConfig::default()
    })
}

/// The default number of samples per pixel of an integrator (the command line's).
#[pyfunction]
pub fn default_samples(integrator: &str) -> PyResult<usize> {
    Ok(sssfit::cli::default_samples(parse(integrator)?))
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

/// The forward model of one scene, model and integrator, with its sample set built around a reference
/// material.
#[pyclass(name = "ForwardModel", module = "sssfit", frozen, weakref)]
pub struct PyForwardModel {
    forward: ForwardModel,
    scene: PyScene,
    model: ModelKind,
    reference: Material,
    token: u64,
}

/// Images `S + (height, width)` and Jacobians `S + (2, height, width)`.
type ImagesAndJacobians<'py> = (Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>);

/// The tokens of forward models (for the PyTorch operator, which refers to its model by an integer).
static TOKENS: AtomicU64 = AtomicU64::new(1);

impl PyForwardModel {
    /// Build the forward model, with the GIL released (the sample sets are generated in parallel).
    pub fn build(
        py: Python<'_>,
        scene: PyScene,
        model: ModelKind,
        reference: Material,
        config: IntegratorConfig,
    ) -> PyResult<Self> {
        let s = scene.scene;
        let forward = py
            .detach(|| ForwardModel::new(&s, config, &reference))
            .map_err(errors::input)?;
        Ok(Self {
            forward,
            scene,
            model,
            reference,
            token: TOKENS.fetch_add(1, Ordering::Relaxed),
        })
    }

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

    /// `shape + (height, width)` as an array over `values`, without copying them.
    fn images<'py>(
        &self,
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

    /// The prediction as a dict of numpy arrays, the Rust buffers handed over as they are.
    pub fn prediction_dict<'py>(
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
        Ok(d)
    }
}

#[pymethods]
impl PyForwardModel {
    /// The forward model of `scene` with `model` (`"directional"` or `"dipole"`), its sample set built
    /// around `reference = (sigma_a, sigma_s)` (mm^-1).
    #[new]
    #[pyo3(signature = (scene, model, reference, *, integrator = "quadrature", samples = None, seed = 1))]
    fn new(
        py: Python<'_>,
        scene: PyScene,
        model: &str,
        reference: (f64, f64),
        integrator: &str,
        samples: Option<i64>,
        seed: i64,
    ) -> PyResult<Self> {
        let model: ModelKind = parse(model)?;
        let reference = scene
            .checked_material(reference.0, reference.1)
            .map_err(|e| errors::input(format!("reference: {e}")))?;
        let config = integrator_config(integrator, samples, seed)?;
        Self::build(py, scene, model, reference, config)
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
        let (forward, model) = (&self.forward, self.model);
        let values = py.detach(|| {
            let image = |m: &Material| with_model!(model, b => forward.image(b, m)).values;
            match materials.as_slice() {
                [one] => image(one),
                many => many.iter().flat_map(image).collect(),
            }
        });
        let (h, w) = self.scene.shape();
        Ok(self.images(py, shape, &[h, w], values))
    }

    /// The predicted images and their exact Jacobians at `(sigma_a, sigma_s)` (broadcast to a shape
    /// `S`), from one dual-number pass: arrays of shapes `S + (height, width)` and
    /// `S + (2, height, width)` (`dL/dsigma_a`, then `dL/dsigma_s`).
    fn image_and_jacobian<'py>(
        &self,
        py: Python<'py>,
        sigma_a: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        sigma_s: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
    ) -> PyResult<ImagesAndJacobians<'py>> {
        let (shape, materials) = self.materials(sigma_a.as_array(), sigma_s.as_array())?;
        let (forward, model) = (&self.forward, self.model);
        let (values, jacobian) = py.detach(|| {
            let (mut values, mut jacobian) = (Vec::new(), Vec::new());
            for m in &materials {
                let (image, [d_a, d_s]) = with_model!(model, b => forward.image_and_jacobian(b, m));
                if materials.len() == 1 {
                    values = image.values;
                } else {
                    values.extend(image.values);
                }
                jacobian.extend(d_a.values);
                jacobian.extend(d_s.values);
            }
            (values, jacobian)
        });
        let (h, w) = self.scene.shape();
        Ok((
            self.images(py, shape.clone(), &[h, w], values),
            self.images(py, shape, &[2, h, w], jacobian),
        ))
    }

    /// The full prediction at one `(sigma_a, sigma_s)`: a dict with the image `value`, the `jacobian`
    /// (`(dL/dsigma_a, dL/dsigma_s)` if `gradients`, else None), the Monte Carlo `stderr` (None for the
    /// quadrature) and the sphere `mask`.
    #[pyo3(signature = (sigma_a, sigma_s, *, gradients = false))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        sigma_a: f64,
        sigma_s: f64,
        gradients: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let material = self.scene.material(sigma_a, sigma_s)?;
        let (forward, model) = (&self.forward, self.model);
        let p = py.detach(|| with_model!(model, b => forward.predict(b, &material, gradients)));
        Self::prediction_dict(py, self.scene.shape(), p)
    }

    /// The scene.
    #[getter]
    fn scene(&self) -> PyScene {
        self.scene.clone()
    }

    /// The model's name.
    #[getter]
    fn model(&self) -> &'static str {
        self.model.name()
    }

    /// The reference material's `(sigma_a, sigma_s)` (mm^-1), around which the sample set was built.
    #[getter]
    fn reference(&self) -> (f64, f64) {
        (self.reference.sigma_a, self.reference.sigma_s)
    }

    /// The integrator's name.
    #[getter]
    fn integrator(&self) -> &'static str {
        self.forward.config().kind.name()
    }

    /// Points of incidence per pixel asked for.
    #[getter]
    fn samples(&self) -> usize {
        self.forward.config().samples
    }

    /// The seed of the random streams of `mc` and `qmc`.
    #[getter]
    fn seed(&self) -> u64 {
        self.forward.config().seed
    }

    /// `(height, width)` of the images.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        self.scene.shape()
    }

    /// The number of computed pixels (about half the sphere pixels where the scene has a mirror plane).
    #[getter]
    fn computed_pixels(&self) -> usize {
        self.forward.computed_pixels()
    }

    /// The total number of points of incidence over the computed pixels.
    #[getter]
    fn sample_count(&self) -> usize {
        self.forward.sample_count()
    }

    /// A number that identifies this forward model for as long as the process lives.
    #[getter]
    fn token(&self) -> u64 {
        self.token
    }

    /// The mask of sphere pixels, `(height, width)` booleans.
    fn mask<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<bool>> {
        image_array(py, self.scene.shape(), self.forward.mask().to_vec())
    }

    fn __repr__(&self) -> String {
        format!(
            "ForwardModel({}, model={:?}, reference=({:?}, {:?}), integrator={:?}, samples={})",
            self.scene.__repr__(),
            self.model.name(),
            self.reference.sigma_a,
            self.reference.sigma_s,
            self.forward.config().kind.name(),
            self.forward.config().samples
        )
    }
}

/// The command line's `sssfit predict`: the forward model's image of `scene` at `(sigma_a, sigma_s)`,
/// its sample set built around that material; a dict as [`PyForwardModel::predict`].
#[pyfunction]
#[pyo3(signature = (scene, model, sigma_a, sigma_s, *, integrator = "quadrature", samples = None, seed = 1, gradients = false))]
#[allow(clippy::too_many_arguments)]
pub fn predict<'py>(
    py: Python<'py>,
    scene: PyScene,
    model: &str,
    sigma_a: f64,
    sigma_s: f64,
    integrator: &str,
    samples: Option<i64>,
    seed: i64,
    gradients: bool,
) -> PyResult<Bound<'py, PyDict>> {
    // 1. Validate every input before any work, in the command line's order.
    let model: ModelKind = parse(model)?;
    let material = scene.material(sigma_a, sigma_s)?;
    let config = integrator_config(integrator, samples, seed)?;
    let shape = scene.shape();
    let s = scene.scene;
    // 2. The forward model and the prediction, without the GIL.
    let p = py
        .detach(|| {
            let forward = ForwardModel::new(&s, config, &material)?;
            Ok::<_, sssfit::forward::ForwardError>(
                with_model!(model, b => forward.predict(b, &material, gradients)),
            )
        })
        .map_err(errors::input)?;
    PyForwardModel::prediction_dict(py, shape, p)
}
