//! `sssfit predict` and `sssfit fit` end to end: a prediction is fitted back, the report has its
//! fields, and the error cases exit non-zero without writing a report.

use crate::common::cli::{assert_success, predict_observation, sssfit};
use serde_json::Value;
use std::path::Path;
use std::process::Output;

fn write_scene(dir: &Path, size: usize) -> String {
    let path = dir.join("scene.toml");
    std::fs::write(
        &path,
        format!("[sphere]\nradius = 5.0\n[camera]\nwidth = {size}\nheight = {size}\n"),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn a_prediction_is_fitted_back_and_the_report_is_complete() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 20);
    let obs = dir.path().join("obs.exr");
    let out = sssfit(&[
        "-q",
        "predict",
        "--scene",
        &scene,
        "--model",
        "dipole",
        "--sigma-a",
        "0.02",
        "--sigma-s",
        "0.6",
        "--samples",
        "128",
        "--gradients",
        "--out",
        obs.to_str().unwrap(),
    ]);
    assert_success(&out);
    assert!(dir.path().join("obs.png").exists());
    let report = dir.path().join("fit.json");
    let pred = dir.path().join("pred.exr");
    let out = sssfit(&[
        "-q",
        "fit",
        "--scene",
        &scene,
        "--observed",
        obs.to_str().unwrap(),
        "--model",
        "dipole",
        "--samples",
        "128",
        "--init",
        "0.1,2",
        "--report",
        report.to_str().unwrap(),
        "--prediction",
        pred.to_str().unwrap(),
    ]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("sigma_a") && stdout.contains("E'"),
        "{stdout}"
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["model"], "dipole");
    assert_eq!(r["method"], "lm");
    let c = &r["channels"][0];
    for key in [
        "sigma_a",
        "sigma_s",
        "stderr_sigma_a",
        "stderr_sigma_s",
        "correlation",
        "cost",
        "e_prime",
        "iterations",
        "residual_evaluations",
        "jacobian_evaluations",
        "wall_seconds",
        "termination",
        "converged",
    ] {
        assert!(!c[key].is_null(), "missing {key} in {c}");
    }
    assert!(
        (c["sigma_a"].as_f64().unwrap() / 0.02 - 1.0).abs() < 1e-5,
        "{c}"
    );
    assert!(
        (c["sigma_s"].as_f64().unwrap() / 0.6 - 1.0).abs() < 1e-5,
        "{c}"
    );
    assert_eq!(c["converged"], true);
    assert!(pred.exists() && dir.path().join("pred.png").exists());
}

