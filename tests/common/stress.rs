//! The stress grid of the models and the forward model over the whole parameter space, shared by
//! `tests/stress.rs` (a bounded grid) and `examples/stress.rs` (the full grid and its table).

use glam::DVec3;
use sssfit::derivatives::wrt_log_sigma;
use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::material::Material;
use sssfit::models::bssrdf_wrt_sigma;
use sssfit::models::{BssrdfKind, ClassicDipole, DirectionalDipole, Query};
use sssfit::scene::Scene;

/// The axes of the grid.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Absorption coefficients (mm^-1).
    pub sigma_a: Vec<f64>,
    /// Scattering coefficients (mm^-1).
    pub sigma_s: Vec<f64>,
    /// Sphere radii (mm).
    pub radii: Vec<f64>,
    /// Relative indices of refraction.
    pub eta: Vec<f64>,
    /// Incidence angles (degrees from the normal).
    pub incidence: Vec<f64>,
    /// Polar angles of the point of emergence from the point of incidence (radians), 0 = coincident,
    /// pi = antipodal.
    pub separation: Vec<f64>,
}

impl Grid {
    /// The full grid of the stress example.
    pub fn full() -> Self {
        Self {
            sigma_a: vec![0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0],
            sigma_s: vec![1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0],
            radii: vec![0.01, 0.1, 1.0, 10.0, 100.0, 1e3, 1e4],
            eta: vec![1.0, 1.2, 1.33, 1.5, 2.0],
            incidence: vec![0.0, 30.0, 60.0, 80.0, 89.0, 89.99],
            separation: vec![
                0.0,
                1e-12,
                1e-9,
                1e-6,
                1e-3,
                0.05,
                0.3,
                1.0,
                2.0,
                3.0,
                std::f64::consts::PI - 1e-9,
                std::f64::consts::PI,
            ],
        }
    }

    /// A bounded grid with the same extremes, for `cargo test`.
    pub fn bounded() -> Self {
        Self {
            sigma_a: vec![0.0, 1e-6, 1e-2, 10.0],
            sigma_s: vec![1e-3, 1.0, 100.0],
            radii: vec![0.01, 1.0, 1e4],
            eta: vec![1.0, 1.33, 2.0],
            incidence: vec![0.0, 60.0, 89.99],
            separation: vec![
                0.0,
                1e-9,
                1e-3,
                0.3,
                2.0,
                std::f64::consts::PI - 1e-9,
                std::f64::consts::PI,
            ],
        }
    }
}

/// What the grid found, per model.
#[derive(Debug, Clone, Default)]
pub struct Findings {
    /// Queries evaluated.
    pub evaluated: usize,
    /// Values or derivatives that were NaN, infinite or negative (must be 0).
    pub bad: usize,
    /// The first bad query, described.
    pub first_bad: Option<String>,
    /// Derivatives compared with finite differences (where smooth).
    pub fd_checked: usize,
    /// The worst relative disagreement with finite differences.
    pub fd_worst: f64,
    /// Where it happened.
    pub fd_worst_at: String,
    /// Queries skipped for the comparison: the clamp active or nearly so (within a relative change of
    /// 1e-4 of the coefficients), or the sources cancelling to 1e-3.
    pub fd_skipped_clamp: usize,
}

/// The queries of a sphere of radius `r`: `x_i` at the pole with the light at `incidence` degrees
/// toward +x, `x_o` at polar angle `separation` from the pole at three azimuths (toward the light,
/// across, away), the camera along `n_o` tilted by 30 degrees.
pub fn queries(grid: &Grid, radius: f64) -> Vec<(String, Query)> {
    let mut out = Vec::new();
    for &inc in &grid.incidence {
        let t = inc.to_radians();
        let wi = DVec3::new(t.sin(), 0.0, t.cos());
        for &sep in &grid.separation {
            for az in [0.0f64, 90.0, 180.0] {
                let a = az.to_radians();
                let no = DVec3::new(sep.sin() * a.cos(), sep.sin() * a.sin(), sep.cos());
                let tilt =
                    (no.cross(DVec3::Y).try_normalize().unwrap_or(DVec3::X) * 0.5 + no).normalize();
                out.push((
                    format!("R {radius} inc {inc} sep {sep:e} az {az}"),
                    Query {
                        xi: DVec3::Z * radius,
                        ni: DVec3::Z,
                        wi,
                        xo: radius * no,
                        no,
                        wo: tilt,
                    },
                ));
            }
        }
    }
    out
}

