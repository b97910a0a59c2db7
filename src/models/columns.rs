//! The bare BSSRDF over queries stored as columns (structure of arrays): `S` of one material at many
//! queries, with or without its derivatives with respect to `(sigma_a, sigma_s)`.
//!
//! Each coordinate of each query field is its own column (`x_i.x`, `x_i.y`, ..., `w_o.z`: 18 columns
//! of `f64`), as NumPy, JAX or Dr.Jit hold them, and as the lanes want them: `W` consecutive queries
//! are `W` consecutive values of each column, loaded straight into lanes, with no gather. The direction
//! toward the light may instead be one for the whole batch ([`Incidence::Shared`]: a directional light,
//! as in every scene of this project), which saves three of the 18 streams of memory (measured: 12-15%
//! of the batch with its gradient on 2 cores, AVX2). The results are columns as well. The material is
//! one for the whole batch, so its coefficients are derived once. For queries that each carry their own material, [`super::bssrdf_wrt_sigma_many`] takes an
//! array of `(Material, Query)`.
//!
//! Work is spread over the rayon pool in fixed slices, so that the results do not depend on the thread
//! count; the lane kernel gives the scalar path's values to 1e-13 (tests/lanes.rs).

use super::{BssrdfModel, Query};
use crate::derivatives::seed_sigma;
use crate::lanes::{DualLanes, Kernel, Lanes, Task, Vec3, Widen};
use crate::material::{Coefficients, Material};
use crate::scalar::{Vector, grad2_parts};
use glam::DVec3;
use rayon::prelude::*;

/// Queries per parallel slice (a multiple of every lane width).
const SLICE: usize = 4096;

/// A column of a [`QueryColumns`] whose length differs from the others (`expected`, the length of `xi.x`),
/// or an output column whose length is not the number of queries.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("column `{column}` has {len} values, the queries {expected}")]
pub struct ColumnLengthError {
    /// The column's name (`xi.x`, ..., `wo.z`; an output: `s`, `ds_dsigma_a`, `ds_dsigma_s`).
    pub column: &'static str,
    /// Its length.
    pub len: usize,
    /// The length of the first column, `xi.x`.
    pub expected: usize,
}

