//! The scene: a body (a sphere or a closed triangle mesh), a light, a camera and the fixed material
//! constants, read from TOML.
//!
//! The format is that of `docs/scene-format.md`; every tool of the project (forward model, renderer,
//! fits) reads it, so that an image made by one can be fitted by another.
//!
//! | section | key | default | meaning |
//! |---|---|---|---|
//! | `[sphere]` | `radius` | required | radius `R` (mm), `> 0` |
//! | | `center` | `[0, 0, 0]` | centre (mm) |
//! | `[mesh]` | `path` | required | in place of `[sphere]`: a Wavefront OBJ file (mm), relative to the scene file's folder |
//! | `[light]` | `kind` | `"directional"` | `"directional"` or `"constant"` (uniform environment) |
//! | | `direction` | `[0, 0, 1]` | directional: unit vector from the scene **toward** the light |
//! | | `irradiance` | `1` | directional: irradiance on a plane perpendicular to the beam |
//! | | `radiance` | `1` | constant: the environment radiance |
//! | `[camera]` | `kind` | `"orthographic"` | `"orthographic"` or `"pinhole"` |
//! | | `direction` | `[sin 45, 0, cos 45]` | unit vector from the sphere centre **toward** the camera |
//! | | `up` | `[0, 1, 0]` | up vector (not parallel to `direction`) |
//! | | `width`, `height` | `128` | image size in pixels |
//! | | `extent` | `2.2 R` (required for a mesh) | orthographic: full width of the view (mm) |
//! | | `distance` | required for pinhole | pinhole: eye distance from the sphere centre (mm), `> R`, or from a mesh's origin (outside it) |
//! | | `fov_deg` | required for pinhole | pinhole: horizontal field of view (degrees), in (0, 180) |
//! | | `look_at` | the sphere's centre | the point at the frame's centre (mm): orthographic, the view is centred on it; pinhole, the optical axis runs from the eye toward it |
//! | | `frame` | `[bin width, bin height]` | the camera's whole frame in pixels, across which `extent` or `fov_deg` spans |
//! | | `crop` | `[0, 0]` | the frame's pixel `[column, row]` at the image's top-left corner |
//! | | `bin` | `1` | each image pixel is `bin x bin` pixels of the frame |
//! | | `pixel` | `"centre"` | what a frame pixel holds: its centre ray's radiance, or (`"area"`) its square's mean |
//! | `[material]` | `eta` | `1.33` | relative index of refraction, inside / outside |
//! | | `g` | `0` | mean cosine of the phase function |
//!
//! Missing sections take their defaults, so that the paper's scene needs only `[sphere] radius`.
//! Direction vectors are normalised on load; unknown keys are errors.

use crate::mesh::Mesh;
use glam::DVec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A scene that cannot be read or is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// The file cannot be read.
    #[error("cannot read the scene {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The system's message.
        message: String,
    },
    /// The TOML is malformed, or has an unknown key or a value of the wrong type.
    #[error("invalid scene TOML: {0}")]
    Toml(String),
    /// A value is out of its domain.
    #[error("invalid scene: `{key}` {problem}")]
    Invalid {
        /// The key, as `section.key`.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The mesh of a `[mesh]` section cannot be read or is not a valid closed mesh.
    #[error("invalid scene: `mesh.path` = {path}: {problem}")]
    Mesh {
        /// The OBJ file, as resolved against the scene file's folder.
        path: String,
        /// What is wrong with it ([`crate::mesh::MeshError`]'s message).
        problem: String,
    },
    /// A model or tool that works only on a sphere was given a mesh scene.
    #[error("{0} needs a [sphere] scene; mesh scenes are not yet supported by it")]
    NeedsSphere(&'static str),
}

fn invalid(key: &str, problem: impl Into<String>) -> SceneError {
    SceneError::Invalid {
        key: key.to_string(),
        problem: problem.into(),
    }
}

/// The sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre (mm).
    pub center: DVec3,
    /// Radius (mm).
    pub radius: f64,
}

impl Sphere {
    /// The outward unit normal at a point of the surface.
    #[inline]
    pub fn normal(&self, x: DVec3) -> DVec3 {
        (x - self.center) / self.radius
    }

    /// The nearest intersection distance `t > 0` of the ray `origin + t dir` (unit `dir`) with the
    /// sphere, from outside, or `None` if it misses. Numerically stable form of the quadratic.
    pub fn intersect(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let oc = origin - self.center;
        let b = oc.dot(dir);
        // Distance of the centre from the ray's line, squared, computed without cancellation.
        let perp = oc - b * dir;
        let disc = self.radius * self.radius - perp.length_squared();
        if disc <= 0.0 {
            return None;
        }
        let root = disc.sqrt();
        let (t0, t1) = (-b - root, -b + root);
        if t0 > 0.0 {
            Some(t0)
        } else if t1 > 0.0 {
            Some(t1)
        } else {
            None
        }
    }
}

