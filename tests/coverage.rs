//! `sssfit coverage` and `sssfit::coverage`: the intervals of the directional dipole's fits cover the
//! truth as often as they claim on replicates of a small image, the summary's arithmetic on hand-made
//! replicates, the same bytes from the same command, the path model's replicates, and the bad inputs.

use crate::common::cli::{assert_success, sssfit};
use crate::common::small_scene;
use sssfit::coverage::{CoverageError, CoverageSettings, Replicate, Z95, study, summarize, wilson};
use sssfit::fit::{FitOptions, PathFitOptions};
use sssfit::forward::{IntegratorConfig, IntegratorKind};
use sssfit::image_model::ModelKind;
use std::path::Path;

/// The settings of a study of the paper's material `(0.01, 0.3)` with `model`, `replicates`
/// replicates, the quadrature's fixed rule of 64 points.
fn settings(model: ModelKind, replicates: usize) -> CoverageSettings {
    CoverageSettings {
        truth: [0.01, 0.3],
        model,
        replicates,
        noise: 0.01,
        observed_spp: 256,
        seed: 1,
        camera: None,
        fit: FitOptions {
            integrator: IntegratorConfig::of(IntegratorKind::Quadrature, 64),
            path: PathFitOptions {
                spp: 256,
                ..PathFitOptions::default()
            },
            ..FitOptions::default()
        },
    }
}

/// Assert that 60 replicates' intervals cover the truth as honest ones would: every one with a
/// standard error, at least 52 covered at 95% and 30 at 68% (each bound with probability 3e-3,
/// binomial), and the estimates' spread 0.75 to 1.3 of the claimed standard errors.
#[track_caller]
fn assert_covered_as_claimed(summary: &sssfit::coverage::Summary) {
    for c in &summary.coefficients {
        let what = c.coefficient;
        assert_eq!(c.without_stderr, 0, "{what}");
        assert!(c.coverage95.covered >= 52, "{what}: {c:?}");
        assert!(c.coverage68.covered >= 30, "{what}: {c:?}");
        assert!(
            (0.75..1.3).contains(&c.spread_ratio),
            "{what}: spread / claimed {}",
            c.spread_ratio
        );
    }
}

#[test]
fn the_directional_dipoles_intervals_cover_the_truth_as_claimed() {
    // 60 replicates at 1% noise of a 16 x 16 image at R = 5 mm. With honest standard errors the 95%
    // intervals cover the truth in 57 of 60 on average, the 68% ones in 41; fewer than 52, or than 30,
    // each have a probability of 3e-3 (binomial). Measured (seed 1): 58 and 56 of 60, 45 and 32.
    let scene = small_scene(5.0, 16);
    let mut seen = 0;
    let result = study(&scene, &settings(ModelKind::Directional, 60), |r| {
        assert_eq!(r.index, seen);
        seen += 1;
    })
    .unwrap();
    assert_eq!(seen, 60);
    assert_eq!(result.summary.failed, 0);
    assert_eq!(result.summary.not_converged, 0);
    assert_covered_as_claimed(&result.summary);
    for c in &result.summary.coefficients {
        let what = c.coefficient;
        assert!(c.mean_z.abs() < 0.45, "{what}: mean z {}", c.mean_z);
        assert!(
            c.mean_relative_bias.abs() < 3.0 * c.stderr_relative_bias,
            "{what}: relative bias {} +- {}",
            c.mean_relative_bias,
            c.stderr_relative_bias
        );
    }
    // Known standard errors: the residual variance is 1 within its spread sqrt(2 / N).
    let s2 = result.summary.mean_residual_variance;
    assert!((s2 - 1.0).abs() < 0.1, "mean s^2 {s2}");
}

#[test]
fn the_directional_dipoles_intervals_of_photographs_cover_the_truth_as_claimed() {
    // 60 photographs of the noise-free prediction (16 x 16, R = 5 mm): exposure 2.5, and against a
    // scale of 2.5 x 0.085 a black level of 5%, shot noise of 1% and read noise of 0.2% of it; fitted
    // with the exposure and the black level free and the noise model estimated. The same binomial
    // bounds as for known standard errors (fewer than 52 of 60, or than 30, each with probability
    // 3e-3). Measured (seed 1): 57 and 57 of 60, 40 and 35; spread over claim 0.99 and 0.98.
    let scene = small_scene(5.0, 16);
    let mut s = settings(ModelKind::Directional, 60);
    let peak = 2.5 * 0.085;
    s.camera = Some(sssfit::camera::Camera {
        exposure: 2.5,
        black_level: 0.05 * peak,
        shot: 1e-4 * peak,
        read_noise: 2e-3 * peak,
        ..sssfit::camera::Camera::default()
    });
    let result = study(&scene, &s, |_| {}).unwrap();
    assert_eq!(result.summary.failed, 0);
    assert_covered_as_claimed(&result.summary);
    // Replicates differ by their camera's seed.
    assert_ne!(result.replicates[0].estimate, result.replicates[1].estimate);
}

