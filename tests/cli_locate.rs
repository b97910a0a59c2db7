//! `sssfit locate` end to end: a prediction of a sphere off-centre in a larger frame is located, cropped
//! to the sphere, and the crop fitted with the scene that locate wrote recovers the material; bad input
//! exits with code 2, names the problem, and writes nothing.

use crate::common::cli::{assert_success, predict_observation, sssfit};
use serde_json::Value;
use std::path::Path;

/// A scene of a sphere of radius 5 mm seen 48 pixels across its radius, its centre at (71.3, 60.6)
/// of a 160 x 120 frame, orthographic down -z, the lamp 45 degrees on the left.
fn write_scene(dir: &Path) -> String {
    let extent = 160.0 * 5.0 / 48.0;
    let (sx, sy) = (71.3 / 160.0 - 0.5, (0.5 - 60.6 / 120.0) * (120.0 / 160.0));
    let s45 = std::f64::consts::FRAC_1_SQRT_2;
    let path = dir.join("frame.toml");
    std::fs::write(
        &path,
        format!(
            "[sphere]\nradius = 5.0\n[light]\ndirection = [-{s45:?}, 0.0, {s45:?}]\n[camera]\n\
             extent = {extent:?}\ndirection = [0.0, 0.0, 1.0]\nlook_at = [{:?}, {:?}, 0.0]\n\
             width = 160\nheight = 120\n",
            -extent * sx,
            -extent * sy
        ),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn a_located_crop_fits_to_the_material_of_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let frame = dir.path().join("frame.exr");
    assert_success(&predict_observation(&write_scene(dir.path()), &frame, &[]));
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let out = sssfit(&[
        "locate",
        "--observed",
        &p("frame.exr"),
        "--radius",
        "5",
        "--light-angle",
        "45",
        "--crop",
        &p("crop.exr"),
        "--out",
        &p("located.toml"),
        "--report",
        &p("locate.json"),
    ]);
    assert_success(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("sphere in") && stdout.contains("extent"),
        "{stdout}"
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(p("locate.json")).unwrap()).unwrap();
    let extent = report["scale_mm"].as_f64().unwrap();
    assert!(
        (extent / (160.0 * 5.0 / 48.0) - 1.0).abs() < 3e-3,
        "extent {extent}"
    );
    let size = &report["window"]["size"];
    let located = std::fs::read_to_string(p("located.toml")).unwrap();
    assert!(
        located.contains("frame = [160, 120]") && located.contains("crop = ["),
        "{located}"
    );
    // The crop, fitted with the located scene: the material of the frame, within 3% (the light of the
    // interior pins the geometry: at this size the centre's 0.02 pixel of standard error is about 1%
    // of sigma_a; docs/photographs.md); and exactly what the whole frame gives with its located scene.
    let fit_of = |scene: &str, observed: &str, report: &str| -> Value {
        assert_success(&sssfit(&[
            "-q",
            "fit",
            "--scene",
            scene,
            "--observed",
            observed,
            "--model",
            "directional",
            "--samples",
            "64",
            "--report",
            report,
        ]));
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap()
    };
    let fit = fit_of(&p("located.toml"), &p("crop.exr"), &p("fit.json"));
    assert_success(&sssfit(&[
        "-q",
        "locate",
        "--observed",
        &p("frame.exr"),
        "--radius",
        "5",
        "--light-angle",
        "45",
        "--out",
        &p("whole.toml"),
    ]));
    let whole = fit_of(&p("whole.toml"), &p("frame.exr"), &p("whole.json"));
    let (c, w) = (&fit["channels"][0], &whole["channels"][0]);
    for (key, truth) in [("sigma_a", 0.02), ("sigma_s", 0.6)] {
        let (v, u) = (c[key].as_f64().unwrap(), w[key].as_f64().unwrap());
        assert!(
            (v / truth - 1.0).abs() < 0.03,
            "{key} = {v} against {truth}"
        );
        assert!(
            (v / u - 1.0).abs() < 1e-9,
            "{key}: the crop's {v}, the frame's {u}"
        );
    }
    let pixels = fit["observations"][0]["pixels"].as_u64().unwrap() as usize;
    let (w, h) = (
        size[0].as_u64().unwrap() as usize,
        size[1].as_u64().unwrap() as usize,
    );
    assert!(pixels > 0 && pixels < w * h, "{pixels} of {w} x {h}");
}

#[test]
fn bad_input_to_locate_is_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    assert_success(&predict_observation(
        &write_scene(dir.path()),
        &dir.path().join("frame.exr"),
        &[],
    ));
    // A frame with nothing in it.
    let empty = dir.path().join("empty.toml");
    std::fs::write(&empty, "[sphere]\nradius = 5.0\n[camera]\nextent = 100.0\nlook_at = [0.0, 80.0, 0.0]\nwidth = 32\nheight = 32\n").unwrap();
    assert_success(&predict_observation(
        empty.to_str().unwrap(),
        &dir.path().join("empty.exr"),
        &[],
    ));
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--observed".into(), p("empty.exr")], "no sphere"),
        (vec!["--observed".into(), p("missing.exr")], "missing.exr"),
        (
            vec![
                "--observed".into(),
                p("frame.exr"),
                "--radius".into(),
                "nan".into(),
            ],
            "--radius",
        ),
        (
            vec![
                "--observed".into(),
                p("frame.exr"),
                "--camera".into(),
                "pinhole".into(),
            ],
            "--fov-deg",
        ),
        (
            vec![
                "--observed".into(),
                p("frame.exr"),
                "--fov-deg".into(),
                "200".into(),
            ],
            "--fov-deg",
        ),
        (
            vec![
                "--observed".into(),
                p("frame.exr"),
                "--bin".into(),
                "2".into(),
            ],
            "--crop",
        ),
        (vec!["--observed".into(), p("frame.exr")], "glint"),
    ];
    for (args, fragment) in cases {
        let mut all: Vec<String> = vec!["locate".into(), "--out".into(), p("scene.toml")];
        all.extend(args.iter().cloned());
        if !args.contains(&"--radius".to_string()) {
            all.extend(["--radius".into(), "5".into()]);
        }
        if fragment != "glint" {
            all.extend(["--light-angle".into(), "45".into()]);
        }
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let out = sssfit(&refs);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{all:?}: {stderr}");
        assert!(stderr.contains(fragment), "{all:?}: {stderr}");
        assert!(
            !dir.path().join("scene.toml").exists(),
            "{all:?} wrote the scene"
        );
    }
}

