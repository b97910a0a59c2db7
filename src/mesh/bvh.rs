//! A bounding volume hierarchy over boxes in f64: built top down with the surface area heuristic over
//! binned centroids, flattened depth first, traversed nearest child first.
//!
//! Why not a crate: `obvhs` is f32 (glam `Vec3A`), `bvh` 0.13 needs Rust 1.90 (this crate says 1.89),
//! and `bvh` 0.12 brings a second nalgebra (0.34 beside the crate's 0.35). The hierarchy only culls:
//! the answers are the exact triangle tests of the leaves, so its boxes may be (and are) padded.

use glam::DVec3;

/// The most primitives a leaf holds.
const LEAF_SIZE: usize = 4;
/// The number of bins of the surface area heuristic along the chosen axis.
const BINS: usize = 12;
/// The deepest node: a node this deep is a leaf, however many primitives it holds. A traversal's
/// stack then never holds more than `MAX_DEPTH + 1` nodes (each level pushes at most one node beside
/// the one it descends into), so it lives on the call stack with no allocation. Balanced trees of a
/// million triangles are about 20 deep; the limit only matters for pathological inputs, where it costs
/// time, never answers (a leaf tests all its primitives).
const MAX_DEPTH: usize = 48;

/// A node: its box, and either its primitives (`order[first..first + count]`, `count > 0`) or, for an
/// interior node (`count == 0`), its second child (the first is the next node).
#[derive(Debug, Clone, Copy)]
struct Node {
    min: DVec3,
    max: DVec3,
    first: usize,
    count: usize,
}

/// A traversal's nodes still to visit, on the call stack (its size is bounded by `MAX_DEPTH`).
struct Stack {
    items: [usize; MAX_DEPTH + 2],
    len: usize,
}

impl Stack {
    fn push(&mut self, n: usize) {
        self.items[self.len] = n;
        self.len += 1;
    }

    fn pop(&mut self) -> Option<usize> {
        self.len = self.len.checked_sub(1)?;
        Some(self.items[self.len])
    }
}

/// The hierarchy: nodes depth first and the primitives in leaf order.
#[derive(Debug, Clone)]
pub(super) struct Bvh {
    nodes: Vec<Node>,
    order: Vec<usize>,
}

fn union(boxes: &[(DVec3, DVec3)], items: &[usize]) -> (DVec3, DVec3) {
    items.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &i| (lo.min(boxes[i].0), hi.max(boxes[i].1)),
    )
}

/// Half the surface area of a box (the heuristic needs only ratios); zero for an empty box.
fn half_area(lo: DVec3, hi: DVec3) -> f64 {
    let d = (hi - lo).max(DVec3::ZERO);
    d.x * d.y + d.y * d.z + d.z * d.x
}

impl Bvh {
    /// The hierarchy over `boxes` (each `(min, max)`), every box padded by `pad` on every side.
    pub(super) fn build(boxes: &[(DVec3, DVec3)], pad: f64) -> Bvh {
        let padded: Vec<(DVec3, DVec3)> = boxes
            .iter()
            .map(|&(lo, hi)| (lo - DVec3::splat(pad), hi + DVec3::splat(pad)))
            .collect();
        let mut order: Vec<usize> = (0..boxes.len()).collect();
        let mut nodes = Vec::with_capacity(2 * boxes.len() / LEAF_SIZE + 1);
        build_node(&padded, &mut order, 0, 0, &mut nodes);
        Bvh { nodes, order }
    }

    /// Every primitive whose box the ray `origin + t * direction` crosses for some `t` in
    /// `[t_min, bound]`, where `bound` starts at `t_max` and is what `leaf(primitive, bound)` last
    /// returned (for the nearest hit, the nearest `t` found so far; a node entered beyond it is skipped,
    /// one entered exactly at it is not, so that ties are all seen).
    pub(super) fn traverse(
        &self,
        origin: DVec3,
        direction: DVec3,
        t_min: f64,
        t_max: f64,
        mut leaf: impl FnMut(usize, f64) -> f64,
    ) {
        let inv = direction.recip();
        let mut bound = t_max;
        let mut stack = Stack {
            items: [0; MAX_DEPTH + 2],
            len: 0,
        };
        if self
            .entry(0, origin, direction, inv, t_min, bound)
            .is_some()
        {
            stack.push(0);
        }
        while let Some(n) = stack.pop() {
            let node = self.nodes[n];
            if node.count > 0 {
                for &p in &self.order[node.first..node.first + node.count] {
                    bound = leaf(p, bound);
                }
                continue;
            }
            let (a, b) = (n + 1, node.first);
            let ta = self.entry(a, origin, direction, inv, t_min, bound);
            let tb = self.entry(b, origin, direction, inv, t_min, bound);
            match (ta, tb) {
                (Some(x), Some(y)) => {
                    // The nearer child is popped first.
                    let (near, far) = if x <= y { (a, b) } else { (b, a) };
                    stack.push(far);
                    stack.push(near);
                }
                (Some(_), None) => stack.push(a),
                (None, Some(_)) => stack.push(b),
                (None, None) => {}
            }
        }
    }

