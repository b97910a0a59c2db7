//! The renderer on mesh scenes (index-matched, `eta = 1`): an icosphere converges to the sphere as it
//! is refined, and a non-convex mesh (a torus, whose rays leave and enter again) conserves energy and
//! vanishes in a white furnace.

use crate::render_support::{basis, mean_se, unit};
use rand::RngExt;
use rayon::prelude::*;
use sssfit::material::Material;
use sssfit::mesh::Mesh;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::rng::stream2;
use sssfit::scene::{Body, Scene};
use std::f64::consts::{PI, TAU};
use std::path::Path;

const RADIUS: f64 = 1.5;

/// The scene of a body at eta = 1: 16 x 16 pixels across 3.3 mm, the default light and camera, with
/// `[sphere] radius = RADIUS` or `[mesh] path = mesh`.
fn scene(mesh: Option<&Path>) -> Scene {
    let body = match mesh {
        None => format!("[sphere]\nradius = {RADIUS}\n"),
        Some(path) => format!("[mesh]\npath = {:?}\n", path.display().to_string()),
    };
    let toml =
        format!("{body}[camera]\nwidth = 16\nheight = 16\nextent = 3.3\n[material]\neta = 1.0\n");
    Scene::from_toml(&toml).unwrap()
}

fn icosphere_scene(dir: &Path, subdivisions: u32) -> Scene {
    let path = dir.join(format!("ico{subdivisions}.obj"));
    Mesh::icosphere(RADIUS, subdivisions)
        .unwrap()
        .write_obj(&path)
        .unwrap();
    scene(Some(&path))
}

/// The sum over the sphere's pixels of the difference `mesh - sphere`, with common random numbers
/// (every pixel and batch the same stream in both), and its standard error from the 16 batches'
/// sums; and the sphere's image sum.
fn paired_difference(sphere: &Renderer, mesh: &Renderer, spp: usize) -> (f64, f64, f64) {
    let scene = sphere.scene();
    let mask = scene.object_mask();
    let width = scene.camera.width;
    let batches: Vec<(f64, f64)> = (0..16u64)
        .into_par_iter()
        .map(|batch| {
            let (mut difference, mut sum) = (0.0, 0.0);
            for p in (0..mask.len()).filter(|&p| mask[p]) {
                let (row, column) = (p / width, p % width);
                let mut a = stream2(7, p as u64, batch);
                let mut b = stream2(7, p as u64, batch);
                for _ in 0..spp {
                    let s = sphere.sample_pixel(row, column, false, &mut a).0.value;
                    let m = mesh.sample_pixel(row, column, false, &mut b).0.value;
                    difference += m - s;
                    sum += s;
                }
            }
            (difference / spp as f64, sum / spp as f64)
        })
        .collect();
    let (d, se) = mean_se(&batches.iter().map(|b| b.0).collect::<Vec<_>>());
    let (s, _) = mean_se(&batches.iter().map(|b| b.1).collect::<Vec<_>>());
    (d, se, s)
}