#[test]
fn the_summary_of_hand_made_replicates() {
    // Truth (1, 1); se_log 0.1; the estimates exp(0.1 z) give the scores z exactly.
    let z_a: [f64; 6] = [-2.2, -0.8, 0.0, 0.5, 1.5, 3.0];
    let mut replicates: Vec<Replicate> = z_a
        .iter()
        .enumerate()
        .map(|(k, &z)| {
            let e = (0.1 * z).exp();
            // sigma_s: the same estimates, a standard error twice as large (z halved).
            Replicate::new(k, [1.0, 1.0], [e, e], [0.1 * e, 0.2 * e], true, 1.5)
        })
        .collect();
    // One replicate without a standard error, one whose fit diverged.
    replicates.push(Replicate::new(
        6,
        [1.0, 1.0],
        [2.0, 2.0],
        [f64::INFINITY; 2],
        false,
        0.5,
    ));
    replicates.push(Replicate::failed(7));
    for (r, &z) in replicates.iter().zip(&z_a) {
        assert!((r.z[0] - z).abs() < 1e-12 && (r.z[1] - z / 2.0).abs() < 1e-12);
    }
    let summary = summarize(&replicates, [1.0, 1.0]);
    assert_eq!((summary.not_converged, summary.failed), (2, 1));
    assert!((summary.mean_residual_variance - (6.0 * 1.5 + 0.5) / 7.0).abs() < 1e-12);
    let [a, s] = summary.coefficients;
    assert_eq!(
        (a.coefficient, a.replicates, a.without_stderr),
        ("sigma_a", 8, 2)
    );
    // Mean 1/3; the sample standard deviation computed directly.
    let mean = z_a.iter().sum::<f64>() / 6.0;
    let sd = (z_a.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / 5.0).sqrt();
    assert!((a.mean_z - 1.0 / 3.0).abs() < 1e-12);
    assert!((a.sd_z - sd).abs() < 1e-12);
    assert!((a.stderr_mean_z - sd / 6f64.sqrt()).abs() < 1e-12);
    // ln estimate = 0.1 z, se_log = 0.1: the spread over the claim is sd(z).
    assert!((a.mean_se_log - 0.1).abs() < 1e-12);
    assert!((a.spread_ratio - sd).abs() < 1e-9);
    // |z| <= 1: -0.8, 0, 0.5 (3 of 8); |z| <= 1.96: also 1.5 (4 of 8). The scores of sigma_s are
    // halved: within 1, all but -1.1 and 1.5 (4); within 1.96, all six.
    assert_eq!((a.coverage68.covered, a.coverage95.covered), (3, 4));
    assert_eq!((s.coverage68.covered, s.coverage95.covered), (4, 6));
    assert!((a.coverage68.fraction - 3.0 / 8.0).abs() < 1e-15);
    assert_eq!(a.coverage68.wilson, wilson(3, 8, Z95));
    // sigma_s: ln estimate 0.1 z against a claim of 0.2, the spread over the claim sd(z) / 2.
    assert!((s.mean_z - 1.0 / 6.0).abs() < 1e-12 && (s.sd_z - sd / 2.0).abs() < 1e-12);
    assert!((s.spread_ratio - sd / 2.0).abs() < 1e-9);
    // The relative bias over the seven estimates (the failed fit has none).
    let relative: Vec<f64> = z_a
        .iter()
        .map(|z| (0.1 * z).exp() - 1.0)
        .chain([1.0])
        .collect();
    let bias = relative.iter().sum::<f64>() / 7.0;
    let sd_bias = (relative.iter().map(|x| (x - bias).powi(2)).sum::<f64>() / 6.0).sqrt();
    assert!((a.mean_relative_bias - bias).abs() < 1e-12);
    assert!((a.stderr_relative_bias - sd_bias / 7f64.sqrt()).abs() < 1e-12);
}

#[test]
fn wilson_intervals_match_their_formula() {
    // Reference values of Wilson's score interval at z = 1.959964 (computed independently).
    let close =
        |x: [f64; 2], y: [f64; 2]| (x[0] - y[0]).abs() < 1e-12 && (x[1] - y[1]).abs() < 1e-12;
    assert!(close(
        wilson(3, 7, Z95),
        [0.15821985525146975, 0.7495416354723428]
    ));
    assert!(close(wilson(0, 10, Z95), [0.0, 0.2775327998628892]));
    assert!(close(wilson(10, 10, Z95), [0.7224672001371107, 1.0]));
    assert_eq!(wilson(0, 0, Z95), [0.0, 1.0]);
}

