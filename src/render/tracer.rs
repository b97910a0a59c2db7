//! The camera-side volumetric path tracer of the homogeneous sphere, with next-event estimation to the
//! refracted beam (directional light) or an exit score (constant environment).
//!
//! One camera path, in the steps of the design note (section 5):
//!
//! 1. Enter at `x_o`: refract into the sphere with weight `beta = (1 - F(x_o)) / eta^2`. The reflected
//!    branch carries only the glint, which is not part of the image.
//! 2. Sample a free flight `t ~ sigma_t exp(-sigma_t t)` and compare it with the distance `t_b` to the
//!    boundary.
//! 3. `t < t_b`: a scattering vertex `y`. Multiply `beta` by the albedo `sigma_s / sigma_t` and add
//!    `beta sum_k sum_rays p(d_k . -d) E_k(y)` (the beam connection; directional light), then sample the
//!    next direction from the phase function.
//! 4. `t >= t_b`: an internal boundary hit. With a constant environment add
//!    `beta (1 - F_i) eta^2 L_env` (after at least one scattering); then `beta *= F_i` and reflect (the
//!    transmitted branch has been scored). Under total internal reflection (`F_i = 1`) whole chords of the
//!    same orbit are skipped analytically.
//! 5. A weight window on `beta eta^2 I(y) / I(x_o)` (the path's weight as radiance in air, times the
//!    ratio of an importance proxy `I` at the vertex and at the entry point): Russian roulette below
//!    [`ROULETTE_WEIGHT`], splitting above [`SPLIT_WEIGHT`]. In a thick sphere this ends paths that wander
//!    deep, away from the lit layer, and multiplies those that come from a dark entry point toward it.
//!
//! Two further Russian roulettes keep the cost of the beam connection bounded without bias: a chord `k`
//! whose attenuation `exp(-sigma_t s)` is provably below [`CONNECT_THRESHOLD`] at `y` is evaluated with
//! probability `bound / CONNECT_THRESHOLD` (and weight its inverse), and a chord that carries little of
//! the local light is evaluated with the probability of [`ChordShares`] (or, without that table, chords
//! beyond [`DETERMINISTIC_CHORDS`] are evaluated in turn with probability [`CHORD_CONTINUATION`] each).
//! Where a segment is optically thin the collision is forced ([`FORCE_BELOW`]).

use super::beam::{Beam, BeamRay};
use super::importance::Importance;
use super::phase::Phase;
use super::shares::ChordShares;
use crate::fresnel;
use crate::mesh::{Hit, Mesh};
use crate::rng::Rng;
use glam::DVec3;
use rand::RngExt;
use std::f64::consts::PI;
use std::sync::Arc;

/// Beam connections whose attenuation bound `exp(-sigma_t s_min)` is at least this are always made;
/// weaker ones by Russian roulette with probability `bound / CONNECT_THRESHOLD`. A connection made with
/// probability `q < 1` contributes at most `CONNECT_THRESHOLD` times its geometric factor, so the deep
/// vertices (the bulk of a thick sphere's vertices) skip the root finding at little cost in variance. But
/// the weight `1/q` also multiplies the rare huge values near fold caustics and the axis. Measured on the
/// default scene (`examples/render_tune.rs`): this roulette makes a render 6.6 times faster at R = 100 mm
/// and 1.5 times at R = 10 mm; a threshold of 0.5 was 1.2 times faster still at R = 10 mm but made the
/// fireflies 2-4 times worse. 0.05 keeps the connections at the first chord's fold (about
/// `s_min = 0.8 R`) deterministic for `sigma_t R` up to about 3.7.
pub const CONNECT_THRESHOLD: f64 = 0.05;

/// Chords `k <= 6` are always evaluated; further ones by Russian roulette (design note, section 7: the
/// root finding costs grow like `K^2`, and thin spheres need many chords).
pub const DETERMINISTIC_CHORDS: usize = 6;

/// The probability of evaluating chord `k + 1` after chord `k` beyond [`DETERMINISTIC_CHORDS`].
pub const CHORD_CONTINUATION: f64 = 0.5;

