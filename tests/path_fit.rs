//! Fits with the path model (`--model path`) of images rendered by the renderer with other seeds: the
//! coefficients recovered within their standard errors, the model's share of those errors against the
//! spread of fits with independent records, a constant environment, RGB channels fitted one by one, and
//! the error cases.

use sssfit::fit::{
    FitError, FitOptions, JointObservation, Observation, PathFitOptions, PathStart, fit, fit_path,
};
use sssfit::image::ExrImage;
use sssfit::image_model::ModelKind;
use sssfit::material::Material;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;

fn scene(toml: &str) -> Scene {
    Scene::from_toml(toml).unwrap()
}

/// The renderer's image of `scene` at `sigma` with standard errors, as an observation.
fn observed(scene: &Scene, sigma: [f64; 2], spp: u64, seed: u64) -> ExrImage {
    let m = Material::new(sigma[0], sigma[1], scene.g, scene.eta).unwrap();
    let out = Renderer::new(scene, &m)
        .unwrap()
        .render(
            &RenderSettings {
                spp,
                batches: 16,
                seed,
                ..RenderSettings::default()
            },
            true,
        )
        .unwrap();
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    ExrImage::grey(
        scene.camera.width,
        scene.camera.height,
        f(&out.radiance.values),
        Some(f(&out.stderr)),
    )
}

fn options(spp: u64, seed: u64) -> FitOptions {
    FitOptions {
        path: PathFitOptions {
            spp,
            seed,
            ..PathFitOptions::default()
        },
        ..FitOptions::default()
    }
}

/// `(estimate - truth) / stderr` of both coefficients, and the relative errors.
fn errors(c: &sssfit::fit::ChannelFit, truth: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    (
        [
            (c.sigma_a - truth[0]) / c.stderr_sigma_a,
            (c.sigma_s - truth[1]) / c.stderr_sigma_s,
        ],
        [c.sigma_a / truth[0] - 1.0, c.sigma_s / truth[1] - 1.0],
    )
}

const SMALL: &str = "[sphere]\nradius = 3.0\n[camera]\nwidth = 24\nheight = 24\nextent = 6.6\n";

#[test]
fn a_path_fit_recovers_the_material_of_a_render_and_its_errors_are_honest() {
    let s = scene(SMALL);
    let truth = [0.02, 0.8];
    let obs = Observation::from_exr(&observed(&s, truth, 2048, 1), "render", &s, false).unwrap();
    // Fits with independent records: their spread is the model's share of the standard error.
    let mut estimates = Vec::new();
    for seed in 0..4 {
        let (report, _) = fit(&s, ModelKind::Path, &obs, &options(256, 100 + seed)).unwrap();
        let c = &report.channels[0];
        let p = c.path.as_ref().unwrap();
        let (z, rel) = errors(c, truth);
        println!(
            "seed {seed}: ({:.5}, {:.5}) z {z:.2?} rel {rel:.4?}, model se {:.2e} {:.2e}, obs se {:.2e} {:.2e}, records {:?}, {}",
            c.sigma_a,
            c.sigma_s,
            p.model_stderr[0],
            p.model_stderr[1],
            p.observation_stderr[0],
            p.observation_stderr[1],
            p.records,
            c.termination
        );
        assert!(c.converged, "{c:?}");
        assert!(z[0].abs() < 3.0 && z[1].abs() < 3.0, "seed {seed}: {z:?}");
        // 576 pixels and 256 samples: a standard error of about 5% in sigma_a, 1% in sigma_s.
        assert!(
            rel[0].abs() < 0.15 && rel[1].abs() < 0.05,
            "seed {seed}: {rel:?}"
        );
        assert_eq!(p.start_from, "directional-dipole fit");
        assert!(p.relative_ess >= sssfit::fit::SETTLED_ESS);
        estimates.push(([c.sigma_a, c.sigma_s], p.model_stderr));
    }
    // The spread of the four estimates (which share the observation) against the model's reported
    // share: a ratio of standard deviations from 4 values lies in [0.3, 2] with probability > 0.99.
    for i in 0..2 {
        let mean = estimates.iter().map(|e| e.0[i]).sum::<f64>() / 4.0;
        let spread = (estimates
            .iter()
            .map(|e| (e.0[i] - mean).powi(2))
            .sum::<f64>()
            / 3.0)
            .sqrt();
        let reported = (estimates.iter().map(|e| e.1[i].powi(2)).sum::<f64>() / 4.0).sqrt();
        println!("coefficient {i}: spread {spread:.3e}, reported model se {reported:.3e}");
        assert!(
            (0.3..2.0).contains(&(spread / reported)),
            "coefficient {i}: spread {spread:.3e} vs model se {reported:.3e}"
        );
    }
}

