//! Closed triangle meshes: the generated shapes against the analytic sphere and ellipsoid, the BVH
//! against a brute force over every triangle, the inside test, OBJ files written and read back, and
//! every kind of bad mesh refused with its reason.

use glam::DVec3;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use sssfit::mesh::{
    Mesh, MeshError, ellipsoid_mean_curvature, ellipsoid_surface_point, torus_mean_curvature,
    torus_surface_point,
};
use std::f64::consts::PI;

/// A random unit vector (uniform on the sphere, by rejection from the cube).
fn unit(rng: &mut Xoshiro256PlusPlus) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

/// The unit cube [0, 1]^3, wound outward.
fn cube() -> (Vec<DVec3>, Vec<[usize; 3]>) {
    let v = (0..8)
        .map(|i| {
            let (x, y) = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)][i % 4];
            DVec3::new(x, y, (i / 4) as f64)
        })
        .collect();
    let t = vec![
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [3, 7, 6],
        [3, 6, 2],
        [0, 4, 7],
        [0, 7, 3],
        [1, 2, 6],
        [1, 6, 5],
    ];
    (v, t)
}

/// The largest sagitta of the mesh's triangles on a sphere of radius `r` through their vertices: the
/// depth below the sphere of the flat triangle, `r - sqrt(r^2 - rc^2)` with `rc = abc / (4 area)` the
/// circumradius from the side lengths.
fn sagitta(mesh: &Mesh, r: f64) -> f64 {
    mesh.triangles()
        .iter()
        .map(|t| {
            let [p, q, s] = t.map(|k| mesh.vertices()[k]);
            let (a, b, c) = ((q - p).length(), (s - q).length(), (p - s).length());
            let area = 0.5 * (q - p).cross(s - p).length();
            let rc = a * b * c / (4.0 * area);
            r - (r * r - rc * rc).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn icosphere_area_and_volume_converge_as_h_squared() {
    let r = 2.0;
    let (area, volume) = (4.0 * PI * r * r, 4.0 / 3.0 * PI * r.powi(3));
    let errors: Vec<(f64, f64)> = (1..=6)
        .map(|s| {
            let m = Mesh::icosphere(r, s).unwrap();
            assert_eq!(m.triangles().len(), 20 * 4usize.pow(s));
            // Inscribed: both fall short of the sphere's.
            assert!(m.area() < area && m.volume() < volume);
            (area - m.area(), volume - m.volume())
        })
        .collect();
    let ratios: Vec<(f64, f64)> = errors
        .windows(2)
        .map(|w| (w[0].0 / w[1].0, w[0].1 / w[1].1))
        .collect();
    eprintln!("error ratios (area, volume) from 1 to 6 subdivisions: {ratios:?}");
    // Each subdivision halves the edges: the error, ~ h^2, falls by 4 once the triangles are small
    // against the radius (the coarsest meshes' edges are half the radius).
    for (i, &(ra, rv)) in ratios.iter().enumerate() {
        let band = if i == 0 { 3.6..4.4 } else { 3.9..4.1 };
        assert!(
            band.contains(&ra) && band.contains(&rv),
            "ratios {ra}, {rv}"
        );
    }
    assert!(errors[5].0 / area < 1e-3);
}

#[test]
fn rays_hit_an_icosphere_within_its_sagitta_of_the_sphere() {
    let r = 1.5;
    let mesh = Mesh::icosphere(r, 4).unwrap();
    let s = sagitta(&mesh, r);
    assert!(s > 0.0 && s < 2e-3 * r, "sagitta {s}");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(33);
    let (mut hits, mut misses) = (0, 0);
    for _ in 0..4000 {
        let origin = 4.0 * r * unit(&mut rng);
        let target = 1.2 * r * rng.random::<f64>().cbrt() * unit(&mut rng);
        let d = (target - origin).normalize();
        // The analytic sphere: |origin + t d| = r.
        let b = origin.dot(d);
        let disc = b * b - (origin.length_squared() - r * r);
        let impact = (origin.length_squared() - b * b).max(0.0).sqrt();
        let hit = mesh.intersect(origin, d, 0.0, f64::INFINITY);
        if impact > r {
            assert!(
                hit.is_none(),
                "a ray past the sphere hit the inscribed mesh"
            );
            misses += 1;
            continue;
        }
        if impact >= r - s {
            continue; // the silhouette band: the mesh may or may not be hit
        }
        let hit = hit.expect("a ray through the inscribed ball missed");
        hits += 1;
        let t_sphere = -b - disc.sqrt();
        assert!(hit.entering && hit.t >= t_sphere - 1e-12);
        let radial = hit.point.length();
        assert!(
            radial <= r + 1e-12 && radial >= r - s - 1e-12,
            "radius {radial}"
        );
        assert!((hit.point - (origin + hit.t * d)).length() == 0.0);
        // The normal is the face's: within the triangle's angular size of the sphere's normal.
        assert!(hit.normal.dot(hit.point / radial) > 1.0 - 4.0 * s / r);
        // Going on from the entry, the ray leaves through the far side.
        let out = mesh.intersect(hit.point, d, 1e-9, f64::INFINITY).unwrap();
        assert!(!out.entering);
        assert!((out.point.length() - r).abs() <= s + 1e-12);
        assert!(out.t <= -b + disc.sqrt() - hit.t + 1e-9);
    }
    assert!(hits > 1000 && misses > 500, "{hits} hits, {misses} misses");
}

#[test]
fn the_bvh_answers_as_a_brute_force_over_every_triangle() {
    let mesh = Mesh::ellipsoid(DVec3::new(3.0, 2.0, 1.0), 4).unwrap();
    let (cube_v, cube_t) = cube();
    let cube = Mesh::new(cube_v, cube_t).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3333);
    let mut hits = 0;
    for (m, scale) in [(&mesh, 4.0), (&cube, 1.5)] {
        for k in 0..5000 {
            let origin = scale
                * DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
            // Some rays along the axes: zero components, rays in the planes of the cube's faces.
            let d = if k % 10 == 0 {
                [DVec3::X, -DVec3::Y, DVec3::Z][k % 3]
            } else if k % 2 == 1 {
                // Aimed at a point of the bounding box: most of these hit.
                let (lo, hi) = m.bounds();
                let f = DVec3::new(rng.random(), rng.random(), rng.random());
                lo + f * (hi - lo) - origin
            } else {
                unit(&mut rng) * rng.random_range(0.1..3.0)
            };
            let t_max = if k % 2 == 0 {
                f64::INFINITY
            } else {
                rng.random_range(0.0..3.0)
            };
            let fast = m.intersect(origin, d, 0.0, t_max);
            let slow = m.intersect_brute_force(origin, d, 0.0, t_max);
            assert_eq!(
                fast.map(|h| (h.t, h.triangle)),
                slow,
                "ray {k} from {origin} along {d}"
            );
            hits += fast.is_some() as usize;
        }
    }
    assert!(hits > 3000, "{hits} hits");
}

#[test]
fn contains_agrees_with_the_analytic_inside_test_away_from_the_surface() {
    let axes = DVec3::new(2.0, 1.0, 0.5);
    let mesh = Mesh::ellipsoid(axes, 3).unwrap();
    // The mesh is the unit icosphere scaled by the axes, so a point is inside it exactly when the
    // point divided by the axes is inside the unit icosphere, which holds the ball of radius 1 - s.
    let s = sagitta(&Mesh::icosphere(1.0, 3).unwrap(), 1.0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..5000 {
        let p = DVec3::new(
            rng.random_range(-2.5..2.5),
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.0..1.0),
        );
        let q = (p / axes).length();
        if q < 1.0 - s {
            assert!(mesh.contains(p), "{p} is inside");
            inside += 1;
        } else if q > 1.0 {
            assert!(!mesh.contains(p), "{p} is outside");
            outside += 1;
        }
    }
    assert!(inside > 500 && outside > 500);
    // Points on the cube's edges' lines and vertices' diagonals: the rays meet edges exactly.
    let (v, t) = cube();
    let cube = Mesh::new(v, t).unwrap();
    assert!(cube.contains(DVec3::splat(0.5)) && cube.contains(DVec3::new(0.25, 0.25, 0.5)));
    assert!(!cube.contains(DVec3::splat(-0.5)) && !cube.contains(DVec3::new(2.0, 0.5, 0.5)));
    assert!(!cube.contains(DVec3::new(-1.0, -1.0, 0.5)));
    assert!(!cube.contains(DVec3::NAN));
}

#[test]
fn an_obj_file_written_reads_back_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ellipsoid.obj");
    let mesh = Mesh::ellipsoid(DVec3::new(1.3, 0.7, 0.9), 3).unwrap();
    mesh.write_obj(&path).unwrap();
    let back = Mesh::load(&path).unwrap();
    assert_eq!(back.triangles().len(), mesh.triangles().len());
    assert_eq!(back.vertices().len(), mesh.vertices().len());
    for (a, b) in mesh.triangles().iter().zip(back.triangles()) {
        assert_eq!(a.map(|k| mesh.vertices()[k]), b.map(|k| back.vertices()[k]));
    }
    assert_eq!(back.normals(), mesh.normals());
    assert_eq!(back.areas(), mesh.areas());
    assert_eq!(back.bounds(), mesh.bounds());
    assert_eq!(back.area(), mesh.area());
}

#[test]
fn an_obj_file_of_groups_with_flat_normals_is_welded_closed() {
    // The unit cube as six groups, quads with one normal per face: tobj gives each group its own
    // vertices, and the welding makes the surface closed again.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cube.obj");
    let mut text = String::from("mtllib none.mtl\n");
    let (v, _) = cube();
    for p in &v {
        text += &format!("v {} {} {}\n", p.x, p.y, p.z);
    }
    text += "vn 0 0 -1\nvn 0 0 1\nvn 0 -1 0\nvn 0 1 0\nvn -1 0 0\nvn 1 0 0\n";
    let quads = [
        [1, 4, 3, 2],
        [5, 6, 7, 8],
        [1, 2, 6, 5],
        [4, 8, 7, 3],
        [1, 5, 8, 4],
        [2, 3, 7, 6],
    ];
    for (n, q) in quads.iter().enumerate() {
        text += &format!("g face{n}\nusemtl m{n}\nf");
        for i in q {
            text += &format!(" {i}//{}", n + 1);
        }
        text += "\n";
    }
    std::fs::write(&path, text).unwrap();
    let mesh = Mesh::load(&path).unwrap();
    assert_eq!((mesh.vertices().len(), mesh.triangles().len()), (8, 12));
    assert!((mesh.volume() - 1.0).abs() < 1e-15 && (mesh.area() - 6.0).abs() < 1e-15);
    assert_eq!(mesh.bounds(), (DVec3::ZERO, DVec3::ONE));
}

/// The error of a mesh that must be refused, and its message.
fn refused(vertices: Vec<DVec3>, triangles: Vec<[usize; 3]>) -> (MeshError, String) {
    let e = Mesh::new(vertices, triangles).unwrap_err();
    let message = e.to_string();
    (e, message)
}

#[test]
fn bad_meshes_are_refused_with_their_reason() {
    let (v, t) = cube();
    // Open: a cube without its top.
    let open: Vec<[usize; 3]> = t
        .iter()
        .copied()
        .filter(|&f| f != [4, 5, 6] && f != [4, 6, 7])
        .collect();
    let (e, m) = refused(v.clone(), open);
    assert!(matches!(e, MeshError::OpenEdge { .. }), "{m}");
    assert!(
        m.contains("not closed") && m.contains("belongs to triangle"),
        "{m}"
    );
    // Flipped: one triangle's winding reversed is named.
    let mut flipped = t.clone();
    flipped[7].swap(1, 2);
    let (e, m) = refused(v.clone(), flipped);
    assert!(
        matches!(
            e,
            MeshError::Flipped {
                triangle: 7,
                flipped: 1,
                component: 12,
                ..
            }
        ),
        "{m}"
    );
    assert!(
        m.contains("triangle 7 is wound against its neighbours"),
        "{m}"
    );
    // Inward: every triangle reversed.
    let inward: Vec<[usize; 3]> = t.iter().map(|&[a, b, c]| [a, c, b]).collect();
    let (e, m) = refused(v.clone(), inward);
    assert!(
        matches!(e, MeshError::Inward { volume, triangle: 0 } if (volume + 1.0).abs() < 1e-15),
        "{m}"
    );
    assert!(
        m.contains("the normals point inward; reverse the winding"),
        "{m}"
    );
    // A second, separate cube wound inside out beside an outward one: its part is named, although the
    // total volume (1 - 1/8) is positive.
    let mut v2 = v.clone();
    v2.extend(v.iter().map(|p| 0.5 * *p + DVec3::splat(3.0)));
    let mut t2 = t.clone();
    t2.extend(t.iter().map(|&[a, b, c]| [a + 8, c + 8, b + 8]));
    let (e, m) = refused(v2, t2);
    assert!(
        matches!(e, MeshError::Inward { volume, triangle: 12 } if (volume + 0.125).abs() < 1e-14),
        "{m}"
    );
    // A NaN vertex, by index.
    let mut nan = v.clone();
    nan[5].y = f64::NAN;
    let (e, m) = refused(nan, t.clone());
    assert!(
        matches!(e, MeshError::NonFiniteVertex { index: 5, .. }),
        "{m}"
    );
    assert!(m.contains("vertex 5 is not finite"), "{m}");
    // An index out of range.
    let mut out = t.clone();
    out[3][1] = 8;
    let (_, m) = refused(v.clone(), out);
    assert_eq!(m, "triangle 3 uses vertex 8, but the mesh has 8 vertices");
    // Degenerate: a vertex used twice, or collapsed onto another.
    let mut twice = t.clone();
    twice[2] = [4, 4, 6];
    let (e, m) = refused(v.clone(), twice);
    assert!(
        matches!(e, MeshError::Degenerate { triangle: 2, .. }),
        "{m}"
    );
    let mut collapsed = v.clone();
    collapsed[6] = collapsed[5] + DVec3::splat(1e-13);
    let (e, _) = refused(collapsed, t.clone());
    assert!(matches!(e, MeshError::Degenerate { .. }));
    // Non-manifold: two cubes sharing an edge (four triangles on it).
    let mut v2 = v.clone();
    v2.extend(v.iter().map(|p| *p + DVec3::new(1.0, 1.0, 0.0)));
    let mut t2 = t.clone();
    t2.extend(t.iter().map(|f| f.map(|k| k + 8)));
    // The second cube's vertices 8 + 0 = (1,1,0) and 8 + 4 = (1,1,1) are the first's 2 and 6.
    let remap = |k: usize| match k {
        8 => 2,
        12 => 6,
        k => k,
    };
    let t2: Vec<[usize; 3]> = t2.into_iter().map(|f| f.map(remap)).collect();
    let (e, m) = refused(v2, t2);
    assert!(
        matches!(e, MeshError::NonManifoldEdge { count: 4, .. }),
        "{m}"
    );
    // No triangles.
    assert!(matches!(
        refused(v.clone(), vec![]).0,
        MeshError::NoTriangles
    ));
}

#[test]
fn bad_files_are_refused_with_their_path() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.obj");
    let e = Mesh::load(&missing).unwrap_err();
    assert!(matches!(e, MeshError::Unreadable { .. }));
    assert!(e.to_string().contains("missing.obj"), "{e}");
    for (name, text, says) in [
        (
            "letters.obj",
            "v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n",
            "position parse error",
        ),
        (
            "index.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
            "face vertex index out of bounds",
        ),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let e = Mesh::load(&path).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, MeshError::Malformed { .. }), "{m}");
        assert!(m.contains(name) && m.contains(says), "{m}");
    }
    let path = dir.path().join("empty.obj");
    std::fs::write(&path, "# nothing\nv 0 0 0\n").unwrap();
    assert!(matches!(
        Mesh::load(&path).unwrap_err(),
        MeshError::NoTriangles
    ));
    // A too fine generated sphere is refused before anything is allocated.
    assert!(matches!(
        Mesh::icosphere(1.0, 10).unwrap_err(),
        MeshError::TooFine { subdivisions: 10 }
    ));
}