/// Russian roulette keeps a path with probability `min(1, beta eta^2 / ROULETTE_WEIGHT)`: paths whose
/// weight as radiance in air is below this are thinned, and the survivors carry it.
pub const ROULETTE_WEIGHT: f64 = 0.5;

/// A path whose weight window `beta eta^2 I(y) / I(x_o)` exceeds this at a scattering vertex is split
/// into `floor(window)` copies of a fraction of the weight each (at most [`MAX_SPLIT`]), so that paths that
/// move from a dark entry point toward the lit region are followed more often.
pub const SPLIT_WEIGHT: f64 = 2.0;

/// The most copies one split makes.
pub const MAX_SPLIT: usize = 8;

/// The most copies all splits of one camera sample make together (it bounds the cost of a sample).
pub const MAX_COPIES: usize = 256;

/// Free flights on segments whose scattering probability `1 - exp(-sigma_t t_b)` is below this are
/// forced to collide (with a copy of the path taking the boundary branch): in a thin sphere most camera
/// rays would otherwise cross without scattering and score nothing.
pub const FORCE_BELOW: f64 = 0.5;

/// The light the paths connect to.
#[derive(Debug, Clone)]
pub enum Source {
    /// A directional light, through its refracted beam.
    Beam(Box<Beam>),
    /// A uniform environment of this radiance.
    Environment(f64),
    /// A directional light seen through an index-matched boundary (a mesh at `eta = 1`): the light
    /// reaching an interior point is the parallel beam attenuated along the straight shadow ray, whose
    /// length inside the medium may be in several pieces (a non-convex mesh).
    Parallel {
        /// Unit vector toward the light, `w_L`.
        direction: DVec3,
        /// Irradiance on a plane perpendicular to the beam, `E0`.
        irradiance: f64,
    },
}

/// A closed triangle mesh as the medium's boundary, with the offset of every ray query that starts on
/// it (docs/meshes.md): a query from a point just put on a triangle starts at `t > eps`, so that it
/// cannot find the same triangle again at a rounding-sized distance.
#[derive(Debug, Clone)]
pub struct MeshBoundary {
    /// The mesh.
    pub mesh: Arc<Mesh>,
    /// `1e-9` times the diagonal of the mesh's bounding box (mm).
    pub eps: f64,
}

impl MeshBoundary {
    /// The boundary of `mesh`.
    pub fn new(mesh: Arc<Mesh>) -> Self {
        let (lo, hi) = mesh.bounds();
        // The new origin lies within ~1e-16 of the scene's size of the triangle just crossed; 1e-9 of
        // the diagonal is far above that and far below any feature of a valid mesh.
        let eps = 1e-9 * (hi - lo).length();
        Self { mesh, eps }
    }

    /// The next crossing of the surface from `p` (on it or inside) along the unit direction `d`.
    #[inline]
    pub fn next(&self, p: DVec3, d: DVec3) -> Option<Hit> {
        self.mesh.intersect(p, d, self.eps, f64::INFINITY)
    }

    /// The length of the ray from `p` along the unit direction `d` that lies inside the medium: the
    /// sum of its segments that end in an exit (`!entering`), through every exit and re-entry of a
    /// non-convex mesh.
    pub fn inside_length(&self, mut p: DVec3, d: DVec3) -> f64 {
        let mut length = 0.0;
        while let Some(hit) = self.next(p, d) {
            if !hit.entering {
                length += hit.t;
            }
            p = hit.point;
        }
        length
    }
}

/// The homogeneous medium and its boundary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Medium {
    /// Centre of the sphere (a mesh's: the origin of its coordinates; [`Tracer::mesh`]).
    pub center: DVec3,
    /// Radius `R` (a mesh's: the radius about the origin within which it lies).
    pub radius: f64,
    /// Relative index of refraction, `eta >= 1`.
    pub eta: f64,
    /// Extinction coefficient `sigma_t = sigma_a + sigma_s`.
    pub sigma_t: f64,
    /// Single-scattering albedo `sigma_s / sigma_t`.
    pub albedo: f64,
    /// The phase function.
    pub phase: Phase,
    /// The diffusion's effective transport coefficient `sigma_tr = sqrt(3 sigma_a sigma_t')`, for the
    /// importance proxy of the weight window.
    pub sigma_tr: f64,
    /// The transport mean free path `1/sigma_t'`.
    pub transport_mean_free_path: f64,
}