/// The mesh of a `[mesh]` scene: the closed triangle mesh and the file it was read from.
#[derive(Debug, Clone)]
pub struct SceneMesh {
    /// The OBJ file, absolute (resolved against the scene file's folder, or the working directory for
    /// a scene given as text, then canonicalised), so that [`Scene::to_toml`] reloads from anywhere.
    pub path: PathBuf,
    /// The mesh (shared: a scene is cloned into every model of the image).
    pub mesh: Arc<Mesh>,
    /// The largest distance of a vertex from the origin of the mesh's coordinates (mm): every point of
    /// the mesh lies within it.
    pub radius: f64,
}

impl SceneMesh {
    /// The scene's mesh `mesh`, read from `path`.
    pub fn new(path: PathBuf, mesh: Mesh) -> Self {
        let radius = mesh
            .vertices()
            .iter()
            .map(|v| v.length())
            .fold(0.0, f64::max);
        Self {
            path,
            mesh: Arc::new(mesh),
            radius,
        }
    }
}

impl PartialEq for SceneMesh {
    fn eq(&self, other: &Self) -> bool {
        self.path == other.path
            && (Arc::ptr_eq(&self.mesh, &other.mesh)
                || (self.mesh.vertices() == other.mesh.vertices()
                    && self.mesh.triangles() == other.mesh.triangles()))
    }
}

/// The object of the scene: the homogeneous medium's boundary.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    /// A sphere (`[sphere]`).
    Sphere(Sphere),
    /// A closed, outward oriented triangle mesh (`[mesh]`).
    Mesh(SceneMesh),
}

/// Where a ray from outside meets the body: its distance, the point and the outward normal there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyHit {
    /// The distance along the ray (in units of its direction's length).
    pub t: f64,
    /// The point (mm).
    pub point: DVec3,
    /// The outward unit normal (a mesh's face normal).
    pub normal: DVec3,
}

impl Body {
    /// The origin of the pixel mapping: the sphere's centre, or the origin of the mesh's coordinates.
    pub fn origin(&self) -> DVec3 {
        match self {
            Body::Sphere(s) => s.center,
            Body::Mesh(_) => DVec3::ZERO,
        }
    }

    /// A radius about [`Body::origin`] within which the whole body lies: the sphere's radius, or the
    /// mesh's farthest vertex.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Body::Sphere(s) => s.radius,
            Body::Mesh(m) => m.radius,
        }
    }

    /// The first point where the ray `origin + t dir` (`t > 0`, unit `dir`, `origin` outside the body)
    /// enters the body, or `None` if it misses.
    pub fn intersect(&self, origin: DVec3, dir: DVec3) -> Option<BodyHit> {
        match self {
            Body::Sphere(s) => s.intersect(origin, dir).map(|t| {
                let point = origin + t * dir;
                BodyHit {
                    t,
                    point,
                    normal: s.normal(point),
                }
            }),
            Body::Mesh(m) => m
                .mesh
                .intersect(origin, dir, 0.0, f64::INFINITY)
                // From outside a closed outward mesh the first crossing enters; one that does not (a
                // ray grazing an edge at rounding level) is taken as a miss.
                .filter(|h| h.entering)
                .map(|h| BodyHit {
                    t: h.t,
                    point: h.point,
                    normal: h.normal,
                }),
        }
    }
}

/// The light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// A directional light: `L_i(w) = irradiance * delta(w - direction)`.
    Directional {
        /// Unit vector from the scene toward the light, `w_L`.
        direction: DVec3,
        /// Irradiance on a plane perpendicular to the beam.
        irradiance: f64,
    },
    /// A uniform environment of the given radiance.
    Constant {
        /// The radiance.
        radiance: f64,
    },
}

/// The projection of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Parallel rays along `-direction`; `extent` is the full width of the view (mm).
    Orthographic {
        /// Full width of the view (mm).
        extent: f64,
    },
    /// Rays from the eye at `center + distance * direction`, horizontal field of view `fov_deg`.
    Pinhole {
        /// Distance of the eye from the sphere centre (mm).
        distance: f64,
        /// Horizontal field of view (degrees).
        fov_deg: f64,
    },
}

/// The camera and its orthonormal frame.
///
/// The image is a window of the camera's frame: its pixel `(row, column)` covers the frame's pixels
/// from `crop + bin (column, row)` on, `bin x bin` of them; `extent` and `fov_deg` span the frame's
/// width. By default the frame is the image and the sphere is at its centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The projection.
    pub projection: Projection,
    /// Unit vector from the sphere centre toward the camera (the scene's `direction`).
    pub toward: DVec3,
    /// `back`: unit vector along the optical axis toward the camera: `toward`, unless a pinhole
    /// camera looks past the sphere's centre (`look_at`).
    pub back: DVec3,
    /// `right = normalize(up x back)`.
    pub right: DVec3,
    /// `up' = back x right`.
    pub up: DVec3,
    /// Where the camera looks, relative to the sphere's centre (mm): zero by default.
    pub look: DVec3,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// The frame's width and height in pixels, where it is more than the image (`None`: the image's
    /// size times `bin`; see [`Camera::frame_size`]).
    pub frame: Option<(usize, usize)>,
    /// The frame's pixel `(column, row)` at the image's top-left corner.
    pub crop: (usize, usize),
    /// Frame pixels per image pixel, in each direction.
    pub bin: usize,
    /// What a frame pixel's value is: its centre ray's radiance, or its square's mean.
    pub pixel: PixelSampling,
}

