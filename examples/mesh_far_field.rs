//! The dipoles' quadrature on a mesh as the coefficients grow: points per pixel, build time and error
//! with and without the far field's growth (`MeshQuadrature::decay`, docs/benchmarks.md, "The far
//! field of the mesh quadrature").
//!
//! The scene is the paper's (light along +z, camera 45 degrees away, orthographic, extent 2.2 R) with
//! an icosphere of radius 5 mm and 1280 triangles, at 32 x 32 pixels, eta 1.33. For each material the
//! reference image is the same mesh at ratio 0.125 without the growth; `err` is the largest difference
//! over the pixels, relative to the reference's largest value.
//!
//!     cargo run --release --example mesh_far_field [-- size]
//!
//! The size defaults to 16 pixels: the finest plain quadrature at the largest coefficients holds about
//! 1.3 million points per pixel, 12 GB at 16 x 16 (4 times that at 32 x 32).

use sssfit::forward::{MeshIntegral, MeshQuadrature};
use sssfit::material::Material;
use sssfit::mesh::Mesh;
use sssfit::models::{BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;
use std::time::Instant;

/// The largest `|a - b|` relative to `b`'s largest value.
fn error(a: &[f64], b: &[f64]) -> f64 {
    let peak = b.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0, |m: f64, (x, y)| m.max((x - y).abs() / peak))
}

fn row<M: BssrdfModel>(model: &M, scene: &Scene, mesh: &Mesh, m: &Material) {
    let fine = MeshQuadrature {
        decay: false,
        ..MeshQuadrature::with_ratio(0.125)
    };
    let reference = MeshIntegral::new(scene, mesh, fine, m)
        .unwrap()
        .image(model, m);
    let c = m.coefficients();
    let mut cells = Vec::new();
    for decay in [false, true] {
        let q = MeshQuadrature {
            decay,
            ..MeshQuadrature::default()
        };
        let start = Instant::now();
        let mi = MeshIntegral::new(scene, mesh, q, m).unwrap();
        let build = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let image = mi.image(model, m);
        let eval = start.elapsed().as_secs_f64();
        cells.push(format!(
            "{:.0} | {build:.2} | {:.0} | {:.2e}",
            mi.sample_count() as f64 / mi.computed_pixels() as f64,
            1e3 * eval,
            error(&image.values, &reference.values)
        ));
    }
    println!(
        "| {} | {} | {} | {:.2} | {} | {} |",
        model.name(),
        m.sigma_a,
        m.sigma_s,
        c.sigma_tr,
        cells[0],
        cells[1]
    );
}

fn main() {
    let size: usize = std::env::args()
        .nth(1)
        .map_or(16, |a| a.parse().expect("a pixel count"));
    let radius = 5.0;
    let mut scene = Scene::paper_default(radius).unwrap();
    scene.camera.width = size;
    scene.camera.height = size;
    let mesh = Mesh::icosphere(radius, 3).unwrap();
    println!(
        "icosphere R = {radius} mm, {} triangles, {size} x {size} pixels, eta 1.33, ratio 0.25",
        mesh.triangles().len()
    );
    println!(
        "| model | sigma_a | sigma_s | sigma_tr | points/pixel, plain | build (s) | image (ms) | err | points/pixel, growth | build (s) | image (ms) | err |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (sigma_a, sigma_s) in [(0.02, 0.8), (0.2, 0.8), (0.2, 4.0), (1.0, 4.0)] {
        let m = Material::new(sigma_a, sigma_s, 0.0, 1.33).unwrap();
        row(&DirectionalDipole, &scene, &mesh, &m);
        row(&ClassicDipole, &scene, &mesh, &m);
    }
}
