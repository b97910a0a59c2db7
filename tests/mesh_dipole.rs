//! The dipole image integral on a mesh (`MeshIntegral`) against independent values: icospheres
//! converging to the sphere's image integral (both dipoles, two radii) at the rate the geometry
//! predicts, exact derivatives against central differences, translation invariance, the shadow test
//! on convex and non-convex meshes, an ellipsoid's mirror symmetry, and the typed errors.

use glam::DVec3;
use sssfit::fit::{FitOptions, JointObservation, Observation, fit, fit_joint};
use sssfit::forward::{
    BssrdfImage, ForwardError, ImageIntegral, IntegratorConfig, IntegratorKind, MeshIntegral,
    MeshQuadrature,
};
use sssfit::image::ExrImage;
use sssfit::image_model::ImageModel;
use sssfit::material::Material;
use sssfit::mesh::Mesh;
use sssfit::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::scene::{Light, PixelSampling, Scene};

fn scene(radius: f64, size: usize) -> Scene {
    let mut s = Scene::paper_default(radius).unwrap();
    s.camera.width = size;
    s.camera.height = size;
    s
}

fn material() -> Material {
    Material::new(0.02, 0.8, 0.0, 1.33).unwrap()
}

fn convex(ratio: f64) -> MeshQuadrature {
    MeshQuadrature {
        shadows: false,
        ..MeshQuadrature::with_ratio(ratio)
    }
}

/// The rms of `a - b` over the pixels both see, relative to `b`'s largest value.
fn rms(a: &[f64], b: &[f64], mask_a: &[bool], mask_b: &[bool]) -> f64 {
    let peak = b.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
    let (mut sum, mut n) = (0.0, 0);
    for k in 0..a.len() {
        if mask_a[k] && mask_b[k] {
            sum += ((a[k] - b[k]) / peak).powi(2);
            n += 1;
        }
    }
    (sum / n as f64).sqrt()
}

/// Icospheres of 320 to 20480 triangles against the sphere: the rms error over the pixels both see
/// falls with every subdivision (each halves the edges h). The face normals err by O(h) (the image's
/// error at a pixel is first order in h, of either sign across a facet), the areas and the points by
/// O(h^2): the rms error falls about as h, i.e. by about 2 per subdivision; measured (R = 5 mm,
/// directional): 3.3e-2, 1.9e-2, 7.1e-3, 3.1e-3, a factor 1.7 to 2.7 (the quadrature adds a few 1e-3
/// at the default ratio, here halved).
fn converges<M: BssrdfModel>(model: &M, radius: f64) -> Vec<f64> {
    let s = scene(radius, 24);
    let m = material();
    let sphere = ImageIntegral::new(&s, IntegratorConfig::with_tolerance(1e-4), &m).unwrap();
    let truth = sphere.image(model, &m);
    let errors: Vec<f64> = (2..=5)
        .map(|subdivisions| {
            let mesh = Mesh::icosphere(radius, subdivisions).unwrap();
            let mi = MeshIntegral::new(&s, &mesh, convex(0.2), &m).unwrap();
            let image = mi.image(model, &m);
            rms(&image.values, &truth.values, &image.mask, &truth.mask)
        })
        .collect();
    println!("{} R = {radius}: rms errors {errors:?}", model.name());
    for pair in errors.windows(2).skip(1) {
        assert!(pair[1] < pair[0] / 1.4, "{errors:?}");
    }
    assert!(errors[3] < 6e-3, "{errors:?}");
    // The observed order in h over the last two subdivisions: about 1 (0.5 to 2).
    let order = (errors[1] / errors[3]).log2() / 2.0;
    assert!((0.5..=2.0).contains(&order), "order {order}: {errors:?}");
    errors
}

#[test]
fn icosphere_converges_directional_5mm() {
    converges(&DirectionalDipole, 5.0);
}

#[test]
fn icosphere_converges_dipole_5mm() {
    converges(&ClassicDipole, 5.0);
}

#[test]
fn icosphere_converges_directional_2mm() {
    converges(&DirectionalDipole, 2.0);
}

#[test]
fn icosphere_converges_dipole_2mm() {
    converges(&ClassicDipole, 2.0);
}

