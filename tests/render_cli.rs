//! `sssfit render` on the command line: outputs, the time limit, determinism across thread counts, and
//! the validation of every input (exit code 2, a message naming the problem, nothing written).

use crate::common::cli::{assert_success, sssfit};
use sssfit::image::read_exr;
use std::path::Path;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn write_scene(dir: &Path, name: &str, toml: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, toml).unwrap();
    path.display().to_string()
}

const SMALL: &str = "[sphere]\nradius = 2.0\n[camera]\nwidth = 10\nheight = 8\n";

#[test]
fn a_render_writes_the_image_its_standard_errors_and_a_preview() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "s.toml", SMALL);
    let out = dir.path().join("obs.exr");
    let o = sssfit(&[
        "render",
        "--scene",
        &scene,
        "--sigma-a",
        "0.05",
        "--sigma-s",
        "1",
        "--spp",
        "32",
        "--batches",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_success(&o);
    let stdout = text(&o.stdout);
    assert!(
        stdout.contains("K = 3") && stdout.contains("D_K = "),
        "{stdout}"
    );
    assert!(
        stdout.contains("done: 32 samples per pixel (8 in each of 4 batches),"),
        "{stdout}"
    );
    let exr = read_exr(&out).unwrap();
    assert_eq!((exr.width, exr.height), (10, 8));
    let names: Vec<&str> = exr.channels.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["B", "G", "R", "stderr"]);
    let (r, se) = (exr.channel("R").unwrap(), exr.channel("stderr").unwrap());
    assert_eq!(r, exr.channel("G").unwrap());
    assert_eq!(r, exr.channel("B").unwrap());
    assert!(r.iter().any(|v| *v > 0.0) && r.iter().all(|v| v.is_finite() && *v >= 0.0));
    assert!(
        se.iter()
            .zip(r)
            .all(|(s, v)| *s >= 0.0 && (*v > 0.0 || *s == 0.0))
    );
    assert!(dir.path().join("obs.png").is_file());
}