/// The state of a camera path between two events.
#[derive(Debug, Clone, Copy)]
struct PathState {
    /// The current point.
    p: DVec3,
    /// The direction of travel.
    d: DVec3,
    /// The path's weight (throughput over density).
    beta: f64,
    /// The scattering vertices so far.
    vertices: u32,
    /// The length travelled inside the medium so far (mm).
    length: f64,
    /// A free flight already sampled (after a skip of total internal reflections).
    pending_flight: Option<f64>,
    /// Where the current segment starts at a scattering vertex and runs straight: the phase function
    /// between the direction into that vertex and `d` (for the weights of multiple importance
    /// sampling with the beam points, [`Tracer::beam_points`]); `None` after the entry or a reflection.
    straight_phase: Option<f64>,
}

/// The result of one camera path.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PathSample {
    /// The radiance estimate (in air, toward the camera).
    pub value: f64,
    /// The number of scattering vertices of the path.
    pub vertices: u32,
}

/// Where the scored contributions of camera paths go.
///
/// Every contribution is `c = C sigma_s^n exp(-sigma_t l)` for a path with `n` scattering events and a
/// total length `l` inside the medium (the camera-side segments up to the scoring vertex, plus the beam
/// ray from its entry point to that vertex), with `C` independent of the coefficients: so a sink can
/// keep the value only ([`PathSample`]), its derivatives (`dc/dsigma_a = -l c`,
/// `dc/dsigma_s = (n / sigma_s - l) c`), or the triple itself for reweighting to other coefficients.
pub trait Score {
    /// Add the contribution `c` of a path with `n` scattering events and length `l` (mm) in the medium.
    fn add(&mut self, c: f64, n: u32, l: f64);
}

impl Score for PathSample {
    #[inline]
    fn add(&mut self, c: f64, _n: u32, _l: f64) {
        self.value += c;
    }
}

/// The tracer: the medium, the light, and the highest scattering order that is scored.
#[derive(Debug, Clone)]
pub struct Tracer {
    /// The medium.
    pub medium: Medium,
    /// The light.
    pub source: Source,
    /// Only light scattered at most this many times is scored (`u32::MAX`: all orders).
    pub max_order: u32,
    /// The importance proxy of the weight window (`None`: 1 everywhere, plain Russian roulette).
    pub importance: Option<Importance>,
    /// The local evaluation probabilities of the chords (`None`: chords beyond
    /// [`DETERMINISTIC_CHORDS`] by [`CHORD_CONTINUATION`]).
    pub shares: Option<ChordShares>,
    /// Collisions are forced on segments whose scattering probability is below this ([`FORCE_BELOW`];
    /// 0 turns forcing off).
    pub force_below: f64,
    /// Beam connections with an attenuation bound below this are made by Russian roulette
    /// ([`CONNECT_THRESHOLD`]; 0 makes every connection).
    pub connect_threshold: f64,
    /// A second strategy for every vertex after the first, combined with the beam connection by
    /// multiple importance sampling (the balance heuristic): at every scattering vertex a point of the
    /// beam is sampled with a density proportional to its fluence ([`Beam::sample_point`]) and joined
    /// to the vertex by a straight segment. It removes the spikes of the beam's fold caustics and axis
    /// from the vertices it can reach (docs/renderer.md, "Beam points"). Off by default
    /// ([`crate::render::Renderer::new`]): in the thin sphere it was measured on it did not shorten the
    /// time to a given standard error.
    pub beam_points: bool,
    /// The boundary where it is a mesh (`None`: the sphere of [`Medium`]). The mesh's paths are
    /// index-matched (`eta = 1`, [`crate::render::Renderer::new`]): at the boundary a path leaves, and
    /// goes on in a straight line to wherever it enters the mesh again.
    pub mesh: Option<MeshBoundary>,
}

