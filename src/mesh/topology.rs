//! The checks of a mesh's vertices, indices and edges: a closed, two-manifold, consistently wound
//! triangle mesh. The outward orientation (the sign of the volume) is checked by the caller, once the
//! surface is known to be closed and consistent.

use super::error::MeshError;
use glam::DVec3;
use std::collections::HashMap;

/// Every coordinate finite.
pub(super) fn check_vertices(vertices: &[DVec3]) -> Result<(), MeshError> {
    match vertices.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(MeshError::NonFiniteVertex {
            index,
            value: vertices[index].to_array(),
        }),
        None => Ok(()),
    }
}

/// At least one triangle, and every index names a vertex.
pub(super) fn check_indices(vertices: usize, triangles: &[[usize; 3]]) -> Result<(), MeshError> {
    if triangles.is_empty() {
        return Err(MeshError::NoTriangles);
    }
    for (triangle, t) in triangles.iter().enumerate() {
        if let Some(&index) = t.iter().find(|&&i| i >= vertices) {
            return Err(MeshError::IndexOutOfRange {
                triangle,
                index,
                vertices,
            });
        }
    }
    Ok(())
}

/// The triangles using one undirected edge: how many, and the first two with the edge's direction in
/// each (`true` when the triangle runs from the smaller vertex index to the larger).
#[derive(Clone, Copy)]
struct EdgeUse {
    count: usize,
    uses: [(usize, bool); 2],
}

/// The edges of triangle `t`, in its winding order.
fn edges(t: &[usize; 3]) -> [(usize, usize); 3] {
    [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]
}

/// The undirected key of an edge and whether `(a, b)` runs from the smaller index to the larger.
fn key(a: usize, b: usize) -> ((usize, usize), bool) {
    if a < b {
        ((a, b), true)
    } else {
        ((b, a), false)
    }
}

fn edge_uses(triangles: &[[usize; 3]]) -> HashMap<(usize, usize), EdgeUse> {
    let mut map: HashMap<(usize, usize), EdgeUse> = HashMap::with_capacity(triangles.len() * 3 / 2);
    for (i, t) in triangles.iter().enumerate() {
        for (a, b) in edges(t) {
            let (k, forward) = key(a, b);
            let entry = map.entry(k).or_insert(EdgeUse {
                count: 0,
                uses: [(i, forward); 2],
            });
            if entry.count < 2 {
                entry.uses[entry.count] = (i, forward);
            }
            entry.count += 1;
        }
    }
    map
}

/// Every edge shared by exactly two triangles, running opposite ways in them. The problems are looked
/// for in the triangles' order, so the one reported does not depend on hashing.
pub(super) fn check_edges(triangles: &[[usize; 3]]) -> Result<(), MeshError> {
    let map = edge_uses(triangles);
    for (i, t) in triangles.iter().enumerate() {
        for (a, b) in edges(t) {
            let use_ = map[&key(a, b).0];
            match use_.count {
                1 => {
                    return Err(MeshError::OpenEdge {
                        edge: [a, b],
                        triangle: i,
                    });
                }
                2 => {}
                count => {
                    return Err(MeshError::NonManifoldEdge {
                        edge: [a, b],
                        count,
                    });
                }
            }
        }
    }
    orientation(triangles, &map)
}

/// A walk over each connected part of the mesh, giving every triangle a parity: 0 when it is wound
/// like the part's first triangle, 1 when against it. A part with triangles of both parities has its
/// smaller set named as the flipped one.
fn orientation(
    triangles: &[[usize; 3]],
    map: &HashMap<(usize, usize), EdgeUse>,
) -> Result<(), MeshError> {
    let mut parity: Vec<Option<bool>> = vec![None; triangles.len()];
    for seed in 0..triangles.len() {
        if parity[seed].is_some() {
            continue;
        }
        parity[seed] = Some(false);
        let mut part = vec![seed];
        let mut next = 0;
        while next < part.len() {
            let i = part[next];
            next += 1;
            let p = parity[i].unwrap_or(false);
            for (a, b) in edges(&triangles[i]) {
                let (k, forward) = key(a, b);
                let use_ = map[&k];
                let (j, other) = if use_.uses[0].0 == i {
                    use_.uses[1]
                } else {
                    use_.uses[0]
                };
                // Consistent neighbours run along the shared edge in opposite directions.
                let q = p ^ (other == forward);
                match parity[j] {
                    None => {
                        parity[j] = Some(q);
                        part.push(j);
                    }
                    Some(existing) if existing != q => {
                        return Err(MeshError::NonOrientable { triangle: j });
                    }
                    Some(_) => {}
                }
            }
        }
        flipped_in(triangles, map, &part, &parity)?;
    }
    Ok(())
}

/// The error for a connected part whose triangles do not all have the same parity.
fn flipped_in(
    triangles: &[[usize; 3]],
    map: &HashMap<(usize, usize), EdgeUse>,
    part: &[usize],
    parity: &[Option<bool>],
) -> Result<(), MeshError> {
    let odd = part.iter().filter(|&&i| parity[i] == Some(true)).count();
    if odd == 0 {
        return Ok(());
    }
    let minority = odd <= part.len() - odd;
    let mut sorted = part.to_vec();
    sorted.sort_unstable();
    let triangle = sorted
        .iter()
        .copied()
        .find(|&i| parity[i] == Some(minority))
        .unwrap_or(sorted[0]);
    let edge = sorted
        .iter()
        .flat_map(|&i| edges(&triangles[i]))
        .find(|&(a, b)| {
            let use_ = map[&key(a, b).0];
            use_.uses[0].1 == use_.uses[1].1
        })
        .map_or([0, 0], |(a, b)| [a, b]);
    Err(MeshError::Flipped {
        triangle,
        flipped: if minority { odd } else { part.len() - odd },
        component: part.len(),
        edge,
    })
}