/// The samples per pixel that a render's report says it made.
fn reported_spp(stdout: &str) -> u64 {
    let line = stdout.lines().find(|l| l.starts_with("done: ")).unwrap();
    line["done: ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// The render time in seconds that a render's report gives.
fn reported_seconds(stdout: &str) -> f64 {
    let line = stdout.lines().find(|l| l.starts_with("done: ")).unwrap();
    let before = line.split(" s (").next().unwrap();
    before.rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn the_time_limit_holds_whatever_the_samples_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    // 16 billion samples per pixel, days of work: the limit stops it within a round of the samples.
    let scene = write_scene(dir.path(), "s.toml", SMALL);
    let limit = 2.0;
    let render = |spp: &str, extra: &[&str], out: &str| {
        let mut args = vec![
            "render",
            "--scene",
            &scene,
            "--sigma-a",
            "0.05",
            "--sigma-s",
            "1",
            "--spp",
            spp,
            "--out",
            out,
            "-q",
        ];
        args.extend_from_slice(extra);
        let clock = std::time::Instant::now();
        let o = sssfit(&args);
        assert_success(&o);
        (text(&o.stdout), clock.elapsed().as_secs_f64())
    };
    let (stdout, wall) = render("16000000000", &["--time-limit", "2"], &path("limited.exr"));
    // Within 10% of the limit, with 1 s for the start-up (scene, beam, process) on a loaded machine;
    // the old batch-wise check ran for a whole batch of a billion samples per pixel.
    assert!(wall < 1.1 * limit + 1.0, "{wall} s\n{stdout}");
    let seconds = reported_seconds(&stdout);
    assert!((0.9 * limit..=1.1 * limit).contains(&seconds), "{stdout}");
    let spp = reported_spp(&stdout);
    assert!(spp >= 16 && spp.is_multiple_of(16), "{stdout}");
    assert!(
        stdout.contains(&format!(
            "done: {spp} samples per pixel ({} in each of 16 batches) of 16000000000 asked: time limit reached",
            spp / 16
        )),
        "{stdout}"
    );
    // The samples reported are those made: the render without a limit at that spp gives the same bytes.
    let (full, _) = render(&spp.to_string(), &[], &path("full.exr"));
    assert!(!full.contains("time limit"), "{full}");
    let bytes = |name: &str| std::fs::read(dir.path().join(name)).unwrap();
    assert_eq!(bytes("limited.exr"), bytes("full.exr"));
    let exr = read_exr(Path::new(&path("limited.exr"))).unwrap();
    assert!(exr.channel("stderr").unwrap().iter().any(|s| *s > 0.0));
}

#[test]
fn the_paper_scene_by_radius_and_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    // --radius: the paper's 128 x 128 scene; a limit far below one sample per batch still makes one.
    let o = sssfit(&[
        "render",
        "--radius",
        "5",
        "--sigma-a",
        "0.01",
        "--sigma-s",
        "0.3",
        "--spp",
        "128",
        "--batches",
        "64",
        "--time-limit",
        "0.001",
        "--out",
        &path("limited.exr"),
        "-q",
    ]);
    assert_success(&o);
    assert!(
        text(&o.stdout).contains(
            "done: 64 samples per pixel (1 in each of 64 batches) of 128 asked: time limit reached"
        ),
        "{}",
        text(&o.stdout)
    );
    let exr = read_exr(Path::new(&path("limited.exr"))).unwrap();
    assert_eq!((exr.width, exr.height), (128, 128));
    assert!(exr.channel("stderr").unwrap().iter().any(|s| *s > 0.0));
    // The same render in one and in two threads: the same bytes.
    let scene = write_scene(dir.path(), "s.toml", SMALL);
    for threads in ["1", "2"] {
        let o = sssfit(&[
            "render",
            "--scene",
            &scene,
            "--sigma-a",
            "0.05",
            "--sigma-s",
            "1",
            "--spp",
            "16",
            "--batches",
            "4",
            "--jitter",
            "--seed",
            "3",
            "--threads",
            threads,
            "--out",
            &path(&format!("t{threads}.exr")),
            "-q",
        ]);
        assert_success(&o);
    }
    let bytes = |name: &str| std::fs::read(dir.path().join(name)).unwrap();
    assert_eq!(bytes("t1.exr"), bytes("t2.exr"));
}

#[test]
fn a_constant_environment_and_an_index_matched_sphere_with_the_unscattered_part() {
    let dir = tempfile::tempdir().unwrap();
    let toml = "[sphere]\nradius = 1.0\n[light]\nkind = \"constant\"\nradiance = 2.0\n[camera]\nwidth = 9\nheight = 9\n[material]\neta = 1.0\n";
    let scene = write_scene(dir.path(), "s.toml", toml);
    let (out, direct) = (dir.path().join("obs.exr"), dir.path().join("direct.exr"));
    let o = sssfit(&[
        "render",
        "--scene",
        &scene,
        "--sigma-a",
        "0.2",
        "--sigma-s",
        "0.5",
        "--spp",
        "32",
        "--out",
        out.to_str().unwrap(),
        "--unscattered",
        direct.to_str().unwrap(),
        "-q",
    ]);
    assert_success(&o);
    assert!(text(&o.stdout).contains("constant environment"));
    // The centre pixel sees the straight-through light exp(-sigma_t 2R) L_env (no glint at eta = 1).
    let d = read_exr(&direct).unwrap();
    let centre = d.channel("R").unwrap()[4 * 9 + 4];
    let expected = 2.0 * (-0.7f64 * 2.0).exp();
    assert!(
        (f64::from(centre) - expected).abs() < 1e-6 * expected,
        "{centre} vs {expected}"
    );
    assert!(d.channel("stderr").unwrap().iter().all(|s| *s == 0.0));
    let scattered = read_exr(&out).unwrap();
    assert!(scattered.channel("R").unwrap()[4 * 9 + 4] > 0.0);
    assert!(dir.path().join("direct.png").is_file());
}

#[test]
fn invalid_inputs_exit_with_code_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "s.toml", SMALL);
    let low_eta = write_scene(
        dir.path(),
        "eta.toml",
        "[sphere]\nradius = 1.0\n[material]\neta = 0.8\n",
    );
    let out = dir.path().join("out").join("obs.exr");
    std::fs::create_dir(dir.path().join("out")).unwrap();
    let out = out.to_str().unwrap();
    let base = |extra: &[&'static str]| {
        let mut v: Vec<String> = [
            "render",
            "--scene",
            &scene,
            "--sigma-a",
            "0.1",
            "--sigma-s",
            "1",
            "-q",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                "render",
                "--scene",
                &scene,
                "--sigma-a",
                "-1",
                "--sigma-s",
                "1",
                "--out",
                out,
            ]
            .into_iter()
            .map(String::from)
            .collect(),
            "sigma_a",
        ),
        (
            vec![
                "render",
                "--scene",
                &scene,
                "--sigma-a",
                "0.1",
                "--sigma-s",
                "NaN",
                "--out",
                out,
            ]
            .into_iter()
            .map(String::from)
            .collect(),
            "sigma_s",
        ),
        (
            vec![
                "render",
                "--scene",
                &low_eta,
                "--sigma-a",
                "0.1",
                "--sigma-s",
                "1",
                "--out",
                out,
            ]
            .into_iter()
            .map(String::from)
            .collect(),
            "eta",
        ),
        (
            vec![
                "render",
                "--scene",
                "/nonexistent/s.toml",
                "--sigma-a",
                "0.1",
                "--sigma-s",
                "1",
                "--out",
                out,
            ]
            .into_iter()
            .map(String::from)
            .collect(),
            "cannot read the scene",
        ),
        (base(&["--spp", "0"]), "spp"),
        (
            base(&["--spp", "10", "--batches", "4"]),
            "multiple of the number of batches",
        ),
        (base(&["--batches", "1"]), "batches"),
        (base(&["--time-limit", "-3"]), "--time-limit"),
        (base(&["--time-limit", "0"]), "--time-limit"),
        (base(&["--threads", "0"]), "--threads"),
        (base(&["--max-order", "0"]), "max-order"),
        (
            base(&["--jitter", "--unscattered", "/tmp/never-written-u.exr"]),
            "--unscattered",
        ),
    ];
    for (mut args, needle) in cases {
        if !args.iter().any(|a| a == "--out") {
            args.extend(["--out".to_string(), out.to_string()]);
        }
        let o = sssfit(&args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(
            err.contains(needle),
            "{args:?}: expected {needle:?} in {err}"
        );
        assert_eq!(
            std::fs::read_dir(dir.path().join("out")).unwrap().count(),
            0,
            "{args:?} wrote something"
        );
    }
    // Bad output paths.
    let missing = dir.path().join("missing").join("obs.exr");
    for (path, needle) in [
        (missing.to_str().unwrap(), "does not exist"),
        ("obs.png", ".exr"),
    ] {
        let mut args = base(&[]);
        args.extend(["--out".to_string(), path.to_string()]);
        let o = sssfit(&args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
        assert_eq!(o.status.code(), Some(2));
        assert!(text(&o.stderr).contains(needle), "{}", text(&o.stderr));
    }
    let mut args = base(&[]);
    args.extend(
        ["--out", out, "--unscattered", out]
            .iter()
            .map(|s| s.to_string()),
    );
    let o = sssfit(&args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("another file"),
        "{}",
        text(&o.stderr)
    );
    assert!(!Path::new("obs.png").exists());
}

#[test]
fn gradients_add_the_derivative_channels_and_leave_the_image_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "s.toml", SMALL);
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "render",
            "--scene",
            &scene,
            "--sigma-a",
            "0.05",
            "--sigma-s",
            "1",
            "--spp",
            "32",
            "--batches",
            "4",
            "-q",
            "--out",
        ];
        let path = out.to_str().unwrap().to_string();
        args.push(&path);
        args.extend_from_slice(extra);
        let o = sssfit(&args);
        assert_success(&o);
        read_exr(&out).unwrap()
    };
    let plain = run("plain.exr", &[]);
    let with = run("grad.exr", &["--gradients"]);
    let names: Vec<&str> = with.channels.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "B",
            "G",
            "R",
            "dL/dsigma_a",
            "dL/dsigma_a.stderr",
            "dL/dsigma_s",
            "dL/dsigma_s.stderr",
            "stderr"
        ]
    );
    // The same paths: the image is bit-identical.
    assert_eq!(plain.channel("R"), with.channel("R"));
    assert_eq!(plain.channel("stderr"), with.channel("stderr"));
    // More absorption darkens every lit pixel; the standard errors are non-negative.
    let da = with.channel("dL/dsigma_a").unwrap();
    let r = with.channel("R").unwrap();
    assert!(
        da.iter()
            .zip(r)
            .all(|(d, v)| *d <= 0.0 && (*v > 0.0 || *d == 0.0))
    );
    assert!(
        with.channel("dL/dsigma_s.stderr")
            .unwrap()
            .iter()
            .all(|s| *s >= 0.0 && s.is_finite())
    );
}