impl Tracer {
    /// An estimate of the radiance leaving the surface point `xo` (outward normal `no`) toward the unit
    /// direction `wo` (with `no . wo > 0`), from light that scattered at least once inside the sphere.
    pub fn radiance(&self, xo: DVec3, no: DVec3, wo: DVec3, rng: &mut Rng) -> PathSample {
        let mut out = PathSample::default();
        let vertices = self.trace(xo, no, wo, rng, &mut out);
        out.vertices = vertices;
        out
    }

    /// The camera path of [`Tracer::radiance`], with every contribution handed to `score` with its
    /// number of scattering events and its length in the medium; returns the number of scattering
    /// vertices of the path (and of its copies).
    pub fn trace<S: Score>(
        &self,
        xo: DVec3,
        no: DVec3,
        wo: DVec3,
        rng: &mut Rng,
        score: &mut S,
    ) -> u32 {
        let eta = self.medium.eta;
        let cos_o = no.dot(wo);
        if cos_o <= 0.0 {
            return 0;
        }
        // 1. Refract into the sphere: L_air = T L_inside / eta^2 (a mesh is index-matched: straight on).
        let start = PathState {
            p: xo,
            d: match self.mesh {
                None => refract_in(-wo, no, cos_o, eta),
                Some(_) => -wo,
            },
            beta: fresnel::transmittance_external(eta, cos_o) / (eta * eta),
            vertices: 0,
            length: 0.0,
            pending_flight: None,
            straight_phase: None,
        };
        // The weight window is relative to the importance of the point of entry.
        let reference = self.importance(xo);
        let mut copies = Vec::new();
        let mut budget = MAX_COPIES;
        let mut vertices = 0;
        let mut next = Some(start);
        while let Some(state) = next.take().or_else(|| copies.pop()) {
            vertices += self.walk(state, reference, &mut copies, &mut budget, score, rng);
        }
        vertices
    }

    /// The importance proxy `I(y)` of the weight window ([`Importance`]), or 1 without one.
    #[inline]
    pub fn importance(&self, y: DVec3) -> f64 {
        match &self.importance {
            Some(table) => table.at(y),
            None => 1.0,
        }
    }

    /// Follow one path (or copy of a path) to its end, scoring into `score`; copies made by splitting go
    /// on `copies` while `budget` lasts. Returns the scattering vertices of this path.
    ///
    /// Each turn of the loop is one event, in the steps of the module documentation: the free flight
    /// (step 2, [`Tracer::free_flight`]), then either a scattering vertex (step 3, scored by
    /// [`Tracer::score_vertex`]) with its weight window (step 5, [`Tracer::split_or_thin`]), or an
    /// internal boundary hit (step 4, [`Tracer::reflect`]) with its Russian roulette (step 5).
    fn walk<S: Score>(
        &self,
        mut s: PathState,
        reference: f64,
        copies: &mut Vec<PathState>,
        budget: &mut usize,
        score: &mut S,
        rng: &mut Rng,
    ) -> u32 {
        let Medium {
            center,
            radius,
            eta,
            albedo,
            phase,
            ..
        } = self.medium;
        let eta2 = eta * eta;
        let mut vertices = 0;
        loop {
            // 2. Free flight and distance to the boundary.
            let t_b = match &self.mesh {
                None => exit_distance(s.p - center, s.d, radius),
                Some(m) => match m.next(s.p, s.d) {
                    Some(hit) => hit.t,
                    // A closed watertight mesh has a crossing ahead of every inside point; without one
                    // (a point rounded onto the outside of a face) the path has left: it ends.
                    None => return vertices,
                },
            };
            let t = self.free_flight(&mut s, t_b, copies, budget, rng);
            if t < t_b {
                // 3. A scattering vertex.
                s.vertices += 1;
                vertices += 1;
                if s.vertices > self.max_order {
                    return vertices;
                }
                s.p += t * s.d;
                s.length += t;
                s.beta *= albedo;
                // The density of this vertex under free-flight sampling from the previous one (per unit
                // volume), where the beam points could have made it too.
                let straight = s.straight_phase.map(|phase| {
                    phase * self.medium.sigma_t * (-self.medium.sigma_t * t).exp() / (t * t)
                });
                self.score_vertex(&s, straight, score, rng);
                if self.beam_points && s.vertices < self.max_order {
                    self.score_beam_point(&s, score, rng);
                }
                // 5. The weight window: split a path whose weight times importance has grown, thin one
                //    whose weight times importance has fallen.
                if !self.split_or_thin(&mut s, reference, copies, budget, rng) {
                    return vertices;
                }
                let d = phase.sample(s.d, rng.random(), rng.random());
                s.straight_phase = self.beam_points.then(|| phase.eval(s.d.dot(d)));
                s.d = d;
            } else {
                // 4. An internal boundary hit.
                let goes_on = match &self.mesh {
                    None => self.reflect(&mut s, t_b, score, rng),
                    Some(m) => self.pass_through(m, &mut s, t_b, score),
                };
                if !goes_on {
                    return vertices;
                }
                // 5. Russian roulette on the weight as radiance in air times the relative importance.
                let window = s.beta * eta2 * self.importance(s.p) / reference;
                if !roulette(&mut s.beta, window, rng) {
                    return vertices;
                }
            }
        }
    }

