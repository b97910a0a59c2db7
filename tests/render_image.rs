//! Whole images: index-matched single scattering against numerical quadrature, the mirror symmetry of the
//! default scene, unbiasedness of the variance reductions, and determinism whatever the thread count.
//!
//! Every image comparison uses the statistic of the validation plan over the pixels whose centre ray hits
//! the sphere: `z = (a - b) / sqrt(se_a^2 + se_b^2)`, pass if max |z| < 5, rms z in [0.8, 1.25] and the
//! sums agree within 4 combined standard errors; standard errors come from 16 independent batches.

use crate::render_support;

use render_support::{ZStats, to_sphere};
use sssfit::material::Material;
use sssfit::numerics::gauss_legendre_on;
use sssfit::render::{RenderSettings, Rendered, Renderer};
use sssfit::scene::{Mirror, Scene};
use std::f64::consts::PI;

fn renderer(toml: &str, sigma_a: f64, sigma_s: f64) -> Renderer {
    let scene = Scene::from_toml(toml).unwrap();
    let material = Material::new(sigma_a, sigma_s, scene.g, scene.eta).unwrap();
    Renderer::new(&scene, &material).unwrap()
}

/// The z statistics of two renders `a` and `b` over the pixels that `keep` selects.
fn agreement(a: &Rendered, b: &Rendered, keep: impl Fn(usize) -> bool) -> ZStats {
    ZStats::new(
        &a.radiance.values,
        &a.stderr,
        &b.radiance.values,
        &b.stderr,
        keep,
    )
}

fn settings(spp: u64, seed: u64) -> RenderSettings {
    RenderSettings {
        spp,
        batches: 16,
        seed,
        ..RenderSettings::default()
    }
}

/// Henyey-Greenstein, written out.
fn hg(g: f64, cos: f64) -> f64 {
    (1.0 - g * g) / (4.0 * PI * (1.0 + g * g - 2.0 * g * cos).powf(1.5))
}

/// Single scattering along the centre ray of every pixel of an index-matched sphere:
/// `L = int_0^T sigma_s p(-l . w_o) E0 exp(-sigma_t s(y)) exp(-sigma_t t) dt`, `y = x_o - t w_o`, where
/// `s(y)` is the distance from `y` to the surface toward the light.
fn single_scattering(scene: &Scene, sigma_a: f64, sigma_s: f64) -> Vec<f64> {
    let (w_l, e0) = scene.directional_light().unwrap();
    let (c, radius) = (
        scene.sphere("the test").unwrap().center,
        scene.sphere("the test").unwrap().radius,
    );
    let sigma_t = sigma_a + sigma_s;
    let (w, h) = (scene.camera.width, scene.camera.height);
    (0..w * h)
        .map(|p| {
            let Some(v) = scene.pixel_view(p / w, p % w) else {
                return 0.0;
            };
            let length = to_sphere(v.xo, -v.wo, c, radius);
            let phase = hg(scene.g, -w_l.dot(v.wo));
            let mut sum = 0.0;
            for i in 0..32 {
                let (lo, hi) = (length * i as f64 / 32.0, length * (i + 1) as f64 / 32.0);
                for (t, wt) in gauss_legendre_on(8, lo, hi) {
                    let y = v.xo - t * v.wo;
                    let s = to_sphere(y, w_l, c, radius);
                    sum += wt * (-sigma_t * (s + t)).exp();
                }
            }
            sigma_s * phase * e0 * sum
        })
        .collect()
}

