//! The derivatives of the renderer's estimate and the path model (docs/path-model.md): the derivative
//! channels against a closed form (index-matched single scattering) and against central differences of
//! the expected image; the reweighted model at its reference against the render of the same paths, and
//! away from it against fresh renders at nearby coefficients; a record stopped by its time limit against
//! the record without one at the samples it made.

use crate::render_support;

use render_support::{ZStats, to_sphere};
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::numerics::gauss_legendre_on;
use sssfit::path_model::PathModel;
use sssfit::path_model::record::{PixelRecord, RecordError, RecordSettings, record_pixels};
use sssfit::progress::Progress;
use sssfit::render::{RenderSettings, Rendered, Renderer};
use sssfit::scalar::{Grad2, grad2_parts};
use sssfit::scene::Scene;
use std::f64::consts::PI;
use std::time::Duration;

fn scene(toml: &str) -> Scene {
    Scene::from_toml(toml).unwrap()
}

fn material(scene: &Scene, sigma_a: f64, sigma_s: f64) -> Material {
    Material::new(sigma_a, sigma_s, scene.g, scene.eta).unwrap()
}

fn render(scene: &Scene, sigma: [f64; 2], settings: &RenderSettings) -> Rendered {
    Renderer::new(scene, &material(scene, sigma[0], sigma[1]))
        .unwrap()
        .render(settings, true)
        .unwrap()
}

fn settings(spp: u64, seed: u64) -> RenderSettings {
    RenderSettings {
        spp,
        batches: 16,
        seed,
        gradients: true,
        ..RenderSettings::default()
    }
}

/// Index-matched single scattering along a centre ray and its derivatives (closed form under one
/// quadrature): with `y = x_o - t w_o` and `s(y)` the distance to the surface toward the light,
/// `L = sigma_s p E0 int exp(-sigma_t (s + t)) dt`, `dL/dsigma_a = -sigma_s p E0 int (s + t) exp(..) dt`
/// and `dL/dsigma_s = L / sigma_s + dL/dsigma_a`.
fn single_scattering(scene: &Scene, sigma_a: f64, sigma_s: f64) -> Vec<[f64; 3]> {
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
                return [0.0; 3];
            };
            let length = to_sphere(v.xo, -v.wo, c, radius);
            let g = scene.g;
            let cos = -w_l.dot(v.wo);
            let phase = (1.0 - g * g) / (4.0 * PI * (1.0 + g * g - 2.0 * g * cos).powf(1.5));
            let (mut sum, mut sum_l) = (0.0, 0.0);
            for i in 0..32 {
                let (lo, hi) = (length * i as f64 / 32.0, length * (i + 1) as f64 / 32.0);
                for (t, wt) in gauss_legendre_on(8, lo, hi) {
                    let l = to_sphere(v.xo - t * v.wo, w_l, c, radius) + t;
                    sum += wt * (-sigma_t * l).exp();
                    sum_l += wt * l * (-sigma_t * l).exp();
                }
            }
            let k = sigma_s * phase * e0;
            [k * sum, -k * sum_l, k * sum / sigma_s - k * sum_l]
        })
        .collect()
}

#[test]
fn derivative_channels_match_index_matched_single_scattering() {
    let s = scene(
        "[sphere]\nradius = 2.0\n[camera]\nwidth = 20\nheight = 16\n[material]\neta = 1.0\ng = 0.4\n",
    );
    let (sigma_a, sigma_s) = (0.1, 0.6);
    let out = render(
        &s,
        [sigma_a, sigma_s],
        &RenderSettings {
            max_order: Some(1),
            ..settings(1024, 3)
        },
    );
    let exact = single_scattering(&s, sigma_a, sigma_s);
    let [da, ds] = out.gradients.as_ref().unwrap();
    let mask = &out.radiance.mask;
    for (what, ours, se, k) in [
        ("value", &out.radiance.values, &out.stderr, 0),
        ("dL/dsigma_a", &da.0.values, &da.1, 1),
        ("dL/dsigma_s", &ds.0.values, &ds.1, 2),
    ] {
        let reference: Vec<f64> = exact.iter().map(|e| e[k]).collect();
        let zeros = vec![0.0; reference.len()];
        let stats = ZStats::new(ours, se, &reference, &zeros, |p| mask[p]);
        println!("{what}: {stats:?}");
        stats.assert_agree(what);
    }
}

