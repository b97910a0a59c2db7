//! Wavefront OBJ: read with `tobj` (triangulated, one index per vertex, every object and group merged),
//! written as plain `v` and `f` lines.

use super::error::MeshError;
use glam::DVec3;
use std::collections::HashMap;
use std::path::Path;

/// The vertices and triangles of an OBJ file. Positions that are bitwise equal are welded into one
/// vertex: tobj gives each object or group its own vertices, and splits a position used with several
/// normals or texture coordinates, so without welding a closed surface made of several groups (or
/// with flat normals) would look open. Only exact equality is welded: nearby but distinct positions
/// stay distinct (a tolerance would close real gaps).
pub(super) fn read(path: &Path) -> Result<(Vec<DVec3>, Vec<[usize; 3]>), MeshError> {
    let bytes = std::fs::read(path).map_err(|source| MeshError::Unreadable {
        path: path.to_path_buf(),
        source,
    })?;
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // Materials are not read: a mesh is its geometry.
    let (models, _materials) = tobj::load_obj_buf(&mut bytes.as_slice(), &options, |_| {
        Err(tobj::LoadError::GenericFailure)
    })
    .map_err(|e| MeshError::Malformed {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut vertices: Vec<DVec3> = Vec::new();
    let mut welded: HashMap<[u64; 3], usize> = HashMap::new();
    let mut triangles = Vec::new();
    for model in &models {
        let mesh = &model.mesh;
        let local: Vec<usize> = mesh
            .positions
            .chunks_exact(3)
            .map(|p| {
                // + 0.0 makes -0.0 into 0.0, so that the two zeros weld.
                let v = [p[0] + 0.0, p[1] + 0.0, p[2] + 0.0];
                *welded.entry(v.map(f64::to_bits)).or_insert_with(|| {
                    vertices.push(DVec3::from_array(v));
                    vertices.len() - 1
                })
            })
            .collect();
        for f in mesh.indices.chunks_exact(3) {
            let index = |i: u32| local.get(i as usize).copied().unwrap_or(usize::MAX);
            triangles.push([index(f[0]), index(f[1]), index(f[2])]);
        }
    }
    Ok((vertices, triangles))
}

/// The OBJ text of a mesh: one `v` line per vertex (each coordinate in the shortest decimal that reads
/// back to the same f64), one `f` line per triangle (1-based indices).
pub(super) fn text(vertices: &[DVec3], triangles: &[[usize; 3]]) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(40 * vertices.len() + 24 * triangles.len() + 64);
    s.push_str(
        "# written by sssfit: lengths in mm, triangles wound counter-clockwise seen from outside\n",
    );
    for v in vertices {
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for t in triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}