    /// Where the ray enters node `n`'s box, if it crosses it within `[t_min, bound]`. An axis the ray
    /// is parallel to is tested by the origin's coordinate (no 0 * inf).
    fn entry(
        &self,
        n: usize,
        origin: DVec3,
        direction: DVec3,
        inv: DVec3,
        t_min: f64,
        bound: f64,
    ) -> Option<f64> {
        let node = &self.nodes[n];
        let (mut near, mut far) = (t_min, bound);
        for k in 0..3 {
            let (o, lo, hi) = (origin[k], node.min[k], node.max[k]);
            if direction[k] == 0.0 {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((lo - o) * inv[k], (hi - o) * inv[k]);
            let (t0, t1) = if t0 <= t1 { (t0, t1) } else { (t1, t0) };
            near = near.max(t0);
            far = far.min(t1);
        }
        (near <= far).then_some(near)
    }
}

/// Build the node over `order[..]` (whose items start at `offset` in the final order), `depth` below
/// the root, and its subtree.
fn build_node(
    boxes: &[(DVec3, DVec3)],
    order: &mut [usize],
    offset: usize,
    depth: usize,
    nodes: &mut Vec<Node>,
) {
    let (min, max) = union(boxes, order);
    let index = nodes.len();
    nodes.push(Node {
        min,
        max,
        first: offset,
        count: order.len(),
    });
    if order.len() <= LEAF_SIZE || depth >= MAX_DEPTH {
        return;
    }
    let Some(mid) = split(boxes, order, half_area(min, max)) else {
        return;
    };
    let (left, right) = order.split_at_mut(mid);
    build_node(boxes, left, offset, depth + 1, nodes);
    let second = nodes.len();
    build_node(boxes, right, offset + mid, depth + 1, nodes);
    nodes[index].first = second;
    nodes[index].count = 0;
}

fn centroid(b: &(DVec3, DVec3)) -> DVec3 {
    0.5 * (b.0 + b.1)
}

/// Partition `order` by the cheapest binned split of the surface area heuristic and return the size
/// of the first part, or `None` when a leaf is cheaper. Items whose centroids coincide are split at
/// the median instead (no bin can separate them).
fn split(boxes: &[(DVec3, DVec3)], order: &mut [usize], parent_area: f64) -> Option<usize> {
    let (clo, chi) = order.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &i| (lo.min(centroid(&boxes[i])), hi.max(centroid(&boxes[i]))),
    );
    let extent = chi - clo;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    if extent[axis] <= 0.0 {
        return Some(order.len() / 2);
    }
    let bin_of = |i: usize| {
        let f = (centroid(&boxes[i])[axis] - clo[axis]) / extent[axis];
        // f is in [0, 1]; the last centroid (f = 1) goes to the last bin.
        ((f * BINS as f64) as usize).min(BINS - 1)
    };
    let (cost, cut) = best_cut(boxes, order, &bin_of);
    // The cost of a leaf is its primitive count (a traversal step costs about one triangle test).
    if cost >= order.len() as f64 * parent_area && order.len() <= 4 * LEAF_SIZE {
        return None;
    }
    let mut mid = 0;
    for j in 0..order.len() {
        if bin_of(order[j]) < cut {
            order.swap(j, mid);
            mid += 1;
        }
    }
    Some(mid)
}

/// The cheapest cut between bins (`cut` in 1..BINS: bins below it go left) and its cost, the sum over
/// both sides of their count times their box's half area (relative to the parent's: the parent's
/// own area multiplies every cost alike).
fn best_cut(
    boxes: &[(DVec3, DVec3)],
    order: &[usize],
    bin_of: &impl Fn(usize) -> usize,
) -> (f64, usize) {
    let empty = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    let mut bins = [(0usize, empty); BINS];
    for &i in order {
        let b = &mut bins[bin_of(i)];
        b.0 += 1;
        b.1 = (b.1.0.min(boxes[i].0), b.1.1.max(boxes[i].1));
    }
    let mut right = [(0usize, 0.0f64); BINS];
    let (mut count, mut acc) = (0, empty);
    for k in (1..BINS).rev() {
        count += bins[k].0;
        acc = (acc.0.min(bins[k].1.0), acc.1.max(bins[k].1.1));
        right[k] = (count, half_area(acc.0, acc.1));
    }
    let (mut best, mut cut) = (f64::INFINITY, BINS / 2);
    let (mut count, mut acc) = (0, empty);
    for k in 1..BINS {
        count += bins[k - 1].0;
        acc = (acc.0.min(bins[k - 1].1.0), acc.1.max(bins[k - 1].1.1));
        if count == 0 || right[k].0 == 0 {
            continue;
        }
        let cost = count as f64 * half_area(acc.0, acc.1) + right[k].0 as f64 * right[k].1;
        if cost < best {
            (best, cut) = (cost, k);
        }
    }
    (best, cut)
}