/// A bad fit: non-zero exit, the message contains `fragment`, no report written.
#[track_caller]
fn fails(args: &[&str], code: i32, fragment: &str, report: &Path) {
    let out = sssfit(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {stderr}");
    assert!(stderr.contains(fragment), "`{fragment}` not in: {stderr}");
    assert!(!report.exists(), "a report was written");
}

#[test]
fn bad_fits_exit_non_zero_without_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 16);
    let other = dir.path().join("other.toml");
    std::fs::write(
        &other,
        "[sphere]\nradius = 5.0\n[camera]\nwidth = 12\nheight = 12\n",
    )
    .unwrap();
    let obs = dir.path().join("obs.exr");
    assert_success(&predict_observation(&scene, &obs, &["--samples", "64"]));
    let report = dir.path().join("fit.json");
    let rep = report.to_str().unwrap();
    let o = obs.to_str().unwrap();
    fails(
        &[
            "fit",
            "--scene",
            other.to_str().unwrap(),
            "--observed",
            o,
            "--model",
            "directional",
            "--report",
            rep,
        ],
        2,
        "16 x 16",
        &report,
    );
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            "/nonexistent.exr",
            "--model",
            "directional",
            "--report",
            rep,
        ],
        2,
        "/nonexistent.exr",
        &report,
    );
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            o,
            "--model",
            "directional",
            "--init",
            "-1,2",
            "--report",
            rep,
        ],
        2,
        "sigma_a",
        &report,
    );
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            o,
            "--model",
            "directional",
            "--init",
            "nan,2",
            "--report",
            rep,
        ],
        2,
        "finite",
        &report,
    );
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            o,
            "--model",
            "better",
            "--report",
            rep,
        ],
        2,
        "unknown model",
        &report,
    );
    // Not an EXR at all.
    let junk = dir.path().join("junk.exr");
    std::fs::write(&junk, b"junk").unwrap();
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            junk.to_str().unwrap(),
            "--model",
            "directional",
            "--report",
            rep,
        ],
        2,
        "OpenEXR",
        &report,
    );
    // An observation no model explains: fifty times too bright.
    let exr = sssfit::image::read_exr(&obs).unwrap();
    let scaled: Vec<(String, Vec<f64>)> = exr
        .channels
        .iter()
        .map(|(n, v)| (n.clone(), v.iter().map(|x| 50.0 * *x as f64).collect()))
        .collect();
    let bright = dir.path().join("bright.exr");
    let channels: Vec<(&str, &[f64])> = scaled
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_slice()))
        .collect();
    sssfit::image::write_exr(&bright, 16, 16, &channels).unwrap();
    fails(
        &[
            "fit",
            "--scene",
            &scene,
            "--observed",
            bright.to_str().unwrap(),
            "--model",
            "directional",
            "--samples",
            "64",
            "--report",
            rep,
        ],
        1,
        "diverged",
        &report,
    );
    // The predict command refuses bad coefficients before any work.
    let out = sssfit(&[
        "predict",
        "--scene",
        &scene,
        "--model",
        "directional",
        "--sigma-a",
        "nan",
        "--sigma-s",
        "1",
        "--out",
        dir.path().join("x.exr").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sigma_a"));
    assert!(!dir.path().join("x.exr").exists());
}

/// A render of a small sphere as an observation for the path model.
fn render_observation(dir: &Path, scene: &str, name: &str) -> String {
    let obs = dir.join(name);
    let out = sssfit(&[
        "-q",
        "render",
        "--scene",
        scene,
        "--sigma-a",
        "0.02",
        "--sigma-s",
        "0.8",
        "--spp",
        "256",
        "--seed",
        "9",
        "--out",
        obs.to_str().unwrap(),
    ]);
    assert_success(&out);
    obs.to_str().unwrap().to_string()
}

/// The path fits' scene, a 3 mm sphere on a `size` x `size` image, written in `dir` with its render
/// (`render_observation`): the paths of the scene and of the observation.
fn path_scene(dir: &Path, size: usize) -> (String, String) {
    let scene = dir.join("s.toml");
    std::fs::write(
        &scene,
        format!(
            "[sphere]\nradius = 3.0\n[camera]\nwidth = {size}\nheight = {size}\nextent = 6.6\n"
        ),
    )
    .unwrap();
    let scene = scene.to_str().unwrap().to_string();
    let obs = render_observation(dir, &scene, "obs.exr");
    (scene, obs)
}

/// `sssfit -q fit --model path` of `obs` on `scene`, with `extra` arguments, its report in `report`.
fn path_fit(scene: &str, obs: &str, report: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "-q",
        "fit",
        "--scene",
        scene,
        "--observed",
        obs,
        "--model",
        "path",
        "--report",
        report.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    sssfit(&args)
}

#[test]
fn a_path_fit_reports_its_records_and_the_shares_of_its_standard_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, obs) = path_scene(dir.path(), 16);
    let scene = scene.as_str();
    let report = dir.path().join("fit.json");
    let out = path_fit(scene, &obs, &report, &["--spp", "128"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_success(&out);
    assert!(
        stdout.contains("path fit with lm") && stdout.contains("path model: start"),
        "{stdout}"
    );
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["model"], "path");
    assert_eq!(json["samples"], 128);
    let c = &json["channels"][0];
    let p = &c["path"];
    assert_eq!(p["start_from"], "directional-dipole fit");
    let records: Vec<u64> = p["records"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_u64().unwrap())
        .collect();
    assert_eq!(*records.last().unwrap(), 128, "{records:?}");
    assert!(p["paths"].as_u64().unwrap() > 0 && p["record_bytes"].as_u64().unwrap() > 0);
    // The total variance is the sum of the model's and the observation's shares.
    for (i, key) in ["stderr_sigma_a", "stderr_sigma_s"].iter().enumerate() {
        let total = c[key].as_f64().unwrap();
        let model = p["model_stderr"][i].as_f64().unwrap();
        let obs = p["observation_stderr"][i].as_f64().unwrap();
        assert!(
            (total * total - model * model - obs * obs).abs() <= 1e-9 * total * total,
            "{key}: {total} vs {model}, {obs}"
        );
    }
}

