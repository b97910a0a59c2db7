//! The object in a frame: the background's level and noise, the bright regions, and the sub-pixel
//! points of the sphere's edge.
//!
//! An edge point is where a row (or column) of pixels steps from the background onto the sphere. With
//! `b` the background and `I` the level of the first pixel inside had the sphere covered it (the next
//! two inside, extrapolated), a pixel's *coverage* is `(v - b) / (I - b)` clamped to `[0, 1]`, and the
//! edge lies the two edge pixels' coverage in from the first pixel outside. That is exact for a pixel that averages the radiance over its square (a camera's), and the
//! boundary between the two pixels for one that samples its centre (a render's: then the error is
//! uniform in half a pixel each way, and averages out in the circle's fit).

/// A frame of one channel: its values, row-major, and its size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame<'a> {
    pub(crate) values: &'a [f64],
    pub(crate) width: usize,
    pub(crate) height: usize,
}

impl Frame<'_> {
    fn at(&self, row: usize, column: usize) -> f64 {
        self.values[row * self.width + column]
    }
}

/// The background: the median of the frame's border (its outer two pixels) and the robust standard
/// deviation there (1.4826 times the median absolute deviation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Background {
    pub(crate) level: f64,
    pub(crate) spread: f64,
}

/// The median of `v` (which it sorts); `v` is not empty.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The background of `frame` (at least 3 x 3 pixels), from its border.
pub(crate) fn background(frame: &Frame) -> Background {
    let (w, h) = (frame.width, frame.height);
    let ring = 2.min(w / 2).min(h / 2).max(1);
    let mut border: Vec<f64> = (0..h)
        .flat_map(|r| (0..w).map(move |c| (r, c)))
        .filter(|&(r, c)| r < ring || c < ring || r + ring >= h || c + ring >= w)
        .map(|(r, c)| frame.at(r, c))
        .collect();
    let level = median(&mut border);
    let mut deviations: Vec<f64> = border.iter().map(|v| (v - level).abs()).collect();
    Background {
        level,
        spread: 1.4826 * median(&mut deviations),
    }
}

/// A 4-connected region of pixels above a threshold.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Region {
    /// Its pixels (row-major indices).
    pub(crate) pixels: Vec<usize>,
    /// Whether it reaches the frame's edge.
    pub(crate) touches_edge: bool,
}

/// The 4-connected regions of the pixels above `threshold`, the largest first.
pub(crate) fn regions(frame: &Frame, threshold: f64) -> Vec<Region> {
    let (w, h) = (frame.width, frame.height);
    let mut seen: Vec<bool> = frame.values.iter().map(|&v| v <= threshold).collect();
    let mut out = Vec::new();
    for start in 0..w * h {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let (mut pixels, mut stack, mut touches_edge) = (Vec::new(), vec![start], false);
        while let Some(k) = stack.pop() {
            pixels.push(k);
            let (r, c) = (k / w, k % w);
            touches_edge |= r == 0 || c == 0 || r + 1 == h || c + 1 == w;
            let neighbours = [
                (r > 0).then(|| k - w),
                (r + 1 < h).then(|| k + w),
                (c > 0).then(|| k - 1),
                (c + 1 < w).then(|| k + 1),
            ];
            for n in neighbours.into_iter().flatten() {
                if !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            }
        }
        out.push(Region {
            pixels,
            touches_edge,
        });
    }
    out.sort_by_key(|r| std::cmp::Reverse(r.pixels.len()));
    out
}

/// What makes a step an edge of the sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EdgeRule {
    /// The background.
    pub(crate) background: Background,
    /// The least step `I - b` from the background to the level inside.
    pub(crate) contrast: f64,
}

/// One crossing of a line of pixels from outside the region to inside: the first pixel outside
/// (`out`), the first two inside (`first`, `next`), all on the line.
struct Crossing {
    out: f64,
    first: f64,
    next: f64,
    beyond: f64,
}

impl EdgeRule {
    /// The coverage of the crossing's `out` and `first` pixels, or `None` where the step is not an
    /// edge: too small, or no sharper than the slope inside (the soft fall of the light at the
    /// terminator, not the sphere's limb).
    fn coverage(&self, c: &Crossing) -> Option<(f64, f64)> {
        let b = self.background.level;
        let step = c.next - b;
        if step < self.contrast || (c.beyond - c.next).abs() > 0.5 * step {
            return None;
        }
        // The level the first pixel would have if the sphere covered it: the two inside it
        // extrapolated (the light changes toward the limb, and a change taken for coverage would move
        // the edge), or its own where that is more. At least half the step, by the test above.
        let full = (2.0 * c.next - c.beyond).max(c.first) - b;
        let coverage = |v: f64| ((v - b) / full).clamp(0.0, 1.0);
        Some((coverage(c.out), coverage(c.first)))
    }
}

/// How the image's pixels sample the radiance, as its edges show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampling {
    /// Along each pixel's centre ray (a render's, a prediction's): a pixel is on the sphere or not,
    /// and an edge is the boundary between the last pixel off and the first on.
    Centre,
    /// Averaged over each pixel's square (a camera's): an edge pixel is partly covered, and the edge
    /// is its coverage in.
    Area,
}

/// A crossing onto the sphere along a line: the boundary between its last pixel off and first on
/// (along the line, the frame's continuous coordinate), the coverages of those two pixels, the
/// direction inward (+1 or -1), and the fixed coordinate across the line.
struct Edge {
    boundary: f64,
    coverage: (f64, f64),
    inward: f64,
    across: f64,
    along_rows: bool,
}