/// What a pixel of the camera's frame holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelSampling {
    /// The radiance along its centre ray (a render's, a prediction's).
    #[default]
    Centre,
    /// The mean radiance over its square (a camera's sensor), modelled as the mean of
    /// [`AREA_POINTS`] x [`AREA_POINTS`] points.
    Area,
}

/// The points per side of a frame pixel of [`PixelSampling::Area`]: its mean is that of a 3 x 3
/// grid of points (the midpoint rule: exact for light that varies linearly across the pixel; at the
/// sphere's rim the covered fraction is found to a ninth).
pub const AREA_POINTS: usize = 3;

/// A camera ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Origin.
    pub origin: DVec3,
    /// Unit direction of travel.
    pub dir: DVec3,
}

impl Camera {
    /// The normalised image-plane coordinates of the point `(column + dx, row + dy)` of the image, with
    /// `(dx, dy) = (0.5, 0.5)` at the pixel centre: of the frame's point `(u, v) = crop + bin (j + dx,
    /// i + dy)`, `(u/W - 0.5, (0.5 - v/H) H/W)` for a frame of `W x H` pixels.
    #[inline]
    pub fn image_plane(&self, row: usize, column: usize, dx: f64, dy: f64) -> (f64, f64) {
        let bin = self.bin as f64;
        let u = self.crop.0 as f64 + (column as f64 + dx) * bin;
        let v = self.crop.1 as f64 + (row as f64 + dy) * bin;
        self.frame_plane(u, v)
    }

    /// The normalised image-plane coordinates of the frame's point `(u, v)` (pixels from its top-left
    /// corner, x to the right, y down).
    #[inline]
    pub fn frame_plane(&self, u: f64, v: f64) -> (f64, f64) {
        let (w, h) = self.frame_size();
        let (w, h) = (w as f64, h as f64);
        (u / w - 0.5, (0.5 - v / h) * (h / w))
    }

    /// The frame's width and height in pixels.
    pub fn frame_size(&self) -> (usize, usize) {
        self.frame
            .unwrap_or((self.bin * self.width, self.bin * self.height))
    }

    /// `look` without its component along the rays: an orthographic view's centre, relative to the
    /// sphere's centre, in the plane through it.
    fn look_across(&self) -> DVec3 {
        self.look - self.look.dot(self.back) * self.back
    }

    /// The normalised image-plane coordinates at which an orthographic camera sees the sphere's
    /// centre; `(0, 0)` (the frame's centre) for a pinhole camera, which looks at it unless `look`.
    pub fn center_plane(&self) -> (f64, f64) {
        match self.projection {
            Projection::Orthographic { extent } => {
                let d = -self.look_across() / extent;
                (d.dot(self.right), d.dot(self.up))
            }
            Projection::Pinhole { .. } => (0.0, 0.0),
        }
    }

    /// Whether the image is its frame's centre with the camera aimed at the sphere's centre (so that
    /// the image is symmetric where the scene is).
    pub fn is_centred(&self) -> bool {
        let (w, h) = self.frame_size();
        self.look == DVec3::ZERO
            && 2 * self.crop.0 + self.bin * self.width == w
            && 2 * self.crop.1 + self.bin * self.height == h
    }

    /// The ray through the point `(dx, dy)` (in `[0, 1)^2`, 0.5 at the centre) of pixel `(row, column)`.
    pub fn ray(&self, center: DVec3, row: usize, column: usize, dx: f64, dy: f64) -> Ray {
        let (sx, sy) = self.image_plane(row, column, dx, dy);
        match self.projection {
            Projection::Orthographic { extent } => Ray {
                origin: center + self.look_across() + extent * (sx * self.right + sy * self.up),
                dir: -self.back,
            },
            Projection::Pinhole { distance, fov_deg } => {
                let half_width = (0.5 * fov_deg.to_radians()).tan();
                let dir = -self.back + 2.0 * half_width * (sx * self.right + sy * self.up);
                Ray {
                    origin: center + distance * self.toward,
                    dir: dir.normalize(),
                }
            }
        }
    }
}

/// What a pixel's centre ray sees on the sphere: the point of emergence, its normal and the direction
/// toward the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceView {
    /// The visible point `x_o` (mm).
    pub xo: DVec3,
    /// The outward normal `n_o` there.
    pub no: DVec3,
    /// Unit vector from `x_o` toward the camera, `w_o`.
    pub wo: DVec3,
}

/// A complete, validated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The object: a sphere or a mesh.
    pub body: Body,
    /// The light.
    pub light: Light,
    /// The camera.
    pub camera: Camera,
    /// Relative index of refraction (inside / outside).
    pub eta: f64,
    /// Mean cosine of the phase function.
    pub g: f64,
}

/// The paper's light direction: +z.
const PAPER_LIGHT: DVec3 = DVec3::Z;