#[test]
fn bad_path_fits_exit_with_code_2_and_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, obs) = path_scene(dir.path(), 16);
    let scene = scene.as_str();
    let report = dir.path().join("fit.json");
    let rep = report.to_str().unwrap();
    let path_fit = |scene: &str, extra: &[&str], fragment: &str| {
        let mut args = vec![
            "fit",
            "--scene",
            scene,
            "--observed",
            &obs,
            "--model",
            "path",
            "--report",
            rep,
        ];
        args.extend_from_slice(extra);
        fails(&args, 2, fragment, &report);
    };
    // A record that does not fit in memory.
    path_fit(
        scene,
        &["--max-memory", "0.00001", "--spp", "64"],
        "above the limit",
    );
    // Samples that are not a multiple of the batches; non-positive limits; an unknown start.
    path_fit(scene, &["--spp", "100"], "multiple of the batches");
    path_fit(scene, &["--time-limit", "-1"], "--time-limit");
    // A limit that leaves the first record one sample in each batch: too few for its standard errors.
    path_fit(
        scene,
        &["--spp", "1600000", "--time-limit", "0.000001"],
        "stopped a record of 100000 samples per pixel after 16 (1 in each of 16 batches): the model's standard errors need at least 4 in each batch",
    );
    path_fit(scene, &["--max-memory", "0"], "--max-memory");
    path_fit(scene, &["--start", "somewhere"], "--start");
    // eta < 1, which the renderer does not cover.
    let below = dir.path().join("below.toml");
    std::fs::write(
        &below,
        "[sphere]\nradius = 3.0\n[camera]\nwidth = 16\nheight = 16\nextent = 6.6\n[material]\neta = 0.9\n",
    )
    .unwrap();
    path_fit(below.to_str().unwrap(), &["--spp", "64"], "eta");
    // An observation with no sphere pixel to fit: every one is zero.
    let zeros = dir.path().join("zeros.exr");
    let blank = vec![0.0; 16 * 16];
    sssfit::image::write_exr(
        &zeros,
        16,
        16,
        &[("R", &blank[..]), ("G", &blank[..]), ("B", &blank[..])],
    )
    .unwrap();
    fails(
        &[
            "fit",
            "--scene",
            scene,
            "--observed",
            zeros.to_str().unwrap(),
            "--model",
            "path",
            "--report",
            rep,
        ],
        2,
        "zero in every sphere pixel",
        &report,
    );
}

