//! Analytic test shapes: the subdivided icosahedron on the unit sphere, and the exact mean curvature of
//! an ellipsoid.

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