/// Queries as columns: `xi[0][k]` is the x coordinate of `x_i` of query `k`, and so on (the fields and
/// units of [`Query`]). Every column has the same length.
#[derive(Debug, Clone, Copy)]
pub struct QueryColumns<'a> {
    /// Point of incidence `x_i` (mm), x, y and z.
    pub xi: [&'a [f64]; 3],
    /// Outward unit normal `n_i`.
    pub ni: [&'a [f64]; 3],
    /// Unit vector from `x_i` toward the light, `w_i`: a column per coordinate, or one for all.
    pub wi: Incidence<'a>,
    /// Point of emergence `x_o` (mm).
    pub xo: [&'a [f64]; 3],
    /// Outward unit normal `n_o`.
    pub no: [&'a [f64]; 3],
    /// Unit vector from `x_o` toward the camera, `w_o`.
    pub wo: [&'a [f64]; 3],
}

/// The direction `w_i` toward the light of the queries of a [`QueryColumns`].
#[derive(Debug, Clone, Copy)]
pub enum Incidence<'a> {
    /// Query `k`'s `w_i` is `(x[k], y[k], z[k])`, three columns of the batch's length.
    Columns([&'a [f64]; 3]),
    /// Every query's `w_i` is this unit vector (a directional light).
    Shared(DVec3),
}

impl Incidence<'_> {
    /// `w_i` of query `k`.
    #[inline(always)]
    fn at(&self, k: usize) -> DVec3 {
        match self {
            Incidence::Columns(f) => DVec3::new(f[0][k], f[1][k], f[2][k]),
            Incidence::Shared(w) => *w,
        }
    }
}

const NAMES: [[&str; 3]; 6] = [
    ["xi.x", "xi.y", "xi.z"],
    ["ni.x", "ni.y", "ni.z"],
    ["wi.x", "wi.y", "wi.z"],
    ["xo.x", "xo.y", "xo.z"],
    ["no.x", "no.y", "no.z"],
    ["wo.x", "wo.y", "wo.z"],
];

impl<'a> QueryColumns<'a> {
    /// The fields that are columns (`w_i` only when it is), with their names.
    fn fields(&self) -> Vec<([&'a [f64]; 3], [&'static str; 3])> {
        let wi = match self.wi {
            Incidence::Columns(f) => Some(f),
            Incidence::Shared(_) => None,
        };
        [
            Some(self.xi),
            Some(self.ni),
            wi,
            Some(self.xo),
            Some(self.no),
            Some(self.wo),
        ]
        .into_iter()
        .zip(NAMES)
        .filter_map(|(f, names)| f.map(|f| (f, names)))
        .collect()
    }

    /// The same queries, every one lit from the direction `w_i` (a unit vector toward the light), in
    /// place of their `w_i` columns.
    pub fn lit_from(self, wi: DVec3) -> Self {
        Self {
            wi: Incidence::Shared(wi),
            ..self
        }
    }

    /// The number of queries, after checking that every column has it.
    pub fn checked_len(&self) -> Result<usize, ColumnLengthError> {
        let expected = self.xi[0].len();
        for (field, names) in &self.fields() {
            for (column, name) in field.iter().zip(names) {
                if column.len() != expected {
                    return Err(ColumnLengthError {
                        column: name,
                        len: column.len(),
                        expected,
                    });
                }
            }
        }
        Ok(expected)
    }

    /// Queries `range` of every column.
    fn slice(&self, range: std::ops::Range<usize>) -> QueryColumns<'a> {
        let cut = |f: [&'a [f64]; 3]| f.map(|c| &c[range.clone()]);
        QueryColumns {
            xi: cut(self.xi),
            ni: cut(self.ni),
            wi: match self.wi {
                Incidence::Columns(f) => Incidence::Columns(cut(f)),
                shared @ Incidence::Shared(_) => shared,
            },
            xo: cut(self.xo),
            no: cut(self.no),
            wo: cut(self.wo),
        }
    }

    /// Query `k` alone.
    pub fn query(&self, k: usize) -> Query {
        let v = |f: [&[f64]; 3]| DVec3::new(f[0][k], f[1][k], f[2][k]);
        Query {
            xi: v(self.xi),
            ni: v(self.ni),
            wi: self.wi.at(k),
            xo: v(self.xo),
            no: v(self.no),
            wo: v(self.wo),
        }
    }

    /// Queries `k .. k + W` in lanes, with `w_i` from `wi`.
    ///
    /// # Safety
    /// Every column (of `self`, and of `wi`'s) must have at least `k + W` values.
    #[inline(always)]
    unsafe fn lanes<const W: usize>(
        &self,
        k: usize,
        wi: impl Fn(usize) -> Vec3<W>,
    ) -> Query<Lanes<W>> {
        // SAFETY: the caller's promise.
        let v = |f: [&[f64]; 3]| unsafe { load3::<W>(f, k) };
        Query {
            xi: v(self.xi),
            ni: v(self.ni),
            wi: wi(k),
            xo: v(self.xo),
            no: v(self.no),
            wo: v(self.wo),
        }
    }

    /// Queries `k ..` to the end, fewer than `W`, in lanes, padded with the last query.
    fn tail<const W: usize>(&self, k: usize) -> Query<Lanes<W>> {
        let n = self.xi[0].len();
        Query::from_fn(|i| self.query((k + i).min(n - 1)))
    }
}

/// Values `k .. k + W` of a column in lanes. A function, not a closure, so that it is always inlined
/// into the lane kernel (compiled for its instruction set) and the load is one vector load; without a
/// bounds check, since the kernel's loop would check 15 columns per chunk (measured: 46 of the 780
/// instructions of the chunk of the batch with its gradient, and 4% of its time on one thread).
///
/// # Safety
/// `column` must have at least `k + W` values.
#[inline(always)]
unsafe fn load<const W: usize>(column: &[f64], k: usize) -> Lanes<W> {
    debug_assert!(k + W <= column.len());
    // SAFETY: the values k .. k + W are in the column (the caller's promise); the read is unaligned.
    Lanes(unsafe { column.as_ptr().add(k).cast::<[f64; W]>().read_unaligned() })
}

/// Values `k .. k + W` of three columns (a vector field) in lanes.
///
/// # Safety
/// Each column must have at least `k + W` values.
#[inline(always)]
unsafe fn load3<const W: usize>(f: [&[f64]; 3], k: usize) -> Vec3<W> {
    // SAFETY: the caller's promise.
    unsafe {
        Vec3 {
            x: load(f[0], k),
            y: load(f[1], k),
            z: load(f[2], k),
        }
    }
}

/// Owned columns, for building a batch from [`Query`] values; [`OwnedQueryColumns::view`] lends them.
///
/// The 18 columns lie in one allocation, each a distinct number of cache lines past a multiple of 4 KiB
/// (column `c` from value `c (n' + 8)`, `n'` the number of queries rounded up to a multiple of 512
/// values). Apart, each in its own allocation of the same size, they would start at the same offset
/// within a page, and the kernels, which read value `k` of every column in step, would find all 18 lines
/// in one set of the L1 cache (8 ways on the x86 cores measured). Measured with `xc_speed --only bare`
/// (10^6 queries, AVX2, 2 threads): the batch with its gradient 18% faster in one allocation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OwnedQueryColumns {
    /// The values of every column, column `c` from `c * stride`.
    values: Vec<f64>,
    /// The distance between the starts of two columns (values).
    stride: usize,
    /// The number of queries.
    len: usize,
}

/// Values in a page of 4 KiB, and in a cache line of 64 bytes.
const PAGE_VALUES: usize = 512;
const LINE_VALUES: usize = 8;

impl OwnedQueryColumns {
    /// The columns of `queries`.
    pub fn from_queries(queries: &[Query]) -> Self {
        let fields: [fn(&Query) -> DVec3; 6] =
            [|q| q.xi, |q| q.ni, |q| q.wi, |q| q.xo, |q| q.no, |q| q.wo];
        let len = queries.len();
        let stride = len.div_ceil(PAGE_VALUES) * PAGE_VALUES + LINE_VALUES;
        let mut values = vec![0.0; 18 * stride];
        for (f, field) in fields.iter().enumerate() {
            for axis in 0..3 {
                let column = &mut values[(3 * f + axis) * stride..][..len];
                for (v, q) in column.iter_mut().zip(queries) {
                    *v = field(q)[axis];
                }
            }
        }
        Self {
            values,
            stride,
            len,
        }
    }

    /// The number of queries.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no queries.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Column `c` (0 to 17, in the order of [`QueryColumns`]: `x_i` x, y, z, then `n_i`, ..., `w_o`).
    fn column(&self, c: usize) -> &[f64] {
        &self.values[c * self.stride..][..self.len]
    }

    /// The columns as a [`QueryColumns`].
    pub fn view(&self) -> QueryColumns<'_> {
        let f = |i: usize| [0, 1, 2].map(|axis| self.column(3 * i + axis));
        QueryColumns {
            xi: f(0),
            ni: f(1),
            wi: Incidence::Columns(f(2)),
            xo: f(3),
            no: f(4),
            wo: f(5),
        }
    }
}

/// `S` with its derivatives with respect to `sigma_a` and `sigma_s`, one value per query.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SWithGradient {
    /// `S = T12 S_d T21` (mm^-2 sr^-1).
    pub s: Vec<f64>,
    /// `dS/dsigma_a` (mm^-1 sr^-1).
    pub ds_dsigma_a: Vec<f64>,
    /// `dS/dsigma_s` (mm^-1 sr^-1).
    pub ds_dsigma_s: Vec<f64>,
}

/// `S` of `model` and `material` at every query of `queries`, with `kernel`.
pub fn s_columns<M: BssrdfModel>(
    model: &M,
    material: &Material,
    queries: &QueryColumns,
    kernel: Kernel,
) -> Result<Vec<f64>, ColumnLengthError> {
    let mut s = vec![0.0; queries.checked_len()?];
    s_columns_into(model, material, queries, kernel, &mut s)?;
    Ok(s)
}

/// [`s_columns`] into a column the caller owns (one value per query), so that a caller that evaluates
/// batch after batch reuses its memory: a fresh column of 10^6 values costs the operating system's
/// page faults and zeroing at every call, 11-15% of the batch's time (measured on the cross-check
/// benchmark; Dr.Jit and JAX keep their own caches of allocations for the same reason).
pub fn s_columns_into<M: BssrdfModel>(
    model: &M,
    material: &Material,
    queries: &QueryColumns,
    kernel: Kernel,
    s: &mut [f64],
) -> Result<(), ColumnLengthError> {
    let n = queries.checked_len()?;
    check_output("s", s.len(), n)?;
    let c = material.coefficients();
    s.par_chunks_mut(SLICE).enumerate().for_each(|(k, s)| {
        let q = queries.slice(k * SLICE..k * SLICE + s.len());
        match kernel {
            Kernel::Scalar => s.iter_mut().enumerate().for_each(|(i, s)| {
                *s = model.s(&c, &q.query(i));
            }),
            Kernel::Lanes(isa) => model.lane_kernels().columns_f64(&c, &q, s, isa),
        }
    });
    Ok(())
}

/// An output column whose length is not the number of queries.
fn check_output(
    column: &'static str,
    len: usize,
    expected: usize,
) -> Result<(), ColumnLengthError> {
    if len == expected {
        Ok(())
    } else {
        Err(ColumnLengthError {
            column,
            len,
            expected,
        })
    }
}

/// `S` of `model` and `material` at every query of `queries`, with its derivatives with respect to
/// `(sigma_a, sigma_s)`, with `kernel`.
pub fn s_wrt_sigma_columns<M: BssrdfModel>(
    model: &M,
    material: &Material,
    queries: &QueryColumns,
    kernel: Kernel,
) -> Result<SWithGradient, ColumnLengthError> {
    let n = queries.checked_len()?;
    let mut out = SWithGradient {
        s: vec![0.0; n],
        ds_dsigma_a: vec![0.0; n],
        ds_dsigma_s: vec![0.0; n],
    };
    s_wrt_sigma_columns_into(model, material, queries, kernel, &mut out)?;
    Ok(out)
}

/// [`s_wrt_sigma_columns`] into columns the caller owns (each one value per query; see
/// [`s_columns_into`] for why).
pub fn s_wrt_sigma_columns_into<M: BssrdfModel>(
    model: &M,
    material: &Material,
    queries: &QueryColumns,
    kernel: Kernel,
    out: &mut SWithGradient,
) -> Result<(), ColumnLengthError> {
    let n = queries.checked_len()?;
    check_output("s", out.s.len(), n)?;
    check_output("ds_dsigma_a", out.ds_dsigma_a.len(), n)?;
    check_output("ds_dsigma_s", out.ds_dsigma_s.len(), n)?;
    let c = seed_sigma(material).coefficients();
    out.s
        .par_chunks_mut(SLICE)
        .zip(out.ds_dsigma_a.par_chunks_mut(SLICE))
        .zip(out.ds_dsigma_s.par_chunks_mut(SLICE))
        .enumerate()
        .for_each(|(k, ((s, da), ds))| {
            let q = queries.slice(k * SLICE..k * SLICE + s.len());
            match kernel {
                Kernel::Scalar => {
                    for i in 0..s.len() {
                        let v = model.s(&c, &q.query(i));
                        let [a, b] = grad2_parts(&v);
                        (s[i], da[i], ds[i]) = (v.re, a, b);
                    }
                }
                Kernel::Lanes(isa) => model.lane_kernels().columns_grad2(&c, &q, [s, da, ds], isa),
            }
        });
    Ok(())
}

/// `S` at every query of a slice of columns, in `W` lanes, each chunk of results handed to
/// `emit(first index, values, count)` (the body of [`super::LaneKernels::columns_f64`] and its twin).
///
/// The full chunks are loaded straight from the columns; the last, partial one is padded with the last
/// query. Keeping the padding out of the main loop keeps its loads plain vector loads: with a branch
/// per column in the loop the compiler gave up vectorising the model (measured: 2761 of 3238
/// instructions of the dual kernel on 128-bit registers, against 193 on 256-bit ones).
pub(super) struct ColumnsTask<'a, M, S: Widen, F, const W: usize> {
    pub model: &'a M,
    pub c: Coefficients<S::Wide<W>>,
    pub queries: &'a QueryColumns<'a>,
    pub emit: F,
}