#[test]
fn derivative_channels_match_central_differences_of_the_expected_image() {
    // eta = 1.33, every order of scattering, 12 x 12 pixels of a sphere of optical radius 2.1.
    let s = scene("[sphere]\nradius = 2.0\n[camera]\nwidth = 12\nheight = 12\nextent = 4.4\n");
    let sigma = [0.05, 1.0];
    let spp = 4096;
    let centre = render(&s, sigma, &settings(spp, 11));
    let [da, ds] = centre.gradients.as_ref().unwrap();
    let mask = &centre.radiance.mask;
    for (i, (what, channel)) in [("dL/dsigma_a", da), ("dL/dsigma_s", ds)]
        .iter()
        .enumerate()
    {
        // The same seeds on both sides: the difference is less noisy than two independent renders, so
        // its combined standard error is an upper bound and only the upper limits of the test apply.
        let h = 0.1 * sigma[i];
        let mut plus = sigma;
        let mut minus = sigma;
        plus[i] += h;
        minus[i] -= h;
        let (a, b) = (
            render(&s, plus, &settings(spp, 12)),
            render(&s, minus, &settings(spp, 12)),
        );
        let fd: Vec<f64> = (0..a.radiance.values.len())
            .map(|p| (a.radiance.values[p] - b.radiance.values[p]) / (2.0 * h))
            .collect();
        let se_fd: Vec<f64> = (0..fd.len())
            .map(|p| (a.stderr[p].powi(2) + b.stderr[p].powi(2)).sqrt() / (2.0 * h))
            .collect();
        let stats = ZStats::new(&channel.0.values, &channel.1, &fd, &se_fd, |p| mask[p]);
        println!("{what}: {stats:?}");
        assert!(
            stats.count > 50 && stats.max_abs < 5.0 && stats.rms < 1.25 && stats.sum_z.abs() < 4.0,
            "{what}: {stats:?}"
        );
        // The truncation error of the central difference, h^2 L''' / 6, is far below the noise: the sums
        // agree to a few per cent.
        let (sum_d, sum_fd): (f64, f64) = (0..fd.len())
            .filter(|&p| mask[p])
            .map(|p| (channel.0.values[p], fd[p]))
            .fold((0.0, 0.0), |(x, y), (a, b)| (x + a, y + b));
        assert!(
            (sum_d / sum_fd - 1.0).abs() < 0.05,
            "{what}: sum {sum_d} vs {sum_fd}"
        );
    }
}

/// The paper's default view of a small sphere at eta = 1.33, 16 x 16 pixels.
const SMALL: &str = "[sphere]\nradius = 3.0\n[camera]\nwidth = 16\nheight = 16\nextent = 6.6\n";

fn record(scene: &Scene, sigma: [f64; 2], spp: u64, seed: u64) -> PathModel {
    let settings = RecordSettings {
        spp,
        batches: 16,
        seed,
        max_bytes: 1 << 30,
        time_limit: None,
    };
    PathModel::record(
        scene,
        &material(scene, sigma[0], sigma[1]),
        settings,
        &Progress::hidden(),
    )
    .unwrap()
}

#[test]
fn at_its_reference_the_path_model_is_the_render_of_the_same_paths() {
    let s = scene(SMALL);
    let sigma = [0.02, 0.8];
    let out = render(&s, sigma, &settings(256, 5));
    let model = record(&s, sigma, 256, 5);
    let (values, jacobian, variance) = model.predict(&material(&s, sigma[0], sigma[1]));
    let [da, ds] = out.gradients.as_ref().unwrap();
    // The computed pixels traced the render's own streams; the f32 storage rounds by 6e-8.
    for &p in model.computed_pixels() {
        let close = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-6 * scale;
        let v = out.radiance.values[p];
        assert!(close(values[p], v, v), "pixel {p}: {} vs {v}", values[p]);
        let scale_a = da.0.values[p].abs() + v / sigma[0];
        let scale_s = ds.0.values[p].abs() + v / sigma[1];
        assert!(close(jacobian[p][0], da.0.values[p], scale_a), "pixel {p}");
        assert!(close(jacobian[p][1], ds.0.values[p], scale_s), "pixel {p}");
        let se = out.stderr[p];
        assert!(
            (variance[p].sqrt() - se).abs() <= 1e-5 * se.max(1e-300),
            "pixel {p}: {} vs {se}",
            variance[p].sqrt()
        );
    }
    // The mirror partners take the values of their computed pixels.
    let mask = s.object_mask();
    assert!(model.computed_pixels().len() < mask.iter().filter(|m| **m).count());
    assert!(
        model
            .sources()
            .iter()
            .zip(&mask)
            .all(|(src, m)| src.is_some() == *m)
    );
}

