//! The image integral of a BSSRDF on a closed triangle mesh (docs/forward-model.md, "On a mesh").
//!
//! ```text
//! L(x_o, w_o) = T21(n_o . w_o) E  sum over the lit triangles of
//!               integral T12(n_i . w_L) S_d(x_i, w_L; x_o) (n_i . w_L) dA(x_i)
//! ```
//!
//! for every pixel whose centre ray hits the mesh at `x_o` (face normal `n_o`), with `n_i` the face
//! normal of the triangle at `x_i`, and a point shadowed by the mesh itself unlit. Each pixel gets a
//! fixed quadrature, chosen once for a reference material from its two scales (the reduced mean free
//! path `1 / sigma_t'` and the diffusion length `1 / sigma_tr`), so that the image is a smooth function
//! of the coefficients with exact derivatives (as the sphere's common sample sets):
//!
//! - the lit triangles are arranged in a binary tree (median splits of their centroids), each node
//!   holding the weighted moments of its triangles (weight `E T12 (n . w_L) dA`, centroid, covariance,
//!   mean normal and its regression on position);
//! - from the root, a node whose size is small against the local scale of the integrand at its
//!   distance from `x_o` contributes six points that reproduce its weight, centroid and covariance
//!   (the sigma points of its weighted distribution), their normals from the regression;
//! - a triangle reached is subdivided 4-way at its edges' midpoints until each piece is small against
//!   the local scale, and each piece contributes the 6-point degree-4 rule of Dunavant.
//!
//! The local scale at distance `d` is `max(1 / sigma_t', d / (1 + sigma_tr d))`: the distance itself
//! near `x_o` (where `S_d` falls like a power of `d`), the diffusion length far away (where it falls
//! exponentially), and never below the mean free path (within which `S_d` is smooth). One knob,
//! [`MeshQuadrature::ratio`], is the size of a piece relative to it.
//!
//! The mesh is a separate argument: the scene is used for its camera, light, `eta` and pixel mapping
//! only (the pixel mapping about the origin of the mesh's coordinates).

use super::{ForwardError, PixelGeometry};
use crate::image::Image;
use crate::material::{Coefficients, Material};
use crate::mesh::Mesh;
use crate::models::{BssrdfModel, Query};
use crate::scalar::{Grad2, Scalar, Vector, grad2_parts};
use crate::scene::{Projection, Scene, SurfaceView};
use crate::setting::{Key, SettingError};
use crate::{derivatives, fresnel};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::Arc;

/// The settings of the quadrature on a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshQuadrature {
    /// The size of a quadrature piece (a node's bounding radius, a sub-triangle's circumradius about
    /// its centroid) relative to the local scale of the integrand at its distance from `x_o`, in
    /// `(0, 1]`. Smaller is more accurate and costs about `1 / ratio^2` more points (docs/benchmarks.md).
    pub ratio: f64,
    /// The most 4-way subdivisions of one triangle, in `1..=24`: a bound on the work near `x_o` when
    /// the mean free path is tiny against the triangles (each level halves a piece; 24 levels take a
    /// 1 m triangle below 0.1 um).
    pub max_depth: u32,
    /// Test every point of the near field, and every triangle of the far field at its centroid, for a
    /// shadow of the mesh itself (a ray toward the light). `false` treats every triangle facing the
    /// light as lit: the same image for a convex mesh, cheaper.
    pub shadows: bool,
    /// Let the pieces grow beyond a diffusion length from `x_o`, where the integrand decays
    /// exponentially, by `exp((sigma_tr d - 1) / 3)`. `false` keeps the plain scale everywhere: the
    /// far field then costs points in proportion to the lit area over the diffusion length squared.
    pub decay: bool,
}

/// The default ratio: the quadrature's error is 2e-3 to 7e-3 of the image's largest value for the
/// directional dipole, below 2e-5 for the classic dipole (R = 5 mm, sigma_a = 0.02, sigma_s = 0.8 per
/// mm), with about 6000 points per pixel (docs/benchmarks.md, "The dipole image on a mesh").
pub const DEFAULT_MESH_RATIO: f64 = 0.25;