fn compare_single_scattering(toml: &str, sigma_a: f64, sigma_s: f64, what: &str) {
    let r = renderer(toml, sigma_a, sigma_s);
    let single = RenderSettings {
        max_order: Some(1),
        ..settings(1024, 1)
    };
    let out = r.render(&single, true).unwrap();
    let reference = single_scattering(r.scene(), sigma_a, sigma_s);
    let zeros = vec![0.0; reference.len()];
    let mask = &out.radiance.mask;
    let stats = ZStats::new(&out.radiance.values, &out.stderr, &reference, &zeros, |p| {
        mask[p]
    });
    println!("{what}: {stats:?}");
    stats.assert_agree(what);
    // Background pixels are exactly 0.
    assert!(
        out.radiance
            .values
            .iter()
            .zip(mask)
            .all(|(v, m)| *m || *v == 0.0)
    );
}

#[test]
fn index_matched_single_scattering_matches_quadrature_orthographic() {
    let toml = "[sphere]\nradius = 2.0\n[camera]\nwidth = 24\nheight = 20\n[material]\neta = 1.0\ng = 0.5\n";
    compare_single_scattering(toml, 0.1, 0.6, "orthographic, g = 0.5");
}

#[test]
fn index_matched_single_scattering_matches_quadrature_pinhole() {
    let toml = "[sphere]\nradius = 1.5\ncenter = [0.5, -0.3, 0.2]\n[light]\ndirection = [0.2, 0.3, 1.0]\nirradiance = 2.0\n\
                [camera]\nkind = \"pinhole\"\ndistance = 8.0\nfov_deg = 25.0\ndirection = [0.9, 0.2, 0.5]\nwidth = 20\nheight = 24\n\
                [material]\neta = 1.0\n";
    compare_single_scattering(toml, 0.3, 1.0, "pinhole, tilted light, off-centre sphere");
}

/// Pixels of the first half of an image beside their mirror pixels, with standard errors.
#[derive(Default)]
struct Pairs {
    a: Vec<f64>,
    se_a: Vec<f64>,
    b: Vec<f64>,
    se_b: Vec<f64>,
    both_on_sphere: Vec<bool>,
}

fn mirror_pairs(out: &Rendered, mirror: Mirror) -> Pairs {
    let img = &out.radiance;
    let (w, h) = (img.width, img.height);
    let mut pairs = Pairs::default();
    for row in 0..h {
        for col in 0..w {
            let (r2, c2) = mirror.partner(row, col, w, h);
            if (r2, c2) == (row, col) || !mirror.is_primary(row, col, w, h) {
                continue;
            }
            let (p, q) = (row * w + col, r2 * w + c2);
            pairs.a.push(img.values[p]);
            pairs.se_a.push(out.stderr[p]);
            pairs.b.push(img.values[q]);
            pairs.se_b.push(out.stderr[q]);
            pairs.both_on_sphere.push(img.mask[p] && img.mask[q]);
        }
    }
    pairs
}

#[test]
fn the_default_scene_is_mirror_symmetric() {
    // The plane of light and camera maps onto the middle row: rows i and H - 1 - i see mirror points.
    for (radius, sigma_a, sigma_s) in [(1.0, 0.05, 1.0), (20.0, 0.01, 0.3)] {
        let toml = format!("[sphere]\nradius = {radius}\n[camera]\nwidth = 24\nheight = 24\n");
        let r = renderer(&toml, sigma_a, sigma_s);
        let mirror = r
            .scene()
            .mirror()
            .expect("the default scene has a mirror symmetry");
        assert_eq!(mirror, Mirror::Rows);
        let out = r.render(&settings(256, 2), true).unwrap();
        let p = mirror_pairs(&out, mirror);
        let stats = ZStats::new(&p.a, &p.se_a, &p.b, &p.se_b, |i| p.both_on_sphere[i]);
        println!("R {radius}: {stats:?}");
        stats.assert_agree(&format!("mirror symmetry, R {radius}"));
    }
}