impl Scene {
    /// The scene of the paper's experiment for a sphere of radius `radius` (mm): light along +z, camera
    /// 45 degrees away in the x-z plane, orthographic, extent `2.2 R`, 128 x 128 pixels, eta 1.33, g 0.
    pub fn paper_default(radius: f64) -> Result<Scene, SceneError> {
        SceneFile {
            sphere: Some(SphereFile {
                radius: Some(radius),
                center: None,
            }),
            ..SceneFile::default()
        }
        .validate(Path::new(""))
    }

    /// Parse and validate a scene from TOML text (a `[mesh]` path relative to the working directory).
    pub fn from_toml(text: &str) -> Result<Scene, SceneError> {
        Self::from_toml_in(text, Path::new(""))
    }

    /// Parse and validate a scene from TOML text whose `[mesh]` path is relative to the folder `base`.
    pub fn from_toml_in(text: &str, base: &Path) -> Result<Scene, SceneError> {
        let file: SceneFile = toml::from_str(text).map_err(|e| SceneError::Toml(e.to_string()))?;
        file.validate(base)
    }

    /// Read a scene file (a `[mesh]` path relative to the file's folder).
    pub fn from_file(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_in(&text, path.parent().unwrap_or(Path::new("")))
    }

    /// The sphere, for `what` (a model or tool that works only on a sphere, named in the error), or
    /// [`SceneError::NeedsSphere`] for a mesh scene.
    pub fn sphere(&self, what: &'static str) -> Result<&Sphere, SceneError> {
        match &self.body {
            Body::Sphere(s) => Ok(s),
            Body::Mesh(_) => Err(SceneError::NeedsSphere(what)),
        }
    }

    /// The scene as TOML, in the format it is read from.
    pub fn to_toml(&self) -> String {
        let v = |x: DVec3| format!("[{:?}, {:?}, {:?}]", x.x, x.y, x.z);
        let mut s = match &self.body {
            Body::Sphere(sphere) => format!(
                "[sphere]\nradius = {:?}\ncenter = {}\n\n[light]\n",
                sphere.radius,
                v(sphere.center)
            ),
            Body::Mesh(m) => format!(
                "[mesh]\npath = {}\n\n[light]\n",
                toml::Value::String(m.path.to_string_lossy().into_owned())
            ),
        };
        match self.light {
            Light::Directional {
                direction,
                irradiance,
            } => {
                s += &format!(
                    "kind = \"directional\"\ndirection = {}\nirradiance = {irradiance:?}\n",
                    v(direction)
                )
            }
            Light::Constant { radiance } => {
                s += &format!("kind = \"constant\"\nradiance = {radiance:?}\n")
            }
        }
        let c = &self.camera;
        s += "\n[camera]\n";
        match c.projection {
            Projection::Orthographic { extent } => {
                s += &format!("kind = \"orthographic\"\nextent = {extent:?}\n")
            }
            Projection::Pinhole { distance, fov_deg } => {
                s +=
                    &format!("kind = \"pinhole\"\ndistance = {distance:?}\nfov_deg = {fov_deg:?}\n")
            }
        }
        // `up` is written as the orthogonalised up' (the same frame results on reading).
        s += &format!(
            "direction = {}\nup = {}\nwidth = {}\nheight = {}\n",
            v(c.toward),
            v(c.up),
            c.width,
            c.height,
        );
        if c.look != DVec3::ZERO {
            s += &format!("look_at = {}\n", v(self.body.origin() + c.look));
        }
        if let Some((w, h)) = c.frame {
            s += &format!("frame = [{w}, {h}]\n");
        }
        if c.crop != (0, 0) {
            s += &format!("crop = [{}, {}]\n", c.crop.0, c.crop.1);
        }
        if c.bin != 1 {
            s += &format!("bin = {}\n", c.bin);
        }
        if c.pixel == PixelSampling::Area {
            s += "pixel = \"area\"\n";
        }
        s += &format!("\n[material]\neta = {:?}\ng = {:?}\n", self.eta, self.g);
        s
    }

    /// The view of pixel `(row, column)` through its centre, or `None` for a background pixel.
    pub fn pixel_view(&self, row: usize, column: usize) -> Option<SurfaceView> {
        self.view(row, column, 0.5, 0.5)
    }