impl Default for MeshQuadrature {
    fn default() -> Self {
        Self {
            ratio: DEFAULT_MESH_RATIO,
            max_depth: 16,
            shadows: true,
            decay: true,
        }
    }
}

impl MeshQuadrature {
    /// The settings with `ratio`, the others at their defaults.
    pub fn with_ratio(ratio: f64) -> Self {
        Self {
            ratio,
            ..Self::default()
        }
    }

    /// Check the settings: `ratio` finite in `(0, 1]`, `max_depth` in `1..=24`.
    pub fn validate(&self) -> Result<(), ForwardError> {
        if !(self.ratio > 0.0 && self.ratio <= 1.0) {
            return Err(ForwardError::Setting(SettingError::new(
                Key("mesh_ratio"),
                self.ratio,
                "the size of a quadrature piece relative to the integrand's scale must be in (0, 1]",
            )));
        }
        if !(1..=24).contains(&self.max_depth) {
            return Err(ForwardError::Setting(SettingError::new(
                Key("mesh_max_depth"),
                self.max_depth,
                "the subdivisions of a triangle must be 1 to 24",
            )));
        }
        Ok(())
    }
}

/// One point of incidence on the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshSample {
    /// The point `x_i` (mm).
    pub xi: DVec3,
    /// The unit outward normal `n_i` there.
    pub ni: DVec3,
    /// `E T12 (n_i . w_L) dA`: the point's share of the integral.
    pub weight: f64,
}

/// One computed pixel: its geometry and its points of incidence.
#[derive(Debug, Clone)]
struct MeshPixel {
    geometry: PixelGeometry,
    samples: Vec<MeshSample>,
}

/// The image integral of a BSSRDF on a closed mesh with a fixed quadrature per pixel.
#[derive(Debug, Clone)]
pub struct MeshIntegral {
    scene: Scene,
    mesh: Arc<Mesh>,
    settings: MeshQuadrature,
    reference: Material,
    w_l: DVec3,
    mask: Vec<bool>,
    pixels: Arc<Vec<MeshPixel>>,
}

/// The 6-point degree-4 rule on a triangle (D. A. Dunavant, "High degree efficient symmetrical
/// Gaussian quadrature rules for the triangle", IJNME 21 (1985) 1129-1148): `(a, a, 1 - 2a)` and its
/// permutations with weight `w` (of the area), for the two orbits.
const DUNAVANT4: [(f64, f64); 2] = [
    (0.445948490915965, 0.223381589678011),
    (0.091576213509771, 0.109951743655322),
];

/// The shadow rays start this fraction of the mesh's bounding-box diagonal along the ray: it skips
/// the point's own triangle (hit at `t = 0` up to rounding, about 1e-16 of the coordinates) and
/// nothing else (a blocker that close would be a triangle below the mesh's degeneracy threshold,
/// `1e-12` of the squared diagonal, away).
const SHADOW_START: f64 = 1e-9;

/// Below this fraction of the covariance's trace an eigenvalue is a direction in which the node is
/// flat (a planar cluster): its two sigma points coincide with the centroid and take the mean normal,
/// since the regression of the normal on that coordinate divides by the eigenvalue.
const FLAT: f64 = 1e-12;

/// Beyond this many diffusion lengths `1 / sigma_tr` from `x_o` the pieces may grow
/// ([`decay_growth`]); within it the quadrature is the one the error figures of docs/benchmarks.md
/// were measured with.
const DECAY_START: f64 = 1.0;

/// The order of a piece's error in its size: the far field's sigma points are exact for integrands
/// quadratic in position, so a node of size `h` errs by about `(sigma_tr h)^3` of its own weight.
const DECAY_ORDER: f64 = 3.0;