impl<M: BssrdfModel, S: Widen, F: FnMut(usize, &S::Wide<W>, usize), const W: usize> Task
    for ColumnsTask<'_, M, S, F, W>
{
    type Output = ();
    const WIDTH: usize = W;
    #[inline(always)]
    fn run(self) {
        // Every column cut to the length `n` of the first (a panic where one is shorter; the public
        // functions check the lengths first), so that the chunks' loads, of values below `n`, need no
        // bounds checks.
        let n = self.queries.xi[0].len();
        let queries = self.queries.slice(0..n);
        // One loop per kind of `w_i`, so that neither carries a branch per chunk.
        match queries.wi {
            // SAFETY: `run_with` calls it for chunks of values below `n`, and every column has `n`.
            Incidence::Columns(f) => self.run_with(&queries, |k| unsafe { load3::<W>(f, k) }),
            Incidence::Shared(w) => self.run_with(&queries, |_| Vec3::splat(w)),
        }
    }
}

impl<M: BssrdfModel, S: Widen, F: FnMut(usize, &S::Wide<W>, usize), const W: usize>
    ColumnsTask<'_, M, S, F, W>
{
    /// The loop over the chunks of `queries` (every column of the same length), with `w_i` of the
    /// chunk at `k` from `wi`.
    #[inline(always)]
    fn run_with(mut self, queries: &QueryColumns, wi: impl Fn(usize) -> Vec3<W>) {
        let n = queries.xi[0].len();
        let full = n - n % W;
        for k in (0..full).step_by(W) {
            // SAFETY: k + W <= full <= n, and every column has n values.
            let s = self.s(&unsafe { queries.lanes::<W>(k, &wi) });
            (self.emit)(k, &s, W);
        }
        if full < n {
            let s = self.s(&queries.tail::<W>(full));
            (self.emit)(full, &s, n - full);
        }
    }
}

