//! `sssfit batch`: a manifest of jobs run through the built binary, each in its own folder; a failed job
//! recorded while the others finish; a rerun that runs only what did not finish or changed; one job
//! alone with `--index` and the summary after; bad manifests refused with nothing written.

use crate::common::cli::{assert_success, sssfit};
use serde_json::Value;
use std::path::Path;
use std::process::Output;

/// The scene of the jobs: the paper's at R = 5 mm, 12 x 12 pixels.
const SCENE: &str = "[sphere]\nradius = 5.0\n[camera]\nwidth = 12\nheight = 12\n";

/// Four small jobs: a prediction, a fit of the prediction made beforehand (a fixed rule), a render,
/// and a fit of an observation `observed` (missing, unless the test makes it: the bad job).
fn manifest(render_spp: u32) -> String {
    format!(
        r#"
[[job]]
name = "predict-a"
command = "predict"
args = ["--scene", "scene.toml", "--model", "directional", "--sigma-a", "0.02", "--sigma-s", "0.6",
        "--samples", "16", "--out", "p.exr"]

[[job]]
name = "fit-a"
command = "fit"
args = ["--scene", "scene.toml", "--observed", "obs.exr", "--model", "directional", "--samples", "16",
        "--report", "fit.json", "--prediction", "sub/pred.exr"]

[[job]]
name = "bad"
command = "fit"
args = ["--scene", "scene.toml", "--observed=missing.exr", "--model", "dipole", "--samples", "16",
        "--report", "fit.json"]

[[job]]
name = "render-a"
command = "render"
args = ["--scene", "scene.toml", "--sigma-a", "0.02", "--sigma-s", "0.6", "--spp", "{render_spp}",
        "--batches", "2", "--out", "r.exr"]
"#
    )
}

/// A folder with the scene, the observation of the fit and the manifest.
fn setup(dir: &Path) {
    std::fs::write(dir.join("scene.toml"), SCENE).unwrap();
    let scene = dir.join("scene.toml");
    let obs = dir.join("obs.exr");
    assert_success(&sssfit(&[
        "-q",
        "predict",
        "--scene",
        scene.to_str().unwrap(),
        "--model",
        "directional",
        "--sigma-a",
        "0.03",
        "--sigma-s",
        "0.8",
        "--samples",
        "16",
        "--out",
        obs.to_str().unwrap(),
    ]));
    std::fs::write(dir.join("jobs.toml"), manifest(4)).unwrap();
}

fn batch(dir: &Path, out: &str, extra: &[&str]) -> Output {
    let m = dir.join("jobs.toml");
    let o = dir.join(out);
    let mut args = vec![
        "-q",
        "batch",
        m.to_str().unwrap(),
        "--out",
        o.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    sssfit(&args)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn modified(path: &Path) -> std::time::SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

/// The summary's row of job `name`.
fn row<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .unwrap()
}

#[test]
fn a_bad_job_fails_alone_and_a_rerun_runs_only_what_did_not_finish() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    // 1. The bad job fails; the others finish, each in its folder; the exit status says so.
    let first = batch(d, "out", &[]);
    assert_eq!(first.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(stderr.contains("1 of 4 jobs failed"), "{stderr}");
    let out = d.join("out");
    for file in [
        "predict-a/p.exr",
        "fit-a/fit.json",
        "fit-a/sub/pred.exr",
        "render-a/r.exr",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    assert!(!out.join("bad").exists());
    // No temporary folder is left behind.
    let hidden: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with('.') && n != ".failed")
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
    // The summary: the bad job's error, the fit's estimates as its report gives them.
    let summary = json(&out.join("summary.json"));
    let bad = row(&summary, "bad");
    assert_eq!(bad["status"], "failed");
    assert_eq!(bad["exit_code"], 2);
    assert!(
        bad["error"].as_str().unwrap().contains("missing.exr"),
        "{bad}"
    );
    let fit = row(&summary, "fit-a");
    assert_eq!(fit["status"], "done");
    let report = json(&out.join("fit-a/fit.json"));
    for key in ["sigma_a", "sigma_s", "stderr_sigma_a", "stderr_sigma_s"] {
        assert_eq!(
            fit["estimates"][0][key], report["channels"][0][key],
            "{key}"
        );
    }
    // The fit recovers the observation's material.
    let sigma_a = report["channels"][0]["sigma_a"].as_f64().unwrap();
    assert!((sigma_a / 0.03 - 1.0).abs() < 1e-4, "{sigma_a}");
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(
        csv.lines()
            .any(|l| l.starts_with("bad,fit,failed,") && l.contains("missing.exr"))
    );
    // 2. Fixed (the observation made), a rerun runs the bad job alone.
    let markers = ["predict-a", "fit-a", "render-a"].map(|n| out.join(n).join("job.json"));
    let before = markers.clone().map(|m| modified(&m));
    std::fs::copy(d.join("obs.exr"), d.join("missing.exr")).unwrap();
    let second = batch(d, "out", &[]);
    assert_success(&second);
    let stdout = String::from_utf8_lossy(&second.stdout);
    assert!(stdout.contains("1 done, 3 skipped"), "{stdout}");
    assert_eq!(markers.clone().map(|m| modified(&m)), before);
    assert!(out.join("bad/fit.json").is_file());
    assert!(!out.join(".failed/bad.json").exists());
    assert_eq!(
        row(&json(&out.join("summary.json")), "bad")["status"],
        "done"
    );
    // 3. A changed job runs again, and only it; its folder is replaced.
    std::fs::write(d.join("jobs.toml"), manifest(8)).unwrap();
    let third = batch(d, "out", &[]);
    assert_success(&third);
    assert!(String::from_utf8_lossy(&third.stdout).contains("1 done, 3 skipped"));
    let marker = json(&out.join("render-a/job.json"));
    assert!(
        marker["job"]["args"]
            .as_array()
            .unwrap()
            .contains(&"8".into())
    );
}

#[test]
fn index_runs_one_job_and_the_split_gives_the_same_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    std::fs::copy(d.join("obs.exr"), d.join("missing.exr")).unwrap();
    // One job alone: no other folder, no summary.
    assert_success(&batch(d, "split", &["--index", "1"]));
    let split = d.join("split");
    assert!(split.join("fit-a/fit.json").is_file());
    for other in ["predict-a", "bad", "render-a", "summary.csv"] {
        assert!(!split.join(other).exists(), "{other}");
    }
    // The summary of a partial batch says what has not run, and fails.
    let partial = batch(d, "split", &["--summary"]);
    assert_eq!(partial.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&partial.stderr).contains("0 of 4 jobs failed, 3 not run"));
    assert_eq!(
        row(&json(&split.join("summary.json")), "bad")["status"],
        "pending"
    );
    // The other jobs one by one, backwards; then the whole batch at once elsewhere: the same files.
    for i in ["3", "2", "0"] {
        assert_success(&batch(d, "split", &["--index", i]));
    }
    assert_success(&batch(d, "split", &["--summary"]));
    assert_success(&batch(d, "whole", &[]));
    for file in ["predict-a/p.exr", "render-a/r.exr", "fit-a/sub/pred.exr"] {
        let a = std::fs::read(split.join(file)).unwrap();
        let b = std::fs::read(d.join("whole").join(file)).unwrap();
        assert!(a == b, "{file} differs");
    }
    let estimates = |out: &str| {
        let s = json(&d.join(out).join("summary.json"));
        s["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["estimates"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(estimates("split"), estimates("whole"));
    // An index past the end is refused.
    let past = batch(d, "split", &["--index", "4"]);
    assert_eq!(past.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&past.stderr).contains("--index 4: the manifest has 4 jobs"));
}

