//! The error of the dipoles against curvature on one object (issue 33, "Error against curvature on
//! one object"; docs/results.md): per-pixel maps, scatter plots and a table binned by the mean
//! curvature at each pixel's exit point, for a turned ellipsoid, a turned torus (whose mean curvature
//! takes both signs) and a sphere of the ellipsoid's volume; and, for the sphere results' prediction
//! from `1/R`, the dipoles' median relative error on spheres of several radii (`--spheres`).
//!
//! The setting is the paper's: directional light along +z, camera 45 degrees away, orthographic,
//! `eta = 1` (the renderer draws meshes index-matched only), `sigma_s = 0.3` mm^-1, `sigma_a = 0.01`
//! mm^-1 (and whatever else is asked for), 64 x 64 pixels across 2.1 times the mesh's bounding radius.
//! Each mesh is rotated (about an oblique axis, so that none of its axes lies along the light or the
//! camera); the curvature is read at the unrotated point.
//!
//! For every shape and `sigma_a`:
//! * the "truth": the renderer at the truth (unbiased: the path model's expectation) with its
//!   per-pixel standard errors, and its derivative images from the same paths;
//! * both dipoles' images and exact Jacobians on the same mesh (`MeshIntegral`, default quadrature);
//! * per pixel: the relative error `(dipole - truth) / truth`, and the error relative to the truth's
//!   maximum;
//! * per pixel, its share of each coefficient's diagonal Fisher information under the sensitivity
//!   module's noise model (a constant pixel noise, a fraction of the image maximum: the fraction
//!   cancels in a share, and so does the coefficient in a log-space share), `J_k^2 / sum J^2`: from the
//!   renderer's derivative estimates (less their variance, `J^2 - se^2`, the unbiased estimate of the
//!   square) and from each dipole's exact Jacobian;
//! * the mean curvature at the pixel's exit point (its centre ray's first hit on the mesh, mapped to
//!   the analytic surface: `mesh::ellipsoid_surface_point`, `mesh::torus_surface_point`), exact by
//!   the closed forms.
//!
//! Output: `curvature_maps_<shape>_sa<sigma_a>.png` (maps), `curvature_scatter_<shape>_sa<..>.png`
//! into `--out` (default `docs/figures`), and the binned table printed and written as
//! `curvature_<shape>_sa<..>.csv` into `--tables` (default `target/curvature_maps`).
//!
//!     cargo run --release --example curvature_maps [-- --spp 1024 --size 64 --sigma-a 0.01,0.001
//!         --sigma-s 0.3 --bins 8 --fits 0 --spheres 2,5 --out docs/figures --tables target/curvature_maps
//!         --spheres-from target/curvature_maps/curvature_spheres_sa0.01.csv]
//!
//! The default (1024 samples per pixel in 16 batches, `sigma_a = 0.01`, spheres of 2 and 5 mm, five
//! renders) took about 4 minutes in the dev profile on 2 shared cores (docs/benchmarks.md); the
//! render's time grows linearly with `--spp` and its standard errors fall as `1/sqrt(spp)` (2.5% per
//! pixel at 1024, 1.3% at 4096). docs/results.md used `--spp 4096 --spheres 2,3,5,8` for `sigma_a =
//! 0.01` (23 minutes) and the default for 0.001. `--fits 1` also fits both dipoles to the truth image
//! (slow on a mesh: not run for docs/results.md). `--spheres-from` reads the spheres' medians of an
//! earlier run (its `curvature_spheres_<..>.csv`) instead of rendering them again.

use glam::{DMat3, DVec3};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use sssfit::fit::{FitOptions, Observation, fit};
use sssfit::forward::{MeshIntegral, MeshQuadrature};
use sssfit::image::ExrImage;
use sssfit::image::write_png_rgb;
use sssfit::material::Material;
use sssfit::mesh::{
    Mesh, ellipsoid_mean_curvature, ellipsoid_surface_point, torus_mean_curvature,
    torus_surface_point,
};
use sssfit::models::{BssrdfKind, BssrdfModel, ClassicDipole, DirectionalDipole};
use sssfit::render::{RenderSettings, Renderer};
use sssfit::scene::{Body, Projection, Scene, SceneMesh};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The command line's settings.
struct Args {
    spp: u64,
    size: usize,
    sigma_a: Vec<f64>,
    sigma_s: f64,
    bins: usize,
    fits: bool,
    spheres: Vec<f64>,
    spheres_from: Option<PathBuf>,
    out: PathBuf,
    tables: PathBuf,
}