    /// The view of the point `(dx, dy)` in `[0, 1)^2` of pixel `(row, column)`.
    pub fn view(&self, row: usize, column: usize, dx: f64, dy: f64) -> Option<SurfaceView> {
        let ray = self.camera.ray(self.body.origin(), row, column, dx, dy);
        let sphere = match &self.body {
            Body::Sphere(sphere) => sphere,
            Body::Mesh(m) => {
                // An orthographic ray starts in the plane through the origin, across the mesh: move its
                // start back by twice the bounding radius, in front of every point of the mesh.
                let start = match self.camera.projection {
                    Projection::Orthographic { .. } => {
                        ray.origin + 2.0 * m.radius * self.camera.back
                    }
                    Projection::Pinhole { .. } => ray.origin,
                };
                let hit = self.body.intersect(start, ray.dir)?;
                return Some(SurfaceView {
                    xo: hit.point,
                    no: hit.normal,
                    wo: -ray.dir,
                });
            }
        };
        let xo = match self.camera.projection {
            Projection::Orthographic { .. } => {
                // The ray starts in the plane through the centre: x_o = p + sqrt(R^2 - |p - c|^2) back.
                let d2 = (ray.origin - sphere.center).length_squared();
                let r2 = sphere.radius * sphere.radius;
                if d2 >= r2 {
                    return None;
                }
                ray.origin + (r2 - d2).sqrt() * self.camera.back
            }
            Projection::Pinhole { .. } => {
                let t = sphere.intersect(ray.origin, ray.dir)?;
                ray.origin + t * ray.dir
            }
        };
        Some(SurfaceView {
            xo,
            no: sphere.normal(xo),
            wo: -ray.dir,
        })
    }

    /// The mask of the object's pixels, row-major: those whose centre ray hits the body, or where a
    /// pixel averages several points ([`Scene::point_scene`]), any of whose points' rays does.
    pub fn object_mask(&self) -> Vec<bool> {
        let (w, h) = (self.camera.width, self.camera.height);
        match self.point_scene() {
            None => (0..w * h)
                .map(|k| self.pixel_view(k / w, k % w).is_some())
                .collect(),
            Some((points, n)) => {
                let fine = points.object_mask();
                let mut mask = vec![false; w * h];
                for (k, hit) in fine.iter().enumerate() {
                    let (row, column) = (k / (w * n), k % (w * n));
                    mask[(row / n) * w + column / n] |= hit;
                }
                mask
            }
        }
    }

    /// The points an image pixel is the mean of, per side: its `bin` frame pixels, each one point
    /// ([`PixelSampling::Centre`]) or [`AREA_POINTS`] ([`PixelSampling::Area`]).
    pub fn points_per_side(&self) -> usize {
        match self.camera.pixel {
            PixelSampling::Centre => self.camera.bin,
            PixelSampling::Area => self.camera.bin * AREA_POINTS,
        }
    }

    /// Where an image pixel is the mean of several points: the scene whose pixels are those points
    /// (the same frame at `points_per_side / bin` times the resolution, each pixel its centre ray),
    /// and the points per side `n`; pixel `(i, j)` of `self` is the mean of the `n x n` pixels from
    /// `(n i, n j)` of it. `None` where a pixel is one point.
    pub fn point_scene(&self) -> Option<(Scene, usize)> {
        let n = self.points_per_side();
        if n == 1 {
            return None;
        }
        let c = &self.camera;
        let m = n / c.bin;
        let (fw, fh) = c.frame_size();
        let mut points = self.clone();
        points.camera = Camera {
            width: c.width * n,
            height: c.height * n,
            frame: Some((fw * m, fh * m)),
            crop: (c.crop.0 * m, c.crop.1 * m),
            bin: 1,
            pixel: PixelSampling::Centre,
            ..*c
        };
        Some((points, n))
    }

    /// The directional light's `(w_L, E)`, or `None` for another light.
    pub fn directional_light(&self) -> Option<(DVec3, f64)> {
        match self.light {
            Light::Directional {
                direction,
                irradiance,
            } => Some((direction, irradiance)),
            Light::Constant { .. } => None,
        }
    }

    /// The mirror symmetry of the image, if the scene has one: the plane through the sphere centre that
    /// contains the light and camera directions, when the camera frame maps it onto the middle row
    /// ([`Mirror::Rows`]: pixel rows `i` and `H - 1 - i` see mirror points) or the middle column.
    ///
    /// A mesh has no mirror symmetry that the scene knows of: `None`.
    pub fn mirror(&self) -> Option<Mirror> {
        if matches!(self.body, Body::Mesh(_)) || !self.camera.is_centred() {
            return None;
        }
        let (w_l, _) = self.directional_light()?;
        let normal = w_l.cross(self.camera.back);
        // Light and camera (anti)parallel: no unique plane; do not exploit it.
        let normal = normal.try_normalize().filter(|_| normal.length() > 1e-9)?;
        // Tolerance for "parallel": the frame is built from normalised f64 vectors.
        const PARALLEL: f64 = 1.0 - 1e-12;
        if self.camera.up.dot(normal).abs() > PARALLEL {
            Some(Mirror::Rows)
        } else if self.camera.right.dot(normal).abs() > PARALLEL {
            Some(Mirror::Columns)
        } else {
            None
        }
    }
}

/// A mirror symmetry of the image (see [`Scene::mirror`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mirror {
    /// Rows `i` and `H - 1 - i` are mirror images.
    Rows,
    /// Columns `j` and `W - 1 - j` are mirror images.
    Columns,
}

impl Mirror {
    /// The pixel `(row, column)`'s mirror pixel in an image of `width x height`.
    pub fn partner(self, row: usize, column: usize, width: usize, height: usize) -> (usize, usize) {
        match self {
            Mirror::Rows => (height - 1 - row, column),
            Mirror::Columns => (row, width - 1 - column),
        }
    }