    /// Step 2: the free flight `t` of the path `s` on a segment of length `t_b` to the boundary (or the
    /// flight left pending by a skip of total internal reflections). Where the segment is optically thin
    /// the collision is forced: the path scatters on it with weight times P = 1 - exp(-sigma_t t_b), and
    /// a copy of weight times 1 - P goes on to the boundary (on `copies`, while `budget` lasts).
    #[inline(always)]
    fn free_flight(
        &self,
        s: &mut PathState,
        t_b: f64,
        copies: &mut Vec<PathState>,
        budget: &mut usize,
        rng: &mut Rng,
    ) -> f64 {
        let sigma_t = self.medium.sigma_t;
        match s.pending_flight.take() {
            Some(t) => t,
            None => {
                let optical = sigma_t * t_b;
                // 1 - exp(-optical) < force_below <= 1/2 needs optical < ln 2: skip the exponential.
                let scatter = if optical < std::f64::consts::LN_2 {
                    -(-optical).exp_m1()
                } else {
                    1.0
                };
                if scatter < self.force_below && *budget > 0 {
                    *budget -= 1;
                    copies.push(PathState {
                        beta: s.beta * (1.0 - scatter),
                        pending_flight: Some(f64::INFINITY),
                        ..*s
                    });
                    s.beta *= scatter;
                    -(-rng.random::<f64>() * scatter).ln_1p() / sigma_t
                } else {
                    -(-rng.random::<f64>()).ln_1p() / sigma_t
                }
            }
        }
    }

    /// Step 3: score the scattering vertex of the path `s` (its weight already multiplied by the
    /// albedo): with a directional light, the beam connection ([`Tracer::connect`]), each term with the
    /// path's scattering events and its length plus the beam ray's. With [`Tracer::beam_points`], a
    /// vertex that the beam points could also have made (`straight`: its free-flight density) weights
    /// every ray's term by the balance heuristic `p_flight / (p_flight + p_beam)`.
    #[inline(always)]
    fn score_vertex<S: Score>(
        &self,
        s: &PathState,
        straight: Option<f64>,
        score: &mut S,
        rng: &mut Rng,
    ) {
        if let (
            Source::Parallel {
                direction,
                irradiance,
            },
            Some(mesh),
        ) = (&self.source, &self.mesh)
        {
            // The shadow ray toward the light: the beam travels along -w_L, the path came along d.
            let inside = mesh.inside_length(s.p, *direction);
            let c = s.beta
                * self.medium.phase.eval(direction.dot(s.d))
                * irradiance
                * (-self.medium.sigma_t * inside).exp();
            score.add(c, s.vertices, s.length + inside);
        }
        if let Source::Beam(beam) = &self.source {
            let (beta, n, length) = (s.beta, s.vertices, s.length);
            let mis = straight.filter(|_| self.beam_points);
            self.connect(beam, s.p, -s.d, rng, |c, ray| {
                let weight = match mis {
                    Some(flight) => flight / (flight + beam.point_density(ray)),
                    None => 1.0,
                };
                score.add(beta * c * weight, n, length + ray.path_length);
            });
        }
    }