#[test]
fn the_variance_reductions_do_not_change_the_image() {
    // Forced collisions, local chord probabilities (thin) and the weight window (thick) against plain
    // path tracing with Russian roulette only: the same expected image.
    for (radius, sigma_a, sigma_s, spp) in [(1.0, 0.01, 0.3, 1024), (30.0, 0.01, 0.3, 256)] {
        let toml = format!("[sphere]\nradius = {radius}\n[camera]\nwidth = 16\nheight = 16\n");
        let fast = renderer(&toml, sigma_a, sigma_s);
        assert!(fast.tracer().shares.is_some() || fast.tracer().importance.is_some());
        let mut plain = fast.clone();
        let t = plain.tracer_mut();
        (t.importance, t.shares, t.force_below) = (None, None, 0.0);
        let a = fast.render(&settings(spp, 3), true).unwrap();
        let b = plain.render(&settings(spp, 4), true).unwrap();
        let mask = &a.radiance.mask;
        let stats = agreement(&a, &b, |p| mask[p]);
        println!("R {radius}: {stats:?}");
        stats.assert_agree(&format!("variance reductions, R {radius}"));
    }
}

#[test]
fn the_image_does_not_depend_on_the_thread_count() {
    let toml = "[sphere]\nradius = 3.0\n[camera]\nwidth = 12\nheight = 10\n";
    let r = renderer(toml, 0.05, 1.0);
    let s = RenderSettings {
        spp: 32,
        batches: 4,
        seed: 9,
        jitter: true,
        ..RenderSettings::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| r.render(&s, true).unwrap())
    };
    let (one, two, three) = (run(1), run(2), run(3));
    for other in [&two, &three] {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one.radiance.values), bits(&other.radiance.values));
        assert_eq!(bits(&one.stderr), bits(&other.stderr));
        assert_eq!(one.vertices, other.vertices);
    }
    // Another seed gives another image.
    let other_seed = r.render(&RenderSettings { seed: 10, ..s }, true).unwrap();
    assert_ne!(one.radiance.values, other_seed.radiance.values);
}

/// The image and standard errors of the batch-major layout that the renderer had before its rounds:
/// batch after batch, every pixel's `spp / batches` samples from the stream `(seed, pixel, batch)`
/// summed in order, the batch means folded by Welford's update in batch order.
fn batch_major(r: &Renderer, s: &RenderSettings) -> (Vec<f64>, Vec<f64>) {
    let camera = &r.scene().camera;
    let n = camera.width * camera.height;
    let per_batch = s.spp / s.batches;
    let (mut mean, mut m2) = (vec![0.0f64; n], vec![0.0f64; n]);
    for batch in 0..s.batches {
        let count = (batch + 1) as f64;
        for p in 0..n {
            let mut rng = sssfit::rng::stream2(s.seed, p as u64, batch);
            let mut sum = 0.0;
            for _ in 0..per_batch {
                let (row, column) = (p / camera.width, p % camera.width);
                sum += r.sample_pixel(row, column, s.jitter, &mut rng).0.value;
            }
            let x = sum / per_batch as f64;
            let delta = x - mean[p];
            mean[p] += delta / count;
            m2[p] += delta * (x - mean[p]);
        }
    }
    let b = s.batches as f64;
    let se = m2.iter().map(|m| (m.max(0.0) / (b * (b - 1.0))).sqrt());
    (mean, se.collect())
}

#[test]
fn rounds_give_the_bits_of_the_batch_major_layout() {
    let toml = "[sphere]\nradius = 3.0\n[camera]\nwidth = 12\nheight = 10\n";
    let r = renderer(toml, 0.05, 1.0);
    let s = RenderSettings {
        spp: 48,
        batches: 4,
        seed: 5,
        ..RenderSettings::default()
    };
    let out = r.render(&s, true).unwrap();
    let (mean, se) = batch_major(&r, &s);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&out.radiance.values), bits(&mean));
    assert_eq!(bits(&out.stderr), bits(&se));
    assert!(mean.iter().any(|v| *v > 0.0));
    assert_eq!((out.spp, out.batches, out.time_limited), (48, 4, false));
}