    /// The mirror's name in files: `rows` or `columns`.
    pub fn name(self) -> &'static str {
        match self {
            Mirror::Rows => "rows",
            Mirror::Columns => "columns",
        }
    }

    /// The mirror of a name written by [`Mirror::name`].
    pub fn from_name(name: &str) -> Option<Mirror> {
        match name {
            "rows" => Some(Mirror::Rows),
            "columns" => Some(Mirror::Columns),
            _ => None,
        }
    }

    /// Whether pixel `(row, column)` is in the half that is computed (the other half is copied).
    pub fn is_primary(self, row: usize, column: usize, width: usize, height: usize) -> bool {
        match self {
            Mirror::Rows => row <= (height - 1) / 2,
            Mirror::Columns => column <= (width - 1) / 2,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    sphere: Option<SphereFile>,
    mesh: Option<MeshFile>,
    #[serde(default)]
    light: LightFile,
    #[serde(default)]
    camera: CameraFile,
    #[serde(default)]
    material: MaterialFile,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SphereFile {
    radius: Option<f64>,
    center: Option<[f64; 3]>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshFile {
    path: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LightFile {
    kind: Option<String>,
    direction: Option<[f64; 3]>,
    irradiance: Option<f64>,
    radiance: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    kind: Option<String>,
    direction: Option<[f64; 3]>,
    up: Option<[f64; 3]>,
    width: Option<i64>,
    height: Option<i64>,
    extent: Option<f64>,
    distance: Option<f64>,
    fov_deg: Option<f64>,
    look_at: Option<[f64; 3]>,
    frame: Option<[i64; 2]>,
    crop: Option<[i64; 2]>,
    bin: Option<i64>,
    pixel: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialFile {
    eta: Option<f64>,
    g: Option<f64>,
}

fn finite(key: &str, x: f64) -> Result<f64, SceneError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(invalid(key, format!("= {x} is not a finite number")))
    }
}

fn positive(key: &str, x: f64) -> Result<f64, SceneError> {
    if finite(key, x)? > 0.0 {
        Ok(x)
    } else {
        Err(invalid(key, format!("= {x} must be > 0")))
    }
}

fn point(key: &str, v: [f64; 3]) -> Result<DVec3, SceneError> {
    for x in v {
        finite(key, x)?;
    }
    Ok(DVec3::from_array(v))
}

fn direction(key: &str, v: [f64; 3]) -> Result<DVec3, SceneError> {
    let p = point(key, v)?;
    // A vector too short to normalise in f64 has no direction.
    p.try_normalize()
        .filter(|_| p.length() > 1e-150)
        .ok_or_else(|| invalid(key, format!("= {v:?} has zero length and no direction")))
}

fn not_for(key: &str, value: Option<impl Sized>, kind: &str) -> Result<(), SceneError> {
    match value {
        Some(_) => Err(invalid(key, format!("does not apply to kind = \"{kind}\""))),
        None => Ok(()),
    }
}

fn pixels(key: &str, n: Option<i64>) -> Result<usize, SceneError> {
    match n.unwrap_or(128) {
        n if n <= 0 => Err(invalid(key, format!("= {n} must be at least 1"))),
        n if n > 65536 => Err(invalid(key, format!("= {n} is larger than 65536"))),
        n => Ok(n as usize),
    }
}

impl SceneFile {
    /// The scene the file describes, each section checked in the order of the file format: the body
    /// (a `[sphere]` or a `[mesh]`, whose path is relative to `base`), the light, the camera (whose
    /// defaults depend on the radius), then the material constants. The first invalid key is the error.
    fn validate(self, base: &Path) -> Result<Scene, SceneError> {
        let body = match (self.sphere, self.mesh) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "mesh",
                    "and [sphere] are both given: a scene has one body, a [sphere] or a [mesh]",
                ));
            }
            (None, Some(mesh)) => Body::Mesh(mesh.validate(base)?),
            // No body: the paper's scene needs only the radius, so name the key that is missing.
            (sphere, None) => Body::Sphere(sphere.unwrap_or_default().validate()?),
        };
        let light = self.light.validate()?;
        let camera = self.camera.validate(&body)?;
        let (eta, g) = self.material.validate()?;
        Ok(Scene {
            body,
            light,
            camera,
            eta,
            g,
        })
    }
}

impl MeshFile {
    /// The mesh: a `path` that is required, relative to `base` (or absolute), to a Wavefront OBJ file
    /// that [`Mesh::load`] reads and validates; its errors name the file and the problem.
    fn validate(self, base: &Path) -> Result<SceneMesh, SceneError> {
        let given = self
            .path
            .ok_or_else(|| invalid("mesh.path", "is missing (a Wavefront OBJ file)"))?;
        let path = base.join(&given);
        let mesh = Mesh::load(&path).map_err(|e| SceneError::Mesh {
            path: format!("{:?}", path.display().to_string()),
            problem: match e {
                // These two name the file themselves; the scene's error names it once.
                crate::mesh::MeshError::Unreadable { source, .. } => {
                    format!("cannot read it: {source}")
                }
                crate::mesh::MeshError::Malformed { message, .. } => {
                    format!("malformed OBJ file: {message}")
                }
                other => other.to_string(),
            },
        })?;
        // The file was just read, so it exists; canonicalising can fail only in a race.
        let path = std::fs::canonicalize(&path).unwrap_or(path);
        Ok(SceneMesh::new(path, mesh))
    }
}