fn parse<T: std::str::FromStr>(flag: &str, value: &str) -> T {
    value
        .parse()
        .unwrap_or_else(|_| panic!("bad value {value:?} for {flag}"))
}

fn args() -> Args {
    let mut a = Args {
        spp: 1024,
        size: 64,
        sigma_a: vec![0.01],
        sigma_s: 0.3,
        bins: 8,
        fits: false,
        spheres: vec![2.0, 5.0],
        spheres_from: None,
        out: PathBuf::from("docs/figures"),
        tables: PathBuf::from("target/curvature_maps"),
    };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    for pair in argv.chunks(2) {
        let value = pair.get(1).map(String::as_str).unwrap_or("");
        let flag = pair[0].as_str();
        match pair[0].as_str() {
            "--spp" => a.spp = parse(flag, value),
            "--size" => a.size = parse(flag, value),
            "--sigma-a" => a.sigma_a = value.split(',').map(|s| parse(flag, s)).collect(),
            "--sigma-s" => a.sigma_s = parse(flag, value),
            "--bins" => a.bins = parse(flag, value),
            "--spheres" => {
                a.spheres = value
                    .split(',')
                    .filter(|s| !s.is_empty())
                    .map(|s| parse(flag, s))
                    .collect()
            }
            "--spheres-from" => a.spheres_from = Some(PathBuf::from(value)),
            "--fits" => a.fits = parse::<u8>(flag, value) != 0,
            "--out" => a.out = PathBuf::from(value),
            "--tables" => a.tables = PathBuf::from(value),
            other => panic!("unknown argument {other}"),
        }
    }
    a
}

/// A test shape: its rotated mesh and the exact mean curvature at the unrotated surface point under a
/// point of the mesh (`None` where the mapping has no answer).
struct Shape {
    name: &'static str,
    label: String,
    mesh: Mesh,
    curvature: Box<dyn Fn(DVec3) -> Option<f64>>,
}

/// The rotation of every shape: 50 degrees about the axis (3, 1, -2). The images of the x, y, z axes
/// make cosines of 0.36, 0.74, 0.56 with the camera's direction and 0.36, 0.56, 0.74 with the light's:
/// none is aligned with either, and the torus's axis is seen 56 degrees off (its hole open).
fn rotation() -> DMat3 {
    DMat3::from_axis_angle(DVec3::new(3.0, 1.0, -2.0).normalize(), 50f64.to_radians())
}

fn rotated(mesh: Mesh, rot: DMat3) -> Mesh {
    let vertices = mesh.vertices().iter().map(|&v| rot * v).collect();
    Mesh::new(vertices, mesh.triangles().to_vec()).expect("a rotation keeps a valid mesh valid")
}

fn shapes() -> Vec<Shape> {
    let rot = rotation();
    let back = rot.transpose();
    let axes = DVec3::new(5.0, 3.5, 2.2);
    let (major, minor) = (2.5, 1.75);
    // The sphere of the ellipsoid's volume.
    let radius = axes.element_product().cbrt();
    vec![
        Shape {
            name: "ellipsoid",
            label: format!("ellipsoid {} x {} x {} mm", axes.x, axes.y, axes.z),
            mesh: rotated(Mesh::ellipsoid(axes, 5).unwrap(), rot),
            curvature: Box::new(move |x| {
                ellipsoid_surface_point(axes, back * x).map(|p| ellipsoid_mean_curvature(axes, p))
            }),
        },
        Shape {
            name: "torus",
            label: format!("torus R = {major} mm, r = {minor} mm"),
            mesh: rotated(Mesh::torus(major, minor, 256, 128).unwrap(), rot),
            curvature: Box::new(move |x| {
                torus_surface_point(major, minor, back * x)
                    .map(|p| torus_mean_curvature(major, minor, p))
            }),
        },
        Shape {
            label: format!("sphere R = {radius:.3} mm (the ellipsoid's volume)"),
            ..sphere(radius)
        },
    ]
}

/// A sphere of `radius` (mm; an icosphere of 5 subdivisions, turned like the others).
fn sphere(radius: f64) -> Shape {
    let rot = rotation();
    let back = rot.transpose();
    Shape {
        name: "sphere",
        label: format!("sphere R = {radius} mm"),
        mesh: rotated(Mesh::icosphere(radius, 5).unwrap(), rot),
        curvature: Box::new(move |x| {
            let a = DVec3::splat(radius);
            ellipsoid_surface_point(a, back * x).map(|p| ellipsoid_mean_curvature(a, p))
        }),
    }
}

