//! The grid of the error-control checks, shared by `tests/error_control.rs` (a sparse subset) and
//! `examples/error_control.rs` (the full grid and its table).

use glam::DVec3;
use sssfit::forward::{ImageIntegral, IntegratorConfig, relative_errors};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole};
use sssfit::progress::Progress;
use sssfit::scene::{Light, Scene};

/// One case: a material, a radius, a view (light direction) and a model.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    /// `(sigma_a, sigma_s)` (mm^-1).
    pub sigma: [f64; 2],
    /// The sphere's radius (mm).
    pub radius: f64,
    /// The view: 0 the paper's (light 45 degrees from the camera), 1 front-lit (light along the camera),
    /// 2 back-lit (light 135 degrees from the camera).
    pub view: usize,
    /// The model.
    pub model: BssrdfKind,
}

/// The paper's scene at `size` x `size` with the light of `view`.
pub fn scene(radius: f64, view: usize, size: usize) -> Scene {
    let mut scene = Scene::paper_default(radius).unwrap();
    scene.camera.width = size;
    scene.camera.height = size;
    let direction = match view {
        0 => DVec3::Z,
        // The camera looks from 45 degrees in the x-z plane.
        1 => DVec3::new(1.0, 0.0, 1.0).normalize(),
        _ => DVec3::new(-1.0, 0.2, 0.0).normalize(),
    };
    if let Light::Directional { irradiance, .. } = scene.light {
        scene.light = Light::Directional {
            direction,
            irradiance,
        };
    }
    scene
}

/// The full grid: sigma_a 1e-3 to 1, sigma_s 0.01 to 10, radii 0.1 to 1000 mm, three views, both models.
pub fn full_cases() -> Vec<Case> {
    let mut cases = Vec::new();
    for &radius in &[0.1, 1.0, 10.0, 100.0, 1000.0] {
        for &sa in &[1e-3, 1e-2, 0.1, 1.0] {
            for &ss in &[0.01, 0.1, 1.0, 10.0] {
                for view in 0..3 {
                    for model in BssrdfKind::ALL {
                        cases.push(Case {
                            sigma: [sa, ss],
                            radius,
                            view,
                            model,
                        });
                    }
                }
            }
        }
    }
    cases
}

/// The cases of [`sparse_cases`] of ordinary optical radius (`sigma_t' R` in 0.01 to 1000): those the
/// test's bar holds for (the extreme spheres reach the largest rule in part of their pixels).
pub fn ordinary_sparse_cases() -> Vec<Case> {
    sparse_cases()
        .into_iter()
        .filter(|c| (0.01..=1e3).contains(&((c.sigma[0] + c.sigma[1]) * c.radius)))
        .collect()
}

/// The sparse subset of `cargo test`: the corners and the cases of issue 15, in every view, the models
/// alternating.
pub fn sparse_cases() -> Vec<Case> {
    let materials: [([f64; 2], f64); 7] = [
        ([1e-3, 0.01], 0.1),
        ([1.0, 10.0], 1000.0),
        ([0.3, 2.5], 40.0),
        ([0.3, 2.5], 0.7),
        ([1e-3, 0.3], 40.0),
        ([0.5, 0.02], 1.0),
        ([0.01, 0.3], 10.0),
    ];
    let mut cases = Vec::new();
    for (i, (sigma, radius)) in materials.into_iter().enumerate() {
        for view in 0..3 {
            cases.push(Case {
                sigma,
                radius,
                view,
                model: BssrdfKind::ALL[(i + view) % 2],
            });
        }
    }
    cases
}