/// How much larger than the local scale a piece may be at `sigma_tr d` diffusion lengths from `x_o`:
/// `exp((sigma_tr d - DECAY_START) / DECAY_ORDER)` beyond [`DECAY_START`], 1 within it. Both dipoles
/// fall at least like `exp(-sigma_tr d)` there (their sources lie no nearer than `d`), so a piece of
/// that size errs by the same share of the pixel as a piece of the plain scale one diffusion length
/// away. Without it the far field holds about `A (sigma_tr / ratio)^2` points for a lit area `A`,
/// which grows without bound with the coefficients: 328797 points per pixel at sigma_tr = 3.9 per mm on
/// an icosphere of 5 mm, against 8123 with the growth at the same error (docs/benchmarks.md, "The far
/// field of the mesh quadrature").
fn decay_growth(diffusion_lengths: f64) -> f64 {
    ((diffusion_lengths - DECAY_START).max(0.0) / DECAY_ORDER).exp()
}

/// The grid the reference's two scales are rounded to, in `ln`: a quarter of an octave (19%).
const SCALE_GRID: f64 = std::f64::consts::LN_2 / 4.0;

/// `x` rounded to [`SCALE_GRID`] in `ln x`. A fit re-centres the quadrature on its estimate: without the
/// grid every re-centring moves the pieces a little, the image at a fixed coefficient by up to the
/// quadrature's own error (a few 1e-3 of the peak for the directional dipole), and so the estimate, which
/// then never settles (the directional dipole's fit of a turned ellipsoid moved by 2e-3 in ln sigma
/// after 20 re-centrings). On the grid, re-centrings within one cell give the same quadrature, and the
/// estimate settles exactly. A scale within half a cell of the reference's is as good a choice: the
/// settings are tolerances on the size of a piece, not exact.
fn on_scale_grid(x: f64) -> f64 {
    ((x.ln() / SCALE_GRID).round() * SCALE_GRID).exp()
}

/// The weighted moments of a set of lit triangles: sums, merged by addition.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    /// `sum w`.
    w: f64,
    /// `sum w g` (g the triangle's centroid).
    wx: DVec3,
    /// `sum w (Sigma_t + g g^T)` (Sigma_t the triangle's own covariance), as a 3x3 matrix.
    wxx: nalgebra::Matrix3<f64>,
    /// `sum w n`.
    wn: DVec3,
    /// `sum w n g^T`.
    wnx: nalgebra::Matrix3<f64>,
}

impl Moments {
    fn add(self, o: Moments) -> Moments {
        Moments {
            w: self.w + o.w,
            wx: self.wx + o.wx,
            wxx: self.wxx + o.wxx,
            wn: self.wn + o.wn,
            wnx: self.wnx + o.wnx,
        }
    }

    /// The moments of one triangle of weight `w` (uniform over it) and normal `n`.
    fn triangle(corners: [DVec3; 3], n: DVec3, w: f64) -> Moments {
        let v = |p: DVec3| nalgebra::Vector3::new(p.x, p.y, p.z);
        let g = (corners[0] + corners[1] + corners[2]) / 3.0;
        // The covariance of the uniform distribution on a triangle: sum (v_k - g)(v_k - g)^T / 12.
        let own = corners
            .iter()
            .map(|&c| v(c - g) * v(c - g).transpose())
            .sum::<nalgebra::Matrix3<f64>>()
            / 12.0;
        Moments {
            w,
            wx: w * g,
            wxx: (own + v(g) * v(g).transpose()) * w,
            wn: w * n,
            wnx: v(n) * v(g).transpose() * w,
        }
    }

