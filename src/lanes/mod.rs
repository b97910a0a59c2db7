//! Lane-parallel evaluation: lane vectors of f64, dual numbers over lanes, a vectorisable `exp`, and
//! the choice of instruction set at run time.
//!
//! The models are written once over [`Scalar`]; evaluated over [`Lanes<W>`]
//! (values) or [`DualLanes<W>`] (values and two derivatives) they compute `W` queries at once, every
//! branch a lane select. The lane types are plain arrays whose operations are loops marked
//! `#[inline(always)]`: they are compiled for the instruction set of the function they are inlined
//! into, and [`enter`] runs a [`Task`] inside a function compiled for AVX2 and FMA or for AVX-512 (with
//! `#[target_feature]`), chosen at run time with `is_x86_feature_detected!`. The release binary itself
//! stays portable (baseline x86-64, SSE2).
//!
//! | [`Isa`] | lanes `W` | needs |
//! |---|---|---|
//! | `Baseline` | 2 | nothing (SSE2 is part of x86-64; on other architectures, what the compiler targets) |
//! | `Avx2` | 4 | AVX2 and FMA |
//! | `Avx512` | 8 | AVX-512 F, DQ and VL (and AVX2, FMA) |
//!
//! Why this and not a crate: the lane types must be ordinary value types with operators, so that the
//! models' generic source reads as it does for f64 (pulp's SIMD types are operated on through its
//! instruction-set token instead); the tests must be able to force every path (`multiversion` picks
//! its clone itself); and hand-written `std::arch` intrinsics were measured against these loops on the
//! forward model and gave no gain (docs/benchmarks.md, "Lanes").

mod dual;
mod exp;
mod number;
mod real;
mod trig;

pub use dual::DualLanes;
pub use exp::{exp, exp_lanes};
pub use real::{LaneMask, Lanes, Vec3};
pub use trig::{exp_and_exp_m1_lanes, exp_m1, exp_m1_lanes, sin_cos, sin_cos_lanes};

use crate::scalar::{Grad2, Scalar, grad2_from_parts, grad2_parts};

/// An instruction set the lane kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// What the binary targets (SSE2 on x86-64), 2 lanes.
    Baseline,
    /// AVX2 and FMA, 4 lanes.
    Avx2,
    /// AVX-512 F, DQ and VL, 8 lanes.
    Avx512,
}

impl Isa {
    /// Every instruction set, from the baseline up.
    pub const ALL: [Isa; 3] = [Isa::Baseline, Isa::Avx2, Isa::Avx512];

    /// Whether this CPU has it.
    pub fn available(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx512dq")
                    && is_x86_feature_detected!("avx512vl")
                    && is_x86_feature_detected!("avx2")
                    && is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The best instruction set this CPU has.
    pub fn detect() -> Isa {
        Isa::ALL
            .into_iter()
            .rev()
            .find(|isa| isa.available())
            .unwrap_or(Isa::Baseline)
    }

    /// Every instruction set this CPU has, from the baseline up.
    pub fn all_available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.available()).collect()
    }

    /// The number of f64 lanes the kernels use on it (one vector register).
    pub fn width(self) -> usize {
        match self {
            Isa::Baseline => 2,
            Isa::Avx2 => 4,
            Isa::Avx512 => 8,
        }
    }

    /// The name (`baseline`, `avx2`, `avx512`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How the forward model and the batch evaluations compute: one query at a time through the generic
/// model over f64 or num-dual (the reference), or in lanes on an instruction set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// One query at a time, over `f64` or num-dual's dual numbers, libm's `exp`: the reference.
    Scalar,
    /// [`Lanes`] and [`DualLanes`] on the given instruction set, the polynomial `exp`.
    Lanes(Isa),
}

/// The environment variable that pins the kernel ([`Kernel::from_env`]).
pub const KERNEL_VARIABLE: &str = "SSSFIT_KERNEL";