/// The paper's scene (light +z, camera 45 degrees away, orthographic) holding `mesh`, index-matched,
/// `size x size` pixels across 2.1 times its bounding radius.
fn scene_of(mesh: &Mesh, name: &str, size: usize) -> Scene {
    let mut scene = Scene::paper_default(1.0).unwrap();
    let body = SceneMesh::new(PathBuf::from(format!("{name}.obj")), mesh.clone());
    scene.camera.projection = Projection::Orthographic {
        extent: 2.1 * body.radius,
    };
    scene.body = Body::Mesh(body);
    scene.camera.width = size;
    scene.camera.height = size;
    scene.eta = 1.0;
    scene
}

/// Everything per pixel (row-major; meaningful where `mask`).
struct Maps {
    size: usize,
    mask: Vec<bool>,
    curvature: Vec<f64>,
    /// `n_o . w_o` at the exit point (the face normal): small at the silhouette.
    cos_o: Vec<f64>,
    truth: Vec<f64>,
    truth_se: Vec<f64>,
    /// The directional then the classic dipole's images.
    dipoles: [Vec<f64>; 2],
    /// The shares of the information of sigma_a, sigma_s: from the renderer, the directional dipole,
    /// the classic dipole.
    shares: [[Vec<f64>; 2]; 3],
    /// Summary of the render, for the captions.
    render_note: String,
    /// The dipoles' fits to the truth image (empty without `--fits 1`).
    fit_note: String,
}

impl Maps {
    /// The relative error `(dipole - truth) / truth` of dipole `m`.
    fn relative(&self, m: usize) -> Vec<f64> {
        (0..self.truth.len())
            .map(|k| (self.dipoles[m][k] - self.truth[k]) / self.truth[k])
            .collect()
    }

    /// The error of dipole `m` relative to the truth's maximum.
    fn of_max(&self, m: usize) -> Vec<f64> {
        let peak = masked(&self.truth, &self.mask).fold(0.0, f64::max);
        (0..self.truth.len())
            .map(|k| (self.dipoles[m][k] - self.truth[k]) / peak)
            .collect()
    }
}

fn masked<'a>(v: &'a [f64], mask: &'a [bool]) -> impl Iterator<Item = f64> + 'a {
    v.iter().zip(mask).filter(|(_, m)| **m).map(|(v, _)| *v)
}

/// Each pixel's share of `sum_k j_k^2` (the diagonal information of one coefficient under a constant
/// noise), with `j_k^2` less `var_k` (the square's unbiased estimate from a Monte Carlo derivative of
/// variance `var_k`; 0 for an exact one).
fn shares(j: &[f64], var: &[f64], mask: &[bool]) -> Vec<f64> {
    let sq: Vec<f64> = (0..j.len())
        .map(|k| if mask[k] { j[k] * j[k] - var[k] } else { 0.0 })
        .collect();
    let total: f64 = sq.iter().sum();
    sq.iter().map(|s| s / total).collect()
}

fn dipole<M: BssrdfModel>(
    model: &M,
    integral: &MeshIntegral,
    m: &Material,
) -> (Vec<f64>, [Vec<f64>; 2]) {
    let (image, [da, ds]) = integral.image_and_jacobian(model, m);
    (image.values, [da.values, ds.values])
}

