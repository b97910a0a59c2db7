//! Mesh scenes: the `[mesh]` section (its path relative to the scene file, written back absolute),
//! its errors, the models that need a sphere, and `sssfit render` on a mesh and on bad meshes.

use crate::common::cli::{assert_success, sssfit};
use sssfit::forward::{BssrdfImage, ImageIntegral, IntegratorConfig};
use sssfit::image::read_exr;
use sssfit::material::Material;
use sssfit::mesh::Mesh;
use sssfit::models::BssrdfKind;
use sssfit::render::Renderer;
use sssfit::scene::{Body, Scene, SceneError};
use std::path::Path;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A unit tetrahedron, wound outward, as OBJ text.
const TETRAHEDRON: &str =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

const MESH_SCENE: &str = "[mesh]\npath = \"obj/ico.obj\"\n[camera]\nwidth = 12\nheight = 10\nextent = 3.0\n[material]\neta = 1.0\n";

fn write(dir: &Path, name: &str, content: &str) -> String {
    let path = dir.join(name);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, content).unwrap();
    path.display().to_string()
}

fn mesh_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("obj")).unwrap();
    Mesh::icosphere(1.2, 2)
        .unwrap()
        .write_obj(&dir.path().join("obj/ico.obj"))
        .unwrap();
    dir
}

#[test]
fn a_mesh_path_is_relative_to_the_scene_file_and_written_back_absolute() {
    let dir = mesh_dir();
    let file = write(dir.path(), "scenes/../s.toml", MESH_SCENE);
    let scene = Scene::from_file(Path::new(&file)).unwrap();
    let Body::Mesh(m) = &scene.body else {
        panic!("a mesh scene")
    };
    assert!(m.path.is_absolute(), "{}", m.path.display());
    assert_eq!(
        m.path,
        std::fs::canonicalize(dir.path().join("obj/ico.obj")).unwrap()
    );
    assert_eq!(m.mesh.triangles().len(), 320);
    // Every vertex is on the sphere of radius 1.2: so is the bounding radius.
    assert!((m.radius - 1.2).abs() < 1e-12, "{}", m.radius);
    assert_eq!(scene.body.origin(), glam::DVec3::ZERO);
    // The text reloads (from any working directory: the path is absolute) to the same scene.
    let again = Scene::from_toml(&scene.to_toml()).unwrap();
    assert_eq!(again, scene);
    assert_eq!(again.to_toml(), scene.to_toml());
    // The pixel mapping: the centre pixel's ray meets the mesh where it meets the inscribed sphere,
    // within the sagitta of its triangles, with a face normal.
    let mut mask = 0;
    for row in 0..10 {
        for column in 0..12 {
            if let Some(v) = scene.pixel_view(row, column) {
                mask += 1;
                assert!((v.xo.length() - 1.2).abs() < 0.06, "{}", v.xo.length());
                assert!(v.no.dot(v.wo) > 0.0 && (v.no.length() - 1.0).abs() < 1e-12);
            }
        }
    }
    assert_eq!(scene.object_mask().iter().filter(|m| **m).count(), mask);
    assert!(mask > 20);
    // A mesh has no mirror symmetry the scene knows of.
    assert_eq!(scene.mirror(), None);
}