/// Ridders' extrapolation of central differences (Numerical Recipes' `dfridr`): a tableau of
/// Richardson extrapolations over steps shrinking by 1.4 from `h0`, returning the entry with the smallest
/// error estimate. Robust where a single step is not (strong cancellation, steep exponentials).
fn ridders(f: impl Fn(f64) -> f64, x: f64, h0: f64) -> f64 {
    const SHRINK: f64 = 1.4;
    const N: usize = 10;
    let mut a = [[0.0f64; N]; N];
    let mut h = h0;
    a[0][0] = (f(x + h) - f(x - h)) / (2.0 * h);
    let (mut best, mut err) = (a[0][0], f64::INFINITY);
    for i in 1..N {
        h /= SHRINK;
        a[0][i] = (f(x + h) - f(x - h)) / (2.0 * h);
        let mut fac = SHRINK * SHRINK;
        for j in 1..=i {
            a[j][i] = (a[j - 1][i] * fac - a[j - 1][i - 1]) / (fac - 1.0);
            fac *= SHRINK * SHRINK;
            let e = (a[j][i] - a[j - 1][i])
                .abs()
                .max((a[j][i] - a[j - 1][i - 1]).abs());
            if e <= err {
                err = e;
                best = a[j][i];
            }
        }
        if (a[i][i] - a[i - 1][i - 1]).abs() >= 2.0 * err {
            break;
        }
    }
    best
}

/// The finite-difference derivative of `f` at `x`: Ridders from a relative step that shrinks with the
/// optical distance `tau` and with `ratio = S / sum_i |sigma_i dS/dsigma_i|` (at most 1), the relative
/// change of the coefficients that changes `S` by its own size: near a zero of `S` (the clamp) or where
/// the two sources nearly cancel it is small, and a larger step would cross the zero.
fn finite_difference(f: impl Fn(f64) -> f64, x: f64, tau: f64, ratio: f64) -> f64 {
    ridders(f, x, (0.05 * ratio).min(0.05) * x / (1.0 + tau))
}

/// Evaluate one model over the grid.
pub fn bssrdf_findings(grid: &Grid, model: BssrdfKind) -> Findings {
    let mut f = Findings::default();
    for &radius in &grid.radii {
        let qs = queries(grid, radius);
        for &sa in &grid.sigma_a {
            for &ss in &grid.sigma_s {
                for &eta in &grid.eta {
                    let Ok(m) = Material::new(sa, ss, 0.0, eta) else {
                        continue;
                    };
                    for (what, q) in &qs {
                        f.evaluated += 1;
                        let (sd, s) = match model {
                            BssrdfKind::Directional => bssrdf_wrt_sigma(&DirectionalDipole, &m, q),
                            BssrdfKind::Dipole => bssrdf_wrt_sigma(&ClassicDipole, &m, q),
                        };
                        let log = wrt_log_sigma(&m, |c| model.s(c, q));
                        let all = [
                            sd.value,
                            s.value,
                            sd.gradient[0],
                            sd.gradient[1],
                            s.gradient[0],
                            s.gradient[1],
                            log.gradient[0],
                            log.gradient[1],
                        ];
                        if all.iter().any(|x| !x.is_finite()) || sd.value < 0.0 || s.value < 0.0 {
                            f.bad += 1;
                            f.first_bad.get_or_insert_with(|| {
                                format!("{model} ({sa}, {ss}, eta {eta}) {what}: {all:?}")
                            });
                            continue;
                        }
                        // Finite differences where the function is smooth in the coefficients: away from
                        // the clamp (the difference of the sources must not nearly vanish), with sigma_a > 0
                        // (sqrt(sigma_a) has an infinite derivative at 0), and away from underflow.
                        if sa == 0.0 || s.value < 1e-250 {
                            continue;
                        }
                        let ratio = (s.value
                            / (sa * s.gradient[0].abs() + ss * s.gradient[1].abs()))
                        .min(1.0);
                        if model == BssrdfKind::Directional {
                            let c = m.coefficients();
                            match DirectionalDipole::terms(&c, q) {
                                Some(t) if sd.value >= 1e-3 * t.real.abs() && ratio >= 1e-4 => {}
                                _ => {
                                    f.fd_skipped_clamp += 1;
                                    continue;
                                }
                            }
                        }
                        let tau = m.coefficients().sigma_tr * (q.xo - q.xi).length()
                            + m.coefficients().sigma_t * (q.xo - q.xi).length().min(1.0);
                        let value = |a: f64, b: f64| {
                            model.s(
                                &Material {
                                    sigma_a: a,
                                    sigma_s: b,
                                    ..m
                                }
                                .coefficients(),
                                q,
                            )
                        };
                        let fd =
                            |g: &dyn Fn(f64) -> f64, x: f64| [finite_difference(g, x, tau, ratio)];
                        let fa = fd(&|x| value(x, ss), sa);
                        let fs = fd(&|x| value(sa, x), ss);
                        // Relative to the scale sigma dS/dsigma ~ S.
                        for (exact, fds, x) in [(s.gradient[0], fa, sa), (s.gradient[1], fs, ss)] {
                            let err = fds
                                .iter()
                                .map(|fd| (x * (exact - fd)).abs() / (s.value + (x * fd).abs()))
                                .fold(f64::INFINITY, f64::min);
                            f.fd_checked += 1;
                            if err > f.fd_worst {
                                f.fd_worst = err;
                                f.fd_worst_at = format!("({sa}, {ss}, eta {eta}) {what}");
                            }
                        }
                    }
                }
            }
        }
    }
    f
}

