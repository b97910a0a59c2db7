//! The Cramer-Rao bounds of `sssfit sensitivity` against the spread of seeded noisy fits.

use crate::common;

use common::cli::{assert_success, sssfit};
use common::{integrator, noisy, predicted, small_scene};
use sssfit::fit::{FitOptions, FitProblem, JointProblem, Observation, fit};
use sssfit::forward::BssrdfImage;
use sssfit::image::channel;
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::models::BssrdfKind;
use sssfit::scene::Scene;
use sssfit::sensitivity::{
    Candidate, DesignSearch, Sensitivity, analyse, combine, design_search, subsets,
};

#[test]
fn the_cramer_rao_bound_matches_the_spread_of_noisy_fits() {
    let truth = [0.02, 0.5];
    let scene = small_scene(5.0, 24);
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let noise_fraction = 0.02;
    let bound = analyse(
        &scene,
        BssrdfKind::Directional,
        &m,
        noise_fraction,
        integrator(),
        false,
    )
    .unwrap();
    let clean = predicted(&scene, BssrdfKind::Directional, truth, None);
    let max = clean
        .channel(channel::R)
        .unwrap()
        .iter()
        .fold(0.0f32, |a, &b| a.max(b)) as f64;
    assert!((bound.noise - noise_fraction * max).abs() < 1e-6 * bound.noise);
    let n = 100;
    let mut estimates = Vec::new();
    for seed in 1000..1000 + n {
        let obs = Observation::from_exr(
            &noisy(&clean, &scene, bound.noise, seed),
            "noisy",
            &scene,
            false,
        )
        .unwrap();
        let options = FitOptions {
            integrator: integrator(),
            ..FitOptions::default()
        };
        let (report, _) = fit(&scene, BssrdfKind::Directional, &obs, &options).unwrap();
        estimates.push([report.channels[0].sigma_a, report.channels[0].sigma_s]);
    }
    // The sample standard deviation of the estimates has a relative sampling error of about
    // 1 / sqrt(2 (n - 1)) = 7%: it must agree with the bound within 3 of those.
    let tolerance = 3.0 / (2.0 * (n as f64 - 1.0)).sqrt();
    for (k, crb) in [bound.crb_sigma_a, bound.crb_sigma_s]
        .into_iter()
        .enumerate()
    {
        let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n as f64;
        let sd = (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0))
            .sqrt();
        assert!(
            (sd / crb - 1.0).abs() < tolerance,
            "parameter {k}: spread {sd:.3e} vs bound {crb:.3e}"
        );
        // And the estimator is unbiased within its standard error.
        assert!(
            (mean - truth[k]).abs() < 4.0 * sd / (n as f64).sqrt(),
            "parameter {k}: mean {mean} vs {}",
            truth[k]
        );
    }
    // The correlation of the estimates agrees with the bound's too (sampling error ~ (1 - rho^2)/sqrt(n)).
    let means: Vec<f64> = (0..2)
        .map(|k| estimates.iter().map(|e| e[k]).sum::<f64>() / n as f64)
        .collect();
    let cov: f64 = estimates
        .iter()
        .map(|e| (e[0] - means[0]) * (e[1] - means[1]))
        .sum::<f64>()
        / (n as f64 - 1.0);
    let sds: Vec<f64> = (0..2)
        .map(|k| {
            (estimates
                .iter()
                .map(|e| (e[k] - means[k]).powi(2))
                .sum::<f64>()
                / (n as f64 - 1.0))
                .sqrt()
        })
        .collect();
    let rho = cov / (sds[0] * sds[1]);
    let rho_se = (1.0 - bound.correlation.powi(2)) / (n as f64).sqrt();
    assert!(
        (rho - bound.correlation).abs() < 4.0 * rho_se + 0.02,
        "correlation {rho} vs {}",
        bound.correlation
    );
}

#[test]
fn bad_settings_are_refused() {
    let scene = small_scene(5.0, 8);
    let m = Material::new(0.02, 0.5, 0.0, 1.33).unwrap();
    for noise in [0.0, -1.0, f64::NAN] {
        assert!(analyse(&scene, BssrdfKind::Dipole, &m, noise, integrator(), false).is_err());
    }
}