/// The Jacobian from dual numbers against central differences of the same fixed quadrature.
fn derivatives_match<M: BssrdfModel>(model: &M) {
    let s = scene(3.0, 12);
    let m = material();
    let mesh = Mesh::ellipsoid(DVec3::new(3.0, 2.0, 2.5), 3).unwrap();
    let mi = MeshIntegral::new(&s, &mesh, MeshQuadrature::with_ratio(0.5), &m).unwrap();
    let (value, jacobian) = mi.image_and_jacobian(model, &m);
    // The values of the dual numbers are those of f64, to rounding.
    let plain = mi.image(model, &m);
    let top = plain.values.iter().fold(0.0, |a: f64, v| a.max(*v));
    for (x, y) in value.values.iter().zip(&plain.values) {
        assert!((x - y).abs() <= 1e-13 * top, "{x} vs {y}");
    }
    for (i, jac) in jacobian.iter().enumerate() {
        let step = 1e-5 * [m.sigma_a, m.sigma_s][i];
        let at = |d: f64| {
            let mut p = m;
            if i == 0 {
                p.sigma_a += d;
            } else {
                p.sigma_s += d;
            }
            mi.image(model, &p).values
        };
        let (plus, minus) = (at(step), at(-step));
        let peak = jac.values.iter().fold(0.0, |a: f64, v| a.max(v.abs()));
        assert!(peak > 0.0);
        for k in 0..plus.len() {
            let fd = (plus[k] - minus[k]) / (2.0 * step);
            assert!(
                (fd - jac.values[k]).abs() <= 1e-6 * peak,
                "d/dsigma_{i} pixel {k}: {} vs {fd}",
                jac.values[k]
            );
        }
    }
}

#[test]
fn derivatives_match_central_differences_directional() {
    derivatives_match(&DirectionalDipole);
}

#[test]
fn derivatives_match_central_differences_dipole() {
    derivatives_match(&ClassicDipole);
}

/// The mesh and the camera moved together by the same offset: the same image (to rounding).
#[test]
fn translation_invariance() {
    let m = material();
    let s = scene(2.0, 16);
    let mesh = Mesh::ellipsoid(DVec3::new(2.0, 1.5, 1.8), 3).unwrap();
    let offset = DVec3::new(0.7, -1.3, 0.4);
    let moved = Mesh::new(
        mesh.vertices().iter().map(|&v| v + offset).collect(),
        mesh.triangles().to_vec(),
    )
    .unwrap();
    let mut s_moved = s.clone();
    s_moved.camera.look = offset;
    for shadows in [false, true] {
        let q = MeshQuadrature {
            shadows,
            ..MeshQuadrature::with_ratio(0.5)
        };
        let a = MeshIntegral::new(&s, &mesh, q, &m).unwrap();
        let b = MeshIntegral::new(&s_moved, &moved, q, &m).unwrap();
        assert_eq!(a.mask(), b.mask());
        let (ia, ib) = (
            a.image(&DirectionalDipole, &m),
            b.image(&DirectionalDipole, &m),
        );
        let peak = ia.values.iter().fold(0.0, |x: f64, v| x.max(*v));
        for (x, y) in ia.values.iter().zip(&ib.values) {
            assert!((x - y).abs() <= 1e-9 * peak, "{x} vs {y}");
        }
    }
}

/// A convex mesh shadows nothing: the shadow test leaves the image bit for bit as it was. Two disjoint
/// spheres, a small one between the light and a large one, do shadow: the large one's image is
/// darker with the test, nowhere brighter.
#[test]
fn shadows_only_where_the_mesh_hides_the_light() {
    let m = material();
    let s = scene(2.0, 16);
    let mesh = Mesh::ellipsoid(DVec3::new(2.0, 1.6, 1.8), 3).unwrap();
    let on = MeshIntegral::new(&s, &mesh, MeshQuadrature::with_ratio(0.5), &m).unwrap();
    let off = MeshIntegral::new(&s, &mesh, convex(0.5), &m).unwrap();
    assert_eq!(
        on.image(&DirectionalDipole, &m),
        off.image(&DirectionalDipole, &m)
    );

    let big = Mesh::icosphere(2.0, 3).unwrap();
    let small = Mesh::icosphere(0.8, 2).unwrap();
    let mut vertices = big.vertices().to_vec();
    let n = vertices.len();
    vertices.extend(
        small
            .vertices()
            .iter()
            .map(|&v| v + DVec3::new(0.0, 0.0, 3.2)),
    );
    let mut triangles = big.triangles().to_vec();
    triangles.extend(small.triangles().iter().map(|t| t.map(|k| k + n)));
    let pair = Mesh::new(vertices, triangles).unwrap();
    let on = MeshIntegral::new(&s, &pair, MeshQuadrature::with_ratio(0.5), &m).unwrap();
    let off = MeshIntegral::new(&s, &pair, convex(0.5), &m).unwrap();
    let (a, b) = (on.image(&ClassicDipole, &m), off.image(&ClassicDipole, &m));
    let mut darker = 0;
    for (x, y) in a.values.iter().zip(&b.values) {
        assert!(x <= y, "{x} > {y}");
        darker += usize::from(x < &(0.99 * y));
    }
    assert!(darker > 0);
    assert!(on.sample_count() < off.sample_count());
}