/// The forward model's image and Jacobian on a small image for every radius and material of the
/// grid: the number of (material, radius) cases and of bad pixels (non-finite or negative).
pub fn forward_findings(grid: &Grid, size: usize) -> (usize, usize, Option<String>) {
    let (mut cases, mut bad, mut first) = (0, 0, None);
    for &radius in &grid.radii {
        let mut scene = Scene::paper_default(radius).unwrap();
        scene.camera.width = size;
        scene.camera.height = size;
        for &sa in &grid.sigma_a {
            for &ss in &grid.sigma_s {
                let Ok(m) = Material::new(sa, ss, 0.0, scene.eta) else {
                    continue;
                };
                let fm = ImageIntegral::new(
                    &scene,
                    IntegratorConfig::of(IntegratorKind::Quadrature, 64),
                    &m,
                )
                .unwrap();
                for model in BssrdfKind::ALL {
                    cases += 1;
                    let (image, [da, ds]) = match model {
                        BssrdfKind::Directional => fm.image_and_jacobian(&DirectionalDipole, &m),
                        BssrdfKind::Dipole => fm.image_and_jacobian(&ClassicDipole, &m),
                    };
                    for k in 0..image.values.len() {
                        let v = [image.values[k], da.values[k], ds.values[k]];
                        if v.iter().any(|x| !x.is_finite()) || v[0] < 0.0 {
                            bad += 1;
                            first.get_or_insert_with(|| {
                                format!("{model} ({sa}, {ss}) R {radius} pixel {k}: {v:?}")
                            });
                        }
                    }
                }
            }
        }
    }
    (cases, bad, first)
}

/// The outcome of fits from random starts.
#[derive(Debug, Clone, Copy, Default)]
pub struct Robustness {
    /// Fits that reached the optimum (relative error below 1e-4).
    pub success: usize,
    /// Fits that reported a failure (an error, or not converged).
    pub reported_failure: usize,
    /// Fits that claimed convergence elsewhere (a wrong answer given as right).
    pub silent_failure: usize,
}

/// Fit the forward model's own prediction at `truth` from `starts` seeded random starting points,
/// log-uniform over three decades of each coefficient around the truth.
pub fn robustness(
    radius: f64,
    size: usize,
    method: sssfit::fit::Method,
    truth: [f64; 2],
    starts: usize,
    seed: u64,
) -> Robustness {
    use rand::RngExt;
    use sssfit::fit::{FitOptions, Observation, fit};
    let mut scene = Scene::paper_default(radius).unwrap();
    scene.camera.width = size;
    scene.camera.height = size;
    let integrator = IntegratorConfig::of(IntegratorKind::Quadrature, 128);
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let image = ImageIntegral::new(&scene, integrator, &m)
        .unwrap()
        .image(&DirectionalDipole, &m);
    let v: Vec<f32> = image.values.iter().map(|&x| x as f32).collect();
    let exr = sssfit::image::ExrImage {
        width: size,
        height: size,
        channels: vec![
            ("R".into(), v.clone()),
            ("G".into(), v.clone()),
            ("B".into(), v),
        ],
        attributes: Vec::new(),
    };
    let obs = Observation::from_exr(&exr, "prediction", &scene, false).unwrap();
    let mut rng = sssfit::rng::stream(seed, radius.to_bits());
    let mut out = Robustness::default();
    for _ in 0..starts {
        // Three decades of each coefficient, centred (in log space) on the truth.
        let init = [
            truth[0] * 10f64.powf(rng.random_range(-1.5..1.5)),
            truth[1] * 10f64.powf(rng.random_range(-1.5..1.5)),
        ];
        let options = FitOptions {
            method,
            init,
            integrator,
            ..FitOptions::default()
        };
        match fit(&scene, BssrdfKind::Directional, &obs, &options) {
            Err(_) => out.reported_failure += 1,
            Ok((report, _)) => {
                let c = &report.channels[0];
                let err = ((c.sigma_a - truth[0]) / truth[0])
                    .abs()
                    .max(((c.sigma_s - truth[1]) / truth[1]).abs());
                match (c.converged, err < 1e-4) {
                    (_, true) => out.success += 1,
                    (false, false) => out.reported_failure += 1,
                    (true, false) => out.silent_failure += 1,
                }
            }
        }
    }
    out
}