/// Render the truth, evaluate the dipoles, read the curvature: every map of one shape.
fn compute(shape: &Shape, m: &Material, a: &Args) -> Maps {
    let scene = scene_of(&shape.mesh, shape.name, a.size);
    let start = Instant::now();
    let integral = MeshIntegral::new(&scene, &shape.mesh, MeshQuadrature::default(), m).unwrap();
    let (dir, dir_j) = dipole(&DirectionalDipole, &integral, m);
    let (dip, dip_j) = dipole(&ClassicDipole, &integral, m);
    let t_dipoles = start.elapsed().as_secs_f64();
    let renderer = Renderer::new(&scene, m).unwrap();
    let settings = RenderSettings {
        spp: a.spp,
        batches: 16,
        seed: 33,
        gradients: true,
        ..RenderSettings::default()
    };
    let r = renderer.render(&settings, true).unwrap();
    let [(ga, ga_se), (gs, gs_se)] = r.gradients.clone().unwrap();
    let n = a.size * a.size;
    let views: Vec<_> = (0..n)
        .map(|k| scene.pixel_view(k / a.size, k % a.size))
        .collect();
    let curvature: Vec<f64> = views
        .iter()
        .map(|v| v.and_then(|v| (shape.curvature)(v.xo)).unwrap_or(f64::NAN))
        .collect();
    let cos_o: Vec<f64> = views
        .iter()
        .map(|v| v.map_or(0.0, |v| v.no.dot(v.wo)))
        .collect();
    let mask: Vec<bool> = (0..n)
        .map(|k| {
            r.radiance.mask[k]
                && integral.mask()[k]
                && curvature[k].is_finite()
                && r.radiance.values[k] > 0.0
        })
        .collect();
    let var = |se: &[f64]| se.iter().map(|s| s * s).collect::<Vec<f64>>();
    let zero = vec![0.0; n];
    let shares = [
        [
            shares(&ga.values, &var(&ga_se), &mask),
            shares(&gs.values, &var(&gs_se), &mask),
        ],
        [
            shares(&dir_j[0], &zero, &mask),
            shares(&dir_j[1], &zero, &mask),
        ],
        [
            shares(&dip_j[0], &zero, &mask),
            shares(&dip_j[1], &zero, &mask),
        ],
    ];
    let render_note = format!(
        "{} spp in {} batches, {:.0} s; dipoles {t_dipoles:.1} s",
        r.spp,
        r.batches,
        r.elapsed.as_secs_f64()
    );
    println!("{}: {render_note}", shape.label);
    let fit_note = if a.fits {
        fits(&scene, &r.radiance.values, m)
    } else {
        String::new()
    };
    println!("fits to the truth: {fit_note}");
    Maps {
        size: a.size,
        mask,
        curvature,
        cos_o,
        truth: r.radiance.values,
        truth_se: r.stderr,
        dipoles: [dir, dip],
        shares,
        render_note,
        fit_note,
    }
}