/// What one case found.
#[derive(Debug, Clone, Copy, Default)]
pub struct CaseResult {
    /// The worst achieved relative error of the value over the sphere pixels.
    pub worst_value: f64,
    /// The worst achieved relative error of a gradient.
    pub worst_gradient: f64,
    /// The worst estimated error (value or gradient).
    pub worst_estimate: f64,
    /// Pixel quantities checked (3 per sphere pixel).
    pub checked: usize,
    /// Those whose estimate is at least the achieved error.
    pub bounded: usize,
    /// Pixels whose estimate is within the tolerance (value; gradients within `gradient_factor` times
    /// it) but whose achieved error is not: a false claim.
    pub false_claims: usize,
    /// Pixels whose estimate exceeds the tolerance (they reached the largest rule): a stated miss.
    pub stated_misses: usize,
    /// The worst achieved error (value; gradients divided by `gradient_factor`) of the pixels whose
    /// estimate is within the tolerance.
    pub worst_claimed: f64,
    /// That pixel's achieved errors and estimates, `(L, dL/dsigma_a, dL/dsigma_s)` each.
    pub worst_claimed_pixel: ([f64; 3], [f64; 3]),
    /// The rules' points per pixel: smallest, mean, largest.
    pub rule_points: (usize, f64, usize),
}

/// `(L, dL/dsigma_a, dL/dsigma_s)` of every pixel.
fn triples(fm: &ImageIntegral, model: BssrdfKind, m: &Material) -> Vec<[f64; 3]> {
    let (i, [a, s]) = match model {
        BssrdfKind::Directional => fm.image_and_jacobian(&DirectionalDipole, m),
        BssrdfKind::Dipole => fm.image_and_jacobian(&ClassicDipole, m),
    };
    (0..i.values.len())
        .map(|k| [i.values[k], a.values[k], s.values[k]])
        .collect()
}

/// A case at `size` x `size`: the forward model of `config` built for the case's model at its material,
/// against the same model with 4 times every pixel's points.
pub fn check_case(case: &Case, config: IntegratorConfig, size: usize) -> CaseResult {
    let scene = scene(case.radius, case.view, size);
    let m = Material::new(case.sigma[0], case.sigma[1], scene.g, scene.eta).unwrap();
    let fm =
        ImageIntegral::build_for(&scene, config, &m, Progress::hidden(), &[case.model]).unwrap();
    let reference = fm.refined(4).unwrap();
    let (got, want) = (
        triples(&fm, case.model, &m),
        triples(&reference, case.model, &m),
    );
    let estimate = match case.model {
        BssrdfKind::Directional => fm.error_estimate(&DirectionalDipole, &m),
        BssrdfKind::Dipole => fm.error_estimate(&ClassicDipole, &m),
    }
    .unwrap();
    let mut r = CaseResult {
        rule_points: fm.rule_points_summary(),
        ..CaseResult::default()
    };
    for (k, inside) in fm.mask().iter().enumerate() {
        if !inside {
            continue;
        }
        let achieved = relative_errors(got[k], want[k], case.sigma);
        let est = [
            estimate.value.values[k],
            estimate.d_sigma_a.values[k],
            estimate.d_sigma_s.values[k],
        ];
        let scaled = |e: [f64; 3]| {
            let f = config.gradient_factor;
            e[0].max(e[1] / f).max(e[2] / f)
        };
        let tolerance = config.tolerance.unwrap_or(f64::INFINITY);
        if scaled(est) <= tolerance {
            if scaled(achieved) > r.worst_claimed {
                r.worst_claimed = scaled(achieved);
                r.worst_claimed_pixel = (achieved, est);
            }
            if scaled(achieved) > tolerance {
                r.false_claims += 1;
            }
        } else {
            r.stated_misses += 1;
        }
        r.worst_value = r.worst_value.max(achieved[0]);
        r.worst_gradient = r.worst_gradient.max(achieved[1]).max(achieved[2]);
        for j in 0..3 {
            r.worst_estimate = r.worst_estimate.max(est[j]);
            r.checked += 1;
            // A bound to rounding: both below 1e-12 relative count as bounded.
            if est[j] >= achieved[j] || achieved[j] <= 1e-12 {
                r.bounded += 1;
            }
        }
    }
    r
}