impl Edge {
    /// Its point (x, y), the coverage used or not.
    fn point(&self, sampling: Sampling) -> (f64, f64) {
        let shift = match sampling {
            Sampling::Centre => 0.0,
            Sampling::Area => 1.0 - self.coverage.0 - self.coverage.1,
        };
        let along = self.boundary + self.inward * shift;
        if self.along_rows {
            (along, self.across)
        } else {
            (self.across, along)
        }
    }
}

/// The sampling the edges show: by area where at least a sixth of them have a first pixel less than
/// half covered (an edge falls anywhere in a pixel, so about half of a camera's do), by the centre
/// otherwise (a centre sample's first pixel is lit as much as the next, within the limb's profile).
fn sampling(edges: &[Edge]) -> Sampling {
    let partial = edges.iter().filter(|e| e.coverage.1 < 0.5).count();
    if 6 * partial >= edges.len() && partial > 0 {
        Sampling::Area
    } else {
        Sampling::Centre
    }
}

/// The edge points of the region `member` (a mask of the frame), in the frame's continuous
/// coordinates (x to the right, y down, pixel `(r, c)` the square from `(c, r)` to `(c + 1, r + 1)`),
/// and the sampling they show: from each row its leftmost and rightmost crossing, from each column its
/// top and bottom one, each kept where the edge runs within 45 degrees of across the line (seen from
/// `guess`, the region's rough centre), so that a point is never taken along a tangent.
pub(crate) fn edge_points(
    frame: &Frame,
    member: &[bool],
    rule: &EdgeRule,
    guess: (f64, f64),
) -> (Vec<(f64, f64)>, Sampling) {
    let (w, h) = (frame.width, frame.height);
    let mut edges = Vec::new();
    for r in 0..h {
        let line: Vec<usize> = (0..w).filter(|&c| member[r * w + c]).collect();
        let across = r as f64 + 0.5;
        for mut e in line_crossings(&line, w, &|c| frame.at(r, c), rule) {
            if (e.boundary - guess.0).abs() >= (across - guess.1).abs() {
                (e.across, e.along_rows) = (across, true);
                edges.push(e);
            }
        }
    }
    for c in 0..w {
        let line: Vec<usize> = (0..h).filter(|&r| member[r * w + c]).collect();
        let across = c as f64 + 0.5;
        for mut e in line_crossings(&line, h, &|r| frame.at(r, c), rule) {
            if (e.boundary - guess.1).abs() >= (across - guess.0).abs() {
                (e.across, e.along_rows) = (across, false);
                edges.push(e);
            }
        }
    }
    let sampling = sampling(&edges);
    (edges.iter().map(|e| e.point(sampling)).collect(), sampling)
}

/// The first and last crossings of a line of `n` pixels whose members (sorted positions) are
/// `line`, where they are edges (the fixed coordinate left for the caller).
fn line_crossings(
    line: &[usize],
    n: usize,
    at: &dyn Fn(usize) -> f64,
    rule: &EdgeRule,
) -> Vec<Edge> {
    let (Some(&lo), Some(&hi)) = (line.first(), line.last()) else {
        return Vec::new();
    };
    // Three pixels inside and one outside on each side.
    if hi < lo + 3 || lo == 0 || hi + 1 >= n {
        return Vec::new();
    }
    let edge = |boundary: f64, inward: f64, c: Crossing| {
        rule.coverage(&c).map(|coverage| Edge {
            boundary,
            coverage,
            inward,
            across: 0.0,
            along_rows: true,
        })
    };
    let low = Crossing {
        out: at(lo - 1),
        first: at(lo),
        next: at(lo + 1),
        beyond: at(lo + 2),
    };
    let high = Crossing {
        out: at(hi + 1),
        first: at(hi),
        next: at(hi - 1),
        beyond: at(hi - 2),
    };
    [edge(lo as f64, 1.0, low), edge((hi + 1) as f64, -1.0, high)]
        .into_iter()
        .flatten()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule() -> EdgeRule {
        EdgeRule {
            background: Background {
                level: 0.0,
                spread: 0.0,
            },
            contrast: 0.1,
        }
    }

    #[test]
    fn a_partly_covered_pixel_places_the_edge_inside_it() {
        // A flat object of level 1 from x = 2.7 on: pixel 2 (from x = 2) covered 30%.
        let c = Crossing {
            out: 0.0,
            first: 0.3,
            next: 1.0,
            beyond: 1.0,
        };
        let e = Edge {
            boundary: 2.0,
            coverage: rule().coverage(&c).unwrap(),
            inward: 1.0,
            across: 0.5,
            along_rows: true,
        };
        assert!((e.point(Sampling::Area).0 - 2.7).abs() < 1e-12);
        // Centre samples: the boundary between the last pixel out and the first in.
        assert_eq!(e.point(Sampling::Centre), (2.0, 0.5));
    }

    #[test]
    fn a_soft_slope_is_not_an_edge() {
        let c = Crossing {
            out: 0.0,
            first: 0.2,
            next: 0.4,
            beyond: 0.9,
        };
        assert_eq!(rule().coverage(&c), None);
    }

    #[test]
    fn regions_are_found_largest_first_with_the_frame_edge_noted() {
        #[rustfmt::skip]
        let v = [
            0.0, 0.0, 0.0, 0.0, 1.0,
            0.0, 1.0, 1.0, 0.0, 1.0,
            0.0, 1.0, 1.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        let frame = Frame {
            values: &v,
            width: 5,
            height: 4,
        };
        let r = regions(&frame, 0.5);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].pixels.len(), 4);
        assert!(!r[0].touches_edge);
        assert!(r[1].touches_edge);
    }
}