    /// The six sigma points of the weighted distribution: `mu +- sqrt(3 lambda_k) e_k` for the
    /// eigenpairs of the covariance, each `w / 6`, which reproduce its weight, mean and covariance; the
    /// normal at each from the least-squares regression of the normal on position,
    /// `n(x) = n_mean + C Sigma^-1 (x - mu)` with `C` the normal-position covariance (exact on a sphere).
    fn sigma_points(&self) -> [MeshSample; 6] {
        let mu = self.wx / self.w;
        let nbar = self.wn / self.w;
        let m = nalgebra::Vector3::new(mu.x, mu.y, mu.z);
        let nb = nalgebra::Vector3::new(nbar.x, nbar.y, nbar.z);
        let cov = self.wxx / self.w - m * m.transpose();
        let cross = self.wnx / self.w - nb * m.transpose();
        let eigen = nalgebra::SymmetricEigen::new(cov);
        let trace = cov.trace().max(0.0);
        let mean_normal = nbar.normalize_or(DVec3::Z);
        let mut out = [MeshSample {
            xi: mu,
            ni: mean_normal,
            weight: self.w / 6.0,
        }; 6];
        for k in 0..3 {
            let lambda = eigen.eigenvalues[k];
            if lambda <= FLAT * trace {
                continue;
            }
            let e = eigen.eigenvectors.column(k);
            let offset = DVec3::new(e[0], e[1], e[2]) * (3.0 * lambda).sqrt();
            let dn = cross * e * (3.0 / lambda).sqrt();
            let dn = DVec3::new(dn[0], dn[1], dn[2]);
            for (j, sign) in [1.0, -1.0].into_iter().enumerate() {
                let s = &mut out[2 * k + j];
                s.xi = mu + sign * offset;
                s.ni = (nbar + sign * dn).normalize_or(mean_normal);
            }
        }
        out
    }
}

/// A node of the tree of lit triangles.
#[derive(Debug, Clone)]
struct Node {
    /// The centre of its bounding sphere (the area centroid of its triangles) and the radius.
    center: DVec3,
    radius: f64,
    /// Its sigma points (weight 0 when every triangle is shadowed).
    points: [MeshSample; 6],
    /// Its children, or (for a leaf) the lit triangle's index in [`Lit`].
    kind: NodeKind,
}

#[derive(Debug, Clone, Copy)]
enum NodeKind {
    Inner(usize, usize),
    Leaf(usize),
}

/// A lit triangle: corners, normal and the weight per unit area `E T12 (n . w_L)`.
#[derive(Debug, Clone, Copy)]
struct Lit {
    corners: [DVec3; 3],
    normal: DVec3,
    density: f64,
    /// Whether its centroid sees the light (always, without the shadow test).
    centroid_lit: bool,
    /// Its centroid relative to the centre of the mesh's bounding box on a grid of [`KEY_GRID`] of the
    /// diagonal: what the tree splits on.
    key: [i64; 3],
}

/// The grid of the tree's split keys, as a fraction of the mesh's diagonal. The tree is split on the
/// triangles' centroids rounded to it, ties broken by index: on a symmetric mesh many centroids share
/// a coordinate exactly, and compared in f64 a translation of the mesh would break those ties by the
/// rounding of the translated coordinates (about 1e-16 of them) and change the tree, and so the far
/// field's quadrature. On the grid the keys of a translated mesh are the same (unless a centroid lies
/// within rounding of a grid line), and centroids closer than the grid only tie (ordered by index,
/// still deterministic): the split does not need them apart.
const KEY_GRID: f64 = 1e-9;

/// What the quadrature of a pixel needs: the mesh, the light, the reference's scales, the settings.
struct Quadrature<'a> {
    mesh: &'a Mesh,
    w_l: DVec3,
    lit: Vec<Lit>,
    nodes: Vec<Node>,
    settings: MeshQuadrature,
    /// `1 / sigma_t'` of the reference (mm).
    core: f64,
    /// `sigma_tr` of the reference (mm^-1).
    sigma_tr: f64,
    /// Where shadow rays start (mm).
    shadow_start: f64,
}