/// The icosphere of 1 to 4 subdivisions against the sphere it is inscribed in (R = 1.5 mm, sigma_a
/// 0.05, sigma_s 1 mm^-1, eta = 1, directional light at 45 degrees from the camera). The geometry's
/// error is ~ h^2 (the sagitta; docs/meshes.md: the volume's deficit falls 3.7-4.0 times per
/// subdivision), so the systematic difference of the image sums must fall about 4 times per
/// subdivision while it is resolved; at 4 subdivisions an independent render agrees with the sphere's
/// pixel by pixel (rms z near 1).
#[test]
fn an_icosphere_converges_to_the_sphere() {
    let dir = tempfile::tempdir().unwrap();
    let material = Material::new(0.05, 1.0, 0.0, 1.0).unwrap();
    let sphere = Renderer::new(&scene(None), &material).unwrap();
    let mut previous: Option<f64> = None;
    for subdivisions in 1..=4 {
        let mesh_scene = icosphere_scene(dir.path(), subdivisions);
        let mesh = Renderer::new(&mesh_scene, &material).unwrap();
        let (d, se, s) = paired_difference(&sphere, &mesh, 32);
        println!(
            "subdivisions {subdivisions}: (mesh - sphere) / sphere = {:+.5} +- {:.5} (z {:+.1})",
            d / s,
            se / s,
            d / se
        );
        // Inscribed: the mesh holds less medium and is lit over a smaller area.
        assert!(d < 0.0 || d.abs() < 4.0 * se, "the icosphere is brighter");
        if let Some(p) = previous.filter(|_| d.abs() > 5.0 * se) {
            let ratio = p / d;
            println!("  the difference fell {ratio:.2} times");
            assert!(
                (2.5..6.5).contains(&ratio),
                "subdivisions {subdivisions}: the difference fell {ratio} times, not about 4"
            );
        }
        previous = Some(d);
    }
    // Pixel by pixel at 4 subdivisions, independent seeds.
    let settings = |seed| RenderSettings {
        spp: 1024,
        batches: 16,
        seed,
        ..RenderSettings::default()
    };
    let mesh = Renderer::new(&icosphere_scene(dir.path(), 4), &material).unwrap();
    let a = sphere.render(&settings(1), true).unwrap();
    let b = mesh.render(&settings(2), true).unwrap();
    let mask = b.radiance.mask.clone();
    let z: Vec<f64> = (0..mask.len())
        .filter(|&p| mask[p])
        .map(|p| {
            (b.radiance.values[p] - a.radiance.values[p])
                / (a.stderr[p].powi(2) + b.stderr[p].powi(2)).sqrt()
        })
        .collect();
    let rms = (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt();
    let max = z.iter().fold(0.0f64, |m, z| m.max(z.abs()));
    println!(
        "4 subdivisions: rms z {rms:.3}, max |z| {max:.2} over {} pixels",
        z.len()
    );
    assert!((0.75..1.3).contains(&rms), "rms z {rms}");
    assert!(max < 5.0, "max |z| {max}");
}

/// Energy balance with `sigma_a = 0` on a non-convex mesh (a torus, light from a tilted direction):
/// all the light the beam loses to scattering leaves the object. The power the beam loses is
/// `E0 int (1 - exp(-sigma_t l(x))) dA` over the plane across the beam, `l(x)` the length of the
/// light's ray inside the torus (in one or two pieces; by the mesh's own ray queries on a jittered
/// grid); the power that leaves is `int int L dA dw` from the renderer's camera paths (a uniform
/// direction, a uniform point of the disk of the bounding radius across it). A path that left the
/// torus and missed its other side, or a shadow ray that missed a piece, would break the balance.
#[test]
fn a_torus_without_absorption_conserves_energy() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("torus.obj");
    Mesh::torus(1.0, 0.45, 48, 24)
        .unwrap()
        .write_obj(&path)
        .unwrap();
    let toml = format!(
        "[mesh]\npath = {:?}\n[light]\ndirection = [0.5, 0.2, 1.0]\nirradiance = 1.7\n[camera]\nextent = 3.2\n[material]\neta = 1.0\n",
        path.display().to_string()
    );
    let scene = Scene::from_toml(&toml).unwrap();
    let Body::Mesh(m) = &scene.body else {
        panic!("a mesh scene")
    };
    let (w_l, e0) = scene.directional_light().unwrap();
    let bound = m.radius;
    for (k, sigma_s) in [0.5, 3.0].into_iter().enumerate() {
        let material = Material::new(0.0, sigma_s, 0.0, 1.0).unwrap();
        let renderer = Renderer::new(&scene, &material).unwrap();
        let mesh = renderer.tracer().mesh.as_ref().unwrap();
        // The power in: 16 jittered grids of 64 x 64 over the square around the disk across the beam.
        let (e1, e2) = basis(w_l);
        let grid = 64;
        let inputs: Vec<f64> = (0..16u64)
            .into_par_iter()
            .map(|batch| {
                let mut rng = stream2(11 + k as u64, batch, 0);
                let cell = 2.0 * bound / grid as f64;
                let mut sum = 0.0;
                for i in 0..grid {
                    for j in 0..grid {
                        let x = -bound + cell * (i as f64 + rng.random::<f64>());
                        let y = -bound + cell * (j as f64 + rng.random::<f64>());
                        let start = x * e1 + y * e2 + 2.0 * bound * w_l;
                        let l = mesh.inside_length(start, -w_l);
                        sum += -(-sigma_s * l).exp_m1() * cell * cell;
                    }
                }
                e0 * sum
            })
            .collect();
        let (power_in, se_in) = mean_se(&inputs);
        // The power out.
        let outputs: Vec<f64> = (0..16u64)
            .into_par_iter()
            .map(|batch| {
                let mut rng = stream2(21 + k as u64, batch, 1);
                let samples = 2000;
                let mut sum = 0.0;
                for _ in 0..samples {
                    let w = unit(&mut rng);
                    let (f1, f2) = basis(w);
                    let rho = bound * rng.random::<f64>().sqrt();
                    let phi: f64 = rng.random_range(0.0..TAU);
                    let start = rho * (phi.cos() * f1 + phi.sin() * f2) + 2.0 * bound * w;
                    if let Some(hit) = scene.body.intersect(start, -w) {
                        sum += renderer
                            .tracer()
                            .radiance(hit.point, hit.normal, w, &mut rng)
                            .value;
                    }
                }
                4.0 * PI * PI * bound * bound * sum / samples as f64
            })
            .collect();
        let (power_out, se_out) = mean_se(&outputs);
        let z = (power_out - power_in) / (se_in * se_in + se_out * se_out).sqrt();
        println!(
            "torus, sigma_s {sigma_s}: Phi_out / Phi_in = {:.4} +- {:.4} (z {z:+.2})",
            power_out / power_in,
            se_out / power_in
        );
        assert!(
            z.abs() < 4.0,
            "Phi_out {power_out} +- {se_out}, Phi_in {power_in} +- {se_in}"
        );
    }
}