#[test]
fn a_binned_crop_fits_to_the_coefficients_of_the_full_frame_within_their_standard_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    assert_success(&predict_observation(
        &write_scene(dir.path()),
        &dir.path().join("radiance.exr"),
        &["--samples", "64"],
    ));
    // A photograph: exposure 2, a black level, shot and read noise; no stderr channel.
    assert_success(&sssfit(&[
        "-q",
        "photograph",
        "--observed",
        &p("radiance.exr"),
        "--exposure",
        "2",
        "--black-level",
        "0.01",
        "--shot",
        "1e-4",
        "--read-noise",
        "1e-3",
        "--seed",
        "3",
        "--out",
        &p("photo.exr"),
    ]));
    let photo = p("photo.exr");
    let locate = |extra: &[&str], out: &str| {
        let mut args = vec![
            "-q",
            "locate",
            "--observed",
            &photo,
            "--radius",
            "5",
            "--light-angle",
            "45",
            "--out",
        ];
        let out = p(out);
        args.push(&out);
        args.extend_from_slice(extra);
        assert_success(&sssfit(&args));
    };
    locate(&[], "whole.toml");
    let crop = p("crop.exr");
    locate(&["--crop", &crop, "--bin", "2"], "binned.toml");
    assert!(
        std::fs::read_to_string(p("binned.toml"))
            .unwrap()
            .contains("bin = 2")
    );
    let fit = |scene: &str, observed: &str, report: &str| -> Value {
        assert_success(&sssfit(&[
            "-q",
            "fit",
            "--scene",
            &p(scene),
            "--observed",
            &p(observed),
            "--model",
            "directional",
            "--samples",
            "64",
            "--exposure",
            "free",
            "--offset",
            "free",
            "--report",
            &p(report),
        ]));
        serde_json::from_str(&std::fs::read_to_string(p(report)).unwrap()).unwrap()
    };
    let whole = fit("whole.toml", "photo.exr", "whole.json");
    let binned = fit("binned.toml", "crop.exr", "binned.json");
    let (w, b) = (&whole["channels"][0], &binned["channels"][0]);
    for key in ["sigma_a", "sigma_s", "exposure"] {
        let (x, y) = (w[key].as_f64().unwrap(), b[key].as_f64().unwrap());
        let se = b[format!("stderr_{key}")].as_f64().unwrap();
        assert!(
            (x - y).abs() < se,
            "{key}: the frame's {x}, the binned crop's {y} +- {se}"
        );
    }
}