/// The ellipsoid's point at parameters (u, v).
fn ellipsoid_point(axes: DVec3, u: f64, v: f64) -> DVec3 {
    axes * DVec3::new(u.cos() * v.cos(), u.sin() * v.cos(), v.sin())
}

#[test]
fn ellipsoid_mean_curvature_against_its_parametric_surface() {
    // A sphere: 1/R everywhere.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    for _ in 0..100 {
        let x = 2.5 * unit(&mut rng);
        let h = ellipsoid_mean_curvature(DVec3::splat(2.5), x);
        assert!((h - 0.4).abs() < 1e-14, "{h}");
    }
    // An ellipsoid: H = (e G - 2 f F + g E) / (2 (E G - F^2)) from the fundamental forms of
    // r(u, v) = axes * (cos u cos v, sin u cos v, sin v), by central differences of r.
    let axes = DVec3::new(3.0, 2.0, 1.0);
    let step = 1e-4;
    for _ in 0..200 {
        let (u, v) = (rng.random_range(-PI..PI), rng.random_range(-1.4..1.4));
        let r = |du: f64, dv: f64| ellipsoid_point(axes, u + du * step, v + dv * step);
        let ru = (r(1.0, 0.0) - r(-1.0, 0.0)) / (2.0 * step);
        let rv = (r(0.0, 1.0) - r(0.0, -1.0)) / (2.0 * step);
        let ruu = (r(1.0, 0.0) - 2.0 * r(0.0, 0.0) + r(-1.0, 0.0)) / (step * step);
        let rvv = (r(0.0, 1.0) - 2.0 * r(0.0, 0.0) + r(0.0, -1.0)) / (step * step);
        let ruv = (r(1.0, 1.0) - r(1.0, -1.0) - r(-1.0, 1.0) + r(-1.0, -1.0)) / (4.0 * step * step);
        let mut n = ru.cross(rv).normalize();
        if n.dot(r(0.0, 0.0)) < 0.0 {
            n = -n; // outward
        }
        let (e1, f1, g1) = (ru.dot(ru), ru.dot(rv), rv.dot(rv));
        let (e2, f2, g2) = (-ruu.dot(n), -ruv.dot(n), -rvv.dot(n));
        let fd = (e2 * g1 - 2.0 * f2 * f1 + g2 * e1) / (2.0 * (e1 * g1 - f1 * f1));
        let exact = ellipsoid_mean_curvature(axes, r(0.0, 0.0));
        assert!(
            (fd - exact).abs() < 1e-5 * exact,
            "u {u} v {v}: {fd} against {exact}"
        );
    }
}

