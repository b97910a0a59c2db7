//! The dipole image integral on a triangle mesh: time per image and error against the sphere's image
//! integral, for icospheres of 320 to 20480 triangles and several quadrature ratios
//! (docs/benchmarks.md, "The dipole image on a mesh").
//!
//! The scene is the paper's (light along +z, camera 45 degrees away, orthographic, extent 2.2 R) at
//! 32 x 32 pixels; the reference is the sphere's image integral under error control at 1e-5. The
//! error is over the pixels both images see, relative to the sphere image's largest value: `max` over
//! all of them, `rms`, and `max` over the inner pixels (`n_o . w_o > 0.5`, away from the rim, where
//! the polygon's silhouette differs from the circle). `quad` is the error of the quadrature alone: the
//! same mesh at ratio 0.125. Times are medians of 3 evaluations.
//!
//!     cargo run --release --example mesh_dipole [-- R sigma_a sigma_s]

use sssfit::forward::{ImageIntegral, IntegratorConfig, MeshIntegral, MeshQuadrature};
use sssfit::material::Material;
use sssfit::mesh::Mesh;
use sssfit::models::{BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::scene::Scene;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// (max, rms, inner max) of `a - b` over the pixels both see, relative to `b`'s largest value.
fn errors(a: &[f64], b: &[f64], mask: &[bool], inner: &[bool]) -> (f64, f64, f64) {
    let peak = b.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
    let (mut max, mut sum, mut n, mut inner_max) = (0.0f64, 0.0, 0usize, 0.0f64);
    for k in 0..a.len() {
        if mask[k] {
            let e = (a[k] - b[k]).abs() / peak;
            max = max.max(e);
            sum += e * e;
            n += 1;
            if inner[k] {
                inner_max = inner_max.max(e);
            }
        }
    }
    (max, (sum / n as f64).sqrt(), inner_max)
}

fn run<M: BssrdfModel>(model: &M, scene: &Scene, m: &Material, radius: f64) {
    let sphere = ImageIntegral::new(scene, IntegratorConfig::with_tolerance(1e-5), m).unwrap();
    let truth = sphere.image(model, m);
    let w = scene.camera.width;
    let inner: Vec<bool> = (0..truth.values.len())
        .map(|k| {
            scene
                .pixel_view(k / w, k % w)
                .is_some_and(|v| v.no.dot(v.wo) > 0.5)
        })
        .collect();
    println!(
        "\n{} dipole, R = {radius} mm, sigma_a = {}, sigma_s = {}",
        model.name(),
        m.sigma_a,
        m.sigma_s
    );
    println!(
        "| triangles | ratio | points/pixel | build (s) | image (ms) | jacobian (ms) | max | rms | inner max | quad |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for subdivisions in [2u32, 3, 4, 5] {
        let mesh = Mesh::icosphere(radius, subdivisions).unwrap();
        let fine = MeshIntegral::new(scene, &mesh, MeshQuadrature::with_ratio(0.125), m).unwrap();
        let converged = fine.image(model, m);
        for ratio in [1.0, 0.5, 0.25] {
            let start = Instant::now();
            let mi = MeshIntegral::new(scene, &mesh, MeshQuadrature::with_ratio(ratio), m).unwrap();
            let build = start.elapsed().as_secs_f64();
            let mut image = None;
            let t_image = median(
                (0..3)
                    .map(|_| {
                        let s = Instant::now();
                        image = Some(mi.image(model, m));
                        s.elapsed().as_secs_f64()
                    })
                    .collect(),
            );
            let t_jac = median(
                (0..3)
                    .map(|_| {
                        let s = Instant::now();
                        std::hint::black_box(mi.image_and_jacobian(model, m));
                        s.elapsed().as_secs_f64()
                    })
                    .collect(),
            );
            let image = image.unwrap();
            let both: Vec<bool> = (0..image.values.len())
                .map(|k| image.mask[k] && truth.mask[k])
                .collect();
            let (max, rms, inner_max) = errors(&image.values, &truth.values, &both, &inner);
            let (quad, _, _) = errors(&image.values, &converged.values, &image.mask, &inner);
            println!(
                "| {} | {ratio} | {:.0} | {build:.3} | {:.1} | {:.1} | {max:.2e} | {rms:.2e} | {inner_max:.2e} | {quad:.2e} |",
                mesh.triangles().len(),
                mi.sample_count() as f64 / mi.computed_pixels() as f64,
                1e3 * t_image,
                1e3 * t_jac,
            );
        }
    }
}

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (radius, sigma_a, sigma_s) = match args[..] {
        [r, a, s] => (r, a, s),
        _ => (5.0, 0.02, 0.8),
    };
    let mut scene = Scene::paper_default(radius).unwrap();
    scene.camera.width = 32;
    scene.camera.height = 32;
    let m = Material::new(sigma_a, sigma_s, 0.0, 1.33).unwrap();
    run(&DirectionalDipole, &scene, &m, radius);
    run(&ClassicDipole, &scene, &m, radius);
}