#[test]
fn bad_manifests_are_refused_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let job = |name: &str, command: &str, args: &str| {
        format!("[[job]]\nname = \"{name}\"\ncommand = \"{command}\"\nargs = {args}\n")
    };
    let ok = job(
        "a",
        "bssrdf",
        r#"["--model", "dipole", "--queries", "q.json"]"#,
    );
    let cases = [
        (
            job("b", "frobnicate", "[]"),
            "job 2 (`b`): unknown command `frobnicate`",
        ),
        (
            job("b", "batch", "[]"),
            "job 2 (`b`): unknown command `batch`",
        ),
        (
            job(
                "A",
                "bssrdf",
                r#"["--model", "dipole", "--queries", "q.json"]"#,
            ),
            "job 2 (`A`): the name of job 1 again",
        ),
        (
            job("../x", "bssrdf", "[]"),
            "job 2 (`../x`): the name `../x` is not a safe folder name",
        ),
        (
            "[[job]]\nname = \"b\"\nargs = []\n".to_string(),
            "job 2 (`b`): no `command`",
        ),
        (
            "[[job]]\ncommand = \"fit\"\n".to_string(),
            "job 2: no `name`",
        ),
        (
            "[[job]]\nname = \"b\"\ncommand = \"fit\"\n".to_string(),
            "job 2 (`b`): no `args`",
        ),
        (
            job(
                "b",
                "bssrdf",
                r#"["--model", "dipole", "--queries", "q.json", "--output", "../o.json"]"#,
            ),
            "job 2 (`b`): --output ../o.json: an output must be a relative path inside the job's folder",
        ),
        (
            job(
                "b",
                "bssrdf",
                r#"["--model", "dipole", "--queries", "q.json", "--frob"]"#,
            ),
            "job 2 (`b`): bssrdf: unexpected argument '--frob'",
        ),
        (
            job("b", "bssrdf", r#"["--model", "dipole"]"#),
            "job 2 (`b`): bssrdf: the following required arguments were not provided",
        ),
        (
            "[[job]]\nname = \"b\"\ncommand = \"fit\"\nargs = []\nextra = 1\n".to_string(),
            "unknown field `extra`",
        ),
    ];
    let m = d.join("m.toml");
    let out = d.join("out");
    for (second, message) in cases {
        std::fs::write(&m, format!("{ok}\n{second}")).unwrap();
        let result = sssfit(&[
            "-q",
            "batch",
            m.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{message}: {stderr}");
        assert!(
            stderr.contains(message),
            "expected `{message}` in: {stderr}"
        );
        assert!(!out.exists(), "{message}: the output folder was made");
    }
    std::fs::write(&m, "").unwrap();
    let empty = sssfit(&[
        "-q",
        "batch",
        m.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(empty.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&empty.stderr).contains("no [[job]] tables"));
    assert!(!out.exists());
}

#[test]
fn a_failed_task_of_an_array_says_where_its_record_is() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    setup(d);
    let failed = batch(d, "out", &["--index", "2"]);
    assert_eq!(failed.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(stderr.contains("job 2 (`bad`) failed: see") && stderr.contains(".failed/bad.json"));
    let record = json(&d.join("out/.failed/bad.json"));
    assert_eq!(record["status"], "failed");
    assert_eq!(record["job"]["name"], "bad");
    assert!(!d.join("out/bad").exists() && !d.join("out/summary.csv").exists());
}