/// The torus's point at angles (u about the axis, v about the tube from the outer equator).
fn torus_point(major: f64, minor: f64, u: f64, v: f64) -> DVec3 {
    let rho = major + minor * v.cos();
    DVec3::new(rho * u.cos(), rho * u.sin(), minor * v.sin())
}

/// The torus's implicit function `F = (sqrt(x^2 + y^2) - R)^2 + z^2 - r^2`: negative inside, zero on
/// the surface, its gradient outward.
fn torus_implicit(major: f64, minor: f64, x: DVec3) -> f64 {
    (x.truncate().length() - major).powi(2) + x.z * x.z - minor * minor
}

/// Generated tori are valid meshes (Mesh::new's validation: closed, manifold, outward), and their
/// area and volume approach `4 pi^2 R r` and `2 pi^2 R r^2` as h^2: each doubling of the grid divides
/// the error by about 4. Bad radii and grids are refused.
#[test]
fn torus_is_valid_and_its_area_and_volume_converge_as_h_squared() {
    let (major, minor) = (2.0, 0.8);
    let area = 4.0 * PI * PI * major * minor;
    let volume = 2.0 * PI * PI * major * minor * minor;
    let mut previous: Option<(f64, f64)> = None;
    for n in [16usize, 32, 64, 128, 256] {
        let mesh = Mesh::torus(major, minor, 2 * n, n).unwrap();
        assert_eq!(mesh.triangles().len(), 4 * n * n);
        let errors = (area - mesh.area(), volume - mesh.volume());
        println!(
            "torus {} x {n}: area error {:.3e}, volume error {:.3e}",
            2 * n,
            errors.0,
            errors.1
        );
        // Inscribed in the tube's circles: less area and volume than the torus.
        assert!(errors.0 > 0.0 && errors.1 > 0.0, "{errors:?}");
        if let Some(p) = previous {
            let ratios = (p.0 / errors.0, p.1 / errors.1);
            assert!((3.8..4.2).contains(&ratios.0), "{ratios:?}");
            assert!((3.8..4.2).contains(&ratios.1), "{ratios:?}");
        }
        previous = Some(errors);
    }
    assert!(previous.unwrap().0 < 1e-3 * area);
    for (major, minor, around, across) in [
        (1.0, 1.0, 8, 8),
        (1.0, 0.0, 8, 8),
        (1.0, -0.5, 8, 8),
        (f64::INFINITY, 0.5, 8, 8),
        (f64::NAN, 0.5, 8, 8),
        (1.0, f64::NAN, 8, 8),
        (1.0, 0.5, 2, 8),
        (1.0, 0.5, 8, 2),
        (1.0, 0.5, 1 << 20, 1 << 20),
        (1.0, 0.5, usize::MAX, usize::MAX),
    ] {
        let e = Mesh::torus(major, minor, around, across).unwrap_err();
        assert!(matches!(e, MeshError::BadTorus { .. }), "{e}");
        assert!(e.to_string().contains("0 < minor < major"), "{e}");
    }
}

