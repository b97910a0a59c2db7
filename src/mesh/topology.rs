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
/// for in the triangles' order, so the one reported does not depend on hashing. Returns the connected
/// parts of the mesh (their triangles, each part's in walk order), in the order of their first
/// triangles.
pub(super) fn check_edges(triangles: &[[usize; 3]]) -> Result<Vec<Vec<usize>>, MeshError> {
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
) -> Result<Vec<Vec<usize>>, MeshError> {
    let mut parity: Vec<Option<bool>> = vec![None; triangles.len()];
    let mut parts = Vec::new();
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
        parts.push(part);
    }
    Ok(parts)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The six-vertex triangulation of the real projective plane: closed (every edge in exactly two
    /// triangles) and not orientable, whatever the windings.
    #[test]
    fn the_projective_plane_is_refused_as_non_orientable() {
        let faces = [
            [1, 2, 3],
            [1, 3, 4],
            [1, 4, 5],
            [1, 5, 6],
            [1, 6, 2],
            [2, 3, 5],
            [3, 4, 6],
            [4, 5, 2],
            [5, 6, 3],
            [6, 2, 4],
        ];
        let triangles: Vec<[usize; 3]> = faces.iter().map(|f| f.map(|k| k - 1)).collect();
        let map = edge_uses(&triangles);
        assert_eq!(map.len(), 15);
        assert!(map.values().all(|u| u.count == 2));
        for flip in 0..triangles.len() {
            let mut t = triangles.clone();
            t[flip].swap(0, 1);
            assert!(matches!(
                check_edges(&t),
                Err(MeshError::NonOrientable { .. })
            ));
        }
    }

    /// Two separate tetrahedra, the second wound inside out: each part is consistent on its own, so the
    /// walk passes (the volumes' signs are the caller's); one triangle of the second reversed is named
    /// within its part of four.
    #[test]
    fn each_connected_part_is_oriented_on_its_own() {
        let tetra = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]];
        let mut t: Vec<[usize; 3]> = tetra.to_vec();
        t.extend(tetra.iter().map(|&[a, b, c]| [a + 4, c + 4, b + 4]));
        let parts = check_edges(&t).unwrap();
        assert_eq!(parts.len(), 2);
        assert_eq!((parts[0].len(), parts[1].len(), parts[1][0]), (4, 4, 4));
        t[5].swap(1, 2);
        match check_edges(&t) {
            Err(MeshError::Flipped {
                triangle,
                flipped,
                component,
                ..
            }) => assert_eq!((triangle, flipped, component), (5, 1, 4)),
            other => panic!("{other:?}"),
        }
    }
}