impl Kernel {
    /// The kernel the models use: the one [`KERNEL_VARIABLE`] names where it is set (a valid name, on
    /// this CPU; [`Kernel::from_env`] says why not), else the lanes of the best instruction set this CPU
    /// has.
    ///
    /// The kernels agree to rounding, not bit for bit: lanes of another width sum in another order, and
    /// AVX2 and AVX-512 fuse multiply-adds. So the same command gives the same bytes on machines with
    /// the same instruction set; `SSSFIT_KERNEL=avx2` (or `baseline`) pins them across machines that
    /// differ (docs/benchmarks.md, "The kernels across instruction sets").
    pub fn best() -> Kernel {
        match Kernel::from_env() {
            Ok(Some(kernel)) => kernel,
            _ => Kernel::Lanes(Isa::detect()),
        }
    }

    /// The kernel [`KERNEL_VARIABLE`] names: `None` where it is not set, an error naming the value
    /// where it is not a kernel's name or this CPU cannot run it.
    pub fn from_env() -> Result<Option<Kernel>, String> {
        let Some(value) = std::env::var_os(KERNEL_VARIABLE) else {
            return Ok(None);
        };
        let value = value.to_string_lossy();
        let kernel: Kernel = value
            .parse()
            .map_err(|e| format!("{KERNEL_VARIABLE}={value}: {e}"))?;
        if !kernel.available() {
            return Err(format!(
                "{KERNEL_VARIABLE}={value}: this CPU cannot run it (it can: {})",
                Kernel::available_names()
            ));
        }
        Ok(Some(kernel))
    }

    /// Every kernel this CPU can run: the scalar one, then the lanes from the baseline up.
    pub fn all_available() -> Vec<Kernel> {
        std::iter::once(Kernel::Scalar)
            .chain(Isa::all_available().into_iter().map(Kernel::Lanes))
            .collect()
    }

    /// The names of [`Kernel::all_available`], comma-separated (for messages).
    pub fn available_names() -> String {
        Kernel::all_available()
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Whether this CPU can run it.
    pub fn available(self) -> bool {
        match self {
            Kernel::Scalar => true,
            Kernel::Lanes(isa) => isa.available(),
        }
    }

    /// The name (`scalar`, or the instruction set's).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Lanes(isa) => isa.name(),
        }
    }
}

impl Default for Kernel {
    /// [`Kernel::best`].
    fn default() -> Self {
        Kernel::best()
    }
}

impl std::fmt::Display for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Kernel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "scalar" => Ok(Kernel::Scalar),
            "baseline" => Ok(Kernel::Lanes(Isa::Baseline)),
            "avx2" => Ok(Kernel::Lanes(Isa::Avx2)),
            "avx512" => Ok(Kernel::Lanes(Isa::Avx512)),
            other => Err(format!(
                "unknown kernel `{other}`: expected `scalar`, `baseline`, `avx2` or `avx512`"
            )),
        }
    }
}

/// Work to run inside a function compiled for an instruction set ([`enter`]). Implementations mark
/// `run` `#[inline(always)]`, and everything it calls on lanes is `#[inline(always)]` as well, so that
/// the whole computation is compiled for that instruction set.
pub trait Task {
    /// The result.
    type Output;
    /// The lane width it computes in; [`enter`] compiles it only for the instruction set of that
    /// width.
    const WIDTH: usize;
    /// Do the work.
    fn run(self) -> Self::Output;
}

