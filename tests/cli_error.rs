//! The error control on the command line: `predict --tolerance` and `--error-map`, `fit --tolerance`
//! and the worst estimated error at the optimum in the report, and the settings refused by name.

use crate::common::cli::{assert_success, predict_observation, sssfit};
use serde_json::Value;
use sssfit::image::{channel, read_exr};
use std::path::Path;
use std::process::Output;

fn write_scene(dir: &Path, size: usize) -> String {
    write_scene_named(dir, "scene.toml", 5.0, size)
}

/// A scene TOML of radius `radius` (mm) and `size` x `size` pixels, named `name` in `dir`.
fn write_scene_named(dir: &Path, name: &str, radius: f64, size: usize) -> String {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("[sphere]\nradius = {radius}\n[camera]\nwidth = {size}\nheight = {size}\n"),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

/// The test observation with its gradients, and `extra`.
fn predict(scene: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["--gradients"];
    args.extend_from_slice(extra);
    predict_observation(scene, out, &args)
}

/// The error map holds the three estimates, finite and non-negative on the sphere and 0 off it; at the
/// material it was built for every pixel is within the tolerance (the control refines until it is),
/// and a finer tolerance gives a map that is nowhere larger than it.
#[test]
fn predict_writes_the_error_map_within_the_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 12);
    for tolerance in ["1e-3", "1e-5"] {
        let (out, map) = (dir.path().join("p.exr"), dir.path().join("e.exr"));
        let result = predict(
            &scene,
            &out,
            &[
                "--tolerance",
                tolerance,
                "--error-map",
                map.to_str().unwrap(),
            ],
        );
        assert_success(&result);
        let t: f64 = tolerance.parse().unwrap();
        let exr = read_exr(&map).unwrap();
        let prediction = read_exr(&out).unwrap();
        let radiance = prediction.channel(channel::R).unwrap();
        for (name, limit) in [
            (channel::ERROR, t),
            (channel::ERROR_D_SIGMA_A, 10.0 * t),
            (channel::ERROR_D_SIGMA_S, 10.0 * t),
        ] {
            let values = exr
                .channel(name)
                .unwrap_or_else(|| panic!("no channel {name}"));
            for (v, l) in values.iter().zip(radiance) {
                assert!(v.is_finite() && *v >= 0.0, "{name}: {v}");
                if *l == 0.0 {
                    assert_eq!(*v, 0.0, "{name} off the sphere");
                }
                // f32 rounding of the stored estimate.
                assert!(
                    f64::from(*v) <= limit * (1.0 + 1e-6),
                    "{tolerance} {name}: {v}"
                );
            }
        }
    }
}

#[test]
fn conflicting_or_bad_error_settings_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 8);
    let out = dir.path().join("p.exr");
    let map = dir.path().join("e.exr");
    let cases: [(&[&str], &str); 4] = [
        (&["--samples", "64", "--tolerance", "1e-3"], "--tolerance"),
        (
            &["--integrator", "mc", "--tolerance", "1e-3"],
            "--tolerance",
        ),
        (&["--tolerance", "0"], "tolerance"),
        (
            &["--integrator", "qmc", "--error-map", map.to_str().unwrap()],
            "--error-map",
        ),
    ];
    for (extra, needle) in cases {
        let result = predict(&scene, &out, extra);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{extra:?}: {stderr}");
        assert!(stderr.contains(needle), "{extra:?}: {stderr}");
        assert!(
            !out.exists() && !map.exists(),
            "{extra:?}: a file was written"
        );
    }
}

/// A fit at the tolerance 1e-3 of a prediction made at 1e-5: the report gives the tolerance and the
/// worst estimated error at the optimum (within the tolerance), and the estimate is the truth to 1e-3.
#[test]
fn the_fit_report_gives_the_tolerance_and_the_error_at_the_optimum() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 16);
    let obs = dir.path().join("obs.exr");
    predict_at_1e5(&scene, &obs);
    let report = dir.path().join("fit.json");
    let obs = obs.to_str().unwrap();
    let out = tolerance_fit(&["--scene", &scene, "--observed", obs], &report);
    check_error_report(&out, &report, &[]);
}

/// The observation `obs` of `scene`, predicted at the tolerance 1e-5.
fn predict_at_1e5(scene: &str, obs: &std::path::Path) {
    let result = predict(scene, obs, &["--tolerance", "1e-5"]);
    assert_success(&result);
}

/// `sssfit -q fit INPUTS` with the directional dipole from (0.05, 1.0) at the tolerance 1e-3, its JSON
/// report written to `report`.
fn tolerance_fit(inputs: &[&str], report: &std::path::Path) -> std::process::Output {
    let mut args = vec!["-q", "fit"];
    args.extend_from_slice(inputs);
    args.extend_from_slice(&[
        "--model",
        "directional",
        "--init",
        "0.05,1.0",
        "--tolerance",
        "1e-3",
        "--report",
        report.to_str().unwrap(),
    ]);
    sssfit(&args)
}

/// A fit at the tolerance 1e-3 succeeded, its text report (which also contains `more`) gives the
/// tolerance and the worst estimated error at the optimum, the JSON report at `report` the same within
/// the tolerance, and the estimate is the truth (0.02, 0.6) to 1e-3.
fn check_error_report(out: &std::process::Output, report: &std::path::Path, more: &[&str]) {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_success(out);
    for text in ["tolerance 1e-3", "worst estimated error at the optimum"]
        .iter()
        .chain(more)
    {
        assert!(stdout.contains(text), "{text}: {stdout}");
    }
    let json: Value = serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    assert_eq!(json["tolerance"], 1e-3);
    let c = &json["channels"][0];
    let e = c["estimated_error"].as_array().unwrap();
    let (value, gradient) = (e[0].as_f64().unwrap(), e[1].as_f64().unwrap());
    assert!(value <= 1e-3 && gradient <= 1e-2, "{e:?}");
    for (key, truth) in [("sigma_a", 0.02), ("sigma_s", 0.6)] {
        let got = c[key].as_f64().unwrap();
        assert!((got / truth - 1.0).abs() < 1e-3, "{key}: {got}");
    }
}

/// A joint fit of two spheres (5 and 40 mm) at the tolerance 1e-3 of predictions made at 1e-5: the text
/// report and the JSON give the worst estimated error at the optimum over both images, within the
/// tolerance, as a single fit's; the estimate is the truth to 1e-3.
#[test]
fn a_joint_fit_report_gives_the_error_at_the_optimum() {
    let dir = tempfile::tempdir().unwrap();
    let mut inputs = Vec::new();
    for (name, radius) in [("small", 5.0), ("large", 40.0)] {
        let scene = write_scene_named(dir.path(), &format!("{name}.toml"), radius, 12);
        let obs = dir.path().join(format!("{name}.exr"));
        predict_at_1e5(&scene, &obs);
        inputs.extend(["--scene".to_string(), scene, "--observed".to_string()]);
        inputs.push(obs.to_str().unwrap().to_string());
    }
    let report = dir.path().join("fit.json");
    let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
    let out = tolerance_fit(&inputs, &report);
    check_error_report(&out, &report, &["of 2 observations"]);
}