#[test]
fn a_constant_environment_at_eta_1_33_is_fitted_from_the_initial_guess() {
    let s = scene(
        "[sphere]\nradius = 3.0\n[light]\nkind = \"constant\"\nradiance = 1.0\n[camera]\nwidth = 16\nheight = 16\nextent = 6.6\n",
    );
    let truth = [0.03, 0.6];
    let obs = Observation::from_exr(&observed(&s, truth, 2048, 3), "render", &s, false).unwrap();
    let (report, _) = fit(&s, ModelKind::Path, &obs, &options(256, 7)).unwrap();
    let c = &report.channels[0];
    let (z, rel) = errors(c, truth);
    println!(
        "constant: ({}, {}) z {z:?} rel {rel:?}, {}",
        c.sigma_a, c.sigma_s, c.termination
    );
    assert!(c.converged);
    assert_eq!(c.path.as_ref().unwrap().start_from, "initial guess");
    assert!(z[0].abs() < 3.0 && z[1].abs() < 3.0, "{z:?}");
}

#[test]
fn rgb_channels_are_fitted_one_by_one() {
    let s = scene(
        "[sphere]\nradius = 2.0\n[camera]\nwidth = 12\nheight = 12\nextent = 4.4\n[material]\neta = 1.0\n",
    );
    let truths = [[0.05, 1.0], [0.1, 1.5], [0.03, 0.6]];
    let grey: Vec<ExrImage> = truths.iter().map(|&t| observed(&s, t, 1024, 9)).collect();
    let channel = |k: usize| grey[k].channels[0].1.clone();
    let stderr = grey[0]
        .channel(sssfit::image::channel::STDERR)
        .unwrap()
        .to_vec();
    let rgb = ExrImage {
        width: 12,
        height: 12,
        channels: vec![
            ("R".into(), channel(0)),
            ("G".into(), channel(1)),
            ("B".into(), channel(2)),
            ("stderr".into(), stderr),
        ],
        attributes: Vec::new(),
    };
    let obs = Observation::from_exr(&rgb, "rgb", &s, false).unwrap();
    // Unweighted: the one stderr channel belongs to R only.
    let o = FitOptions {
        weighted: false,
        ..options(256, 5)
    };
    let (report, _) = fit(&s, ModelKind::Path, &obs, &o).unwrap();
    assert_eq!(report.channels.len(), 3);
    for (c, truth) in report.channels.iter().zip(truths) {
        let (z, rel) = errors(c, truth);
        println!(
            "{}: ({}, {}) z {z:?} rel {rel:?}",
            c.name, c.sigma_a, c.sigma_s
        );
        assert!(c.converged, "{c:?}");
        assert!(z[0].abs() < 4.0 && z[1].abs() < 4.0, "{}: {z:?}", c.name);
    }
}

#[test]
fn bad_settings_are_clear_errors() {
    let s = scene(SMALL);
    let obs =
        Observation::from_exr(&observed(&s, [0.02, 0.8], 64, 1), "render", &s, false).unwrap();
    // A record that does not fit in memory.
    let tiny = FitOptions {
        path: PathFitOptions {
            spp: 64,
            max_bytes: 10_000,
            start: PathStart::Init,
            ..PathFitOptions::default()
        },
        ..FitOptions::default()
    };
    match fit(&s, ModelKind::Path, &obs, &tiny) {
        Err(FitError::Path(m)) => assert!(m.to_string().contains("above the limit"), "{m}"),
        other => panic!("expected a memory error, got {other:?}"),
    }
    // eta < 1.
    let below = scene(
        "[sphere]\nradius = 3.0\n[camera]\nwidth = 24\nheight = 24\nextent = 6.6\n[material]\neta = 0.9\n",
    );
    let obs_below =
        Observation::from_exr(&observed(&s, [0.02, 0.8], 16, 1), "render", &below, false).unwrap();
    match fit(&below, ModelKind::Path, &obs_below, &options(64, 1)) {
        Err(FitError::Path(m)) => assert!(m.to_string().contains("eta"), "{m}"),
        other => panic!("expected an eta error, got {other:?}"),
    }
    // Samples that are not a multiple of the batches.
    let odd = options(100, 1);
    assert!(matches!(
        fit(&s, ModelKind::Path, &obs, &odd),
        Err(FitError::Setting(_))
    ));
}