/// A scene TOML of radius `radius` and `size` x `size` pixels, named `name` in `dir`.
fn write_named_scene(dir: &Path, name: &str, radius: f64, size: usize) -> String {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("[sphere]\nradius = {radius}\n[camera]\nwidth = {size}\nheight = {size}\n"),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

/// `sssfit predict` of `scene` at (0.02, 0.6) with the directional dipole into `dir/name`.
fn predict_into(dir: &Path, scene: &str, name: &str) -> String {
    let out = dir.join(name);
    assert_success(&predict_observation(scene, &out, &["--samples", "64"]));
    out.to_str().unwrap().to_string()
}

#[test]
fn a_joint_fit_of_scene_observation_pairs_and_of_a_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let small = write_named_scene(dir.path(), "small.toml", 2.0, 16);
    let large = write_named_scene(dir.path(), "large.toml", 30.0, 20);
    let obs_small = predict_into(dir.path(), &small, "small.exr");
    let obs_large = predict_into(dir.path(), &large, "large.exr");
    // 1. Repeated --scene S --observed O.
    let report = dir.path().join("joint.json");
    let pred = dir.path().join("pred.exr");
    let out = sssfit(&[
        "-q",
        "fit",
        "--scene",
        &small,
        "--observed",
        &obs_small,
        "--scene",
        &large,
        "--observed",
        &obs_large,
        "--model",
        "directional",
        "--samples",
        "64",
        "--init",
        "0.1,2",
        "--report",
        report.to_str().unwrap(),
        "--prediction",
        pred.to_str().unwrap(),
    ]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("of 2 observations") && stdout.contains("small.exr: E'"),
        "{stdout}"
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["observations"].as_array().unwrap().len(), 2);
    assert_eq!(r["observations"][1]["radius"], 30.0);
    let c = &r["channels"][0];
    assert!(
        (c["sigma_a"].as_f64().unwrap() / 0.02 - 1.0).abs() < 1e-5,
        "{c}"
    );
    assert!(
        (c["sigma_s"].as_f64().unwrap() / 0.6 - 1.0).abs() < 1e-5,
        "{c}"
    );
    assert_eq!(c["observations"][0]["name"], "small.exr");
    // A fixed rule: no estimate of the quadrature's error, in the JSON or the text.
    assert!(c.get("estimated_error").is_none(), "{c}");
    assert!(!stdout.contains("estimated error"), "{stdout}");
    assert!(
        c["observations"][1]["e_prime"].as_f64().unwrap() < 1e-5,
        "{c}"
    );
    for k in [1, 2] {
        assert!(dir.path().join(format!("pred-{k}.exr")).exists());
        assert!(dir.path().join(format!("pred-{k}.png")).exists());
    }
    // 2. The same from a manifest (paths relative to it; a `name` for the first).
    let manifest = dir.path().join("joint.toml");
    std::fs::write(
        &manifest,
        "[[observation]]\nname = \"two\"\nscene = \"small.toml\"\nobserved = \"small.exr\"\n\n[[observation]]\nscene = \"large.toml\"\nobserved = \"large.exr\"\n",
    )
    .unwrap();
    let report2 = dir.path().join("manifest.json");
    let out = sssfit(&[
        "-q",
        "fit",
        "--manifest",
        manifest.to_str().unwrap(),
        "--model",
        "directional",
        "--samples",
        "64",
        "--init",
        "0.1,2",
        "--report",
        report2.to_str().unwrap(),
    ]);
    assert_success(&out);
    let r2: Value = serde_json::from_str(&std::fs::read_to_string(&report2).unwrap()).unwrap();
    assert_eq!(r2["channels"][0]["observations"][0]["name"], "two");
    assert_eq!(r2["channels"][0]["sigma_a"], c["sigma_a"]);
    assert_eq!(r2["channels"][0]["sigma_s"], c["sigma_s"]);
}

#[test]
fn bad_manifests_name_the_observation_and_exit_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let small = write_named_scene(d, "small.toml", 2.0, 16);
    write_named_scene(d, "tiny.toml", 2.0, 12);
    predict_into(d, &small, "small.exr");
    // A luminance image with a single channel `Y`.
    let values = vec![0.1f64; 256];
    sssfit::image::write_exr(&d.join("y.exr"), 16, 16, &[("Y", &values)]).unwrap();
    let report = d.join("fit.json");
    let rep = report.to_str().unwrap();
    let entry = |name: &str, scene: &str, observed: &str| {
        format!(
            "[[observation]]\nname = \"{name}\"\nscene = \"{scene}\"\nobserved = \"{observed}\"\n"
        )
    };
    let good = entry("first", "small.toml", "small.exr");
    for (k, (text, fragments)) in [
        (
            good.clone() + &entry("gone", "small.toml", "missing.exr"),
            vec!["observation 2 (`gone`)", "missing.exr"],
        ),
        (
            good.clone() + &entry("luma", "small.toml", "y.exr"),
            vec!["`luma`", "channels Y"],
        ),
        (
            good.clone() + &entry("wrong size", "tiny.toml", "small.exr"),
            vec!["observation 2 (`wrong size`)", "16 x 16", "12 x 12"],
        ),
        (
            good.clone() + &entry("no scene", "nowhere.toml", "small.exr"),
            vec!["observation 2 (`no scene`)", "nowhere.toml"],
        ),
        (
            good.clone() + "[[observation]]\nname = \"both\"\nradius = 2.0\nscene = \"small.toml\"\nobserved = \"small.exr\"\n",
            vec!["observation 2 (`both`)", "exactly one of `scene` and `radius`"],
        ),
        (good.clone() + "colour = 1\n", vec!["unknown field"]),
        (String::new(), vec!["lists no observation"]),
    ]
    .into_iter()
    .enumerate()
    {
        let manifest = d.join(format!("m{k}.toml"));
        std::fs::write(&manifest, text).unwrap();
        let args = [
            "fit",
            "--manifest",
            manifest.to_str().unwrap(),
            "--model",
            "directional",
            "--report",
            rep,
        ];
        for fragment in fragments {
            fails(&args, 2, fragment, &report);
        }
    }
    fails(
        &[
            "fit",
            "--manifest",
            "/nonexistent/m.toml",
            "--model",
            "dipole",
            "--report",
            rep,
        ],
        2,
        "/nonexistent/m.toml",
        &report,
    );
    // Pairs that do not pair up, and the path model with several observations.
    let obs = d.join("small.exr");
    let o = obs.to_str().unwrap();
    fails(
        &[
            "fit",
            "--scene",
            &small,
            "--scene",
            &small,
            "--observed",
            o,
            "--model",
            "directional",
            "--report",
            rep,
        ],
        2,
        "2 scenes (--scene or --radius) but 1 --observed",
        &report,
    );
    fails(
        &[
            "fit",
            "--scene",
            &small,
            "--observed",
            o,
            "--scene",
            &small,
            "--observed",
            o,
            "--model",
            "path",
            "--spp",
            "100",
            "--report",
            rep,
        ],
        2,
        "--spp 100",
        &report,
    );
}