/// The torus's closed form against Goldman's mean curvature of the implicit surface `F = 0`,
/// `H = (|grad F|^2 tr Hess F - grad F^T Hess F grad F) / (2 |grad F|^3)`, with the gradient and the
/// Hessian of `F` by central differences (an evaluation independent of the principal curvatures), at
/// random points of two tori, one with `R < 2r` (its curvature takes both signs); and both closed
/// forms give the sphere's 1/R (the ellipsoid with equal axes, the torus with `R = 0`).
#[test]
fn torus_mean_curvature_against_goldman_by_finite_differences() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    let step = 1e-4;
    for (major, minor) in [(2.0, 0.8), (2.5, 1.75)] {
        let (mut negative, mut positive) = (0, 0);
        for _ in 0..200 {
            let (u, v) = (rng.random_range(-PI..PI), rng.random_range(-PI..PI));
            let x = torus_point(major, minor, u, v);
            let f = |d: DVec3| torus_implicit(major, minor, x + step * d);
            let axes = [DVec3::X, DVec3::Y, DVec3::Z];
            let grad = DVec3::from_array(axes.map(|e| (f(e) - f(-e)) / (2.0 * step)));
            let mut hess = [[0.0; 3]; 3];
            for a in 0..3 {
                for b in 0..3 {
                    let (ea, eb) = (axes[a], axes[b]);
                    hess[a][b] =
                        (f(ea + eb) - f(ea - eb) - f(eb - ea) + f(-ea - eb)) / (4.0 * step * step);
                }
            }
            let g = grad.to_array();
            let trace = hess[0][0] + hess[1][1] + hess[2][2];
            let ghg: f64 = (0..3)
                .flat_map(|a| (0..3).map(move |b| (a, b)))
                .map(|(a, b)| g[a] * hess[a][b] * g[b])
                .sum();
            let g2 = grad.length_squared();
            let goldman = (g2 * trace - ghg) / (2.0 * g2 * g2.sqrt());
            let exact = torus_mean_curvature(major, minor, x);
            // The closed form through v as in its doc comment.
            let through_v =
                (major + 2.0 * minor * v.cos()) / (2.0 * minor * (major + minor * v.cos()));
            assert!((exact - through_v).abs() < 1e-12, "{exact} vs {through_v}");
            assert!(
                (goldman - exact).abs() < 1e-6 / minor,
                "R {major} r {minor} u {u} v {v}: {goldman} against {exact}"
            );
            negative += usize::from(exact < 0.0);
            positive += usize::from(exact > 0.0);
        }
        if major < 2.0 * minor {
            assert!(negative > 10 && positive > 10, "{negative} {positive}");
        } else {
            assert_eq!(negative, 0);
        }
    }
    // The sphere limits: 1/R.
    for _ in 0..100 {
        let x = 1.6 * unit(&mut rng);
        assert!((torus_mean_curvature(0.0, 1.6, x) - 1.0 / 1.6).abs() < 1e-12);
        assert!((ellipsoid_mean_curvature(DVec3::splat(1.6), x) - 1.0 / 1.6).abs() < 1e-12);
    }
}