/// The `q` quantile of the finite values (0 if there are none).
fn quantile(values: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// Away from the silhouette: `n_o . w_o` above this (60 degrees from the normal), as in
/// examples/mesh_dipole.rs.
const INNER: f64 = 0.5;

/// One row of the binned table.
struct Bin {
    lo: f64,
    hi: f64,
    pixels: usize,
    /// Median and rms relative error of the directional, the classic dipole.
    errors: [(f64, f64); 2],
    /// The pixels away from the silhouette (`n_o . w_o > 0.5`) and the two dipoles' median relative
    /// error over them.
    inner: (usize, [f64; 2]),
    /// The median relative standard error of the truth.
    truth_rse: f64,
    /// The bin's shares of the information: [renderer, directional, dipole][sigma_a, sigma_s].
    shares: [[f64; 2]; 3],
}

/// The pixels binned by mean curvature, `bins` equal bins over the range of the object's pixels.
fn table(maps: &Maps, bins: usize) -> Vec<Bin> {
    let h: Vec<f64> = masked(&maps.curvature, &maps.mask).collect();
    let (lo, hi) = h
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let width = ((hi - lo) / bins as f64).max(1e-9);
    let rel = [maps.relative(0), maps.relative(1)];
    (0..bins)
        .map(|b| {
            let (l, u) = (lo + b as f64 * width, lo + (b + 1) as f64 * width);
            let inside: Vec<usize> = (0..maps.mask.len())
                .filter(|&k| maps.mask[k])
                .filter(|&k| {
                    let x = maps.curvature[k];
                    x >= l && (x < u || (b + 1 == bins && x <= hi))
                })
                .collect();
            let errors = [0, 1].map(|m| {
                let e: Vec<f64> = inside.iter().map(|&k| rel[m][k]).collect();
                (quantile(e.iter().copied(), 0.5), rms(&e))
            });
            let away: Vec<usize> = inside
                .iter()
                .copied()
                .filter(|&k| maps.cos_o[k] > INNER)
                .collect();
            let inner = (
                away.len(),
                [0, 1].map(|m| quantile(away.iter().map(|&k| rel[m][k]), 0.5)),
            );
            let shares = [0, 1, 2]
                .map(|s| [0, 1].map(|c| inside.iter().map(|&k| maps.shares[s][c][k]).sum::<f64>()));
            let rse = inside.iter().map(|&k| maps.truth_se[k] / maps.truth[k]);
            Bin {
                lo: l,
                hi: u,
                pixels: inside.len(),
                errors,
                inner,
                truth_rse: quantile(rse, 0.5),
                shares,
            }
        })
        .filter(|b| b.pixels > 0)
        .collect()
}

fn print_and_write(bins: &[Bin], title: &str, csv: &Path) {
    println!("\n{title}");
    println!(
        "| H (1/mm) | pixels | truth rse | dir median | dir rms | dip median | dip rms | inner pixels | dir median inner | dip median inner | I_aa share (path) | I_ss share (path) | I_aa share (dir) | I_ss share (dir) | I_aa share (dip) | I_ss share (dip) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut text = String::from(
        "h_lo,h_hi,pixels,truth_rse,dir_median,dir_rms,dip_median,dip_rms,inner_pixels,dir_median_inner,dip_median_inner,share_a_path,share_s_path,share_a_dir,share_s_dir,share_a_dip,share_s_dip\n",
    );
    for b in bins {
        let [(d1, d2), (c1, c2)] = b.errors;
        let (ni, [di, ci]) = b.inner;
        let s = b.shares;
        println!(
            "| {:+.3} to {:+.3} | {} | {:.4} | {d1:+.3} | {d2:.3} | {c1:+.3} | {c2:.3} | {ni} | {di:+.3} | {ci:+.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            b.lo, b.hi, b.pixels, b.truth_rse, s[0][0], s[0][1], s[1][0], s[1][1], s[2][0], s[2][1]
        );
        text += &format!(
            "{},{},{},{},{d1},{d2},{c1},{c2},{ni},{di},{ci},{},{},{},{},{},{}\n",
            b.lo, b.hi, b.pixels, b.truth_rse, s[0][0], s[0][1], s[1][0], s[1][1], s[2][0], s[2][1]
        );
    }
    std::fs::create_dir_all(csv.parent().unwrap()).unwrap();
    std::fs::write(csv, text).unwrap();
}

/// The two dipoles fitted to the truth image (unweighted, the paper's Eq. 6, Levenberg-Marquardt from
/// the default start, on the same mesh): their estimates and relative errors.
fn fits(scene: &Scene, truth: &[f64], m: &Material) -> String {
    let exr = ExrImage::grey(
        scene.camera.width,
        scene.camera.height,
        truth.iter().map(|&v| v as f32).collect(),
        None,
    );
    let observation = Observation::from_exr(&exr, "truth", scene, false).unwrap();
    let options = FitOptions {
        weighted: false,
        ..FitOptions::default()
    };
    let mut out = String::new();
    for model in BssrdfKind::ALL {
        let start = Instant::now();
        match fit(scene, model, &observation, &options) {
            Ok((report, _)) => {
                let c = &report.channels[0];
                out += &format!(
                    "{model}: sigma_a {:.5} ({:+.0}%), sigma_s {:.4} ({:+.0}%), E' {:.3}, {:.0} s; ",
                    c.sigma_a,
                    100.0 * (c.sigma_a / m.sigma_a - 1.0),
                    c.sigma_s,
                    100.0 * (c.sigma_s / m.sigma_s - 1.0),
                    c.e_prime,
                    start.elapsed().as_secs_f64()
                );
            }
            Err(e) => out += &format!("{model}: the fit failed: {e}; "),
        }
    }
    out
}

/// The ColorBrewer RdBu diverging map (reversed: blue negative, white 0, red positive) at `t` in
/// `[-1, 1]`, clamped there (values beyond the scale take its end colours).
fn diverging(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (5.0, 48.0, 97.0),
        (67.0, 147.0, 195.0),
        (247.0, 247.0, 247.0),
        (214.0, 96.0, 77.0),
        (103.0, 0.0, 31.0),
    ];
    let x = 2.0 * (t.clamp(-1.0, 1.0) + 1.0);
    let i = (x.floor() as usize).min(3);
    let f = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + f * (q - p)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn viridis(t: f64) -> RGBColor {
    let c = ViridisRGB::get_color(t.clamp(0.0, 1.0));
    RGBColor(c.0, c.1, c.2)
}

/// How a panel is coloured: symmetric diverging on `[-s, s]`, or viridis on `[0, s]`.
#[derive(Clone, Copy)]
enum Scale {
    Diverging(f64),
    Sequential(f64),
}

impl Scale {
    fn color(self, v: f64) -> RGBColor {
        match self {
            Scale::Diverging(s) => diverging(v / s),
            Scale::Sequential(s) => viridis(v / s),
        }
    }
    fn ends(self) -> (f64, f64) {
        match self {
            Scale::Diverging(s) => (-s, s),
            Scale::Sequential(s) => (0.0, s),
        }
    }
}

/// A colour bar's tick: three decimals, or scientific for the small and the large.
fn tick(v: f64) -> String {
    if v != 0.0 && !(0.01..1000.0).contains(&v.abs()) {
        format!("{v:.2e}")
    } else {
        format!("{v:.3}")
    }
}

fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn text(s: &str, x: i32, y: i32, size: u32) -> Text<'static, (i32, i32), String> {
    Text::new(s.to_string(), (x, y), ("sans-serif", size).into_font())
}