#[test]
fn a_mesh_scene_refuses_what_it_cannot_be() {
    let dir = mesh_dir();
    let cases = [
        (
            "[sphere]\nradius = 1.0\n[mesh]\npath = \"obj/ico.obj\"\n",
            "both given",
        ),
        (
            "[mesh]\npath = \"obj/ico.obj\"\n",
            "`camera.extent` is required",
        ),
        (
            "[mesh]\npath = \"obj/ico.obj\"\n[camera]\nkind = \"pinhole\"\nfov_deg = 30.0\n",
            "`camera.distance` is required",
        ),
        (
            "[mesh]\npath = \"obj/ico.obj\"\n[camera]\nkind = \"pinhole\"\nfov_deg = 30.0\ndistance = 1.0\n",
            "inside the mesh",
        ),
        ("[mesh]\n[camera]\nextent = 3.0\n", "`mesh.path` is missing"),
        (
            "[mesh]\npath = \"obj/none.obj\"\n[camera]\nextent = 3.0\n",
            "cannot read it",
        ),
    ];
    for (toml, needle) in cases {
        let file = write(dir.path(), "s.toml", toml);
        let err = Scene::from_file(Path::new(&file)).unwrap_err().to_string();
        assert!(err.contains(needle), "{toml}: expected {needle:?} in {err}");
    }
    // A pinhole eye outside the mesh is fine.
    let file = write(
        dir.path(),
        "s.toml",
        "[mesh]\npath = \"obj/ico.obj\"\n[camera]\nkind = \"pinhole\"\nfov_deg = 30.0\ndistance = 8.0\n",
    );
    Scene::from_file(Path::new(&file)).unwrap();
    // The sphere's image integral needs a sphere: a typed error, no panic; the dipoles' image model
    // of the fits takes the mesh's own integral instead (tests/mesh_dipole.rs).
    let file = write(dir.path(), "s.toml", MESH_SCENE);
    let scene = Scene::from_file(Path::new(&file)).unwrap();
    let material = Material::new(0.01, 1.0, 0.0, 1.0).unwrap();
    let config = IntegratorConfig::default();
    let err = ImageIntegral::new(&scene, config, &material).unwrap_err();
    assert!(err.to_string().contains("needs a [sphere] scene"), "{err}");
    let image = BssrdfImage::new(&scene, BssrdfKind::Directional, config, &material).unwrap();
    assert!(image.mesh_integral().is_some() && image.integral().is_none());
    assert!(matches!(
        scene.sphere("this"),
        Err(SceneError::NeedsSphere("this"))
    ));
    // The renderer draws a mesh index-matched only.
    let file = write(
        dir.path(),
        "s.toml",
        &MESH_SCENE.replace("eta = 1.0", "eta = 1.33"),
    );
    let scene = Scene::from_file(Path::new(&file)).unwrap();
    let material = Material::new(0.01, 1.0, 0.0, 1.33).unwrap();
    let err = Renderer::new(&scene, &material).unwrap_err().to_string();
    assert!(err.contains("index-matched (eta = 1)"), "{err}");
}

#[test]
fn sssfit_render_draws_a_mesh_scene() {
    let dir = mesh_dir();
    let scene = write(dir.path(), "s.toml", MESH_SCENE);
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
        stdout.contains("on the mesh), mesh ") && stdout.contains("(320 triangles)"),
        "{stdout}"
    );
    let exr = read_exr(&out).unwrap();
    assert_eq!((exr.width, exr.height), (12, 10));
    let (r, se) = (exr.channel("R").unwrap(), exr.channel("stderr").unwrap());
    let scene = Scene::from_file(Path::new(&scene)).unwrap();
    let mask = scene.object_mask();
    for p in 0..mask.len() {
        assert!(r[p].is_finite() && r[p] >= 0.0 && se[p] >= 0.0);
        assert!(mask[p] || r[p] == 0.0, "background pixel {p} is lit");
    }
    assert!(r.iter().filter(|v| **v > 0.0).count() > 20);
    // The dipole models refuse it on the command line.
    let o = sssfit(&[
        "predict",
        "--scene",
        scene_path(dir.path()).as_str(),
        "--model",
        "directional",
        "--sigma-a",
        "0.05",
        "--sigma-s",
        "1",
        "--out",
        dir.path().join("p.exr").to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("needs a [sphere] scene"),
        "{}",
        text(&o.stderr)
    );
    assert!(!dir.path().join("p.exr").exists());
}

fn scene_path(dir: &Path) -> String {
    dir.join("s.toml").display().to_string()
}

#[test]
fn bad_meshes_through_the_command_line_name_the_problem_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let open: String = TETRAHEDRON.replace("f 2 3 4\n", "");
    let flipped = TETRAHEDRON.replace("f 2 3 4", "f 2 4 3");
    let nan = TETRAHEDRON.replace("v 0 0 1", "v 0 nan 1");
    let cases = [
        ("open.obj", Some(open.as_str()), "the mesh is not closed"),
        (
            "flipped.obj",
            Some(flipped.as_str()),
            "inconsistent orientation",
        ),
        ("nan.obj", Some(nan.as_str()), "is not finite"),
        ("missing.obj", None, "cannot read it"),
        ("bad.obj", Some("v 0 0 x\nf 1 2 3\n"), "malformed OBJ file"),
    ];
    std::fs::create_dir(dir.path().join("out")).unwrap();
    let out = dir.path().join("out").join("obs.exr");
    for (name, content, needle) in cases {
        if let Some(content) = content {
            write(dir.path(), name, content);
        }
        let scene = write(
            dir.path(),
            "s.toml",
            &format!("[mesh]\npath = \"{name}\"\n[camera]\nextent = 3.0\n[material]\neta = 1.0\n"),
        );
        let o = sssfit(&[
            "render",
            "--scene",
            &scene,
            "--sigma-a",
            "0.1",
            "--sigma-s",
            "1",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ]);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(needle), "{name}: expected {needle:?} in {err}");
        assert!(err.contains(name), "{name}: the file is not named in {err}");
        assert_eq!(
            std::fs::read_dir(dir.path().join("out")).unwrap().count(),
            0,
            "{name}: something was written"
        );
    }
}
