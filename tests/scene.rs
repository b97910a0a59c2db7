//! The scene format: parsing, defaults, validation and the pixel mapping.

use glam::DVec3;
use sssfit::scene::{Light, Mirror, Projection, Scene, SceneError};

const FULL: &str = r#"
[sphere]
radius = 10.0
center = [0.0, 0.0, 0.0]

[light]
kind = "directional"
direction = [0.0, 0.0, 2.0]
irradiance = 1.5

[camera]
kind = "orthographic"
direction = [0.70710678118654752, 0.0, 0.70710678118654752]
up = [0.0, 1.0, 0.0]
width = 128
height = 96
extent = 22.0

[material]
eta = 1.33
g = 0.0
"#;

#[test]
fn the_full_example_parses_and_directions_are_normalised() {
    let s = Scene::from_toml(FULL).unwrap();
    assert_eq!(s.sphere("the test").unwrap().radius, 10.0);
    assert_eq!(
        s.light,
        Light::Directional {
            direction: DVec3::Z,
            irradiance: 1.5
        }
    );
    assert_eq!(
        s.camera.projection,
        Projection::Orthographic { extent: 22.0 }
    );
    assert_eq!((s.camera.width, s.camera.height), (128, 96));
    // The camera frame: right = normalize(up x back), up' = back x right.
    let c = s.camera;
    assert!((c.right - DVec3::new(0.5f64.sqrt(), 0.0, -(0.5f64.sqrt()))).length() < 1e-15);
    assert!((c.up - DVec3::Y).length() < 1e-15);
    assert_eq!((s.eta, s.g), (1.33, 0.0));
}

#[test]
fn the_paper_default_is_the_minimal_file() {
    let minimal = Scene::from_toml("[sphere]\nradius = 5.0\n").unwrap();
    let paper = Scene::paper_default(5.0).unwrap();
    assert_eq!(minimal, paper);
    assert_eq!(
        paper.camera.projection,
        Projection::Orthographic { extent: 11.0 }
    );
    assert_eq!((paper.camera.width, paper.camera.height), (128, 128));
    assert_eq!((paper.eta, paper.g), (1.33, 0.0));
    // The light-camera angle is 45 degrees.
    let (w_l, e) = paper.directional_light().unwrap();
    assert_eq!(e, 1.0);
    assert!((w_l.dot(paper.camera.back) - 0.5f64.sqrt()).abs() < 1e-15);
    // A written scene reads back the same.
    assert_eq!(Scene::from_toml(&paper.to_toml()).unwrap(), paper);
}

#[test]
fn the_pixel_mapping_follows_the_format() {
    let s = Scene::paper_default(10.0).unwrap();
    let (w, h) = (s.camera.width, s.camera.height);
    // The four pixels around the image centre see points symmetric about the view axis.
    let v = s.pixel_view(h / 2 - 1, w / 2 - 1).unwrap();
    let half_pixel = 22.0 / 128.0 / 2.0;
    let p = v.xo - (v.xo.dot(s.camera.back)) * s.camera.back;
    assert!((p.dot(s.camera.right) + half_pixel).abs() < 1e-12);
    assert!((p.dot(s.camera.up) - half_pixel).abs() < 1e-12);
    assert!((v.xo.length() - 10.0).abs() < 1e-12 && v.no.dot(v.wo) > 0.0);
    // Row 0 is at the top (+up'), column 0 on the left (-right); the corners are background.
    assert!(s.pixel_view(0, 0).is_none() && s.pixel_view(h - 1, w - 1).is_none());
    let top = s.pixel_view(8, w / 2).unwrap();
    let left = s.pixel_view(h / 2, 8).unwrap();
    assert!(top.xo.dot(s.camera.up) > 9.0 && left.xo.dot(s.camera.right) < -9.0);
    // The sphere covers 10/11 of the frame width: the fraction of sphere pixels is pi (10/22)^2.
    let frac = s.object_mask().iter().filter(|m| **m).count() as f64 / (w * h) as f64;
    assert!(
        (frac - std::f64::consts::PI * (10.0f64 / 22.0).powi(2)).abs() < 2e-3,
        "{frac}"
    );
}

