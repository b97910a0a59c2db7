//! From a camera image to a scene: the framing keys of the scene (`look_at`, `frame`, `crop`, `bin`)
//! against the whole frame they are a window of, and `locate` on predictions and renders of spheres
//! placed off-centre in larger frames (orthographic and pinhole) against the scenes that made them.

use crate::common;

use common::predicted;
use glam::DVec3;
use sssfit::image::{ExrImage, channel};
use sssfit::locate::{Lens, LightGiven, LocateError, LocateOptions, Location, locate};
use sssfit::models::BssrdfKind;
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::Scene;

const SIGMA: [f64; 2] = [0.01, 0.3];
const S45: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// An orthographic camera looking down -z (the camera's frame is the world's) at a sphere of radius 5
/// mm seen `rho` pixels across its radius, its centre at the frame's point `at`, the light at 45
/// degrees on the left; the frame `w x h`, and any more camera keys.
fn orthographic(w: usize, h: usize, rho: f64, at: (f64, f64), extra: &str) -> Scene {
    let extent = w as f64 * 5.0 / rho;
    let (sx, sy) = (
        at.0 / w as f64 - 0.5,
        (0.5 - at.1 / h as f64) * (h as f64 / w as f64),
    );
    Scene::from_toml(&format!(
        "[sphere]\nradius = 5.0\n[light]\ndirection = [-{S45:?}, 0.0, {S45:?}]\n[camera]\n\
         extent = {extent:?}\ndirection = [0.0, 0.0, 1.0]\nlook_at = [{:?}, {:?}, 0.0]\n\
         width = {w}\nheight = {h}\n{extra}",
        -extent * sx,
        -extent * sy
    ))
    .unwrap()
}

/// A pinhole camera of field of view 20 degrees, its eye 60 mm from the sphere's centre and its axis
/// -z, the sphere's centre in the direction `c` from the eye; the frame `w x h`.
fn pinhole(w: usize, h: usize, c: DVec3) -> Scene {
    let c = c.normalize();
    let look = -60.0 * c - DVec3::new(0.0, 0.0, 60.0);
    Scene::from_toml(&format!(
        "[sphere]\nradius = 5.0\n[light]\ndirection = [-{S45:?}, 0.0, {S45:?}]\n[camera]\n\
         kind = \"pinhole\"\ndistance = 60.0\nfov_deg = 20.0\ndirection = [{:?}, {:?}, {:?}]\n\
         look_at = [{:?}, {:?}, {:?}]\nwidth = {w}\nheight = {h}\n",
        -c.x, -c.y, -c.z, look.x, look.y, look.z
    ))
    .unwrap()
}