type Panel = (String, Vec<f64>, Scale);

/// A grid of map panels (`columns` per row), each with its own colour bar; background white.
fn write_maps(
    path: &Path,
    title: &str,
    caption: &str,
    maps: &Maps,
    panels: &[Panel],
    columns: usize,
) {
    fonts();
    let (cell, bar, gap, top) = (240i32, 70i32, 24i32, 100i32);
    let rows = panels.len().div_ceil(columns) as i32;
    let w = (columns as i32 * (cell + bar + gap) + gap) as u32;
    let h = (top + rows * (cell + 50) + 40) as u32;
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.draw(&text(title, 12, 8, 20)).unwrap();
        for (i, line) in caption.lines().enumerate() {
            root.draw(&text(line, 12, 34 + 17 * i as i32, 14)).unwrap();
        }
        for (p, (label, values, scale)) in panels.iter().enumerate() {
            let x0 = gap + (p % columns) as i32 * (cell + bar + gap);
            let y0 = top + (p / columns) as i32 * (cell + 50) + 24;
            root.draw(&text(label, x0, y0 - 22, 15)).unwrap();
            for py in 0..cell {
                for px in 0..cell {
                    let row = (py as usize * maps.size) / cell as usize;
                    let column = (px as usize * maps.size) / cell as usize;
                    let k = row * maps.size + column;
                    let c = if maps.mask[k] {
                        scale.color(values[k])
                    } else {
                        WHITE
                    };
                    root.draw_pixel((x0 + px, y0 + py), &c).unwrap();
                }
            }
            let bx = x0 + cell + 8;
            for py in 0..cell {
                let t = 1.0 - py as f64 / (cell as f64 - 1.0);
                let (lo, hi) = scale.ends();
                let c = scale.color(lo + t * (hi - lo));
                for px in 0..14 {
                    root.draw_pixel((bx + px, y0 + py), &c).unwrap();
                }
            }
            let (lo, hi) = scale.ends();
            for (v, y) in [
                (hi, y0),
                (0.5 * (lo + hi), y0 + cell / 2 - 6),
                (lo, y0 + cell - 12),
            ] {
                root.draw(&text(&tick(v), bx + 17, y, 12)).unwrap();
            }
        }
        root.present().unwrap();
    }
    write_png_rgb(path, w as usize, h as usize, &buffer).unwrap();
}