#[test]
fn the_reweighted_model_agrees_with_fresh_renders_at_nearby_coefficients() {
    let s = scene(SMALL);
    let reference = [0.02, 0.8];
    let model = record(&s, reference, 1024, 21);
    for (k, sigma) in [[0.03, 0.8], [0.02, 0.7], [0.014, 0.9]]
        .into_iter()
        .enumerate()
    {
        let m = material(&s, sigma[0], sigma[1]);
        let (values, _, variance) = model.predict(&m);
        let se: Vec<f64> = variance.iter().map(|v| v.sqrt()).collect();
        let fresh = render(&s, sigma, &settings(1024, 40 + k as u64));
        // Only the computed pixels are independent (their mirror partners repeat them).
        let computed: std::collections::HashSet<usize> =
            model.computed_pixels().iter().copied().collect();
        let stats = ZStats::new(&values, &se, &fresh.radiance.values, &fresh.stderr, |p| {
            computed.contains(&p)
        });
        let ess = model.relative_ess(&m);
        println!("{sigma:?}: relative ESS {ess:.3}, {stats:?}");
        stats.assert_agree(&format!("{sigma:?}"));
        assert!(model.trusts(&m), "{sigma:?}: relative ESS {ess}");
    }
}

#[test]
fn the_fast_jacobian_equals_the_generic_dual_evaluation() {
    let s = scene(SMALL);
    let model = record(&s, [0.02, 0.8], 64, 2);
    let m = material(&s, 0.026, 0.74);
    let (values, jacobian) = model.value_and_jacobian(&m);
    let duals: Vec<Grad2> = model.evaluate(&sssfit::derivatives::seed_sigma(&m));
    for (p, d) in duals.iter().enumerate() {
        let scale = values[p].abs() + 1e-300;
        assert!((d.re - values[p]).abs() <= 1e-12 * scale, "pixel {p}");
        let g = grad2_parts(d);
        for i in 0..2 {
            let tol = 1e-11 * (jacobian[p][i].abs() + values[p] / [m.sigma_a, m.sigma_s][i]);
            assert!(
                (g[i] - jacobian[p][i]).abs() <= tol + 1e-300,
                "pixel {p}: {g:?} vs {:?}",
                jacobian[p]
            );
        }
    }
}

#[test]
fn the_trust_falls_as_the_material_moves_away() {
    let s = scene(SMALL);
    let model = record(&s, [0.02, 0.8], 64, 2);
    let at = |a: f64, b: f64| model.relative_ess(&material(&s, a, b));
    assert!((at(0.02, 0.8) - 1.0).abs() < 1e-12);
    // Along each coefficient the relative effective sample size falls monotonically.
    let along_a: Vec<f64> = [0.02, 0.03, 0.05, 0.1, 0.3]
        .iter()
        .map(|&a| at(a, 0.8))
        .collect();
    let along_s: Vec<f64> = [0.8, 1.0, 1.3, 2.0, 4.0]
        .iter()
        .map(|&b| at(0.02, b))
        .collect();
    for series in [&along_a, &along_s] {
        assert!(
            series.windows(2).all(|w| w[1] <= w[0] + 1e-12),
            "{series:?}"
        );
    }
    assert!(*along_s.last().unwrap() < 0.5, "{along_s:?}");
    assert!(!model.trusts(&material(&s, 0.02, 4.0)));
}