#[test]
fn a_pinhole_camera_sees_the_sphere_from_its_eye() {
    let s = Scene::from_toml(
        "[sphere]\nradius = 2.0\n[camera]\nkind = \"pinhole\"\ndistance = 20.0\nfov_deg = 15.0\nwidth = 64\nheight = 48\n",
    )
    .unwrap();
    let eye = 20.0 * s.camera.back;
    let v = s.pixel_view(24, 32).unwrap();
    assert!((v.xo.length() - 2.0).abs() < 1e-12);
    assert!((v.wo - (eye - v.xo).normalize()).length() < 1e-12);
    assert!(s.pixel_view(0, 0).is_none());
}

#[test]
fn the_default_scene_has_a_row_mirror() {
    let s = Scene::paper_default(1.0).unwrap();
    assert_eq!(s.mirror(), Some(Mirror::Rows));
    assert_eq!(Mirror::Rows.partner(0, 5, 128, 128), (127, 5));
    // Mirror pixels see mirror points (y -> -y).
    let (a, b) = (s.pixel_view(40, 70).unwrap(), s.pixel_view(87, 70).unwrap());
    assert!((a.xo * DVec3::new(1.0, -1.0, 1.0) - b.xo).length() < 1e-12);
    // A tilted up vector breaks the symmetry of the pixel grid.
    let tilted =
        Scene::from_toml("[sphere]\nradius = 1.0\n[camera]\nup = [0.0, 1.0, 0.3]\n").unwrap();
    assert_eq!(tilted.mirror(), None);
    let constant =
        Scene::from_toml("[sphere]\nradius = 1.0\n[light]\nkind = \"constant\"\n").unwrap();
    assert_eq!(constant.light, Light::Constant { radiance: 1.0 });
    assert_eq!(constant.mirror(), None);
}

#[track_caller]
fn rejects(text: &str, key: &str, fragment: &str) {
    let e = Scene::from_toml(text).unwrap_err();
    let message = e.to_string();
    assert!(
        message.contains(key) && message.contains(fragment),
        "{message}"
    );
}

#[test]
fn invalid_scenes_are_rejected_with_the_key() {
    rejects("[sphere]\nradius = 0.0\n", "sphere.radius", "> 0");
    rejects("[sphere]\nradius = -2.0\n", "sphere.radius", "> 0");
    rejects(
        "[sphere]\ncenter = [0.0, 0.0, 0.0]\n",
        "sphere.radius",
        "missing",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[light]\ndirection = [0.0, 0.0, 0.0]\n",
        "light.direction",
        "zero length",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[light]\ndirection = [nan, 0.0, 1.0]\n",
        "light.direction",
        "finite",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nup = [1.0, 0.0, 1.0]\n",
        "camera.up",
        "parallel",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nwidth = 0\n",
        "camera.width",
        "at least 1",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nheight = -3\n",
        "camera.height",
        "at least 1",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nkind = \"pinhole\"\nfov_deg = 20.0\n",
        "camera.distance",
        "required",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nkind = \"pinhole\"\ndistance = 0.5\nfov_deg = 20.0\n",
        "camera.distance",
        "inside",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nkind = \"fisheye\"\n",
        "camera.kind",
        "unknown",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[camera]\nfov_deg = 20.0\n",
        "camera.fov_deg",
        "does not apply",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[light]\nkind = \"constant\"\nirradiance = 2.0\n",
        "light.irradiance",
        "does not apply",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[material]\ng = 1.0\n",
        "material.g",
        "(-1, 1)",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[material]\neta = 0.0\n",
        "material.eta",
        "> 0",
    );
    // Unknown keys and malformed TOML are reported by the TOML reader, with the key or the position.
    rejects(
        "[sphere]\nradius = 1.0\nradious = 2.0\n",
        "radious",
        "unknown field",
    );
    rejects(
        "[sphere]\nradius = 1.0\n[lights]\n",
        "lights",
        "unknown field",
    );
    rejects("[sphere]\nradius = \"big\"\n", "radius", "invalid type");
    rejects("[sphere\nradius = 1.0\n", "TOML", "");
    assert!(matches!(
        Scene::from_file(std::path::Path::new("/nonexistent/scene.toml")),
        Err(SceneError::Io { .. })
    ));
}