impl Quadrature<'_> {
    /// The local scale of the integrand at distance `d` from `x_o` (module documentation), widened
    /// beyond [`DECAY_START`] diffusion lengths by [`decay_growth`].
    fn scale(&self, d: f64) -> f64 {
        let scale = self.core.max(d / (1.0 + self.sigma_tr * d));
        if self.settings.decay {
            scale * decay_growth(self.sigma_tr * d)
        } else {
            scale
        }
    }

    /// Whether the point `x` on a lit triangle sees the light.
    fn sees_light(&self, x: DVec3) -> bool {
        !self.settings.shadows
            || self
                .mesh
                .intersect(x, self.w_l, self.shadow_start, f64::INFINITY)
                .is_none()
    }

    /// The points of incidence of the pixel at `xo`, in a fixed order (the tree's, depth first).
    fn samples(&self, xo: DVec3) -> Vec<MeshSample> {
        let mut out = Vec::new();
        let Some(root) = self.nodes.len().checked_sub(1) else {
            return out;
        };
        let mut stack = vec![root];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i];
            // The distance from x_o to the node's bounding sphere (0 inside it).
            let d = ((node.center - xo).length() - node.radius).max(0.0);
            match node.kind {
                NodeKind::Leaf(t) => self.triangle(&self.lit[t], xo, &mut out),
                NodeKind::Inner(..) if node.radius <= self.settings.ratio * self.scale(d) => {
                    out.extend(node.points.iter().filter(|p| p.weight > 0.0));
                }
                NodeKind::Inner(a, b) => stack.extend([b, a]),
            }
        }
        out
    }

    /// The points of a lit triangle: subdivided until each piece is small against the local scale,
    /// the Dunavant rule on each, every point tested for a shadow.
    fn triangle(&self, lit: &Lit, xo: DVec3, out: &mut Vec<MeshSample>) {
        let mut stack = vec![(lit.corners, 0u32)];
        while let Some((c, depth)) = stack.pop() {
            let g = (c[0] + c[1] + c[2]) / 3.0;
            let h = c.iter().map(|&v| (v - g).length()).fold(0.0, f64::max);
            let d = ((g - xo).length() - h).max(0.0);
            if h > self.settings.ratio * self.scale(d) && depth < self.settings.max_depth {
                let [ab, bc, ca] = [
                    (c[0] + c[1]) * 0.5,
                    (c[1] + c[2]) * 0.5,
                    (c[2] + c[0]) * 0.5,
                ];
                stack.extend([
                    ([ab, bc, ca], depth + 1),
                    ([c[2], ca, bc], depth + 1),
                    ([c[1], bc, ab], depth + 1),
                    ([c[0], ab, ca], depth + 1),
                ]);
                continue;
            }
            let area = 0.5 * (c[1] - c[0]).cross(c[2] - c[0]).length();
            for (a, w) in DUNAVANT4 {
                let b = 1.0 - 2.0 * a;
                for [u, v, s] in [[a, a, b], [a, b, a], [b, a, a]] {
                    let xi = u * c[0] + v * c[1] + s * c[2];
                    if self.sees_light(xi) {
                        out.push(MeshSample {
                            xi,
                            ni: lit.normal,
                            weight: lit.density * area * w,
                        });
                    }
                }
            }
        }
    }
}

