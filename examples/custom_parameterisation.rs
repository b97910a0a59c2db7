//! Embedding sssfit in a pipeline of one's own: the coefficients come from an upstream
//! parameterisation (an albedo and a mean free path), the derivatives flow through it by the chain rule
//! of the dual numbers, and a loss of the caller's own (a robust Cauchy loss) is minimised by the
//! caller's own loop (iteratively reweighted Gauss-Newton).
//!
//! `cargo run --release --example custom_parameterisation`

use num_dual::{Derivative, DualNum, DualStruct};
use sssfit::fit::FitProblem;
use sssfit::forward::{BssrdfImage, ImageIntegral, IntegratorConfig};
use sssfit::material::Material;
use sssfit::models::{BssrdfKind, DirectionalDipole};
use sssfit::scalar::{Grad2, grad2_parts};
use sssfit::scene::Scene;

/// The caller's parameters `q = (logit albedo, ln mean free path)`, seeded as dual variables 0 and 1,
/// mapped to a material: `sigma_t = 1 / l`, `sigma_s = albedo sigma_t`, `sigma_a = (1 - albedo) sigma_t`.
fn material_of(q: [f64; 2], eta: f64) -> Material<Grad2> {
    let seed = |v: f64, i: usize| {
        let mut e = nalgebra::SVector::<f64, 2>::zeros();
        e[i] = 1.0;
        Grad2::new(v, Derivative::some(e))
    };
    let (logit, ln_l) = (seed(q[0], 0), seed(q[1], 1));
    let albedo = ((-logit).exp() + 1.0).recip();
    let sigma_t = (-ln_l).exp();
    Material {
        sigma_a: (-albedo + 1.0) * sigma_t,
        sigma_s: albedo * sigma_t,
        g: 0.0,
        eta,
    }
}

fn main() {
    // 1. A scene and an observation: the prediction at albedo 0.97, mean free path 2 mm, with a few
    //    outlier pixels that a least-squares fit would chase and the robust loss ignores.
    let mut scene = Scene::paper_default(5.0).expect("a valid scene");
    scene.camera.width = 48;
    scene.camera.height = 48;
    let truth = Material::new(0.03 / 2.0, 0.97 / 2.0, 0.0, scene.eta).expect("a valid material");
    let reference = Material::new(0.01, 0.5, 0.0, scene.eta).expect("a valid material");
    let forward = ImageIntegral::new(&scene, IntegratorConfig::default(), &truth)
        .expect("a directional light");
    let mut observed = forward.image(&DirectionalDipole, &truth).values;
    for k in (0..observed.len()).step_by(97) {
        observed[k] *= 3.0;
    }
    // 2. The library's residuals, with a forward model around the caller's starting point.
    let mask = scene.object_mask();
    let pixels: Vec<usize> = (0..mask.len()).filter(|&k| mask[k]).collect();
    let image = BssrdfImage::new(
        &scene,
        BssrdfKind::Directional,
        IntegratorConfig::default(),
        &reference,
    )
    .expect("a directional light");
    let problem = FitProblem::new(image, pixels.clone(), &observed, vec![1.0; pixels.len()]);
    // 3. The caller's loss: Cauchy, sum ln(1 + (r/c)^2), with c a tenth of the mean observation.
    let c = 0.1 * pixels.iter().map(|&k| observed[k]).sum::<f64>() / pixels.len() as f64;
    let loss = |r: &[f64]| r.iter().map(|r| (1.0 + (r / c).powi(2)).ln()).sum::<f64>();
    // 4. The caller's loop: iteratively reweighted Gauss-Newton with a backtracking line search.
    let mut q = [(0.9f64 / 0.1).ln(), 1.0f64.ln()];
    for iteration in 0..30 {
        let r: Vec<Grad2> = problem.residuals_of(&material_of(q, scene.eta));
        let values: Vec<f64> = r.iter().map(|x| x.re).collect();
        let (mut a, mut g) = ([[0.0; 2]; 2], [0.0; 2]);
        for x in &r {
            let j = grad2_parts(x);
            let w = 1.0 / (1.0 + (x.re / c).powi(2));
            for i in 0..2 {
                g[i] += w * x.re * j[i];
                for k in 0..2 {
                    a[i][k] += w * j[i] * j[k];
                }
            }
        }
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let step = [
            (-g[0] * a[1][1] + g[1] * a[0][1]) / det,
            (g[0] * a[1][0] - g[1] * a[0][0]) / det,
        ];
        let current = loss(&values);
        let mut t = 1.0;
        let trial = loop {
            let trial = [q[0] + t * step[0], q[1] + t * step[1]];
            let m = material_of(trial, scene.eta);
            let f = loss(&problem.residuals_of(&Material {
                sigma_a: m.sigma_a.re(),
                sigma_s: m.sigma_s.re(),
                g: 0.0,
                eta: scene.eta,
            }));
            if f < current || t < 1e-6 {
                break trial;
            }
            t *= 0.5;
        };
        let moved = (trial[0] - q[0]).abs().max((trial[1] - q[1]).abs());
        q = trial;
        println!(
            "iteration {iteration:2}: loss {current:.6e}, albedo {:.6}, mean free path {:.6} mm",
            1.0 / (1.0 + (-q[0]).exp()),
            q[1].exp()
        );
        if moved < 1e-10 {
            break;
        }
    }
    let albedo = 1.0 / (1.0 + (-q[0]).exp());
    let l = q[1].exp();
    println!("recovered albedo {albedo:.6} (true 0.97), mean free path {l:.6} mm (true 2)");
    println!(
        "sigma_a = {:.6e}, sigma_s = {:.6e} mm^-1",
        (1.0 - albedo) / l,
        albedo / l
    );
    // The robust loss ignores the outliers; the sample set was built around the starting point, so the
    // estimate carries that integrator's small error (re-centre the forward model for more accuracy, as
    // sssfit::fit does).
    assert!((albedo - 0.97).abs() < 1e-3 && (l - 2.0).abs() < 2e-2);
}