/// The white furnace on the torus: with `sigma_a = 0` in a constant environment every camera ray sees
/// the environment's radiance, scattered plus unscattered (the unscattered part `exp(-sigma_t l) L`
/// with `l` the ray's whole length inside, over both pieces where it crosses the torus twice).
#[test]
fn a_torus_in_a_white_furnace_is_invisible() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("torus.obj");
    Mesh::torus(1.0, 0.45, 48, 24)
        .unwrap()
        .write_obj(&path)
        .unwrap();
    let toml = format!(
        "[mesh]\npath = {:?}\n[light]\nkind = \"constant\"\nradiance = 2.0\n[camera]\nwidth = 12\nheight = 12\nextent = 3.2\ndirection = [1.0, 0.0, 0.3]\n[material]\neta = 1.0\n",
        path.display().to_string()
    );
    let scene = Scene::from_toml(&toml).unwrap();
    let material = Material::new(0.0, 2.0, 0.0, 1.0).unwrap();
    let renderer = Renderer::new(&scene, &material).unwrap();
    let settings = RenderSettings {
        spp: 512,
        batches: 16,
        unscattered: true,
        ..RenderSettings::default()
    };
    let r = renderer.render(&settings, true).unwrap();
    let (unscattered, _) = r.unscattered.as_ref().unwrap();
    let mask = &r.radiance.mask;
    let mut z = Vec::new();
    let mut twice = 0;
    let mesh = renderer.tracer().mesh.as_ref().unwrap();
    let width = scene.camera.width;
    for p in (0..mask.len()).filter(|&p| mask[p]) {
        let total = r.radiance.values[p] + unscattered.values[p];
        z.push((total - 2.0) / r.stderr[p]);
        // The centre ray's crossings of the surface: 4 where it passes through both sides.
        let v = scene.pixel_view(p / width, p % width).unwrap();
        let mut crossings = 1;
        let mut x = v.xo;
        while let Some(hit) = mesh.next(x, -v.wo) {
            crossings += 1;
            x = hit.point;
        }
        twice += usize::from(crossings == 4);
    }
    let rms = (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt();
    let max = z.iter().fold(0.0f64, |m, z| m.max(z.abs()));
    println!(
        "white furnace: rms z {rms:.3}, max |z| {max:.2} over {} pixels",
        z.len()
    );
    println!("{twice} pixels' centre rays cross the torus twice");
    assert!(twice > 5, "only {twice} centre rays cross the torus twice");
    // Against an exact value with 16 batches z follows a t distribution: rms sqrt(15/13) = 1.07.
    assert!((0.75..1.35).contains(&rms), "rms z {rms}");
    assert!(max < 5.5, "max |z| {max}");
}
