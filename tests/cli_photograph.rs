//! `sssfit photograph` and `sssfit fit` of a photograph end to end: a prediction made into a
//! photograph is measured with the exposure and the black level free, the report holds the camera's
//! estimates, the noise model, the covariance and the pixels left out by reason; and the bad inputs of
//! a photograph (a mask of the wrong size or that leaves too few pixels, a non-positive exposure, a
//! saturation level below every pixel, a camera that cannot be) exit non-zero with nothing written.

use crate::common::cli::{assert_success, predict_observation, sssfit};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The paper's scene at R = 5 mm, `size` x `size` pixels, in `dir`.
fn write_scene(dir: &Path, size: usize) -> String {
    let path = dir.join("scene.toml");
    std::fs::write(
        &path,
        format!("[sphere]\nradius = 5.0\n[camera]\nwidth = {size}\nheight = {size}\n"),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

/// The prediction of (0.02, 0.6) on `scene` made into a photograph (exposure 3, black level 0.01,
/// about 1% noise at the peak, a white level that clips the brightest pixels): its path.
fn photograph(dir: &Path, scene: &str) -> PathBuf {
    let radiance = dir.join("radiance.exr");
    assert_success(&predict_observation(scene, &radiance, &[]));
    let photo = dir.join("photo.exr");
    assert_success(&sssfit(&[
        "-q",
        "photograph",
        "--observed",
        radiance.to_str().unwrap(),
        "--exposure",
        "3",
        "--black-level",
        "0.01",
        "--shot",
        "2e-4",
        "--read-noise",
        "1e-3",
        "--white-level",
        "0.3",
        "--bits",
        "14",
        "--seed",
        "5",
        "--out",
        photo.to_str().unwrap(),
    ]));
    assert!(dir.join("photo.png").exists());
    photo
}

/// `value` is within `n` of `stderr` of `truth`.
#[track_caller]
fn within(c: &Value, key: &str, truth: f64, n: f64) {
    let (v, se) = (
        c[key].as_f64().unwrap(),
        c[format!("stderr_{key}")].as_f64().unwrap(),
    );
    assert!(
        se > 0.0 && ((v - truth) / se).abs() < n,
        "{key} = {v} +- {se}, truth {truth}: {c}"
    );
}

#[test]
fn a_photograph_is_measured_with_its_exposure_and_black_level() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 32);
    let photo = photograph(dir.path(), &scene);
    let report = dir.path().join("fit.json");
    let out = sssfit(&[
        "-q",
        "fit",
        "--scene",
        &scene,
        "--observed",
        photo.to_str().unwrap(),
        "--model",
        "directional",
        "--init",
        "0.01,0.5",
        "--exposure",
        "free",
        "--offset",
        "free",
        "--saturation",
        "0.3",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_success(&out);
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let c = &r["channels"][0];
    assert_eq!(c["converged"], true, "{c}");
    within(c, "sigma_a", 0.02, 2.5);
    within(c, "sigma_s", 0.6, 2.5);
    within(c, "exposure", 3.0, 2.5);
    within(c, "offset", 0.01, 2.5);
    assert_eq!(c["noise"][0]["model"], "estimated");
    let parameters = &c["covariance"]["parameters"];
    assert_eq!(parameters.as_array().unwrap().len(), 4, "{parameters}");
    assert_eq!(c["covariance"]["matrix"].as_array().unwrap().len(), 4);
    // The pixels: every one of the 32 x 32 fitted or left out as saturated (the background fitted
    // for the offset).
    let o = &r["observations"][0];
    let (fitted, saturated) = (
        o["pixels"].as_u64().unwrap(),
        o["left_out"]["saturated"].as_u64().unwrap(),
    );
    assert!(
        saturated > 0 && o["background"].as_u64().unwrap() > 0,
        "{o}"
    );
    assert_eq!(fitted + saturated, 32 * 32, "{o}");
    // The summary says the same.
    let stdout = String::from_utf8_lossy(&out.stdout);
    for fragment in [
        "exposure = ",
        "offset = ",
        "noise of photo.exr: var = a signal + b",
        "saturated or next to a saturated pixel",
        "weighted by a noise model",
    ] {
        assert!(stdout.contains(fragment), "`{fragment}` not in {stdout}");
    }
}

/// A bad run: exit status 2, the message holds `fragment`, and none of `outputs` is written.
#[track_caller]
fn refused(args: &[&str], fragment: &str, outputs: &[&Path]) {
    let out = sssfit(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.contains(fragment), "`{fragment}` not in: {stderr}");
    for path in outputs {
        assert!(!path.exists(), "{} was written", path.display());
    }
}

#[test]
fn bad_photograph_input_is_refused_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), 16);
    let photo = photograph(dir.path(), &scene);
    let (report, prediction) = (dir.path().join("fit.json"), dir.path().join("pred.exr"));
    let outputs = [report.as_path(), prediction.as_path()];
    let fit = |extra: &[&str]| {
        let mut args = vec![
            "fit",
            "--scene",
            &scene,
            "--observed",
            photo.to_str().unwrap(),
            "--model",
            "directional",
            "--report",
            report.to_str().unwrap(),
            "--prediction",
            prediction.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let run = |extra: &[&str], fragment: &str| {
        let args = fit(extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, fragment, &outputs);
    };
    // A mask of the wrong size (8 x 8 for a 16 x 16 image), and one that leaves a single pixel.
    let small = dir.path().join("small.exr");
    sssfit::image::write_exr(&small, 8, 8, &[("Y", &[1.0; 64][..])]).unwrap();
    run(&["--mask", small.to_str().unwrap()], "8 x 8");
    let mut one = vec![0.0; 256];
    one[8 * 16 + 8] = 1.0;
    let single = dir.path().join("single.exr");
    sssfit::image::write_exr(&single, 16, 16, &[("Y", &one[..])]).unwrap();
    run(
        &["--mask", single.to_str().unwrap(), "--exposure", "free"],
        "no more than the 3 parameters",
    );
    run(
        &["--mask", "/nonexistent/mask.png"],
        "/nonexistent/mask.png",
    );
    // A non-positive or non-finite exposure, a noise model that is not one.
    for bad in ["0", "-2", "nan", "inf", "bright"] {
        run(&[&format!("--exposure={bad}")], "--exposure");
    }
    run(&["--noise=-1,0"], "--noise");
    // A saturation level below every pixel leaves nothing to fit.
    run(&["--saturation", "-1"], "saturation level");
    // A camera that cannot be: nothing written either.
    let out = dir.path().join("q.exr");
    let source = photo.to_str().unwrap();
    let o = out.to_str().unwrap();
    for (args, fragment) in [
        (vec!["--exposure", "0"], "--exposure"),
        (vec!["--shot", "-1"], "--shot"),
        (vec!["--read-noise", "nan"], "--read-noise"),
        (vec!["--bits", "8"], "white level"),
        (vec!["--white-level", "0"], "--white-level"),
    ] {
        let mut all = vec!["photograph", "--observed", source, "--out", o];
        all.extend(args);
        refused(&all, fragment, &[out.as_path(), &dir.path().join("q.png")]);
    }
    refused(
        &["photograph", "--observed", "/nonexistent.exr", "--out", o],
        "/nonexistent.exr",
        &[out.as_path()],
    );
}
