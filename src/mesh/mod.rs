//! Closed triangle meshes: read from Wavefront OBJ, validated, and queried by rays through a bounding
//! volume hierarchy (docs/meshes.md).
//!
//! A [`Mesh`] is a closed, two-manifold, consistently and outward wound triangle mesh in f64, lengths
//! in mm: every edge is shared by exactly two triangles that run along it in opposite directions, the
//! triangles are wound counter-clockwise seen from outside (so the enclosed volume is positive), and no
//! triangle is degenerate. [`Mesh::new`] and [`Mesh::load`] refuse anything else with a [`MeshError`]
//! naming the problem and where it is.
//!
//! ```
//! use glam::DVec3;
//! use sssfit::mesh::Mesh;
//! let sphere = Mesh::icosphere(1.0, 3)?;
//! let hit = sphere.intersect(DVec3::new(0.0, 0.0, -5.0), DVec3::Z, 0.0, f64::INFINITY).unwrap();
//! assert!(hit.entering && (hit.t - 4.0).abs() < 0.01);
//! assert!(sphere.contains(DVec3::ZERO) && !sphere.contains(DVec3::splat(2.0)));
//! # Ok::<(), sssfit::mesh::MeshError>(())
//! ```

mod bvh;
mod error;
mod obj;
mod shapes;
mod topology;
mod triangle;

pub use error::MeshError;
pub use shapes::{
    ellipsoid_mean_curvature, ellipsoid_surface_point, torus_mean_curvature, torus_surface_point,
};

use glam::DVec3;
use std::path::Path;

/// Below this area, relative to the squared diagonal of the mesh's bounding box, a triangle is
/// degenerate. Its normal is a cross product of edges of size up to the diagonal `L`, computed with an
/// absolute rounding error of about `1e-16 L^2`; at an area of `1e-12 L^2` that is a relative error of
/// about 1e-4 in the normal, and below it the normal (and the triangle's plane) is no longer known.
const DEGENERATE_AREA: f64 = 1e-12;

/// The bounding boxes of the hierarchy are padded by this fraction of the mesh's diagonal: they only
/// cull, so padding never changes an answer, and it keeps the rounding of the slab test (relative
/// 1e-16 of the distances involved) from culling a triangle that lies on a box's face, for ray origins
/// up to about a million mesh sizes away.
const BOX_PAD: f64 = 1e-9;

/// The most triangles [`Mesh::torus`] makes (as many as 9 subdivisions of the icosphere make, 5.2
/// million): a bound on the memory a generated shape may ask for.
pub const TORUS_MAX_TRIANGLES: usize = 20 * (1 << 18);

/// Directions of the rays of the inside test, tried in turn until one crosses no edge or vertex
/// exactly: unit vectors of no simple relation to the axes or to one another.
const INSIDE_RAYS: [[f64; 3]; 4] = [
    [0.5773502691896258, 0.5773502691896258, 0.5773502691896258],
    [0.2672612419124244, -0.5345224838248488, 0.8017837257372732],
    [-0.7071067811865475, 0.1414213562373095, -0.6928203230275509],
    [0.3162277660168379, 0.9486832980505138, 0.0],
];

/// A closed triangle mesh with its face normals and areas and its hierarchy for ray queries.
#[derive(Debug, Clone)]
pub struct Mesh {
    vertices: Vec<DVec3>,
    triangles: Vec<[usize; 3]>,
    normals: Vec<DVec3>,
    areas: Vec<f64>,
    bounds: (DVec3, DVec3),
    area: f64,
    volume: f64,
    bvh: bvh::Bvh,
}

/// The nearest crossing of a ray with the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The ray parameter: the point is `origin + t * direction`.
    pub t: f64,
    /// The point, `origin + t * direction`.
    pub point: DVec3,
    /// The unit outward normal of the triangle hit.
    pub normal: DVec3,
    /// The index of the triangle hit.
    pub triangle: usize,
    /// Whether the ray enters the object there (`direction . normal < 0`) rather than leaves it.
    pub entering: bool,
}