    /// The beam points' strategy at the scattering vertex `y` of the path `s` (its weight multiplied by
    /// the albedo, `d` the direction into `y`): a point `x` of the beam sampled with density `p_beam`
    /// proportional to the fluence of its ray ([`Beam::sample_point`]), the next vertex of the path
    /// there. Its term is the integrand of that vertex,
    /// `beta p(d . w) exp(-sigma_t r) / r^2 sigma_s p(d_k . -w) E_k(x)` (`w` from `y` to `x`, `r` the
    /// distance), times the balance heuristic over its density: divided by `p_flight + p_beam`, with
    /// `p_flight = p(d . w) sigma_t exp(-sigma_t r) / r^2` the density with which the free flight from
    /// `y` makes the same vertex. `E_k / p_beam` is bounded, so a caustic's spike is not in it.
    #[inline]
    fn score_beam_point<S: Score>(&self, s: &PathState, score: &mut S, rng: &mut Rng) {
        let Source::Beam(beam) = &self.source else {
            return;
        };
        let Some(point) =
            beam.sample_point([rng.random(), rng.random(), rng.random(), rng.random()])
        else {
            return;
        };
        let Medium {
            sigma_t,
            albedo,
            phase,
            ..
        } = self.medium;
        let to = point.position - s.p;
        let r2 = to.length_squared();
        if r2 == 0.0 {
            return;
        }
        let r = r2.sqrt();
        let w = to / r;
        let geometry = phase.eval(s.d.dot(w)) * (-sigma_t * r).exp() / r2;
        let flight = sigma_t * geometry;
        let value = s.beta
            * geometry
            * albedo
            * sigma_t
            * phase.eval(-point.ray.direction.dot(w))
            * point.ray.irradiance
            / (flight + point.density);
        if value > 0.0 && value.is_finite() {
            score.add(value, s.vertices + 1, s.length + r + point.ray.path_length);
        }
    }

    /// Step 5 at a scattering vertex: the weight window `beta eta^2 I(y) / I(x_o)` of the path `s`
    /// (`reference` is `I(x_o)`). Above [`SPLIT_WEIGHT`] the path is split into copies of a fraction of
    /// its weight each, every copy but the path itself with its next direction sampled from the phase
    /// function and put on `copies` (as many as `budget` allows); otherwise it goes through the Russian
    /// roulette. Returns whether the path goes on.
    #[inline(always)]
    fn split_or_thin(
        &self,
        s: &mut PathState,
        reference: f64,
        copies: &mut Vec<PathState>,
        budget: &mut usize,
        rng: &mut Rng,
    ) -> bool {
        let eta = self.medium.eta;
        let eta2 = eta * eta;
        let window = s.beta * eta2 * self.importance(s.p) / reference;
        if window > SPLIT_WEIGHT && *budget > 0 {
            let split = (window.floor() as usize).min(MAX_SPLIT).min(*budget + 1);
            *budget -= split - 1;
            s.beta /= split as f64;
            for _ in 1..split {
                let mut copy = *s;
                copy.d = self.medium.phase.sample(s.d, rng.random(), rng.random());
                copy.straight_phase = self
                    .beam_points
                    .then(|| self.medium.phase.eval(s.d.dot(copy.d)));
                copies.push(copy);
            }
            true
        } else {
            roulette(&mut s.beta, window, rng)
        }
    }