/// Build the tree over the lit triangles `idx` (indices into `lit`), appending nodes to `nodes`
/// children first; returns the index of the subtree's root and its moments.
fn build_tree(lit: &[Lit], idx: &mut [usize], nodes: &mut Vec<Node>) -> (usize, Moments) {
    let centroid = |t: &Lit| (t.corners[0] + t.corners[1] + t.corners[2]) / 3.0;
    let weight = |t: &Lit| {
        let area = 0.5 * (t.corners[1] - t.corners[0]).cross(t.corners[2] - t.corners[0]);
        (t.density * area.length(), area.length())
    };
    if let [t] = idx {
        let tri = &lit[*t];
        let g = centroid(tri);
        let (w, _) = weight(tri);
        let w = if tri.centroid_lit { w } else { 0.0 };
        let m = Moments::triangle(tri.corners, tri.normal, w);
        let radius = tri
            .corners
            .iter()
            .map(|&v| (v - g).length())
            .fold(0.0, f64::max);
        nodes.push(Node {
            center: g,
            radius,
            points: [MeshSample {
                xi: g,
                ni: tri.normal,
                weight: 0.0,
            }; 6],
            kind: NodeKind::Leaf(*t),
        });
        return (nodes.len() - 1, m);
    }
    // The median split along the longest side of the centroids' bounding box.
    let (lo, hi) = idx
        .iter()
        .fold(([i64::MAX; 3], [i64::MIN; 3]), |(lo, hi), &t| {
            let k = lit[t].key;
            (
                std::array::from_fn(|j| lo[j].min(k[j])),
                std::array::from_fn(|j| hi[j].max(k[j])),
            )
        });
    // The first of the longest sides (an exact comparison of integers).
    let extent: [i64; 3] = std::array::from_fn(|j| hi[j] - lo[j]);
    let axis = (0..3).fold(0, |best, j| if extent[j] > extent[best] { j } else { best });
    let half = idx.len() / 2;
    idx.select_nth_unstable_by(half, |&a, &b| {
        (lit[a].key[axis], a).cmp(&(lit[b].key[axis], b))
    });
    let (left, right) = idx.split_at_mut(half);
    let (a, ma) = build_tree(lit, left, nodes);
    let (b, mb) = build_tree(lit, right, nodes);
    let m = ma.add(mb);
    // The bounding sphere about the area centroid of the children's centres, enclosing both.
    let (wa, wb) = (subtree_area(lit, left), subtree_area(lit, right));
    let center = (nodes[a].center * wa + nodes[b].center * wb) / (wa + wb);
    let radius = ((nodes[a].center - center).length() + nodes[a].radius)
        .max((nodes[b].center - center).length() + nodes[b].radius);
    let points = if m.w > 0.0 {
        m.sigma_points()
    } else {
        [MeshSample {
            xi: center,
            ni: DVec3::Z,
            weight: 0.0,
        }; 6]
    };
    nodes.push(Node {
        center,
        radius,
        points,
        kind: NodeKind::Inner(a, b),
    });
    (nodes.len() - 1, m)
}

/// The total area of the lit triangles `idx`.
fn subtree_area(lit: &[Lit], idx: &[usize]) -> f64 {
    idx.iter()
        .map(|&t| {
            let c = lit[t].corners;
            0.5 * (c[1] - c[0]).cross(c[2] - c[0]).length()
        })
        .sum()
}

/// The view of pixel `(row, column)` on the mesh through its centre (`None`: background, or a first
/// crossing that leaves the object, i.e. a camera inside it).
fn mesh_view(
    scene: &Scene,
    mesh: &Mesh,
    reach: f64,
    row: usize,
    column: usize,
) -> Option<SurfaceView> {
    let ray = scene.camera.ray(DVec3::ZERO, row, column, 0.5, 0.5);
    // An orthographic ray starts in the plane through the origin: moved back by `reach` (beyond the
    // whole mesh), so that it meets the mesh from outside.
    let origin = match scene.camera.projection {
        Projection::Orthographic { .. } => ray.origin - reach * ray.dir,
        Projection::Pinhole { .. } => ray.origin,
    };
    let hit = mesh.intersect(origin, ray.dir, 0.0, f64::INFINITY)?;
    hit.entering.then_some(SurfaceView {
        xo: hit.point,
        no: hit.normal,
        wo: -ray.dir,
    })
}