#[test]
fn a_record_that_does_not_fit_in_memory_is_refused() {
    let s = scene(SMALL);
    let settings = RecordSettings {
        spp: 64,
        batches: 16,
        seed: 1,
        max_bytes: 100_000,
        time_limit: None,
    };
    let m = material(&s, 0.02, 0.8);
    match PathModel::record(&s, &m, settings, &Progress::hidden()) {
        Err(sssfit::path_model::PathModelError::Record(e @ RecordError::Memory { .. })) => {
            let message = e.to_string();
            assert!(message.contains("above the limit"), "{message}");
        }
        other => panic!("expected a memory error, got {other:?}"),
    }
    let below_one = Scene::from_toml("[sphere]\nradius = 3.0\n[material]\neta = 0.8\n").unwrap();
    let m = material(&below_one, 0.02, 0.8);
    let err = PathModel::record(
        &below_one,
        &m,
        RecordSettings::default(),
        &Progress::hidden(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("eta"), "{err}");
}

/// Every bit of a pixel record: its groups, lengths, weights and scale.
fn record_bits(r: &PixelRecord) -> (Vec<[u32; 5]>, Vec<u32>, Vec<u32>, u64) {
    let groups = r
        .groups
        .iter()
        .map(|g| [g.batch, g.n, g.start, g.min_l.to_bits(), g.max_l.to_bits()])
        .collect();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect();
    (
        groups,
        bits(&r.lengths),
        bits(&r.weights),
        r.scale.to_bits(),
    )
}

/// The settings of a record of 16 billion samples per pixel in 16 batches (days of work) from `seed`,
/// stopped by the time `limit` after some rounds.
fn cut_by(seed: u64, limit: Duration) -> RecordSettings {
    RecordSettings {
        spp: 16_000_000_000,
        batches: 16,
        seed,
        max_bytes: 1 << 30,
        time_limit: Some(limit),
    }
}

#[test]
fn a_record_stopped_by_its_time_limit_is_the_record_of_the_samples_it_made() {
    let s = scene(SMALL);
    let m = material(&s, 0.02, 0.8);
    let renderer = Renderer::new(&s, &m).unwrap();
    let mask = s.object_mask();
    let pixels: Vec<usize> = (0..mask.len()).filter(|&k| mask[k]).collect();
    let limited = cut_by(9, Duration::from_millis(300));
    let (cut, stats) = record_pixels(&renderer, &pixels, &limited, &Progress::hidden()).unwrap();
    println!("{stats:?}");
    assert!(stats.time_limited, "{stats:?}");
    // Every batch holds the same number of samples, at least one.
    assert!(stats.spp >= 16 && stats.spp.is_multiple_of(16) && stats.spp < limited.spp);
    assert_eq!(stats.paths, pixels.len() as u64 * stats.spp);
    for r in &cut {
        let batches: Vec<u32> = r.groups.iter().map(|g| g.batch).collect();
        assert!(batches.windows(2).all(|w| w[0] <= w[1]), "{batches:?}");
        assert_eq!(r.groups.last().unwrap().batch, 16);
    }
    // The record without a limit at the samples made: the same bits, pixel by pixel.
    let full = RecordSettings {
        spp: stats.spp,
        time_limit: None,
        ..limited
    };
    let (whole, full_stats) =
        record_pixels(&renderer, &pixels, &full, &Progress::hidden()).unwrap();
    assert!(!full_stats.time_limited);
    assert_eq!(full_stats.spp, stats.spp);
    assert_eq!(cut.len(), whole.len());
    for (k, (a, b)) in cut.iter().zip(&whole).enumerate() {
        assert_eq!(record_bits(a), record_bits(b), "pixel {}", pixels[k]);
    }
    assert_eq!(
        (stats.vertices, stats.contributions, stats.bytes),
        (
            full_stats.vertices,
            full_stats.contributions,
            full_stats.bytes
        )
    );
}

#[test]
fn a_path_model_stopped_by_its_time_limit_predicts_with_the_samples_it_holds() {
    let s = scene(SMALL);
    let m = material(&s, 0.02, 0.8);
    let settings = cut_by(3, Duration::from_millis(100));
    let limited = PathModel::record(&s, &m, settings, &Progress::hidden()).unwrap();
    let held = limited.settings().spp;
    assert!(limited.statistics().time_limited && held == limited.statistics().spp);
    let full = PathModel::record(
        &s,
        &m,
        RecordSettings {
            spp: held,
            time_limit: None,
            ..settings
        },
        &Progress::hidden(),
    )
    .unwrap();
    // The image is normalised by the samples held, not those asked for: the same values, Jacobian
    // and variance at the reference and away from it.
    for at in [m, material(&s, 0.025, 0.7)] {
        let (a, b) = (limited.predict(&at), full.predict(&at));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.0), bits(&b.0));
        assert_eq!(bits(&a.2), bits(&b.2));
        let flat = |j: &[[f64; 2]]| j.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(flat(&a.1), flat(&b.1));
        assert!(a.0.iter().any(|v| *v > 0.0));
    }
}