fn options(lens: Lens, light: LightGiven) -> LocateOptions {
    LocateOptions {
        radius: 5.0,
        lens,
        light,
        eta: 1.33,
        g: 0.0,
        bin: None,
    }
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize()
        .dot(b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn a_window_of_the_frame_sees_what_the_frame_sees() {
    let frame = orthographic(48, 40, 12.0, (20.3, 17.6), "");
    // 1. The window's pixels, 2 x 2 of the frame's from column 8, row 6: the window's point (0.25,
    //    0.25) of a pixel is the centre of the frame's pixel at its top-left.
    let text = frame.to_toml().replace(
        "width = 48\nheight = 40\n",
        "width = 16\nheight = 12\nframe = [48, 40]\ncrop = [8, 6]\nbin = 2\n",
    );
    let window = Scene::from_toml(&text).unwrap();
    assert_eq!(window.camera.frame_size(), (48, 40));
    assert!(window.to_toml().contains("crop = [8, 6]"));
    assert_eq!(Scene::from_toml(&window.to_toml()).unwrap(), window);
    for i in 0..12 {
        for j in 0..16 {
            assert_eq!(
                window.view(i, j, 0.25, 0.25),
                frame.pixel_view(6 + 2 * i, 8 + 2 * j),
                "pixel ({i}, {j})"
            );
        }
    }
    // 2. A crop without binning predicts the frame's pixels (the same rays, the same rule).
    let text = frame.to_toml().replace(
        "width = 48\nheight = 40\n",
        "width = 20\nheight = 16\nframe = [48, 40]\ncrop = [11, 9]\n",
    );
    let crop = Scene::from_toml(&text).unwrap();
    let whole = predicted(&frame, BssrdfKind::Directional, SIGMA, None);
    let part = predicted(&crop, BssrdfKind::Directional, SIGMA, None);
    let (whole, part) = (
        whole.channel(channel::R).unwrap(),
        part.channel(channel::R).unwrap(),
    );
    for i in 0..16 {
        for j in 0..20 {
            assert_eq!(part[i * 20 + j], whole[(9 + i) * 48 + 11 + j], "({i}, {j})");
        }
    }
    // 3. An off-centre window has no mirror symmetry to exploit; the centred frame of the paper has.
    assert!(crop.mirror().is_none());
    assert!(Scene::paper_default(5.0).unwrap().mirror().is_some());
}

#[test]
fn looking_elsewhere_moves_the_sphere_across_the_frame() {
    // Looking 3 pixels to the right of where the sphere is moves its image 3 pixels to the left.
    let a = orthographic(40, 32, 10.0, (20.0, 16.0), "");
    let b = orthographic(40, 32, 10.0, (17.0, 16.0), "");
    for i in 0..32 {
        for j in 3..40 {
            let (va, vb) = (a.pixel_view(i, j), b.pixel_view(i, j - 3));
            assert_eq!(va.is_some(), vb.is_some());
            if let (Some(va), Some(vb)) = (va, vb) {
                assert!((va.xo - vb.xo).length() < 1e-12 && (va.no - vb.no).length() < 1e-12);
            }
        }
    }
}

#[test]
fn framing_keys_out_of_range_are_refused_by_name() {
    let base = orthographic(40, 32, 10.0, (20.0, 16.0), "");
    let with = |keys: &str| {
        Scene::from_toml(
            &base
                .to_toml()
                .replace("width = 40\n", &format!("width = 40\n{keys}")),
        )
    };
    for (keys, key) in [
        ("bin = 0\n", "camera.bin"),
        ("frame = [30, 32]\n", "camera.crop"),
        ("frame = [50, 40]\ncrop = [11, 0]\n", "camera.crop"),
        ("crop = [-1, 0]\n", "camera.crop"),
        ("frame = [0, 40]\n", "camera.frame"),
    ] {
        let e = with(keys).unwrap_err().to_string();
        assert!(e.contains(key), "{keys}: {e}");
    }
    // A pinhole camera that looks at its own eye.
    let c = DVec3::new(0.05, 0.0, -1.0);
    let eye = -60.0 * c.normalize();
    let text = pinhole(40, 32, c).to_toml();
    let start = text.find("look_at = ").unwrap();
    let end = start + text[start..].find('\n').unwrap();
    let eye = format!(
        "{}look_at = [{:?}, {:?}, {:?}]{}",
        &text[..start],
        eye.x,
        eye.y,
        eye.z,
        &text[end..]
    );
    let e = Scene::from_toml(&eye).unwrap_err().to_string();
    assert!(e.contains("camera.look_at"), "{e}");
}

/// The located scene's centre (frame pixels), against the truth within 0.2 pixel, and its extent or
/// distance within 0.3%, each within 4 of its standard errors.
fn assert_located(l: &Location, centre: (f64, f64), scale: f64) {
    let (dx, dy) = (l.center_px[0] - centre.0, l.center_px[1] - centre.1);
    assert!(dx.hypot(dy) < 0.2, "centre {:?} vs {centre:?}", l.center_px);
    let rel = l.scale_mm / scale - 1.0;
    assert!(
        rel.abs() < 3e-3,
        "scale {} vs {scale}: {rel:+.2e}",
        l.scale_mm
    );
    assert!(l.rms_px < 0.5, "rms {}", l.rms_px);
    let z = [
        dx / l.stderr_center_px[0],
        dy / l.stderr_center_px[1],
        (l.scale_mm - scale) / l.stderr_scale_mm,
    ];
    assert!(z.iter().all(|z| z.abs() < 4.0), "in standard errors: {z:?}");
}

#[test]
fn an_off_centre_sphere_is_located_in_an_orthographic_frame() {
    let (at, rho) = ((57.3, 70.8), 30.0);
    let scene = orthographic(160, 120, rho, at, "");
    let light = LightGiven::Angle(45.0);
    // A prediction, and a render (its pixels sampled at their centres, with Monte Carlo noise).
    let prediction = predicted(&scene, BssrdfKind::Directional, SIGMA, None);
    let l = locate(
        &prediction,
        "prediction",
        &options(Lens::Orthographic, light),
    )
    .unwrap();
    assert_located(&l, at, 160.0 * 5.0 / rho);
    assert_eq!(l.sampling, sssfit::locate::Sampling::Centre);
    // The scene found predicts the same image: the same sphere pixels but at the rim.
    let again = predicted(&l.scene, BssrdfKind::Directional, SIGMA, None);
    let (a, b) = (scene.object_mask(), l.scene.object_mask());
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(differ <= 6, "{differ} pixels in or out of the sphere");
    let (p, q) = (
        prediction.channel(channel::R).unwrap(),
        again.channel(channel::R).unwrap(),
    );
    let inside: Vec<usize> = (0..a.len()).filter(|&k| a[k] && b[k]).collect();
    let l2 = |f: &dyn Fn(usize) -> f64| inside.iter().map(|&k| f(k).powi(2)).sum::<f64>().sqrt();
    let rel = l2(&|k| (p[k] - q[k]) as f64) / l2(&|k| p[k] as f64);
    assert!(rel < 1e-2, "relative l2 difference {rel:.2e}");
    let l = locate(
        &rendered(&scene),
        "render",
        &options(Lens::Orthographic, light),
    )
    .unwrap();
    assert_located(&l, at, 160.0 * 5.0 / rho);
}

/// The renderer's image of `scene` at the truth, 64 samples per pixel through their centre rays.
fn rendered(scene: &Scene) -> ExrImage {
    let material = sssfit::material::Material::new(SIGMA[0], SIGMA[1], scene.g, scene.eta).unwrap();
    let settings = RenderSettings {
        spp: 64,
        batches: 16,
        ..RenderSettings::default()
    };
    let render = Renderer::new(scene, &material)
        .unwrap()
        .render(&settings, true)
        .unwrap();
    let values = render.radiance.values.iter().map(|&v| v as f32).collect();
    ExrImage::grey(scene.camera.width, scene.camera.height, values, None)
}

/// The frame's point where a pinhole `scene` (axis -z, the camera's frame the world's) sees `p`.
fn seen_at(scene: &Scene, p: DVec3) -> (f64, f64) {
    let eye = scene.sphere("the test").unwrap().center + 60.0 * scene.camera.toward;
    let d = p - eye;
    let t = 2.0 * 10f64.to_radians().tan();
    let (w, h) = scene.camera.frame_size();
    let (sx, sy) = (d.x / -d.z / t, d.y / -d.z / t);
    (
        (sx + 0.5) * w as f64,
        (0.5 - sy * w as f64 / h as f64) * h as f64,
    )
}

#[test]
fn an_off_centre_sphere_is_located_in_a_pinhole_frame() {
    let c = DVec3::new(-0.06, 0.04, -1.0);
    let scene = pinhole(200, 150, c);
    let prediction = predicted(&scene, BssrdfKind::Directional, SIGMA, None);
    let lens = Lens::Pinhole { fov_deg: 20.0 };
    let l = locate(
        &prediction,
        "prediction",
        &options(lens, LightGiven::Angle(45.0)),
    )
    .unwrap();
    let centre = seen_at(&scene, scene.sphere("the test").unwrap().center);
    assert_located(&l, centre, 60.0);
    // A render of it (centre rays, Monte Carlo noise).
    let r = locate(
        &rendered(&scene),
        "render",
        &options(lens, LightGiven::Angle(45.0)),
    )
    .unwrap();
    assert_located(&r, centre, 60.0);
    let (a, b) = (scene.object_mask(), l.scene.object_mask());
    let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(differ <= 8, "{differ} pixels in or out of the sphere");
}

/// `exr` with a glint painted in: a Gaussian spot of 0.7 pixel at the frame's point `at`, three
/// times as bright as the brightest pixel.
fn with_glint(exr: &ExrImage, at: (f64, f64)) -> ExrImage {
    let v = exr.channel(channel::R).unwrap();
    let peak = v.iter().cloned().fold(0.0f32, f32::max) as f64;
    let w = exr.width;
    let values: Vec<f32> = (0..v.len())
        .map(|k| {
            let (x, y) = ((k % w) as f64 + 0.5 - at.0, (k / w) as f64 + 0.5 - at.1);
            (v[k] as f64 + 3.0 * peak * (-(x * x + y * y) / (2.0 * 0.49)).exp()) as f32
        })
        .collect();
    ExrImage::grey(w, exr.height, values, None)
}

#[test]
fn the_light_is_found_from_the_glint_within_a_degree() {
    let light = DVec3::new(-0.55, 0.2, 0.81).normalize();
    // Orthographic: the glint is where the normal halves the camera's direction (+z) and the lamp's.
    let (at, rho) = ((70.4, 52.2), 32.0);
    let scene = orthographic(150, 110, rho, at, "");
    let n = (light + DVec3::Z).normalize();
    let glint = (at.0 + rho * n.x, at.1 - rho * n.y);
    let exr = with_glint(
        &predicted(&scene, BssrdfKind::Directional, SIGMA, None),
        glint,
    );
    let l = locate(
        &exr,
        "glint",
        &options(Lens::Orthographic, LightGiven::Glint),
    )
    .unwrap();
    let found = DVec3::from_array(l.light.direction);
    assert!(angle_deg(found, light) < 1.0, "{found} vs {light}");
    assert_eq!(l.light.from, "glint");
    let se = l.light.stderr_deg.unwrap();
    assert!(se > 0.0 && se < 1.0, "{se}");
    // Pinhole: the point whose normal halves the directions to the eye and to the lamp.
    let scene = pinhole(200, 150, DVec3::new(0.05, -0.03, -1.0));
    let eye = scene.sphere("the test").unwrap().center + 60.0 * scene.camera.toward;
    let mut n = scene.camera.toward;
    for _ in 0..50 {
        let p = scene.sphere("the test").unwrap().center + 5.0 * n;
        n = ((eye - p).normalize() + light).normalize();
    }
    let glint = seen_at(&scene, scene.sphere("the test").unwrap().center + 5.0 * n);
    let exr = with_glint(
        &predicted(&scene, BssrdfKind::Directional, SIGMA, None),
        glint,
    );
    let lens = Lens::Pinhole { fov_deg: 20.0 };
    let l = locate(&exr, "glint", &options(lens, LightGiven::Glint)).unwrap();
    let found = DVec3::from_array(l.light.direction);
    assert!(angle_deg(found, light) < 1.0, "{found} vs {light}");
}

fn grey(w: usize, h: usize, f: impl Fn(f64, f64) -> f64) -> ExrImage {
    let values = (0..w * h)
        .map(|k| f((k % w) as f64 + 0.5, (k / w) as f64 + 0.5) as f32)
        .collect();
    ExrImage::grey(w, h, values, None)
}

#[test]
fn frames_without_one_whole_round_sphere_are_refused_with_the_reason() {
    let o = options(Lens::Orthographic, LightGiven::Angle(45.0));
    let refused = |exr: &ExrImage| locate(exr, "frame", &o).unwrap_err();
    // No sphere: a flat frame.
    assert!(matches!(
        refused(&grey(64, 48, |_, _| 0.1)),
        LocateError::NoSphere(_)
    ));
    // Two spheres.
    let disc = |cx: f64, cy: f64, r: f64| {
        move |x: f64, y: f64| f64::from(u8::from((x - cx).hypot(y - cy) < r))
    };
    let (a, b) = (disc(20.0, 24.0, 10.0), disc(60.0, 24.0, 8.0));
    assert!(matches!(
        refused(&grey(90, 48, |x, y| a(x, y) + b(x, y))),
        LocateError::TwoObjects(_, _)
    ));
    // A sphere cut by the frame.
    let cut = orthographic(80, 60, 20.0, (12.0, 30.0), "");
    let exr = predicted(&cut, BssrdfKind::Directional, SIGMA, None);
    assert!(matches!(refused(&exr), LocateError::TouchesFrame));
    // Not round: an ellipse 1.3 times as wide as it is high.
    let e = refused(&grey(100, 80, |x, y| {
        f64::from(u8::from(((x - 50.0) / 26.0).hypot((y - 40.0) / 20.0) < 1.0))
    }));
    assert!(matches!(e, LocateError::NotRound { .. }), "{e}");
    assert!(e.to_string().contains("not round"));
    // No light given and no glint.
    let exr = predicted(
        &orthographic(80, 60, 20.0, (40.0, 30.0), ""),
        BssrdfKind::Directional,
        SIGMA,
        None,
    );
    let e = locate(
        &exr,
        "frame",
        &options(Lens::Orthographic, LightGiven::Glint),
    )
    .unwrap_err();
    assert!(matches!(e, LocateError::NoGlint), "{e}");
    // Settings.
    let bad = LocateOptions { radius: -1.0, ..o };
    assert!(
        locate(&exr, "frame", &bad)
            .unwrap_err()
            .to_string()
            .contains("radius")
    );
    let bad = LocateOptions {
        lens: Lens::Pinhole { fov_deg: 180.0 },
        ..o
    };
    assert!(
        locate(&exr, "frame", &bad)
            .unwrap_err()
            .to_string()
            .contains("fov")
    );
}

/// The scene `frame` (its image its whole frame) as the window of its `crop` of `w x h` pixels of
/// `bin x bin`, its pixels holding `pixel`.
fn window_of(
    frame: &Scene,
    crop: (usize, usize),
    size: (usize, usize),
    bin: usize,
    pixel: &str,
) -> Scene {
    let (fw, fh) = (frame.camera.width, frame.camera.height);
    let text = frame.to_toml().replace(
        &format!("width = {fw}\nheight = {fh}\n"),
        &format!(
            "width = {}\nheight = {}\nframe = [{fw}, {fh}]\ncrop = [{}, {}]\nbin = {bin}\npixel = \"{pixel}\"\n",
            size.0, size.1, crop.0, crop.1
        ),
    );
    Scene::from_toml(&text).unwrap()
}

fn model_image(scene: &Scene) -> Vec<f64> {
    use sssfit::image_model::ImageModel;
    let m = sssfit::material::Material::new(SIGMA[0], SIGMA[1], scene.g, scene.eta).unwrap();
    let model =
        sssfit::forward::BssrdfImage::new(scene, BssrdfKind::Directional, common::integrator(), &m)
            .unwrap();
    assert_eq!(model.scene(), scene);
    model.evaluate(&m)
}

#[test]
fn a_binned_pixel_is_the_mean_of_its_frame_pixels_and_an_area_pixel_of_its_square() {
    let frame = orthographic(40, 36, 14.0, (19.3, 18.4), "");
    let whole = model_image(&frame);
    // 1. Binned 2 x 2 from (4, 2): each pixel the mean of its four frame pixels (their centre rays).
    let binned = window_of(&frame, (4, 2), (16, 16), 2, "centre");
    let means = model_image(&binned);
    let mask = binned.object_mask();
    for i in 0..16 {
        for j in 0..16 {
            let block: Vec<f64> = (0..4)
                .map(|q| whole[(2 + 2 * i + q / 2) * 40 + 4 + 2 * j + q % 2])
                .collect();
            let mean = block.iter().sum::<f64>() / 4.0;
            assert!(
                (means[i * 16 + j] - mean).abs() <= 1e-12 * mean.abs().max(1e-30),
                "({i}, {j})"
            );
            assert_eq!(
                mask[i * 16 + j],
                block.iter().any(|&v| v > 0.0),
                "({i}, {j})"
            );
        }
    }
    // 2. Pixels of area: the image's total is the integral of the radiance over the image plane, as
    //    that of centre rays 6 times finer each way (divided by 36) gives it.
    let area = model_image(&window_of(&frame, (0, 0), (40, 36), 1, "area"));
    let fine = model_image(&orthographic(
        240,
        216,
        6.0 * 14.0,
        (6.0 * 19.3, 6.0 * 18.4),
        "",
    ));
    let total = |v: &[f64]| v.iter().sum::<f64>();
    let reference = total(&fine) / 36.0;
    let error = (total(&area) / reference - 1.0).abs();
    assert!(
        error < 2e-3,
        "the area pixels' total is {error:.2e} off the integral"
    );
    // A pixel well inside holds about its centre ray's light (the radiance varies little across it).
    let inside = 18 * 40 + 19;
    assert!((area[inside] / whole[inside] - 1.0).abs() < 2e-3);
}

#[test]
fn the_fit_mask_leaves_out_the_band_about_the_outline_and_the_glint() {
    let (at, rho) = ((60.3, 45.2), 30.0);
    let scene = orthographic(120, 90, rho, at, "");
    let light = DVec3::new(-0.55, 0.2, 0.81).normalize();
    let n = (light + DVec3::Z).normalize();
    let glint = (at.0 + rho * n.x, at.1 - rho * n.y);
    let exr = with_glint(
        &predicted(&scene, BssrdfKind::Directional, SIGMA, None),
        glint,
    );
    let l = locate(
        &exr,
        "glint",
        &options(Lens::Orthographic, LightGiven::Glint),
    )
    .unwrap();
    let (w, h, fit) = l.fit_mask();
    assert_eq!((w, h), (120, 90));
    for (k, &f) in fit.iter().enumerate() {
        let (x, y) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
        let d = (x - at.0).hypot(y - at.1);
        // Pixels from the glint's centroid (its spot and a margin of 2 pixels about it).
        let from_glint = (x - glint.0).abs().max((y - glint.1).abs());
        // Well inside or well outside, away from the glint: fitted; on the outline or the glint: not.
        if (d - rho).abs() > 2.5 && from_glint > 5.0 {
            assert!(f, "({x}, {y}) at {d:.2} from the centre");
        }
        if (d - rho).abs() < 0.5 || from_glint < 1.0 {
            assert!(!f, "({x}, {y}) at {d:.2} from the centre");
        }
    }
}