#[test]
fn a_joint_path_fit_of_two_spheres_recovers_the_material_of_their_renders() {
    // Two spheres of 2 and 12 mm rendered at the truth, fitted together with one record per image.
    let truth = [0.02, 0.8];
    let spheres = [
        "[sphere]\nradius = 2.0\n[camera]\nwidth = 16\nheight = 16\nextent = 4.4\n",
        "[sphere]\nradius = 12.0\n[camera]\nwidth = 16\nheight = 16\nextent = 26.4\n",
    ];
    let observations: Vec<JointObservation> = spheres
        .iter()
        .enumerate()
        .map(|(k, toml)| {
            let s = scene(toml);
            let exr = observed(&s, truth, 1024, 10 + k as u64);
            JointObservation {
                name: format!("sphere {k}"),
                observation: Observation::from_exr(&exr, "render", &s, false).unwrap(),
                scene: s,
                exposure: None,
            }
        })
        .collect();
    let fitted = fit_path(&observations, &options(256, 3)).unwrap();
    let (report, problems) = (&fitted.report, &fitted.problems);
    let c = &report.channels[0];
    let p = c.path.as_ref().unwrap();
    let (z, rel) = errors(c, truth);
    println!(
        "joint: ({:.5}, {:.5}) z {z:.2?} rel {rel:.4?}, records {:?}, {}, {:.1} s",
        c.sigma_a, c.sigma_s, p.records, c.termination, c.wall_seconds
    );
    assert!(c.converged, "{c:?}");
    assert_eq!(report.integrator, "path");
    assert_eq!(*p.records.last().unwrap(), 256);
    assert_eq!(problems[0].members().len(), 2);
    assert_eq!(c.observations.len(), 2);
    for (k, zk) in z.iter().enumerate() {
        assert!(zk.abs() < 4.0, "coefficient {k}: z = {zk}, {c:?}");
    }
    // The joint standard errors are smaller than either image's alone.
    for o in &observations {
        let (single, _) = fit(&o.scene, ModelKind::Path, &o.observation, &options(256, 3)).unwrap();
        let s = &single.channels[0];
        println!(
            "{}: ({:.5} +- {:.1e}, {:.5} +- {:.1e})",
            o.name, s.sigma_a, s.stderr_sigma_a, s.sigma_s, s.stderr_sigma_s
        );
        assert!(c.stderr_sigma_a < s.stderr_sigma_a && c.stderr_sigma_s < s.stderr_sigma_s);
    }
}

#[test]
fn a_snapshot_cut_by_its_cap_says_so_and_the_share_stays_above_the_target() {
    let s = scene(SMALL);
    let truth = [0.02, 0.8];
    let mut exr = observed(&s, truth, 256, 1);
    // The observation claims standard errors 100 times smaller than its render's: the model's
    // share can only reach the target with 10^4 times the observation's samples, far past the cap.
    for (name, values) in &mut exr.channels {
        if name == "stderr" {
            values.iter_mut().for_each(|v| *v /= 100.0);
        }
    }
    let obs = Observation::from_exr(&exr, "render", &s, false).unwrap();
    let (report, _) = fit(&s, ModelKind::Path, &obs, &options(32, 3)).unwrap();
    let p = report.channels[0].path.as_ref().unwrap();
    println!("{p:?}");
    assert_eq!(p.snapshots.first(), Some(&(64 * 32)), "{p:?}");
    let note = p.snapshot_note.as_deref().unwrap_or_default();
    assert!(
        note.contains("64 times") && note.contains("stays above"),
        "{note}"
    );
    assert!(
        p.variance_share.iter().any(|&v| v > p.model_noise_share),
        "{:?}",
        p.variance_share
    );
}

/// The path model on a mesh scene (an icosphere of 3 subdivisions, index-matched): the fit of a
/// render of ours recovers the material within its standard errors, alone and jointly with a sphere.
/// The directional dipole does not apply to a mesh, so the fit starts from the initial guess.
#[test]
fn a_path_fit_of_a_mesh_recovers_the_material_alone_and_jointly_with_a_sphere() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ico.obj");
    sssfit::mesh::Mesh::icosphere(2.0, 3)
        .unwrap()
        .write_obj(&path)
        .unwrap();
    let truth = [0.02, 0.8];
    let tomls = [
        format!(
            "[mesh]\npath = {:?}\n[camera]\nwidth = 16\nheight = 16\nextent = 4.4\n[material]\neta = 1.0\n",
            path.display().to_string()
        ),
        "[sphere]\nradius = 5.0\n[camera]\nwidth = 16\nheight = 16\nextent = 11.0\n[material]\neta = 1.0\n".to_string(),
    ];
    let observations: Vec<JointObservation> = tomls
        .iter()
        .enumerate()
        .map(|(k, toml)| {
            let s = scene(toml);
            let exr = observed(&s, truth, 1024, 30 + k as u64);
            JointObservation {
                name: format!("body {k}"),
                observation: Observation::from_exr(&exr, "render", &s, false).unwrap(),
                scene: s,
                exposure: None,
            }
        })
        .collect();
    let mesh = &observations[0];
    let (single, _) = fit(
        &mesh.scene,
        ModelKind::Path,
        &mesh.observation,
        &options(256, 5),
    )
    .unwrap();
    let fitted = fit_path(&observations, &options(256, 6)).unwrap();
    for (what, c) in [
        ("mesh", &single.channels[0]),
        ("mesh + sphere", &fitted.report.channels[0]),
    ] {
        let p = c.path.as_ref().unwrap();
        let (z, rel) = errors(c, truth);
        println!(
            "{what}: ({:.5} +- {:.1e}, {:.5} +- {:.1e}) z {z:.2?} rel {rel:.4?}, records {:?}, start {}, {}",
            c.sigma_a,
            c.stderr_sigma_a,
            c.sigma_s,
            c.stderr_sigma_s,
            p.records,
            p.start_from,
            c.termination
        );
        assert!(c.converged, "{what}: {c:?}");
        assert!(
            p.start_from.starts_with("initial guess"),
            "{}",
            p.start_from
        );
        for (k, zk) in z.iter().enumerate() {
            assert!(zk.abs() < 4.0, "{what}, coefficient {k}: z = {zk}");
        }
    }
}