    /// Step 4: the path `s` hits the boundary after `t_b`. It is put back onto the surface (against
    /// drift); with a constant environment the transmitted branch is scored,
    /// `beta (1 - F_i) eta^2 L_env` (after at least one scattering); then `beta *= F_i` and the path is
    /// reflected, skipping whole chords under total internal reflection ([`Tracer::skip_orbit`]).
    /// Returns whether the path goes on (`false` when its weight is 0).
    #[inline(always)]
    fn reflect<S: Score>(&self, s: &mut PathState, t_b: f64, score: &mut S, rng: &mut Rng) -> bool {
        let Medium {
            center,
            radius,
            eta,
            ..
        } = self.medium;
        let eta2 = eta * eta;
        let hit = s.p + t_b * s.d - center;
        let n = hit / hit.length();
        s.p = center + radius * n;
        s.length += t_b;
        // d points outward here up to rounding; a cosine below 0 by rounding is grazing.
        let cos_i = s.d.dot(n).max(0.0);
        s.straight_phase = None;
        let f_i = fresnel::reflectance_internal(eta, cos_i);
        if let Source::Environment(radiance) = self.source
            && s.vertices >= 1
        {
            // L_inside = T eta^2 L_env.
            score.add(s.beta * (1.0 - f_i) * eta2 * radiance, s.vertices, s.length);
        }
        s.beta *= f_i;
        if s.beta == 0.0 {
            return false;
        }
        s.d -= 2.0 * cos_i * n;
        if f_i == 1.0 {
            self.skip_orbit(s, n, cos_i, rng);
        }
        true
    }

    /// Step 4 on an index-matched mesh: the path `s` leaves the medium after `t_b` and flies on in a
    /// straight line through air (no attenuation, nothing scattered); where it enters the mesh again
    /// (a non-convex mesh) it goes on from there, otherwise it escapes: with a constant environment it
    /// scores `beta L_env` (after at least one scattering), and it ends. Returns whether it goes on.
    #[inline]
    fn pass_through<S: Score>(
        &self,
        mesh: &MeshBoundary,
        s: &mut PathState,
        t_b: f64,
        score: &mut S,
    ) -> bool {
        s.p += t_b * s.d;
        s.length += t_b;
        s.straight_phase = None;
        match mesh.next(s.p, s.d) {
            Some(hit) => {
                s.p = hit.point;
                true
            }
            None => {
                if let Source::Environment(radiance) = self.source
                    && s.vertices >= 1
                {
                    score.add(s.beta * radiance, s.vertices, s.length);
                }
                false
            }
        }
    }

    /// Total internal reflection of the path `s` at the surface point of normal `n`, with the incidence
    /// cosine `cos_i` (its direction already reflected): every chord of this orbit ends in another one at
    /// the same angle, so the next free flight is sampled here and the whole chords it spans are skipped
    /// in one rotation about the orbit's axis (a grazing orbit would otherwise take ~1/cos chords per
    /// turn). The rest of the flight is left pending.
    #[inline]
    fn skip_orbit(&self, s: &mut PathState, n: DVec3, cos_i: f64, rng: &mut Rng) {
        let Medium {
            center,
            radius,
            sigma_t,
            ..
        } = self.medium;
        let flight = -(1.0 - rng.random::<f64>()).ln() / sigma_t;
        let chord = 2.0 * radius * cos_i;
        if flight >= chord && cos_i < 1.0 {
            let chords = (flight / chord).floor();
            let axis = n.cross(s.d).normalize();
            let angle = (chords * (PI - 2.0 * cos_i.acos())).rem_euclid(2.0 * PI);
            let (sin_a, cos_a) = angle.sin_cos();
            let rotate = |v: DVec3| v * cos_a + axis.cross(v) * sin_a;
            s.p = center + radius * rotate(n).normalize();
            s.d = rotate(s.d).normalize();
            s.length += chords * chord;
            s.pending_flight = Some(flight - chords * chord);
        } else {
            s.pending_flight = Some(flight);
        }
    }

