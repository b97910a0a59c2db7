//! The integration tests, compiled as one crate: each file of `tests/` is a module of it. One crate
//! instead of one per file, because every test crate that calls the generic models compiles and
//! optimises its own copy of them (rustc shares no generic instances between crates at opt-level 2),
//! and links the whole library again: one crate builds them once. Run one file's tests with
//! `cargo test --test integration <file>::`, for example `cargo test --test integration fit::`.

mod common;
mod render_support;

mod bad_input;
mod batch;
mod cli_bssrdf;
mod cli_error;
mod cli_fit;
mod cli_locate;
mod cli_photograph;
mod coverage;
mod derivatives;
mod error_control;
mod fit;
mod forward;
mod lanes;
mod linear_input;
mod lm_starts;
mod locate;
mod mesh;
mod mesh_dipole;
mod path_fit;
mod path_model;
mod photograph;
mod properties;
mod reference_tables;
mod render_beam;
mod render_beam_photons;
mod render_cli;
mod render_energy;
mod render_image;
mod render_mesh;
mod render_parts;
mod render_photons;
mod reproduce;
mod scale_invariance;
mod scene;
mod scene_mesh;
mod sensitivity;
mod stress;