/// An ellipsoid symmetric under the scene's mirror plane (y = 0: it holds the light and the camera)
/// has a mirror-symmetric image: to the quadrature's error (the tree of the far field is not
/// symmetric), which falls with the ratio.
#[test]
fn ellipsoid_image_is_mirror_symmetric() {
    let m = material();
    let s = scene(3.0, 16);
    let mirror = s.mirror().expect("the paper's scene has a mirror plane");
    let mesh = Mesh::ellipsoid(DVec3::new(3.0, 2.0, 2.5), 3).unwrap();
    let (w, h) = (s.camera.width, s.camera.height);
    let asymmetry = |ratio: f64| {
        let mi = MeshIntegral::new(&s, &mesh, convex(ratio), &m).unwrap();
        let image = mi.image(&DirectionalDipole, &m);
        let peak = image.values.iter().fold(0.0, |x: f64, v| x.max(*v));
        let mut worst = 0.0f64;
        for k in 0..w * h {
            let (r, c) = mirror.partner(k / w, k % w, w, h);
            assert_eq!(image.mask[k], image.mask[r * w + c]);
            worst = worst.max((image.values[k] - image.values[r * w + c]).abs() / peak);
        }
        worst
    };
    let (coarse, fine) = (asymmetry(0.5), asymmetry(0.125));
    println!("asymmetry: {coarse:.2e} at ratio 0.5, {fine:.2e} at 0.125");
    assert!(fine < 2e-3, "{fine}");
    assert!(fine < coarse, "{fine} vs {coarse}");
}

#[test]
fn refuses_bad_settings_and_scenes() {
    let m = material();
    let s = scene(2.0, 8);
    let mesh = Mesh::icosphere(2.0, 1).unwrap();
    for ratio in [0.0, -1.0, 1.5, f64::NAN] {
        let e = MeshIntegral::new(&s, &mesh, MeshQuadrature::with_ratio(ratio), &m).unwrap_err();
        assert!(
            matches!(e, ForwardError::Setting(ref x) if x.key.0 == "mesh_ratio"),
            "{e}"
        );
    }
    let deep = MeshQuadrature {
        max_depth: 0,
        ..MeshQuadrature::default()
    };
    assert!(matches!(
        MeshIntegral::new(&s, &mesh, deep, &m),
        Err(ForwardError::Setting(_))
    ));
    let mut constant = s.clone();
    constant.light = Light::Constant { radiance: 1.0 };
    assert!(matches!(
        MeshIntegral::new(&constant, &mesh, MeshQuadrature::default(), &m),
        Err(ForwardError::UnsupportedLight(_))
    ));
    let away = Mesh::new(
        mesh.vertices()
            .iter()
            .map(|&v| v + DVec3::new(50.0, 0.0, 0.0))
            .collect(),
        mesh.triangles().to_vec(),
    )
    .unwrap();
    let e = MeshIntegral::new(&s, &away, MeshQuadrature::default(), &m).unwrap_err();
    assert!(matches!(e, ForwardError::MeshNotSeen), "{e}");
    let mut area = s;
    area.camera.pixel = PixelSampling::Area;
    assert!(matches!(
        MeshIntegral::new(&area, &mesh, MeshQuadrature::default(), &m),
        Err(ForwardError::PointPixels(_))
    ));
}

/// The same bytes whatever the thread count: built and evaluated on one thread and on three.
#[test]
fn same_bytes_whatever_the_thread_count() {
    let m = material();
    let s = scene(2.0, 12);
    let mesh = Mesh::ellipsoid(DVec3::new(2.0, 1.5, 1.8), 3).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mi = MeshIntegral::new(&s, &mesh, MeshQuadrature::with_ratio(0.5), &m).unwrap();
            mi.image_and_jacobian(&DirectionalDipole, &m)
        })
    };
    assert_eq!(run(1), run(3));
}

/// The observation of `scene` predicted by the forward model of `model` at `truth` (as the fits'
/// own `BssrdfImage`, the sphere's with the fixed rule of 256 points, stored in f32).
fn predicted_observation(scene: &Scene, model: BssrdfKind, truth: [f64; 2]) -> Observation {
    let m = Material::new(truth[0], truth[1], scene.g, scene.eta).unwrap();
    let image = BssrdfImage::new(scene, model, fixed_256(), &m).unwrap();
    let values = image.evaluate(&m);
    let exr = ExrImage::grey(
        scene.camera.width,
        scene.camera.height,
        values.iter().map(|&v| v as f32).collect(),
        None,
    );
    Observation::from_exr(&exr, "prediction", scene, false).unwrap()
}