impl<M: BssrdfModel, S: Widen, F, const W: usize> ColumnsTask<'_, M, S, F, W> {
    /// `S = S_d T12 T21` of `W` queries.
    #[inline(always)]
    fn s(&self, q: &Query<Lanes<W>>) -> S::Wide<W> {
        let eta = self.c.eta();
        self.model.sd(&self.c, q) * self.model.transmittance(eta, q)
    }
}

/// Write `count` lanes of `S` into a column, from index `k`, without a bounds check (see
/// [`put_grad2`]).
///
/// # Safety
/// `k + count <= out.len()` and `count <= W`.
#[inline(always)]
pub(super) unsafe fn put_f64<const W: usize>(
    out: &mut [f64],
    k: usize,
    v: &Lanes<W>,
    count: usize,
) {
    debug_assert!(k + count <= out.len() && count <= W);
    // SAFETY: the caller's promise; the lanes and the column do not overlap.
    unsafe { std::ptr::copy_nonoverlapping(v.0.as_ptr(), out.as_mut_ptr().add(k), count) }
}

/// Write `count` lanes of `S` and its two derivatives into three columns, from index `k`, without a
/// bounds check: with one per column, the three stores were in three basic blocks, and the compiler
/// computed the value, then each derivative, in turn around them, keeping the rest on the stack
/// (measured: 242 stack accesses per chunk of the batch with its gradient, 163 without the checks).
///
/// # Safety
/// `k + count <= len` of every column, and `count <= W`.
#[inline(always)]
pub(super) unsafe fn put_grad2<const W: usize>(
    out: &mut [&mut [f64]; 3],
    k: usize,
    v: &DualLanes<W>,
    count: usize,
) {
    for (column, lanes) in out.iter_mut().zip([&v.re, &v.eps[0], &v.eps[1]]) {
        // SAFETY: the caller's promise.
        unsafe { put_f64(column, k, lanes, count) }
    }
}

/// Panics unless every output column has a value for each of the `n` queries: the lane kernels'
/// writes are not bounds checked.
pub(super) fn assert_outputs(outputs: &[&[f64]], n: usize) {
    for column in outputs {
        assert!(
            column.len() >= n,
            "an output column has {} values for {n} queries",
            column.len()
        );
    }
}
