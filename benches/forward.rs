//! Run time against error of the forward model, and the cost of each thing it skips.
//!
//! `cargo bench --bench forward` prints the tables of docs/benchmarks.md and writes them, with the plot
//! of error against time, to `target/bench/forward/`. `-- --quick` runs a reduced sweep.
//!
//! For every integrator and 2^4 to 2^14 samples per pixel, on the default 128 x 128 scene at radii 1,
//! 10 and 100 mm (the paper's material sigma_a = 0.01, sigma_s = 0.3 mm^-1, directional dipole): the
//! wall time of one prediction with its two gradient images (2 threads, sample sets cached), and the
//! relative L2 errors of the image and of both gradient images against a converged quadrature
//! (2^15 points per pixel).

use sssfit::forward::{ImageIntegral, IntegratorConfig, IntegratorKind};
use sssfit::image::Image;
use sssfit::material::{Coefficients, Material};
use sssfit::models::{BssrdfModel, ClassicDipole, DirectionalDipole, Query};
use sssfit::plot::{LinePlot, Series, write_line_plot};
use sssfit::scalar::{Real, Scalar};
use sssfit::scene::Scene;
use std::fmt::Write as _;
use std::time::Instant;

const RADII: [f64; 3] = [1.0, 10.0, 100.0];
const TARGET: f64 = 1e-3;

fn material() -> Material {
    Material::new(0.01, 0.3, 0.0, 1.33).unwrap()
}

/// Median wall time of `runs` calls.
fn time<R>(runs: usize, mut f: impl FnMut() -> R) -> (f64, R) {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        last = Some(std::hint::black_box(f()));
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], last.unwrap())
}

struct Reference {
    image: Image,
    gradients: [Image; 2],
}

fn errors(r: &Reference, image: &Image, gradients: &[Image; 2]) -> (f64, f64) {
    let g = gradients[0]
        .relative_l2(&r.gradients[0])
        .max(gradients[1].relative_l2(&r.gradients[1]));
    (image.relative_l2(&r.image), g)
}

fn config(kind: IntegratorKind, samples: usize) -> IntegratorConfig {
    IntegratorConfig {
        cache_bytes: 6 << 30,
        ..IntegratorConfig::of(kind, samples)
    }
}