impl Mesh {
    /// The mesh of `vertices` (mm) and `triangles` (indices into `vertices`, counter-clockwise seen
    /// from outside), validated: finite vertices, indices in range, no degenerate triangle, closed,
    /// two-manifold, consistently wound, and outward (every connected part encloses a positive volume).
    pub fn new(vertices: Vec<DVec3>, triangles: Vec<[usize; 3]>) -> Result<Mesh, MeshError> {
        topology::check_vertices(&vertices)?;
        topology::check_indices(vertices.len(), &triangles)?;
        let bounds = vertices.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), &v| (lo.min(v), hi.max(v)),
        );
        let diagonal = (bounds.1 - bounds.0).length();
        let threshold = DEGENERATE_AREA * diagonal * diagonal;
        let mut normals = Vec::with_capacity(triangles.len());
        let mut areas = Vec::with_capacity(triangles.len());
        for (i, t) in triangles.iter().enumerate() {
            let [a, b, c] = t.map(|k| vertices[k]);
            let cross = (b - a).cross(c - a);
            let area = 0.5 * cross.length();
            // An area that overflowed to NaN or infinity (coordinates near f64::MAX) is refused too.
            if !area.is_finite() || area <= threshold {
                return Err(MeshError::Degenerate {
                    triangle: i,
                    area,
                    threshold,
                });
            }
            normals.push(cross / (2.0 * area));
            areas.push(area);
        }
        let parts = topology::check_edges(&triangles)?;
        // The divergence theorem: each triangle with the origin spans a signed tetrahedron. Each
        // connected part must enclose a positive volume: an inward part is refused even beside a
        // larger outward one (so a hollow object, a shell inside a shell, is refused too).
        let tetrahedron = |t: &[usize; 3]| vertices[t[0]].dot(vertices[t[1]].cross(vertices[t[2]]));
        let mut volume = 0.0;
        for part in &parts {
            let v = part
                .iter()
                .map(|&i| tetrahedron(&triangles[i]))
                .sum::<f64>()
                / 6.0;
            if v.is_nan() || v <= 0.0 {
                let triangle = part.iter().copied().min().unwrap_or(0);
                return Err(MeshError::Inward {
                    volume: v,
                    triangle,
                });
            }
            volume += v;
        }
        let boxes: Vec<(DVec3, DVec3)> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|k| vertices[k]);
                (a.min(b).min(c), a.max(b).max(c))
            })
            .collect();
        let bvh = bvh::Bvh::build(&boxes, BOX_PAD * diagonal);
        let area = areas.iter().sum();
        Ok(Mesh {
            vertices,
            triangles,
            normals,
            areas,
            bounds,
            area,
            volume,
            bvh,
        })
    }

    /// The mesh of a Wavefront OBJ file (lengths in mm): its faces triangulated, all its objects and
    /// groups merged, bitwise equal positions welded into one vertex, then validated as by
    /// [`Mesh::new`]. Materials, normals and texture coordinates are ignored: the face normals are
    /// computed from the winding.
    pub fn load(path: &Path) -> Result<Mesh, MeshError> {
        let (vertices, triangles) = obj::read(path)?;
        Mesh::new(vertices, triangles)
    }

    /// Write the mesh as a Wavefront OBJ file (atomically: the file is whole or untouched). Read back by
    /// [`Mesh::load`], it gives the same triangles with the same coordinates.
    pub fn write_obj(&self, path: &Path) -> Result<(), crate::io::WriteError> {
        crate::io::write_bytes_atomic(path, obj::text(&self.vertices, &self.triangles).as_bytes())
    }

    /// A sphere of `radius` (mm) about the origin: an icosahedron subdivided `subdivisions` times
    /// (`20 * 4^subdivisions` triangles, at most 9 subdivisions), every vertex on the sphere.
    pub fn icosphere(radius: f64, subdivisions: u32) -> Result<Mesh, MeshError> {
        Mesh::ellipsoid(DVec3::splat(radius), subdivisions)
    }

    /// An ellipsoid of `semi_axes` (mm, along x, y, z) about the origin: the icosphere of
    /// [`Mesh::icosphere`] on the unit sphere, scaled along each axis. Its vertices lie on the
    /// ellipsoid.
    pub fn ellipsoid(semi_axes: DVec3, subdivisions: u32) -> Result<Mesh, MeshError> {
        if subdivisions > 9 {
            return Err(MeshError::TooFine { subdivisions });
        }
        let (unit, triangles) = shapes::unit_icosphere(subdivisions);
        Mesh::new(unit.into_iter().map(|v| v * semi_axes).collect(), triangles)
    }

    /// A torus about the z axis through the origin, of major radius `major` (mm, the tube's centre to
    /// the axis) and minor radius `minor` (mm, the tube's), `0 < minor < major`: a grid of `around`
    /// steps about the axis by `across` steps about the tube (each at least 3), two triangles per
    /// cell (`2 around across` triangles, at most [`TORUS_MAX_TRIANGLES`]), every vertex on the torus.
    /// Its area and volume approach `4 pi^2 R r` and `2 pi^2 R r^2` as the grid is refined; its mean
    /// curvature takes both signs when `R < 2r` ([`torus_mean_curvature`]).
    pub fn torus(major: f64, minor: f64, around: usize, across: usize) -> Result<Mesh, MeshError> {
        let triangles = around.checked_mul(across).and_then(|n| n.checked_mul(2));
        let radii = major.is_finite() && minor > 0.0 && minor < major;
        let grid =
            around >= 3 && across >= 3 && triangles.is_some_and(|n| n <= TORUS_MAX_TRIANGLES);
        if !radii || !grid {
            return Err(MeshError::BadTorus {
                major,
                minor,
                around,
                across,
            });
        }
        let (vertices, triangles) = shapes::torus_grid(major, minor, around, across);
        Mesh::new(vertices, triangles)
    }

    /// The vertices (mm).
    pub fn vertices(&self) -> &[DVec3] {
        &self.vertices
    }

    /// The triangles, as indices into [`Mesh::vertices`], counter-clockwise seen from outside.
    pub fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// The unit outward normal of every triangle.
    pub fn normals(&self) -> &[DVec3] {
        &self.normals
    }

    /// The area of every triangle (mm^2).
    pub fn areas(&self) -> &[f64] {
        &self.areas
    }

    /// The bounding box, `(min, max)` (mm).
    pub fn bounds(&self) -> (DVec3, DVec3) {
        self.bounds
    }

    /// The surface area (mm^2).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// The enclosed volume (mm^3), positive.
    pub fn volume(&self) -> f64 {
        self.volume
    }

    /// The corners of triangle `i`.
    fn corners(&self, i: usize) -> [DVec3; 3] {
        self.triangles[i].map(|k| self.vertices[k])
    }

    /// The nearest crossing of the ray `origin + t * direction` with the surface for `t` in the open
    /// interval `(t_min, t_max)`, from either side. `direction` need not be a unit vector; a zero or
    /// non-finite ray has no hit. Of two triangles hit at exactly the same `t` (the ray through their
    /// shared edge), the one of smaller index is given, so the answer does not depend on the
    /// hierarchy.
    pub fn intersect(
        &self,
        origin: DVec3,
        direction: DVec3,
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        if !origin.is_finite() || !direction.is_finite() || direction == DVec3::ZERO {
            return None;
        }
        let ray = triangle::ShearedRay::new(origin, direction);
        let mut best: Option<(f64, usize)> = None;
        self.bvh
            .traverse(origin, direction, t_min, t_max, |i, bound| {
                if let Some(hit) = ray.hit(self.corners(i), t_min, t_max) {
                    let better = best.is_none_or(|(t, j)| hit.t < t || (hit.t == t && i < j));
                    if better {
                        best = Some((hit.t, i));
                        return hit.t;
                    }
                }
                bound
            });
        best.map(|(t, triangle)| {
            let normal = self.normals[triangle];
            Hit {
                t,
                point: origin + t * direction,
                normal,
                triangle,
                entering: direction.dot(normal) < 0.0,
            }
        })
    }

    /// Whether `point` is inside the object: the parity of the surface's crossings by a ray from it.
    /// A ray that passes exactly through an edge or vertex (where the watertight test counts both
    /// triangles) is replaced by another direction, so the count is exact for any point off the
    /// surface; a point on the surface may be told either way. A non-finite point is outside.
    pub fn contains(&self, point: DVec3) -> bool {
        if !point.is_finite() {
            return false;
        }
        let mut inside = false;
        for d in INSIDE_RAYS {
            let direction = DVec3::from_array(d);
            let ray = triangle::ShearedRay::new(point, direction);
            let (mut crossings, mut on_edge) = (0usize, false);
            self.bvh
                .traverse(point, direction, 0.0, f64::INFINITY, |i, bound| {
                    if let Some(hit) = ray.hit(self.corners(i), 0.0, f64::INFINITY) {
                        crossings += 1;
                        on_edge |= hit.on_edge;
                    }
                    bound
                });
            inside = crossings % 2 == 1;
            if !on_edge {
                break;
            }
        }
        inside
    }

    /// The nearest crossing by testing every triangle, without the hierarchy: the reference for
    /// [`Mesh::intersect`] in the tests (same answer, same tie rule), and nothing else.
    #[doc(hidden)]
    pub fn intersect_brute_force(
        &self,
        origin: DVec3,
        direction: DVec3,
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, usize)> {
        let ray = triangle::ShearedRay::new(origin, direction);
        let mut best: Option<(f64, usize)> = None;
        for i in 0..self.triangles.len() {
            if let Some(hit) = ray.hit(self.corners(i), t_min, t_max)
                && best.is_none_or(|(t, _)| hit.t < t)
            {
                best = Some((hit.t, i));
            }
        }
        best
    }
}