/// Self-fits of both dipoles on a mesh scene (an icosphere read from an OBJ file through `[mesh]`):
/// the coefficients recovered to 1e-6 from the default start, alone and jointly with a sphere scene
/// (issue 33: "self-fits on mesh scenes recover the coefficients to 1e-6 (dipoles)").
#[test]
fn dipole_self_fits_on_a_mesh_scene_alone_and_jointly_with_a_sphere() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ico.obj");
    Mesh::icosphere(2.0, 2).unwrap().write_obj(&path).unwrap();
    let mesh_scene = Scene::from_toml(&format!(
        "[mesh]\npath = {:?}\n[camera]\nwidth = 16\nheight = 16\nextent = 4.4\n",
        path.display().to_string()
    ))
    .unwrap();
    let sphere_scene = Scene::from_toml(
        "[sphere]\nradius = 5.0\n[camera]\nwidth = 16\nheight = 16\nextent = 11.0\n",
    )
    .unwrap();
    let truth = [0.02, 0.8];
    let options = FitOptions {
        weighted: false,
        integrator: fixed_256(),
        ..FitOptions::default()
    };
    for model in BssrdfKind::ALL {
        let observations: Vec<JointObservation> = [&mesh_scene, &sphere_scene]
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let o = predicted_observation(s, model, truth);
                JointObservation::new(format!("body {k}"), (*s).clone(), o)
            })
            .collect();
        let (single, _) = fit(&mesh_scene, model, &observations[0].observation, &options).unwrap();
        let (joint, _) = fit_joint(&observations, model, &options).unwrap();
        for (what, c) in [
            ("mesh", &single.channels[0]),
            ("mesh + sphere", &joint.channels[0]),
        ] {
            let rel = [
                (c.sigma_a - truth[0]) / truth[0],
                (c.sigma_s - truth[1]) / truth[1],
            ];
            assert!(
                rel[0].abs() < 1e-6 && rel[1].abs() < 1e-6,
                "{model} on {what}: relative errors {rel:?}"
            );
        }
    }
}

fn fixed_256() -> IntegratorConfig {
    IntegratorConfig::of(IntegratorKind::Quadrature, 256)
}

/// The sensitivity on a mesh scene equals that of its own image model: the Fisher information from
/// `BssrdfImage`'s exact Jacobian against the one summed from `MeshIntegral::image_and_jacobian`
/// (an independent path to the same derivatives), for a noise of 1% of the image maximum.
#[test]
fn sensitivity_on_a_mesh_scene_is_the_mesh_integral_s_fisher_information() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ico.obj");
    let mesh = Mesh::icosphere(2.0, 2).unwrap();
    mesh.write_obj(&path).unwrap();
    let s = Scene::from_toml(&format!(
        "[mesh]\npath = {:?}\n[camera]\nwidth = 12\nheight = 12\nextent = 4.4\n",
        path.display().to_string()
    ))
    .unwrap();
    let m = Material::new(0.02, 0.8, s.g, s.eta).unwrap();
    let got =
        sssfit::sensitivity::analyse(&s, BssrdfKind::Dipole, &m, 0.01, fixed_256(), false).unwrap();
    let integral = MeshIntegral::new(&s, &mesh, MeshQuadrature::default(), &m).unwrap();
    let (image, [da, ds]) = integral.image_and_jacobian(&ClassicDipole, &m);
    let peak = image.values.iter().copied().fold(0.0, f64::max);
    let var = (0.01 * peak).powi(2);
    let mut fisher = [0.0; 4];
    for k in 0..image.values.len() {
        let j = [da.values[k], ds.values[k]];
        fisher[0] += j[0] * j[0] / var;
        fisher[1] += j[0] * j[1] / var;
        fisher[3] += j[1] * j[1] / var;
    }
    fisher[2] = fisher[1];
    for (a, b) in got.fisher.iter().zip(fisher) {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(fisher[0]),
            "{:?} against {fisher:?}",
            got.fisher
        );
    }
    assert!(got.crb_sigma_a.is_finite() && got.crb_sigma_a > 0.0);
}