/// A model that derives the material's coefficients again at every BSSRDF evaluation: what the forward
/// model would cost without its once-per-image precomputation.
struct Underived<M>(M);
impl<M: BssrdfModel> BssrdfModel for Underived<M> {
    type Geometry<R: Real> = M::Geometry<R>;
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn geometry<R: Real>(&self, eta: f64, q: &Query<R>) -> M::Geometry<R> {
        self.0.geometry(eta, q)
    }
    fn sd_at<T: Scalar>(&self, c: &Coefficients<T>, g: &M::Geometry<T::Real>) -> T {
        self.0.sd_at(&c.material.coefficients(), g)
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let out_dir = std::path::Path::new("target/bench/forward");
    std::fs::create_dir_all(out_dir).unwrap();
    let m = material();
    let exponents: Vec<u32> = if quick {
        vec![4, 6, 8, 10]
    } else {
        (4..=14).collect()
    };
    let mut table = String::new();
    let mut plot_image = LinePlot::new(
        "Forward model: image error against time (128 x 128, with gradients)",
        "wall time of one prediction with gradients (s)",
        "relative L2 error of the image",
    );
    plot_image.log_x = true;
    plot_image.log_y = true;
    plot_image.size = (1100, 700);
    writeln!(table, "| R (mm) | integrator | samples/px | build (s) | image+grad (s) | image err | gradient err |").unwrap();
    writeln!(table, "|---|---|---|---|---|---|---|").unwrap();
    // (kind, samples) -> worst error over the radii, and time at R = 10.
    let mut worst: std::collections::BTreeMap<(usize, u32), (f64, f64, f64)> = Default::default();
    for (ri, &radius) in RADII.iter().enumerate() {
        let scene = Scene::paper_default(radius).unwrap();
        // 1. The reference, and its own convergence (2^14 against 2^15).
        let n_ref = if quick { 1 << 13 } else { 1 << 15 };
        let reference = {
            let fm = ImageIntegral::new(
                &scene,
                IntegratorConfig {
                    cache_bytes: 0,
                    ..IntegratorConfig::of(IntegratorKind::Quadrature, n_ref)
                },
                &m,
            )
            .unwrap();
            let (image, gradients) = fm.image_and_jacobian(&DirectionalDipole, &m);
            Reference { image, gradients }
        };
        let half = ImageIntegral::new(
            &scene,
            IntegratorConfig {
                cache_bytes: 0,
                ..IntegratorConfig::of(IntegratorKind::Quadrature, n_ref / 2)
            },
            &m,
        )
        .unwrap();
        let (hi, hg) = half.image_and_jacobian(&DirectionalDipole, &m);
        let (e_ref, g_ref) = errors(&reference, &hi, &hg);
        println!(
            "R = {radius}: reference quadrature {n_ref}/px; the half-size rule differs by {e_ref:.1e} (image), {g_ref:.1e} (gradients)"
        );
        writeln!(table, "| {radius} | quadrature (reference check) | {} vs {n_ref} | | | {e_ref:.1e} | {g_ref:.1e} |", n_ref / 2).unwrap();
        // 2. The sweep.
        for (ki, kind) in [
            IntegratorKind::Quadrature,
            IntegratorKind::Qmc,
            IntegratorKind::Mc,
        ]
        .into_iter()
        .enumerate()
        {
            let mut points = Vec::new();
            for &e in &exponents {
                let n = 1usize << e;
                let (build, fm) = time(1, || {
                    ImageIntegral::new(&scene, config(kind, n), &m).unwrap()
                });
                let runs = if n >= 4096 { 1 } else { 3 };
                let (t, (image, gradients)) =
                    time(runs, || fm.image_and_jacobian(&DirectionalDipole, &m));
                let (ei, eg) = errors(&reference, &image, &gradients);
                writeln!(
                    table,
                    "| {radius} | {kind} | {n} | {build:.3} | {t:.3} | {ei:.2e} | {eg:.2e} |"
                )
                .unwrap();
                println!(
                    "R {radius:>5} {kind:>10} {n:>6}: build {build:.3} s, image+grad {t:.3} s, errors {ei:.2e} {eg:.2e}"
                );
                let entry = worst.entry((ki, e)).or_insert((0.0, 0.0, 0.0));
                entry.0 = entry.0.max(ei);
                entry.1 = entry.1.max(eg);
                if radius == 10.0 {
                    entry.2 = t;
                }
                points.push((t, ei));
            }
            let mut series = Series::new(format!("{kind}, R = {radius} mm"), points, ki);
            series.dashed = ri == 1;
            series.markers = ri != 2;
            plot_image.series.push(series);
        }
    }
    // 3. The default: the cheapest setting (time at R = 10) that reaches the target at every radius.
    let kinds = [
        IntegratorKind::Quadrature,
        IntegratorKind::Qmc,
        IntegratorKind::Mc,
    ];
    let choice = worst
        .iter()
        .filter(|(_, (ei, eg, _))| *ei <= TARGET && *eg <= TARGET)
        .min_by(|a, b| a.1.2.total_cmp(&b.1.2))
        .map(|((k, e), v)| (kinds[*k], 1usize << e, *v));
    writeln!(table).unwrap();
    match choice {
        Some((kind, n, (ei, eg, t))) => {
            writeln!(table, "Cheapest setting reaching {TARGET:e} at every radius: **{kind} with {n} samples per pixel** (worst image error {ei:.1e}, worst gradient error {eg:.1e}, {t:.3} s per prediction with gradients at R = 10).").unwrap();
            println!("choice: {kind} {n} (worst {ei:.1e} / {eg:.1e}, {t:.3} s)");
        }
        None => writeln!(
            table,
            "No setting of the sweep reaches {TARGET:e} at every radius."
        )
        .unwrap(),
    }
    write_line_plot(&out_dir.join("error_vs_time.png"), &plot_image).unwrap();

    // 4. What the forward model skips, each measured at the default setting, R = 10 mm.
    // The fixed rule of 256 points (the default before the error control, docs/forward-model.md).
    let default = IntegratorConfig::of(IntegratorKind::Quadrature, 256);
    let scene = Scene::paper_default(10.0).unwrap();
    let fm = ImageIntegral::new(&scene, default, &m).unwrap();
    let runs = 5;
    let mut skip = String::new();
    writeln!(
        skip,
        "| measurement (default {} {}/px, R = 10 mm, 128 x 128) | time (s) | ratio |",
        default.kind, default.samples
    )
    .unwrap();
    writeln!(skip, "|---|---|---|").unwrap();
    let (t_f64, image) = time(runs, || fm.image(&DirectionalDipole, &m));
    let (t_grad, _) = time(runs, || fm.image_and_jacobian(&DirectionalDipole, &m));
    writeln!(skip, "| image only, f64 | {t_f64:.4} | 1 |").unwrap();
    writeln!(
        skip,
        "| image and both gradient images, 2-gradient dual | {t_grad:.4} | {:.2} |",
        t_grad / t_f64
    )
    .unwrap();
    let (t_dip, _) = time(runs, || fm.image(&ClassicDipole, &m));
    let (t_dip_grad, _) = time(runs, || fm.image_and_jacobian(&ClassicDipole, &m));
    writeln!(
        skip,
        "| classic dipole: image, f64 / with gradients | {t_dip:.4} / {t_dip_grad:.4} | {:.2} |",
        t_dip_grad / t_dip
    )
    .unwrap();
    let full = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            use_mirror: false,
            ..default
        },
        &m,
    )
    .unwrap();
    let (t_full, _) = time(runs, || full.image(&DirectionalDipole, &m));
    writeln!(skip, "| without the mirror symmetry (all {} sphere pixels instead of {}) | {t_full:.4} | {:.2} |", full.computed_pixels(), fm.computed_pixels(), t_full / t_f64).unwrap();
    let whole = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            lit_cap_only: false,
            ..default
        },
        &m,
    )
    .unwrap();
    let (t_whole, whole_image) = time(runs, || whole.image(&DirectionalDipole, &m));
    writeln!(skip, "| whole sphere instead of the lit cap, same samples/px (image error {:.1e} vs {:.1e}) | {t_whole:.4} | {:.2} |", whole_image.relative_l2(&image_reference(&scene, &m)), image.relative_l2(&image_reference(&scene, &m)), t_whole / t_f64).unwrap();
    let (t_underived, _) = time(runs, || fm.image(&Underived(DirectionalDipole), &m));
    writeln!(skip, "| coefficients derived at every BSSRDF evaluation instead of once | {t_underived:.4} | {:.2} |", t_underived / t_f64).unwrap();
    let uncached = ImageIntegral::new(
        &scene,
        IntegratorConfig {
            cache_bytes: 0,
            ..default
        },
        &m,
    )
    .unwrap();
    let (t_uncached, _) = time(runs, || uncached.image(&DirectionalDipole, &m));
    writeln!(skip, "| sample sets regenerated at every evaluation instead of cached | {t_uncached:.4} | {:.2} |", t_uncached / t_f64).unwrap();
    let (t_build, _) = time(3, || ImageIntegral::new(&scene, default, &m).unwrap());
    writeln!(skip, "| building the forward model (pixel geometry and sample sets, once) | {t_build:.4} | {:.2} |", t_build / t_f64).unwrap();
    let mut wide = scene;
    wide.camera.projection = sssfit::scene::Projection::Orthographic { extent: 4.4 * 10.0 };
    let fm_wide = ImageIntegral::new(&wide, default, &m).unwrap();
    let (t_wide, _) = time(runs, || fm_wide.image(&DirectionalDipole, &m));
    writeln!(skip, "| extent 4.4 R (a quarter as many sphere pixels: {} computed); background costs nothing | {t_wide:.4} | {:.2} |", fm_wide.computed_pixels(), t_wide / t_f64).unwrap();
    // Throughput of the BSSRDF inside the integral, one thread (to compare with `cargo bench --bench bssrdf`).
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (t_one, _) = time(3, || one.install(|| fm.image(&DirectionalDipole, &m)));
    let (t_one_grad, _) = time(3, || {
        one.install(|| fm.image_and_jacobian(&DirectionalDipole, &m))
    });
    let samples = fm.sample_count() as f64;
    writeln!(
        skip,
        "| one thread, f64: {:.2} M BSSRDF evaluations/s inside the integral | {t_one:.4} | |",
        samples / t_one / 1e6
    )
    .unwrap();
    writeln!(
        skip,
        "| one thread, 2-gradient dual: {:.2} M evaluations/s | {t_one_grad:.4} | |",
        samples / t_one_grad / 1e6
    )
    .unwrap();
    writeln!(
        skip,
        "| a fit of 20 iterations (20 predictions with gradients, 2 threads) | {:.2} | |",
        20.0 * t_grad
    )
    .unwrap();
    let _ = image;
    println!("\n{table}\n{skip}");
    std::fs::write(out_dir.join("tables.md"), format!("{table}\n{skip}")).unwrap();
}

fn image_reference(scene: &Scene, m: &Material) -> Image {
    use std::sync::OnceLock;
    static CACHE: OnceLock<Image> = OnceLock::new();
    CACHE
        .get_or_init(|| {
            let fm = ImageIntegral::new(
                scene,
                IntegratorConfig {
                    cache_bytes: 0,
                    ..IntegratorConfig::of(IntegratorKind::Quadrature, 1 << 14)
                },
                m,
            )
            .unwrap();
            fm.image(&DirectionalDipole, m)
        })
        .clone()
}