impl SphereFile {
    /// The sphere: a radius that is required and `> 0`, and a finite centre (the origin by default).
    fn validate(self) -> Result<Sphere, SceneError> {
        let radius = positive(
            "sphere.radius",
            self.radius
                .ok_or_else(|| invalid("sphere.radius", "is missing"))?,
        )?;
        let center = point("sphere.center", self.center.unwrap_or([0.0; 3]))?;
        Ok(Sphere { center, radius })
    }
}

impl LightFile {
    /// The light of its `kind` (directional by default), with the keys of the other kind refused.
    fn validate(self) -> Result<Light, SceneError> {
        match self.kind.as_deref().unwrap_or("directional") {
            "directional" => {
                not_for("light.radiance", self.radiance, "directional")?;
                Ok(Light::Directional {
                    direction: direction(
                        "light.direction",
                        self.direction.unwrap_or(PAPER_LIGHT.to_array()),
                    )?,
                    irradiance: positive("light.irradiance", self.irradiance.unwrap_or(1.0))?,
                })
            }
            "constant" => {
                not_for("light.direction", self.direction, "constant")?;
                not_for("light.irradiance", self.irradiance, "constant")?;
                Ok(Light::Constant {
                    radiance: positive("light.radiance", self.radiance.unwrap_or(1.0))?,
                })
            }
            other => Err(invalid(
                "light.kind",
                format!("= \"{other}\" is unknown (expected \"directional\" or \"constant\")"),
            )),
        }
    }
}

impl CameraFile {
    /// The camera of `body`, in four steps:
    ///
    /// 1. The projection of its `kind` ([`CameraFile::projection`]).
    /// 2. The optical axis: `toward` from `direction`, `back` the unit vector from `look_at` toward the
    ///    eye (pinhole; `toward` when it looks at the sphere's centre, and always for orthographic),
    ///    `right = normalize(up x back)` and `up' = back x right`, refused where `up` is parallel to
    ///    the axis.
    /// 3. The image size, `width` and `height`.
    /// 4. The window of the frame ([`CameraFile::window`]).
    fn validate(self, body: &Body) -> Result<Camera, SceneError> {
        // 1. The projection.
        let projection = self.projection(body)?;
        // 2. The optical axis.
        let s45 = std::f64::consts::FRAC_1_SQRT_2;
        let toward = direction(
            "camera.direction",
            self.direction.unwrap_or([s45, 0.0, s45]),
        )?;
        let look = match self.look_at {
            Some(p) => point("camera.look_at", p)? - body.origin(),
            None => DVec3::ZERO,
        };
        let back = match projection {
            Projection::Pinhole { distance, .. } if look != DVec3::ZERO => {
                let axis = distance * toward - look;
                // The eye at the point it looks at has no axis.
                axis.try_normalize()
                    .filter(|_| axis.length() > 1e-9 * distance)
                    .ok_or_else(|| {
                        invalid("camera.look_at", "is the eye: the camera has no axis")
                    })?
            }
            _ => toward,
        };
        let up_in = direction("camera.up", self.up.unwrap_or([0.0, 1.0, 0.0]))?;
        let right = up_in.cross(back);
        // `up` within 1e-6 rad of the axis leaves the image's horizontal axis undefined.
        if right.length() < 1e-6 {
            return Err(invalid(
                "camera.up",
                "is parallel to the camera's axis: the image's horizontal axis is undefined",
            ));
        }
        let right = right.normalize();
        let up = back.cross(right);
        // 3. The image size.
        let (width, height) = (
            pixels("camera.width", self.width)?,
            pixels("camera.height", self.height)?,
        );
        // 4. The window of the frame, and what its pixels hold.
        let (frame, crop, bin) = self.window(width, height)?;
        let pixel = match self.pixel.as_deref().unwrap_or("centre") {
            "centre" => PixelSampling::Centre,
            "area" => PixelSampling::Area,
            other => {
                return Err(invalid(
                    "camera.pixel",
                    format!("= \"{other}\" is unknown (expected \"centre\" or \"area\")"),
                ));
            }
        };
        Ok(Camera {
            projection,
            toward,
            back,
            right,
            up,
            look,
            width,
            height,
            frame,
            crop,
            bin,
            pixel,
        })
    }

