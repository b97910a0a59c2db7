//! The lamp's glint: the mirror reflection of the lamp on the sphere's surface, a small spot far
//! brighter than the scattered light around it.
//!
//! A pixel of the sphere is a glint's where it exceeds the median of its 7 x 7 neighbourhood (of the
//! sphere's pixels) by more than the scattered light's own level above the background and 8 times the
//! background's noise; the glint is the 8-connected set of such pixels with the largest excess, and its
//! position the excess-weighted centroid. Its standard error is that of the centroid under the
//! background's noise, at least a tenth of a pixel (the diffuse light under the spot, taken as the
//! neighbourhood's median, places it no better than that).

use super::outline::{Background, Frame, median};

/// A glint: its centroid in the frame's continuous coordinates, the centroid's standard error
/// (pixels), and its pixels.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Glint {
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) stderr: f64,
    pub(crate) pixels: Vec<usize>,
}

/// The neighbourhood's half-width.
const HALF: usize = 3;

/// Each pixel of the sphere (`member`) with its excess over its neighbourhood's median, where it
/// stands out as a glint's.
fn excesses(frame: &Frame, member: &[bool], background: &Background) -> Vec<(usize, f64)> {
    let (w, h) = (frame.width, frame.height);
    let mut out = Vec::new();
    let mut around = Vec::with_capacity((2 * HALF + 1).pow(2));
    for k in (0..w * h).filter(|&k| member[k]) {
        let (r, c) = (k / w, k % w);
        around.clear();
        for rr in r.saturating_sub(HALF)..(r + HALF + 1).min(h) {
            for cc in c.saturating_sub(HALF)..(c + HALF + 1).min(w) {
                if member[rr * w + cc] {
                    around.push(frame.values[rr * w + cc]);
                }
            }
        }
        let level = median(&mut around);
        let excess = frame.values[k] - level;
        let diffuse = (level - background.level).max(0.0);
        if excess > diffuse.max(8.0 * background.spread) && excess > 0.0 {
            out.push((k, excess));
        }
    }
    out
}

/// The glint on the sphere (`member`), if there is one.
pub(crate) fn find(frame: &Frame, member: &[bool], background: &Background) -> Option<Glint> {
    let w = frame.width;
    let candidates = excesses(frame, member, background);
    let mut excess = vec![0.0; frame.values.len()];
    for &(k, e) in &candidates {
        excess[k] = e;
    }
    // The 8-connected groups, the one of the largest total excess kept.
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut seen = vec![false; excess.len()];
    for &(start, _) in &candidates {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let (mut group, mut stack) = (Vec::new(), vec![start]);
        while let Some(k) = stack.pop() {
            group.push(k);
            let (r, c) = ((k / w) as i64, (k % w) as i64);
            for (dr, dc) in (-1..=1).flat_map(|a| (-1..=1).map(move |b| (a, b))) {
                let (rr, cc) = (r + dr, c + dc);
                if rr < 0 || cc < 0 || cc >= w as i64 || rr >= frame.height as i64 {
                    continue;
                }
                let n = rr as usize * w + cc as usize;
                if !seen[n] && excess[n] > 0.0 {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        let total: f64 = group.iter().map(|&k| excess[k]).sum();
        if best.as_ref().is_none_or(|(t, _)| total > *t) {
            best = Some((total, group));
        }
    }
    let (total, pixels) = best?;
    let centre = |f: &dyn Fn(usize) -> f64| pixels.iter().map(|&k| excess[k] * f(k)).sum::<f64>();
    let x = centre(&|k| (k % w) as f64 + 0.5) / total;
    let y = centre(&|k| (k / w) as f64 + 0.5) / total;
    // The centroid's error under the background's noise `s`: s sqrt(sum d^2) / total.
    let moment: f64 = pixels
        .iter()
        .map(|&k| ((k % w) as f64 + 0.5 - x).powi(2) + ((k / w) as f64 + 0.5 - y).powi(2))
        .sum();
    Some(Glint {
        x,
        y,
        stderr: (moment.sqrt() * background.spread / total).max(0.1),
        pixels,
    })
}