#[test]
fn the_white_furnace_holds_for_any_eta_radius_and_scattering() {
    // sigma_a = 0 under a uniform environment: scattered + glint + straight-through = L_env on every ray
    // that hits the sphere (the analytic unscattered part is exact, so only the scattered image has an
    // error bar).
    for (eta, radius, sigma_s) in [(1.33, 1.0, 0.5), (1.5, 2.0, 3.0), (1.0, 1.0, 2.0)] {
        let toml = format!(
            "[sphere]\nradius = {radius}\n[light]\nkind = \"constant\"\nradiance = 2.0\n\
             [camera]\nwidth = 16\nheight = 16\n[material]\neta = {eta}\n"
        );
        let r = renderer(&toml, 0.0, sigma_s);
        let s = RenderSettings {
            unscattered: true,
            ..settings(1024, 11)
        };
        let out = r.render(&s, true).unwrap();
        let (direct, direct_se) = out.unscattered.as_ref().unwrap();
        assert!(direct_se.iter().all(|s| *s == 0.0));
        let total: Vec<f64> = out
            .radiance
            .values
            .iter()
            .zip(&direct.values)
            .map(|(a, b)| a + b)
            .collect();
        let furnace = vec![2.0; total.len()];
        let zeros = vec![0.0; total.len()];
        let mask = &out.radiance.mask;
        let stats = ZStats::new(&total, &out.stderr, &furnace, &zeros, |p| mask[p]);
        println!("eta {eta} R {radius} sigma_s {sigma_s}: {stats:?}");
        stats.assert_agree(&format!("white furnace, eta {eta}"));
    }
}

#[test]
fn a_mirrored_render_copies_its_primary_half_and_agrees_with_an_unmirrored_one() {
    // The paper's scene (light and camera in the x-z plane) at R = 5 mm: rows i and H - 1 - i are
    // mirror pairs.
    let toml = "[sphere]\nradius = 5.0\n[camera]\nwidth = 24\nheight = 24\n";
    let r = renderer(toml, 0.01, 0.3);
    let mirror = r.scene().mirror().unwrap();
    let mirrored = |seed| RenderSettings {
        mirror: true,
        ..settings(512, seed)
    };
    let m = r.render(&mirrored(5), true).unwrap();
    let same_seed = r.render(&settings(512, 5), true).unwrap();
    let other_seed = r.render(&settings(512, 6), true).unwrap();
    assert_eq!(m.mirror, Some(mirror));
    assert_eq!(same_seed.mirror, None);
    // 1. The primary half is traced with the unmirrored render's streams (the same bits), the other
    //    half is its copy, and the render traced half the paths.
    let (w, h) = (24, 24);
    for p in 0..w * h {
        let (row, col) = (p / w, p % w);
        let (r2, c2) = mirror.partner(row, col, w, h);
        let source = if mirror.is_primary(row, col, w, h) {
            p
        } else {
            r2 * w + c2
        };
        assert_eq!(
            m.radiance.values[p].to_bits(),
            same_seed.radiance.values[source].to_bits()
        );
        assert_eq!(m.stderr[p].to_bits(), same_seed.stderr[source].to_bits());
    }
    assert_eq!(2 * m.paths, same_seed.paths);
    // 2. Against an independent unmirrored render, over every sphere pixel (the copies included): the
    //    same expected image within the standard errors.
    let mask = &m.radiance.mask;
    let all = agreement(&m, &other_seed, |p| mask[p]);
    // The sums over the primary half only: the copies are not independent of their partners.
    let half = agreement(&m, &other_seed, |p| {
        mask[p] && mirror.is_primary(p / w, p % w, w, h)
    });
    println!("mirrored vs unmirrored: all {all:?}, primary half {half:?}");
    assert!(
        all.max_abs < 5.0 && (0.8..=1.25).contains(&all.rms),
        "{all:?}"
    );
    half.assert_agree("mirrored vs unmirrored, primary half");
}