    /// The image's window of the frame: `bin` from 1 to 4096 (1 by default), the frame at least 1
    /// pixel each way (`bin` times the image by default), and `crop` non-negative with the image
    /// inside the frame.
    #[allow(clippy::type_complexity)]
    fn window(
        &self,
        width: usize,
        height: usize,
    ) -> Result<(Option<(usize, usize)>, (usize, usize), usize), SceneError> {
        let bin = match self.bin.unwrap_or(1) {
            b if (1..=4096).contains(&b) => b as usize,
            b => {
                return Err(invalid(
                    "camera.bin",
                    format!("= {b} must be from 1 to 4096"),
                ));
            }
        };
        let frame = match self.frame {
            None => None,
            Some([w, h]) => Some((
                pixels("camera.frame", Some(w))?,
                pixels("camera.frame", Some(h))?,
            )),
        };
        let size = frame.unwrap_or((bin * width, bin * height));
        let crop = match self.crop {
            None => (0, 0),
            Some([c, r]) if (0..=65536).contains(&c) && (0..=65536).contains(&r) => {
                (c as usize, r as usize)
            }
            Some(c) => {
                return Err(invalid(
                    "camera.crop",
                    format!("= {c:?} must be from 0 to 65536"),
                ));
            }
        };
        let (right, bottom) = (crop.0 + bin * width, crop.1 + bin * height);
        if right > size.0 || bottom > size.1 {
            return Err(invalid(
                "camera.crop",
                format!(
                    "= [{}, {}] puts the image ({width} x {height} pixels of {bin} x {bin}) past the \
                     frame's {} x {} pixels (to column {right}, row {bottom})",
                    crop.0, crop.1, size.0, size.1
                ),
            ));
        }
        Ok((frame, crop, bin))
    }

    /// The projection of its `kind` (orthographic by default), with the keys of the other kind refused:
    /// an orthographic extent `> 0` (`2.2 R` by default for a sphere, required for a mesh), or a
    /// pinhole camera's distance (required, the eye outside the body) and field of view (required, in
    /// (0, 180) degrees).
    fn projection(&self, body: &Body) -> Result<Projection, SceneError> {
        match self.kind.as_deref().unwrap_or("orthographic") {
            "orthographic" => {
                not_for("camera.distance", self.distance, "orthographic")?;
                not_for("camera.fov_deg", self.fov_deg, "orthographic")?;
                let extent = match (self.extent, body) {
                    (Some(extent), _) => extent,
                    (None, Body::Sphere(sphere)) => 2.2 * sphere.radius,
                    (None, Body::Mesh(_)) => {
                        return Err(invalid(
                            "camera.extent",
                            "is required for a [mesh] scene (there is no radius to default it from)",
                        ));
                    }
                };
                Ok(Projection::Orthographic {
                    extent: positive("camera.extent", extent)?,
                })
            }
            "pinhole" => {
                not_for("camera.extent", self.extent, "pinhole")?;
                let distance = positive(
                    "camera.distance",
                    self.distance.ok_or_else(|| {
                        invalid("camera.distance", "is required for a pinhole camera")
                    })?,
                )?;
                self.eye_outside(body, distance)?;
                let fov_deg = finite(
                    "camera.fov_deg",
                    self.fov_deg.ok_or_else(|| {
                        invalid("camera.fov_deg", "is required for a pinhole camera")
                    })?,
                )?;
                if !(fov_deg > 0.0 && fov_deg < 180.0) {
                    return Err(invalid(
                        "camera.fov_deg",
                        format!("= {fov_deg} must be in (0, 180)"),
                    ));
                }
                Ok(Projection::Pinhole { distance, fov_deg })
            }
            other => Err(invalid(
                "camera.kind",
                format!("= \"{other}\" is unknown (expected \"orthographic\" or \"pinhole\")"),
            )),
        }
    }
}

impl CameraFile {
    /// Refuse a pinhole camera whose eye, `distance` from the body's origin along `direction`, is
    /// inside the body (for a mesh also on it, as far as [`Mesh::contains`] can tell).
    fn eye_outside(&self, body: &Body, distance: f64) -> Result<(), SceneError> {
        match body {
            Body::Sphere(sphere) if distance <= sphere.radius => Err(invalid(
                "camera.distance",
                format!(
                    "= {distance} puts the eye inside the sphere (radius {})",
                    sphere.radius
                ),
            )),
            Body::Mesh(m) => {
                let s45 = std::f64::consts::FRAC_1_SQRT_2;
                let toward = direction(
                    "camera.direction",
                    self.direction.unwrap_or([s45, 0.0, s45]),
                )?;
                if m.mesh.contains(distance * toward) {
                    Err(invalid(
                        "camera.distance",
                        format!("= {distance} puts the eye inside the mesh"),
                    ))
                } else {
                    Ok(())
                }
            }
            Body::Sphere(_) => Ok(()),
        }
    }
}

impl MaterialFile {
    /// The material constants `(eta, g)`: an index of refraction `eta > 0` (1.33 by default) and a
    /// mean cosine `g` in (-1, 1) (0 by default).
    fn validate(self) -> Result<(f64, f64), SceneError> {
        let eta = positive("material.eta", self.eta.unwrap_or(1.33))?;
        let g = finite("material.g", self.g.unwrap_or(0.0))?;
        if g.abs() >= 1.0 {
            return Err(invalid("material.g", format!("= {g} must be in (-1, 1)")));
        }
        Ok((eta, g))
    }
}