#[test]
fn the_path_models_replicates_have_standard_errors() {
    // Three renders of a 12 x 12 image at 256 spp, each fitted with records of 256 spp.
    let scene = small_scene(5.0, 12);
    let result = study(&scene, &settings(ModelKind::Path, 3), |_| {}).unwrap();
    assert_eq!(result.replicates.len(), 3);
    for r in &result.replicates {
        assert!(!r.failed, "{r:?}");
        for j in 0..2 {
            assert!(r.has_stderr(j) && r.z[j].is_finite(), "{r:?}");
            assert!((r.estimate[j] / [0.01, 0.3][j]).ln().abs() < 0.5, "{r:?}");
        }
    }
    // Distinct renders and records: distinct estimates.
    assert_ne!(result.replicates[0].estimate, result.replicates[1].estimate);
}

#[test]
fn the_library_refuses_bad_settings_before_any_work() {
    let scene = small_scene(5.0, 12);
    let mut bad = settings(ModelKind::Directional, 1);
    let refused = |s: &CoverageSettings| study(&scene, s, |_| panic!("no replicate")).unwrap_err();
    assert!(matches!(refused(&bad), CoverageError::Setting(e) if e.key.0 == "replicates"));
    bad.replicates = 2;
    bad.noise = f64::NAN;
    assert!(matches!(refused(&bad), CoverageError::Setting(e) if e.key.0 == "noise"));
    bad.noise = 0.01;
    bad.truth = [-0.01, 0.3];
    assert!(matches!(refused(&bad), CoverageError::Material(_)));
    let mut path = settings(ModelKind::Path, 2);
    path.observed_spp = 100;
    let e = refused(&path);
    assert!(e.to_string().contains("--observed-spp 100"), "{e}");
}

/// `sssfit -q coverage` of the directional dipole on a 16 x 16 image at R = 5 mm, 64-point rule, 6
/// replicates, into `out`, with the options `changed` replaced or added, in `threads` threads.
fn run_coverage(
    out: &Path,
    changed: &[(&str, &str)],
    threads: Option<&str>,
) -> std::process::Output {
    let mut options: Vec<(&str, &str)> = vec![
        ("--radius", "5"),
        ("--size", "16"),
        ("--sigma-a", "0.01"),
        ("--sigma-s", "0.3"),
        ("--model", "directional"),
        ("--replicates", "6"),
        ("--samples", "64"),
        ("--out", out.to_str().unwrap()),
    ];
    for &(flag, value) in changed {
        match options.iter_mut().find(|(f, _)| *f == flag) {
            Some(option) => option.1 = value,
            None => options.push((flag, value)),
        }
    }
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_sssfit"));
    command.args(["-q", "coverage"]);
    for (flag, value) in options {
        command.args([flag, value]);
    }
    if let Some(n) = threads {
        command.env("RAYON_NUM_THREADS", n);
    }
    command.output().expect("the sssfit binary runs")
}

#[test]
fn the_same_command_gives_the_same_bytes_whatever_the_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    let first = run_coverage(&one, &[], Some("1"));
    assert_success(&first);
    assert_success(&run_coverage(&two, &[], Some("2")));
    for name in ["replicates.csv", "coverage.json", "coverage.md"] {
        let a = std::fs::read(one.join(name)).unwrap();
        assert_eq!(a, std::fs::read(two.join(name)).unwrap(), "{name}");
    }
    // The table on stdout is coverage.md; the CSV has a header and one row per replicate.
    assert_eq!(
        first.stdout,
        std::fs::read(one.join("coverage.md")).unwrap()
    );
    let csv = std::fs::read_to_string(one.join("replicates.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.starts_with("replicate,sigma_a,sigma_s,stderr_sigma_a"));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("coverage.json")).unwrap()).unwrap();
    assert_eq!(json["summary"]["coefficients"][1]["coefficient"], "sigma_s");
    assert_eq!(json["summary"]["coefficients"][0]["replicates"], 6);
    // Another seed, other replicates.
    let three = dir.path().join("three");
    assert_success(&run_coverage(&three, &[("--seed", "2")], None));
    assert_ne!(
        std::fs::read(one.join("replicates.csv")).unwrap(),
        std::fs::read(three.join("replicates.csv")).unwrap()
    );
}

#[test]
fn bad_input_exits_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("missing.toml");
    let cases: [(&[(&str, &str)], &str); 7] = [
        (&[("--replicates", "1")], "--replicates 1"),
        (&[("--noise", "-1")], "--noise -1"),
        (&[("--sigma-a", "NaN")], "sigma_a"),
        (&[("--tolerance", "1e-3")], "--tolerance"),
        (&[("--size", "0")], "--size 0"),
        // A photograph's camera: checked as `sssfit photograph` checks it, and only with an exposure.
        (&[("--exposure", "-1")], "--exposure -1"),
        (&[("--shot", "1e-4")], "--exposure"),
    ];
    for (extra, expected) in cases {
        let output = run_coverage(&out, extra, None);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.contains(expected), "{extra:?}: {stderr}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let output = sssfit(&[
        "-q",
        "coverage",
        "--scene",
        missing.to_str().unwrap(),
        "--sigma-a",
        "0.01",
        "--sigma-s",
        "0.3",
        "--model",
        "directional",
        "--replicates",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("missing.toml"), "{stderr}");
    assert!(!out.exists());
}