fn snapshot(scene: &Scene, sigma: [f64; 2], spp: u64, seed: u64) -> PathModel {
    let settings = RecordSettings {
        spp,
        batches: 16,
        seed,
        max_bytes: 1 << 30,
        time_limit: None,
    };
    let m = material(scene, sigma[0], sigma[1]);
    PathModel::snapshot(scene, &m, settings, &Progress::hidden()).unwrap()
}

/// The largest difference between two models' values over the sphere, relative to the largest value,
/// and likewise of each derivative relative to its largest.
fn largest_differences(a: &PathModel, b: &PathModel, m: &Material) -> [f64; 3] {
    let (va, ja, _) = a.predict(m);
    let (vb, jb, _) = b.predict(m);
    let rel = |x: &dyn Fn(usize) -> (f64, f64)| {
        let scale = (0..va.len()).map(|p| x(p).0.abs()).fold(0.0, f64::max);
        (0..va.len())
            .map(|p| (x(p).0 - x(p).1).abs())
            .fold(0.0, f64::max)
            / scale
    };
    [
        rel(&|p| (va[p], vb[p])),
        rel(&|p| (ja[p][0], jb[p][0])),
        rel(&|p| (ja[p][1], jb[p][1])),
    ]
}

#[test]
fn a_snapshot_is_the_record_of_the_same_paths_to_second_order() {
    // The same streams: at the reference the two are one estimate (the record's f32 storage rounds
    // by 6e-8); away from it the snapshot's error is of third order in the step.
    let s = scene(SMALL);
    let sigma = [0.02, 0.8];
    let (rec, snap) = (record(&s, sigma, 256, 9), snapshot(&s, sigma, 256, 9));
    assert!(snap.is_snapshot() && !rec.is_snapshot());
    assert_eq!(snap.statistics().paths, rec.statistics().paths);
    let at = |f: f64| material(&s, sigma[0] * f, sigma[1] * f);
    let d0 = largest_differences(&rec, &snap, &at(1.0));
    assert!(d0.iter().all(|d| *d < 1e-6), "{d0:?}");
    let (_, _, var_rec) = rec.predict(&at(1.0));
    let (_, _, var_snap) = snap.predict(&at(1.0));
    for &p in rec.computed_pixels() {
        assert!((var_rec[p] - var_snap[p]).abs() <= 1e-5 * var_rec[p] + 1e-300);
    }
    // Both coefficients 2% and 4% off: the values' error grows about 8 times (third order), the
    // derivatives' about 4 times (second order); at 2% the values' is far below the noise of a pixel
    // of a 256-spp record (some percent). Measured: 2.3e-5 and 1.8e-4; 3e-3 and 1.2e-2.
    let d2 = largest_differences(&rec, &snap, &at(1.02));
    let d4 = largest_differences(&rec, &snap, &at(1.04));
    println!("differences at 2%: {d2:?}, at 4%: {d4:?}");
    assert!(d2[0] < 1e-4 && d2[1] < 1e-2 && d2[2] < 1e-2, "{d2:?}");
    let order = [(5.5, 11.0), (2.8, 5.6), (2.8, 5.6)];
    for (k, (lo, hi)) in order.into_iter().enumerate() {
        let ratio = d4[k] / d2[k];
        assert!(ratio > lo && ratio < hi, "{k}: {d2:?} {d4:?}");
    }
    // Trusted near its reference, not where the exponents spread.
    assert!(snap.trusts(&at(1.02)));
    assert!(!snap.trusts(&at(1.5)));
}
