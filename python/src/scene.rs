//! `Scene` and `Material`: the scene of docs/scene-format.md and a validated material.

use crate::{convert, errors};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sssfit::material::{Material, MaterialError};
use sssfit::scene::{Light, Projection, Scene};
use std::path::PathBuf;

/// A validated scene: sphere, light, camera, and the material constants `eta` and `g`.
#[pyclass(name = "Scene", module = "sssfit", frozen, eq, from_py_object)]
#[derive(Debug, Clone, PartialEq)]
pub struct PyScene {
    /// The scene.
    pub scene: Scene,
}

impl PyScene {
    /// The material of this scene with the given coefficients (`eta` and `g` from the scene), with
    /// the command line's message if it is invalid.
    pub fn material(&self, sigma_a: f64, sigma_s: f64) -> PyResult<Material> {
        self.checked_material(sigma_a, sigma_s)
            .map_err(errors::input)
    }

    /// As [`PyScene::material`], with the core's error.
    pub fn checked_material(&self, sigma_a: f64, sigma_s: f64) -> Result<Material, MaterialError> {
        Material::new(sigma_a, sigma_s, self.scene.g, self.scene.eta)
    }

    /// `(height, width)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.scene.camera.height, self.scene.camera.width)
    }
}

/// A row-major image buffer as a `(height, width)` numpy array, without copying it.
pub fn image_array<'py, T: numpy::Element>(
    py: Python<'py>,
    (height, width): (usize, usize),
    values: Vec<T>,
) -> Bound<'py, PyArray2<T>> {
    Array2::from_shape_vec((height, width), values)
        .expect("an image of height x width values")
        .into_pyarray(py)
}

#[pymethods]
impl PyScene {
    /// A scene from keyword arguments, one per TOML section, each a dict of that section's keys:
    /// `Scene(sphere={"radius": 10.0}, camera={"width": 64, "height": 64})`.
    #[new]
    #[pyo3(signature = (**sections))]
    fn new(sections: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let table = match sections {
            Some(d) => convert::toml_table(d, None)?,
            None => toml::Table::new(),
        };
        let text = toml::to_string(&table).map_err(errors::input)?;
        Self::from_toml(&text)
    }

    /// The paper's scene for a sphere of radius `radius` (mm).
    #[staticmethod]
    fn paper_default(radius: f64) -> PyResult<Self> {
        Scene::paper_default(radius)
            .map(|scene| Self { scene })
            .map_err(errors::input)
    }