    /// The beam connection at the vertex `y`: `sum_k sum_rays p(d_k . w_out) E_k(y)`, with the two
    /// Russian roulettes of the module documentation. Each ray's term goes to `add` with the ray (its
    /// path length from its entry point to `y`, its irradiance).
    fn connect(
        &self,
        beam: &Beam,
        y: DVec3,
        w_out: DVec3,
        rng: &mut Rng,
        mut add: impl FnMut(f64, &BeamRay),
    ) {
        let Some(m) = beam.meridional(y) else {
            return;
        };
        let phase = self.medium.phase;
        let sigma_t = beam.sigma_t();
        let shares = self.shares.as_ref().map(|s| s.at(y));
        // The attenuation bounds exp(-sigma_t s_min) of chord 0 and of chords k >= 1 (k shortest chords
        // plus the distance to the surface; Beam::shortest_path).
        let lit = (-sigma_t * beam.shortest_path(&m, 0)).exp();
        let surface =
            (-sigma_t * beam.shortest_path(&m, 1) + sigma_t * beam.shortest_chord()).exp();
        let reflected = (-sigma_t * beam.shortest_chord()).exp();
        let mut chord_weight = 1.0;
        for k in 0..=beam.truncation().k {
            let mut weight = 1.0;
            if let Some(q) = shares {
                // Where chord k carries little of the local light, evaluate it by Russian roulette.
                let q = f64::from(q[k]);
                if q < 1.0 {
                    if rng.random::<f64>() >= q {
                        continue;
                    }
                    weight /= q;
                }
            } else if k > DETERMINISTIC_CHORDS {
                if rng.random::<f64>() >= CHORD_CONTINUATION {
                    break;
                }
                chord_weight /= CHORD_CONTINUATION;
            }
            weight *= chord_weight;
            let bound = if k == 0 {
                lit
            } else {
                surface * reflected.powi(k as i32)
            };
            if bound < self.connect_threshold {
                let q = bound / self.connect_threshold;
                if rng.random::<f64>() >= q {
                    continue;
                }
                weight /= q;
            }
            beam.for_each_ray(&m, k, |ray| {
                add(
                    weight * phase.eval(ray.direction.dot(w_out)) * ray.irradiance,
                    &ray,
                );
            });
        }
    }
}

/// Russian roulette on a path of weight `beta` and weight window `window` (its weight as radiance in air
/// times the relative importance): below [`ROULETTE_WEIGHT`] it survives with probability
/// `window / ROULETTE_WEIGHT` and its weight is divided by that. Returns whether the path goes on.
#[inline]
fn roulette(beta: &mut f64, window: f64, rng: &mut Rng) -> bool {
    let survive = window / ROULETTE_WEIGHT;
    if survive < 1.0 {
        if rng.random::<f64>() >= survive {
            return false;
        }
        *beta /= survive;
    }
    true
}

/// The direction refracted into a medium of relative index `eta` from the incident unit direction `i`
/// (pointing into the surface), at a surface of outward normal `n` with `cos_o = -i . n > 0`.
#[inline]
pub fn refract_in(i: DVec3, n: DVec3, cos_o: f64, eta: f64) -> DVec3 {
    let sin2_t = (1.0 - cos_o * cos_o) / (eta * eta);
    // eta >= 1: no total internal reflection from outside; rounding can push 1 - sin^2 a hair below 0.
    let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
    i / eta + (cos_o / eta - cos_t) * n
}

/// The distance along the unit direction `d` from the point `oc` (relative to the centre, inside the
/// sphere or on it) to the sphere of radius `radius`.
#[inline]
pub fn exit_distance(oc: DVec3, d: DVec3, radius: f64) -> f64 {
    let b = oc.dot(d);
    // |oc| <= R inside; a point a rounding error outside counts as on the surface.
    let c = (oc.length_squared() - radius * radius).min(0.0);
    let root = (b * b - c).sqrt();
    if b <= 0.0 {
        root - b
    } else {
        // Heading outward: -c / (b + root) avoids the cancellation of root - b.
        -c / (b + root)
    }
}