/// Whether `text` has `inf` or `NaN` as a word (as `+- inf` or `correlation NaN` once were).
fn has_inf_or_nan(text: &str) -> bool {
    text.split(|c: char| !(c.is_alphanumeric() || c == '_'))
        .any(|w| matches!(w.to_lowercase().as_str(), "inf" | "nan" | "infinity"))
}

#[test]
fn a_boundary_solution_is_reported_in_words_with_the_conditional_standard_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 20);
    let obs = dir.path().join("obs.exr");
    let out = sssfit(&[
        "-q",
        "predict",
        "--scene",
        &scene,
        "--model",
        "dipole",
        "--sigma-a",
        "0.001",
        "--sigma-s",
        "0.3",
        "--samples",
        "128",
        "--out",
        obs.to_str().unwrap(),
    ]);
    assert_success(&out);
    // 1.3 times brighter than the prediction: brighter than any absorbing sphere, so sigma_a ends at its
    // lower limit.
    let exr = sssfit::image::read_exr(&obs).unwrap();
    let bright: Vec<f64> = exr
        .channel("R")
        .unwrap()
        .iter()
        .map(|&v| 1.3 * f64::from(v))
        .collect();
    let channels = [("R", &bright[..]), ("G", &bright[..]), ("B", &bright[..])];
    sssfit::image::write_exr(&obs, exr.width, exr.height, &channels).unwrap();
    let report = dir.path().join("fit.json");
    let out = sssfit(&[
        "-q",
        "fit",
        "--scene",
        &scene,
        "--observed",
        obs.to_str().unwrap(),
        "--model",
        "dipole",
        "--samples",
        "128",
        "--init",
        "0.01,0.3",
        "--report",
        report.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_success(&out);
    let text = std::fs::read_to_string(&report).unwrap();
    let c = &serde_json::from_str::<Value>(&text).unwrap()["channels"][0];
    // The JSON: null where undefined, the conditional standard error where it is defined.
    assert!(
        c["stderr_sigma_a"].is_null() && c["correlation"].is_null(),
        "{c}"
    );
    let se_s = c["stderr_sigma_s"].as_f64().expect("a number");
    assert!(se_s > 0.0 && se_s.is_finite(), "{c}");
    assert_eq!(c["at_lower_limit"], serde_json::json!([true, false]), "{c}");
    // stdout: the words and the number, never inf or NaN.
    let sigma_s = c["sigma_s"].as_f64().unwrap();
    for words in [
        "(at the lower limit; 95% below ".to_string(),
        format!("sigma_s = {sigma_s:.6e} +- {se_s:.2e} (conditional on sigma_a at its limit)"),
        "no correlation: sigma_a at its lower limit".to_string(),
    ] {
        assert!(stdout.contains(&words), "`{words}` not in {stdout}");
    }
    assert!(!has_inf_or_nan(&stdout), "{stdout}");
    assert!(!has_inf_or_nan(&text), "{text}");
}

#[test]
fn a_path_fit_ends_within_its_time_limit_whatever_the_samples_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, obs) = path_scene(dir.path(), 16);
    let report = dir.path().join("fit.json");
    // 1.6 billion samples per pixel, a first record of 1e8: days of work. The first record stops at its
    // share of the limit (half of what the start left), every batch with the same samples, and the fit
    // ends after the solve on it. The old check, between records, let the first one run its course.
    let limit = 2.0;
    let clock = std::time::Instant::now();
    let out = path_fit(
        &scene,
        &obs,
        &report,
        &["--spp", "1600000000", "--time-limit", "2"],
    );
    let wall = clock.elapsed().as_secs_f64();
    assert_success(&out);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let c = &r["channels"][0];
    // Within 10% of the limit, with 1 s for the start-up (process, scene, observation) on a loaded
    // machine, as the render's limit (tests/render_cli.rs).
    assert!(wall < 1.1 * limit + 1.0, "{wall} s\n{c}");
    let p = &c["path"];
    let share = 0.5 * (limit - p["start_seconds"].as_f64().unwrap());
    let seconds = p["record_seconds"].as_f64().unwrap();
    assert!((0.9 * share..=1.1 * share).contains(&seconds), "{c}");
    // It says so: the samples the record holds, in whole rounds of every batch; not converged.
    assert_eq!(p["time_limited"], true, "{c}");
    assert_eq!(c["converged"], false, "{c}");
    let records = p["records"].as_array().unwrap();
    assert_eq!(records.len(), 1, "{c}");
    let held = records[0].as_u64().unwrap();
    assert!(
        held >= 64 && held.is_multiple_of(16) && held < 100_000_000,
        "{c}"
    );
    let words = format!(
        "time limit reached: the last record holds {held} of 100000000 spp ({} in each of 16 batches)",
        held / 16
    );
    assert!(c["termination"].as_str().unwrap().contains(&words), "{c}");
    assert!(String::from_utf8_lossy(&out.stdout).contains(&words));
    // With its standard errors, the model's share from the record it holds.
    for key in ["stderr_sigma_a", "stderr_sigma_s"] {
        assert!(c[key].as_f64().is_some_and(|se| se > 0.0), "{c}");
    }
    assert_eq!(p["paths"].as_u64().unwrap() % held, 0, "{c}");
}

