//! `sssfit bssrdf` end to end: the reference values through the command line, and every error case.

use crate::common;

use common::assert_printed;
use common::cli::{assert_success, sssfit};
use serde_json::{Value, json};
use std::path::Path;

fn query(sigma_a: f64, sigma_s: f64, wi: [f64; 3], xo: [f64; 3]) -> Value {
    json!({"sigma_a": sigma_a, "sigma_s": sigma_s, "g": 0.0, "eta": 1.33,
           "xi": [0, 0, 0], "ni": [0, 0, 1], "wi": wi, "xo": xo, "no": [0, 0, 1], "wo": [0, 0, 1]})
}

fn run_queries(dir: &Path, model: &str, queries: &Value) -> Vec<Value> {
    let path = dir.join("q.json");
    std::fs::write(&path, queries.to_string()).unwrap();
    let out = sssfit(&[
        "bssrdf",
        "--model",
        model,
        "--queries",
        path.to_str().unwrap(),
    ]);
    assert_success(&out);
    let Value::Array(results) = serde_json::from_slice(&out.stdout).unwrap() else {
        panic!("not an array")
    };
    results
}

#[test]
fn reference_values_through_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let s45 = 45f64.to_radians().sin();
    let queries = json!([
        query(0.01, 1.0, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),
        query(0.01, 1.0, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        query(0.01, 1.0, [s45, 0.0, s45], [-1.0, 0.0, 0.0]),
        query(0.5, 0.5, [0.0, 0.0, 1.0], [5.0, 0.0, 0.0]),
    ]);
    let results = run_queries(dir.path(), "directional", &queries);
    assert_eq!(results.len(), 4);
    for (result, printed) in results.iter().zip([
        "2.8178748e-01",
        "1.1410341e-02",
        "1.5240881e-02",
        "5.2368461e-06",
    ]) {
        assert_printed(result["sd"].as_f64().unwrap(), printed, "sd");
        // S = T12 S_d T21 with both transmittances at the given angles.
        let s = result["s"].as_f64().unwrap();
        assert!(s < result["sd"].as_f64().unwrap() && s > 0.9 * result["sd"].as_f64().unwrap());
        for key in ["dsd_dsigma_a", "dsd_dsigma_s", "ds_dsigma_a", "ds_dsigma_s"] {
            assert!(result[key].as_f64().unwrap().is_finite(), "{key}");
        }
    }
    let results = run_queries(
        dir.path(),
        "dipole",
        &json!([query(0.01, 1.0, [0.0, 0.0, 1.0], [2.0, 0.0, 0.0])]),
    );
    assert_printed(
        results[0]["sd"].as_f64().unwrap() * std::f64::consts::PI,
        "8.788832e-03",
        "R_d(2)",
    );
}

#[test]
fn output_file_equals_standard_output() {
    let dir = tempfile::tempdir().unwrap();
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/queries.json");
    let out_path = dir.path().join("out.json");
    let to_stdout = sssfit(&["bssrdf", "--model", "dipole", "--queries", example]);
    let to_file = sssfit(&[
        "bssrdf",
        "--model",
        "dipole",
        "--queries",
        example,
        "--output",
        out_path.to_str().unwrap(),
    ]);
    assert_success(&to_stdout);
    assert_success(&to_file);
    assert!(to_file.stdout.is_empty());
    assert_eq!(std::fs::read(&out_path).unwrap(), to_stdout.stdout);
}

/// Run a bad queries file: exit code 2, a message containing every `expected` fragment, and the
/// existing output file untouched (no partial output).
#[track_caller]
fn rejects(text: &str, expected: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q.json");
    std::fs::write(&path, text).unwrap();
    let out_path = dir.path().join("out.json");
    std::fs::write(&out_path, "previous").unwrap();
    let out = sssfit(&[
        "bssrdf",
        "--model",
        "directional",
        "--queries",
        path.to_str().unwrap(),
        "--output",
        out_path.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    for fragment in expected {
        assert!(stderr.contains(fragment), "`{fragment}` not in: {stderr}");
    }
    assert_eq!(std::fs::read_to_string(&out_path).unwrap(), "previous");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        2,
        "a temporary file was left behind"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn invalid_queries_are_rejected_with_their_index_and_field() {
    let good = query(0.01, 1.0, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
    let with = |index: usize, edit: &dyn Fn(&mut serde_json::Map<String, Value>)| {
        let mut bad = good.clone();
        edit(bad.as_object_mut().unwrap());
        let mut all = vec![good.clone(); 3];
        all[index] = bad;
        Value::Array(all).to_string()
    };
    rejects(
        &with(1, &|m| {
            m.remove("sigma_a");
        }),
        &["query 1", "`sigma_a`", "missing"],
    );
    rejects(
        &with(2, &|m| {
            m.insert("sigma_s".into(), json!(0.0));
        }),
        &["query 2", "`sigma_s`", "> 0"],
    );
    rejects(
        &with(0, &|m| {
            m.insert("sigma_a".into(), json!(-1.0));
        }),
        &["query 0", "`sigma_a`", "-1"],
    );
    rejects(
        &with(1, &|m| {
            m.insert("g".into(), json!(1.0));
        }),
        &["query 1", "`g`"],
    );
    rejects(
        &with(1, &|m| {
            m.insert("eta".into(), json!("1.33"));
        }),
        &["query 1", "`eta`", "expected a number"],
    );
    rejects(
        &with(2, &|m| {
            m.insert("ni".into(), json!([0, 0, 0]));
        }),
        &["query 2", "`ni`", "zero length"],
    );
    rejects(
        &with(2, &|m| {
            m.insert("wo".into(), json!([0, 1]));
        }),
        &["query 2", "`wo`", "3 numbers"],
    );
    rejects(
        &with(0, &|m| {
            m.insert("sigma_A".into(), json!(1.0));
        }),
        &["query 0", "`sigma_A`", "unknown field"],
    );
    // A number too large for f64 is refused by the JSON reader, with its position.
    let huge = with(1, &|m| {
        m.insert("xo".into(), json!([1, 0, 0]));
    })
    .replacen("[1,0,0]", "[1e999,0,0]", 1);
    rejects(&huge, &["not valid JSON", "out of range", "line 1"]);
    rejects("[1, 2]", &["query 0", "not a JSON object"]);
    rejects("{\"sigma_a\": 1}", &["not a JSON array"]);
    rejects("[{\"sigma_a\": 1", &["not valid JSON", "EOF"]);
}

#[test]
fn a_missing_queries_file_is_an_input_error() {
    let out = sssfit(&[
        "bssrdf",
        "--model",
        "directional",
        "--queries",
        "/nonexistent/q.json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/q.json"));
    let out = sssfit(&["bssrdf", "--model", "better", "--queries", "q.json"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown model"));
}

/// A reader that closes the pipe early (`sssfit bssrdf ... | head`) ends the process by SIGPIPE, as
/// any Unix filter, with no panic on stderr: the output (about 2 MB) does not fit in the pipe's
/// buffer, so the process is still writing when the pipe closes.
#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let one = query(0.01, 1.0, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
    let queries = Value::Array(vec![one; 20_000]);
    let path = dir.path().join("q.json");
    std::fs::write(&path, queries.to_string()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_sssfit"))
        .args(["bssrdf", "--model", "dipole", "--queries"])
        .arg(&path)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}", out.status);
}
