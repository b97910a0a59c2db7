//! Bad input at every entry point: scene TOML, JSON queries, EXR files and command-line numbers. No
//! panic, a clear error, and no partial output.

use proptest::prelude::*;
use sssfit::models::queries::parse_queries;
use sssfit::scene::Scene;
use std::process::Command;

/// Values that are wrong in interesting ways.
fn nasty_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e400".to_string()),
        Just("-1.0".to_string()),
        Just("0.0".to_string()),
        Just("1e-320".to_string()),
        Just("\"text\"".to_string()),
        Just("[]".to_string()),
        Just("[0.0, 0.0, 0.0]".to_string()),
        Just("[1.0, 2.0]".to_string()),
        Just("{}".to_string()),
        Just("true".to_string()),
        any::<f64>().prop_map(|x| format!("{x:?}")),
        any::<i64>().prop_map(|x| x.to_string()),
        "[ -~]{0,12}",
    ]
}

const SCENE: &str = "[sphere]\nradius = 10.0\ncenter = [0.0, 0.0, 0.0]\n[light]\nkind = \"directional\"\ndirection = [0.0, 0.0, 1.0]\nirradiance = 1.0\n[camera]\nkind = \"orthographic\"\ndirection = [0.7, 0.0, 0.7]\nup = [0.0, 1.0, 0.0]\nwidth = 16\nheight = 16\nextent = 22.0\n[material]\neta = 1.33\ng = 0.0\n";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    /// A valid scene with one value replaced, or lines dropped or duplicated: an error or a valid scene.
    #[test]
    fn scene_toml_never_panics(line in 0usize..18, value in nasty_value(), drop in 0usize..20, dup in 0usize..20) {
        let mut lines: Vec<String> = SCENE.lines().map(str::to_string).collect();
        let line = line % lines.len();
        if let Some((key, _)) = lines[line].clone().split_once(" = ") {
            lines[line] = format!("{key} = {value}");
        }
        if drop < lines.len() && drop != line { lines.remove(drop); }
        if dup < lines.len() { let l = lines[dup].clone(); lines.insert(dup, l); }
        match Scene::from_toml(&lines.join("\n")) {
            Ok(s) => {
                prop_assert!(s.sphere("the test").unwrap().radius > 0.0 && s.sphere("the test").unwrap().radius.is_finite());
                prop_assert!((s.camera.back.length() - 1.0).abs() < 1e-12 && (s.camera.up.length() - 1.0).abs() < 1e-12);
                prop_assert!(s.camera.width > 0 && s.camera.height > 0);
                prop_assert!(s.eta > 0.0 && s.g.abs() < 1.0);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn arbitrary_text_is_not_a_scene_but_no_panic(text in "\\PC{0,200}") {
        let _ = Scene::from_toml(&text);
        let _ = parse_queries(&text);
    }

    /// A valid query file with one field replaced by a nasty value.
    #[test]
    fn json_queries_never_panic(field in 0usize..10, value in nasty_value(), index in 0usize..3) {
        let names = ["sigma_a", "sigma_s", "g", "eta", "xi", "ni", "wi", "xo", "no", "wo"];
        let good = r#"{"sigma_a": 0.01, "sigma_s": 1.0, "g": 0.0, "eta": 1.33, "xi": [0,0,0], "ni": [0,0,1], "wi": [0,0,1], "xo": [1,0,0], "no": [0,0,1], "wo": [0,0,1]}"#;
        let mut items = vec![good.to_string(); 3];
        let v: serde_json::Value = serde_json::from_str(good).unwrap();
        let mut map = v.as_object().unwrap().clone();
        let replacement = serde_json::from_str(&value).unwrap_or(serde_json::Value::String(value.clone()));
        map.insert(names[field].to_string(), replacement);
        items[index] = serde_json::Value::Object(map).to_string();
        let text = format!("[{}]", items.join(","));
        match parse_queries(&text) {
            Ok(qs) => {
                for q in qs {
                    prop_assert!(q.material.sigma_s > 0.0 && q.material.sigma_a >= 0.0);
                    prop_assert!((q.query.ni.length() - 1.0).abs() < 1e-12);
                }
            }
            Err(e) => {
                let message = e.to_string();
                prop_assert!(message.contains(&format!("query {index}")) && message.contains(names[field]), "{}", message);
            }
        }
    }
}

/// A small valid EXR, as bytes.
fn valid_exr() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.exr");
    let v: Vec<f64> = (0..64).map(|k| k as f64 * 0.01).collect();
    sssfit::image::write_exr(&path, 8, 8, &[("R", &v), ("G", &v), ("B", &v)]).unwrap();
    std::fs::read(path).unwrap()
}

/// An EXR whose header declares a huge image (a corrupt size field, found by the fuzz test below: the
/// decoder allocated the declared 31 GB and aborted the process) is refused with a message, before
/// any pixel is decoded.
#[test]
fn an_exr_declaring_a_huge_image_is_refused() {
    let mut bytes = valid_exr();
    // The `dataWindow` attribute: its name, type `box2i`, size 16, then x_min, y_min, x_max, y_max.
    let key = b"dataWindow\0box2i\0";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("the writer stores a data window")
        + key.len()
        + 4;
    for corner in [8, 12] {
        bytes[at + corner..at + corner + 4].copy_from_slice(&99_999i32.to_le_bytes());
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.exr");
    std::fs::write(&path, &bytes).unwrap();
    let message = sssfit::image::read_exr(&path).unwrap_err().to_string();
    assert!(
        message.contains("huge.exr") && message.contains("100000 x 100000 pixels"),
        "{message}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Corrupted and truncated EXR files are read or refused, never a panic.
    #[test]
    fn corrupted_exr_files_never_panic(flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8), keep in 0.0f64..1.0) {
        let mut bytes = valid_exr();
        for (i, b) in flips {
            let k = i.index(bytes.len());
            bytes[k] = b;
        }
        let n = ((bytes.len() as f64) * keep).ceil() as usize;
        bytes.truncate(n.max(1));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.exr");
        std::fs::write(&path, &bytes).unwrap();
        match sssfit::image::read_exr(&path) {
            Ok(image) => {
                for (_, v) in &image.channels {
                    prop_assert_eq!(v.len(), image.width * image.height);
                }
            }
            Err(e) => prop_assert!(e.to_string().contains("bad.exr")),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(60))]

    /// Command-line numbers: the command succeeds or exits with 2 and a message, never panics (101),
    /// and leaves no output or temporary file behind when it fails.
    #[test]
    fn command_line_numbers(sigma_a in nasty_value(), sigma_s in nasty_value(), radius in nasty_value(), samples in nasty_value()) {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("p.exr");
        let result = Command::new(env!("CARGO_BIN_EXE_sssfit"))
            .args(["-q", "predict", "--model", "dipole", "--radius", &radius, "--sigma-a", &sigma_a, "--sigma-s", &sigma_s, "--samples", &samples, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let code = result.status.code();
        prop_assert!(code == Some(0) || code == Some(2), "exit {:?}: {}", code, String::from_utf8_lossy(&result.stderr));
        if code == Some(2) {
            prop_assert!(!result.stderr.is_empty());
            prop_assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none(), "files left behind");
        } else {
            prop_assert!(out.exists());
        }
    }
}