impl MeshIntegral {
    /// The image integral of `mesh` seen in `scene` (its camera, light, `eta` and pixel mapping, about
    /// the origin of the mesh's coordinates), with the quadrature of `settings` chosen for `reference`.
    ///
    /// Refused: invalid settings, a light that is not directional, a scene whose pixels are the means
    /// of several points, a mesh that no pixel's centre ray hits.
    pub fn new(
        scene: &Scene,
        mesh: &Mesh,
        settings: MeshQuadrature,
        reference: &Material,
    ) -> Result<Self, ForwardError> {
        Self::build(scene, Arc::new(mesh.clone()), settings, reference)
    }

    /// As [`MeshIntegral::new`] with a shared mesh (not copied).
    pub fn build(
        scene: &Scene,
        mesh: Arc<Mesh>,
        settings: MeshQuadrature,
        reference: &Material,
    ) -> Result<Self, ForwardError> {
        settings.validate()?;
        if scene.point_scene().is_some() {
            return Err(ForwardError::PointPixels(scene.points_per_side()));
        }
        let (w_l, irradiance) = scene
            .directional_light()
            .ok_or(ForwardError::UnsupportedLight("constant"))?;
        let (width, height) = (scene.camera.width, scene.camera.height);
        let (lo, hi) = mesh.bounds();
        let reach = 2.0 * lo.length().max(hi.length()) + 1.0;
        let views: Vec<Option<SurfaceView>> = (0..width * height)
            .into_par_iter()
            .map(|k| mesh_view(scene, &mesh, reach, k / width, k % width))
            .collect();
        if views.iter().all(Option::is_none) {
            return Err(ForwardError::MeshNotSeen);
        }
        let quadrature = Self::quadrature(scene, &mesh, settings, reference, w_l, irradiance);
        let pixels: Vec<MeshPixel> = views
            .par_iter()
            .enumerate()
            .filter_map(|(k, v)| v.map(|view| (k, view)))
            .map(|(k, view)| MeshPixel {
                geometry: PixelGeometry::new(k, view, scene.eta),
                samples: quadrature.samples(view.xo),
            })
            .collect();
        Ok(Self {
            scene: scene.clone(),
            mesh,
            settings,
            reference: *reference,
            w_l,
            mask: views.iter().map(Option::is_some).collect(),
            pixels: Arc::new(pixels),
        })
    }