/// Run `task` compiled for `isa`.
///
/// Each lane width is compiled for the one instruction set whose vector register it fills (2 lanes:
/// the baseline, 4: AVX2, 8: AVX-512; narrower tasks on the baseline), the pairing [`Isa::width`]
/// gives: the other pairings are never taken, and compiling them would triple the size (and the build
/// time) of every kernel. The crate's own unit tests also run every width on the baseline, to run the
/// 8-lane code on a machine without AVX-512.
///
/// # Panics
/// If this CPU does not have `isa` (a programming error: callers check [`Isa::available`] when they
/// accept a setting), or if `isa` is not the instruction set of the task's width (the baseline takes
/// any width in the unit tests).
#[inline]
pub fn enter<K: Task>(isa: Isa, task: K) -> K::Output {
    assert!(isa.available(), "this CPU does not support {isa}");
    // The conditions are constants of the task's type: the branches they rule out are not compiled.
    match isa {
        Isa::Baseline if const { K::WIDTH <= 2 || cfg!(test) } => task.run(),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (asserted above).
        Isa::Avx2 if const { K::WIDTH == 4 } => unsafe { enter_avx2(task) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512 F, DQ, VL, AVX2 and FMA (asserted above).
        Isa::Avx512 if const { K::WIDTH == 8 } => unsafe { enter_avx512(task) },
        _ => panic!("the {}-lane kernels are not compiled for {isa}", K::WIDTH),
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn enter_avx2<K: Task>(task: K) -> K::Output {
    task.run()
}

/// # Safety
/// The CPU must have AVX-512 F, DQ and VL, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn enter_avx512<K: Task>(task: K) -> K::Output {
    task.run()
}

/// Evaluate `$body` with the constant `$w` set to the lane width of `$isa` (2, 4 or 8), so that the body
/// can use it as a const generic argument.
#[macro_export]
#[doc(hidden)]
macro_rules! with_width {
    ($width:expr, $w:ident => $body:expr) => {
        match $width {
            2 => {
                const $w: usize = 2;
                $body
            }
            4 => {
                const $w: usize = 4;
                $body
            }
            8 => {
                const $w: usize = 8;
                $body
            }
            other => panic!("no lane kernels of width {other}"),
        }
    };
}

/// A scalar with a lane form: `f64` on [`Lanes`], [`Grad2`] on [`DualLanes`].
pub trait Widen: Scalar<Real = f64> {
    /// The lane form, `W` of these at once.
    type Wide<const W: usize>: Scalar<Real = Lanes<W>>;

    /// `self` in every lane.
    fn widen<const W: usize>(self) -> Self::Wide<W>;

    /// Lane `i`.
    fn lane<const W: usize>(x: &Self::Wide<W>, i: usize) -> Self;

    /// The sum of the lanes (in a fixed order).
    fn sum_lanes<const W: usize>(x: Self::Wide<W>) -> Self;

    /// `x[0]` in lane 0, `x[1]` in lane 1, ...
    fn gather<const W: usize>(x: [Self; W]) -> Self::Wide<W>;
}

impl Widen for f64 {
    type Wide<const W: usize> = Lanes<W>;

    #[inline(always)]
    fn widen<const W: usize>(self) -> Lanes<W> {
        Lanes::splat(self)
    }
    #[inline(always)]
    fn lane<const W: usize>(x: &Lanes<W>, i: usize) -> f64 {
        x.0[i]
    }
    #[inline(always)]
    fn sum_lanes<const W: usize>(x: Lanes<W>) -> f64 {
        x.sum()
    }
    #[inline(always)]
    fn gather<const W: usize>(x: [f64; W]) -> Lanes<W> {
        Lanes(x)
    }
}

impl Widen for Grad2 {
    type Wide<const W: usize> = DualLanes<W>;

    #[inline(always)]
    fn widen<const W: usize>(self) -> DualLanes<W> {
        let [a, b] = grad2_parts(&self);
        DualLanes::new(Lanes::splat(self.re), [Lanes::splat(a), Lanes::splat(b)])
    }
    #[inline(always)]
    fn lane<const W: usize>(x: &DualLanes<W>, i: usize) -> Grad2 {
        grad2_from_parts(x.re.0[i], [x.eps[0].0[i], x.eps[1].0[i]])
    }
    #[inline(always)]
    fn sum_lanes<const W: usize>(x: DualLanes<W>) -> Grad2 {
        grad2_from_parts(x.re.sum(), [x.eps[0].sum(), x.eps[1].sum()])
    }
    #[inline(always)]
    fn gather<const W: usize>(x: [Grad2; W]) -> DualLanes<W> {
        let parts: [[f64; 2]; W] = std::array::from_fn(|i| grad2_parts(&x[i]));
        DualLanes::new(
            Lanes(std::array::from_fn(|i| x[i].re)),
            [
                Lanes(std::array::from_fn(|i| parts[i][0])),
                Lanes(std::array::from_fn(|i| parts[i][1])),
            ],
        )
    }
}