#[test]
fn the_beam_points_do_not_change_the_image_of_a_thin_sphere() {
    // R = 1 mm, sigma_t R = 0.3: the beam connection alone against its combination with the beam
    // points by multiple importance sampling, the same expected image.
    let toml = "[sphere]\nradius = 1.0\n[camera]\nwidth = 16\nheight = 16\n";
    for sigma_a in [0.001, 0.01] {
        let connection = renderer(toml, sigma_a, 0.3);
        assert!(!connection.tracer().beam_points, "off by default");
        let mut both = connection.clone();
        both.tracer_mut().beam_points = true;
        let a = both.render(&settings(2048, 11), true).unwrap();
        let b = connection.render(&settings(2048, 12), true).unwrap();
        let mask = &a.radiance.mask;
        let stats = agreement(&a, &b, |p| mask[p]);
        println!("sigma_a {sigma_a}: {stats:?}");
        stats.assert_agree(&format!("beam points, sigma_a {sigma_a}"));
    }
}

/// The image at a higher absorption, reweighted from the paths of a lower one
/// (`RenderSettings::reweight_sigma_a`), against a direct render at that absorption with other
/// streams: the paper's two ground truths (sigma_a 0.001 and 0.01, sigma_s 0.3), on a thin sphere
/// (forced collisions, chord probabilities) and a thick one (the weight window).
#[test]
fn an_absorption_reweighted_from_the_same_paths_agrees_with_a_direct_render() {
    for (radius, spp) in [(1.0, 1024), (30.0, 256)] {
        let toml = format!("[sphere]\nradius = {radius}\n[camera]\nwidth = 16\nheight = 16\n");
        let low = renderer(&toml, 0.001, 0.3);
        let high = renderer(&toml, 0.01, 0.3);
        let both = low
            .render(
                &RenderSettings {
                    reweight_sigma_a: Some(0.01),
                    ..settings(spp, 3)
                },
                true,
            )
            .unwrap();
        // The paths and the image at the material's own absorption are those of a plain render.
        let plain = low.render(&settings(spp, 3), true).unwrap();
        assert_eq!(both.radiance.values, plain.radiance.values);
        let (image, stderr) = both.reweighted.clone().unwrap();
        let direct = high.render(&settings(spp, 4), true).unwrap();
        let mask = &direct.radiance.mask;
        let stats = ZStats::new(
            &image.values,
            &stderr,
            &direct.radiance.values,
            &direct.stderr,
            |p| mask[p],
        );
        println!("R {radius}: {stats:?}");
        stats.assert_agree(&format!("reweighted absorption, R {radius}"));
        // More absorption, less light, in every pixel.
        assert!((0..mask.len()).all(|p| image.values[p] <= both.radiance.values[p]));
    }
}

/// Reweighting to the material's own absorption is the render itself, bit for bit (every weight is
/// `exp(0) = 1`), and an absorption below the material's, a NaN, or a split render are refused by name.
#[test]
fn reweighting_to_the_same_absorption_is_the_render_itself_and_bad_ones_are_refused() {
    let toml = "[sphere]\nradius = 5\n[camera]\nwidth = 8\nheight = 8\n";
    let r = renderer(toml, 0.01, 0.3);
    let with = |a: f64| RenderSettings {
        reweight_sigma_a: Some(a),
        ..settings(32, 1)
    };
    let same = r.render(&with(0.01), true).unwrap();
    let (image, stderr) = same.reweighted.unwrap();
    assert_eq!(image.values, same.radiance.values);
    assert_eq!(stderr, same.stderr);
    for bad in [0.005, f64::NAN, -1.0] {
        let e = r.render(&with(bad), true).unwrap_err().to_string();
        assert!(e.contains("reweight") && e.contains("sigma"), "{e}");
    }
    let e = r.render_batches(&with(0.02), 0..2, true).unwrap_err();
    assert!(e.to_string().contains("split by batches"), "{e}");
}
