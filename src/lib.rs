//! # sssfit
//!
//! Measure how a translucent material scatters light: given an image of a homogeneous sphere under a
//! directional light, estimate its absorption and scattering coefficients (`sigma_a`, `sigma_s`, in
//! mm^-1) by inverse rendering with analytic BSSRDF models.
//!
//! The crate reads like the pipeline, bottom up; a module uses only modules of the rows above it
//! (docs/design.md, checked by `.ci/shape.py`):
//!
//! | module | what it holds |
//! |---|---|
//! | [`numerics`], [`rng`], [`io`], [`progress`], [`setting`] | quadrature rules, seeded streams, atomic writes, progress bars, the settings' names and checks |
//! | [`scalar`], [`lanes`] | the number trait every model is generic over (f64 or a num-dual dual number), and lanes of them with a vectorisable `exp` |
//! | [`fresnel`], [`material`] | Fresnel reflectance and transmittance, the moments 2C1, 3C2 and F_dr; the coefficients, their validation and derived constants |
//! | [`derivatives`] | exact derivatives with respect to (sigma_a, sigma_s) or their logs, by seeding the material |
//! | [`models`] | the BSSRDF trait and the two models, directional and classic dipole; many queries at once; the queries format |
//! | [`scene`], [`image`], [`camera`] | the scene TOML: sphere, light, camera, pixel mapping, mirror symmetry; images, OpenEXR and PNG files, masks; the synthetic camera (an image of radiance made into a photograph) |
//! | [`mesh`] | closed triangle meshes: OBJ files, validation, exact ray queries through a BVH, test shapes |
//! | [`image_model`], [`locate`] | the one interface of a model of the image ([`image_model::ImageModel`]) and the models by name; a camera image's sphere, light and window found, and its scene |
//! | [`forward`] | the BSSRDF image integral and its Jacobian ([`forward::ImageIntegral`], [`forward::BssrdfImage`]), three integrators, the error control |
//! | [`render`] | the ground-truth renderer: a volumetric path tracer of the sphere with the refracted beam, and the derivatives of its estimate |
//! | [`path_model`] | the renderer as a model of the image: paths recorded at a reference material, reweighted to any other |
//! | [`fit`] | the least-squares problems, the solvers, and one fit driver for every model |
//! | [`sensitivity`] | Fisher information against curvature, of sets of images, and the design search |
//! | [`export`], [`plot`] | `.npy` export for the cross-checks; PNG plots |
//! | [`reproduce`], [`coverage`], [`batch`] | the paper's experiment: renders, fits, tables and figures; how often the fits' intervals cover the truth over replicate observations; many runs of the command line from one manifest, resumable, one job per task of a job array |
//! | [`cli`] | the `sssfit` command line |
//!
//! ## Example
//!
//! ```
//! use sssfit::{derivatives, material::Material, models::{BssrdfModel, DirectionalDipole, Query}};
//! let material = Material::new(0.01, 1.0, 0.0, 1.33)?; // sigma_a, sigma_s (mm^-1), g, eta
//! let query = Query::plane_normal_incidence([1.0, 0.0, 0.0].into()); // x_o 1 mm from x_i
//! let s_d: f64 = DirectionalDipole.sd(&material.coefficients(), &query);
//! let grad = derivatives::wrt_sigma(&material, |c| DirectionalDipole.sd(c, &query));
//! assert!((s_d - 1.1410341e-2).abs() < 1e-9 && grad.gradient[0] < 0.0);
//! # Ok::<(), sssfit::material::MaterialError>(())
//! ```
#![warn(missing_docs)]

pub mod batch;
pub mod camera;
pub mod cli;
pub mod coverage;
pub mod derivatives;
pub mod export;
pub mod fit;
pub mod forward;
pub mod fresnel;
pub mod image;
pub mod image_model;
pub mod io;
pub mod lanes;
pub mod locate;
pub mod material;
pub mod mesh;
pub mod models;
pub mod numerics;
pub mod path_model;
pub mod plot;
pub mod progress;
pub mod render;
pub mod reproduce;
pub mod rng;
pub mod scalar;
pub mod scene;
pub mod sensitivity;
pub mod setting;

/// The examples of the README, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