/// Scatter plots against the mean curvature: the relative error of both dipoles (left) and the
/// pixels' information shares (right), the y ranges clipped to the 0.5 and 99.5th percentiles (a
/// point beyond is drawn at the edge); hollow markers are the pixels near the silhouette.
fn write_scatter(path: &Path, title: &str, maps: &Maps, refs: &[SphereRef]) {
    fonts();
    let (w, h) = (1400u32, 560u32);
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    let x: Vec<f64> = masked(&maps.curvature, &maps.mask).collect();
    let cos: Vec<f64> = masked(&maps.cos_o, &maps.mask).collect();
    let rel = [maps.relative(0), maps.relative(1)];
    let left: Vec<(String, Vec<f64>, RGBColor)> = vec![
        (
            "directional".into(),
            masked(&rel[0], &maps.mask).collect(),
            RGBColor(0, 114, 178),
        ),
        (
            "dipole".into(),
            masked(&rel[1], &maps.mask).collect(),
            RGBColor(213, 94, 0),
        ),
    ];
    let right: Vec<(String, Vec<f64>, RGBColor)> = vec![
        (
            "sigma_a (path)".into(),
            masked(&maps.shares[0][0], &maps.mask).collect(),
            RGBColor(0, 158, 115),
        ),
        (
            "sigma_s (path)".into(),
            masked(&maps.shares[0][1], &maps.mask).collect(),
            RGBColor(204, 121, 167),
        ),
        (
            "sigma_a (dipole)".into(),
            masked(&maps.shares[2][0], &maps.mask).collect(),
            RGBColor(0, 0, 0),
        ),
    ];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).unwrap();
        let (a, b) = root.split_horizontally(w / 2);
        let panes = [
            (
                a,
                left,
                "(dipole - truth) / truth",
                format!("{title}: relative error"),
            ),
            (
                b,
                right,
                "share of the information",
                format!("{title}: information share per pixel"),
            ),
        ];
        for (pane, (area, series, y_label, caption)) in panes.into_iter().enumerate() {
            let all = series.iter().flat_map(|s| s.1.iter().copied());
            let (y0, y1) = (quantile(all.clone(), 0.005), quantile(all, 0.995));
            let pad = 0.05 * (y1 - y0).max(1e-12);
            let (x0, x1) = x
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(p, q), &v| {
                    (p.min(v), q.max(v))
                });
            let xpad = 0.03 * (x1 - x0).max(1e-3);
            let mut chart = ChartBuilder::on(&area)
                .caption(caption, ("sans-serif", 17))
                .margin(12)
                .x_label_area_size(44)
                .y_label_area_size(70)
                .build_cartesian_2d((x0 - xpad)..(x1 + xpad), (y0 - pad)..(y1 + pad))
                .unwrap();
            chart
                .configure_mesh()
                .x_desc("mean curvature H at the exit point (1/mm)")
                .y_desc(y_label)
                .label_style(("sans-serif", 13))
                .draw()
                .unwrap();
            for (label, y, color) in &series {
                // Filled: away from the silhouette (n_o . w_o > INNER); hollow: near it.
                let points = |inner: bool| {
                    x.iter()
                        .zip(y)
                        .zip(&cos)
                        .filter(move |(_, c)| (**c > INNER) == inner)
                        .map(|((&p, &q), _)| (p, q.clamp(y0 - pad, y1 + pad)))
                        .collect::<Vec<_>>()
                };
                let rim = points(false);
                chart
                    .draw_series(
                        rim.iter()
                            .map(|&p| Circle::new(p, 2, color.mix(0.6).stroke_width(1))),
                    )
                    .unwrap();
                chart
                    .draw_series(
                        points(true)
                            .into_iter()
                            .map(|p| Circle::new(p, 2, color.mix(0.6).filled())),
                    )
                    .unwrap()
                    .label(label.as_str())
                    .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
            }
            if pane == 0 && !refs.is_empty() {
                // The spheres' medians (away from the silhouette) at H = 1/R.
                for (d, color) in [(0usize, RGBColor(0, 60, 110)), (1, RGBColor(140, 50, 0))] {
                    let label =
                        format!("sphere R = 1/H, median ({})", ["directional", "dipole"][d]);
                    let points: Vec<(f64, f64)> = refs
                        .iter()
                        .map(|r| (1.0 / r.radius, r.medians[1][d].clamp(y0 - pad, y1 + pad)))
                        .collect();
                    chart
                        .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
                        .unwrap();
                    chart
                        .draw_series(
                            points
                                .iter()
                                .map(|&p| TriangleMarker::new(p, 7, color.filled())),
                        )
                        .unwrap()
                        .label(label)
                        .legend(move |(x, y)| TriangleMarker::new((x + 8, y), 5, color.filled()));
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .unwrap();
        }
        root.present().unwrap();
    }
    write_png_rgb(path, w as usize, h as usize, &buffer).unwrap();
}