    /// The lit triangles, their tree and the reference's scales.
    fn quadrature<'a>(
        scene: &Scene,
        mesh: &'a Mesh,
        settings: MeshQuadrature,
        reference: &Material,
        w_l: DVec3,
        irradiance: f64,
    ) -> Quadrature<'a> {
        let (lo, hi) = mesh.bounds();
        let (middle, grid) = ((lo + hi) * 0.5, KEY_GRID * (hi - lo).length());
        let c = reference.coefficients();
        let mut q = Quadrature {
            mesh,
            w_l,
            lit: Vec::new(),
            nodes: Vec::new(),
            settings,
            core: on_scale_grid(1.0 / c.sigma_t_p),
            sigma_tr: on_scale_grid(c.sigma_tr),
            shadow_start: SHADOW_START * (hi - lo).length(),
        };
        let candidates: Vec<usize> = (0..mesh.triangles().len())
            .filter(|&t| mesh.normals()[t].dot(w_l) > 0.0)
            .collect();
        q.lit = candidates
            .par_iter()
            .map(|&t| {
                let corners = mesh.triangles()[t].map(|k| mesh.vertices()[k]);
                let normal = mesh.normals()[t];
                let cos = normal.dot(w_l);
                let g = (corners[0] + corners[1] + corners[2]) / 3.0;
                let key = ((g - middle) / grid).round();
                Lit {
                    // In range: |g - middle| / grid <= 1e9 / 2.
                    key: [key.x as i64, key.y as i64, key.z as i64],
                    corners,
                    normal,
                    density: irradiance * fresnel::transmittance_external(scene.eta, cos) * cos,
                    centroid_lit: q.sees_light(g),
                }
            })
            .collect();
        let mut idx: Vec<usize> = (0..q.lit.len()).collect();
        let mut nodes = Vec::with_capacity(2 * idx.len());
        if !idx.is_empty() {
            build_tree(&q.lit, &mut idx, &mut nodes);
        }
        q.nodes = nodes;
        q
    }

    /// The scene (its camera, light, `eta` and pixel mapping).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The mesh.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// The mesh, shared (to build the integral again at another reference).
    pub fn shared_mesh(&self) -> Arc<Mesh> {
        self.mesh.clone()
    }

    /// The quadrature's settings.
    pub fn settings(&self) -> &MeshQuadrature {
        &self.settings
    }

    /// The reference material the quadrature was chosen for.
    pub fn reference(&self) -> &Material {
        &self.reference
    }

    /// The mask of the pixels whose centre ray hits the mesh, row-major.
    pub fn mask(&self) -> &[bool] {
        &self.mask
    }

    /// The number of pixels that see the mesh.
    pub fn computed_pixels(&self) -> usize {
        self.pixels.len()
    }

    /// The total number of points of incidence over the pixels.
    pub fn sample_count(&self) -> usize {
        self.pixels.iter().map(|p| p.samples.len()).sum()
    }

    /// Every computed pixel's geometry and points of incidence, in image order (for cross-checks).
    pub fn pixel_samples(&self) -> Vec<(PixelGeometry, &[MeshSample])> {
        self.pixels
            .iter()
            .map(|p| (p.geometry, p.samples.as_slice()))
            .collect()
    }

    /// `T21 sum_k weight_k S_d(x_i,k; x_o)` of one pixel, in order.
    fn pixel_sum<T: Scalar, M: BssrdfModel>(
        &self,
        model: &M,
        c: &Coefficients<T>,
        px: &MeshPixel,
    ) -> T {
        let view = px.geometry.view;
        let mut sum = T::from(0.0);
        for s in &px.samples {
            let q = Query {
                xi: Vector::splat(s.xi),
                ni: Vector::splat(s.ni),
                wi: Vector::splat(self.w_l),
                xo: Vector::splat(view.xo),
                no: Vector::splat(view.no),
                wo: Vector::splat(view.wo),
            };
            sum += model.sd(c, &q) * s.weight;
        }
        sum * px.geometry.t21
    }

    /// The value of every image pixel (background 0), over any scalar type, computed in parallel over
    /// pixels and identical whatever the thread count.
    pub fn evaluate<T: Scalar, M: BssrdfModel>(&self, model: &M, c: &Coefficients<T>) -> Vec<T> {
        let computed: Vec<(usize, T)> = self
            .pixels
            .par_iter()
            .map(|px| (px.geometry.index, self.pixel_sum(model, c, px)))
            .collect();
        let mut out = vec![T::from(0.0); self.mask.len()];
        for (k, v) in computed {
            out[k] = v;
        }
        out
    }

    fn image_of(&self, values: Vec<f64>) -> Image {
        Image {
            width: self.scene.camera.width,
            height: self.scene.camera.height,
            values,
            mask: self.mask.clone(),
        }
    }

    /// The predicted image for `material`.
    pub fn image<M: BssrdfModel>(&self, model: &M, material: &Material) -> Image {
        self.image_of(self.evaluate(model, &material.coefficients()))
    }

    /// The predicted image and its derivatives with respect to `sigma_a` and `sigma_s`, in one pass
    /// over a 2-gradient dual number.
    pub fn image_and_jacobian<M: BssrdfModel>(
        &self,
        model: &M,
        material: &Material,
    ) -> (Image, [Image; 2]) {
        let c = derivatives::seed_sigma(material).coefficients();
        let values: Vec<Grad2> = self.evaluate(model, &c);
        let parts: Vec<[f64; 2]> = values.iter().map(grad2_parts).collect();
        (
            self.image_of(values.iter().map(|v| v.re).collect()),
            [
                self.image_of(parts.iter().map(|p| p[0]).collect()),
                self.image_of(parts.iter().map(|p| p[1]).collect()),
            ],
        )
    }
}