/// The Fisher information for `(sigma_a, sigma_s)` of a set of images, computed independently of
/// `combine`: the stacked Jacobian of a joint problem whose residuals are weighted by `1 / sigma_n,i`
/// (each image's noise a fraction of its own maximum), `I = D^-1 (J^T J) D^-1` from log space.
fn joint_fisher(scenes: &[Scene], sigma: [f64; 2], noise_fraction: f64) -> nalgebra::Matrix2<f64> {
    let members: Vec<FitProblem<BssrdfImage>> = scenes
        .iter()
        .map(|scene| {
            let m = Material::new(sigma[0], sigma[1], scene.g, scene.eta).unwrap();
            let image = BssrdfImage::new(scene, BssrdfKind::Directional, integrator(), &m).unwrap();
            let values = image.evaluate(&m);
            let mask = scene.object_mask();
            let pixels: Vec<usize> = (0..values.len()).filter(|&k| mask[k]).collect();
            let max = pixels.iter().fold(0.0f64, |a, &k| a.max(values[k]));
            let w = vec![1.0 / (noise_fraction * max); pixels.len()];
            FitProblem::new(image, pixels, &values, w)
        })
        .collect();
    let names = (0..scenes.len()).map(|i| i.to_string()).collect();
    let joint = JointProblem::new(members, names).unwrap();
    let (_, j) = joint.residuals_and_jacobian([sigma[0].ln(), sigma[1].ln()]);
    let mut fisher = nalgebra::Matrix2::zeros();
    for row in &j {
        for a in 0..2 {
            for b in 0..2 {
                fisher[(a, b)] += row[a] * row[b] / (sigma[a] * sigma[b]);
            }
        }
    }
    fisher
}

fn side_lit(radius: f64, size: usize) -> Scene {
    let mut scene = small_scene(radius, size);
    scene.light = sssfit::scene::Light::Directional {
        direction: glam::DVec3::new(0.6, 0.0, 0.8),
        irradiance: 1.0,
    };
    scene
}

#[test]
fn the_information_of_a_set_is_the_sum_of_its_members_and_never_worse_than_the_best() {
    let scenes = [
        small_scene(2.0, 12),
        side_lit(10.0, 14),
        small_scene(60.0, 12),
    ];
    let labels: Vec<String> = ["2", "10 side", "60"].map(String::from).to_vec();
    let noise = 0.01;
    for sigma in [[0.001, 0.3], [0.01, 0.3]] {
        let members: Vec<Sensitivity> = scenes
            .iter()
            .map(|s| {
                let m = Material::new(sigma[0], sigma[1], s.g, s.eta).unwrap();
                analyse(s, BssrdfKind::Directional, &m, noise, integrator(), false).unwrap()
            })
            .collect();
        for k in 1..=3 {
            for subset in subsets(3, k) {
                let rows: Vec<Sensitivity> = subset.iter().map(|&i| members[i].clone()).collect();
                let names: Vec<String> = subset.iter().map(|&i| labels[i].clone()).collect();
                let set = combine(&rows, &names, noise).unwrap();
                // 1. The sum of the members' information, as the joint problem's Jacobian gives it.
                let chosen: Vec<Scene> = subset.iter().map(|&i| scenes[i].clone()).collect();
                let reference = joint_fisher(&chosen, sigma, noise);
                for (x, y) in set.fisher.iter().zip(reference.as_slice()) {
                    assert!(
                        (x - y).abs() <= 1e-9 * reference.abs().max(),
                        "{subset:?}: {x} vs {y}"
                    );
                }
                // 2. Each bound is at most the best member's.
                for c in 0..2 {
                    let best = rows
                        .iter()
                        .map(|r| r.relative_crb[c])
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        set.relative_crb[c] <= best * (1.0 + 1e-12),
                        "{subset:?} at {sigma:?}, coefficient {c}: {} > {best}",
                        set.relative_crb[c]
                    );
                }
            }
        }
    }
}