fn figures(shape: &Shape, maps: &Maps, tag: &str, a: &Args, refs: &[SphereRef]) {
    let rel = [maps.relative(0), maps.relative(1)];
    let of_max = [maps.of_max(0), maps.of_max(1)];
    // The relative errors' scale from the pixels away from the silhouette, where the truth is not
    // small (beyond it, the end colours).
    let inner: Vec<bool> = (0..maps.mask.len())
        .map(|k| maps.mask[k] && maps.cos_o[k] > INNER)
        .collect();
    let sym = |v: &[f64]| Scale::Diverging(quantile(masked(v, &inner).map(f64::abs), 0.99));
    let seq = |v: &[f64]| Scale::Sequential(quantile(masked(v, &maps.mask), 0.99));
    let both = |v: &[Vec<f64>; 2]| {
        let q = |m: usize| quantile(masked(&v[m], &maps.mask).map(f64::abs), 0.99);
        Scale::Diverging(q(0).max(q(1)))
    };
    let rse: Vec<f64> = (0..maps.truth.len())
        .map(|k| maps.truth_se[k] / maps.truth[k])
        .collect();
    let h_max = masked(&maps.curvature, &maps.mask)
        .map(f64::abs)
        .fold(0.0, f64::max);
    let panels: Vec<Panel> = vec![
        (
            "mean curvature H (1/mm)".into(),
            maps.curvature.clone(),
            Scale::Diverging(h_max),
        ),
        (
            "truth (renderer)".into(),
            maps.truth.clone(),
            seq(&maps.truth),
        ),
        ("truth: relative std. error".into(), rse.clone(), seq(&rse)),
        (
            "directional: rel. error".into(),
            rel[0].clone(),
            sym(&rel[0]),
        ),
        ("dipole: rel. error".into(), rel[1].clone(), sym(&rel[1])),
        (
            "I_aa share (renderer)".into(),
            maps.shares[0][0].clone(),
            seq(&maps.shares[0][0]),
        ),
        (
            "directional: error / max".into(),
            of_max[0].clone(),
            both(&of_max),
        ),
        (
            "dipole: error / max".into(),
            of_max[1].clone(),
            both(&of_max),
        ),
        (
            "I_ss share (renderer)".into(),
            maps.shares[0][1].clone(),
            seq(&maps.shares[0][1]),
        ),
    ];
    let caption = format!(
        "{tag}; {}. Scales: H symmetric at its max |H|; relative errors symmetric at the 99th percentile of |error|\nover the pixels with n_o . w_o > 0.5; error / max symmetric at the 99th percentile of |error| of both dipoles;\nothers 0 to the 99th percentile; beyond a scale, its end colour; hollow scatter markers: n_o . w_o <= 0.5",
        maps.render_note
    );
    std::fs::create_dir_all(&a.out).unwrap();
    let stem = format!("{}_{}", shape.name, tag.replace([' ', '=', ','], ""));
    write_maps(
        &a.out.join(format!("curvature_maps_{stem}.png")),
        &shape.label,
        &caption,
        maps,
        &panels,
        3,
    );
    write_scatter(
        &a.out.join(format!("curvature_scatter_{stem}.png")),
        &shape.label,
        maps,
        refs,
    );
    let bins = table(maps, a.bins);
    print_and_write(
        &bins,
        &format!(
            "{} ({tag}; {}); fits: {}",
            shape.label, maps.render_note, maps.fit_note
        ),
        &a.tables.join(format!("curvature_{stem}.csv")),
    );
}

/// The median relative error of both dipoles on a sphere of one radius: the sphere results'
/// prediction at the mean curvature `1/R`.
struct SphereRef {
    radius: f64,
    /// Over all the sphere's pixels, then over those away from the silhouette.
    medians: [[f64; 2]; 2],
}

/// The spheres' medians from a CSV file written by [`sphere_refs`] (`--spheres-from`), instead of
/// rendering them again.
fn read_refs(path: &Path) -> Vec<SphereRef> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let v: Vec<f64> = line
                .split(',')
                .map(|x| parse("--spheres-from", x))
                .collect();
            SphereRef {
                radius: v[0],
                medians: [[v[2], v[3]], [v[4], v[5]]],
            }
        })
        .collect()
}

fn sphere_refs(m: &Material, a: &Args, tag: &str) -> Vec<SphereRef> {
    if let Some(path) = &a.spheres_from {
        return read_refs(path);
    }
    let mut refs = Vec::new();
    let mut text =
        String::from("radius,h,dir_median,dip_median,dir_median_inner,dip_median_inner\n");
    println!(
        "\nspheres ({tag}): | R (mm) | 1/R | dir median | dip median | dir median inner | dip median inner |"
    );
    for &radius in &a.spheres {
        let maps = compute(&sphere(radius), m, a);
        let rel = [maps.relative(0), maps.relative(1)];
        let inner: Vec<bool> = (0..maps.mask.len())
            .map(|k| maps.mask[k] && maps.cos_o[k] > INNER)
            .collect();
        let medians =
            [&maps.mask, &inner].map(|mask| [0, 1].map(|d| quantile(masked(&rel[d], mask), 0.5)));
        println!(
            "| {radius} | {:.3} | {:+.3} | {:+.3} | {:+.3} | {:+.3} |",
            1.0 / radius,
            medians[0][0],
            medians[0][1],
            medians[1][0],
            medians[1][1]
        );
        text += &format!(
            "{radius},{},{},{},{},{}\n",
            1.0 / radius,
            medians[0][0],
            medians[0][1],
            medians[1][0],
            medians[1][1]
        );
        refs.push(SphereRef { radius, medians });
    }
    std::fs::create_dir_all(&a.tables).unwrap();
    std::fs::write(a.tables.join(format!("curvature_spheres_{tag}.csv")), text).unwrap();
    refs
}

fn main() {
    let a = args();
    for &sigma_a in &a.sigma_a {
        let m = Material::new(sigma_a, a.sigma_s, 0.0, 1.0).unwrap();
        let tag = format!("sa{sigma_a}");
        let refs = sphere_refs(&m, &a, &tag);
        for shape in shapes() {
            let maps = compute(&shape, &m, &a);
            figures(&shape, &maps, &tag, &a, &refs);
        }
    }
}
