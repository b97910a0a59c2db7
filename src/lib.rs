//! # sssfit
//!
//! Measure how a translucent material scatters light: given an image of a homogeneous sphere under a
//! directional light, estimate its absorption and scattering coefficients (`sigma_a`, `sigma_s`, in
//! mm^-1) by inverse rendering with analytic BSSRDF models.
//!
//! The crate reads like the pipeline:
//!
//! | module | what it holds |
//! |---|---|
//! | [`scalar`] | the number trait every model is generic over (f64 or a num-dual dual number) |
//! | [`material`] | the coefficients, their validation and the derived constants of both models |
//! | [`fresnel`] | Fresnel reflectance and transmittance, the moments 2C1, 3C2 and F_dr |
//! | [`models`] | the BSSRDF trait and the two models: directional dipole and classic dipole |
//! | [`derivatives`] | exact derivatives of a model with respect to (sigma_a, sigma_s) or their logs |
//! | [`scene`] | the scene TOML: sphere, light, camera, pixel mapping, mirror symmetry |
//! | [`image`] | images with their sphere mask; OpenEXR and PNG files |
//! | [`forward`] | the forward-model interface ([`forward::ImageModel`]); the BSSRDF image integral and its Jacobian, three integrators |
//! | [`render`] | the ground-truth renderer: a volumetric path tracer of the sphere with the refracted beam, and the derivatives of its estimate |
//! | [`path_model`] | the renderer as a forward model: paths recorded at a reference material, reweighted to any other |
//! | [`cli`] | the `sssfit` command line |
//! | [`io`], [`rng`], [`progress`], [`numerics`] | atomic writes, seeded streams, progress bars, quadrature rules |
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

pub mod cli;
pub mod derivatives;
pub mod export;
pub mod fit;
pub mod forward;
pub mod fresnel;
pub mod image;
pub mod image_model;
pub mod io;
pub mod lanes;
pub mod material;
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