#[test]
fn the_design_search_reproduces_a_brute_force_evaluation() {
    let radii = [1.0, 5.0, 20.0, 100.0];
    let materials = [[0.001, 0.3], [0.01, 0.3]];
    let noise = 0.01;
    let search = DesignSearch {
        candidates: radii
            .iter()
            .map(|&r| Candidate {
                label: format!("R = {r} mm"),
                scene: small_scene(r, 12),
            })
            .collect(),
        sizes: vec![1, 2, 3],
        materials: materials.to_vec(),
        noise_fraction: noise,
        model: BssrdfKind::Directional,
        integrator: integrator(),
        exposure_free: false,
    };
    let designs = design_search(&search, || {}).unwrap();
    assert_eq!(designs.len(), 4 + 6 + 4);
    // Brute force: every set by nested loops, its information from the joint problem, inverted here.
    let mut brute: Vec<(Vec<usize>, f64)> = Vec::new();
    for a in 0..4 {
        brute.push((vec![a], 0.0));
        for b in a + 1..4 {
            brute.push((vec![a, b], 0.0));
            for c in b + 1..4 {
                brute.push((vec![a, b, c], 0.0));
            }
        }
    }
    for (set, worst) in brute.iter_mut() {
        let scenes: Vec<Scene> = set.iter().map(|&i| small_scene(radii[i], 12)).collect();
        for sigma in materials {
            let cov = joint_fisher(&scenes, sigma, noise).try_inverse().unwrap();
            for k in 0..2 {
                *worst = worst.max(cov[(k, k)].sqrt() / sigma[k]);
            }
        }
    }
    brute.sort_by(|x, y| x.1.total_cmp(&y.1));
    for (d, (set, worst)) in designs.iter().zip(&brute) {
        assert_eq!(&d.members, set, "{designs:#?}");
        assert!(
            (d.worst_relative_crb / worst - 1.0).abs() < 1e-9,
            "{d:?} vs {worst}"
        );
    }
    // Bad searches are refused.
    let empty = DesignSearch {
        sizes: vec![5],
        ..search.clone()
    };
    assert!(design_search(&empty, || {}).is_err());
}

#[test]
fn the_design_and_joint_sensitivity_commands_write_their_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("design");
    let o = sssfit(&[
        "-q",
        "design",
        "--radii",
        "1,20,100",
        "--size",
        "12",
        "--samples",
        "32",
        "--sizes",
        "1,2",
        "--sigma-a",
        "0.001,0.01",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&o);
    for f in ["design.md", "design.csv", "design.json", "design.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("design.json")).unwrap()).unwrap();
    let designs = json["designs"].as_array().unwrap();
    assert_eq!(designs.len(), 3 + 3);
    let worst: Vec<f64> = designs
        .iter()
        .map(|d| d["worst_relative_crb"].as_f64().unwrap())
        .collect();
    assert!(worst.windows(2).all(|w| w[0] <= w[1]), "{worst:?}");
    // The best pair beats the best single image (the information adds).
    let best = |k: usize| {
        designs
            .iter()
            .find(|d| d["members"].as_array().unwrap().len() == k)
            .unwrap()["worst_relative_crb"]
            .as_f64()
            .unwrap()
    };
    assert!(best(2) < best(1));
    // Bad input: exit code 2, nothing written.
    for (args, fragment) in [
        (
            vec!["--sizes", "4"],
            "a design of 4 images from 3 candidates",
        ),
        (vec!["--noise", "0"], "--noise"),
        (vec!["--sigma-a", "-1"], "sigma_a"),
        (vec!["--radii", "0"], "--radii"),
    ] {
        let bad = dir.path().join("bad");
        let mut all = vec!["design", "--radii", "1,20,100", "--size", "12", "--out"];
        let b = bad.to_str().unwrap().to_string();
        all.push(&b);
        all.extend(args.iter());
        let o = sssfit(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(fragment), "`{fragment}` not in {stderr}");
        assert!(!bad.join("design.json").exists());
    }
    // The joint sensitivity of two radii: never worse than the better radius.
    let sens = dir.path().join("sens");
    let o = sssfit(&[
        "-q",
        "sensitivity",
        "--radii",
        "1,100",
        "--joint",
        "--out",
        sens.to_str().unwrap(),
    ]);
    assert_success(&o);
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sens.join("sensitivity.json")).unwrap())
            .unwrap();
    let sets: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(sens.join("sensitivity_joint.json")).unwrap(),
    )
    .unwrap();
    for set in sets.as_array().unwrap() {
        for k in 0..2 {
            let joint = set["relative_crb"][k].as_f64().unwrap();
            let best = rows
                .as_array()
                .unwrap()
                .iter()
                .filter(|r| r["model"] == set["model"])
                .map(|r| r["relative_crb"][k].as_f64().unwrap())
                .fold(f64::INFINITY, f64::min);
            assert!(joint <= best, "{set}");
        }
    }
}
