//! Analytic test shapes: the subdivided icosahedron on the unit sphere, a torus's grid, the exact mean
//! curvature of an ellipsoid and of a torus, and the points of those surfaces nearest a point of their
//! meshes (to read the exact curvature at a point where a ray met the mesh).

use glam::DVec3;
use std::collections::HashMap;

/// The vertices (on the unit sphere) and outward-wound triangles of an icosahedron subdivided
/// `subdivisions` times: each triangle split in four at its edges' midpoints, the new vertices
/// projected on the sphere. `20 * 4^subdivisions` triangles.
pub(super) fn unit_icosphere(subdivisions: u32) -> (Vec<DVec3>, Vec<[usize; 3]>) {
    let p = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices: Vec<DVec3> = [
        (-1.0, p, 0.0),
        (1.0, p, 0.0),
        (-1.0, -p, 0.0),
        (1.0, -p, 0.0),
        (0.0, -1.0, p),
        (0.0, 1.0, p),
        (0.0, -1.0, -p),
        (0.0, 1.0, -p),
        (p, 0.0, -1.0),
        (p, 0.0, 1.0),
        (-p, 0.0, -1.0),
        (-p, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut triangles: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdivisions {
        let mut midpoints: HashMap<(usize, usize), usize> = HashMap::new();
        let mut midpoint = |a: usize, b: usize, vertices: &mut Vec<DVec3>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                vertices.push((0.5 * (vertices[a] + vertices[b])).normalize());
                vertices.len() - 1
            })
        };
        let mut next = Vec::with_capacity(4 * triangles.len());
        for &[a, b, c] in &triangles {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    (vertices, triangles)
}

/// The mean curvature of the ellipsoid `x^2/a^2 + y^2/b^2 + z^2/c^2 = 1` at its point `x` (which must
/// lie on the surface; not checked), positive for the outward normal (`1/R` on a sphere of radius `R`),
/// in mm^-1 for semi-axes in mm.
///
/// The closed form is `H = h^3 (a^2 + b^2 + c^2 - x^2 - y^2 - z^2) / (2 a^2 b^2 c^2)` with
/// `h = 1 / sqrt(x^2/a^4 + y^2/b^4 + z^2/c^4)` the distance from the centre to the tangent plane at
/// `x`: the mean curvature of an implicit surface `F = 0`,
/// `H = (|grad F|^2 tr Hess F - grad F^T Hess F grad F) / (2 |grad F|^3)` (R. Goldman, "Curvature
/// formulas for implicit curves and surfaces", Computer Aided Geometric Design 22 (2005) 632-658),
/// evaluated for `F = x^2/a^2 + y^2/b^2 + z^2/c^2 - 1` and simplified with `F = 0`. The Gaussian
/// curvature of the same surface is `h^4 / (a^2 b^2 c^2)`.
pub fn ellipsoid_mean_curvature(semi_axes: DVec3, x: DVec3) -> f64 {
    let a2 = semi_axes * semi_axes;
    let h = 1.0 / (x * x / (a2 * a2)).element_sum().sqrt();
    h.powi(3) * (a2.element_sum() - x.length_squared()) / (2.0 * a2.element_product())
}

/// The vertices and outward-wound triangles of a torus about the z axis through the origin: major
/// radius `major` (centre of the tube to the axis), minor radius `minor` (the tube's), a grid of
/// `around` steps of the angle `u` about the axis by `across` steps of the angle `v` about the tube
/// (from the outer equator), each cell two triangles; the vertices
/// `((R + r cos v) cos u, (R + r cos v) sin u, r sin v)` lie on the torus.
pub(super) fn torus_grid(
    major: f64,
    minor: f64,
    around: usize,
    across: usize,
) -> (Vec<DVec3>, Vec<[usize; 3]>) {
    let tau = std::f64::consts::TAU;
    let mut vertices = Vec::with_capacity(around * across);
    for i in 0..around {
        let (su, cu) = (tau * i as f64 / around as f64).sin_cos();
        for j in 0..across {
            let (sv, cv) = (tau * j as f64 / across as f64).sin_cos();
            let rho = major + minor * cv;
            vertices.push(DVec3::new(rho * cu, rho * su, minor * sv));
        }
    }
    let index = |i: usize, j: usize| (i % around) * across + j % across;
    let mut triangles = Vec::with_capacity(2 * around * across);
    for i in 0..around {
        for j in 0..across {
            let (a, b, c, d) = (
                index(i, j),
                index(i + 1, j),
                index(i + 1, j + 1),
                index(i, j + 1),
            );
            // Counter-clockwise seen from outside: along +u then +v is the outward normal's turn.
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    (vertices, triangles)
}

/// The mean curvature of the torus about the z axis through the origin (major radius `major`, minor
/// radius `minor`) at its point `x` (which must lie on the surface; not checked), positive for the
/// outward normal as [`ellipsoid_mean_curvature`] (`1/R` on a sphere), in mm^-1 for radii in mm.
///
/// With `v` the angle about the tube from the outer equator, the principal curvatures are `1/r`
/// (around the tube) and `cos v / (R + r cos v)` (around the axis), so
/// `H = (R + 2 r cos v) / (2 r (R + r cos v))`; with `rho = R + r cos v` the point's distance from
/// the axis, `H = (2 rho - R) / (2 r rho)`: `(R + 2r) / (2r (R + r))` on the outer equator,
/// `(R - 2r) / (2r (R - r))` on the inner one (negative when `R < 2r`), zero on the circles
/// `rho = R/2`. For `R = 0` (the tube about a point) it is the sphere's `1/r`.
pub fn torus_mean_curvature(major: f64, minor: f64, x: DVec3) -> f64 {
    let rho = x.truncate().length();
    (2.0 * rho - major) / (2.0 * minor * rho)
}

/// The point of the ellipsoid `x^2/a^2 + y^2/b^2 + z^2/c^2 = 1` on the ray from its centre through
/// `x`: `x` scaled by `1 / sqrt(x^2/a^2 + y^2/b^2 + z^2/c^2)`. For a point of an inscribed mesh
/// (within the sagitta of the surface) it is the surface point under it, to the order of the sagitta.
/// `None` at the centre, where the ray has no direction, or for non-finite input.
pub fn ellipsoid_surface_point(semi_axes: DVec3, x: DVec3) -> Option<DVec3> {
    let s = (x * x / (semi_axes * semi_axes)).element_sum().sqrt();
    let p = x / s;
    (s > 0.0 && p.is_finite()).then_some(p)
}

/// The point of the torus about the z axis (major radius `major`, minor radius `minor`) nearest `x`:
/// the nearest point `c` of the tube's centre circle (radius `R` in the plane `z = 0`, in the
/// direction of `x` about the axis), then `c + r (x - c) / |x - c|`. `None` where it is not unique:
/// on the axis (every point of the circle is as near) or on the centre circle itself, and for
/// non-finite input.
pub fn torus_surface_point(major: f64, minor: f64, x: DVec3) -> Option<DVec3> {
    let rho = x.truncate().length();
    if !x.is_finite() || rho == 0.0 {
        return None;
    }
    let c = DVec3::new(major * x.x / rho, major * x.y / rho, 0.0);
    let d = x - c;
    let l = d.length();
    let p = c + minor * d / l;
    (l > 0.0 && p.is_finite()).then_some(p)
}