#[test]
fn a_path_fit_does_not_start_a_record_that_would_end_past_its_time_limit() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, obs) = path_scene(dir.path(), 8);
    let scene = scene.as_str();
    let report = dir.path().join("fit.json");
    // Records of 5120, 5120, 20480 and 81920 spp, made one after another: the first two take 0.37 s each
    // here (0.75 s under CI's load), and the one of 20480 spp is predicted at 4 times that. With a limit
    // of 1 s it cannot end in time on any machine less than about 3 times faster than this one, however
    // loaded, so it must not be started. The old check, between records, started it after the first two
    // (0.8 s < 1 s). Wall time is not asserted: it depends on the load, the stop rule does not (under
    // load the first record may stop at its share of the limit with fewer samples).
    let out = path_fit(
        scene,
        &obs,
        &report,
        &["--spp", "81920", "--time-limit", "1"],
    );
    assert_success(&out);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let c = &r["channels"][0];
    assert_eq!(c["path"]["time_limited"], true, "{c}");
    assert!(
        c["path"]["records"]
            .as_array()
            .unwrap()
            .iter()
            .all(|spp| spp.as_u64().is_some_and(|n| n <= 5120)),
        "{c}"
    );
    // Either the next record was predicted to end past the limit, or (under heavy load) the limit had
    // passed when the last record ended.
    assert!(
        c["termination"]
            .as_str()
            .unwrap()
            .contains("time limit reached"),
        "{c}"
    );
}