/// The rms error against `fine` of the images of `a` (plain) and `b` (grown), for `model`.
fn far_field_errors<M: BssrdfModel>(
    model: &M,
    m: &Material,
    fine: &MeshIntegral,
    a: &MeshIntegral,
    b: &MeshIntegral,
) -> (f64, f64) {
    let reference = fine.image(model, m);
    let err = |mi: &MeshIntegral| {
        let image = mi.image(model, m);
        rms(
            &image.values,
            &reference.values,
            &image.mask,
            &reference.mask,
        )
    };
    (err(a), err(b))
}

/// The far field's growth beyond a diffusion length (`MeshQuadrature::decay`): where the sphere is
/// many diffusion lengths across (R = 5 mm at sigma_tr = 1.6 per mm) it takes a fraction of the plain
/// quadrature's points at the same error against a finer plain quadrature, for both dipoles; where it
/// is about one across (the default material, sigma_tr = 0.22) it changes next to nothing.
#[test]
fn the_far_field_grows_where_the_integrand_has_decayed() {
    let s = scene(5.0, 8);
    let mesh = Mesh::icosphere(5.0, 2).unwrap();
    let plain = |ratio| MeshQuadrature {
        decay: false,
        ..convex(ratio)
    };
    for (m, fewest) in [
        (Material::new(0.2, 4.0, 0.0, 1.33).unwrap(), 3.0),
        (material(), 1.0),
    ] {
        let fine = MeshIntegral::new(&s, &mesh, plain(0.25), &m).unwrap();
        let a = MeshIntegral::new(&s, &mesh, plain(0.5), &m).unwrap();
        let b = MeshIntegral::new(&s, &mesh, convex(0.5), &m).unwrap();
        let fewer = a.sample_count() as f64 / b.sample_count() as f64;
        for (name, (e_plain, e_grown)) in [
            (
                "directional",
                far_field_errors(&DirectionalDipole, &m, &fine, &a, &b),
            ),
            (
                "dipole",
                far_field_errors(&ClassicDipole, &m, &fine, &a, &b),
            ),
        ] {
            println!(
                "{name} sigma_tr {:.2}: points {} -> {} ({fewer:.1}x fewer), rms {e_plain:.2e} -> {e_grown:.2e}",
                m.coefficients().sigma_tr,
                a.sample_count(),
                b.sample_count()
            );
            assert!(
                e_grown <= 1.2 * e_plain + 1e-6,
                "{name}: {e_grown:e} vs {e_plain:e}"
            );
        }
        assert!(fewer >= fewest, "{fewer}");
    }
}

/// The quadrature is chosen on a grid of the reference's scales (a quarter octave): references
/// closer than a cell give the same points, so the image at a fixed material is the same to the bit
/// and a fit's re-centrings settle exactly (without the grid the directional dipole's fit of the
/// turned-ellipsoid fixture still moved by 2e-3 in ln sigma after 20 re-centrings); a reference
/// farther away gets other points. And a fit of an image its model cannot match (the directional
/// dipole to the classic dipole's image) ends settled, in a few re-centrings.
#[test]
fn the_quadrature_is_chosen_on_a_grid_of_scales() {
    let s = scene(2.0, 12);
    let mesh = Mesh::icosphere(2.0, 2).unwrap();
    let m = material();
    let image_at = |reference: &Material| {
        MeshIntegral::new(&s, &mesh, MeshQuadrature::default(), reference)
            .unwrap()
            .image(&DirectionalDipole, &m)
            .values
    };
    let base = image_at(&m);
    let near = Material::new(m.sigma_a * 1.001, m.sigma_s * 1.001, 0.0, m.eta).unwrap();
    let far = Material::new(m.sigma_a * 1.5, m.sigma_s * 1.5, 0.0, m.eta).unwrap();
    assert_eq!(image_at(&near), base);
    assert_ne!(image_at(&far), base);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ico.obj");
    mesh.write_obj(&path).unwrap();
    let scene = Scene::from_toml(&format!(
        "[mesh]\npath = {:?}\n[camera]\nwidth = 16\nheight = 16\nextent = 4.4\n",
        path.display().to_string()
    ))
    .unwrap();
    let observed = predicted_observation(&scene, BssrdfKind::Dipole, [0.02, 0.8]);
    let options = FitOptions {
        weighted: false,
        ..FitOptions::default()
    };
    let (report, _) = fit(&scene, BssrdfKind::Directional, &observed, &options).unwrap();
    let c = &report.channels[0];
    assert!(c.converged, "{}", c.termination);
    assert!(c.phases < options.max_phases, "{} phases", c.phases);
    // The mismatch is real: the estimate is far from the classic dipole's coefficients.
    assert!((c.sigma_a / 0.02 - 1.0).abs() > 0.1, "{}", c.sigma_a);
}
