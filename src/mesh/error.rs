//! Why a mesh was refused: each variant names the problem and where it is.

use std::path::PathBuf;

/// A mesh that cannot be read, or that is not a closed, consistently and outward oriented triangle
/// mesh without degenerate triangles.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The OBJ file is missing or cannot be read.
    #[error("cannot read the mesh {}: {source}", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid Wavefront OBJ file.
    #[error("malformed OBJ file {}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// tobj's message.
        message: String,
    },
    /// The mesh has no triangles.
    #[error("the mesh has no triangles")]
    NoTriangles,
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {index} is not finite: {value:?}")]
    NonFiniteVertex {
        /// The vertex's index (from 0).
        index: usize,
        /// Its coordinates.
        value: [f64; 3],
    },
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} uses vertex {index}, but the mesh has {vertices} vertices")]
    IndexOutOfRange {
        /// The triangle's index (from 0).
        triangle: usize,
        /// The index it uses.
        index: usize,
        /// How many vertices there are.
        vertices: usize,
    },
    /// A triangle has zero (or, against the mesh's size, negligible) area, or uses a vertex twice.
    #[error(
        "triangle {triangle} is degenerate: area {area:.3e} mm^2, below {threshold:.3e} mm^2 \
         (1e-12 times the squared diagonal of the mesh's bounding box)"
    )]
    Degenerate {
        /// The triangle's index (from 0).
        triangle: usize,
        /// Its area.
        area: f64,
        /// The smallest area accepted.
        threshold: f64,
    },
    /// An edge belongs to one triangle only: the surface has a hole.
    #[error(
        "the mesh is not closed: the edge between vertices {} and {} belongs to triangle {triangle} only",
        edge[0],
        edge[1]
    )]
    OpenEdge {
        /// The edge's vertices.
        edge: [usize; 2],
        /// The one triangle using it.
        triangle: usize,
    },
    /// An edge belongs to more than two triangles.
    #[error(
        "the mesh is not a manifold: the edge between vertices {} and {} belongs to {count} triangles",
        edge[0],
        edge[1]
    )]
    NonManifoldEdge {
        /// The edge's vertices.
        edge: [usize; 2],
        /// How many triangles use it.
        count: usize,
    },
    /// Two triangles run along a shared edge in the same direction: one of them is wound the wrong way.
    #[error(
        "inconsistent orientation: triangle {triangle} is wound against its neighbours ({flipped} \
         triangle(s) of {component} in its part of the mesh); the edge between vertices {} and {} \
         runs the same way in two triangles",
        edge[0],
        edge[1]
    )]
    Flipped {
        /// The first triangle of the smaller set of consistently wound triangles.
        triangle: usize,
        /// How many triangles that set has.
        flipped: usize,
        /// How many triangles the connected part of the mesh has.
        component: usize,
        /// An edge used twice in the same direction.
        edge: [usize; 2],
    },
    /// The surface cannot be oriented (like a Moebius band or a Klein bottle).
    #[error(
        "the mesh cannot be oriented consistently: going round its triangles reaches triangle \
         {triangle} with both windings"
    )]
    NonOrientable {
        /// Where the contradiction was found.
        triangle: usize,
    },
    /// A connected part of the mesh encloses a negative volume: it is wound inside out.
    #[error(
        "the normals point inward; reverse the winding (the part of the mesh with triangle {triangle} \
         encloses {volume} mm^3)"
    )]
    Inward {
        /// The signed volume of that part.
        volume: f64,
        /// The first triangle of that part.
        triangle: usize,
    },
    /// A generated sphere or ellipsoid asked for more subdivisions than the generators make.
    #[error("{subdivisions} subdivisions asked for; at most 9 (5.2 million triangles)")]
    TooFine {
        /// The subdivisions asked for.
        subdivisions: u32,
    },
    /// A generated torus with radii or a grid it cannot have.
    #[error(
        "no torus of major radius {major} mm, minor radius {minor} mm on a grid of {around} x {across}: \
         the radii must satisfy 0 < minor < major (finite), the grid at least 3 x 3 and at most \
         5242880 triangles (2 around across)"
    )]
    BadTorus {
        /// The major radius asked for (mm).
        major: f64,
        /// The minor radius asked for (mm).
        minor: f64,
        /// The steps about the axis asked for.
        around: usize,
        /// The steps about the tube asked for.
        across: usize,
    },
}