/// The surface points of the mesh's points: on the analytic surface (F = 0 to rounding), with the
/// sphere's curvature 1/R where the axes are equal; the torus's the nearest point (`x - p` along the
/// outward normal, `grad F` at `p`, at the distance `| |x - c| - r |`); and for the points where rays
/// meet the meshes, within the meshes' sagitta of the hit point. `None` where there is no direction.
#[test]
fn surface_points_lie_on_the_analytic_surfaces() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
    let axes = DVec3::new(3.0, 2.0, 1.2);
    for _ in 0..200 {
        let x = rng.random_range(0.2..4.0) * unit(&mut rng);
        let p = ellipsoid_surface_point(axes, x).unwrap();
        assert!(((p * p / (axes * axes)).element_sum() - 1.0).abs() < 1e-14);
        assert!(p.normalize().dot(x.normalize()) > 1.0 - 1e-14);
        let q = ellipsoid_surface_point(DVec3::splat(1.5), x).unwrap();
        assert!((q.length() - 1.5).abs() < 1e-14);
        assert!((ellipsoid_mean_curvature(DVec3::splat(1.5), q) - 1.0 / 1.5).abs() < 1e-14);
    }
    let (major, minor) = (2.5, 1.75);
    for _ in 0..200 {
        let x = rng.random_range(0.5..4.0) * unit(&mut rng);
        let p = torus_surface_point(major, minor, x).unwrap();
        assert!(torus_implicit(major, minor, p).abs() < 1e-13);
        let c = DVec3::new(x.x, x.y, 0.0).normalize() * major;
        let distance = ((x - c).length() - minor).abs();
        assert!(((x - p).length() - distance).abs() < 1e-13);
        let normal = (p - c).normalize();
        assert!((x - p).cross(normal).length() < 1e-12);
    }
    assert!(ellipsoid_surface_point(axes, DVec3::ZERO).is_none());
    assert!(torus_surface_point(major, minor, DVec3::new(0.0, 0.0, 1.0)).is_none());
    assert!(torus_surface_point(major, minor, DVec3::new(major, 0.0, 0.0)).is_none());
    assert!(torus_surface_point(major, minor, DVec3::NAN).is_none());
    // Rays onto the meshes: the hit points lie within a sagitta of the surface, h^2 / (8 r) for the
    // longest edge h (the tube's curvature 1/r bounds both principal curvatures' magnitudes here).
    let torus = Mesh::torus(major, minor, 96, 48).unwrap();
    let ellipsoid = Mesh::ellipsoid(axes, 5).unwrap();
    let longest = |m: &Mesh| {
        m.triangles()
            .iter()
            .flat_map(|t| {
                (0..3).map(move |k| (m.vertices()[t[k]] - m.vertices()[t[(k + 1) % 3]]).length())
            })
            .fold(0.0, f64::max)
    };
    let (h_torus, h_ellipsoid) = (longest(&torus), longest(&ellipsoid));
    let mut hits = 0;
    for _ in 0..500 {
        let w = unit(&mut rng);
        let start = -10.0 * w + rng.random_range(-2.0..2.0) * unit(&mut rng);
        if let Some(hit) = torus.intersect(start, w, 0.0, f64::INFINITY) {
            let p = torus_surface_point(major, minor, hit.point).unwrap();
            assert!((p - hit.point).length() <= h_torus * h_torus / (8.0 * minor) * 1.01);
            hits += 1;
        }
        if let Some(hit) = ellipsoid.intersect(start, w, 0.0, f64::INFINITY) {
            let p = ellipsoid_surface_point(axes, hit.point).unwrap();
            // The radial offset over the smallest radius of curvature (c^2 / a here) bounds the sagitta.
            let r_min = 1.2 * 1.2 / 3.0;
            assert!((p - hit.point).length() <= h_ellipsoid * h_ellipsoid / (8.0 * r_min) * 3.0);
        }
    }
    assert!(hits > 100, "{hits}");
}
