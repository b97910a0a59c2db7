//! The lane kernels of a model for many queries at once (the batch and column functions), compiled once,
//! where the model is implemented.
//!
//! The batch functions are generic over the model, and a generic function is compiled again in every
//! crate that calls it with a concrete model (at the optimisation levels the tests and releases use,
//! rustc does not share generic instances between crates). For the lane kernels that is expensive: each
//! is built for every lane width and instruction set, over `f64` and [`Grad2`], with everything inlined
//! into it. Measured on the test build (2 cores): four test crates that called the forward model spent 2
//! to 5 minutes each compiling their own copy.
//!
//! So the generic code reaches the lane kernels through [`BssrdfModel::lane_kernels`], a trait object:
//! the library's own models override that method with a non-generic one (the [`own_lane_kernels`]
//! macro), so that their kernels are instantiated once, in this crate, and every other crate calls
//! them. A model defined elsewhere keeps the provided method and gets its kernels compiled where it is
//! used, as any generic code; the results are the same either way. The image integral's kernels are
//! reached the same way from `crate::forward` (its `lane_kernels` module), through
//! [`BssrdfModel::OWN`].

use super::columns::{ColumnsTask, QueryColumns, assert_outputs, put_f64, put_grad2};
use super::{BssrdfModel, Query, batch};
use crate::lanes::{self, Isa, Widen};
use crate::material::{Coefficients, Material};
use crate::scalar::Grad2;

/// The lane kernels of one model: what the batch and column functions evaluate in lanes,
/// on the instruction set `isa`, over `f64` and [`Grad2`]. Implemented for every [`BssrdfModel`];
/// obtained with [`BssrdfModel::lane_kernels`].
pub trait LaneKernels: Sync {
    /// `[S_d, S]` at every case, into `out` (the batch functions' lane path).
    fn batch_f64(&self, cases: &[(Material, Query)], out: &mut [[f64; 2]], isa: Isa);
    /// `[S_d, S]` with their derivatives with respect to `(sigma_a, sigma_s)`, into `out`.
    fn batch_grad2(&self, cases: &[(Material, Query)], out: &mut [[Grad2; 2]], isa: Isa);
    /// `S` at every query of `queries`, into `out` (the column batch's lane path).
    fn columns_f64(&self, c: &Coefficients<f64>, queries: &QueryColumns, out: &mut [f64], isa: Isa);
    /// `S` and its two derivatives at every query, into the three columns of `out`.
    fn columns_grad2(
        &self,
        c: &Coefficients<Grad2>,
        queries: &QueryColumns,
        out: [&mut [f64]; 3],
        isa: Isa,
    );
}

impl<M: BssrdfModel> LaneKernels for M {
    fn batch_f64(&self, cases: &[(Material, Query)], out: &mut [[f64; 2]], isa: Isa) {
        batch::lanes_of(self, cases, out, isa, |m| *m);
    }
    fn batch_grad2(&self, cases: &[(Material, Query)], out: &mut [[Grad2; 2]], isa: Isa) {
        batch::lanes_of(self, cases, out, isa, crate::derivatives::seed_sigma);
    }
    fn columns_f64(
        &self,
        c: &Coefficients<f64>,
        queries: &QueryColumns,
        out: &mut [f64],
        isa: Isa,
    ) {
        assert_outputs(&[out], queries.xi[0].len());
        crate::with_width!(isa.width(), W => lanes::enter(isa, ColumnsTask::<M, f64, _, W> {
            model: self,
            c: c.map(|x| x.widen::<W>()),
            queries,
            // SAFETY: the task emits chunks of at most W values below the queries' length (every
            // query column cut to it), and the output has a value for every query (asserted).
            emit: |k, v: &crate::lanes::Lanes<W>, count| unsafe { put_f64(out, k, v, count) },
        }))
    }
    fn columns_grad2(
        &self,
        c: &Coefficients<Grad2>,
        queries: &QueryColumns,
        mut out: [&mut [f64]; 3],
        isa: Isa,
    ) {
        assert_outputs(&[&*out[0], &*out[1], &*out[2]], queries.xi[0].len());
        crate::with_width!(isa.width(), W => lanes::enter(isa, ColumnsTask::<M, Grad2, _, W> {
            model: self,
            c: c.map(|x| x.widen::<W>()),
            queries,
            // SAFETY: as in `columns_f64`, for each of the three columns.
            emit: |k, v: &crate::lanes::DualLanes<W>, count| unsafe {
                put_grad2(&mut out, k, v, count)
            },
        }))
    }
}

/// The override of [`BssrdfModel::lane_kernels`] for a model of this crate: a non-generic method, so
/// that the kernels are instantiated here once (module documentation).
macro_rules! own_lane_kernels {
    () => {
        // Not inlined: inlined into another crate, this method would instantiate the kernels there
        // (the trait object's vtable goes with it), which is what it exists to prevent.
        #[inline(never)]
        fn lane_kernels(&self) -> &dyn $crate::models::LaneKernels {
            self
        }
    };
}
pub(crate) use own_lane_kernels;