#[test]
fn a_mirrored_render_says_so_and_a_fit_uses_each_mirror_pair_once() {
    use sssfit::fit::{FitOptions, Mask, Observation, Selection, fit};
    use sssfit::image::attribute;
    use sssfit::models::BssrdfKind;
    use sssfit::scene::{Mirror, Scene};
    let dir = tempfile::tempdir().unwrap();
    let toml = "[sphere]\nradius = 5.0\n[camera]\nwidth = 24\nheight = 24\n";
    let scene_path = write_scene(dir.path(), "s.toml", toml);
    let scene = Scene::from_toml(toml).unwrap();
    let render = |name: &str, mirror: bool| {
        let out = dir.path().join(name);
        let mut args = vec![
            "render",
            "--scene",
            &scene_path,
            "--sigma-a",
            "0.01",
            "--sigma-s",
            "0.3",
            "--spp",
            "256",
            "--seed",
            "3",
            "--quiet",
            "--out",
        ];
        args.push(out.to_str().unwrap());
        if mirror {
            args.push("--mirror");
        }
        let o = sssfit(&args);
        assert_success(&o);
        if mirror {
            assert!(text(&o.stdout).contains("mirror: one pixel of each mirror pair (rows)"));
        }
        out
    };
    let (m_path, u_path) = (render("m.exr", true), render("u.exr", false));
    let (m, u) = (read_exr(&m_path).unwrap(), read_exr(&u_path).unwrap());
    assert_eq!(m.attribute(attribute::MIRROR), Some("rows"));
    assert_eq!(u.attribute(attribute::MIRROR), None);
    // 1. The mirrored file's fitted pixels are the primary sphere pixels, its copies left out.
    let (w, h) = (24, 24);
    let primary = |k: usize| Mirror::Rows.is_primary(k / w, k % w, w, h);
    let sphere = scene.object_mask();
    let obs_m = Observation::read(&m_path, &scene, false).unwrap();
    let expected: Vec<usize> = (0..w * h).filter(|&k| sphere[k] && primary(k)).collect();
    assert_eq!(obs_m.pixels, expected);
    assert_eq!(
        obs_m.left_out.mirror,
        sphere.iter().filter(|s| **s).count() - expected.len()
    );
    // 2. Its fit is the fit of the unmirrored render (the same streams) restricted to the primary
    //    half: the same estimates and standard errors.
    let half = Selection {
        mask: Some(Mask {
            name: "primary half".into(),
            width: w,
            height: h,
            fit: (0..w * h).map(primary).collect(),
        }),
        ..Selection::default()
    };
    let obs_u = Observation::read_selected(&u_path, &scene, &half).unwrap();
    assert_eq!(obs_u.pixels, obs_m.pixels);
    let options = FitOptions::default();
    let channel = |obs: &Observation| {
        let (report, _) = fit(&scene, BssrdfKind::Directional, obs, &options).unwrap();
        report.channels[0].clone()
    };
    let (fm, fu) = (channel(&obs_m), channel(&obs_u));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
    assert!(
        close(fm.sigma_a, fu.sigma_a) && close(fm.sigma_s, fu.sigma_s),
        "{fm:?} {fu:?}"
    );
    assert!(close(fm.stderr_sigma_a, fu.stderr_sigma_a), "{fm:?} {fu:?}");
    assert!(close(fm.stderr_sigma_s, fu.stderr_sigma_s), "{fm:?} {fu:?}");
    // 3. Read as independent pixels (the attribute dropped), the copies would claim standard errors
    //    sqrt(2) too small.
    let mut naive = m.clone();
    naive.attributes.clear();
    let f_naive = channel(&Observation::from_exr(&naive, "naive", &scene, false).unwrap());
    for (a, b) in [
        (f_naive.stderr_sigma_a, fm.stderr_sigma_a),
        (f_naive.stderr_sigma_s, fm.stderr_sigma_s),
    ] {
        assert!((0.66..0.76).contains(&(a / b)), "naive {a} vs {b}");
    }
    // 4. A mirror the scene does not have is refused.
    let mut columns = m.clone();
    columns.attributes = vec![(attribute::MIRROR.into(), "columns".into())];
    let e = Observation::from_exr(&columns, "columns", &scene, false).unwrap_err();
    assert!(e.to_string().contains("mirrored render"), "{e}");
}