    /// A scene from TOML text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Scene::from_toml(text)
            .map(|scene| Self { scene })
            .map_err(errors::input)
    }

    /// A scene from a TOML file.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        Scene::from_file(&path)
            .map(|scene| Self { scene })
            .map_err(errors::input)
    }

    /// The scene as TOML, in the format it is read from.
    fn to_toml(&self) -> String {
        self.scene.to_toml()
    }

    /// Pickling (to send a scene to another process, as Dask does): `Scene.from_toml` of its TOML.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        let from_toml = slf.get_type().getattr("from_toml")?;
        Ok((from_toml, (slf.get().scene.to_toml(),)))
    }

    /// The material of this scene with the given coefficients (mm^-1).
    #[pyo3(name = "material")]
    fn py_material(&self, sigma_a: f64, sigma_s: f64) -> PyResult<PyMaterial> {
        self.material(sigma_a, sigma_s)
            .map(|material| PyMaterial { material })
    }

    /// The sphere's radius (mm; a mesh's: the radius about its origin within which it lies).
    #[getter]
    fn radius(&self) -> f64 {
        self.scene.body.bounding_radius()
    }

    /// The sphere's centre (mm; a mesh's: the origin of its coordinates).
    #[getter]
    fn center(&self) -> (f64, f64, f64) {
        self.scene.body.origin().into()
    }

    /// The image width in pixels.
    #[getter]
    fn width(&self) -> usize {
        self.scene.camera.width
    }

    /// The image height in pixels.
    #[getter]
    fn height(&self) -> usize {
        self.scene.camera.height
    }

    /// `(height, width)`, the shape of every image of the scene.
    #[getter]
    #[pyo3(name = "shape")]
    fn py_shape(&self) -> (usize, usize) {
        self.shape()
    }

    /// The relative index of refraction.
    #[getter]
    fn eta(&self) -> f64 {
        self.scene.eta
    }

    /// The mean cosine of the phase function.
    #[getter]
    fn g(&self) -> f64 {
        self.scene.g
    }

    /// The kind of light: `"directional"` or `"constant"`.
    #[getter]
    fn light(&self) -> &'static str {
        match self.scene.light {
            Light::Directional { .. } => "directional",
            Light::Constant { .. } => "constant",
        }
    }

    /// The kind of camera: `"orthographic"` or `"pinhole"`.
    #[getter]
    fn camera(&self) -> &'static str {
        match self.scene.camera.projection {
            Projection::Orthographic { .. } => "orthographic",
            Projection::Pinhole { .. } => "pinhole",
        }
    }

    /// The mask of sphere pixels (centre ray hits the sphere), `(height, width)` booleans.
    fn mask<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<bool>> {
        image_array(py, self.shape(), self.scene.object_mask())
    }

    /// `Scene(radius=..., W x H pixels, ...)`.
    pub fn __repr__(&self) -> String {
        format!(
            "Scene(radius={:?}, {} x {} pixels, {} light, {} camera, eta={:?}, g={:?})",
            self.scene.body.bounding_radius(),
            self.scene.camera.width,
            self.scene.camera.height,
            self.light(),
            self.camera(),
            self.scene.eta,
            self.scene.g
        )
    }
}

/// A validated homogeneous material.
#[pyclass(name = "Material", module = "sssfit", frozen, eq, from_py_object)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PyMaterial {
    /// The material.
    pub material: Material,
}

#[pymethods]
impl PyMaterial {
    /// A material, after the core's checks (`sigma_a >= 0`, `sigma_s > 0`, `|g| < 1`, `eta > 0`, all
    /// finite, and the limits of docs/limits.md).
    #[new]
    #[pyo3(signature = (sigma_a, sigma_s, g = 0.0, eta = 1.33))]
    fn new(sigma_a: f64, sigma_s: f64, g: f64, eta: f64) -> PyResult<Self> {
        Material::new(sigma_a, sigma_s, g, eta)
            .map(|material| Self { material })
            .map_err(errors::input)
    }

    /// Absorption coefficient (mm^-1).
    #[getter]
    fn sigma_a(&self) -> f64 {
        self.material.sigma_a
    }

    /// Scattering coefficient (mm^-1).
    #[getter]
    fn sigma_s(&self) -> f64 {
        self.material.sigma_s
    }

    /// Mean cosine of the phase function.
    #[getter]
    fn g(&self) -> f64 {
        self.material.g
    }

    /// Relative index of refraction.
    #[getter]
    fn eta(&self) -> f64 {
        self.material.eta
    }

    /// The derived constants of both models (docs/models.md), by their names in the core.
    fn coefficients<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.material.coefficients();
        let d = PyDict::new(py);
        for (name, value) in [
            ("sigma_s_p", c.sigma_s_p),
            ("sigma_t_p", c.sigma_t_p),
            ("sigma_t", c.sigma_t),
            ("alpha_p", c.alpha_p),
            ("d", c.d),
            ("sigma_tr", c.sigma_tr),
            ("d_e", c.d_e),
            ("a", c.a),
            ("c_phi", c.c_phi),
            ("c_phi_ext", c.c_phi_ext),
            ("c_e", c.c_e),
            ("z_v_dd", c.z_v_dd),
            ("f_dr", c.f_dr),
            ("a_j", c.a_j),
            ("z_r", c.z_r),
            ("z_v", c.z_v),
        ] {
            d.set_item(name, value)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let m = &self.material;
        format!(
            "Material(sigma_a={:?}, sigma_s={:?}, g={:?}, eta={:?})",
            m.sigma_a, m.sigma_s, m.g, m.eta
        )
    }
}
